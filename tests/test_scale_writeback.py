"""Issue 13's open ends: the six-position plan's ``S±`` written into 0x2100 subs 1–6 with 0x2300,
verified, rolled back together (a lying read-back, an operational block); the noise gate in a
plan session; ``accept`` judged against the truth at the moment the corrections refer to.

Sessions run through the real links (a pty, python-can's virtual bus with the canopen stack) on
the virtual block turned by its virtual turntable; the truth is the simulator's."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.commands.accept import acceptance_truth
from sinsbench.core.allan import AllanAccumulator
from sinsbench.core.coefficients import Corrections
from sinsbench.core.units import PPM
from sinsbench.files.device_profile import load_profile
from sinsbench.protocol import abort
from sinsbench.session.runner import Session, SessionConfig
from sinsbench.session.writeback import ScaleWrite, write_corrections
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.physics import BlockSpec, drifted
from sinsbench.sim.scenarios import load_scenario
from sinsbench.sim.turntable import UNPACED_LEAD_S, VirtualTurntable

from .conftest import open_link

DEG = math.pi / 180.0
S_POS = np.array([300.0, -250.0, 200.0]) * PPM
S_NEG = np.array([-200.0, 280.0, 150.0]) * PPM
"""The S± drift injected: 150–300 ppm, 10 × the short session's σ and well inside the fit's prior."""


STALL_S = 3.5
"""Wall time the CAN session stalls before its first turn, s: past the block's 2 s wait for a host
that polls, after which it streamed on at the bus's pace (20× real time at 100 Hz), 30 s of block
time beyond the turntable's 20 s lead."""


def _scale_drifted() -> BlockSpec:
    spec = load_scenario("quiet").spec
    lab, true = spec.lab, spec.true
    return replace(
        spec,
        true=drifted(lab, true.accel.bias - lab.accel.bias, true.gyro.bias - lab.gyro.bias, S_POS, S_NEG),
    )


def _config(plan: str, **kw: object) -> SessionConfig:
    base = dict(
        align_seconds=10.0, stages=1, stage_seconds=5.0, mark_seconds=1.0, settle_seconds=1.0, yes=True, plan=plan,
        slew_rate_rad_s=90 * DEG, plan_stages=1,
    )
    base.update(kw)
    return SessionConfig(**base)  # type: ignore[arg-type]


def _six(s) -> np.ndarray:
    return np.r_[s.accel.scale_pos, s.accel.scale_neg]


