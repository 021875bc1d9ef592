"""The console without a terminal (a pipe, a log, a CI job): one plain line per phase and stage as
it happens, on the block's clock, in the order of the record's events; the final screen on a line
of its own; at 80 columns every value of the final screen whole. One demo through a real pipe is
shared by the tests."""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console

from sinsbench.console import ConsoleUI, _human, event_line, redraws
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.session.runner import Session
from sinsbench.session.view import LiveView
from sinsbench.sim.scenarios import load_scenario

from .conftest import open_link, short_settle_profile
from .test_session import SHORT

LINE = re.compile(r"^T-\s*(?:(\d+\.\d) s|—)\s{2,}(\S.*?)(?:\s{2}(.*))?$")
"""A plain line: the block's clock (T-minus, s; — before it is known), what the step is, what it found."""


class Piped:
    """A demo run with its stdout a pipe: the lines as read, the record's events and result."""

    def __init__(self, folder: Path) -> None:
        env = {**os.environ, "COLUMNS": "80"}
        env.pop("FORCE_COLOR", None)
        env.pop("TTY_COMPATIBLE", None)
        cmd = [sys.executable, "-m", "sinsbench.cli", "demo", "--yes", "--history", "off", "--record", str(folder)]
        err = folder.with_name("stderr.txt")
        with err.open("w") as err_file:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err_file, text=True, env=env)
            assert proc.stdout is not None
            self.lines = [ln.rstrip("\n") for ln in proc.stdout]  # line by line, as the pipe gives them
            self.rc = proc.wait()
        self.stderr = err.read_text()
        events = (folder / "events.jsonl").read_text().splitlines()
        self.events: list[dict[str, Any]] = [json.loads(ln) for ln in events]
        self.result: dict[str, Any] = json.loads((folder / "result.json").read_text())

    def plain(self) -> list[tuple[str | None, str, str]]:
        """The plain lines: (T-minus text or None, step, what it says)."""
        out = []
        for ln in self.lines:
            m = LINE.match(ln)
            if m:
                out.append((m.group(1), m.group(2), m.group(3) or ""))
        return out

    def final_screen(self) -> list[str]:
        """The lines from the final screen's first (the header panel's top) to its last border."""
        start = next(i for i, ln in enumerate(self.lines) if ln.startswith("╭"))
        end = max(i for i, ln in enumerate(self.lines) if ln.startswith("╰"))
        return self.lines[start : end + 1]


pytestmark = pytest.mark.xdist_group("console-piped")  # one worker runs the module's demo once


@pytest.fixture(scope="module")
def piped(tmp_path_factory: pytest.TempPathFactory) -> Piped:
    return Piped(tmp_path_factory.mktemp("piped") / "rec")


@pytest.mark.slow
def test_a_piped_demo_prints_a_line_per_phase_in_the_order_of_the_record(piped: Piped) -> None:
    assert piped.rc == 0 and piped.result["status"] == "written", piped.stderr
    phases = [ev for ev in piped.events if ev["event"] == "phase"]
    names = {ev["phase"] for ev in phases}
    stages = max(int(ev["phase"].split()[1]) for ev in phases if ev["phase"].startswith("stage"))
    said = [step for _, step, _ in piped.plain() if step in names or re.fullmatch(r"stage \d+ of \d+", step)]
    expected = [ev["phase"] + (f" of {stages}" if ev["phase"].startswith("stage") else "") for ev in phases]
    assert said == expected  # every phase, once, in the record's order
    assert expected[:4] == ["identify", "stream", "settle", "align"] and expected[-2:] == ["review", "write"]


@pytest.mark.slow
def test_each_stage_line_says_the_block_clock_and_the_stage_estimate(piped: Piped) -> None:
    rate = piped.result["block"]["rate_hz"] if "rate_hz" in piped.result["block"] else 200
    stage_n = next(ev["samples"] for ev in piped.events if ev["event"] == "phase" and ev["phase"] == "stage 1")
    stage_s = stage_n / rate
    plain = piped.plain()
    stage_events = [ev for ev in piped.events if ev["event"] == "stage"]
    stages = len(stage_events)
    for ev in stage_events:
        k = ev["index"]
        start = next(p for p in plain if p[1] == f"stage {k} of {stages}")
        assert float(start[0] or "nan") == pytest.approx((stages - k + 1) * stage_s)  # T-minus at its start
        assert start[2] == f"{stage_s:g} s"
        done = next(p for p in plain if p[1] == f"stage {k} of {stages} done")
        assert float(done[0] or "nan") == pytest.approx((stages - k) * stage_s)
        f_b, f_sig = np.asarray(ev["f_b_m_s2"]) / MG, np.asarray(ev["f_sigma_m_s2"]) / MG
        g_b, g_sig = np.asarray(ev["g_b_rad_s"]) / DEG_PER_H, np.asarray(ev["g_sigma_rad_s"]) / DEG_PER_H
        assert f"f_b X {f_b[0]:+.4f} ± {f_sig[0]:.4f} mg" in done[2]  # X up: the accelerometer it observes
        assert "f_b Y" not in done[2]  # not observed by the pose: not said
        for i, ax in enumerate("XYZ"):  # surveyed azimuth: every gyro
            assert f"{ax} {g_b[i]:+.4f} ± {g_sig[i]:.4f}" in done[2]
        assert done[2].endswith("°/h")


