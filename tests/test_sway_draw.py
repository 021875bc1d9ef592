"""Issue 12 item 3, the diagnosis of the pad-sway Monte Carlo (docs/benchmarks.md "Round 3 —
sway"): the vertical gyro's 1.34 × its bound in 24 sessions was those sessions' draw of the
white noise, not the estimator. On a swaying record the batch estimate is the best estimate of
that record (the same filter knowing the true noise, :func:`bench.accuracy.pad_bound`), and the
sway itself changes it by nothing: the same record without its sway (the sway draws nothing
from the record's generator, so the noise is the same to the bit) gives the same corrections.

This test passes on 618d5cc too: it pins the finding (the estimator was right), and fails if a
change makes the sway, the lever arm, the measured noise or the walk averaging cost accuracy."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from bench.accuracy import pad_bound
from sinsbench.core.countdown import Countdown
from sinsbench.estimators.batch import BatchConfig, estimate_batch
from sinsbench.sim.physics import simulate
from sinsbench.sim.scenarios import load_scenario

COUNTDOWN = Countdown(stages=2, stage_seconds=18, mark_seconds=3)  # with 20 s of alignment: 56 s
SECONDS = 56.0  # under batch.WALK_MIN_BLOCKS: the steady fit, seconds of CPU rather than tens


def test_the_batch_estimate_of_a_swaying_record_is_its_best_and_the_sway_costs_nothing() -> None:
    spec = load_scenario("pad-sway").spec
    white = replace(spec, noise=replace(spec.noise, accel_bias_instability=0.0, gyro_bias_instability=0.0))
    still = replace(white, sway=None)
    seed = 91003  # the seed whose vertical gyro noise is 3.0 σ off in 240 s, the largest of the 24
    rec, rec0 = simulate(white, SECONDS, seed), simulate(still, SECONDS, seed)
    assert np.array_equal(rec.truth_end.g_b, rec0.truth_end.g_b)
    assert rec.C_rest[2, 0] > 0.9999  # X up: f_b X is the vertical accelerometer, the observable one
    got = []
    for r, cfg in ((rec, None), (rec0, BatchConfig(fit_still=False))):  # the still record under the sway's model
        e = estimate_batch(r.dv_raw, r.dth_raw, r.dt, spec.lab, spec.site, 20.0, COUNTDOWN, cfg)
        got.append((np.r_[e.corrections.f_b[0], e.corrections.g_b], np.r_[e.f_sigma_b[0], e.g_sigma_b]))
    (x, sig), (x0, _) = got
    # the sway costs nothing: the same corrections as the still record's, to a tenth of a sigma
    assert np.all(np.abs(x - x0) < 0.1 * sig), (x - x0) / sig
    # the best estimate of this record (the true white noise, no walks): within 0.25 σ of it
    bound, best = pad_bound(white, rec, (0.0, 0.0))
    best_x = np.r_[best[0], best[3:]]
    assert np.all(np.abs(x - best_x) < 0.25 * sig), (x - best_x) / sig
    # and its sigma is that estimate's within 12 % (the noise measured in 56 s of the record)
    best_sig = np.r_[bound[0], bound[3:]]
    assert np.all(np.abs(sig / best_sig - 1.0) < 0.12), sig / best_sig
