"""The batch estimator's temperature term (method.md §7): a block still
warming up has biases linear in its temperature, ``b_end + k·(T − T_end)``; given the temperature
per sample, the final fit's thermal hypotheses find the bias at the end with the sigma of that end
value, where a time ramp (the fallback without temperature, main's fit) cannot follow the
exponential warm-up. Array level: the simulator's records straight into the fit."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.countdown import Countdown
from sinsbench.estimators.batch import BatchConfig, estimate_batch
from sinsbench.files.device_profile import load_profile
from sinsbench.session.replay import replay
from sinsbench.session.runner import SessionConfig
from sinsbench.sim.physics import simulate
from sinsbench.sim.scenarios import load_scenario

from .test_session import run

COUNTDOWN = Countdown(stages=3, stage_seconds=30.0, mark_seconds=3.0)  # 30 s alignment + 3 × 30 s: 120 s
ALIGN_S = 30.0
SHORT = Countdown(stages=2, stage_seconds=20.0, mark_seconds=2.0)  # 20 s + 2 × 20 s: the 60 blocks a grid needs


def _fast_warm_up():
    """The warm-up scenario's block (X up; bias and scale temperature coefficients on both
    sensors) at 100 Hz warming with a 60 s time constant: from 20 s to 140 s after power-up the
    temperature climbs 15 °C and its rate falls from 0.30 to 0.04 °C/s (the vertical
    accelerometer's bias moves by ~480 µg, the gyros' by 0.1–0.3 °/h)."""
    spec = load_scenario("warm-up").spec
    assert spec.thermal is not None
    return replace(spec, rate_hz=100.0, thermal=replace(spec.thermal, tau_s=60.0))


@pytest.mark.slow
def test_a_warm_up_is_estimated_at_its_end_within_sigma_with_the_temperature() -> None:
    spec = _fast_warm_up()
    rec = simulate(spec, 120.0, 1, start_s=20.0)
    cfg = BatchConfig(lsb=(spec.dv_lsb, spec.dth_lsb))  # a session's: the data alone, no noise spec
    T = np.round(rec.temperature_c, 2)  # as the UART frames carry it: 0.01 °C
    truth = np.r_[rec.truth_end.f_b, rec.truth_end.g_b]

    def fit(temperature_c, cfg=cfg):
        e = estimate_batch(
            rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, ALIGN_S, COUNTDOWN, cfg, temperature_c
        )
        err = np.r_[e.corrections.f_b, e.corrections.g_b] - truth
        return e, err, np.r_[e.f_sigma_b, e.g_sigma_b]

    e, err, sig = fit(T)
    assert e.temperature_term == "thermal"
    assert e.f_observable_b.tolist() == [True, False, False] and e.g_observable_b.all()
    z = err[[0, 3, 4, 5]] / sig[[0, 3, 4, 5]]  # the vertical accelerometer and the three gyros
    assert np.all(np.abs(z) < 2.0), z
    # without the temperature the fit falls back to the time ramp (main's grid, the same numbers;
    # the swaying model's, fit_still=False): the exponential is not a straight line, the walks take
    # it up with a wider sigma and still miss
    r, err_r, sig_r = fit(None, replace(cfg, fit_still=False))
    assert r.temperature_term == "ramp: no temperature"
    assert abs(err_r[0]) > 2.5 * sig_r[0], (err_r[0], sig_r[0])
    assert sig[0] < 0.8 * sig_r[0] and abs(err[0]) < 0.2 * abs(err_r[0]), (sig[0], sig_r[0], err[0], err_r[0])
    # the horizontal accelerometers' own coefficient tilts the block as the temperature climbs: the
    # ramp's prior (0.05 µg/s across the up) does not hold it and the horizontal gyros are off
    assert abs(err_r[4]) > 2.5 * sig_r[4], (err_r[4], sig_r[4])
    # the still model (the default here) pins the tilt to the gyros: the horizontal ramp is seen, not
    # taken for a gyro bias, and its horizontal gyros hold without the temperature too
    _, err_s, sig_s = fit(None)
    assert np.all(np.abs(err_s[3:]) < 3.0 * sig_s[3:]), err_s[3:] / sig_s[3:]


@pytest.mark.slow
def test_a_thermally_steady_block_keeps_its_fit() -> None:
    """quiet (25 °C throughout): a temperature that does not change has nothing to fit, and the
    thermal grid would turn a specified Gauss–Markov floor into a walk: the fit is the one without
    temperature, to the bit, and says why."""
    spec = replace(load_scenario("quiet").spec, rate_hz=100.0)
    rec = simulate(spec, 60.0, 3)
    cfg = BatchConfig(lsb=(spec.dv_lsb, spec.dth_lsb), accel_bias_instability=5e-5, gyro_bias_instability=5e-8)
    args = (rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, 20.0, SHORT, cfg)
    T = 25.0 + 0.01 * (np.arange(rec.dv_raw.shape[0]) % 2)  # 0.01 °C steps up and down: a steady reading
    e, r = estimate_batch(*args, T), estimate_batch(*args)
    assert e.temperature_term == "ramp: the temperature changed by 0.00 °C (< 0.1 °C)"
    assert r.temperature_term == "ramp: no temperature"
    assert np.array_equal(e.corrections.f_b, r.corrections.f_b) and np.array_equal(e.corrections.g_b, r.corrections.g_b)
    assert np.array_equal(e.f_sigma_b, r.f_sigma_b) and np.array_equal(e.g_sigma_b, r.g_sigma_b)


@pytest.mark.slow
def test_a_block_without_temperature_in_some_blocks_falls_back_to_the_ramp() -> None:
    """CANopen before its first poll of 0x2011: the first samples carry NaN. A block without a
    temperature has no temperature change, so the thermal model cannot be used: the time ramps,
    and the estimate says why."""
    spec = _fast_warm_up()
    rec = simulate(spec, 60.0, 1, start_s=20.0)
    T = rec.temperature_c.copy()
    T[:150] = np.nan  # 1.5 s
    cfg = BatchConfig(lsb=(spec.dv_lsb, spec.dth_lsb))
    args = (rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, 20.0, SHORT, cfg)
    e = estimate_batch(*args, T)
    assert e.temperature_term == "ramp: no temperature in 2 of 60 blocks"  # the first block with one has no change yet
    r = estimate_batch(*args)
    assert np.array_equal(e.corrections.f_b, r.corrections.f_b) and np.array_equal(e.f_sigma_b, r.f_sigma_b)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_a_session_on_a_warming_block_gives_the_estimator_its_temperature(kind: str, tmp_path: Path) -> None:
    """Through the real links: the UART frames carry the temperature per sample, the CANopen link
    polls 0x2011 once a block second and holds it; the session hands it to the estimator, whose
    result says the thermal term was used; on UART the vertical accelerometer's correction is
    within 3σ of the simulator's truth at the end of the last stage (on CAN a held value is as old
    as the reader's last poll, which the unpaced virtual block, running ahead of a loaded reader,
    makes seconds: at this fast warm-up's 0.2 °C/s that is tens of µg, not a measure of the fit).
    The replay gives the estimator the same temperatures (UART: the capture's; CAN: the record's
    temperature.csv) and the session's corrections to the bit. The warm-up does not wait (the
    profile's rate limit far above it)."""
    spec = _fast_warm_up()  # 100 Hz
    prof = load_profile()
    prof = replace(prof, temperature=replace(prof.temperature, max_rate=100.0))
    cfg = SessionConfig(align_seconds=20, stages=2, stage_seconds=20, mark_seconds=2, settle_seconds=2, yes=True)
    result, block, folder, _ = run(kind, tmp_path, cfg, profile=prof, spec=spec, short_settle=True)
    assert result["status"] in ("written", "no-go"), result["message"]
    assert result["temperature_term"] == "thermal"
    last = result["windows"]["stages"][-1]["last"]
    truth = block.truth_now(last[1] // 10_000 - 1)  # the last stage's last sample (100 Hz)
    c = result["corrections"]
    err = c["f_b"]["value_m_s2"][0] - truth.f_b[0]
    if kind == "uart-pty":
        assert abs(err) < 3.0 * c["f_b"]["sigma_m_s2"][0], (err, c["f_b"]["sigma_m_s2"][0])
        assert not (folder / "temperature.csv").exists()  # the capture has them
    else:  # what the link held, as 0x2011 said: the warm-up's values, climbing, none missing
        T = np.loadtxt(folder / "temperature.csv", delimiter=",", skiprows=1)[:, 2]
        assert np.all(np.isfinite(T)) and np.all(np.diff(T) >= 0) and 10.0 < T[0] < T[-1] - 1.0 and T[-1] < 35.0
    r = replay(folder)
    assert r.identical, r.differences
    assert r.estimate.temperature_term == "thermal"
