"""The fleet history's store, the same suite against SQLite and a real PostgreSQL server: a real
session record stored and read back, idempotent import, two writers at once, a writer killed
mid-store, the schema's upgrade from v1, and a history that cannot be reached."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import sqlalchemy as sa

from sinsbench.cli import main
from sinsbench.history import schema
from sinsbench.history.entry import SessionEntry, entry_from_record, record_digest
from sinsbench.history.store import HistoryStore, HistoryUnavailableError, default_history_path
from tests import history_pg

# One worker (--dist loadgroup): the module's PostgreSQL server and demo record are made once,
# not once per xdist worker.
pytestmark = pytest.mark.xdist_group("history-store")

ROOT = Path(__file__).resolve().parent.parent
SHORT = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]


@pytest.fixture(scope="module")
def pg() -> Iterator[tuple[history_pg.PgServer | None, str]]:
    """A real PostgreSQL server on loopback for this module, or (None, why it cannot start)."""
    server, why = history_pg.start()
    try:
        yield server, why
    finally:
        if server is not None:
            server.stop()


_db_counter = iter(range(10_000))


@pytest.fixture(params=["sqlite", "postgresql"])
def target(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A fresh, empty history on each backend."""
    if request.param == "sqlite":
        return str(tmp_path / "history.sqlite")
    server, why = request.getfixturevalue("pg")
    if server is None:
        pytest.skip(f"PostgreSQL could not start here: {why}")
    return str(server.database(f"h{next(_db_counter)}"))


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One real demo session's record folder (the virtual block over a python-can virtual bus)."""
    folder = tmp_path_factory.mktemp("rec") / "r"
    assert main(["demo", "--yes", "--stages", "1", *SHORT, "--record", str(folder), "--history", "off"]) == 0
    return folder


def _variants(e: SessionEntry, n: int, tag: str) -> list[SessionEntry]:
    """``n`` distinct sessions of the block (own digests, a day apart)."""
    return [
        dataclasses.replace(e, digest=f"{tag}-{i:04d}".ljust(64, "0"), started_s=e.started_s - 86400.0 * (n - i))
        for i in range(n)
    ]


@pytest.mark.slow
def test_a_real_record_is_stored_whole_and_read_back(target: str, record: Path) -> None:
    e = entry_from_record(record)
    result = json.loads((record / "result.json").read_text())
    assert e.serial == str(result["block"]["serial"]) and e.status == "written" and e.review_go is True
    assert e.digest == record_digest(record) and len(e.corrections) == 6
    with HistoryStore(target) as store:
        assert store.schema_version() == schema.SCHEMA_VERSION
        assert store.add(e) is True
        (back,) = store.sessions(e.serial)
    assert back == dataclasses.replace(e)  # every field, the corrections included
    g = result["corrections"]["g_b"]
    yc = back.correction("g_b", 1)
    assert yc is not None
    assert (yc.value, yc.sigma, yc.observable) == (g["value_rad_s"][1], g["sigma_rad_s"][1], g["observable"][1])
    assert back.written is not None and back.written["verified"] is True and back.block_holds_set == "new"