@pytest.mark.slow
def test_the_final_screen_starts_on_a_line_of_its_own_after_the_last_phase_line(piped: Piped) -> None:
    screen_at = piped.lines.index(piped.final_screen()[0])
    assert piped.lines[screen_at].startswith("╭─")  # the panel's corner first on its line
    last_plain = max(i for i, ln in enumerate(piped.lines) if LINE.match(ln))
    assert last_plain == screen_at - 1 and LINE.match(piped.lines[last_plain])
    assert piped.lines[last_plain].endswith("outcome  written")  # nothing glued after it
    assert all(not LINE.match(ln) for ln in piped.lines[screen_at:])  # no phase line after the screen


@pytest.mark.slow
def test_at_80_columns_the_final_screen_holds_every_correction_whole(piped: Piped) -> None:
    screen = piped.final_screen()
    assert all(len(ln) <= 80 for ln in screen)
    assert not any("…" in ln for ln in screen)
    text = "\n".join(screen)
    rows = {ln.split("│")[1].strip(): ln for ln in screen if re.match(r"│ [fg]_b [XYZ] │", ln)}
    assert len(rows) == 6
    c = piped.result["corrections"]
    for kind, unit in (("f_b", "m_s2"), ("g_b", "rad_s")):
        scale, shown = (MG, "mg") if kind == "f_b" else (DEG_PER_H, "°/h")
        for i, ax in enumerate("XYZ"):
            row = rows[f"{kind} {ax}"]
            assert f"{c[kind][f'value_{unit}'][i] / scale:+.4f} {shown}" in row
            assert f"{c[kind][f'sigma_{unit}'][i] / scale:.4f} {shown}" in row
            assert _human(kind, c[kind][f"to_write_{unit}"][i]) in row
    assert "WRITTEN" in text


def test_a_line_says_the_block_clock_the_step_and_its_numbers() -> None:
    v = LiveView(phase="stage 2", stage=2, stages=3, rate_hz=200.0, phase_total=12_000, phase_done=0)
    v.align_samples = v.stage_samples = 12_000
    v.f_observable, v.g_observable = np.array([False, False, True]), np.array([True, False, True])
    ev = {"event": "phase", "phase": "stage 2", "message": "countdown stage 2 of 3", "samples": 12_000}
    assert event_line(ev, v) == "T- 120.0 s  stage 2 of 3  60 s"
    v.phase_done = 12_000
    stage = {
        "event": "stage",
        "index": 2,
        "f_b_m_s2": [0.0, 0.0, 0.05 * MG],
        "g_b_rad_s": [1.5 * DEG_PER_H, 0.0, -0.25 * DEG_PER_H],
        "f_sigma_m_s2": [1.0 * MG, 1.0 * MG, 0.004 * MG],
        "g_sigma_rad_s": [0.08 * DEG_PER_H, 1.0, 0.09 * DEG_PER_H],
    }
    assert event_line(stage, v) == (
        "T-  60.0 s  stage 2 of 3 done  f_b Z +0.0500 ± 0.0040 mg  g_b X +1.5000 ± 0.0800, Z -0.2500 ± 0.0900 °/h"
    )
    assert event_line({"event": "phase", "phase": "identify", "message": "reading"}, LiveView()) == (
        "T-     —    identify  reading"
    )
    assert event_line({"event": "scale-factors"}, v) is None


class _Noting(io.StringIO):
    """A console's file that notes, for every line written, what the session's view said then."""

    def __init__(self, view: Callable[[], LiveView]) -> None:
        super().__init__()
        self.view = view
        self.written: list[tuple[str, str, str | None]] = []  # (text, the view's phase, its outcome)

    def write(self, s: str) -> int:
        v = self.view()
        self.written.append((s, v.phase, v.status))
        return super().write(s)


