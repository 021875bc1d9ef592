"""The operator's live view and the confirmation: trouble shown as it happens, the
T-minus and the wall clock, pose checks in the settle, a NO-GO that is certain ends the countdown
early, the confirmation's content, timeout and terminal, through the real links."""

from __future__ import annotations

import contextlib
import io
import json
import os
import termios
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from sinsbench.cli import main
from sinsbench.console import ConsoleUI, render, site_text
from sinsbench.core.attitude import parse_axis
from sinsbench.core.coefficients import Corrections
from sinsbench.core.site import Site
from sinsbench.core.units import DEG, DEG_PER_H, MG
from sinsbench.files.device_profile import load_profile
from sinsbench.protocol.samples import STATUS_GYRO_FAULT
from sinsbench.session.review import Item, Review
from sinsbench.session.runner import ConfirmState, LiveView, Session
from sinsbench.sim.scenarios import load_scenario

from .conftest import open_link, short_settle_args, short_settle_profile, wait_until
from .test_session import SHORT, ZERO, run

IDENT = {"name": "SINS-R1", "serial": 7, "coefficient_revision": 3, "coefficient_crc": 0xABCD, "rate_hz": 200}


def text(v: LiveView, site: str = "", now: float | None = None, wall: float = 0.0) -> str:
    con = Console(record=True, width=130, file=open(os.devnull, "w"))
    con.print(render(v, site, now=now, wall=wall))
    out = con.export_text()
    con.file.close()
    return out


def header_style(v: LiveView, now: float | None = None) -> str:
    return str(render(v, now=now).renderables[0].border_style)


# --- the view, rendered from its states -----------------------------------------------------
def test_stillness_is_unknown_until_checked_and_the_view_starts_green() -> None:
    v = LiveView(phase="settle", identity=IDENT, rate_hz=200)
    out = text(v)
    assert "stillness not checked yet" in out and "still " not in out.replace("stillness", "")
    assert v.trouble() == [] and header_style(v) == "green"
    v.still = True
    assert "still" in text(v).replace("stillness", "") and "not checked" not in text(v)


def test_a_lost_sample_a_fault_and_motion_turn_the_view_red_with_the_reason() -> None:
    v = LiveView(phase="stage 1", stage=1, identity=IDENT, rate_hz=200, lost=5, lost_base=5, still=True)
    assert v.trouble() == [] and "TROUBLE" not in text(v)  # lost before this session's stream: not trouble
    v.lost = 6
    assert v.trouble() == ["1 samples lost"] and header_style(v) == "red"
    out = text(v)
    assert "TROUBLE" in out and "1 samples lost" in out and "lost 1" in out
    v.lost, v.fault_samples, v.status_word = 5, 3, STATUS_GYRO_FAULT
    out = text(v)
    assert "3 samples with a fault status bit" in out and "gyro channel fault" in out and header_style(v) == "red"
    v.fault_samples, v.status_word, v.still = 0, 0, False
    assert v.trouble() == ["the block is moving"] and "MOTION" in text(v)


def test_a_dead_link_says_no_data_instead_of_a_stale_rate() -> None:
    now = 1000.0
    v = LiveView(phase="stage 2", stage=2, identity=IDENT, rate_hz=200, measured_rate_hz=200.0, still=True)
    v.last_data_at, v.expect_data = now - 0.3, True
    assert "200.0 Hz" in text(v, now=now) and header_style(v, now) == "green"  # 0.3 s: still flowing
    out = text(v, now=now + 1.0)
    assert "NO DATA for 1.3 s" in out and "200.0 Hz" not in out and "no data for 1.3 s" in out
    assert header_style(v, now + 1.0) == "red"
    v.expect_data = False  # a phase that does not read the stream (write, review) is not a dead link
    assert "200.0 Hz" in text(v, now=now + 1.0) and v.trouble(now + 1.0) == []


def test_a_lost_heartbeat_is_shown_while_it_is_missing_and_after() -> None:
    v = LiveView(phase="align", identity=IDENT, rate_hz=200, still=True, heartbeat_missing=True, heartbeat_lost=1)
    out = text(v)
    assert "HEARTBEAT MISSING" in out and "CAN heartbeat missing" in out and header_style(v) == "red"
    v.heartbeat_missing = False
    assert v.trouble() == ["CAN heartbeat lost 1 times"] and "heartbeat lost 1×" in text(v)