# --- the S± written with 0x2300, end to end on both links ------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_six_position_session_writes_the_scale_factors_into_0x2100_verified(kind: str) -> None:
    """A block whose S± drifted by 150–300 ppm, the six-position plan on the virtual turntable:
    the session writes the new S± into 0x2100 (RAM, not stored) and the bias alone into 0x2300;
    the block then holds S± within 4σ of the truth and 0x2300 within 4σ of the truth for the set
    it now compensates with (an f_b that still folded the scale errors in would be 3 mg off). On
    main the S± are not written (300 ppm off: tens of σ)."""
    spec = _scale_drifted()
    if kind == "can-virtual":  # 100 Hz: half the frames of the slower link (the σ √2 larger, still 10× the drift)
        spec = replace(spec, rate_hz=100.0)
    seen: list[dict] = []

    def on_event(ev: dict) -> None:
        seen.append(ev)
        if kind == "can-virtual" and ev["event"] == "next-pose" and ev["dwell"] == 2:
            time.sleep(STALL_S)  # the session stalls before its first turn, as a loaded machine stalls it

    with open_link(kind, start=False, spec=spec) as (block, server, link):
        link.stop_stream()  # off until the session starts it, as `accept` has it (a UART block streams from power-up)
        # each turn at a block time fixed by the session's samples, as accept has it: the same samples
        # every run, however far the unpaced block ran ahead (a CAN run on a loaded machine failed
        # "pose 6 (−Z up) not reached … 4.6 σ" on a stretch of noise that another run did not read).
        # The block can run only so far ahead of what the session has read: on UART the pty's buffer
        # holds it, on CAN it waits for the host's next poll (however long the host stalls: a stall
        # of a few seconds let it run on at the bus's pace, 40 s past the session, and a turn started late)
        if kind == "can-virtual":
            server.hold_s = None
        table = VirtualTurntable(block, start_lead_s=UNPACED_LEAD_S)
        result = Session(
            link, load_profile(), spec.site, _config("six-position"), on_event=on_event, turntable=table,
        ).run()
        streaming = block.operational
    assert result.status == "written", result.message
    d = result.to_dict()
    assert d["written"]["block_holds_set"] == "new" and d["written"]["verified"]
    sf = d["scale_factors"]
    assert sf["f_b"] == "bias only" and not sf["stored"] and all(t["observable"] for t in sf["terms"])
    ram, stored = block.coefficients(), block.stored_coefficients()
    held_s = _six(ram)
    np.testing.assert_array_equal(held_s, [t["new"] for t in sf["terms"]])  # bit-exact, as written
    np.testing.assert_array_equal(d["written"]["block_holds"]["scale_pos"], held_s[:3])
    sigma = np.array([t["sigma_ppm"] for t in sf["terms"]]) * PPM * _six(spec.lab)
    z_s = (held_s - _six(spec.true)) / sigma
    assert np.all(np.abs(z_s) < 4.0), z_s
    change = np.array([t["change_ppm"] for t in sf["terms"]]) * PPM
    assert np.all(np.abs(change - np.r_[S_POS, S_NEG]) < 4 * sigma / _six(spec.lab))
    assert _six(stored).tolist() == _six(block.spec.lab).tolist()  # not stored: the lab's set on flash (REAL32)
    assert streaming  # the stream was stopped for 0x2100 and started again
    # 0x2300 against the truth at the end of the last stage, for the set in RAM (the new S±)
    assert table.late_starts == []  # every turn where the session's samples put it
    block.skip_to(round(result.windows.stages[-1].last[1] * 1e-6 * block.rate_hz))
    truth = acceptance_truth(block, scale_written=True)  # the bias alone: the S± written are judged above
    c = result.corrections
    assert c is not None
    z_f = (np.asarray(block.prelaunch[:3]) - truth.f_b) / c.f_b.sigma
    z_g = (np.asarray(block.prelaunch[3:]) - truth.g_b) / c.g_b.sigma
    assert np.all(np.abs(z_f) < 4.0), z_f
    assert np.all(np.abs(z_g) < 4.0), z_g
    assert block.apply == 1
    # the noise gate ran over all six poses and passed the quiet block (a pose change is no noise)
    assert [r["status"] for r in d["noise"]["table"]] == ["pass"] * 6
    assert not d["noise"]["consistency"] or not d["noise"]["consistency"]["flagged"]
    ev = next(e for e in seen if e["event"] == "scale-factors")
    assert ev["terms"][0]["name"] == "S+ X"


