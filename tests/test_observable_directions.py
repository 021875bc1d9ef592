"""Issue 9, findings 0, 0b and 9: what is written is the estimate projected onto the directions
the pose observes, at any attitude; a gyrocompassed azimuth carries the east gyro; no sigma
comes from a fixed floor, and a session too short to measure its own noise is refused."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench import estimators
from sinsbench.core import fitting
from sinsbench.core.attitude import parse_axis, rotation_matrix
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.countdown import Countdown
from sinsbench.core.earth import W_IE, north_east_t
from sinsbench.core.evaluation import stationary_navigation
from sinsbench.core.fitting import fit_random_walk
from sinsbench.core.site import Site
from sinsbench.core.units import DEG, DEG_PER_H, DEG_PER_SQRT_H, UG
from sinsbench.estimators.batch import BatchConfig, estimate_batch
from sinsbench.estimators.paper import estimate_paper
from sinsbench.files.device_profile import load_profile
from sinsbench.session.review import review
from sinsbench.session.runner import SessionConfig
from sinsbench.sim.physics import BlockSpec, drifted, simulate
from sinsbench.sim.scenarios import load_scenario

from .test_paper_estimator import TACTICAL
from .test_session import SHORT, run

# roll about body X, then pitch about body Y, of a block that would stand Z up: axis-aligned to 45° on two axes
ATTITUDES = [(0, 0), (12, 0), (0, 40), (12, 20), (30, 40), (45, 45)]
SITE = Site(math.radians(35.69), 1190.0, math.radians(47.0), parse_axis("+X"))
GYRO_DRIFT = np.array([1.2, -1.8, 0.9]) * DEG_PER_H
STEADY = BatchConfig(fit_random_walk=False)
"""The batch fit with steady biases alone (one pass, no grid of walks and wander: ~0.1 s of CPU
a record, not ~2 s) for the tests whose point is what the review, the projection and the console
do with an estimate, not the estimate's statistics."""


def up_b(roll_deg: float, pitch_deg: float) -> np.ndarray:
    """The local vertical in body axes of a block rolled and pitched off Z-up."""
    R = rotation_matrix([math.radians(roll_deg), 0.0, 0.0]) @ rotation_matrix([0.0, math.radians(pitch_deg), 0.0])
    return R.T @ np.array([0.0, 0.0, 1.0])


def tilted_spec(lab: CoefficientSet, roll: float, pitch: float, site: Site = SITE, noise=TACTICAL) -> BlockSpec:
    """A tactical block at the attitude, with 0.25 mg of vertical and 0.15 mg of horizontal
    accelerometer drift (so its vertical correction is tens of sigmas from zero at every attitude)."""
    up = up_b(roll, pitch)
    h = np.cross(up, [0.0, 1.0, 0.0])
    h /= np.linalg.norm(h)
    accel = (250.0 * up + 150.0 * h) * UG
    return BlockSpec(site, up, lab, drifted(lab, accel, GYRO_DRIFT), noise, 100.0)


