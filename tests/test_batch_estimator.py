"""The batch estimator: the same answers as the paper's where the paper is exact, at the
Cramér–Rao bound with noise, observability derived from its own covariance."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.coefficients import CoefficientSet
from sinsbench.core.countdown import Countdown
from sinsbench.core.units import DEG_PER_H, DEG_PER_SQRT_H, UG, UG_PER_SQRT_HZ
from sinsbench.estimators.base import run_on_record
from sinsbench.estimators.batch import BatchConfig, BatchEstimator, estimate_batch
from sinsbench.estimators.paper import estimate_paper
from sinsbench.sim.physics import NoiseModel, simulate

from .test_paper_estimator import ACCEL_DRIFT, GYRO_DRIFT, POSES, TACTICAL, make
from .test_session import SHORT, run


class _KeptSolution(BatchEstimator):
    """The batch estimator, keeping the final solution its :meth:`result` computed (``kept``): a
    test that looks at both gets them from one final fit (the fit is most of a record's CPU)."""

    def solution(self):
        self.kept = super().solution()
        return self.kept


@pytest.mark.slow
@pytest.mark.parametrize("site", ["mid-north", "south"])
@pytest.mark.parametrize("pose", list(POSES))
def test_noise_free_bias_drift_is_recovered(lab: CoefficientSet, pose: str, site: str) -> None:
    """Noise-free, so the record's length sets only the conditioning: 60 s of alignment and three
    20 s stages recover every case as the 240 s record did (worst relative error f_b 5.5e-5, the
    240 s record's 8.4e-5; g_b 2.2e-4, its 2.3e-4), at under half its CPU."""
    spec = make(lab, pose, site)
    rec = simulate(spec, 120, 1)
    est = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, countdown=Countdown(3, 20.0, 2.0))
    C = spec.C_bt
    assert (C @ est.corrections.f_b)[2] == pytest.approx((C @ ACCEL_DRIFT)[2], rel=1e-3)
    assert est.corrections.g_b == pytest.approx(GYRO_DRIFT, rel=1e-3)
    assert list(est.f_observable_b) == list(np.abs(spec.up_b) > math.cos(math.radians(10)))
    assert est.g_observable_b.all() and est.covariance.shape == (6, 6)


@pytest.mark.slow
@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_gyrocompassing_leaves_east_unobservable(lab: CoefficientSet) -> None:
    """East is unobservable without an azimuth; and the noise this noise-free record measures is
    positive: the free heading (1 rad) beside positions known to 1e-9 m² once left some hypotheses'
    position innovation variance below zero by rounding, their ν²/S made the measured velocity
    random walk negative and its square root NaN (with a RuntimeWarning, an error here)."""
    spec = make(lab, "Z up", "mid-north")
    rec = simulate(spec, 240, 1)
    batch = _KeptSolution(lab, spec.site.with_azimuth(None), rec.dt)
    est = run_on_record(batch, rec.dv_raw, rec.dth_raw, 60.0)
    sol = batch.kept
    assert est.alignment.method == "gyrocompass"
    assert list(est.g_observable_b) == [False, False, True]  # X, Y carry east at azimuth 47°
    assert list(est.observability.g_observable_t) == [False, False, True]
    assert sol.noise is not None and np.all(sol.noise.accel_vrw_t >= 0.0)
    assert np.all(np.isfinite(sol.noise.accel_vrw_t)) and np.all(np.isfinite(np.diag(sol.P)))


@pytest.mark.slow
def test_at_the_bound_where_the_paper_is_not(lab: CoefficientSet) -> None:
    """30 seeded sessions of a steady block in white noise: batch RMS within 1.3 × N/√T_still on
    every observable correction (the bound is 1.0; the paper sits near 2.14 since it keeps stage
    3's noise only), sigmas honest. The batch fit is the one the bound is of, a steady bias
    (``fit_random_walk=False``: N/√T is the Cramér–Rao bound of a constant bias in white noise;
    the walk and wander grid's average is tested on records that wander, test_wander_*, and by
    bench.accuracy), a quarter of the default fit's CPU. Measured over these 30 (f_b X, g_b X, Y,
    Z): batch 1.22 / 1.02 / 0.98 / 1.04, σ/RMS 0.82 / 0.98 / 1.02 / 0.96; the default fit 1.21 /
    1.02 / 0.98 / 1.17 and 0.91 / 1.07 / 1.14 / 0.96 (its σ the walk average's, no spec given);
    paper 2.00 / 2.14 / 2.14 / 2.59. Thirty, not fewer: over the first 20 the paper's g_b Y is
    1.67 × the bound, over the first 15 1.48, below the 1.6 that tells it from the batch fit."""
    spec = make(lab, "X up", "mid-north", noise=TACTICAL)
    steady = BatchConfig(fit_random_walk=False)
    err = {"paper": [], "batch": []}
    sig = []
    for seed in range(30):
        rec = simulate(spec, 240, 500 + seed)
        truth = np.r_[rec.truth.f_b[0], rec.truth.g_b]
        e = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site)
        err["paper"].append(np.r_[e.corrections.f_b[0], e.corrections.g_b] - truth)
        e = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, lab, spec.site, config=steady)
        err["batch"].append(np.r_[e.corrections.f_b[0], e.corrections.g_b] - truth)
        sig.append(np.r_[e.f_sigma_b[0], e.g_sigma_b])
    bound = np.r_[TACTICAL.accel_vrw, np.full(3, TACTICAL.gyro_arw)] / math.sqrt(240.0)
    rms = {k: np.sqrt(np.mean(np.square(v), axis=0)) for k, v in err.items()}
    assert np.all(rms["batch"] / bound < 1.3), rms["batch"] / bound
    assert np.all(rms["paper"] / bound > 1.6), rms["paper"] / bound
    ratio = np.sqrt(np.mean(np.square(sig), axis=0)) / rms["batch"]
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio


@pytest.mark.slow
def test_a_session_with_the_batch_estimator_replays(tmp_path: Path) -> None:
    from sinsbench.session.replay import replay

    # the shortest settle the profile allows: the settle is not this test's point (~5 s of still data, not 20 s)
    cfg = replace(SHORT, estimator="batch")
    result, block, folder, (_, apply) = run("uart-pty", tmp_path, config=cfg, short_settle=True)
    assert result["status"] == "written" and result["estimator"] == "batch" and apply == 1
    assert len(result["corrections"]["covariance_si"]) == 6
    truth = block.truth()
    g = np.asarray(result["corrections"]["g_b"]["value_rad_s"])
    assert np.all(np.abs(g - truth.g_b) < 4 * np.asarray(result["corrections"]["g_b"]["sigma_rad_s"]))
    assert replay(folder).identical


def test_the_one_factorisation_of_the_innovation_covariance_is_the_lapack_solve() -> None:
    """The filter's update factorises each hypothesis' 4×4 innovation covariance once (L D L',
    written out over the hypothesis axis) for the gain, log|det S| and ν'S⁻¹ν: equal to LAPACK's
    solve and slogdet on positive, badly scaled and indefinite matrices, and a singular
    one gives non-finite numbers, never an exception (np.linalg.solve raises on it: a diverging
    hypothesis would have ended the whole fit)."""
    from sinsbench.estimators.batch import _ldl_solve

    rng = np.random.default_rng(3)
    A = rng.standard_normal((5, 4, 4))
    S = A @ np.swapaxes(A, 1, 2) + 1e-3 * np.eye(4)
    D = np.diag([1e2, 1e-4, 1e-8, 1.0])
    S[1] = D @ S[1] @ D  # units far apart: metres², rad²
    S[2, 3, 3] = S[2, 3, :3] @ np.linalg.solve(S[2, :3, :3], S[2, :3, 3]) - 1e-3  # a pivot below 0
    S[4] = 0.0  # singular
    B, nu = rng.standard_normal((5, 25, 4)), rng.standard_normal((5, 4))
    with np.errstate(all="ignore"):
        d, U, e = _ldl_solve(S, B, nu)
        Ud = U / d[:, None, :]
    ok = slice(0, 4)
    Sinv_nu = np.linalg.solve(S[ok], nu[ok][:, :, None])[:, :, 0]
    K = np.swapaxes(np.linalg.solve(S[ok], np.swapaxes(B[ok], 1, 2)), 1, 2)
    assert np.allclose((Ud @ e[:, :, None])[ok, :, 0], np.einsum("gij,gj->gi", B[ok], Sinv_nu), rtol=1e-7, atol=0)
    KP = K @ np.swapaxes(B[ok], 1, 2)
    assert np.allclose((Ud @ np.swapaxes(U, 1, 2))[ok], KP, rtol=1e-7, atol=1e-9 * np.abs(KP).max())
    sign, logdet = np.linalg.slogdet(S[ok])
    assert np.allclose(np.log(np.abs(d[ok])).sum(axis=1), logdet, rtol=1e-9)
    quad = np.einsum("gi,gi->g", e[ok] * e[ok], 1.0 / d[ok])
    assert np.allclose(quad, np.einsum("gi,gi->g", nu[ok], Sinv_nu), rtol=1e-7)
    assert sign[2] < 0 and np.sum(d[2] < 0) == 1  # the indefinite one: taken as it is, as LU takes it
    assert not np.all(np.isfinite(Ud[4]))  # the singular one: non-finite, the filter drops it
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.solve(S[4:], nu[4:, :, None])


LOW_NOISE_GYROS = NoiseModel(
    accel_vrw=50 * UG_PER_SQRT_HZ, gyro_arw=0.005 * DEG_PER_SQRT_H, accel_turn_on=30 * UG, gyro_turn_on=0.2 * DEG_PER_H
)