@pytest.mark.slow
def test_a_fold_after_six_positions_stores_the_scale_factors_with_the_biases(tmp_path: Path) -> None:
    """``--fold`` after the six-position plan: the S± are stored with the folded biases (the fold
    adds the bias alone to the lab set with its new S±); the block then needs no correction: its
    truth for the stored set it compensates with is zero within 4σ, 0x2300 cleared."""
    from sinsbench.session.records import RecordWriter

    spec = _scale_drifted()
    with open_link("uart-pty", start=False, spec=spec) as (block, _server, link):
        link.stop_stream()  # off until the session starts it, as `accept` has it (a UART block streams from power-up)
        record = RecordWriter(tmp_path / "r")
        result = Session(
            link, load_profile(), spec.site, _config("six-position", fold=True), record,
            turntable=VirtualTurntable(block, start_lead_s=UNPACED_LEAD_S),
        ).run()
        record.close()
    assert result.status == "written", result.message
    sf = result.to_dict()["scale_factors"]
    assert sf["stored"] is True
    stored = block.stored_coefficients()
    np.testing.assert_array_equal(_six(stored), [t["new"] for t in sf["terms"]])
    assert block.apply == 0 and list(block.prelaunch) == [0.0] * 6
    block.skip_to(round(result.windows.stages[-1].last[1] * 1e-6 * block.rate_hz))
    left = block.truth_now()  # what the folded, stored set still misses
    c = result.corrections
    assert c is not None
    # in the launch pose an accelerometer reads f_i = g·up_i: the stored S± miss reads as a bias of
    # ΔS·f_i there, so the residual's 1σ is the bias σ and the σ of that S± times |f_i| (on the
    # vertical axis ~235 µm/s² beside ~110: the bias σ alone made this a 4σ check at ~2.7σ RMS)
    f_launch = block.attitude().T @ np.array([0.0, 0.0, spec.site.g])
    s_sig = np.array([t["sigma_ppm"] for t in sf["terms"]]) * 1e-6
    s_axis = np.where(f_launch >= 0.0, s_sig[:3], s_sig[3:])
    f_sig = np.hypot(c.f_b.sigma, s_axis * np.abs(f_launch))
    assert np.all(np.abs(left.f_b / f_sig) < 4.0), (left.f_b / f_sig, left.f_b / c.f_b.sigma)
    assert np.all(np.abs(left.g_b / c.g_b.sigma) < 4.0), left.g_b / c.g_b.sigma


# --- the write-back with the S±, rolled back together ----------------------------------------------
NEW = Corrections(np.array([1e-4, -2e-4, 3e-4]), np.array([1e-6, -1e-6, 2e-6]))
STAMP = 1_790_000_000


def _scale_for(block: VirtualBlock) -> ScaleWrite:
    lab = block.coefficients()
    new = replace(lab, accel=replace(lab.accel, scale_pos=lab.accel.scale_pos * (1 + S_POS),
                                     scale_neg=lab.accel.scale_neg * (1 + S_NEG)))  # fmt: skip
    return ScaleWrite.of(new, lab)


def _mixed_watch(block: VirtualBlock, scale: ScaleWrite, old_2300: list, seen: list) -> None:
    """After every write the block accepts: the block applies 0x2300 (sub 8 = 1) only with the S±
    that belong to it (new with new, old with old); anything else is recorded."""

    def check(b: VirtualBlock) -> None:
        s = tuple(float(np.float32(v)) for v in b.accel[:6])
        now = [*[float(np.float32(v)) for v in b.prelaunch], b.stamp, b.apply]
        if b.apply and not ((s == scale.new and now[6] == STAMP) or (s == scale.old and now == old_2300)):
            seen.append((s, now))
        b.faults.after_write.append((1, check))

    block.faults.after_write.append((1, check))


@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_a_0x2100_read_back_that_lies_once_rolls_both_back(kind: str) -> None:
    """S+ Y stores a wrong value while the new S± are written (a lying read-back), then behaves:
    the write-back puts the previous S± back, then the previous 0x2300, both verified; never is
    0x2300 applied beside S± that are not its own."""
    with open_link(kind, start=False) as (block, _server, link):
        link.stop_stream()
        previous = link.read_corrections()
        scale = _scale_for(block)
        seen: list = []
        old_2300 = [*[float(np.float32(v)) for v in (*previous[0].f_b, *previous[0].g_b)], previous[1], previous[2]]
        _mixed_watch(block, scale, old_2300, seen)
        block.faults.lie_on = {(0x2100, 2)}
        block.faults.after_write.append((3, lambda b: b.faults.lie_on.clear()))  # after the lying write
        out = write_corrections(link, NEW, STAMP, previous, int(link.read(0x2400, 4)), scale=scale)
        held_s = tuple(float(np.float32(v)) for v in block.accel[:6])
    assert not seen
    assert not out.ok and out.rolled_back and not out.unverified and out.holds_set == "old", out.message
    assert "0x2100 subs 1–6 read back" in out.message and "previous S±" in out.message
    assert held_s == scale.old and block.apply == previous[2] == 0
    assert out.holds is not None and tuple(out.holds["scale_pos"]) == scale.old[:3]  # type: ignore[arg-type]