@pytest.mark.slow
def test_import_is_idempotent_by_digest(
    target: str, record: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    moved = tmp_path / "copied-elsewhere"
    subprocess.run(["cp", "-r", str(record), str(moved)], check=True)
    assert main(["history", "import", str(record), "--history", target, "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert [r["stored"] for r in first["records"]] == [True]
    assert main(["history", "import", str(record), str(moved), "--history", target, "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert [r["stored"] for r in again["records"]] == [False, False] and again["history_sessions"] == 1
    assert main(["history", "import", str(record.parent), "--history", target, "--json"]) == 0  # a folder of records
    assert [r["record"] for r in json.loads(capsys.readouterr().out)["records"]] == [str(record)]
    assert main(["history", "--csv", "--history", target]) == 0
    head, row = capsys.readouterr().out.strip().splitlines()
    assert head.startswith("serial,name,sessions,written") and row.startswith("1,SINS-R1,1,1,")
    with HistoryStore(target) as store:
        assert store.count() == 1


def test_an_unreadable_record_is_refused_by_name(
    target: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "cut"
    bad.mkdir()
    (bad / "events.jsonl").write_text('{"event": "identify"}\n')
    assert main(["history", "import", str(bad), "--history", target]) == 3
    assert "result.json: missing" in capsys.readouterr().err


@pytest.mark.slow
def test_two_writers_at_once_lose_nothing(target: str, record: Path) -> None:
    e = entry_from_record(record)
    batches = [_variants(e, 12, f"w{k}") for k in range(4)]
    with HistoryStore(target) as s0:
        assert s0.count() == 0
    errors: list[BaseException] = []
    start = threading.Barrier(len(batches) + 1)

    def writer(batch: list[SessionEntry]) -> None:
        try:
            with HistoryStore(target) as store:  # its own engine and connections: a bench of its own
                start.wait(timeout=60)
                for x in batch:
                    assert store.add(x) is True
                    assert store.add(batch[0]) is False  # the same record again, meanwhile: no second row
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(b,)) for b in batches]
    for t in threads:
        t.start()
    start.wait(timeout=60)
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    with HistoryStore(target) as store:
        got = store.sessions(e.serial)
    assert len(got) == 48 and {x.digest for x in got} == {x.digest for b in batches for x in b}
    assert all(len(x.corrections) == 6 for x in got)


_WRITER = """
import dataclasses, sys
from sinsbench.history.entry import entry_from_record
from sinsbench.history.store import HistoryStore
target, record, tag, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
e = entry_from_record(record)
with HistoryStore(target) as store:
    for i in range(n):
        store.add(dataclasses.replace(e, digest=f"{tag}-{i:04d}".ljust(64, "0"), started_s=e.started_s + i))
"""


@pytest.mark.slow
def test_two_processes_storing_at_once_lose_nothing(target: str, record: Path) -> None:
    procs = [
        subprocess.Popen([sys.executable, "-c", _WRITER, target, str(record), f"p{k}", "15"], cwd=ROOT,
                         stderr=subprocess.PIPE, text=True)
        for k in range(2)
    ]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    with HistoryStore(target) as store:
        assert store.count() == 30
        assert all(len(x.corrections) == 6 for x in store.sessions(entry_from_record(record).serial))


_KILLED = """
import os, signal, sys
from sinsbench.history.entry import entry_from_record
from sinsbench.history.store import HistoryStore

class Dies(HistoryStore):
    def _insert_corrections(self, conn, session_id, cs):
        super()._insert_corrections(conn, session_id, list(cs)[:2])  # part of it is in the transaction
        print("killed", flush=True)
        os.kill(os.getpid(), signal.SIGKILL)  # the process dies mid-store, the transaction open

Dies(sys.argv[1]).add(entry_from_record(sys.argv[2]))
"""


@pytest.mark.slow
def test_a_writer_killed_mid_store_leaves_no_partial_row(target: str, record: Path) -> None:
    p = subprocess.run([sys.executable, "-c", _KILLED, target, str(record)], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == -9 and "killed" in p.stdout, p.stderr
    with HistoryStore(target) as store:
        assert store.count() == 0
        with store.engine.connect() as conn:
            assert conn.execute(sa.select(sa.func.count()).select_from(schema.corrections)).scalar() == 0
        assert store.add(entry_from_record(record)) is True  # and the history goes on as before
        assert len(store.sessions(entry_from_record(record).serial)[0].corrections) == 6


@pytest.mark.slow
def test_the_schema_upgrades_from_v1(target: str, record: Path) -> None:
    store = HistoryStore(target, migrate=False)  # the engine only (SQLite's locking as always)
    v1_row = {
        "digest": "a" * 64, "serial": "77", "started_utc": "2026-01-02T03:04:05Z", "started_s": 1767323045.0,
        "status": "written", "message": "ok", "estimator": "batch",
        "identity": json.dumps({"serial": 77, "coefficient_crc": 123}),
        "coefficient_crc": 123, "site": "{}", "review_go": True, "review_reasons": "[]", "record_path": "/r",
        "stored_utc": "2026-01-02T03:05:00Z",
    }
    with store.engine.begin() as conn:
        assert schema.migrate(conn, "2026-01-01T00:00:00Z", upto=1) == [1]
        assert schema.current_version(conn) == 1
        cols = {c["name"] for c in sa.inspect(conn).get_columns("sessions")}
        assert "temperature_c" not in cols
        conn.execute(sa.text("INSERT INTO sessions (" + ", ".join(v1_row) + ") VALUES ("
                             + ", ".join(f":{k}" for k in v1_row) + ")"), v1_row)
    store.close()
    with HistoryStore(target) as up:  # opening it upgrades it
        assert up.schema_version() == 2
        (old,) = up.sessions("77")
        assert old.temperature_c is None and old.coefficient_crc == 123 and old.corrections == ()
        assert up.add(entry_from_record(record)) is True
        with up.engine.connect() as conn:
            versions = conn.execute(sa.select(schema.schema_version.c.version)).scalars().all()
        assert sorted(versions) == [1, 2]


def test_a_newer_schema_is_refused_naming_the_versions(target: str) -> None:
    with HistoryStore(target) as store, store.engine.begin() as conn:
        conn.execute(sa.insert(schema.schema_version).values(version=99, applied_utc="2099-01-01T00:00:00Z"))
    with pytest.raises(HistoryUnavailableError, match=r"version 99, newer than this sinsbench knows \(2\)"):
        HistoryStore(target)


def test_the_default_history_is_under_xdg_data_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert default_history_path() == tmp_path / "xdg" / "sinsbench" / "history.sqlite"
    monkeypatch.delenv("XDG_DATA_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_history_path() == tmp_path / "home" / ".local" / "share" / "sinsbench" / "history.sqlite"


def test_an_unreachable_history_is_a_clear_error() -> None:
    with socket_closed_port() as port:
        with pytest.raises(HistoryUnavailableError, match=rf"history postgresql://nobody@127.0.0.1:{port}/x: "):
            HistoryStore(f"postgresql://nobody@127.0.0.1:{port}/x")


class socket_closed_port:  # noqa: N801
    """A loopback port nothing listens on (bound, not listening, for the test's duration)."""

    def __enter__(self) -> int:
        import socket

        self.s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.s.bind(("127.0.0.1", 0))
        return int(self.s.getsockname()[1])

    def __exit__(self, *exc: object) -> None:
        self.s.close()
