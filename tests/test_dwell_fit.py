"""The one fit over all the dwells of a pose plan (sinsbench.estimators.dwells) against the truth
the simulator injected: each dwell simulated by sinsbench.sim.physics.simulate at the plan's
attitude (no slew offline), one power-up. Array-level, seeded, short stages."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from bench.plans import simulate_plan, spec_at, truth
from sinsbench.core.attitude import parse_axis, rotation_matrix
from sinsbench.core.countdown import Countdown
from sinsbench.core.plan import Plan, builtin_plan
from sinsbench.core.site import Site
from sinsbench.core.units import DEG_PER_H, DEG_PER_SQRT_H, PPM, UG, UG_PER_SQRT_HZ
from sinsbench.estimators.batch import BatchEstimator
from sinsbench.estimators.dwells import (
    PlanConfig,
    PlanEstimate,
    PlanEstimator,
    PoseNotReachedError,
    plan_information,
    run_on_dwells,
)
from sinsbench.files.coefficient_file import load_coefficients
from sinsbench.sim.physics import BlockSpec, NoiseModel, SimRecord, drifted, simulate

STAGE = 20.0
ALIGN = 20.0
RATE = 100.0
SITE = Site(math.radians(35.69), 1190.0, math.radians(47.0), parse_axis("+Y"))
NOISE = NoiseModel(
    accel_vrw=50.0 * UG_PER_SQRT_HZ,
    gyro_arw=0.02 * DEG_PER_SQRT_H,
    accel_turn_on=30.0 * UG,
    gyro_turn_on=0.2 * DEG_PER_H,
)
LAB = load_coefficients("sins-r1-lab")
# horizontal biases far beyond the noise, so a fit that cannot see them misses by many sigma
ACCEL_DRIFT = np.array([60.0, -150.0, 120.0]) * UG
GYRO_DRIFT = np.array([1.2, -1.8, 0.9]) * DEG_PER_H
SCALE_POS = np.array([120.0, -80.0, 60.0]) * PPM
SCALE_NEG = np.array([-50.0, 90.0, 70.0]) * PPM


MOUNT = 2.0 * math.pi / 648000  # 2″: the bearing's mount to the block, stated


def _spec(scale: bool = False, rate: float = RATE) -> BlockSpec:
    true = drifted(LAB, ACCEL_DRIFT, GYRO_DRIFT, SCALE_POS if scale else None, SCALE_NEG if scale else None)
    return BlockSpec(SITE, np.array([1.0, 0.0, 0.0]), LAB, true, NOISE, rate)


def _fit(
    spec: BlockSpec, plan: Plan, recs: list[SimRecord], stage: float = STAGE, align: float = ALIGN
) -> tuple[PlanEstimate, PlanEstimator]:
    est = PlanEstimator(spec.lab, spec.site, spec.dt, Countdown(plan.total_stages, stage), plan, C_bt_nominal=spec.C_bt)
    return run_on_dwells(est, [(r.dv_raw, r.dth_raw) for r in recs], align), est


def _run(plan_name: str, seed: int, scale: bool = False) -> tuple[PlanEstimate, dict, BlockSpec, Plan]:
    """The plan on a square block turned about its own axes (a table it is surveyed square on: the
    mount stated to 2″), each turn missed by a draw of its resolver σ."""
    spec = _spec(scale)
    plan = builtin_plan(plan_name, spec.C_bt, mount_sigma_rad=MOUNT)
    recs = simulate_plan(spec, plan, seed, STAGE, ALIGN)
    e, _ = _fit(spec, plan, recs)
    return e, truth(spec.lab, spec.true, recs[0].turn_on), spec, plan


@pytest.mark.slow
def test_one_pose_plan_is_the_batch_estimate() -> None:
    spec = _spec()
    plan = builtin_plan("still", spec.C_bt)
    recs = simulate_plan(spec, plan, 7, STAGE, ALIGN)
    e, _ = _fit(spec, plan, recs)
    b = BatchEstimator(spec.lab, spec.site, spec.dt, Countdown(3, STAGE))
    r = recs[0]
    n0, n = round(ALIGN / spec.dt), b.stage_samples()
    b.align(r.dv_raw[:n0], r.dth_raw[:n0])
    for k in range(3):
        b.run_stage(r.dv_raw[n0 + k * n : n0 + (k + 1) * n], r.dth_raw[n0 + k * n : n0 + (k + 1) * n])
    eb = b.result()
    # the same to a thousandth of a sigma (the unobservable directions rest on the prior and on
    # the rounding of an ill-conditioned normal matrix)
    assert np.all(np.abs(e.corrections.f_b - eb.corrections.f_b) < 1e-3 * eb.f_sigma_b)
    assert np.all(np.abs(e.corrections.g_b - eb.corrections.g_b) < 1e-3 * eb.g_sigma_b)
    np.testing.assert_allclose(e.f_sigma_b, eb.f_sigma_b, rtol=1e-6)
    np.testing.assert_allclose(e.g_sigma_b, eb.g_sigma_b, rtol=1e-6)
    np.testing.assert_allclose(e.observability.f_directions_b, eb.observability.f_directions_b, atol=1e-4)


def test_flip_observes_and_finds_every_bias() -> None:
    e, t, spec, plan = _run("flip", 11)
    assert e.f_observable_b.all() and e.g_observable_b.all()
    z_f = (e.corrections.f_b - t["f"]) / e.f_sigma_b
    z_g = (e.corrections.g_b - t["g"]) / e.g_sigma_b
    assert np.all(np.abs(z_f) < 4.5), z_f
    assert np.all(np.abs(z_g) < 4.5), z_g
    # the horizontal drift is 60–150 µg; the fit's sigma is the plan's bound, not the prior
    info = plan_information(plan, spec.site, spec.C_bt, NOISE, STAGE, ALIGN, gyro_turns=False)
    np.testing.assert_allclose(e.f_sigma_b, info.bounds.f, rtol=0.35)
    assert np.all(e.f_sigma_b < 20 * UG)
    # what 0x2300 takes is the whole correction: the observable projection is all of it
    np.testing.assert_allclose(e.observable_corrections().f_b, e.corrections.f_b, atol=1e-12)
    # one pose of the same data cannot see the horizontal biases: the batch fit flags them
    r = simulate(spec, ALIGN + 2 * STAGE, 5, turn_on=None)
    b = BatchEstimator(spec.lab, spec.site, spec.dt, Countdown(2, STAGE))
    n0, n = round(ALIGN / spec.dt), b.stage_samples()
    b.align(r.dv_raw[:n0], r.dth_raw[:n0])
    for k in range(2):
        b.run_stage(r.dv_raw[n0 + k * n : n0 + (k + 1) * n], r.dth_raw[n0 + k * n : n0 + (k + 1) * n])
    assert b.result().f_observable_b.tolist() == [True, False, False]


def test_six_position_finds_the_scale_factors() -> None:
    e, t, spec, plan = _run("six-position", 21, scale=True)
    assert e.scale_observable.all()
    for got, want, sig in (
        (e.bias_f_b, t["f"], np.sqrt(np.diag(np.asarray(e.information.bounds.covariance))[:3])),  # type: ignore[union-attr]
        (e.scale_pos, t["s+"], e.scale_pos_sigma),
        (e.scale_neg, t["s-"], e.scale_neg_sigma),
        (e.corrections.g_b, t["g"], e.g_sigma_b),
    ):
        z = (got - want) / sig
        assert np.all(np.abs(z) < 4.5), z
    # the injected S± (50–120 ppm) are found to ~20 ppm, far inside the 1e-3 prior
    assert np.all(e.scale_pos_sigma < 30 * PPM) and np.all(e.scale_neg_sigma < 30 * PPM)
    # 0x2300 cannot carry S±: the written f_b folds them in at the launch pose (the last dwell),
    # where the block is then exactly compensated; the S± go to a lab set for 0x2100
    last = simulate(spec_at(spec, e.dwell_attitudes[-1]), 1.0, 3, turn_on=None)
    exact_at_launch = last.truth.f_b - last.turn_on.f_b + simulate_plan(spec, plan, 21, STAGE, ALIGN)[0].turn_on.f_b
    z = (e.corrections.f_b - exact_at_launch) / e.f_sigma_b
    assert np.all(np.abs(z) < 4.5), z
    assert e.lab_update is not None
    np.testing.assert_allclose(e.lab_update.accel.scale_pos, LAB.accel.scale_pos * (1 + e.scale_pos))


@pytest.mark.slow
@pytest.mark.parametrize(("plan_name", "sessions"), [("flip", 30), ("six-position", 32)])
def test_monte_carlo_within_the_plans_bound(plan_name: str, sessions: int) -> None:
    """RMS error over the plan's own Cramér–Rao bound: ≤ 1.2 for every observable correction is
    the plans' acceptance figure, which bench/plans.py measures with 200 sessions of 60 s
    stages (docs/benchmarks.md). Here a few sessions at 25 Hz (the bound is the noise density's,
    whatever the rate): each ratio within 1.2 × the 95 % spread of an RMS from that many
    sessions, their mean within 15 % of 1 (a bound too loose or too tight fails it)."""
    scale = plan_name == "six-position"
    spec = _spec(scale, rate=25.0)
    plan = builtin_plan(plan_name, spec.C_bt, mount_sigma_rad=MOUNT)
    info = plan_information(plan, spec.site, spec.C_bt, NOISE, STAGE, ALIGN, gyro_turns=False)  # none measured here
    errs = []
    for s in range(sessions):
        recs = simulate_plan(spec, plan, 1000 + s, STAGE, ALIGN)
        e, _ = _fit(spec, plan, recs)
        t = truth(spec.lab, spec.true, recs[0].turn_on)
        row = [(e.bias_f_b if scale else e.corrections.f_b) - t["f"], e.corrections.g_b - t["g"]]
        if scale:
            row += [e.scale_pos - t["s+"], e.scale_neg - t["s-"]]
        errs.append(np.concatenate(row))
    rms = np.sqrt(np.mean(np.square(errs), axis=0))
    b = info.bounds
    bound = np.concatenate([b.f, b.g] + ([b.s_pos, b.s_neg] if scale else []))
    ratio = rms / bound
    assert np.all(ratio <= 1.2 * (1 + 1.96 / math.sqrt(2 * sessions))), ratio
    assert 0.85 < float(np.mean(ratio)) < 1.15, ratio


POSE_STAGE = 60.0  # the heading of a pose comes from the Earth rate: tactical gyros need a minute


def _missed_flip(spec: BlockSpec, plan: Plan, miss_t: np.ndarray, seed: int = 4) -> list[SimRecord]:
    C0 = spec.C_bt
    att = [C0, rotation_matrix(miss_t) @ plan.attitudes(C0)[1]]
    return simulate_plan(spec, plan, seed, POSE_STAGE, POSE_STAGE, attitudes=att)


@pytest.mark.parametrize(
    ("sigma", "miss_deg", "what"),
    [
        (2.0, (0.0, 0.0, -5.0), "azimuth 5° short"),
        (None, (0.0, 0.0, 5.0), "azimuth 5° over, turn estimated"),
        (2.0, (5.0, 0.0, 0.0), "tilted 5°"),
    ],
)
def test_a_pose_missed_by_5_degrees_is_detected(sigma: float | None, miss_deg: tuple, what: str) -> None:
    """The quiet scenario's tactical block, 60 s stages, two per pose: stopped in the flipped pose."""
    spec = _spec(rate=50.0)
    plan = builtin_plan("flip", spec.C_bt, turn_sigma_rad=None if sigma is None else sigma * math.pi / 648000)
    recs = _missed_flip(spec, plan, np.radians(miss_deg))
    with pytest.raises(PoseNotReachedError, match=r"pose 2 .* not reached") as err:
        _fit(spec, plan, recs, POSE_STAGE, POSE_STAGE)
    e = err.value
    # what was measured: the miss along the axis of the slew error, within 4σ of the truth
    axis = int(np.argmax(np.abs(miss_deg)))
    assert abs(math.degrees(e.miss_t[axis]) - miss_deg[axis]) < 4 * math.degrees(e.sigma_t[axis]) + 0.3
    assert e.distance > PlanConfig().pose_sigmas
    # the message says what was measured, in degrees, the way the plan says it
    turned = f"{math.degrees(float(e.measured_t[2])):.3f}"
    assert "turned [" in str(e) and turned in str(e) and "off by" in str(e)
    if axis == 2:
        assert abs(abs(float(e.measured_t[2])) - math.radians(180 + miss_deg[2])) < 4 * e.sigma_t[2] + 0.01