def test_the_view_shows_t_minus_for_the_whole_countdown_and_the_wall_clock() -> None:
    v = LiveView(phase="settle", identity=IDENT, rate_hz=200, stages=3, align_samples=12000, stage_samples=12000)
    v.phase_total, v.phase_done = 1000, 400  # 3 s of the settle left
    assert v.t_minus_s == pytest.approx(3 + 60 + 180)
    out = text(v, wall=1_700_000_000.0)  # 2023-11-14 22:13:20 UTC
    assert "T- 243.0 s" in out and "22:13:20 UTC" in out
    v.phase, v.stage, v.phase_total, v.phase_done = "stage 2", 2, 12000, 3000
    assert v.t_minus_s == pytest.approx(45 + 60)
    v.phase, v.phase_total, v.phase_done = "settle", 1000, 1000  # a bump in stage 2: settle, align, stage 2 again
    assert v.t_minus_s == pytest.approx(60 + 2 * 60)
    v.phase = "confirm"
    assert v.t_minus_s == 0 and "countdown done" in text(v)
    assert LiveView(phase="identify").t_minus_s is None


def test_the_header_shows_latitude_height_gravity_and_the_azimuth_source() -> None:
    surveyed = Site(35.69 * DEG, 1200.0, 12.5 * DEG, parse_axis("+Y"))
    line = site_text(surveyed)
    assert "latitude 35.6900°" in line and "height 1200 m" in line and "surveyed 12.500° (of +Y)" in line
    assert f"gravity used {surveyed.g:.5f} m/s² (WGS-84 normal gravity at 35.6900° and 1200 m;" in line
    assert "its error goes into the vertical f_b" in line  # the site's gravity is not a bias
    gyro = site_text(Site(35.69 * DEG, 0.0, None, gravity_m_s2=9.79))
    assert "gyrocompass" in gyro and "gravity used 9.79000 m/s² (surveyed;" in gyro
    unnamed = site_text(Site(35.69 * DEG, 0.0, 12.5 * DEG, reference_axis_given=False))
    assert "surveyed 12.500° (of the pose's most horizontal body axis)" in unnamed
    assert "height 1200 m" in text(LiveView(identity=IDENT), line)


def _items() -> list[Item]:
    f = [0.0, 0.0, 0.35 * MG]
    g = [2.0 * DEG_PER_H, -1.5 * DEG_PER_H, 0.0]
    names = [f"f_b {a}" for a in "XYZ"] + [f"g_b {a}" for a in "XYZ"]
    return [Item(n, x, 1e-6, x != 0, x, True) for n, x in zip(names, f + g, strict=True)]


def test_the_confirmation_shows_what_will_be_written_beside_what_the_block_holds() -> None:
    prev = (Corrections([0, 0, 0.1 * MG], [0.5 * DEG_PER_H, 0, 0]), 1_700_000_000, 1)
    v = LiveView(phase="confirm", identity=IDENT, rate_hz=200, still=True, verdict="GO")
    v.confirm = ConfirmState(_items(), prev, 120.0, 500.0 + 118.0)
    out = text(v, now=500.0)
    assert "[y/N]" in out and "118 s left" in out and "no answer in 120 s writes nothing" in out
    assert "+0.3500 mg" in out and f"{0.35 * MG:+.4e} m/s²" in out  # mg beside SI
    assert "+2.0000 °/h" in out and f"{2.0 * DEG_PER_H:+.4e} rad/s" in out
    assert "+0.1000 mg" in out and "+0.5000 °/h" in out  # what 0x2300 holds now
    assert "stamp 2023-11-14T22:13:20Z" in out and "APPLIED (sub 8 = 1)" in out  # ISO UTC, as status shows
    assert "written" not in out.replace("nothing written", "").replace("writes nothing", "")
    assert "to write" in out
    assert out.index(" GO ") < out.index("[y/N]")  # the review's GO above the question
    v.confirm.answer = "no"
    v.status, v.message = "aborted", "the operator did not confirm the write (answered no); nothing was written"
    out = text(v, now=600.0)
    assert "answer: no — nothing written" in out and "+0.3500 mg" in out  # the text stays after the answer
    v.confirm = ConfirmState(_items(), (Corrections(), 0, 0), 120.0, 0.0, answer="timeout")
    out = text(v, now=600.0)
    assert "no answer within 120 s — nothing written" in out and "not applied (sub 8 = 0)" in out


