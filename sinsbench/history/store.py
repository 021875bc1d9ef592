"""The history store: SQLite by default, PostgreSQL when benches share one (SQLAlchemy Core, psycopg 3).

Where it is (:func:`resolve_target`): ``--history PATH`` (a SQLite file) or
``--history postgresql://user@host/db``; by default ``$XDG_DATA_HOME/sinsbench/history.sqlite``
(``~/.local/share/sinsbench/history.sqlite``).

Every session is stored in ONE transaction (its row and its corrections' rows): a process killed
mid-store leaves nothing of it. SQLite transactions take the database's write lock at their start
(``BEGIN IMMEDIATE``, waiting up to a minute for another writer), PostgreSQL's run in its own
isolation with the record digest UNIQUE: two benches storing at once lose nothing, and the same
record stored twice (a re-import, a race) is one row.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

from sinsbench.errors import FileError, UsageError
from sinsbench.history import schema
from sinsbench.history.entry import Correction, SessionEntry

SQLITE_BUSY_TIMEOUT_S = 60.0
"""How long a SQLite writer waits for another bench's transaction to end."""
CONNECT_TIMEOUT_S = 5
"""How long a PostgreSQL connection may take before the history counts as unreachable."""


class HistoryUnavailableError(FileError):
    """The history cannot be opened or written (unreachable server, unwritable file, a schema
    from a newer sinsbench); the message says which and why."""


def default_history_path() -> Path:
    """``$XDG_DATA_HOME/sinsbench/history.sqlite``, else ``~/.local/share/sinsbench/history.sqlite``."""
    base = os.environ.get("XDG_DATA_HOME") or ""
    root = Path(base) if base and Path(base).is_absolute() else Path.home() / ".local" / "share"
    return root / "sinsbench" / "history.sqlite"


def is_postgres(target: str) -> bool:
    return target.startswith(("postgresql://", "postgres://", "postgresql+psycopg://"))


def resolve_target(target: str | os.PathLike[str] | None) -> str:
    """The SQLAlchemy URL of a ``--history`` value (None: the default SQLite file)."""
    if target is None:
        target = default_history_path()
    t = str(target)
    if is_postgres(t):
        return "postgresql+psycopg://" + t.split("://", 1)[1]
    if "://" in t:
        raise UsageError(f"--history {t}: a SQLite file path or a postgresql:// URL expected")
    why = _not_a_history_file(t)
    if why:
        raise UsageError(f"--history {t!r}: {why}")
    return "sqlite:///" + str(Path(t).expanduser().resolve())


def _not_a_history_file(t: str) -> str:
    """Why ``t`` cannot be the path of a SQLite history file ("" when it can). SQLite's own special
    names are refused rather than taken for file names (each made a file of that name in the
    working folder): ``:memory:`` keeps nothing past the command, a ``file:`` URI and a ``?``
    would be read as SQLite's or SQLAlchemy's options."""
    if not t.strip():
        return "an empty path; give a SQLite file, a postgresql:// URL, or off"
    if t == ":memory:" or t.startswith(":memory:"):
        return "an in-memory history keeps nothing past this command; give a SQLite file, or --history off"
    if t.startswith("file:"):
        return "a SQLite URI (file:...) is not taken; give the file's plain path"
    if "?" in t or "#" in t:
        return "a '?' or '#' in the path would be read as URL options; give a path without them"
    if "\0" in t:
        return "a NUL character in the path"
    p = Path(t).expanduser()
    try:
        if p.exists() and not p.is_file():
            return "is a folder, not a SQLite file" if p.is_dir() else "is not a regular file (a FIFO or device?)"
    except OSError as exc:
        return f"cannot be looked at: {exc.strerror or exc}"
    return ""


def shown(target: str | os.PathLike[str] | None) -> str:
    """The history's place for people (a PostgreSQL password masked)."""
    if target is None:
        return str(default_history_path())
    t = str(target)
    if is_postgres(t):
        return sa.engine.make_url(resolve_target(t)).render_as_string(hide_password=True).replace("+psycopg", "")
    return t