def test_a_pose_reached_within_its_sigma_passes_the_check() -> None:
    spec = _spec(rate=50.0)
    plan = builtin_plan("flip", spec.C_bt, turn_sigma_rad=None)
    # a launcher without a resolver: 0.3° short in azimuth is inside an estimated turn's 0.25° (1σ)
    recs = _missed_flip(spec, plan, np.radians([0.0, 0.0, -0.3]))
    e, est = _fit(spec, plan, recs, POSE_STAGE, POSE_STAGE)
    assert len(est.pose_checks) == 2 and all(c.reached for c in est.pose_checks)
    last = est.pose_checks[-1]
    assert abs(math.degrees(last.miss_t[2]) + 0.3) < 4 * math.degrees(last.sigma_t[2])
    # the estimated turn is what the data says (the gyros' Earth rate), not the plan's 180°
    turned = math.degrees(float(np.linalg.norm(e.turns_t[0])))
    assert abs(turned - (180.0 - 0.3)) < 4 * math.degrees(float(last.sigma_t[2]))
    t = truth(spec.lab, spec.true, recs[0].turn_on)
    assert np.all(np.abs((e.corrections.g_b - t["g"]) / e.g_sigma_b) < 4.5)


def test_estimator_calls_in_order() -> None:
    spec = _spec()
    plan = builtin_plan("flip", spec.C_bt)
    recs = simulate_plan(spec, plan, 3, STAGE, ALIGN)
    est = PlanEstimator(spec.lab, spec.site, spec.dt, Countdown(4, STAGE), plan, C_bt_nominal=spec.C_bt)
    n0, n = round(ALIGN / spec.dt), est.stage_samples()
    r0, r1 = recs
    est.align(r0.dv_raw[:n0], r0.dth_raw[:n0])
    est.begin_dwell(plan.dwells[0])
    with pytest.raises(ValueError, match="takes 2 stage"):
        est.begin_dwell(plan.dwells[1])  # before the first pose's stages
    for k in range(2):
        est.run_stage(r0.dv_raw[n0 + k * n :], r0.dth_raw[n0 + k * n :])
    with pytest.raises(ValueError, match="call begin_dwell"):
        est.run_stage(r0.dv_raw[n0:], r0.dth_raw[n0:])
    est.begin_dwell(plan.dwells[1])
    # a levelling window in the new pose may come first: it joins the second pose's data
    est.align(r1.dv_raw[:n], r1.dth_raw[:n])
    for k in range(2):
        snap = est.run_stage(r1.dv_raw[k * n :], r1.dth_raw[k * n :])
    assert snap.index == 4 and len(est.result().stages) == 4
    with pytest.raises(ValueError, match="no pose after"):
        est.begin_dwell(plan.dwells[1])


