"""``sinsbench history import`` into the default fleet history, in one pass over the folders named:
a real block's record goes to the fleet's history, a virtual block's beside it into the virtual
blocks' (never the fleet's), an unreadable one is refused by name; the rows come in the folders'
order, and the exit code says a record was refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from sinsbench.cli import main
from sinsbench.errors import EXIT_CONFIG
from sinsbench.history.hook import virtual_history_path
from sinsbench.history.store import HistoryStore, default_history_path

SHORT = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]


@pytest.mark.slow
def test_one_import_routes_each_record_to_its_history_in_the_folders_order(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    demo = tmp_path / "demo"
    assert main(["demo", "--yes", "--stages", "1", *SHORT, "--record", str(demo), "--history", "off"]) == 0
    real = tmp_path / "bench"  # the same session as a real block's record (as a bench's would say it)
    shutil.copytree(demo, real)
    meta = json.loads((real / "meta.json").read_text())
    assert meta["virtual_block"]
    (real / "meta.json").write_text(json.dumps({**meta, "virtual_block": False}))
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "events.jsonl").write_text('{"event": "identify"}\n')
    capsys.readouterr()
    assert main(["history", "import", str(demo), str(cut), str(real), "--json"]) == EXIT_CONFIG
    rows = json.loads(capsys.readouterr().out)["records"]
    assert [r["record"] for r in rows] == [str(demo), str(cut), str(real)]
    assert [r["stored"] for r in rows] == [True, False, True]
    assert [r.get("virtual", False) for r in rows] == [True, False, False] and "result.json" in rows[1]["error"]
    with HistoryStore(default_history_path()) as fleet, HistoryStore(virtual_history_path()) as virtual:
        assert [e.record_path for e in fleet.sessions(rows[2]["serial"])] == [str(real.resolve())]
        assert [e.record_path for e in virtual.sessions(rows[0]["serial"])] == [str(demo.resolve())]
    assert main(["history", "import", str(real), str(demo)]) == 0  # again: both already there, each where it is
    out = capsys.readouterr().out
    assert "already in the history" in out and "already in the virtual blocks' history" in out
    assert "0 stored, 2 already there, 0 refused; the history holds 1 sessions" in out
    virtual_history_path().write_bytes(b"not a database")  # the virtual blocks' history broken ...
    fleet_path = default_history_path()
    fleet_path.unlink()
    capsys.readouterr()
    assert main(["history", "import", str(demo), str(real), "--json"]) == EXIT_CONFIG
    rows = json.loads(capsys.readouterr().out)["records"]
    assert [r["stored"] for r in rows] == [False, True]  # ... refuses the demo's record, and the real one is stored
    assert rows[0]["virtual"] and "error" in rows[0]
    with HistoryStore(fleet_path) as fleet:
        assert [e.record_path for e in fleet.sessions(rows[1]["serial"])] == [str(real.resolve())]