def _sqlite_engine(url: str) -> Engine:
    path = Path(url[len("sqlite:///") :])
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        why = exc.strerror or exc
        raise HistoryUnavailableError(f"cannot create the history's folder {path.parent}: {why}") from None
    engine = sa.create_engine(url, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_S})

    @sa.event.listens_for(engine, "connect")
    def _connect(dbapi_conn: Any, record: Any) -> None:
        dbapi_conn.isolation_level = None  # the transactions are ours (BEGIN IMMEDIATE below)
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA foreign_keys = ON")
        cur.execute(f"PRAGMA busy_timeout = {int(SQLITE_BUSY_TIMEOUT_S * 1000)}")
        cur.execute("PRAGMA journal_mode = WAL")  # readers do not block the writer
        cur.close()

    @sa.event.listens_for(engine, "begin")
    def _begin(conn: Connection) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE")  # the write lock now, not at the first write

    return engine


_ROW_FIELDS = tuple(f.name for f in fields(SessionEntry) if f.name != "corrections")
"""The entry's fields a session row holds, a column each (its corrections have a table of their own)."""


def _or_none(convert: Callable[[Any], Any]) -> Callable[[Any], Any]:
    return lambda v: None if v is None else convert(v)


_TO_ROW: dict[str, Callable[[Any], Any]] = {
    **dict.fromkeys(("identity", "site", "review_reasons"), json.dumps),
    **dict.fromkeys(("pose_up_b", "written"), _or_none(json.dumps)),  # None: NULL
}
"""How an entry's field becomes its column where it is not the same value: JSON text."""
_FROM_ROW: dict[str, Callable[[Any], Any]] = {
    **dict.fromkeys(("identity", "site", "review_reasons"), json.loads),
    **dict.fromkeys(("pose_up_b", "written"), _or_none(json.loads)),
    "started_s": float,
}
"""How a column becomes its entry's field: :data:`_TO_ROW` undone."""


def _converted(obj: Any, how: dict[str, Callable[[Any], Any]]) -> dict[str, Any]:
    """The :data:`_ROW_FIELDS` of ``obj`` (an entry or a row), each converted as ``how`` says."""
    return {name: how[name](getattr(obj, name)) if name in how else getattr(obj, name) for name in _ROW_FIELDS}


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


@dataclass(frozen=True)
class BlockSummary:
    """One block in the history: its serial, name, how many sessions, when, how they ended."""

    serial: str | None
    name: str
    sessions: int
    written: int
    first_utc: str
    last_utc: str
    last_status: str


