"""The batch estimator carries the motion of a
swaying launcher (the gyros' attitude history, the lever arm), measures its noise from the
residuals of that model rather than from the scatter of sub-means, keeps its constant-bias fit on
a steady block, and keeps running sums so a preview costs what its new samples cost.

The margins are set from a Monte Carlo run once (bench/accuracy.py, docs/benchmarks.md): under
pad-sway the batch gyro sigmas are 0.95–1.05 × N/√T and the errors within them; main's were up to
20 × N/√T (the sway counted as noise) with errors of (θ(T) − θ(0))/T."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.countdown import Countdown
from sinsbench.estimators import batch
from sinsbench.estimators.base import run_on_record
from sinsbench.estimators.batch import BatchEstimator, accumulator, estimate_batch
from sinsbench.sim.physics import simulate
from sinsbench.sim.scenarios import load_scenario

SHORT_COUNTDOWN = Countdown(stages=2, stage_seconds=30, mark_seconds=3)  # with 20 s of alignment: 80 s


def _errors_and_sigmas(name: str, seeds: range, start_s: float = 0.0, seconds: float = 80.0):
    sc = load_scenario(name)
    spec = sc.spec
    out = []
    for seed in seeds:
        rec = simulate(spec, seconds, seed, start_s=start_s)
        e = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, 20.0, SHORT_COUNTDOWN)
        C = rec.C_rest
        up = C[2]
        err = np.r_[up @ (e.corrections.f_b - rec.truth_end.f_b), e.corrections.g_b - rec.truth_end.g_b]
        sig = np.r_[math.sqrt(up @ e.covariance_b("f") @ up), e.g_sigma_b]
        out.append((err, sig))
    return spec, out


@pytest.mark.slow
def test_a_swaying_launcher_gives_errors_within_sigmas_at_the_bound() -> None:
    """pad-sway (0.5′ at 0.45 Hz, 0.3′ at 0.8 Hz, 8 m above the pivot), 80 s records: main's gyro
    sigmas were 3–20 × N/√T (the scatter of one-second sub-means is the sway's) and its gyro
    errors (θ(T) − θ(0))/T; here both are the white noise's."""
    spec, out = _errors_and_sigmas("pad-sway", range(2))
    n = spec.noise
    bound = np.r_[n.accel_vrw, np.full(3, n.gyro_arw)] / math.sqrt(80.0)
    for err, sig in out:
        assert np.all(np.abs(err) < 4 * sig), (err / sig)
        # the gyro sigma is the noise's, not the sway's: within 1.5 × N/√T (1.0–1.2 × at 80 s; the
        # accelerometer's includes pad-sway's Gauss–Markov wander, 5 µg, as it should)
        assert np.all(sig[1:] < 1.5 * bound[1:]), sig / bound
        assert np.all(sig > 0.7 * bound), sig / bound


def test_a_steady_block_keeps_its_constant_bias_fit() -> None:
    """quiet without wander: the bias walks the fit weighs leave the sigmas at N/√T (a walk of the
    grid kept whole on a gain of 1 in log-likelihood took 2–3 × N/√T in one record of ten)."""
    sc = load_scenario("quiet")
    spec = replace(sc.spec, noise=replace(sc.spec.noise, accel_bias_instability=0.0, gyro_bias_instability=0.0))
    rec = simulate(spec, 80.0, 3)
    DV, DTH = BatchEstimator(spec.lab, spec.site, rec.dt)._compensated(rec.dv_raw, rec.dth_raw)
    sol = batch.solve(DV, DTH, rec.dt, spec.site)
    assert sol.noise is not None
    n = spec.noise
    e = batch.estimate_from_solution(sol, batch.BatchConfig(), [])
    up = sol.alignment.C_bt[2]
    bound = np.r_[n.accel_vrw, np.full(3, n.gyro_arw)] / math.sqrt(80.0)
    sig = np.r_[math.sqrt(up @ e.covariance_b("f") @ up), e.g_sigma_b]
    assert np.all(sig < 1.2 * bound), sig / bound
    assert sol.noise.gyro_rrw <= math.sqrt(3e-15)  # the walks' posterior mean: at most 0.07 °/h over the 80 s
    assert sol.noise.gyro_arw_b == pytest.approx(np.full(3, n.gyro_arw), rel=0.05)
    assert sol.noise.accel_vrw_t == pytest.approx(np.full(3, n.accel_vrw), rel=0.35)  # 80 one-second blocks


def test_a_preview_costs_its_new_samples_and_changes_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    """Item 7: main re-concatenated and refitted all the data at every preview. Here a preview
    navigates only the samples since the last one, and leaves the result what it would have been
    without it, to the last bit."""
    sc = load_scenario("pad-sway")
    spec = sc.spec
    rec = simulate(spec, 80.0, 5)
    dv, dth, dt = rec.dv_raw, rec.dth_raw, rec.dt
    seen: list[int] = []
    real = accumulator.navigate

    def counting(DV, DTH, *a, **k):
        seen.append(DV.shape[0])
        return real(DV, DTH, *a, **k)

    monkeypatch.setattr(accumulator, "navigate", counting)
    n_align = round(20.0 / dt)

    def run(previews: bool):
        est = BatchEstimator(spec.lab, spec.site, dt, SHORT_COUNTDOWN)
        est.align(dv[:n_align], dth[:n_align])
        n = est.stage_samples()
        for k in range(SHORT_COUNTDOWN.stages):
            s = slice(n_align + k * n, n_align + (k + 1) * n)
            if previews:
                for m in range(round(3.0 / dt), n, round(3.0 / dt)):  # every 3 s
                    est.preview(dv[s][:m], dth[s][:m])
            est.run_stage(dv[s], dth[s])
        return est.result()

    seen.clear()
    with_previews = run(True)
    n_stage, step = round(30.0 / dt), round(3.0 / dt)
    previews = len(range(step, n_stage, step))
    # block by block, each sample once: a preview navigates its new samples (and the short block
    # after the last whole one, never kept), a stage's end only what came after its last preview
    # (main's and the first sway fit's end took the whole stage again: a 60-minute stage cost 35 %
    # of a core in its last minute)
    m = round(1.0 / dt)
    total = n_align + SHORT_COUNTDOWN.stages * n_stage
    assert max(seen) <= m
    assert total <= sum(seen) <= total + (previews + 1) * SHORT_COUNTDOWN.stages * m
    plain = run(False)
    # to the last bit: a replay (no previews) reproduces the session
    assert np.array_equal(with_previews.corrections.g_b, plain.corrections.g_b)
    assert np.array_equal(with_previews.g_sigma_b, plain.g_sigma_b)


@pytest.mark.slow
def test_a_swaying_session_through_a_real_link_lands_within_4_sigma(tmp_path: Path) -> None:
    """One short session on the virtual block over a real pseudo-terminal, the launcher swaying
    (pad-sway): written, and every gyro correction within 4σ of the truth (the profile's motion
    limits opened for the sway: quasi-static stillness is another item of the issue)."""
    from sinsbench.files.device_profile import load_profile

    from .test_session import SHORT, run

    spec = load_scenario("pad-sway").spec
    prof = load_profile()
    prof = replace(prof, review=replace(prof.review, motion_rate=math.radians(0.2), motion_accel=0.05))
    cfg = replace(SHORT, estimator="batch")
    result, block, _, _ = run("uart-pty", tmp_path, config=cfg, profile=prof, spec=spec)
    assert result["status"] == "written", result.get("review")
    truth = block.truth()
    g = np.asarray(result["corrections"]["g_b"]["value_rad_s"])
    s = np.asarray(result["corrections"]["g_b"]["sigma_rad_s"])
    assert np.all(np.abs(g - truth.g_b) < 4 * s), (g - truth.g_b) / s
    n = spec.noise
    T = cfg.align_seconds + cfg.stages * cfg.stage_seconds
    assert np.all(s < 1.5 * n.gyro_arw / math.sqrt(T)), s / (n.gyro_arw / math.sqrt(T))


@pytest.mark.slow
def test_a_2_arcmin_sway_at_20_m_stays_with_the_swaying_model_and_honest() -> None:
    """A 2′ sway at 0.3 Hz, 20 m above the pivot (bench.accuracy's ``pad-sway/2arcmin-20m``), two
    seeded 240 s records: the data give the still launcher no weight (its tilt track is the
    sway's, hundreds of the gyro noise per block), the gyro sigmas stay the swaying model's
    (within 1.2 × the bound of the filter that knows the true noise and wander, bench.accuracy's
    pad_bound) and every observable error within 4 σ of the truth at the end."""
    from bench.accuracy import _pad_spec, pad_bound, true_hypothesis

    name = "pad-sway/2arcmin-20m"
    spec = _pad_spec(name)
    for seed in (1, 2):
        rec = simulate(spec, 240.0, seed)
        est = BatchEstimator(spec.lab, spec.site, rec.dt, config=batch.BatchConfig(lsb=(spec.dv_lsb, spec.dth_lsb)))
        e = run_on_record(est, rec.dv_raw, rec.dth_raw, 60.0, rec.temperature_c)
        sol = est.solution()
        assert sol.noise is not None and sol.noise.still_weight < 1e-9
        bound, _ = pad_bound(spec, rec, true_hypothesis(spec, name))
        assert np.all(e.g_sigma_b < 1.2 * bound[3:]), e.g_sigma_b / bound[3:]
        up = rec.C_rest[2]
        err = np.r_[up @ (e.corrections.f_b - rec.truth_end.f_b), e.corrections.g_b - rec.truth_end.g_b]
        sig = np.r_[math.sqrt(up @ e.covariance_b("f") @ up), e.g_sigma_b]
        assert np.all(np.abs(err) < 4 * sig), err / sig