def test_the_confirmation_shows_exact_zeros_the_gravity_and_to_write_in_the_table() -> None:
    from sinsbench.console import _human, gravity_note
    from sinsbench.session.review import Direction

    items = _items()
    items[1] = Item("f_b Y", 3e-8, 1e-3, False, 0.0, True)  # unobservable, nothing written: exact 0
    items[2] = Item("f_b Z", 0.35 * MG, 1e-6, True, 0.35 * MG, True)
    items[0] = Item("f_b X", 1e-8, 1e-3, False, -2.4393e-09, True)  # the observed up's share, not 0
    v = LiveView(phase="confirm", identity=IDENT, rate_hz=200, still=True, verdict="GO")
    v.confirm = ConfirmState(items, (Corrections(), 0, 0), 120.0, 618.0)
    site = Site(35.69 * DEG, 1190.0, 47.0 * DEG, parse_axis("+Y"))
    con = Console(record=True, width=200, file=open(os.devnull, "w"))
    up = Direction("f_b", np.array([0.0, 0.0, 1.0]), 0.35 * MG, 1e-6, True)
    verdict = Review(True, items, [], Corrections(), [up])
    con.print(render(v, "", verdict, now=500.0, wall=0.0, gravity=gravity_note(site)))
    out = con.export_text()
    con.file.close()
    row_y = next(ln for ln in out.splitlines() if "f_b Y" in ln and "m/s²" in ln)
    assert "0 mg" in row_y and "0 m/s²" in row_y and "no (writes 0)" in row_y and "e-" not in row_y
    row_x = next(ln for ln in out.splitlines() if "f_b X" in ln and "m/s²" in ln)
    assert "no (≈ 0)" in row_x and "-2.4393e-09 m/s²" in row_x
    assert "estimate and what is to be written" in out and "stamp none (0)" in out
    assert f"gravity used {site.g:.5f} m/s² (WGS-84 normal gravity at 35.6900° and 1190 m)" in out
    assert "absorbs any error of it" in out
    assert _human("f_b Y", 0.0) == "0 mg" and _human("g_b X", 0.0) == "0 °/h"
    assert _human("f_b X", -2.4393e-09) == f"{-2.4393e-09 / MG:+.1e} mg"


def test_the_live_view_shows_the_poses_observability_from_the_start_and_marks_a_prior() -> None:
    v = LiveView(phase="align", identity=IDENT, rate_hz=200, still=True)
    v.observe_pose([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 47.0 * DEG)  # X up, azimuth surveyed
    assert v.f_observable.tolist() == [True, False, False] and v.g_observable.tolist() == [True, True, True]
    v.running = Corrections([0.04 * MG, 0.0, 0.0], [1.0 * DEG_PER_H, 0.0, 0.0])
    v.f_sigma, v.g_sigma = np.array([0.01, 0.1021, 0.1021]) * MG, np.full(3, 0.2 * DEG_PER_H)
    out = text(v)
    row_y = next(ln for ln in out.splitlines() if "f_b Y" in ln)
    assert "(prior)" in row_y and "0.1021 mg (prior)" in row_y and "no" in row_y
    row_x = next(ln for ln in out.splitlines() if "f_b X" in ln)
    assert "prior" not in row_x and "yes" in row_x
    gyro = LiveView()
    gyro.observe_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], None)  # gyrocompassing: the gyros wait for north
    assert gyro.f_observable.tolist() == [False, False, True] and gyro.g_observable is None
    gyro.observe_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 0.0, gyrocompassed=True)  # found: +X points north
    assert gyro.g_observable.tolist() == [True, False, True]  # north and up; the east gyro is not seen