def _vertical_written_checks(est, verdict, truth: Corrections, C_bt: np.ndarray, over_bound: float) -> None:
    up = C_bt[2]
    f_w = verdict.to_write.f_b
    bound = TACTICAL.accel_vrw / math.sqrt(240.0)
    # the written vertical correction is truth's vertical component within 4σ (σ near the bound N/√T) ...
    assert abs(up @ f_w - up @ truth.f_b) < 4 * over_bound * bound, ((up @ f_w - up @ truth.f_b) / bound)
    (d,) = [x for x in verdict.directions if x.kind == "f_b"]  # one observable accelerometer direction
    assert d.direction_b == pytest.approx(up, abs=1e-6)  # the measured up (the alignment's C_bt)
    assert abs(up @ f_w - up @ truth.f_b) < 4 * d.sigma, ((up @ f_w - up @ truth.f_b) / d.sigma)
    assert d.sigma < over_bound * bound
    # ... and nothing is written along the horizontal plane
    f_w_t = C_bt @ f_w
    assert np.all(np.abs(f_w_t[:2]) < 1e-9 * np.abs(f_w_t[2]))
    assert est.observability.projector_b("f") == pytest.approx(np.outer(up, up), abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("estimator", [estimate_batch, estimate_paper], ids=["batch", "paper"])
@pytest.mark.parametrize(("roll", "pitch"), ATTITUDES)
def test_the_vertical_accelerometer_correction_is_written_at_any_attitude(
    lab: CoefficientSet, roll: float, pitch: float, estimator
) -> None:
    """Finding 0 on arrays: the per-axis 10° test of main wrote 0 for every tilted case."""
    spec = tilted_spec(lab, roll, pitch)
    rec = simulate(spec, 300, 7)
    still = slice(0, round(240 / rec.dt))
    est = estimator(rec.dv_raw[still], rec.dth_raw[still], rec.dt, lab, spec.site)
    verdict = review(est, load_profile().review)
    assert verdict.go, verdict.reasons
    # the batch fit is at the bound, the paper's keeps stage 3's noise only (2.14 × it, method.md §6)
    _vertical_written_checks(est, verdict, rec.truth, est.alignment.C_bt, 1.5 if est.estimator == "batch" else 3.0)
    # azimuth surveyed: every gyro direction is observable and written as estimated
    assert verdict.to_write.g_b == pytest.approx(est.corrections.g_b, abs=1e-15)
    # the block's own navigation improves, and the vertical channel thanks to the accelerometer term
    nav = {
        name: stationary_navigation(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, corr, 240.0, 60.0)
        for name, corr in (
            ("none", None),
            ("gyros only", Corrections(np.zeros(3), verdict.to_write.g_b)),
            ("written", verdict.to_write),
        )
    }
    assert nav["written"].radial_error[-1] < 0.5 * nav["none"].radial_error[-1]
    up_err = {k: abs(v.p_t[-1, 2]) for k, v in nav.items()}
    assert up_err["written"] < 0.2 * up_err["gyros only"], up_err


def test_written_is_the_projection_whatever_the_flags(lab: CoefficientSet) -> None:
    """At 45°/45° no body axis is within 10° of the vertical (all three per-axis flags are False),
    yet the written vector is P_b · value, not zero; with --write-unobservable it is the value."""
    spec = tilted_spec(lab, 45, 45)
    rec = simulate(spec, 240, 3)
    est = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, config=STEADY)
    assert not est.f_observable_b.any()
    v = review(est, load_profile().review)
    up = est.alignment.up_b
    assert np.linalg.norm(v.to_write.f_b) > 0.2e-3
    assert v.to_write.f_b == pytest.approx(np.outer(up, up) @ est.corrections.f_b, rel=1e-9)
    v_all = review(est, load_profile().review, write_unobservable=True)
    assert v_all.to_write.f_b == pytest.approx(est.corrections.f_b, rel=1e-12)


@pytest.mark.parametrize("estimator", [estimate_batch, estimate_paper], ids=["batch", "paper"])
def test_gyrocompassing_writes_nothing_east(lab: CoefficientSet, estimator) -> None:
    spec = tilted_spec(lab, 12, 20)
    rec = simulate(spec, 240, 3)
    est = estimator(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site.with_azimuth(None))
    v = review(est, load_profile().review, write_unobservable=False)
    C = est.alignment.C_bt
    north_t, east_t = north_east_t(est.alignment.azimuth_rad)
    east_b, north_b, up = C.T @ east_t, C.T @ north_t, C[2]
    # (the batch fit finds east from its covariance: within a few µrad of the alignment's geometry)
    assert abs(east_b @ v.to_write.g_b) < 1e-4 * np.linalg.norm(v.to_write.g_b)
    for d in (north_b, up):
        assert d @ v.to_write.g_b == pytest.approx(d @ est.corrections.g_b, rel=1e-4)
    assert len([d for d in v.directions if d.kind == "g_b"]) == 2