def _still_fit(lab: CoefficientSet, noise: NoiseModel, seed: int):
    """A 240 s still record (Z up) through the batch estimator: its estimate, solution, truth, bound."""
    spec = make(lab, "Z up", "mid-north", noise=noise)
    rec = simulate(spec, 240, seed)
    est = _KeptSolution(lab, spec.site, rec.dt)
    e = run_on_record(est, rec.dv_raw, rec.dth_raw, 60.0)
    bound = np.r_[np.full(3, noise.accel_vrw), np.full(3, noise.gyro_arw)] / math.sqrt(240.0)
    return e, est.kept, rec.truth, bound


_STILL_FITS: dict[int, tuple] = {}


def _still_low_noise_fit(lab: CoefficientSet, seed: int):
    """:func:`_still_fit` of a :data:`LOW_NOISE_GYROS` block, each seed fitted once per worker: the
    one-seed test and the over-seeds test share their first seed's record and fit."""
    if seed not in _STILL_FITS:
        _STILL_FITS[seed] = _still_fit(lab, LOW_NOISE_GYROS, seed)
    return _STILL_FITS[seed]


def test_the_data_weigh_a_still_launcher_against_a_swaying_one() -> None:
    """A grid of both motions (:func:`with_motion`) puts :data:`STILL_PRIOR` on the still copies
    and weighs each copy within its motion as the grid alone is weighed; the still weight of the
    posterior is the still copies' sum."""
    from sinsbench.estimators.batch import STILL_PRIOR, still_weight, walk_grid, walk_prior, with_motion

    cfg = BatchConfig()
    grid = walk_grid(cfg)
    both = with_motion(grid)
    assert both.shape == (2 * grid.shape[0], grid.shape[1] + 1)
    assert list(np.unique(both[:, -1])) == [0.0, 1.0]
    w = walk_prior(both, cfg)
    n = grid.shape[0]
    assert w[n:].sum() == pytest.approx(STILL_PRIOR) and w.sum() == pytest.approx(1.0)
    assert np.allclose(w[:n] / w[:n].sum(), walk_prior(grid, cfg), rtol=1e-12)
    assert np.allclose(w[n:] / w[n:].sum(), walk_prior(grid, cfg), rtol=1e-12)
    post = np.r_[np.zeros(n), np.full(n, 1.0 / n)]
    assert still_weight(post, both) == pytest.approx(1.0) and still_weight(post[::-1], both) == 0.0


@pytest.mark.xdist_group("still-low-noise")  # on one worker with the over-seeds test: they share a fit
def test_a_still_low_noise_block_gets_the_gyro_means_bound(lab: CoefficientSet) -> None:
    """A still block with low-noise gyros (0.005 °/√h, 50 µg/√Hz): the data choose the still
    launcher and its horizontal gyros' sigma is the gyro means' N/√T (within 1.1; the swaying
    model alone, which compares the gyro-carried tilt with the accelerometers', gave 1.25–1.32 on
    these records), the vertical's too, the errors within 4 σ of the truth."""
    e, sol, truth, bound = _still_low_noise_fit(lab, 20_000)  # the over-seeds test's first
    assert sol.noise is not None and sol.noise.still_weight > 1.0 - 1e-9
    assert np.all(e.g_sigma_b / bound[3:] < 1.1), e.g_sigma_b / bound[3:]
    assert np.all(e.g_sigma_b / bound[3:] > 0.9), e.g_sigma_b / bound[3:]
    assert np.all(np.abs(e.corrections.g_b - truth.g_b) < 4 * e.g_sigma_b)
    up = 2  # Z up: the vertical accelerometer is observable, at its bound
    assert abs(e.corrections.f_b[up] - truth.f_b[up]) < 4 * e.f_sigma_b[up]
    assert 0.9 < e.f_sigma_b[up] / bound[up] < 1.1


@pytest.mark.slow
@pytest.mark.xdist_group("still-low-noise")
def test_still_low_noise_blocks_are_at_the_bound_over_seeds(lab: CoefficientSet) -> None:
    """Six seeded still low-noise blocks: the gyros' sigma within 1.1 × N/√T on every seed, and
    their errors within it (RMS z of the 18 gyro errors 0.6–1.5: honest, not wide)."""
    z = []
    for seed in range(6):
        e, sol, truth, bound = _still_low_noise_fit(lab, 20_000 + seed)
        assert sol.noise is not None and sol.noise.still_weight > 1.0 - 1e-9
        assert np.all(e.g_sigma_b / bound[3:] < 1.1), e.g_sigma_b / bound[3:]
        z.append((e.corrections.g_b - truth.g_b) / e.g_sigma_b)
    rms_z = float(np.sqrt(np.mean(np.square(z))))
    assert 0.6 < rms_z < 1.5, rms_z