# --- turns about an axis the plan does not know: the block off square ---------------------------------
def _off_square(plan_name: str, tilt_deg: float, about: str, seed: int, mount: float | None = None, stage=30.0):
    """One session of the off-square cases of bench/plans.py (--mounts) at 25 Hz with ``stage`` s
    stages: each slew simulated through the block's gyros and measured as the session measures it."""
    from bench.plans import MountCase, mount_spec, slewed_session

    spec, plan = mount_spec(MountCase("t", plan_name, tilt_deg, about, mount))
    spec = replace(spec, rate_hz=25.0)
    recs, turns, att = slewed_session(spec, plan, seed, about, stage, stage)
    est = PlanEstimator(spec.lab, spec.site, spec.dt, Countdown(plan.total_stages, stage), plan)
    e = run_on_dwells(est, [(r.dv_raw, r.dth_raw) for r in recs], stage, turns)
    return e, truth(spec.lab, spec.true, recs[0].turn_on), att, spec, plan


@pytest.mark.parametrize("seed", [3, 4])
def test_a_block_5_degrees_off_square_flipped_about_the_vertical_writes_0_for_the_horizontal_f_b(seed: int) -> None:
    """The gravity in body axes is the same before and after a turn about the true vertical: the
    horizontal accelerometer biases (−122, +85 µg here) cannot be told from the tilt, so the fit
    says so and writes 0 for them, not a value of its assumption; what it writes is within its σ."""
    e, t, att, _, _ = _off_square("flip", 5.0, "vertical", 100 + seed)
    D, v, sig = e.along_observable("f")
    assert D.shape[0] == 1 and abs(float(D[0] @ att[0][2])) > 0.9999  # the vertical only
    written_t = att[0] @ e.observable_corrections().f_b
    assert np.hypot(written_t[0], written_t[1]) < 0.5 * UG  # horizontal: 0
    assert np.hypot(*(att[0] @ t["f"])[:2]) > 50 * UG  # where the truth is far from it
    assert abs(float(v[0] - D[0] @ t["f"])) < 3.5 * sig[0]
    Dg, vg, sg = e.along_observable("g")
    assert Dg.shape[0] == 3 and np.all(np.abs(vg - Dg @ t["g"]) < 3.5 * sg)


