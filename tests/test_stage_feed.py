"""A stage fed piece by piece as a session feeds it: the same estimate as the whole record at once
(to the last bit), previews that hold no copy of the stage, and the final fit kept up as the
blocks come against the passes run over every block at the end."""

from __future__ import annotations

import tracemalloc
from dataclasses import replace

import numpy as np
import pytest

from sinsbench.core.alignment import GyroPrior
from sinsbench.core.countdown import Countdown
from sinsbench.estimators.base import run_on_record
from sinsbench.estimators.batch import BatchConfig, BatchEstimator, accumulator
from sinsbench.estimators.paper import PaperEstimator
from sinsbench.sim.physics import simulate
from sinsbench.sim.scenarios import load_scenario

ALIGN_S = 20.0


def _feed(est, dv, dth, T, pieces: int, preview_every: int) -> list:
    """Align, then every stage in pieces of ``pieces`` samples with a preview every
    ``preview_every`` samples (as the session's stage step does) and one at its last sample;
    the previews as (stage, samples so far, result)."""
    n_al = round(ALIGN_S / est.dt)
    est.align(dv[:n_al], dth[:n_al], T[:n_al])
    n = est.stage_samples()
    shown = []
    for k in range(est.countdown.stages):
        a0 = n_al + k * n
        last = 0
        for a in range(0, n, pieces):
            got = min(a + pieces, n)
            est.feed_stage(dv[a0 + a : a0 + got], dth[a0 + a : a0 + got], T[a0 + a : a0 + got])
            if got - last >= preview_every or got == n:
                last = got
                shown.append((k, got, est.preview_stage()))
        est.end_stage()
    return shown


