"""The batch estimator's wander states (method.md §7): a Gauss–Markov bias in the
filter, so the estimate of a wandering bias at the end of the data (the moment of launch) comes
with the sigma of that end value. Array level: the simulator's records straight into the fit."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from sinsbench.core.countdown import Countdown
from sinsbench.estimators.batch import (
    MODE_GAUSS_MARKOV,
    MODE_NONE,
    MODE_RAMP,
    SPEC_STEADY_PRIOR,
    STEADY_PRIOR,
    BatchConfig,
    estimate_batch,
    steady_prior,
    walk_grid,
    walk_prior,
)
from sinsbench.estimators.batch.hypotheses import _group_cols, _steady_rows
from sinsbench.sim.physics import simulate
from sinsbench.sim.scenarios import load_scenario

UG = 9.80665e-6
DEG_H = math.radians(1.0) / 3600.0
COUNTDOWN = Countdown(stages=2, stage_seconds=30.0)  # 30 s alignment + 2 × 30 s: 90 s of data
ALIGN_S = 30.0


def _gm_spec(tau: float = 60.0):
    """quiet's block (X up, 35.7° N) at 100 Hz with a strong Gauss–Markov bias (30 µg, 0.5 °/h,
    τ 60 s) and no walks: over a 90 s record the end value moves from the mean by ~1.2 s, 4–7 ×
    the white floor (5 µg / 0.13 °/h of N/√T over the 90 s)."""
    base = load_scenario("wander").spec
    noise = replace(
        base.noise,
        accel_bias_instability=30 * UG,
        accel_bias_tau=tau,
        gyro_bias_instability=0.5 * DEG_H,
        gyro_bias_tau=tau,
        accel_rrw=0.0,
        gyro_rrw=0.0,
    )
    return replace(base, noise=noise, rate_hz=100.0)


def _z(spec, cfg: BatchConfig, seeds: range) -> np.ndarray:
    """(error at the end of the data) / σ of each observable correction (f_b X, g_b X Y Z), per seed."""
    out = []
    for s in seeds:
        rec = simulate(spec, ALIGN_S + 60.0, s)  # exactly the data the fit takes: its end is the record's
        e = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, ALIGN_S, COUNTDOWN, cfg)
        C = rec.C_rest
        truth_f = C.T @ e.observability.project_observable(C @ rec.truth_end.f_b, "f")
        obs = e.observable_corrections()
        assert list(e.f_observable_b) == [True, False, False] and e.g_observable_b.all()
        out.append(np.r_[(obs.f_b - truth_f)[0], obs.g_b - rec.truth_end.g_b] / np.r_[e.f_sigma_b[0], e.g_sigma_b])
    return np.array(out)


@pytest.mark.slow
def test_a_gauss_markov_bias_is_estimated_at_the_end_with_an_honest_sigma() -> None:
    """Five seeded 90 s records (20 normalised errors): with the block's specified bias
    instability in the model the RMS of error/σ is 0.6–1.5 (measured 0.88 on these five, 0.86 on
    ten, per axis 0.76–0.96; for 20 independent unit normals the 95 % range of the RMS is
    0.69–1.31, so the test fails when the sigma is off by more than ~30 %, or by chance in about
    1 % of seed sets; the seeds are fixed). The model of main (steady biases: the Gauss–Markov
    wander counted as nothing) on two of the same records is off by up to 5.7 σ (RMS of z 3.2
    on these two, 3.2 on four): its sigma is the white floor's. On 618d5cc (no wander states, no
    spec: its default walk grid) the five records give RMS 1.91 (gyros 1.9–2.6), past the 1.5 of
    this test; this branch without the spec (the data alone) gives 1.86: 90 s of data cannot tell
    a gyro's Gauss–Markov bias from a steady one, the spec is what makes the sigma honest."""
    spec = _gm_spec()
    lsb = (spec.dv_lsb, spec.dth_lsb)
    n = spec.noise
    cfg = BatchConfig(
        lsb=lsb,
        fit_random_walk=False,  # the specified wander alone: one hypothesis, fast
        accel_bias_instability=n.accel_bias_instability,
        gyro_bias_instability=n.gyro_bias_instability,
        accel_bias_tau_s=n.accel_bias_tau,
        gyro_bias_tau_s=n.gyro_bias_tau,
    )
    z = _z(spec, cfg, range(5))
    rms = float(np.sqrt(np.mean(z**2)))
    assert 0.6 < rms < 1.5, (rms, np.round(z, 2))
    assert np.all(np.sqrt(np.mean(z**2, axis=0)) < 2.0), np.round(z, 2)
    old = _z(spec, BatchConfig(lsb=lsb, fit_random_walk=False, fit_wander=False), range(2))
    assert float(np.sqrt(np.mean(old**2))) > 2.2, np.round(old, 2)


