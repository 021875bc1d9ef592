"""The paper's estimator against the truth the simulator injected."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sinsbench.core.attitude import parse_axis
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.countdown import Countdown
from sinsbench.core.earth import W_IE, north_east_t
from sinsbench.core.evaluation import stationary_navigation
from sinsbench.core.site import Site
from sinsbench.core.units import DEG_PER_H, DEG_PER_SQRT_H, UG, UG_PER_SQRT_HZ
from sinsbench.estimators.base import Estimate
from sinsbench.estimators.paper import estimate_paper
from sinsbench.sim.physics import BlockSpec, NoiseModel, drifted, simulate

ACCEL_DRIFT = np.array([20.0, -15.0, 30.0]) * UG  # m/s²
GYRO_DRIFT = np.array([1.0, -2.0, 1.5]) * DEG_PER_H  # rad/s
TACTICAL = NoiseModel(
    accel_vrw=50 * UG_PER_SQRT_HZ, gyro_arw=0.02 * DEG_PER_SQRT_H, accel_turn_on=30 * UG, gyro_turn_on=0.2 * DEG_PER_H
)

POSES = {
    "X up": ([1.0, 0.0, 0.0], "+Y"),
    "Z up": ([0.0, 0.0, 1.0], "+X"),
    "-Z up": ([0.0, 0.0, -1.0], "+X"),
    "tilted": ([0.3, -0.2, 0.93], "+X"),
}
SITES = {  # latitude °, height m, azimuth °
    "mid-north": (35.69, 1190.0, 47.0),
    "south": (-33.9, 20.0, 200.0),
    "high-north": (62.0, 300.0, 300.0),
    "equator": (0.5, 0.0, 0.0),
}


def make(
    lab: CoefficientSet,
    pose: str,
    site: str,
    noise: NoiseModel | None = None,
    rate: float = 100.0,
    accel=ACCEL_DRIFT,
    gyro=GYRO_DRIFT,
) -> BlockSpec:
    up, ref = POSES[pose]
    lat, h, az = SITES[site]
    s = Site(math.radians(lat), h, math.radians(az), parse_axis(ref))
    return BlockSpec(s, np.array(up) / np.linalg.norm(up), lab, drifted(lab, accel, gyro), noise or NoiseModel(), rate)


@pytest.mark.parametrize("site", list(SITES))
@pytest.mark.parametrize("pose", list(POSES))
def test_noise_free_bias_drift_is_recovered(lab: CoefficientSet, pose: str, site: str) -> None:
    spec = make(lab, pose, site)
    rec = simulate(spec, 240, 1)
    # For a pure bias drift the still-pose truth is the drift itself.
    assert np.allclose(rec.truth.f_b, ACCEL_DRIFT, rtol=1e-9) and np.allclose(rec.truth.g_b, GYRO_DRIFT, rtol=1e-9)
    est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site)
    C = spec.C_bt
    # vertical accelerometer (the tangent-frame vertical component) and all three gyros, relative 1e-3
    vert_est, vert_true = (C @ est.corrections.f_b)[2], (C @ ACCEL_DRIFT)[2]
    assert vert_est == pytest.approx(vert_true, rel=1e-3)
    assert est.corrections.g_b == pytest.approx(GYRO_DRIFT, rel=1e-3)
    # observability: only a body axis near the vertical is observable; every gyro (azimuth surveyed)
    expected_f = np.abs(spec.up_b) > math.cos(math.radians(10))
    assert list(est.f_observable_b) == list(expected_f)
    assert est.g_observable_b.all()
    assert list(est.observability.f_observable_t) == [False, False, True]


def test_stage_structure_is_the_papers(lab: CoefficientSet) -> None:
    spec = make(lab, "X up", "mid-north")
    rec = simulate(spec, 240, 1)
    est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site)
    assert len(est.stages) == 3
    for stage in est.stages:
        st = stage.fit
        assert st is not None
        assert st.tv.shape == (11, 3) and st.ta.shape == (11, 3)
        assert np.all(st.tv[0] == 0) and np.all(st.ta[0] == 0)
        assert st.t_marks == pytest.approx(np.arange(11) * 6.0)
        assert set(st.singular_values) == {"f1", "f2", "f3", "g1", "g2", "g3"}
        assert st.fits["f3"].solver == "ols" and st.fits["f1"].solver == "svd"
        assert len(st.singular_values["f1"]) == 2  # horizontal: [t, t²/2]
    # chaining: stage 1 does the work, later stages only trim it
    first, last = est.stages[0].fit, est.stages[2].fit
    assert first is not None and last is not None
    assert np.abs(first.g_t).max() > 100 * np.abs(last.g_t).max()
    assert est.corrections == est.stages[-1].cumulative


def test_stage_and_mark_lengths_are_parameters(lab: CoefficientSet) -> None:
    spec = make(lab, "Z up", "mid-north")
    rec = simulate(spec, 30 + 2 * 40, 1)
    est = estimate_paper(
        rec.dv_raw,
        rec.dth_raw,
        rec.dt,
        lab,
        spec.site,
        align_seconds=30,
        countdown=Countdown(stages=2, stage_seconds=40, mark_seconds=4),
    )
    fit = est.stages[0].fit
    assert len(est.stages) == 2 and fit is not None and fit.tv.shape == (11, 3)
    assert est.corrections.g_b == pytest.approx(GYRO_DRIFT, rel=1e-3)
    with pytest.raises(ValueError, match="need"):
        estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, countdown=Countdown())


def test_tilt_gyro_coupling_is_separated_and_reported(lab: CoefficientSet) -> None:
    """Stage 1 sees the whole horizontal gyro drift twice: in the angle error and in the t²/2 term
    of the horizontal velocity (gravity leaking through the tilt). Both must agree, with signs."""
    spec = make(lab, "Z up", "mid-north", gyro=np.array([3.0, -4.0, 1.0]) * DEG_PER_H)
    rec = simulate(spec, 240, 1)
    est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site)
    s1 = est.stages[0].fit
    assert s1 is not None
    assert s1.coupling_g_t == pytest.approx(s1.g_t[:2], rel=0.02)
    # ...and the accelerometer fit is not fooled: its horizontal terms stay near zero (≪ g·eps·T)
    assert np.abs(s1.f_t[:2]).max() < 0.05 * 9.8 * 4 * DEG_PER_H * 60


def test_gyrocompassing_makes_east_unobservable(lab: CoefficientSet) -> None:
    """Without an azimuth the horizontal rate the host measures, ``h = W cos L n - eps_h``, defines
    north. The east bias turns the azimuth by atan(eps_E / (W cos L - eps_N)) and vanishes from the
    corrections; what is left along the found north is ``W cos L - |h|``. Checked exactly."""
    spec = make(lab, "Z up", "mid-north")
    rec = simulate(spec, 240, 1)
    est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site.with_azimuth(None))
    assert est.alignment.method == "gyrocompass"
    az = spec.site.azimuth_rad
    north_t = np.array([math.cos(az), math.sin(az), 0.0])
    east_t = np.array([math.sin(az), -math.cos(az), 0.0])
    C = spec.C_bt
    eps_t = C @ GYRO_DRIFT
    wh = W_IE * math.cos(spec.site.latitude_rad)
    h = wh * north_t - np.r_[eps_t[:2], 0.0]
    found_north = h / np.linalg.norm(h)
    daz = (est.alignment.azimuth_rad - az + math.pi) % (2 * math.pi) - math.pi
    assert daz == pytest.approx(-math.atan2(np.dot(h, east_t), np.dot(h, north_t)), rel=1e-3)
    g_t = C @ est.corrections.g_b
    assert g_t[2] == pytest.approx(eps_t[2], rel=1e-3)  # up: untouched
    assert g_t[:2] == pytest.approx(((wh - np.linalg.norm(h)) * found_north)[:2], rel=2e-3)
    # Z up at azimuth 47°: body X and Y both carry east, Z does not
    assert list(est.g_observable_b) == [False, False, True]
    obs = est.observable_corrections()
    _, found_east = north_east_t(est.alignment.azimuth_rad)
    assert abs(np.dot(est.alignment.C_bt @ obs.g_b, found_east)) < 1e-18


@pytest.mark.slow
def test_sigmas_agree_with_the_errors_over_a_monte_carlo(lab: CoefficientSet) -> None:
    """50 seeded sessions: RMS error / RMS reported sigma within [0.7, 1.4] on every observable
    correction (a sigma wrong by 2× lands at 0.5 or 2). Also the paper's noise: ≈ 1.07 N/√60 s."""
    spec = make(lab, "X up", "mid-north", noise=TACTICAL)
    err, sig = [], []
    for seed in range(50):
        rec = simulate(spec, 240, 1000 + seed)
        est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site)
        err.append(np.r_[est.corrections.f_b[0] - rec.truth.f_b[0], est.corrections.g_b - rec.truth.g_b])
        sig.append(np.r_[est.f_sigma_b[0], est.g_sigma_b])
    err, sig = np.array(err), np.array(sig)
    ratio = np.sqrt((err**2).mean(0) / (sig**2).mean(0))
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio
    floor = np.r_[TACTICAL.accel_vrw, np.full(3, TACTICAL.gyro_arw)] / math.sqrt(60.0)
    assert np.sqrt((sig**2).mean(0)) / floor == pytest.approx(np.full(4, 1.0715), rel=0.2)
    # unbiased: the mean error is within 3 standard errors of zero
    assert np.all(np.abs(err.mean(0)) < 3 * err.std(0) / math.sqrt(50))