@pytest.mark.parametrize("kind", ["batch", "paper"])
def test_a_stage_fed_in_pieces_with_previews_gives_the_whole_record_s_estimate_to_the_bit(kind: str) -> None:
    sc = load_scenario("warm-up")  # a temperature that moves: the batch fit's thermal term is fed too
    cd = Countdown(stages=2, stage_seconds=30.0, mark_seconds=3.0)
    rec = simulate(sc.spec, ALIGN_S + 60.0, 4)
    dv, dth, T = rec.dv_raw, rec.dth_raw, rec.temperature_c
    cls = BatchEstimator if kind == "batch" else PaperEstimator
    pieces = cls(sc.spec.lab, sc.spec.site, rec.dt, cd)
    shown = _feed(pieces, dv, dth, T, pieces=37, preview_every=round(3.0 / rec.dt))
    got = pieces.result()
    whole = run_on_record(cls(sc.spec.lab, sc.spec.site, rec.dt, cd), dv, dth, ALIGN_S, T)
    for a, b in [
        (got.corrections.f_b, whole.corrections.f_b),
        (got.corrections.g_b, whole.corrections.g_b),
        (got.f_sigma_b, whole.f_sigma_b),
        (got.g_sigma_b, whole.g_sigma_b),
    ]:
        assert np.array_equal(a, b)
    for s_got, s_whole in zip(got.stages, whole.stages, strict=True):
        assert np.array_equal(s_got.cumulative.f_b, s_whole.cumulative.f_b)
        assert np.array_equal(s_got.cumulative.g_b, s_whole.cumulative.g_b)
    # a preview is the estimate over the stage so far: the one at a stage's last sample is its end's
    n, n_al = pieces.stage_samples(), round(ALIGN_S / rec.dt)
    ends = [r for k, got, r in shown if got == n]
    assert len(ends) == cd.stages and len(shown) > 4 * cd.stages
    for r, stage in zip(ends, whole.stages, strict=True):
        assert r is not None and np.array_equal(r.cumulative.g_b, stage.cumulative.g_b)
    # and one mid-stage equals the same window taken whole by a fresh estimator
    m, mid = next((got, r) for k, got, r in shown if k == 1 and got > n // 2)
    fresh = cls(sc.spec.lab, sc.spec.site, rec.dt, cd)
    fresh.align(dv[:n_al], dth[:n_al], T[:n_al])
    fresh.run_stage(dv[n_al : n_al + n], dth[n_al : n_al + n], T[n_al : n_al + n])
    s = slice(n_al + n, n_al + n + m)
    again = fresh.preview(dv[s], dth[s], T[s])
    assert mid is not None and again is not None
    assert np.array_equal(mid.cumulative.f_b, again.cumulative.f_b)
    assert np.array_equal(mid.g_sigma_b, again.g_sigma_b, equal_nan=True)


def test_a_short_stage_is_refused_at_its_end_naming_the_samples() -> None:
    sc = load_scenario("quiet")
    cd = Countdown(stages=1, stage_seconds=30.0, mark_seconds=3.0)
    rec = simulate(sc.spec, ALIGN_S + 10.0, 1)
    est = BatchEstimator(sc.spec.lab, sc.spec.site, rec.dt, cd)
    n_al = round(ALIGN_S / rec.dt)
    est.align(rec.dv_raw[:n_al], rec.dth_raw[:n_al])
    est.feed_stage(rec.dv_raw[n_al:], rec.dth_raw[n_al:])
    fed = rec.dv_raw.shape[0] - n_al
    with pytest.raises(ValueError, match=f"a stage needs {est.stage_samples()} samples, got {fed}"):
        est.end_stage()


def test_previews_of_a_long_stage_hold_no_float64_copy_of_it() -> None:
    """A 100 s stage at 1000 Hz (100 000 samples: its float64 increments are 4.8 MB) fed in 50 ms
    pieces with a preview every 6 s: what the estimator allocates at its peak, beyond what it
    held before the stage, stays below a quarter of one float64 copy of the stage (the window
    interface handed it the stage so far at every preview: a whole copy at the last ones)."""
    sc = load_scenario("quiet-1khz")
    stage_s = 100.0
    cd = Countdown(stages=1, stage_seconds=stage_s, mark_seconds=10.0)
    rec = simulate(sc.spec, ALIGN_S + stage_s, 2)
    dv, dth, T = rec.dv_raw, rec.dth_raw, rec.temperature_c
    n_al, n = round(ALIGN_S / rec.dt), round(stage_s / rec.dt)
    est = BatchEstimator(sc.spec.lab, sc.spec.site, rec.dt, cd)
    est.align(dv[:n_al], dth[:n_al], T[:n_al])
    piece, every = round(0.05 / rec.dt), round(6.0 / rec.dt)
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    last = 0
    for a in range(0, n, piece):
        s = slice(n_al + a, n_al + a + piece)
        est.feed_stage(dv[s], dth[s], T[s])
        if a + piece - last >= every:
            last = a + piece
            assert est.preview_stage() is not None
    est.end_stage()
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    copy = 48 * n  # the stage's increments as float64 (two (n, 3) arrays)
    assert peak < copy / 4, (peak, copy)


def test_the_final_fit_kept_up_as_the_blocks_come_agrees_with_the_passes_over_every_block(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The fold from 60 blocks (its first whole one about 36 blocks later, the next one after it)
    over a 160 s record at 200 Hz: the final fit is the fold's (its noise measured on part of
    the data), within 0.05 σ of the three passes over every block at the end and its sigmas
    within 1 %, and the same to the bit whether the record came in pieces or whole."""
    monkeypatch.setattr(accumulator, "FOLD_FROM_BLOCKS", 60)
    sc = load_scenario("wander")
    cd = Countdown(stages=2, stage_seconds=70.0, mark_seconds=7.0)
    rec = simulate(sc.spec, ALIGN_S + 140.0, 3)
    dv, dth, T = rec.dv_raw, rec.dth_raw, rec.temperature_c
    est = BatchEstimator(sc.spec.lab, sc.spec.site, rec.dt, cd)
    _feed(est, dv, dth, T, pieces=50, preview_every=round(7.0 / rec.dt))
    acc = est._acc
    assert acc is not None and acc.fold is not None and acc.fold.whole and acc.fold.c < len(acc.blocks)
    kept = acc.solution(final=True)
    exact = acc.solution_of(*acc._passes(acc.fit_blocks()))
    sig = np.sqrt(np.diag(exact.P))[3:9]
    assert np.all(np.abs(kept.x[3:9] - exact.x[3:9]) < 0.05 * sig)
    assert np.allclose(np.sqrt(np.diag(kept.P))[3:9], sig, rtol=0.01)
    whole = run_on_record(BatchEstimator(sc.spec.lab, sc.spec.site, rec.dt, cd), dv, dth, ALIGN_S, T)
    assert np.array_equal(est.result().corrections.g_b, whole.corrections.g_b)
    assert np.array_equal(est.result().f_sigma_b, whole.f_sigma_b)


def test_the_fit_without_the_history_s_priors_is_kept_up_beside_the_one_with_them(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """With ``prior_check`` the final fit is tested by a second one without the history's priors:
    both are kept up (a fold each), so the test costs no passes at the end, and the kept-up fit
    without the priors is within 0.05 σ of its passes over every block."""
    monkeypatch.setattr(accumulator, "FOLD_FROM_BLOCKS", 60)
    sc = load_scenario("quiet")
    cd = Countdown(stages=2, stage_seconds=70.0, mark_seconds=7.0)
    rec = simulate(sc.spec, ALIGN_S + 140.0, 5)
    prior = GyroPrior(mean_b=(0.0, 0.0, 0.0), sigma_b=(3e-8, 3e-8, 3e-8))
    cfg = BatchConfig(gyro_prior=prior, prior_check=True)
    est = BatchEstimator(sc.spec.lab, sc.spec.site, rec.dt, cd, cfg)
    _feed(est, rec.dv_raw, rec.dth_raw, rec.temperature_c, pieces=100, preview_every=round(7.0 / rec.dt))
    acc = est._acc
    assert acc is not None and len(acc._folds) == 2 and all(v[0] is not None for v in acc._folds.values())
    passes = accumulator._Accumulator._passes
    calls: list[int] = []

    def counted(self, blocks):
        calls.append(len(blocks))
        return passes(self, blocks)

    monkeypatch.setattr(accumulator._Accumulator, "_passes", counted)
    got = est.result()
    assert calls == [] and got.history_prior is not None
    alone = acc.copy()
    alone.cfg = replace(cfg, gyro_prior=None)
    exact = alone.solution_of(*passes(alone, alone.fit_blocks()))
    kept = alone.solution(final=True)
    sig = np.sqrt(np.diag(exact.P))[3:9]
    assert np.all(np.abs(kept.x[3:9] - exact.x[3:9]) < 0.05 * sig)