def test_the_bus_load_says_an_unpaced_virtual_bus_and_is_red_over_the_budget() -> None:
    from sinsbench.console import bus_text

    class Meter:
        def __init__(self, share: float | None) -> None:
            self.value = share

        def share(self, bitrate: int) -> tuple[float | None, float]:
            return self.value, 8121.0

    virtual = bus_text(Meter(0.98), 1_000_000, virtual=True, paced_fps=200 * 4)  # 8121 frames/s, 800 paced
    assert "98.0%" in virtual.plain and "unpaced virtual bus" in virtual.plain
    assert "red" in str(virtual.style)  # over the 90 % budget: red, virtual or not
    paced = bus_text(Meter(0.98), 1_000_000, virtual=True, paced_fps=8000.0)  # as many as a paced block sends
    assert "unpaced" not in paced.plain and "over the 90% budget" in paced.plain
    real = bus_text(Meter(0.95), 1_000_000)
    assert "red" in str(real.style) and "over the 90% budget" in real.plain
    ok = bus_text(Meter(0.10), 1_000_000)
    assert "red" not in str(ok.style) and "virtual" not in ok.plain
    assert "measuring" in bus_text(Meter(None), 500_000).plain


# --- sessions through the real links ---------------------------------------------------------
def session_run(kind: str, tmp_path: Path, events: list | None = None, confirm=None, short_settle=True, **run_kw):
    """One session on ``kind`` through test_session's :func:`run` (``run_kw`` its arguments, such as
    ``config``, ``profile``, ``site``, ``prepare``): (result, session, what 0x2300 holds afterwards,
    events). ``confirm(session, review)`` answers the prompt. ``short_settle`` (the default here:
    no test of this helper is of the settle's length): ~5 s of settle instead of 20 s."""
    events = [] if events is None else events
    sessions: list[Session] = []

    def started(s: Session) -> None:
        sessions.append(s)
        if confirm is not None:
            s.confirm = lambda review: confirm(s, review)

    result, _block, _folder, held = run(
        kind, tmp_path, on_event=events.append, short_settle=short_settle, link_info={"kind": kind},
        on_session=started, **run_kw,
    )  # fmt: skip
    return result, sessions[0], held, events


def phases(events: list) -> list[str]:
    return [e["phase"] for e in events if e["event"] == "phase"]


def at_phase(phase: str, action, events: list):
    """An event list that runs ``action(block)`` when the session enters ``phase``, and its
    ``prepare`` (the block's device time is not the session's: it streams before the session starts)."""
    box: dict = {}

    class Hook(list):
        def append(self, ev):
            super().append(ev)
            if ev.get("event") == "phase" and ev.get("phase") == phase:
                action(box["block"])

    return Hook(events), lambda block: box.__setitem__("block", block)


def drop_soon(n: int = 1):
    """Drop ``n`` samples a few samples ahead of what the block has made."""

    def action(b):
        with b.lock:
            b.faults.drop_samples.update(range(b.sample_index + 50, b.sample_index + 50 + n))

    return action


@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_a_lost_sample_ends_the_countdown_early_as_a_no_go(kind: str, tmp_path: Path) -> None:
    # where the drop lands depends on how far ahead of the host the block streams (a UART block
    # streams from power-up into the driver's buffer); it is in the session's stream either way
    events, prepare = at_phase("settle", drop_soon(), [])
    # the shipped settle: where the drop lands in the host's stream is this test's reasoning (with a
    # 5 s settle the UART drop went unseen and the session was written)
    result, s, held, events = session_run(kind, tmp_path, prepare=prepare, events=events, short_settle=False)
    assert result["status"] == "no-go" and "ended early" in result["message"], result["message"]
    assert "1 samples were lost" in result["message"] and "nothing was written" in result["message"]
    assert held == (ZERO, 0) and result["written"] is None and result["review"]["go"] is False
    assert "write" not in phases(events)
    assert s.view.verdict == "NO-GO" and result["link"]["lost"] == 1
    full = (20 + 12 + 3 * 12) * 200  # the shipped settle (two 10 s windows), the alignment, three stages
    assert s.stream.index < full  # the countdown did not run to its end (a UART block may be far ahead)
    if kind.startswith("can"):  # no buffer ahead of the host: the drop lands within the stage it was made in
        assert "stage 3" not in phases(events)
        assert s.stream.index < full - 12 * 200  # at least a whole stage less than the full countdown


