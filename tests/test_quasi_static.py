"""Quasi-static stillness: a launcher that sways and a pad that vibrates are
still, a bump that turns the block, a slew, a push or a jolt are not. On the simulator's arrays
through the detector the session uses (settle, alignment, stages), then end to end through the
real links."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.attitude import parse_axis
from sinsbench.core.error_model import compensate
from sinsbench.core.motion import MotionMonitor, check_motion
from sinsbench.core.review_limits import ReviewLimits
from sinsbench.core.units import DEG, G0, MG
from sinsbench.sim.physics import BlockSpec, Bump, Sway, SwayMode, Vibration, simulate
from sinsbench.sim.scenarios import load_scenario

ARCMIN = DEG / 60
LIMITS = ReviewLimits().still  # the shipped defaults
SETTLE_S, ALIGN_S, STAGE_S = 20.0, 40.0, 40.0


def pad(f_hz: float = 0.3, amp: float = 2 * ARCMIN, circular: bool = False, rate_hz: float = 200.0, **kw) -> BlockSpec:
    """The quiet block on a launcher swaying ``amp`` (peak) at ``f_hz``, 20 m above the pivot,
    with 0.01 g rms pad vibration on every axis over 20–200 Hz (what the sample rate carries)."""
    sc = load_scenario("quiet").spec
    hi = min(200.0, 0.45 * rate_hz)
    vib = Vibration(None, 0.01**2 / (hi - 20.0), (20.0, hi), 0.0, 1e6)  # 0.01 g rms per axis in the band
    if circular:  # the same peak as a vector, turning round the vertical: both axes at once
        a = amp / np.sqrt(2)
        modes = (SwayMode(np.array([1.0, 0, 0]), a, f_hz), SwayMode(np.array([0, 1.0, 0]), a, f_hz, np.pi / 2))
    else:
        modes = (SwayMode(np.array([0.6, 0.8, 0]), amp, f_hz, 0.7),)
    return replace(sc, rate_hz=rate_hz, sway=Sway(modes, lever_arm_m=20.0), vibrations=(vib,), **kw)


def session_arrays(spec: BlockSpec, seed: int = 3):
    """Compensated increments (m/s, rad) of settle, alignment and stage, as the session cuts them."""
    rec = simulate(spec, SETTLE_S + ALIGN_S + STAGE_S, seed)
    DV, DTH = compensate(rec.dv_raw, rec.dth_raw, rec.dt, spec.lab)
    a, b = round(SETTLE_S / rec.dt), round((SETTLE_S + ALIGN_S) / rec.dt)
    return rec.dt, (DV[:a], DTH[:a]), (DV[a:b], DTH[a:b]), (DV[b:], DTH[b:])


def judge(spec: BlockSpec, seed: int = 3, limits=LIMITS):
    """(settle, alignment, stages) checks, the stage fed in 50 ms pieces as the session does."""
    dt, settle, align, stage = session_arrays(spec, seed)
    w_earth = float(np.linalg.norm(spec.site.w_ie_t()))
    s = check_motion(*settle, dt, limits, w_earth=w_earth)
    a = check_motion(*align, dt, limits)
    mon = MotionMonitor(dt, align[0].mean(0) / dt, align[1].mean(0) / dt, limits)
    mon.seed(*align)
    step = round(0.05 / dt)
    checks = [mon.feed(stage[0][i : i + step], stage[1][i : i + step]) for i in range(0, stage[0].shape[0], step)]
    moving = [c for c in checks if c.moving]
    worst = max(checks, key=lambda c: c.angle_dev)
    return s, a, (moving[0] if moving else worst), checks, (dt, stage)


@pytest.mark.parametrize(("f_hz", "circular"), [(0.1, False), (0.14, False), (0.95, False), (0.14, True)])
def test_sway_up_to_2_arcmin_at_20_m_with_pad_vibration_is_still(f_hz: float, circular: bool) -> None:
    settle, align, stage, _, (dt, (_, dth)) = judge(pad(f_hz, circular=circular))
    for c in (settle, align, stage):
        assert not c.moving, c.reason
    # the old test's figures: this sway's 1 s mean rate is far beyond its 0.005 °/s
    one_s = dth[: (dth.shape[0] // 200) * 200].reshape(-1, 200, 3).mean(1) / dt
    assert np.linalg.norm(one_s - dth.mean(0) / dt, axis=1).max() > 0.005 * DEG
    # and what is left in the quasi-static figures leaves margin to the limits
    assert stage.angle_dev < 0.6 * LIMITS.angle and stage.accel_dev < 0.8 * LIMITS.accel
    assert stage.scatter < LIMITS.scatter


def test_pad_vibration_20_to_200_hz_at_1000_hz_with_sway_is_still() -> None:
    settle, align, stage, _, _ = judge(pad(0.65, rate_hz=1000.0))
    assert not (settle.moving or align.moving or stage.moving), (settle.reason, align.reason, stage.reason)


def _turn(t: float, deg: float, peak: float = 0.2, duration: float = 0.5) -> Bump:
    """A knock at ``t`` s with a small jolt (its scatter alone is no motion) and a turn of ``deg`` about +Z."""
    return Bump(t, parse_axis("+Y"), peak, duration, deg * DEG, parse_axis("+Z"))


def test_a_005_deg_bump_under_sway_in_a_stage_is_a_net_turn() -> None:
    t_bump = SETTLE_S + ALIGN_S + 15.0
    _, _, stage, checks, _ = judge(pad(0.3, bumps=(_turn(t_bump, 0.05),)))
    assert stage.moving and "net turn" in stage.reason, stage.reason
    first = next(i for i, c in enumerate(checks) if c.moving) * 0.05  # s into the stage
    assert 15.0 < first < 15.0 + LIMITS.window_s + 1.0
    # the same sway without the bump: still (the turn is what moved)
    assert not judge(pad(0.3))[2].moving


def test_a_005_deg_bump_in_the_middle_of_the_alignment_is_a_net_turn() -> None:
    _, align, _, _, _ = judge(pad(0.14, bumps=(_turn(SETTLE_S + 20.0, 0.05),)))
    assert align.moving and "net turn" in align.reason, align.reason


def test_a_slew_is_motion_in_the_settle_and_in_a_stage() -> None:
    # 0.01 °/s on average for 40 s from power-up: the settle's rate is off the Earth rate
    settle, _, _, _, _ = judge(pad(0.3, bumps=(Bump(0.0, parse_axis("+Y"), 0.0, 40.0, 0.4 * DEG, parse_axis("+X")),)))
    assert settle.moving and "turning" in settle.reason, settle.reason
    # 0.01 °/s for 10 s in a stage (0.1°, no jolt at all)
    slew = Bump(SETTLE_S + ALIGN_S + 20.0, parse_axis("+Y"), 0.0, 10.0, 0.1 * DEG, parse_axis("+Z"))
    _, _, stage, _, _ = judge(pad(0.3, bumps=(slew,)))
    assert stage.moving and "net turn" in stage.reason, stage.reason


def test_a_push_and_a_jolt_are_motion() -> None:
    dt, _, align, (DV, DTH) = session_arrays(pad(0.3))
    mon = MotionMonitor(dt, align[0].mean(0) / dt, align[1].mean(0) / dt, LIMITS)
    mon.seed(*align)
    pushed = DV.copy()
    pushed[round(20 / dt) : round(35 / dt), 1] += 3 * MG * dt  # carried: 3 mg for 15 s
    c = mon.feed(pushed, DTH)
    assert c.moving and "mean specific force" in c.reason, c.reason
    jolt = pad(0.3, bumps=(Bump(SETTLE_S + ALIGN_S + 20.0, parse_axis("+Y"), 0.3 * G0, 0.2),))
    _, _, stage, _, _ = judge(jolt)
    assert stage.moving and "jolt" in stage.reason, stage.reason


# --- end to end, through the real links -----------------------------------------------------------
from sinsbench.session.runner import SessionConfig  # noqa: E402

from .test_session import run  # noqa: E402

SWAY_SESSION = SessionConfig(align_seconds=30, stages=2, stage_seconds=10, mark_seconds=1, settle_seconds=2, yes=True)


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "scenario"), [("uart-pty", "pad-sway"), ("can-virtual", "gusty")])
def test_a_swaying_launcher_is_not_motion_end_to_end(kind: str, scenario: str, tmp_path: Path) -> None:
    # gusty: 2′ of modes and gusts at 0.1-1 Hz, 20 m above the pivot, 0.01 g pad vibration; at
    # 200 Hz here (its 1000 Hz block simulates a minute ahead, slower than a loaded CI's 5 s of
    # patience; the 1000 Hz vibration is the array test's above)
    events: list[dict] = []
    spec = load_scenario(scenario).spec
    spec = replace(spec, rate_hz=200.0)
    result, _, _, _ = run(kind, tmp_path, SWAY_SESSION, spec=spec, on_event=events.append)
    assert result["status"] in ("written", "no-go"), result["message"]  # the estimate's σ is not this test's
    assert result["motion_events"] == 0 and result["restarts"] == 0, result["message"]
    assert not [e for e in events if e["event"] == "motion"]
    # a block at a steady temperature does not wait for a warm-up
    done = [e for e in events if e["event"] == "temperature"]
    assert done and done[0]["waited_s"] == 0.0 and not [e for e in events if e["event"] == "warm-up"]


@pytest.mark.slow
def test_a_005_deg_bump_under_sway_restarts_the_stage_end_to_end(tmp_path: Path) -> None:
    # the stage starts after the settle (20 s) and the alignment (30 s) of device time, and the
    # UART block runs ahead of the session by at most its queue (10 s): 10 s into a 30 s stage
    config = replace(SWAY_SESSION, stages=1, stage_seconds=30, mark_seconds=3)
    events: list[dict] = []
    spec = pad(0.3, bumps=(_turn(SETTLE_S + 30.0 + 10.0, 0.05),))
    result, _, _, _ = run("uart-pty", tmp_path, config, spec=spec, on_event=events.append)
    motions = [e for e in events if e["event"] == "motion"]
    assert result["restarts"] == 1 and len(motions) == 1, result["message"]
    assert "stage 1" in motions[0]["message"] and "net turn" in motions[0]["message"], motions[0]
