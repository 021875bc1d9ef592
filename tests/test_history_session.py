"""The history in real sessions (``sinsbench demo`` on the virtual block over a python-can
virtual bus): the sessions accumulate in the virtual blocks' history (XDG_DATA_HOME), never in the
user's fleet history, marked virtual; ``history --virtual SERIAL`` shows them and plots them, a
block whose Y gyro jumped by 10 σ is a NO-GO naming the figure, the same block without the jump is
written, and a history that cannot be reached blocks nothing."""

from __future__ import annotations

import dataclasses
import json
import re
import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from sinsbench.cli import main
from sinsbench.core.units import DEG_PER_H
from sinsbench.files.resources import profiles_dir
from sinsbench.history.entry import entry_from_record
from sinsbench.history.hook import virtual_history_path
from sinsbench.history.store import HistoryStore, default_history_path

from .conftest import short_settle_args

# One worker (--dist loadgroup): the module's `fleet` (three demo sessions) is built once, not once per xdist worker.
pytestmark = pytest.mark.xdist_group("history-fleet")

SHORT = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]
DAY = 86400.0
SCATTER = (0.5, -0.8, 0.3)
"""Three earlier sessions of the block about the first demo's estimates, in their own σ."""


@dataclasses.dataclass
class Fleet:
    xdg: Path
    records: list[Path]
    results: list[dict[str, Any]]
    codes: list[int]
    jump_deg_h: float


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    """The virtual block's life: a first demo session; three earlier sessions put in its history
    (a month apart, about the first one's estimates); a session of the same block whose Y gyro
    drifted 10 σ more; then the same block as at first again."""
    root = tmp_path_factory.mktemp("fleet")
    xdg = root / "xdg"
    cap = _Capture(short_settle_args(root))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_DATA_HOME", str(xdg))
        recs = [root / "first", root / "jumped", root / "again"]
        code0, first = cap.demo(recs[0])
        e = entry_from_record(recs[0])
        with HistoryStore(virtual_history_path()) as store:
            for i, k in enumerate(SCATTER):
                earlier = tuple(dataclasses.replace(c, value=c.value + k * c.sigma) for c in e.corrections)
                t = e.started_s - (3 - i) * 30 * DAY
                when = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))
                store.add(
                    dataclasses.replace(
                        e, digest=f"earlier-{i}".ljust(64, "0"), started_s=t, started_utc=when, corrections=earlier
                    )
                )
        sigma_y = first["corrections"]["g_b"]["sigma_rad_s"][1]
        jump = 10.0 * sigma_y / DEG_PER_H
        text = (profiles_dir() / "scenarios" / "quiet.toml").read_text()
        drifted = re.sub(
            r"gyro_bias_deg_h = \[1\.2, -1\.8, 0\.9\]", f"gyro_bias_deg_h = [1.2, {-1.8 - jump:.6f}, 0.9]", text
        )
        assert drifted != text
        sc = root / "quiet-jumped.toml"
        sc.write_text(drifted)
        code1, jumped = cap.demo(recs[1], "--scenario", str(sc))
        code2, again = cap.demo(recs[2])
    yield Fleet(xdg, recs, [first, jumped, again], [code0, code1, code2], jump)


class _Capture:
    """Runs ``main`` with stdout captured (a module fixture has no capsys); ``args`` are added to
    every demo (the short settle's ``--profile``: the history's point is the stages' estimates)."""

    def __init__(self, args: list[str]) -> None:
        self.args = args

    def demo(self, record: Path, *extra: str) -> tuple[int, dict[str, Any]]:
        import contextlib
        import io

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            argv = ["--yes", "--json", "--stages", "1", *SHORT, *self.args, "--record", str(record), *extra]
            code = main(["demo", *argv])
        return code, json.loads(buf.getvalue().strip().splitlines()[-1])