def test_a_0x2100_that_always_lies_is_left_applying_nothing_and_unknown() -> None:
    """S+ Y corrupts every write: neither the new nor the previous S± can be verified. The block
    is left with apply = 0 (read back) and the outcome is unverified, ``unknown`` (its S± are
    neither set), with the values read."""
    with open_link("uart-pty", start=False) as (block, _server, link):
        link.stop_stream()
        previous = link.read_corrections()
        scale = _scale_for(block)
        block.faults.lie_on = {(0x2100, 2)}
        out = write_corrections(link, NEW, STAMP, previous, int(link.read(0x2400, 4)), scale=scale)
    assert out.unverified and not out.ok and not out.rolled_back and out.holds_set == "unknown", out.message
    assert "neither the new" in out.message and "check 0x2100 before launch" in out.message
    assert block.apply == 0


@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_an_operational_block_refuses_0x2100_and_keeps_the_previous_set(kind: str) -> None:
    """The block goes operational after the apply flag is cleared: 0x2100 is refused (0x08000022,
    pre-operational only); the previous S± (never changed) and the previous 0x2300 stay, verified."""
    with open_link(kind, start=False) as (block, _server, link):
        link.stop_stream()
        block.preset_corrections(Corrections(np.array([2e-5, 0.0, 0.0]), np.zeros(3)), 1_700_000_000, 1)
        previous = link.read_corrections()
        scale = _scale_for(block)

        def go_operational(b: VirtualBlock) -> None:
            b.operational = True

        block.faults.after_write.append((1, go_operational))
        out = write_corrections(link, NEW, STAMP, previous, int(link.read(0x2400, 4)), scale=scale)
        held_s = tuple(float(np.float32(v)) for v in block.accel[:6])
    assert not out.ok and out.rolled_back and out.holds_set == "old", out.message
    assert f"0x{abort.WRONG_STATE:08X}" in out.message or "08000022" in out.message, out.message
    assert held_s == scale.old and block.apply == 1 and block.stamp == 1_700_000_000


# --- the noise gate in a plan session ----------------------------------------------------------------
def test_a_noisy_block_is_no_go_in_a_plan_session_too() -> None:
    """The `noisy-block` scenario (3 × its ARW/VRW spec) in a flip plan on the virtual turntable:
    NO-GO, every ARW and VRW named, nothing written (on main the plan countdown had no noise gate
    and wrote it)."""
    sc = load_scenario("noisy-block")
    with open_link("uart-pty", start=False, spec=sc.spec) as (block, _server, link):
        result = Session(link, load_profile(), sc.spec.site, _config("flip"), turntable=VirtualTurntable(block)).run()
        held = list(block.prelaunch), block.apply
    assert result.status == "no-go", result.message
    for name in ("VRW X", "VRW Y", "VRW Z", "ARW X", "ARW Y", "ARW Z"):
        assert name in result.message
    assert held == ([0.0] * 6, 0)


def test_the_allan_sums_of_two_poses_are_those_of_each_pose() -> None:
    """Two segments with very different means (a turned block): after a gap the running sums are
    exactly those of each segment on its own, and the deviation is the noise's, not the step's."""
    dt = 0.01
    rng = np.random.default_rng(4)
    a = rng.standard_normal((3000, 3)) * 1e-5 + 0.098
    b = rng.standard_normal((2500, 3)) * 1e-5 - 0.098
    both, one, two = AllanAccumulator(dt, 10.0), AllanAccumulator(dt, 10.0), AllanAccumulator(dt, 10.0)
    both.feed(a)
    both.gap()
    both.feed(b)
    one.feed(a)
    two.feed(b)
    one.deviation(), two.deviation()
    dev = both.deviation()
    assert dev is not None
    np.testing.assert_allclose(both._sums, one._sums + two._sums, rtol=1e-9, atol=1e-30)
    np.testing.assert_array_equal(both._counts, one._counts + two._counts)
    # at τ = dt the Allan deviation of white increments of 1e-5 per sample is 1e-5 / dt (a rate)
    assert np.all(np.abs(dev.adev[0] / (1e-5 / dt) - 1.0) < 0.05), dev.adev[0]