@pytest.mark.slow
def test_with_run_to_end_the_countdown_runs_on_to_the_review(tmp_path: Path) -> None:
    cfg = replace(SHORT, run_to_end=True)
    events, prepare = at_phase("settle", drop_soon(), [])
    result, _, held, events = session_run("can-virtual", tmp_path, config=cfg, prepare=prepare, events=events)
    assert result["status"] == "no-go" and "ended early" not in result["message"]
    assert "stage 3" in phases(events) and len(result["stages"]) == 3 and held == (ZERO, 0)


@pytest.mark.slow
def test_a_fault_sample_ends_the_countdown_early(tmp_path: Path) -> None:
    events, prepare = at_phase("stage 2", lambda b: setattr(b.faults, "status_bits", STATUS_GYRO_FAULT), [])
    result, _, held, events = session_run("can-virtual", tmp_path, prepare=prepare, events=events)
    assert result["status"] == "no-go" and "ended early" in result["message"]
    assert "fault status bit" in result["message"] and held == (ZERO, 0)
    assert "stage 2" in phases(events) and "stage 3" not in phases(events)


@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_a_vertical_reference_axis_is_refused_in_the_settle(kind: str, tmp_path: Path) -> None:
    sc = load_scenario("quiet").spec
    assert list(sc.up_b) == [1.0, 0.0, 0.0]  # the block stands on its X axis
    forgot = replace(sc.site, reference_axis_b=parse_axis("+X"))  # no --azimuth-axis: the default +X
    result, _, held, events = session_run(kind, tmp_path, site=forgot)
    assert result["status"] == "aborted", result["message"]
    msg = result["message"]
    assert "reference axis +X is 0.0° from the vertical" in msg and "up is +X" in msg and "--azimuth-axis" in msg
    assert "align" not in phases(events) and held == (ZERO, 0)
    pose = next(e for e in events if e["event"] == "pose")
    assert pose["reference_axis_from_vertical_deg"] == pytest.approx(0.0, abs=0.5)


def test_with_no_reference_axis_named_the_most_horizontal_one_is_taken(tmp_path: Path) -> None:
    sc = load_scenario("quiet").spec  # X up; the scenario's azimuth is of +Y
    unnamed = replace(sc.site, reference_axis_b=parse_axis("+X"), reference_axis_given=False)
    result, _, held, events = session_run("uart-pty", tmp_path, site=unnamed, config=replace(SHORT, stages=1))
    assert result["status"] == "written" and held[1] == 1, result["message"]
    pose = next(e for e in events if e["event"] == "pose")
    assert pose["reference_axis_chosen"] and list(pose["reference_axis_b"]) == [0.0, 1.0, 0.0]
    meta = json.loads((tmp_path / "rec-uart-pty" / "meta.json").read_text())
    assert meta["site"]["reference_axis_b"] == [0.0, 1.0, 0.0]  # the record (and its replay) says +Y


@pytest.mark.slow
def test_a_gravity_magnitude_wrong_for_the_site_is_refused_in_the_settle(tmp_path: Path) -> None:
    sc = load_scenario("quiet").spec
    wrong = replace(sc.site, gravity_m_s2=9.83)  # another site's gravity: 3.6 mg off here
    result, _, held, events = session_run("can-virtual", tmp_path, site=wrong)
    msg = result["message"]
    assert result["status"] == "aborted" and "the block measures gravity" in msg, msg
    pose = next(e for e in events if e["event"] == "pose")
    off = (pose["gravity_measured_m_s2"] - wrong.g) / MG
    assert off == pytest.approx((sc.site.g - wrong.g) / MG, abs=0.5)  # the truth: the real site's gravity
    assert f"{off:+.3f} mg" in msg and "±1.000 mg" in msg and pose["gravity_source"] == "surveyed"
    assert "align" not in phases(events) and held == (ZERO, 0)
    # 1.5 mg off: beyond what the vertical correction may take, though within the old "limit + 1 mg"
    near = replace(sc.site, gravity_m_s2=sc.site.g - 1.5 * MG)
    result, _, held, events = session_run("can-virtual", tmp_path / "near", site=near)
    assert result["status"] == "aborted" and "align" not in phases(events) and held == (ZERO, 0)
    # the right site passes the same check
    ok, _, _, ev2 = session_run("can-virtual", tmp_path / "ok", config=replace(SHORT, stages=1))
    assert ok["status"] == "written" and "align" in phases(ev2)