@pytest.mark.slow
def test_demo_sessions_stay_out_of_the_fleet_history(fleet: Fleet, monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("XDG_DATA_HOME", str(fleet.xdg))
    assert all(r["history"]["stored"] for r in fleet.results)  # three demos, each stored...
    assert not default_history_path().exists()  # ...but not in the user's fleet history
    assert main(["history", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["blocks"] == []
    assert main(["history", "import", *map(str, fleet.records)]) == 0  # an import routes them aside too
    assert "virtual blocks' history" in capsys.readouterr().out
    with HistoryStore() as fleet_store:
        assert fleet_store.count() == 0
    assert main(["history", "--virtual", "--json"]) == 0
    (block,) = json.loads(capsys.readouterr().out)["blocks"]
    assert block["serial"] == "1" and block["sessions"] == 6 and block["written"] == 5  # the jump wrote nothing
    assert main(["history", "--virtual", "1", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    by_digest = {s["digest"]: s for s in got["sessions"]}
    for rec, res in zip(fleet.records, fleet.results, strict=True):
        s = by_digest[entry_from_record(rec).digest]
        assert s["status"] == res["status"] and s["record_path"] == str(rec.resolve()) and s["virtual"]
        g = {c["name"]: c for c in s["corrections"]}["g_b Y"]
        assert g["value_si"] == res["corrections"]["g_b"]["value_rad_s"][1]
        assert g["sigma_si"] == res["corrections"]["g_b"]["sigma_rad_s"][1]
    assert got["trends"]["g_b Y"]["sessions"] == 5 and got["trends"]["g_b Y"]["linear"]  # over three months
    assert main(["history", "--virtual", "1"]) == 0
    table = capsys.readouterr().out
    assert "serial 1: 6 sessions" in table and "no-go (virtual)" in table and "trend per correction" in table
    assert main(["history", "--virtual", "1", "--csv"]) == 0
    assert len(capsys.readouterr().out.strip().splitlines()) == 1 + 6 * 6
    assert main(["history", "--virtual", "--history", "x.sqlite"]) == 2


@pytest.mark.slow
def test_a_block_whose_y_gyro_jumped_10_sigma_is_a_no_go(fleet: Fleet) -> None:
    code, res = fleet.codes[1], fleet.results[1]
    assert code == 5 and res["status"] == "no-go" and res["written"] is None
    finding = res["history"]["finding"]
    assert [j["name"] for j in finding["jumps"]] == ["g_b Y"] and finding["no_go"]
    (why,) = [r for r in res["review"]["reasons"] if "trend" in r]
    z = finding["jumps"][0]["z"]
    assert abs(z) > 5.0
    assert why.startswith(f"g_b Y is {abs(z):.1f} σ from this block's trend: damaged or swapped block?")
    # the estimate saw the jump the simulator injected (within its own 4σ)
    est = res["corrections"]["g_b"]["value_rad_s"][1] - fleet.results[0]["corrections"]["g_b"]["value_rad_s"][1]
    assert abs(est / DEG_PER_H + fleet.jump_deg_h) < 4 * 1.5 * fleet.jump_deg_h / 10
    events = [json.loads(x) for x in (fleet.records[1] / "events.jsonl").read_text().splitlines()]
    assert any(ev["event"] == "history" and ev["no_go"] for ev in events)
    assert main(["replay", str(fleet.records[1])]) == 0  # the record, its history event in it, still verifies


@pytest.mark.slow
def test_the_same_block_without_the_jump_is_written(fleet: Fleet) -> None:
    assert fleet.codes[0] == 0 and fleet.codes[2] == 0
    res = fleet.results[2]
    assert res["status"] == "written" and res["written"]["verified"]
    finding = res["history"]["finding"]
    assert not finding["jumps"] and "g_b Y" in finding["predictions_si"] and finding["sessions"] == 4
    first = fleet.results[0]
    assert not first["history"]["finding"]["predictions_si"] and "from 3 on" in first["history"]["finding"]["note"]


@pytest.mark.slow
def test_history_plot_draws_the_block(fleet: Fleet, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    png = tmp_path / "drift.png"
    h = str(fleet.xdg / "sinsbench" / "virtual-history.sqlite")
    assert main(["history", "1", "--plot", str(png), "--history", h]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert f"plot: {png}" in capsys.readouterr().out


@pytest.mark.slow
def test_history_plot_without_matplotlib_says_how(fleet: Fleet, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib: ModuleNotFoundError
    h = str(fleet.xdg / "sinsbench" / "virtual-history.sqlite")
    assert main(["history", "1", "--plot", str(tmp_path / "x.png"), "--history", h]) == 3
    assert "pip install 'sinsbench[plots]'" in capsys.readouterr().err and not (tmp_path / "x.png").exists()


def test_history_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    h = str(tmp_path / "h.sqlite")
    assert main(["history", "--history", h]) == 0
    assert "holds no sessions yet" in capsys.readouterr().out
    assert main(["history", "42", "--history", h]) == 2
    assert "no block of serial 42" in capsys.readouterr().err
    assert main(["history", "import", "--history", h]) == 2
    assert main(["history", "--plot", "x.png", "--history", h]) == 2
    assert main(["history", "--history", "mysql://x/y"]) == 2
    assert "a SQLite file path or a postgresql:// URL" in capsys.readouterr().err
    assert main(["demo", "--yes", "--record", str(tmp_path / "r"), "--history", "mysql://x/y"]) == 2
    assert "--history mysql://x/y" in capsys.readouterr().err and not (tmp_path / "r").exists()


@pytest.mark.slow
def test_an_unreachable_history_never_blocks_a_session(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))  # bound, not listening: connections are refused
        url = f"postgresql://nobody@127.0.0.1:{s.getsockname()[1]}/fleet"
        rec = tmp_path / "r"
        argv = ["--yes", "--stages", "1", *SHORT, *short_settle_args(tmp_path), "--record", str(rec)]
        code = main(["demo", *argv, "--history", url])
    out = capsys.readouterr().out
    assert code == 0 and (rec / "result.json").is_file()
    said = [ln for ln in out.splitlines() if ln.startswith("history:")]
    assert len(said) == 1 and "not used, the session goes on without it" in said[0], out
    assert f"sinsbench history import {rec}" in out.replace("\n", "")
    h = str(tmp_path / "later.sqlite")  # imported later
    assert main(["history", "import", str(rec), "--history", h]) == 0
    with HistoryStore(h) as store:
        assert [x.status for x in store.sessions("1")] == ["written"]


@pytest.mark.slow
def test_the_live_view_shows_the_blocks_trend_beside_the_estimate(fleet: Fleet) -> None:
    from rich.console import Console

    from sinsbench.console import render
    from sinsbench.files.device_profile import load_profile
    from sinsbench.history.hook import SessionHistory
    from sinsbench.session.runner import LiveView

    h = SessionHistory(str(fleet.xdg / "sinsbench" / "virtual-history.sqlite"), load_profile(), None)
    predicted = h.predicted("1")
    assert set(predicted) == {"f_b X", "g_b X", "g_b Y", "g_b Z"}  # the axes the X-up block observed
    v = LiveView(history_predicted=predicted)
    con = Console(width=160, record=True)
    con.print(render(v))
    text = con.export_text()
    value, sigma = predicted["g_b Y"]
    assert "this block's trend" in text and f"{value / DEG_PER_H:+.4f} ± {sigma / DEG_PER_H:.4f} °/h" in text
    con = Console(width=160, record=True)
    con.print(render(LiveView()))
    assert "this block's trend" not in con.export_text()  # no history, no column
