"""The batch fit at the Cramér–Rao bound on a still block and honest on a swaying one: on a still
record the data put the still launcher's weight at 1 and, the block's wander stated (a none
included), every observable correction's σ is N/√T; nothing stated, the wander hypotheses the
record cannot tell from a steady bias keep their prior and widen it; on a 2′ sway 20 m above
its pivot the weight goes to the swaying model and its σ is the sway's own bound (docs/method.md
§6, docs/benchmarks.md "The bound on every grade of block")."""

from __future__ import annotations

import numpy as np
import pytest

from bench.accuracy import BOUND_CASES, T_STILL, _case_spec, _pad_spec, pad_bound, spec_config, true_hypothesis
from sinsbench.estimators.base import run_on_record
from sinsbench.estimators.batch import (
    SPEC_STEADY_PRIOR,
    STEADY_PRIOR,
    BatchConfig,
    BatchEstimator,
    BatchSolution,
    mixture,
    steady_prior,
    still_weight,
    walk_grid,
    walk_prior,
    walk_weights,
    wander_weights,
)
from sinsbench.sim.physics import simulate

SEEDS = (70000, 70001, 70002)  # bench.accuracy's first seeds of the low-noise gyros' case


def test_a_stated_none_is_a_spec() -> None:
    """A wander stated as none takes the stated spec's steady prior; nothing stated keeps the
    lower one, and a stated figure is a spec as before."""
    assert steady_prior(BatchConfig(), 0) == steady_prior(BatchConfig(), 1) == STEADY_PRIOR
    stated = BatchConfig(wander_stated=True)
    assert steady_prior(stated, 0) == steady_prior(stated, 1) == SPEC_STEADY_PRIOR
    assert steady_prior(BatchConfig(gyro_bias_instability=1e-8), 1) == SPEC_STEADY_PRIOR
    assert steady_prior(BatchConfig(gyro_bias_instability=1e-8), 0) == STEADY_PRIOR
    rw = walk_grid(stated)
    beyond = wander_weights(walk_prior(rw, stated), rw, stated)  # the prior's own weight beyond steady
    assert np.allclose(beyond, 1.0 - SPEC_STEADY_PRIOR)


def _fit(rec, spec, site, cfg: BatchConfig) -> BatchSolution:
    est = BatchEstimator(spec.lab, site, rec.dt, config=cfg)
    run_on_record(est, rec.dv_raw, rec.dth_raw, 60.0, rec.temperature_c)
    return est.solution()


def _sigmas_under_priors(rec, spec, site, priors: tuple[float, ...]) -> tuple[list[np.ndarray], float]:
    """One final fit of a still record, its hypotheses averaged under each steady prior of
    ``priors`` (the fit is the same: only the weights change): per prior the σ of the vertical
    accelerometer (along the up) and of the three gyros, SI; and the still launcher's weight."""
    est = BatchEstimator(spec.lab, site, rec.dt)
    run_on_record(est, rec.dv_raw, rec.dth_raw, 60.0, rec.temperature_c)
    assert est._acc is not None
    flt, _, _ = est._acc.final()
    xs, Ps = flt.end_estimates()
    up_b = spec.C_bt[2]
    out, still = [], 0.0
    for p in priors:
        w = walk_weights(flt.loglik, flt.rw, est.config, steady=(p, p))
        _, P = mixture(w, xs, Ps)
        out.append(np.r_[np.sqrt(up_b @ P[3:6, 3:6] @ up_b), np.sqrt(np.diag(P)[6:9])])
        still = still_weight(w, flt.rw)
    return out, still


@pytest.mark.slow
def test_a_still_block_gets_the_still_model_and_its_bound() -> None:
    spec, site, bound = _case_spec(BOUND_CASES[0])  # ARW 0.005 °/√h, VRW 50 µg/√Hz, Z up
    b = np.r_[bound[0], bound[3:]]
    stated, unstated = [], []
    for seed in SEEDS:
        (s_stated, s_unstated), still = _sigmas_under_priors(
            simulate(spec, T_STILL, seed), spec, site, (SPEC_STEADY_PRIOR, STEADY_PRIOR)
        )
        assert still > 1.0 - 1e-9
        stated.append(s_stated / b)
        unstated.append(s_unstated / b)
    stated_rms = np.sqrt(np.mean(np.square(stated), axis=0))
    unstated_rms = np.sqrt(np.mean(np.square(unstated), axis=0))
    # the gyros' σ is N/√T to 5 % (their noise is measured to 0.3 % from 24 000 samples); the
    # vertical accelerometer's rests on its velocity random walk measured from 240 innovations (±5 %)
    assert np.all(np.abs(stated_rms[1:] - 1.0) < 0.05), stated_rms
    assert abs(stated_rms[0] - 1.0) < 0.1, stated_rms
    # nothing stated: the hypotheses the data cannot tell from steady widen every σ
    assert np.all(unstated_rms > stated_rms), (unstated_rms, stated_rms)


@pytest.mark.slow
def test_a_swaying_block_gets_the_sway_model_and_stays_honest() -> None:
    name = "pad-sway/2arcmin-20m"
    spec = _pad_spec(name)
    rec = simulate(spec, T_STILL, 95000)
    sol = _fit(rec, spec, spec.site, spec_config(spec))
    assert sol.noise is not None and sol.noise.still_weight < 1e-9
    bound, _ = pad_bound(spec, rec, true_hypothesis(spec, name))
    k = int(np.argmax(np.abs(rec.C_rest[2])))  # the body axis nearest the up (X: the rail's block)
    sig = np.sqrt(np.diag(sol.P))
    ratio = np.r_[sig[3 + k], sig[6:9]] / np.r_[bound[k], bound[3:]]
    # the swaying model's own bound (the tilt the gyros carry against the accelerometers'): not
    # the still one's, which this record cannot have, and not far above it
    assert np.all((ratio > 0.9) & (ratio < 1.2)), ratio