@pytest.mark.slow
def test_the_settle_timer_counts_steadily(tmp_path: Path) -> None:
    seen: list[int] = []

    class Watched(LiveView):
        """The view, noting every value its settle timer takes (what a refresh could show)."""

        def __setattr__(self, name, value):
            if name == "phase_done" and getattr(self, "phase", "") == "settle":
                seen.append(value)
            super().__setattr__(name, value)

    cfg = replace(SHORT, settle_seconds=4, stages=1)
    with open_link("can-virtual", start=False) as (_block, _server, link):
        s = Session(link, load_profile(), load_scenario("quiet").spec.site, cfg)
        s.view = Watched(stages=1)
        assert s.run().status == "written"
    assert len(seen) > 3 and seen == sorted(seen), seen  # never jumps back on a still, ready block
    assert max(seen) == 4000  # 20 s at 200 Hz: the settle takes two of the stillness check's 10 s windows


def hold_until_cancelled(s: Session, review) -> bool:
    s.confirm_cancel.wait(60)
    return True  # too late: the session has stopped waiting


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_the_confirmation_times_out_writes_nothing_and_keeps_reading(kind: str, tmp_path: Path) -> None:
    prof = replace(load_profile(), confirm_timeout_s=1.5)
    read_while_asking: list[bool] = []

    def confirm(s, review):
        # the stream goes on being read while the prompt waits: 50 more samples (0.25 s at 200 Hz)
        # come in before the session stops waiting
        first = s.link.stats.samples
        wait_until(lambda: s.link.stats.samples - first >= 50 or s.confirm_cancel.is_set(), what="samples or the end")
        read_while_asking.append(not s.confirm_cancel.is_set())
        return hold_until_cancelled(s, review)

    result, s, held, _ = session_run(
        kind, tmp_path, config=replace(SHORT, yes=False, stages=1), profile=prof, confirm=confirm
    )
    assert result["status"] == "aborted" and "no answer within 1.5 s" in result["message"]
    assert "nothing was written" in result["message"] and held == (ZERO, 0)
    assert "the block applies no pre-launch corrections (0x2300 sub 8 = 0)" in result["message"]
    assert read_while_asking == [True] and s.view.still is True
    assert s.view.confirm.answer == "timeout" and s.view.lost == 0


def test_the_confirm_timeout_is_a_profile_key(tmp_path: Path) -> None:
    src = load_profile().path
    text_ = src.read_text() + "\n[session]\nconfirm_timeout_s = 30\n"
    (tmp_path / "sins-r1.eds").write_bytes((src.parent / "sins-r1.eds").read_bytes())
    (tmp_path / "p.toml").write_text(text_)
    assert load_profile(tmp_path / "p.toml").confirm_timeout_s == 30.0
    assert load_profile().confirm_timeout_s == 120.0
    from sinsbench.files.tomlcheck import ConfigError

    (tmp_path / "bad.toml").write_text(text_.replace("confirm_timeout_s = 30", "confirm_timeout_s = -1"))
    with pytest.raises(ConfigError, match=r"session\.confirm_timeout_s"):
        load_profile(tmp_path / "bad.toml")