def test_the_same_block_flipped_about_its_stated_bearing_separates_the_horizontal_f_b() -> None:
    """The bearing's mount stated (2″, drawn in the simulation): the turn is about the block's own
    axis, the horizontal biases are separated at the plan's bound, within their σ."""
    e, t, _, spec, plan = _off_square("flip", 5.0, "bearing", 105, mount=2.0)
    D, v, sig = e.along_observable("f")
    assert D.shape[0] == 3
    assert np.all(np.abs(v - D @ t["f"]) < 3.5 * sig)
    info = plan_information(plan, spec.site, spec.C_bt, spec.noise, 30.0, 30.0)
    np.testing.assert_allclose(e.f_sigma_b, info.bounds.f, rtol=0.35)
    assert np.all(e.f_sigma_b < 25 * UG)


@pytest.mark.parametrize("about", ["vertical", "bearing"])
def test_six_positions_on_a_block_1_degree_off_square_reach_every_pose_either_way_it_is_turned(about: str) -> None:
    """Turned as the console says (about the tangent axes) or about the block's own axes, 1° off
    square: every pose check passes (the two differ by twice the tilt), and the S± and biases are
    found within their σ."""
    e, t, _, _, _ = _off_square("six-position", 1.0, about, 207, stage=60.0)
    assert e.scale_observable.all() and e.f_observable_b.all()
    e = e.with_scale_written()
    for got, want, sig in (
        (e.corrections.f_b, t["f"], e.f_sigma_b),
        (e.scale_pos, t["s+"], e.scale_pos_sigma),
        (e.scale_neg, t["s-"], e.scale_neg_sigma),
        (e.corrections.g_b, t["g"], e.g_sigma_b),
    ):
        assert np.all(np.abs(got - want) < 4 * sig), (got - want) / sig