def test_corrections_reduce_navigation_error_and_their_sign_matters(lab: CoefficientSet) -> None:
    """Navigate 60 s after the countdown: the corrections shrink the radial error (eq. 10), and the
    same corrections with flipped sign make it worse than none, so no sign can be wrong unseen."""
    spec = make(lab, "X up", "mid-north", noise=TACTICAL)
    runs = {"none": [], "corrected": [], "flipped": []}
    for seed in range(8):
        rec = simulate(spec, 300, seed)
        est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site)
        c = est.observable_corrections()
        for name, corr in (("none", None), ("corrected", c), ("flipped", Corrections(-c.f_b, -c.g_b))):
            nav = stationary_navigation(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, corr, 240.0, 60.0)
            runs[name].append(nav.radial_error[-1])
    none, corrected, flipped = (np.mean(runs[k]) for k in ("none", "corrected", "flipped"))
    assert corrected < 0.5 * none < flipped


def test_noise_free_corrections_leave_almost_no_navigation_error(lab: CoefficientSet) -> None:
    spec = make(lab, "tilted", "south")
    rec = simulate(spec, 300, 1)
    est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site)
    before = stationary_navigation(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, None, 240.0, 60.0)
    after = stationary_navigation(
        rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, est.observable_corrections(), 240.0, 60.0
    )
    assert after.radial_error[-1] < 0.01 * before.radial_error[-1]