# --- the turn between poses: the slew, not a nudge before it ------------------------------------------
def test_a_nudge_before_the_slew_is_not_taken_for_the_slew() -> None:
    """Told the next pose, the operator nudges the launcher (0.3°), it stands still 3 s, then slews
    180°: the session waits for the slew (the stream must turn through half the commanded angle)
    and measures the pose reached. On main the nudge and a second of stillness ended the wait and
    the pose was "not reached" by 179.7° (seen with the noisy block too: its gyro noise read as
    turning pieces queued before the slew, half of the runs)."""
    sc = load_scenario("quiet")
    told: list[str] = []
    with open_link("uart-pty", start=False) as (block, _server, link):

        def on_event(ev: dict) -> None:
            if ev["event"] == "next-pose" and not told:
                told.append(ev["message"])
                now = block.device_time_s
                block.turn(np.array([0.3 * DEG, 0.0, 0.0]), 30 * DEG, 60 * DEG)  # the nudge, ~0.1 s
                slew = np.array([180 * DEG, 0.0, 0.0])
                block.faults.at.append((now + 3.0, lambda b: b.turn(slew, 90 * DEG, 90 * DEG)))

        cfg = _config("flip")  # the default 300 s timeout: an unpaced block runs ahead of the reader by up to a minute
        result = Session(link, load_profile(), sc.spec.site, cfg, on_event=on_event).run()
    assert told
    (turn,) = result.extra["plan"]["turns"]
    assert turn["reached"], result.message
    assert result.status == "written", result.message


# --- accept: the truth at the moment the corrections refer to ----------------------------------------
@pytest.mark.slow
def test_accept_judges_against_the_truth_at_the_end_of_the_last_stage(tmp_path: Path) -> None:
    """`accept wander` (bias random walk): the verdict's truth is the block's truth at the end of
    the session's last stage, wander included (as `demo` compares), not the power-up's constant
    part (on main: ``block.truth()``, off by the wander)."""
    from sinsbench.commands.accept import _one
    from sinsbench.sim.harness import new_block

    short = dict(align_seconds=10.0, stage_seconds=5.0, mark_seconds=1.0, settle_seconds=1.0)
    v = _one("wander", tmp_path, "batch", config=short)
    sc = load_scenario("wander")
    again = new_block(sc.spec, sc.seed, "uart-pty", load_profile())  # the same power-up, read offline
    again.skip_to(round(v["result"].windows.stages[-1].last[1] * 1e-6 * again.rate_hz))
    at_end, constant = again.truth_now(), again.truth()
    np.testing.assert_allclose(v["truth"]["f_b_m_s2"], at_end.f_b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(v["truth"]["g_b_rad_s"], at_end.g_b, rtol=0, atol=1e-15)
    assert np.max(np.abs(at_end.g_b - constant.g_b)) > 0  # the two truths differ: the test can fail


def test_the_confirmation_shows_the_scale_factors_before_and_after_in_ppm() -> None:
    """The prompt of a plan session that writes S±: each S± now, to write, its change and 1σ in ppm,
    and that f_b is the bias alone."""
    from rich.console import Console

    from sinsbench.console import render_confirm
    from sinsbench.session.view import ConfirmState

    terms = [
        {"name": f"{p} {a}", "previous": 1.0001, "new": 1.0001 * (1 + 3e-4), "change_ppm": 300.0, "sigma_ppm": 21.5,
         "observable": True}
        for p in ("S+", "S-") for a in "XYZ"
    ]  # fmt: skip
    c = ConfirmState([], (Corrections(), 0, 0), 60.0, 1e9, scale=terms)
    con = Console(file=None, width=200, record=True)
    con.print(render_confirm(c, now=0.0))
    text = con.export_text()
    assert "0x2100 subs 1–6" in text and "not stored" in text
    assert "S- Z" in text and "1.000100000" in text and "+300.0 ppm" in text and "21.5 ppm" in text
    assert "f_b above is the bias alone" in text