def test_the_grid_holds_gauss_markov_and_ramp_hypotheses_on_the_specified_floor() -> None:
    """The hypotheses of the final fit: every walk on the specified Gauss–Markov bias (the floor
    of the wander), the grid's Gauss–Markov biases larger than it, and the accelerometers' ramps;
    the steady prior on the floor per group, as for the walks."""
    cfg = BatchConfig(gyro_bias_instability=0.1 * DEG_H, gyro_bias_tau_s=120.0)
    grid = walk_grid(cfg)
    assert set(grid[:, 2]) == {MODE_NONE, MODE_GAUSS_MARKOV, MODE_RAMP}
    assert set(grid[:, 5]) == {MODE_GAUSS_MARKOV}  # the spec's, or a larger one: never none
    assert grid[grid[:, 5] == MODE_GAUSS_MARKOV, 6].min() == pytest.approx((0.1 * DEG_H) ** 2)
    w = walk_prior(grid, cfg)
    floor = (grid[:, 0] == 0) & (grid[:, 1] == 0) & (grid[:, 2] == MODE_NONE) & (grid[:, 7] == 1 / 120.0)
    floor &= np.isclose(grid[:, 6], (0.1 * DEG_H) ** 2, rtol=1e-12, atol=0.0)
    # the accelerometers state no wander (0.9 on a steady bias), the gyros do (0.99 on the spec)
    assert (steady_prior(cfg, 0), steady_prior(cfg, 1)) == (STEADY_PRIOR, SPEC_STEADY_PRIOR) == (0.9, 0.99)
    assert w.sum() == pytest.approx(1.0) and w[floor].sum() == pytest.approx(0.9 * 0.99)
    plain = walk_grid(BatchConfig(fit_wander=False))
    assert plain.shape[0] == 64 and np.all(plain[:, [2, 5]] == MODE_NONE)  # main's grid of walks


def test_a_specified_walk_above_the_grids_second_keeps_the_steady_prior_its_value() -> None:
    """A profile's walk at or above the grid's second walk (30 µg/√h, 0.5 °/h/√h): the grid's
    lower walks are raised to it, so the steady row repeats (3 accelerometer and 4 gyro copies);
    each copy used to take the whole steady prior (0.99 became 0.9966 and 0.9975, the Bayes factor
    of a wander 3–4 × too small). Now the copies share it: the steady weight is the prior's, and a
    grid without copies is weighed as before."""
    per_sqrt_h = 1.0 / 60.0
    cfg = BatchConfig(accel_rrw=30.0 * UG * per_sqrt_h, gyro_rrw=0.5 * DEG_H * per_sqrt_h)
    grid = walk_grid(cfg)
    w = walk_prior(grid, cfg)
    for j, copies in ((0, 3), (1, 4)):
        st = _steady_rows(grid, cfg, j)
        _, count = np.unique(grid[:, _group_cols(j)], axis=0, return_counts=True)
        assert count.max() == copies * count.min() and st.sum() == count.max()  # the steady row, `copies` times
        assert w[st].sum() == pytest.approx(SPEC_STEADY_PRIOR, rel=1e-12), (j, w[st].sum())
    plain = BatchConfig(gyro_bias_instability=0.1 * DEG_H, gyro_bias_tau_s=120.0)
    g = walk_grid(plain)
    for j in range(2):  # no copies: every group hypothesis once per row of the other group
        assert len(set(np.unique(g[:, _group_cols(j)], axis=0, return_counts=True)[1])) == 1


@pytest.mark.parametrize(
    ("key", "value"),
    [("gyro_bias_instability", -1e-7), ("accel_bias_instability", math.nan), ("accel_bias_tau_s", 0.0)],
)
def test_a_malformed_wander_spec_names_its_key(key: str, value: float) -> None:
    with pytest.raises(ValueError, match=key):
        kwargs: dict[str, Any] = {key: value}
        BatchConfig(**kwargs)


@pytest.mark.slow
def test_a_block_still_warming_up_is_fitted_as_a_ramp_at_the_end() -> None:
    """The warm-up scenario 30 s after power-up (its vertical accelerometer bias climbs ~17 µg/s:
    the scale factor's 20 ppm/°C read as a bias along gravity, plus the bias coefficient), one
    114 s record: the ramp hypotheses take the accelerometers' posterior (0.98; 0.96 on seed 1),
    the end value is within 2σ (measured −0.43σ, −0.97σ on seed 1) and the sigma is the ramp's,
    13 µg, where main's walks-only grid, which follows the ramp too (its error +0.74σ), reports
    18 µg (its σ/RMS on the 600 s warm-up Monte Carlo: 1.31, docs/benchmarks.md). What this does
    not show: that main is off by > 3σ on a warm-up — it is not, in every warm-up tried (its
    largest walks follow a 2–17 µg/s ramp)."""
    from sinsbench.estimators.batch import BatchEstimator, estimate_from_solution

    spec = replace(load_scenario("warm-up").spec, rate_hz=100.0)
    countdown = Countdown(stages=2, stage_seconds=42.0)
    rec = simulate(spec, ALIGN_S + 84.0, 0, start_s=30.0)
    lsb = (spec.dv_lsb, spec.dth_lsb)
    est = BatchEstimator(spec.lab, spec.site, rec.dt, countdown, BatchConfig(lsb=lsb))
    n0, n1 = round(ALIGN_S / rec.dt), est.stage_samples()
    est.align(rec.dv_raw[:n0], rec.dth_raw[:n0])
    for k in range(2):
        s = slice(n0 + k * n1, n0 + (k + 1) * n1)
        est.run_stage(rec.dv_raw[s], rec.dth_raw[s])
    sol = est.solution()  # the final fit once: the estimate and the weights of its hypotheses
    e = estimate_from_solution(sol, est.config, est.stages)
    assert sol.noise is not None and sol.noise.accel_modes[MODE_RAMP] > 0.5, sol.noise
    err, sig = e.corrections.f_b[0] - rec.truth_end.f_b[0], e.f_sigma_b[0]
    assert abs(err) < 2.0 * sig and sig < 16 * UG, (err / UG, sig / UG)
    old = estimate_batch(
        rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, ALIGN_S, countdown, BatchConfig(lsb=lsb, fit_wander=False)
    )
    assert old.f_sigma_b[0] > 1.25 * sig