def test_scale_factor_drift_is_absorbed_as_an_equivalent_bias(lab: CoefficientSet) -> None:
    """A scale-factor drift on the vertical accelerometer reads as a bias of ΔS·g in a still pose."""
    spec = make(lab, "X up", "mid-north")
    true = drifted(lab, accel_scale_pos=np.array([200e-6, 0, 0]))
    spec = replace(spec, true=true)
    rec = simulate(spec, 240, 1)
    est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site)
    assert rec.truth.f_b[0] == pytest.approx(200e-6 * spec.site.g, rel=2e-3)
    assert est.corrections.f_b[0] == pytest.approx(rec.truth.f_b[0], rel=1e-3)


def test_a_long_stage_is_navigated_in_pieces_to_the_same_estimate(
    lab: CoefficientSet, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A stage longer than a piece (:data:`~sinsbench.estimators.paper.CHUNK_SAMPLES`, here made
    1 000 samples) is navigated piece by piece from where the last ended: the corrections and their
    σ are those of the stage navigated whole (to 1e-9 of σ), the truth injected is found within 4σ, and the
    memory the estimate allocates at its peak (tracemalloc, numpy's arrays included) is under a
    quarter of the whole stage's."""
    import tracemalloc

    from sinsbench.estimators import paper

    spec = make(lab, "tilted", "mid-north", noise=TACTICAL, rate=100.0)
    rec = simulate(spec, 60.0 + 3 * 120.0, 4)
    cd = Countdown(stages=3, stage_seconds=120.0, mark_seconds=12.0)

    dv, dth = rec.dv_raw, rec.dth_raw  # made once, outside what is traced

    def run() -> tuple[Estimate, int]:
        tracemalloc.start()
        est = estimate_paper(dv, dth, rec.dt, lab, spec.site, 60.0, cd)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return est, peak

    whole, peak_whole = run()
    monkeypatch.setattr(paper, "CHUNK_SAMPLES", 1000)
    pieces, peak_pieces = run()
    for a, b, s in (
        (whole.corrections.f_b, pieces.corrections.f_b, whole.f_sigma_b),
        (whole.corrections.g_b, pieces.corrections.g_b, whole.g_sigma_b),
    ):
        assert np.all(np.abs(a - b) < 1e-9 * s)
    np.testing.assert_allclose(pieces.f_sigma_b, whole.f_sigma_b, rtol=1e-9)
    np.testing.assert_allclose(pieces.g_sigma_b, whole.g_sigma_b, rtol=1e-9)
    C = spec.C_bt  # the vertical accelerometer and the three gyros against the truth injected
    assert abs((C @ (pieces.corrections.f_b - rec.truth.f_b))[2]) < 4 * (C**2 @ pieces.f_sigma_b**2)[2] ** 0.5
    assert np.all(np.abs(pieces.corrections.g_b - rec.truth.g_b) < 4 * pieces.g_sigma_b)
    assert peak_pieces < peak_whole / 4, (peak_pieces, peak_whole)