@pytest.mark.slow
def test_each_phase_line_is_written_while_its_phase_runs(tmp_path: Path) -> None:
    """In process, on a real link: every phase line reaches the console's file while the view is in
    that phase and before the outcome is known; the final screen after it."""
    with open_link("can-virtual", start=False) as (_block, _server, link):
        s = Session(link, short_settle_profile(), load_scenario("quiet").spec.site, replace(SHORT, stages=2))
        out = _Noting(lambda: s.view)
        result = ConsoleUI(Console(file=out, width=80, color_system=None), "site").run(s)
    assert result.status == "written"
    lines = [(m, phase, status) for text, phase, status in out.written for m in [LINE.match(text.rstrip("\n"))] if m]
    steps = [m.group(2) for m, _, _ in lines]
    assert steps[:3] == ["identify", "identity", "stream"] and "stage 2 of 2 done" in steps
    for m, phase, status in lines:
        step = m.group(2)
        if step in ("identify", "stream", "settle", "align", "review", "write") or re.fullmatch(r"stage \d of 2", step):
            assert phase == step.replace(" of 2", "")  # said as it began, not after
        assert status is None or step == "outcome"  # before the outcome, but the outcome itself
    screen = next(i for i, (text, _, _) in enumerate(out.written) if "╭" in text)
    assert all(not LINE.match(text.rstrip("\n")) for text, _, _ in out.written[screen:])
    assert out.written[screen][2] == "written"  # the final screen, once the outcome is known


def test_only_a_console_that_can_be_redrawn_gets_the_live_view(monkeypatch: pytest.MonkeyPatch) -> None:
    """A pipe is plain; FORCE_COLOR (a CI log keeping colours) makes rich call it a terminal, but
    it still cannot be redrawn; a real pseudo-terminal, or TTY_COMPATIBLE=1, is live."""
    for name in ("FORCE_COLOR", "TTY_COMPATIBLE", "NO_COLOR"):
        monkeypatch.delenv(name, raising=False)
    assert not redraws(Console(file=io.StringIO()))
    monkeypatch.setenv("FORCE_COLOR", "1")
    forced = Console(file=io.StringIO())
    assert forced.is_terminal and not redraws(forced)
    monkeypatch.setenv("TTY_COMPATIBLE", "1")
    assert redraws(Console(file=io.StringIO()))
    monkeypatch.delenv("FORCE_COLOR")
    monkeypatch.delenv("TTY_COMPATIBLE")
    primary, secondary = os.openpty()
    with os.fdopen(secondary, "w") as tty:
        assert redraws(Console(file=tty))
    os.close(primary)


@pytest.mark.parametrize("width", [60, 80, 130])
def test_a_narrow_screen_wraps_the_final_table_at_its_spaces_and_cuts_no_value(width: int) -> None:
    """The final table with the block's trend and priors: at every width each value is whole on one
    line (no '…', no number split); below 80 the trend (an aside) is left out, not cut."""
    from rich.console import Console as RichConsole

    from sinsbench.console import render
    from sinsbench.core.coefficients import Corrections
    from sinsbench.session.review import Direction, Item, Review

    f, g = np.array([0.0312, -5e-7, 0.0551]) * MG, np.array([1.01, -11.0123, 0.9546]) * DEG_PER_H
    written = [f[0], -5.3e-9 * MG, f[2]]  # Y unobserved: a trace of the observed up
    items = [Item(f"f_b {a}", f[i], 0.004 * MG, i != 1, written[i], True) for i, a in enumerate("XYZ")]
    items += [Item(f"g_b {a}", g[i], 0.0775 * DEG_PER_H, True, g[i], True) for i, a in enumerate("XYZ")]
    v = LiveView(phase="done", stages=3, rate_hz=200.0, still=True, verdict="GO", status="written", message="written")
    v.running = Corrections(f, g)
    v.f_sigma, v.g_sigma = np.full(3, 0.004 * MG), np.full(3, 0.0775 * DEG_PER_H)
    v.history_predicted = {it.name: (it.value * 1.1, it.sigma * 3) for it in items}
    directions = [Direction("f_b", np.eye(3)[i], f[i], 0.004 * MG, True) for i in (0, 2)]
    directions += [Direction("g_b", np.eye(3)[i], g[i], 0.0775 * DEG_PER_H, True) for i in range(3)]
    con = RichConsole(record=True, width=width, file=io.StringIO(), color_system=None)
    con.print(render(v, "site", Review(True, items, [], Corrections(), directions), now=0.0, wall=0.0))
    lines = con.export_text().splitlines()
    assert all(len(ln) <= width for ln in lines) and not any("…" in ln for ln in lines)
    cells = [c.strip() for ln in lines if ln.startswith("│") for c in ln.split("│")]
    for it in items:
        scale = MG if it.name.startswith("f") else DEG_PER_H
        assert f"{it.value / scale:+.4f}" in " ".join(cells).split()  # each number whole, in one cell
        assert _human(it.name[:3], it.written).split()[0] in " ".join(cells).split()
    assert ("block's" in " ".join(lines)) == (width >= 80)  # the trend kept where it fits whole