# --- finding 0b: the gyrocompass azimuth -------------------------------------------------------
def _east_drifting_block(lab: CoefficientSet, east_deg_h: float, noise=TACTICAL) -> tuple[BlockSpec, float]:
    """Z up at the site; a gyro drift of ``east_deg_h`` along true east, nothing else."""
    spec = BlockSpec(SITE, np.array([0.0, 0.0, 1.0]), lab, lab, noise, 100.0)
    _, east_t = north_east_t(SITE.azimuth_rad)
    east_b = spec.C_bt.T @ east_t
    return replace(spec, true=drifted(lab, gyro_bias=east_deg_h * DEG_PER_H * east_b)), float(
        east_deg_h * DEG_PER_H / (W_IE * math.cos(SITE.latitude_rad))
    )


@pytest.mark.slow
@pytest.mark.parametrize("estimator", ["batch", "paper"])
def test_gyrocompass_azimuth_sigma_carries_the_east_gyro(lab: CoefficientSet, estimator: str) -> None:
    """A block drifting 1 °/h east: the azimuth comes out ~4.7° off. Main reported 0.06–0.14°
    (the gyro noise alone); with the east-gyro prior in it the sigma covers the error (batch: a
    prior of 1 °/h; paper: the default, 10 °/h)."""
    spec, expected = _east_drifting_block(lab, 1.0, replace(TACTICAL, gyro_turn_on=0.0))
    rec = simulate(spec, 240, 5)
    site = spec.site.with_azimuth(None)
    if estimator == "batch":
        prior = 1.0 * DEG_PER_H
        est = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, lab, site, config=BatchConfig(prior_g_sigma=prior))
    else:
        prior = 10.0 * DEG_PER_H
        est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, lab, site)
    al = est.alignment
    err = (al.azimuth_rad - SITE.azimuth_rad + math.pi) % (2 * math.pi) - math.pi
    assert abs(err) < 3 * al.azimuth_sigma_rad, (err / DEG, al.azimuth_sigma_rad / DEG)
    horiz = W_IE * math.cos(SITE.latitude_rad)
    assert al.azimuth_sigma_rad >= prior / horiz
    assert abs(abs(err) - abs(expected)) < 3 * al.azimuth_noise_sigma_rad  # the physics: eps_E / (W cos L), 4.7°
    assert al.azimuth_sigma_rad == pytest.approx(math.hypot(al.azimuth_noise_sigma_rad, prior / horiz), rel=1e-9)


@pytest.mark.slow
def test_the_review_says_survey_the_azimuth_with_limits_in_their_own_units(lab: CoefficientSet) -> None:
    spec, _ = _east_drifting_block(lab, 1.0)
    rec = simulate(spec, 240, 5)
    est = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site.with_azimuth(None), config=STEADY)
    v = review(est, load_profile().review)
    assert not v.go
    (why,) = [r for r in v.reasons if r.startswith("survey the azimuth")]
    assert "10.00 °/h" in why and "above the 1.000 °/h trusted" in why and "µg" not in why
    # a gyro 1σ above its limit is said in °/h only; an accelerometer one in µg only
    tight = replace(load_profile().review, g_sigma_max=0.001 * DEG_PER_H, f_sigma_max=0.1 * UG)
    v = review(estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, config=STEADY), tight)
    g_msgs = [r for r in v.reasons if r.startswith("g_b") and "trusted" in r]
    f_msgs = [r for r in v.reasons if r.startswith("f_b") and "trusted" in r]
    assert g_msgs and f_msgs
    assert all("°/h trusted" in r and "µg" not in r for r in g_msgs), g_msgs
    assert all("µg trusted" in r and "°/h" not in r for r in f_msgs), f_msgs
    assert any("above the 0.1 µg trusted" in r for r in f_msgs), f_msgs


