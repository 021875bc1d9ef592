"""The history's tables and their versioned migrations, in SQLAlchemy Core (one SQL layer for
SQLite and PostgreSQL).

``schema_version`` holds one row per migration applied (version, when). :data:`MIGRATIONS` are
applied in order, all of those a database lacks in ONE transaction (SQLite and PostgreSQL both
have transactional DDL): an upgrade is whole or not at all. Two processes opening a new history
at once are serialised — SQLite by the write lock every transaction of the store takes at its
start (``BEGIN IMMEDIATE``), PostgreSQL by a transaction-scoped advisory lock — so each migration
runs once.

* v1: ``sessions`` (one row per finished session, keyed by the record's digest) and
  ``corrections`` (one row per session, kind and axis: value, σ, observable, to write).
* v2: ``sessions.temperature_c`` (the block's mean temperature, °C, where the record carries it)
  and an index on (serial, started_s) for a block's sessions in time order.
"""

from __future__ import annotations

from collections.abc import Callable

import sqlalchemy as sa
from sqlalchemy.engine import Connection

from sinsbench.errors import FileError

SCHEMA_VERSION = 2
"""The version this sinsbench writes and reads."""

ADVISORY_LOCK_KEY = 0x51_4E_53_48  # PostgreSQL: pg_advisory_xact_lock key of the migrations ("SNSH")

metadata = sa.MetaData()

schema_version = sa.Table(
    "schema_version",
    metadata,
    sa.Column("version", sa.Integer, primary_key=True, autoincrement=False),
    sa.Column("applied_utc", sa.String(32), nullable=False),
)

def _sessions_table(md: sa.MetaData, version: int) -> sa.Table:
    cols: list[sa.schema.SchemaItem] = [
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("digest", sa.String(64), nullable=False, unique=True),
        sa.Column("serial", sa.String(64), nullable=True),
        sa.Column("started_utc", sa.String(32), nullable=False),
        sa.Column("started_s", sa.Float, nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("message", sa.Text, nullable=False),
        sa.Column("estimator", sa.String(16)),
        sa.Column("identity", sa.Text, nullable=False),  # JSON
        sa.Column("coefficient_crc", sa.BigInteger),
        sa.Column("site", sa.Text, nullable=False),  # JSON
        sa.Column("pose_up_b", sa.Text),  # JSON [x, y, z]
        sa.Column("review_go", sa.Boolean),
        sa.Column("review_reasons", sa.Text, nullable=False),  # JSON list
        sa.Column("written", sa.Text),  # JSON, the result's "written"
        sa.Column("verified", sa.Boolean),
        sa.Column("block_holds_set", sa.String(16)),
        sa.Column("record_path", sa.Text, nullable=False),
        sa.Column("operator", sa.Text),
        sa.Column("notes", sa.Text),
        sa.Column("link_kind", sa.String(16)),
        sa.Column("stored_utc", sa.String(32), nullable=False),
    ]
    if version >= 2:
        cols.append(sa.Column("temperature_c", sa.Float))
    return sa.Table("sessions", md, *cols)


def _corrections_table(md: sa.MetaData) -> sa.Table:
    return sa.Table(
        "corrections",
        md,
        sa.Column("session_id", sa.Integer, sa.ForeignKey("sessions.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("kind", sa.String(4), primary_key=True),  # f_b (m/s²) or g_b (rad/s)
        sa.Column("axis", sa.Integer, primary_key=True, autoincrement=False),  # 0, 1, 2: X, Y, Z
        sa.Column("value_si", sa.Float, nullable=False),
        sa.Column("sigma_si", sa.Float, nullable=False),
        sa.Column("observable", sa.Boolean, nullable=False),
        sa.Column("to_write_si", sa.Float),
    )


sessions = _sessions_table(metadata, SCHEMA_VERSION)
corrections = _corrections_table(metadata)

sa.Index("ix_sessions_serial_started", sessions.c.serial, sessions.c.started_s)  # v2


def _v1(conn: Connection) -> None:
    """The first schema: sessions (without temperature) and corrections."""
    v1 = sa.MetaData()
    _sessions_table(v1, 1)
    _corrections_table(v1)
    v1.create_all(conn)


def _v2(conn: Connection) -> None:
    """The block's temperature, and a block's sessions in time order by index."""
    conn.execute(sa.text("ALTER TABLE sessions ADD COLUMN temperature_c FLOAT"))
    conn.execute(sa.text("CREATE INDEX ix_sessions_serial_started ON sessions (serial, started_s)"))


MIGRATIONS: list[tuple[int, Callable[[Connection], None]]] = [(1, _v1), (2, _v2)]
"""(version, function): applied in order to a database whose version is lower."""


class SchemaTooNewError(FileError):
    """The database was written by a newer sinsbench (a schema version this one does not know)."""


def current_version(conn: Connection) -> int:
    """The database's schema version (0: no history yet)."""
    if not sa.inspect(conn).has_table("schema_version"):
        return 0
    v = conn.execute(sa.select(sa.func.max(schema_version.c.version))).scalar()
    return int(v or 0)


def migrate(conn: Connection, now_utc: str, upto: int = SCHEMA_VERSION) -> list[int]:
    """Bring the database to version ``upto`` inside the caller's transaction (which must hold
    the lock of the module doc); returns the versions applied.

    Raises:
        SchemaTooNewError: the database's version is above what this sinsbench knows.
    """
    if conn.dialect.name == "postgresql":
        conn.execute(sa.text("SELECT pg_advisory_xact_lock(:k)"), {"k": ADVISORY_LOCK_KEY})
    schema_version.create(conn, checkfirst=True)
    have = current_version(conn)
    if have > SCHEMA_VERSION:
        raise SchemaTooNewError(
            f"the history's schema is version {have}, newer than this sinsbench knows ({SCHEMA_VERSION}): "
            "upgrade sinsbench"
        )
    done = []
    for version, step in MIGRATIONS:
        if have < version <= upto:
            step(conn)
            conn.execute(sa.insert(schema_version).values(version=version, applied_utc=now_utc))
            done.append(version)
    return done