class HistoryStore:
    """An open history (the schema brought to :data:`schema.SCHEMA_VERSION` on opening).

    Raises:
        HistoryUnavailableError: the database cannot be reached, created or migrated.
        UsageError: ``target`` is neither a SQLite file's path nor a postgresql:// URL.
    """

    def __init__(self, target: str | os.PathLike[str] | None = None, *, migrate: bool = True) -> None:
        self.target = shown(target)
        url = resolve_target(target)
        try:
            if url.startswith("sqlite"):
                self.engine = _sqlite_engine(url)
            else:
                self.engine = sa.create_engine(
                    url, connect_args={"connect_timeout": CONNECT_TIMEOUT_S}, pool_pre_ping=True
                )
        except ModuleNotFoundError as exc:
            raise HistoryUnavailableError(
                f"a PostgreSQL history needs psycopg ({exc}): pip install 'sinsbench[postgres]'"
            ) from None
        if migrate:
            self._guard(self._migrate)

    def _guard(self, fn: Any, *a: Any) -> Any:
        try:
            return fn(*a)
        except schema.SchemaTooNewError as exc:
            raise HistoryUnavailableError(f"history {self.target}: {exc}") from None
        except (sa.exc.OperationalError, sa.exc.InterfaceError, sa.exc.DatabaseError, OSError) as exc:
            why = str(getattr(exc, "orig", None) or exc).strip().splitlines()
            raise HistoryUnavailableError(f"history {self.target}: {why[0] if why else type(exc).__name__}") from None

    def _migrate(self) -> list[int]:
        with self.engine.begin() as conn:
            return schema.migrate(conn, _utc_now())

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> HistoryStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- writing ---------------------------------------------------------------------------
    def add(self, entry: SessionEntry) -> bool:
        """Store one session in one transaction; False when its digest is already stored."""
        return bool(self._guard(self._add, entry))

    def _add(self, entry: SessionEntry) -> bool:
        s = schema.sessions
        try:
            with self.engine.begin() as conn:
                if conn.execute(sa.select(s.c.id).where(s.c.digest == entry.digest)).first() is not None:
                    return False
                sid = self._insert_session(conn, entry)
                self._insert_corrections(conn, sid, entry.corrections)
            return True
        except sa.exc.IntegrityError:
            # another bench stored the same record between our look and our insert: one row
            with self.engine.connect() as conn:
                if conn.execute(sa.select(s.c.id).where(s.c.digest == entry.digest)).first() is not None:
                    return False
            raise

    def _insert_session(self, conn: Connection, e: SessionEntry) -> int:
        values = _converted(e, _TO_ROW) | {"coefficient_crc": e.coefficient_crc, "stored_utc": _utc_now()}
        r = conn.execute(sa.insert(schema.sessions).values(**values))
        pk = r.inserted_primary_key
        assert pk is not None
        return int(pk[0])

    def _insert_corrections(self, conn: Connection, session_id: int, cs: Iterable[Correction]) -> None:
        rows = [
            {
                "session_id": session_id,
                "kind": c.kind,
                "axis": c.axis,
                "value_si": c.value,
                "sigma_si": c.sigma,
                "observable": c.observable,
                "to_write_si": c.to_write,
            }
            for c in cs
        ]
        if rows:
            conn.execute(sa.insert(schema.corrections), rows)

    # --- reading ---------------------------------------------------------------------------
    def blocks(self) -> list[BlockSummary]:
        """Every block with sessions, by serial (sessions with no serial last)."""
        return list(self._guard(self._blocks))

    def _blocks(self) -> list[BlockSummary]:
        s = schema.sessions
        q = sa.select(s.c.serial, s.c.started_utc, s.c.status, s.c.identity).order_by(s.c.started_s, s.c.id)
        by: dict[str | None, list[Any]] = {}
        with self.engine.connect() as conn:
            for row in conn.execute(q):
                by.setdefault(row.serial, []).append(row)
        out = []
        for serial, rows in by.items():
            name = str(json.loads(rows[-1].identity or "{}").get("name", "?"))
            out.append(
                BlockSummary(
                    serial,
                    name,
                    len(rows),
                    sum(r.status == "written" for r in rows),
                    rows[0].started_utc,
                    rows[-1].started_utc,
                    rows[-1].status,
                )
            )
        return sorted(out, key=lambda b: (b.serial is None, _serial_key(b.serial)))

    def sessions(self, serial: str | None) -> list[SessionEntry]:
        """A block's sessions, oldest first (``None``: the sessions that never read a serial)."""
        return list(self._guard(self._sessions, serial))

    def count(self) -> int:
        """How many sessions the history holds."""
        return int(self._guard(self._count))

    def _count(self) -> int:
        with self.engine.connect() as conn:
            return int(conn.execute(sa.select(sa.func.count()).select_from(schema.sessions)).scalar() or 0)

    def _sessions(self, serial: str | None) -> list[SessionEntry]:
        s, c = schema.sessions, schema.corrections
        cond = s.c.serial.is_(None) if serial is None else s.c.serial == serial
        with self.engine.connect() as conn:
            rows = conn.execute(sa.select(s).where(cond).order_by(s.c.started_s, s.c.id)).all()
            ids = [r.id for r in rows]
            corr: dict[int, list[Correction]] = {}
            if ids:
                q = sa.select(c).where(c.c.session_id.in_(ids)).order_by(c.c.session_id, c.c.kind, c.c.axis)
                for r in conn.execute(q):
                    corr.setdefault(r.session_id, []).append(
                        Correction(r.kind, int(r.axis), float(r.value_si), float(r.sigma_si), bool(r.observable),
                                   None if r.to_write_si is None else float(r.to_write_si))
                    )
        return [SessionEntry(**_converted(r, _FROM_ROW), corrections=tuple(corr.get(r.id, []))) for r in rows]

    def schema_version(self) -> int:
        def v() -> int:
            with self.engine.connect() as conn:
                return schema.current_version(conn)

        return int(self._guard(v))


def _serial_key(serial: str | None) -> tuple[int, int, str]:
    s = serial or ""
    return (0, int(s), "") if s.isdigit() else (1, 0, s)