@pytest.mark.slow
def test_a_no_says_that_an_earlier_sessions_corrections_are_still_applied(tmp_path: Path) -> None:
    earlier = [0.0, 0.0, 0.2 * MG, 1.0 * DEG_PER_H, 0.0, 0.0]

    def setup(block):
        for sub, x in enumerate(earlier, start=1):
            block.write(0x2300, sub, x)
        block.write(0x2300, 7, 1_700_000_000)
        block.write(0x2300, 8, 1)

    result, _, (held, apply), _ = session_run(
        "can-virtual", tmp_path, config=replace(SHORT, yes=False, stages=1), setup=setup, confirm=lambda s, r: False
    )
    msg = result["message"]
    assert result["status"] == "aborted" and "did not confirm" in msg and "nothing was written" in msg
    assert "still applies an earlier session's corrections (0x2300 stamp 2023-11-14T22:13:20Z" in msg
    assert "+0.2000] mg" in msg and "[+1.0000, +0.0000, +0.0000] °/h" in msg
    assert apply == 1 and held == pytest.approx(earlier, rel=1e-6)  # untouched


@pytest.mark.slow
def test_the_demo_without_yes_and_without_a_terminal_says_so(tmp_path: Path, capsys) -> None:
    short = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]
    short += short_settle_args(tmp_path)
    rc = main(["demo", "--stages", "1", "--record", str(tmp_path / "b"), *short])
    result = json.loads((tmp_path / "b" / "result.json").read_text())
    assert rc == 6 and result["status"] == "aborted"
    assert "there is no terminal to ask the operator" in result["message"] and "--yes" in result["message"]
    assert "did not confirm" not in result["message"]
    out = capsys.readouterr().out
    assert out.count("there is no terminal to ask the operator") == 1, out  # the outcome says it, once
    assert "no terminal — nothing written" in out and "answer: no" not in out  # not a "no"
    assert any(ln.startswith("aborted: nothing written by this session") for ln in out.splitlines())
    rc = main(["demo", "--stages", "1", "--json", "--record", str(tmp_path / "c"), *short])
    final = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 6 and "--yes writes without asking" in final["message"]


def _cbreak(fd: int) -> bool:
    return not termios.tcgetattr(fd)[3] & termios.ICANON


@pytest.mark.slow
@pytest.mark.parametrize("answer", [b"y\r", b"n\r", b"yes\x7f\x7f\x7fno\r"])
def test_the_console_asks_on_a_real_terminal_and_the_text_stays(answer: bytes, tmp_path: Path) -> None:
    master, slave = os.openpty()
    con = Console(record=True, width=130, force_terminal=True, file=open(os.devnull, "w"))
    ui = ConsoleUI(con, "site: test", input_fd=slave)
    cfg = replace(SHORT, yes=False, stages=1)
    out: dict = {}
    try:
        with open_link("can-virtual", start=False) as (block, _server, link):
            s = Session(link, short_settle_profile(), load_scenario("quiet").spec.site, cfg)
            t = threading.Thread(target=lambda: out.setdefault("r", ui.run(s)), daemon=True)
            t.start()
            wait_until(  # the prompt reads keys now (or the session ended without one)
                lambda: (s.view.confirm is not None and _cbreak(slave)) or not t.is_alive(), what="the prompt"
            )
            assert t.is_alive(), f"no prompt: {out}"
            os.write(master, answer)
            t.join(60)
            held = (list(block.prelaunch), block.apply)
    finally:
        with contextlib.suppress(OSError):
            os.close(master)
            os.close(slave)
    con.file.close()
    result, screen = out["r"].to_dict(), con.export_text()
    assert "[y/N]" in screen and "m/s²" in screen and "°/h" in screen and "0x2300 now" in screen
    if answer == b"y\r":
        assert result["status"] == "written" and held[1] == 1 and "answer: yes — writing" in screen
    else:
        assert result["status"] == "aborted" and held == (ZERO, 0)
        assert "answer: no — nothing written" in screen and "did not confirm" in result["message"]
    assert "about to write to 0x2300" in screen.split("outcome")[-2]  # still on screen above the outcome