@pytest.mark.slow
def test_a_good_gyro_gyrocompasses_and_its_session_is_a_go(lab: CoefficientSet) -> None:
    """Gyrocompassing is judged by the block's drift: a navigation-grade gyro (0.05 °/h prior, 0.01 °/h
    east drift, 0.001 °/√h) finds the azimuth to a fraction of a degree and passes the review."""
    nav_grade = replace(TACTICAL, gyro_arw=0.001 * DEG_PER_SQRT_H, gyro_turn_on=0.0)
    spec, _ = _east_drifting_block(lab, 0.01, nav_grade)
    rec = simulate(spec, 240, 5)
    prior = 0.05 * DEG_PER_H
    est = estimate_batch(
        rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site.with_azimuth(None), config=BatchConfig(prior_g_sigma=prior)
    )
    assert est.alignment.azimuth_sigma_rad < 0.5 * DEG
    v = review(est, load_profile().review)
    assert v.go, v.reasons


# --- finding 9: a sigma from the data, never a fixed floor --------------------------------------
def test_a_session_too_short_to_measure_its_noise_is_refused_before_it_starts() -> None:
    kw = dict(align_seconds=0.05, stages=1, stage_seconds=0.01, mark_seconds=0.005, settle_seconds=0)
    with pytest.raises(ValueError, match=r"too short .* to measure its own noise.*shortest session is 10 s"):
        SessionConfig(**kw)
    with pytest.raises(ValueError, match="shortest session is 10 s"):
        SessionConfig(align_seconds=2, stages=1, stage_seconds=1, mark_seconds=0.1)  # 3 s
    with pytest.raises(ValueError, match=r"paper estimator.*--stage-seconds 5 at --mark-seconds 0.5"):
        SessionConfig(align_seconds=20, stages=3, stage_seconds=2, mark_seconds=0.5, estimator="paper")
    # the shortest allowed is accepted (and the suite's own short sessions are)
    assert estimators.minimum_session_seconds("batch") == 10.0
    SessionConfig(align_seconds=4, stages=3, stage_seconds=2, mark_seconds=0.2)
    estimators.check_session_length("paper", 1, 1, 10 * 0.2, 0.2)
    assert SHORT.align_seconds + SHORT.stages * SHORT.stage_seconds >= estimators.minimum_session_seconds("batch")


@pytest.mark.parametrize("seconds", [1.0, 3.0])
def test_no_fixed_floor_a_short_record_has_no_sigma_and_is_a_no_go(lab: CoefficientSet, seconds: float) -> None:
    """Main fell back to fixed variances (1e-8, 1e-14) under 4 s: GO with a gyro σ 33 × too
    small. Without the noise measured there is no sigma, and the review says why."""
    spec = tilted_spec(lab, 0, 0)
    rec = simulate(spec, seconds, 2)
    cfg = Countdown(stages=1, stage_seconds=seconds / 2, mark_seconds=seconds / 4)
    est = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, align_seconds=seconds / 2, countdown=cfg)
    assert np.isnan(est.f_sigma_b).all() and np.isnan(est.g_sigma_b).all()
    assert est.noise_dof < fitting.MIN_NOISE_DOF
    v = review(est, load_profile().review)
    assert not v.go
    assert any("too short to measure its own noise" in r for r in v.reasons), v.reasons


@pytest.mark.slow
def test_at_the_shortest_session_the_sigma_is_honest(lab: CoefficientSet) -> None:
    """At the 10 s minimum the measured sigma agrees with the errors over 60 sessions."""
    spec = tilted_spec(lab, 12, 20)
    errs, sigs = [], []
    for seed in range(60):
        rec = simulate(spec, 10, 100 + seed)
        cfg = Countdown(stages=3, stage_seconds=2, mark_seconds=0.2)
        est = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, align_seconds=4, countdown=cfg)
        assert est.noise_dof >= fitting.MIN_NOISE_DOF
        errs.append(est.corrections.g_b - rec.truth.g_b)
        sigs.append(est.g_sigma_b)
    ratio = np.sqrt(np.mean(np.square(sigs), axis=0)) / np.sqrt(np.mean(np.square(errs), axis=0))
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio


def test_a_fit_with_no_residual_degrees_of_freedom_has_no_sigma() -> None:
    """Main divided by max(dof, 1): two marks and a two-parameter fit gave a sigma of exactly 0."""
    t = np.array([0.0, 1.0, 2.0])
    fit = fit_random_walk(t, np.array([0.0, 0.3, 0.1]), quadratic=True, solver="svd")
    assert np.isnan(fit.sigma).all() and fit.dof == 0
    fit = fit_random_walk(np.arange(11.0), np.cumsum(np.r_[0.0, np.ones(10)]) + 0.01 * np.sin(np.arange(11.0)))
    assert fit.dof == 9 and np.all(np.isfinite(fit.sigma)) and np.all(fit.sigma > 0)


def test_review_limits_are_checked_on_the_written_vector(lab: CoefficientSet) -> None:
    """The limit is checked on the written vector's body components: a vertical correction spread
    over three tilted body axes is refused when one of its components is beyond the limit."""
    spec = tilted_spec(lab, 30, 40)
    rec = simulate(spec, 240, 3)
    est = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, config=STEADY)
    up = est.alignment.up_b
    vertical = abs(up @ est.corrections.f_b)
    limits = replace(load_profile().review, f_limit=0.5 * vertical * max(abs(up)))
    v = review(est, limits)
    assert not v.go and any(r.startswith("f_b") and "exceeds the limit" in r for r in v.reasons), v.reasons
    assert review(est, replace(limits, f_limit=1.01 * vertical)).go


# --- end to end, through both links ----------------------------------------------------------
E2E = [("uart-pty", 12, 40), ("can-virtual", 45, 45), ("uart-pty", 30, 20), ("can-virtual", 0, 40)]


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "roll", "pitch"), E2E)
def test_a_tilted_block_gets_its_vertical_correction_end_to_end(
    kind: str, roll: float, pitch: float, tmp_path: Path
) -> None:
    quiet = load_scenario("quiet").spec
    spec = tilted_spec(quiet.lab, roll, pitch, noise=quiet.noise)
    spec = replace(spec, rate_hz=quiet.rate_hz)
    result, block, _folder, (held, apply) = run(kind, tmp_path, spec=spec, short_settle=True)
    assert result["status"] == "written", result["message"]
    truth = block.truth()
    c = result["corrections"]["f_b"]
    C_bt = np.asarray(result["alignment"]["C_bt"])
    up = C_bt[2]
    assert up == pytest.approx(up_b(roll, pitch), abs=1e-3)
    f_held = np.asarray(held[:3])
    assert apply == 1 and f_held == pytest.approx(np.asarray(c["to_write_m_s2"]), rel=1e-6)
    bound = spec.noise.accel_vrw / math.sqrt(SHORT.align_seconds + SHORT.stages * SHORT.stage_seconds)
    assert abs(up @ f_held - up @ truth.f_b) < 6 * bound, (up @ f_held - up @ truth.f_b) / bound
    # the record says what the pose observes and what was written along it
    (d,) = np.asarray(c["observable_directions_b"])
    assert d == pytest.approx(up, abs=1e-6)
    (sigma,) = c["along_directions_sigma_m_s2"]
    assert sigma < 1.5 * bound
    assert abs(up @ f_held - up @ truth.f_b) < 4 * sigma, (up @ f_held - up @ truth.f_b) / sigma
    assert abs(up @ f_held) > 20 * sigma  # there was something to write
    held_t = C_bt @ f_held
    assert np.all(np.abs(held_t[:2]) < 1e-3 * sigma)  # horizontal: 0 (to float32 rounding)
    w_t = np.asarray(c["to_write_t_m_s2"])
    assert np.all(np.abs(w_t[:2]) < 1e-9 * abs(w_t[2]))
    # the block, applying what it holds, navigates better: overall, and vertically thanks to f_b
    batch, _ = block.next_samples(round(120 * block.rate_hz))
    dv, dth = batch.dv * spec.dv_lsb, batch.dth * spec.dth_lsb
    g_held = np.asarray(held[3:])
    nav = {
        name: stationary_navigation(dv, dth, block.dt, spec.lab, spec.site, corr, 60.0, 60.0)
        for name, corr in (
            ("before", None),
            ("gyros only", Corrections(np.zeros(3), g_held)),
            ("after", Corrections(f_held, g_held)),
        )
    }
    assert nav["after"].radial_error[-1] < 0.5 * nav["before"].radial_error[-1]
    assert abs(nav["after"].p_t[-1, 2]) < 0.3 * abs(nav["gyros only"].p_t[-1, 2])


