"""A session that runs a pose plan: the virtual block turned by its turntable with a
launcher's slew (physics and both links), the session's turns between the poses (told, driven,
waited for, measured from the block's own gyros and checked against the plan), a pose that was not
reached, ``demo --plan`` end to end on both links, and the console during a turn."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from sinsbench.cli import main
from sinsbench.commands.common import STATUS_EXIT
from sinsbench.core.attitude import rotation_matrix
from sinsbench.core.error_model import compensate
from sinsbench.errors import SessionAborted
from sinsbench.estimators.dwells import PoseNotReachedError
from sinsbench.files.device_profile import load_profile
from sinsbench.session.poses import integrate_turn
from sinsbench.session.runner import Session, SessionConfig
from sinsbench.session.view import LiveView
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.physics import Slew, simulate
from sinsbench.sim.scenarios import load_scenario
from sinsbench.sim.turntable import VirtualTurntable

from .conftest import open_link

DEG = math.pi / 180.0
SHORT = ["--align-seconds", "10", "--stage-seconds", "5", "--mark-seconds", "1", "--settle-seconds", "1"]
"""A short session: 10 s alignment, 5 s stages, 1 s settle."""
FAST_SLEW = ["--slew-rate", "90"]
"""A table turning at 90 °/s (ramp 1 s): a 180° flip in 3 s of device time."""


def _short_config(plan: str, **kw: object) -> SessionConfig:
    base = dict(
        align_seconds=10.0, stages=1, stage_seconds=5.0, mark_seconds=1.0, settle_seconds=1.0, yes=True, plan=plan,
        slew_rate_rad_s=90 * DEG,
    )
    base.update(kw)
    return SessionConfig(**base)  # type: ignore[arg-type]


# --- the slew: physics, array level ---------------------------------------------------------------
def test_a_slew_accelerates_cruises_and_decelerates_to_exactly_its_turn() -> None:
    s = Slew(10.0, np.array([1.0, 0.0, 0.0]), math.pi, 3 * DEG, 3 * DEG)  # a launcher: 3 °/s, 3 °/s²
    t = np.arange(0.0, 90.0, 0.005)
    th = s.angle(t)
    rate = np.diff(th) / 0.005
    assert s.duration_s == pytest.approx(61.0) and s.end_s == pytest.approx(71.0)  # 180/3 + one ramp
    assert th[t < 10.0].max() == 0.0 and th[t >= s.end_s].min() == math.pi  # exact at rest, before and after
    assert rate.max() <= 3 * DEG + 1e-12 and rate.min() >= 0.0
    assert np.abs(np.diff(rate) / 0.005).max() <= 3 * DEG * 1.001
    short = Slew(0.0, np.array([0.0, 0.0, 1.0]), -2 * DEG, 3 * DEG, 3 * DEG)  # too short to reach the rate
    assert short.duration_s == pytest.approx(2 * math.sqrt(2 / 3)) and short.angle(np.array([5.0]))[0] == -2 * DEG


def test_the_simulated_block_measures_its_turn_and_reads_gravity_in_the_new_pose() -> None:
    """The gyros integrate to the commanded turn (the simulator's truth), the samples before the
    slew are those of the block never turned, and a block tilted 0.1° keeps its tilt about the
    turned axis: a flip reverses it in body axes (what separates a bias from a tilt)."""
    spec = load_scenario("quiet").spec
    up = np.array([1.0, 0.0, 0.0]) + np.array([0.0, 1.0, 0.0]) * 0.1 * DEG
    spec = replace(spec, up_b=up / np.linalg.norm(up))
    still = simulate(spec, 16.0, seed=3)
    turned_spec = replace(spec, slews=(Slew(5.0, np.array([1.0, 0.0, 0.0]), math.pi, 30 * DEG, 30 * DEG),))
    rec = simulate(turned_spec, 16.0, seed=3)
    k = round(5.0 / rec.dt)
    assert np.array_equal(rec.dv_counts[:k], still.dv_counts[:k])
    assert np.array_equal(rec.dth_counts[:k], still.dth_counts[:k])
    DV, DTH = compensate(rec.dv_raw, rec.dth_raw, rec.dt, spec.lab)
    C0, C1 = rec.C_bt[0], rec.C_bt[-1]
    measured, C_meas = integrate_turn(DTH, rec.dt, C0, spec.site.w_ie_t())
    np.testing.assert_allclose(C_meas, rotation_matrix(measured) @ C0, atol=1e-12)
    true_turn = C1 @ C0.T
    err = rotation_matrix(measured) @ true_turn.T
    assert np.degrees(np.arccos(np.clip((np.trace(err) - 1) / 2, -1, 1))) < 0.05  # the gyros' own drift over 16 s
    f_end = DV[-600:].mean(0) / rec.dt  # the last 3 s, after the slew
    np.testing.assert_allclose(f_end, C1.T @ [0.0, 0.0, spec.site.g], atol=2e-3)
    assert C1[2, 1] == pytest.approx(-C0[2, 1], rel=1e-6)  # the body's tilt about X reversed by the flip


def test_the_virtual_turntable_turns_about_the_block_s_axes_and_keeps_the_pose_across_a_power_cut() -> None:
    block = VirtualBlock(load_scenario("quiet").spec, 1, "uart")
    block.next_samples(200)
    table = VirtualTurntable(block)
    C0 = block.attitude()
    table.move(np.array([0.0, -90 * DEG, 0.0]), 45 * DEG)  # the reference axis raised 90°
    assert not table.wait_done(0.0)
    with pytest.raises(Exception, match="still moving"):
        table.move(np.array([0.0, 0.0, 1.0]), 45 * DEG)
    block.next_samples(round(table.slews[-1].duration_s * 200) + 1)
    assert table.wait_done(0.0)
    C1 = block.attitude()
    np.testing.assert_allclose(C1, rotation_matrix(np.array([0.0, -90 * DEG, 0.0])) @ C0, atol=1e-12)
    np.testing.assert_allclose(table.angles, [0.0, -90 * DEG, 0.0])
    block.power_cut()  # the block boots where it was turned to, not back in its first pose
    np.testing.assert_allclose(block.attitude(), C1, atol=1e-12)


def test_a_move_told_the_session_s_present_starts_at_the_same_block_time_however_far_the_block_ran_ahead() -> None:
    """An unpaced block runs ahead of the host by what the link holds queued (7–17 s of block time
    in a loaded bench-plan run): a move "now" started wherever the block had got to, so a fixed seed
    put other samples in the next pose's stages each run. Told the block time of the last sample the
    session read, the virtual table starts ``start_lead_s`` after it, whatever the block's present;
    one the block has already run beyond starts at its present and is listed as late."""
    turn, rate = np.array([180 * DEG, 0.0, 0.0]), 90 * DEG
    starts = []
    for ahead_s in (0.5, 7.0, 17.0):
        block = VirtualBlock(load_scenario("quiet").spec, 1, "uart")
        block.next_samples(round((30.0 + ahead_s) * 200))  # the session has read to 30 s
        table = VirtualTurntable(block, start_lead_s=20.0)
        table.move(turn, rate, at_s=30.0)
        starts.append(table.slews[-1].time_s)
        assert table.late_starts == []
        block.next_samples(round((20.0 - ahead_s + table.slews[-1].duration_s) * 200) + 1)
        assert table.wait_done(0.0)
    assert starts == [50.0, 50.0, 50.0]
    block = VirtualBlock(load_scenario("quiet").spec, 1, "uart")
    block.next_samples(round(55.0 * 200))  # 25 s ahead of the 30 s read: beyond the lead
    table = VirtualTurntable(block, start_lead_s=20.0)
    table.move(turn, rate, at_s=30.0)
    assert table.slews[-1].time_s == pytest.approx(55.0) and table.late_starts == [(50.0, pytest.approx(55.0))]
    with pytest.raises(ValueError, match="start_lead_s"):
        VirtualTurntable(block, start_lead_s=-1.0)


def test_accept_compares_the_bias_written_with_the_scale_factors_against_the_bias_alone() -> None:
    """With its S± written into 0x2100 a plan session writes the bias alone into 0x2300, with the
    bias' own σ; accept's truth for it is then the block's with the true S± in RAM, not with the
    written ones (their error, folded in at the launch pose, is δS·g on the vertical axis: on main
    the f_b Z of ``accept bench-plan`` missed by −3.65, +3.19, −3.97σ over seeds 1–3, its S−Z by
    1.35, −1.37, 1.83σ)."""
    from sinsbench.commands.accept import acceptance_truth
    from sinsbench.core.units import PPM, UG

    sc = load_scenario("scale-drift")
    spec = replace(sc.spec, up_b=np.array([0.0, 0.0, -1.0]))  # the bench plan's launch pose: −Z up
    block = VirtualBlock(spec, 1, "uart")
    block.next_samples(2000)
    true, lab = spec.true.accel, spec.lab.accel
    bias_alone = acceptance_truth(block, scale_written=True)  # the RAM still holds the stored set here
    # as a session writes them: each S± 1e-4 off the truth (a few σ of a short plan)
    block.write(*block.od.objects.stream_state, 0)  # pre-operational, as the write-back has it
    od = block.od.objects.accelerometer
    for i, v in enumerate(np.r_[true.scale_pos * (1 + 100 * PPM), true.scale_neg * (1 - 100 * PPM)]):
        block.write(od, i + 1, float(v))
    got = acceptance_truth(block, scale_written=True)
    np.testing.assert_allclose(got.f_b, bias_alone.f_b, atol=0.01 * UG)  # whatever S± the RAM holds
    np.testing.assert_allclose(got.g_b, block.truth_now().g_b, atol=1e-15)
    # the bias alone: what the block was given (drift, turn-on, wander) less the stored set's, no scale term
    assert np.all(np.abs(got.f_b - (true.bias - lab.bias)) < 100 * UG)
    folded = block.truth_now()  # the RAM set's own truth: the written S−Z's error times g on Z
    assert abs((folded.f_b - got.f_b)[2]) == pytest.approx(100 * PPM * spec.site.g, rel=0.01)
    np.testing.assert_allclose(acceptance_truth(block, scale_written=False).f_b, folded.f_b)


# --- the session, through real links --------------------------------------------------------------
def _events(out: str) -> list[dict]:
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


@pytest.mark.slow
@pytest.mark.parametrize("link", ["uart", "canopen"])
def test_demo_plan_flip_runs_end_to_end(link: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``sinsbench demo --plan flip --yes``: the virtual turntable flips the block between the
    poses, the session tells the next pose, measures the 180° the block turned and writes; with
    the two poses every gyro correction is observable, and of the accelerometers only the vertical:
    the plan states no mount, and the gyros know the turn's axis too coarsely to separate the
    horizontal biases from the tilt (written 0)."""
    # 10 s stages: with 5 s the horizontal f_b's σ (~16 µg, the noise bound) sits at the observable
    # threshold (17.7 µg: sin 10° of the 0.1 mg prior) and one run in several flagged f_b Z unobservable
    rc = main(["demo", "--link", link, "--plan", "flip", "--stages", "1", "--yes", "--json", "--history", "off",
               "--record", str(tmp_path / "r"), *SHORT, "--stage-seconds", "10", *FAST_SLEW])  # fmt: skip
    out = capsys.readouterr().out
    evs = _events(out)
    result = evs[-1]
    assert rc == 0 and result["status"] == "written", result["message"]
    kinds = [e.get("event") for e in evs]
    assert kinds.index("plan") < kinds.index("next-pose") < kinds.index("turned") < kinds.index("review")
    preview = next(e for e in evs if e.get("event") == "plan")["preview"]  # told before the countdown
    assert any("accelerometer f_b: observable along 1 direction(s)" in ln for ln in preview)
    nxt = next(e for e in evs if e.get("event") == "next-pose")
    assert "180.0° in azimuth" in nxt["message"] and nxt["turntable"] == "virtual"
    (turn,) = result["plan"]["turns"]
    assert turn["reached"] and np.degrees(turn["error_rad"]) < 0.2
    assert np.linalg.norm(turn["measured_t_rad"]) == pytest.approx(math.pi, abs=0.2 * DEG)
    assert not any(e.get("event") == "motion" for e in evs)  # the slew is expected, not a bump
    c = result["corrections"]
    assert c["f_b"]["observable"] == [True, False, False] and all(c["g_b"]["observable"])
    stages = [e for e in evs if e.get("event") == "stage"]
    assert [e["index"] for e in stages] == [1, 2]  # one stage per pose (--stages 1)
    assert main(["replay", str(tmp_path / "r")]) == 0  # the record reproduces the plan's fit, pose by pose
    assert "identical to the session's corrections" in capsys.readouterr().out


def test_a_slew_that_misses_its_pose_by_5_degrees_stops_the_session(tmp_path: Path) -> None:
    """The virtual turntable turns 185° where the plan commands 180° (and says 180°): the block's
    own gyros show it, the session stops with what was measured, nothing is written (exit 6)."""
    sc = load_scenario("quiet")
    seen: list[dict] = []
    with open_link("uart-pty", start=False) as (block, _server, link):
        table = VirtualTurntable(block, miss_rad=5 * DEG)
        cfg = _short_config("flip", plan_stages=1)
        result = Session(link, load_profile(), sc.spec.site, cfg, on_event=seen.append, turntable=table).run()
        held = list(block.prelaunch), block.apply
    assert result.status == "aborted" and STATUS_EXIT[result.status] == 6
    assert "pose 2 ('flipped 180°') not reached: the block turned" in result.message
    assert "-175.0" in result.message and result.written is None  # 185°: what was measured
    (turn,) = result.extra["plan"]["turns"]
    assert not turn["reached"] and np.degrees(turn["error_rad"]) == pytest.approx(5.0, abs=0.2)
    assert turn["distance_sigma"] > 10
    assert held == ([0.0] * 6, 0)  # nothing written
    assert max(e["index"] for e in seen if e["event"] == "stage") == 1  # none in the missed pose
    assert issubclass(PoseNotReachedError, SessionAborted)


@pytest.mark.slow
def test_without_a_turntable_the_operator_is_told_what_to_turn_and_a_short_turn_is_caught() -> None:
    """No turntable: the session tells what to turn and waits for the block to turn and settle.
    An operator who turns the launcher 175° where the plan says 180° is caught (over CANopen)."""
    sc = load_scenario("quiet")
    told: list[str] = []
    with open_link("can-virtual", start=False) as (block, _server, link):

        def on_event(ev: dict) -> None:
            if ev["event"] == "next-pose" and not told:
                told.append(ev["message"])  # the operator turns the launcher about its azimuth axis (body X here)
                block.turn(np.array([175 * DEG, 0.0, 0.0]), 60 * DEG, 60 * DEG)

        cfg = _short_config("flip", settle_timeout_s=60.0, plan_stages=1)
        result = Session(link, load_profile(), sc.spec.site, cfg, on_event=on_event).run()
    assert told and "turn the launcher 180.0° in azimuth" in told[0]
    (turn,) = result.extra["plan"]["turns"]
    assert result.status == "aborted" and "not reached" in result.message, result.message
    assert not turn["reached"] and np.degrees(turn["error_rad"]) == pytest.approx(5.0, abs=0.2)


@pytest.mark.slow
def test_demo_six_position_runs_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The six-position bench plan: each body axis up and down, five turns measured and reached."""
    rc = main(["demo", "--plan", "six-position", "--stages", "1", "--yes", "--json", "--history", "off",
               "--record", str(tmp_path / "r"), *SHORT, *FAST_SLEW])  # fmt: skip
    evs = _events(capsys.readouterr().out)
    result = evs[-1]
    assert rc == 0 and result["status"] == "written", result["message"]
    turns = result["plan"]["turns"]
    assert len(turns) == 5 and all(t["reached"] for t in turns)
    ups = [e["message"].rsplit("then ", 1)[1] for e in evs if e.get("event") == "next-pose"]
    assert sorted(ups) == sorted(f"{s}{a} points up" for s in "+-" for a in "XYZ" if s + a != "+X")  # from +X up


# --- the options and the console --------------------------------------------------------------------
def test_plan_options_are_checked_before_a_link_opens(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--plan", "no-such-plan", "--yes", *SHORT]) == 3  # no such plan file
    assert "no-such-plan" in capsys.readouterr().err
    assert main(["demo", "--plan", "flip", "--estimator", "paper", "--yes", *SHORT]) == 2
    assert "single-pose only" in capsys.readouterr().err
    assert main(["demo", "--plan", "launcher-flip", "--stages", "2", "--yes", *SHORT]) == 2
    assert "gives each pose's stages itself" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[[dwell]]\nstages = 1\n[[dwell]]\nstages = 1\n')
    assert main(["demo", "--plan", str(bad), "--yes", *SHORT]) == 3
    assert "bad.toml" in capsys.readouterr().err


def test_the_console_tells_the_next_pose_and_the_slew_is_no_trouble() -> None:
    from sinsbench.console import render

    v = LiveView(phase="turn", stages=4, stage=2, rate_hz=200.0, stage_samples=1000, plan="flip", dwell=2, dwells=2)
    v.message = "next pose: 2 of 2 (flipped 180°): turn the launcher 180.0° in azimuth — waiting for the slew to end"
    v.still = False
    con = Console(file=None, width=160, record=True)
    con.print(render(v, now=0.0, wall=0.0))
    text = con.export_text()
    assert "turn the launcher 180.0° in azimuth" in text and "plan flip: pose 2 of 2" in text
    assert "turning (the plan's slew: expected)" in text
    assert "TROUBLE" not in text and v.trouble(now=0.0) == []
    v.phase = "stage 3"
    assert "the block is moving" in v.trouble(now=0.0)  # outside a turn, motion is trouble still


@pytest.mark.slow
def test_accept_bench_plan_passes_against_the_truth_in_its_launch_pose(tmp_path: Path) -> None:
    """``accept bench-plan`` (the six-position bench plan over a pty, on the virtual turntable):
    written, every observable correction within 4σ of the simulator's truth in the launch pose,
    and the block navigates better with what it holds (a short session)."""
    from sinsbench.commands.accept import _one

    short = dict(align_seconds=10.0, stage_seconds=5.0, mark_seconds=1.0, settle_seconds=1.0, slew_rate_rad_s=90 * DEG)
    v = _one("bench-plan", tmp_path, "batch", config=short)
    assert v["pass"], v["checks"]
    assert v["plan"] == "bench-six" and len(v["result"].extra["plan"]["turns"]) == 5
    sf = v["result"].extra["scale_factors"]  # the scale-drift block's S±: written into 0x2100, within 4σ
    assert all(t["observable"] for t in sf["terms"]) and np.all(np.abs(v["result"].extra["acceptance_z_scale"]) < 4)
    nav = v["navigation_60s"]
    assert nav["with what the block holds"] < nav["lab set only"]
    # each turn starts a fixed block time after the pose's last stage, however far the unpaced block
    # has run ahead of the session (the same seed, the same samples in every pose), unless the session
    # told it only after that block time (a machine so loaded the block ran UNPACED_LEAD_S ahead):
    # then the turn is listed late, with the block time it did start at
    from sinsbench.sim.turntable import UNPACED_LEAD_S

    r = v["result"]
    ends = [w.last[1] * 1e-6 for w in r.windows.stages[:-1]]
    late = {round(want, 6): actual for want, actual in r.extra["late_turn_starts_s"]}
    assert len(r.extra["turn_starts_s"]) == len(ends)
    for start, end in zip(r.extra["turn_starts_s"], ends, strict=True):
        want = end + UNPACED_LEAD_S
        if round(want, 6) in late:
            assert start == late.pop(round(want, 6)) and start > want
        else:
            assert start == pytest.approx(want, rel=0, abs=1e-9)
    assert not late  # every late start is one of the turns


@pytest.mark.slow
def test_a_block_half_a_degree_off_square_completes_six_positions_turned_as_the_console_says() -> None:
    """No turntable; the block stands 0.5° off square and the operator turns exactly as the console
    says (each commanded angle about the tangent axis it names, not about the block's own axis: the
    two differ by twice the tilt). Every pose is reached, the S± are written and verified."""
    sc = load_scenario("quiet")
    up = np.asarray(sc.spec.up_b, dtype=float)
    side = np.cross(up, [0.3, 0.5, 0.8])
    side /= np.linalg.norm(side)
    spec = replace(sc.spec, up_b=up * math.cos(0.5 * DEG) + side * math.sin(0.5 * DEG))
    told: list[np.ndarray] = []
    with open_link("can-virtual", start=False, spec=spec) as (block, _server, link):

        def on_event(ev: dict) -> None:
            if ev["event"] == "next-pose":  # about the tangent axis the console names, by its angle
                turn_t = np.asarray(ev["turn_t_rad"], dtype=float)
                told.append(turn_t)
                block.turn(block.attitude().T @ turn_t, 90 * DEG, 90 * DEG)

        cfg = _short_config("six-position", settle_timeout_s=60.0, plan_stages=1)
        result = Session(link, load_profile(), sc.spec.site, cfg, on_event=on_event).run()
    assert result.status == "written", result.message
    turns = result.extra["plan"]["turns"]
    assert len(told) == 5 and len(turns) == 5 and all(t["reached"] for t in turns)
    assert result.extra["scale_factors"]["terms"]  # the S± went to 0x2100 with 0x2300, verified


@pytest.mark.slow
def test_a_block_5_degrees_off_square_flipped_about_the_vertical_writes_0_for_the_horizontal_f_b() -> None:
    """``--plan flip`` with the operator slewing the launcher 180° about the local vertical, the
    block 5° off square on it: gravity in body axes is the same in both poses, so the horizontal
    accelerometer biases are not separated; the session says so and writes 0 for them (an
    assumed body-axis turn wrote +10 and +12 µg against a truth of −122 and +85), verified."""
    sc = load_scenario("quiet")
    up = np.asarray(sc.spec.up_b, dtype=float)
    side = np.cross(up, [0.3, 0.5, 0.8])
    side /= np.linalg.norm(side)
    spec = replace(sc.spec, up_b=up * math.cos(5 * DEG) + side * math.sin(5 * DEG))
    with open_link("can-virtual", start=False, spec=spec) as (block, _server, link):

        def on_event(ev: dict) -> None:
            if ev["event"] == "next-pose":  # about the true vertical, as the console says
                block.turn(block.attitude().T @ np.asarray(ev["turn_t_rad"], dtype=float), 90 * DEG, 90 * DEG)

        cfg = _short_config("flip", settle_timeout_s=60.0, plan_stages=1)
        result = Session(link, load_profile(), sc.spec.site, cfg, on_event=on_event).run()
        C_bt = block.attitude()
        held = np.array(block.prelaunch[:3])
    assert result.status == "written", result.message
    assert result.extra["plan"]["turns"][0]["reached"]
    assert result.corrections is not None
    D = np.atleast_2d(result.corrections.f_b.observable_directions_b)
    assert D.shape[0] == 1 and abs(float((C_bt @ D[0])[2])) > 0.9999  # the vertical only
    written_t = C_bt @ held  # what the block holds, in the tangent frame
    assert np.hypot(written_t[0], written_t[1]) < 0.5e-6 * 9.8  # horizontal: 0 (float32 in 0x2300)