@pytest.mark.slow
def test_a_heartbeat_lost_while_pdos_still_flow_is_shown(tmp_path: Path) -> None:
    """The block's heartbeat producer stops in stage 1 while its TPDOs go on: the view shows it
    (on main the link only looked at the heartbeat when no sample came)."""
    seen: dict = {}
    with open_link("can-virtual", start=False) as (block, _server, link):
        s = Session(link, short_settle_profile(), load_scenario("quiet").spec.site, SHORT)

        def hook(ev):
            if ev.get("event") == "phase" and ev.get("phase") == "stage 1":
                block.faults.heartbeat_stopped = True  # the producer stops; the TPDOs go on
                # a loss needs the window on both clocks; the block's runs past it within the stage,
                # the host's is waited for here (an unpaced block keeps pace with a fast host, whose
                # whole stage may take less wall time than the window)
                while link._host_gap_s() < link.heartbeat_window_s:
                    time.sleep(0.01)
            if ev.get("event") == "phase" and ev.get("phase") == "stage 3":
                seen["trouble"] = s.view.trouble()
                seen["screen"] = text(s.view)

        s.on_event = hook
        result = s.run().to_dict()
    assert result["link"]["heartbeat_lost"] >= 1 and result["link"]["lost"] == 0
    assert any("CAN heartbeat" in t for t in seen["trouble"]), seen["trouble"]
    assert "HEARTBEAT MISSING" in seen["screen"] or "heartbeat lost" in seen["screen"]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["can-virtual"])  # an unpaced UART block streams far ahead into the driver
def test_a_block_gone_silent_shows_no_data_not_a_stale_rate(kind: str, tmp_path: Path) -> None:
    """The block goes silent in stage 1: while the session waits (5 s) the view says how long
    there has been no data; then the session ends as a link error with nothing written."""
    screens: list[str] = []
    done = threading.Event()
    with open_link(kind, start=False) as (block, _server, link):
        s = Session(link, short_settle_profile(), load_scenario("quiet").spec.site, SHORT)

        def hook(ev):
            if ev.get("event") == "phase" and ev.get("phase") == "stage 1":
                block.faults.silent = True

        def watch():
            while not done.is_set():
                if s.view.no_data_s() > 1.0:
                    screens.append(text(s.view))
                    return
                time.sleep(0.05)

        s.on_event = hook
        t = threading.Thread(target=watch, daemon=True)
        t.start()
        result = s.run().to_dict()
        done.set()
        t.join(10)
        held = (list(block.prelaunch), block.apply)
    assert result["status"] == "link-error" and "stopped streaming" in result["message"]
    assert held == (ZERO, 0) and screens, "the view never said the link was silent"
    assert "NO DATA for" in screens[0] and " Hz," not in screens[0] and "TROUBLE" in screens[0]


def test_an_early_no_go_renders_with_its_reasons() -> None:
    from sinsbench.session.review import Review

    v = LiveView(phase="stage 1", stage=1, identity=IDENT, rate_hz=200, still=True, lost=1)
    v.verdict, v.reasons, v.status = "NO-GO", ["1 samples were lost (at most 0 accepted)"], "no-go"
    v.message = "NO-GO, the countdown ended early: nothing was written."
    con = Console(record=True, width=130, file=open(os.devnull, "w"))
    con.print(render(v, "", Review(False, [], v.reasons)))  # an early NO-GO's review has no items
    out = con.export_text()
    con.file.close()
    assert "ended early" in out and "1 samples were lost" in out and "NO-GO" in out


def test_under_the_console_the_poses_observability_is_shown_from_the_alignment_on(tmp_path: Path) -> None:
    seen: dict[str, object] = {}

    class Watched(LiveView):
        """The view, noting what observability it shows when the alignment starts."""

        def __setattr__(self, name, value):
            if name == "phase" and value == "align":
                seen["f"], seen["g"] = self.f_observable, self.g_observable
            super().__setattr__(name, value)

    buf = io.StringIO()
    sc = load_scenario("quiet").spec
    unnamed = replace(sc.site, reference_axis_b=parse_axis("+X"), reference_axis_given=False)
    with open_link("can-virtual", start=False) as (_block, _server, link):
        s = Session(link, short_settle_profile(), unnamed, replace(SHORT, stages=1))
        s.view = Watched(stages=1)
        ui = ConsoleUI(Console(file=buf, width=120, color_system=None), site_text(unnamed))
        assert ui.run(s).status == "written"
    assert seen["f"].tolist() == [True, False, False] and seen["g"].tolist() == [True, True, True]  # X up, surveyed
    assert "surveyed 47.000° (of +Y)" in buf.getvalue()  # the header names the axis the pose gave