def test_the_console_shows_the_observable_directions_and_the_written_vector(lab: CoefficientSet) -> None:
    import io

    from rich.console import Console

    from sinsbench.console import render
    from sinsbench.core.units import MG
    from sinsbench.session.runner import LiveView

    spec = tilted_spec(lab, 30, 40)
    rec = simulate(spec, 240, 3)
    est = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, config=STEADY)
    verdict = review(est, load_profile().review)
    v = LiveView(phase="review", identity={"name": "SINS-R1"}, running=est.corrections)
    v.f_sigma, v.g_sigma = est.f_sigma_b, est.g_sigma_b
    v.f_observable, v.g_observable = est.f_observable_b, est.g_observable_b
    buf = io.StringIO()
    Console(file=buf, width=200, color_system=None).print(render(v, "site", verdict))
    out = buf.getvalue()
    up = est.alignment.up_b
    assert "written" in out and "f_b along [" + ", ".join(f"{x:+.3f}" for x in up) + "]" in out, out
    for i in range(3):
        assert f"{verdict.to_write.f_b[i] / MG:+.4f} mg" in out
    assert "no (writes 0)" not in out  # every tilted body axis carries part of the vertical


def test_the_cli_refuses_the_short_session_before_opening_the_link(capsys: pytest.CaptureFixture[str]) -> None:
    """The 0.06 s session of the issue: exit 2 with the shortest session, and the port (which does
    not exist) is never opened (main opened it first: exit 4)."""
    from sinsbench.cli import main

    short = ["--align-seconds", "0.05", "--stages", "1", "--stage-seconds", "0.01", "--mark-seconds", "0.005"]
    rc = main(
        ["countdown", "--link", "uart", "--port", "/dev/no-such-port-sinsbench", "--lat", "35", "--alt", "0",
         "--azimuth", "10", *short, "--settle-seconds", "0", "--yes", "--json"]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "too short" in err and "shortest session is 10 s" in err and "no-such-port" not in err


@pytest.mark.slow
def test_a_gyrocompass_session_says_survey_the_azimuth_and_writes_nothing() -> None:
    """Through CANopen: the quiet block gyrocompassed. Main wrote it (azimuth 8° off, σ 0.33°) or
    refused it with "1.6 °/h is above the 0 µg / 1.00 °/h trusted"."""
    from sinsbench.session.runner import Session

    from .conftest import open_link

    spec = load_scenario("quiet").spec
    with open_link("can-virtual", start=False, spec=spec) as (block, _server, link):
        result = Session(link, load_profile(), spec.site.with_azimuth(None), SHORT).run().to_dict()
        held, apply = list(block.prelaunch), block.apply
    assert result["status"] == "no-go" and held == [0.0] * 6 and apply == 0
    al = result["alignment"]
    assert al["method"] == "gyrocompass"
    az_err = (al["azimuth_rad"] - spec.site.azimuth_rad + math.pi) % (2 * math.pi) - math.pi
    assert abs(az_err) < 3 * al["azimuth_sigma_rad"]  # the sigma covers what the east gyro did
    assert al["azimuth_sigma_rad"] > 10 * al["azimuth_noise_sigma_rad"]
    reasons = result["review"]["reasons"]
    assert any(r.startswith("survey the azimuth") for r in reasons), reasons
    assert not any("µg" in r and "°/h" in r for r in reasons), reasons  # each limit in its own unit
