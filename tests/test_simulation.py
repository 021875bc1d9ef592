"""The simulated block's physics against the statistics and closed forms it should have."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sinsbench.core.attitude import parse_axis, rotation_vector
from sinsbench.core.coefficients import CoefficientSet
from sinsbench.core.error_model import compensate
from sinsbench.core.site import Site
from sinsbench.core.units import DEG, DEG_PER_H, DEG_PER_SQRT_H, G0, PPM, UG, UG_PER_SQRT_HZ
from sinsbench.sim.physics import BlockSpec, Bump, NoiseModel, Vibration, drifted, quantize_with_carry, simulate

SITE = Site(math.radians(35.7), 1190.0, math.radians(47.0), parse_axis("+Y"))


def spec(lab: CoefficientSet, **kw) -> BlockSpec:
    base = BlockSpec(SITE, parse_axis("+X"), lab, lab, rate_hz=200.0)
    return replace(base, **kw)


def test_same_seed_same_counts_other_seed_other_counts(lab: CoefficientSet) -> None:
    s = spec(lab, noise=NoiseModel(accel_vrw=50 * UG_PER_SQRT_HZ, gyro_arw=0.02 * DEG_PER_SQRT_H))
    a, b, c = simulate(s, 10, 7), simulate(s, 10, 7), simulate(s, 10, 8)
    assert np.array_equal(a.dv_counts, b.dv_counts) and np.array_equal(a.dth_counts, b.dth_counts)
    assert not np.array_equal(a.dv_counts, c.dv_counts)


def test_quantization_with_carry_never_accumulates() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(100000, 3)) * 3.7e-6 + 9.8e-3
    q = quantize_with_carry(x, 1e-6)
    assert q.dtype == np.int64
    err = np.cumsum(q, axis=0) * 1e-6 - np.cumsum(x, axis=0)
    assert np.abs(err).max() <= 0.5e-6 + 1e-12


def test_noise_free_still_block_reads_gravity_and_earth_rate(lab: CoefficientSet) -> None:
    rec = simulate(spec(lab), 20, 1)
    DV, DTH = compensate(rec.dv_raw, rec.dth_raw, rec.dt, lab)
    f_b = DV.sum(0) / (rec.n * rec.dt)
    w_b = DTH.sum(0) / (rec.n * rec.dt)
    C = spec(lab).C_bt
    assert np.allclose(f_b, C.T @ [0, 0, SITE.g], atol=1e-7)  # quantization only: < 1 LSB over 20 s
    assert np.allclose(w_b, C.T @ SITE.w_ie_t(), atol=1e-10)


def test_white_noise_and_gauss_markov_have_their_stated_levels(lab: CoefficientSet) -> None:
    nm = NoiseModel(
        accel_vrw=60 * UG_PER_SQRT_HZ,
        gyro_arw=0.05 * DEG_PER_SQRT_H,
        gyro_bias_instability=0.5 * DEG_PER_H,
        gyro_bias_tau=2.0,
    )
    rec = simulate(spec(CoefficientSet(), noise=nm, rate_hz=1000.0), 200, 3)
    dv = rec.dv_raw - rec.dv_raw.mean(0)
    assert dv.std(0) == pytest.approx(np.full(3, nm.accel_vrw * math.sqrt(rec.dt)), rel=0.02)
    gm = rec.gm_gyro
    assert gm.std() == pytest.approx(nm.gyro_bias_instability, rel=0.1)
    lag = int(2.0 / rec.dt)  # autocorrelation at one correlation time is e^-1
    r = np.mean(gm[:-lag] * gm[lag:]) / np.mean(gm * gm)
    assert r == pytest.approx(math.exp(-1), abs=0.08)


def test_turn_on_bias_is_per_power_up_and_in_the_truth(lab: CoefficientSet) -> None:
    nm = NoiseModel(accel_turn_on=30 * UG, gyro_turn_on=0.2 * DEG_PER_H)
    s = spec(lab, noise=nm, true=drifted(lab, accel_bias=np.array([1e-4, 0, 0])))
    a, b = simulate(s, 1, 1), simulate(s, 1, 2)
    assert not np.allclose(a.turn_on.f_b, b.turn_on.f_b)
    # X is up and unscaled-drift-free: the truth is drift + turn-on (to scale-factor products)
    assert a.truth.f_b[0] == pytest.approx(1e-4 + a.turn_on.f_b[0], rel=1e-3)
    assert a.truth.g_b == pytest.approx(a.turn_on.g_b, rel=1e-3, abs=1e-12)


def test_vibration_rectifies_through_unequal_scale_factors(lab: CoefficientSet) -> None:
    """Zero-mean vibration along horizontal X plus S+ ≠ S- drift gives a steady bias
    (ΔS+·E[a+] + ΔS-·E[a-]) = (ΔS+ - ΔS-)·σ/√(2π) for Gaussian a (method.md §6)."""
    vib = Vibration(parse_axis("+X"), 0.005, (20.0, 400.0), 0.0, 60.0)
    dpos, dneg = 150 * PPM, -100 * PPM
    ideal = CoefficientSet()
    true = drifted(ideal, accel_scale_pos=np.array([dpos, 0, 0]), accel_scale_neg=np.array([dneg, 0, 0]))
    s = BlockSpec(SITE, parse_axis("+Z"), ideal, true, rate_hz=1000.0, vibrations=(vib,))
    rec = simulate(s, 60, 5)
    raw_mean = rec.dv_raw[:, 0].sum() / 60.0  # what an ideal-coefficient host sees, m/s²
    dv_x = rec.dv_raw[:, 0] / rec.dt
    assert dv_x.std() == pytest.approx(vib.rms_m_s2, rel=0.02)
    expected = -(dpos - dneg) * vib.rms_m_s2 / math.sqrt(2 * math.pi)  # raw reads this much less on average
    assert raw_mean == pytest.approx(expected, rel=0.05)
    assert abs(expected) > 100 * UG  # the effect is visible, not rounding


def test_bump_jolts_and_turns_the_block(lab: CoefficientSet) -> None:
    bump = Bump(5.0, parse_axis("+Y"), 20.0, 0.2, rotation_rad=0.5 * DEG, rotation_axis_b=parse_axis("+Z"))
    rec = simulate(spec(lab, bumps=(bump,)), 10, 1)
    C0, C1 = rec.C_bt[0], rec.C_bt[-1]
    assert rotation_vector(C0.T @ C1) == pytest.approx([0, 0, 0.5 * DEG], abs=1e-9)
    DV, _ = compensate(rec.dv_raw, rec.dth_raw, rec.dt, lab)
    f = DV / rec.dt
    s = slice(int(5.0 / rec.dt), int(5.2 / rec.dt))
    assert np.abs(f[s, 1]).max() > 19.0  # the jolt along Y
    assert np.abs(f[: s.start, 1]).max() < 0.1 and np.linalg.norm(f[-1]) == pytest.approx(SITE.g, abs=0.05)


def test_four_minutes_at_1khz_is_vectorised(lab: CoefficientSet) -> None:
    """Not a timing test: checks the record's shape and that the physics at 1 kHz stays exact."""
    nm = NoiseModel(accel_vrw=50 * UG_PER_SQRT_HZ, gyro_arw=0.02 * DEG_PER_SQRT_H, accel_bias_instability=5 * UG)
    rec = simulate(spec(lab, noise=nm, rate_hz=1000.0), 240, 1)
    assert rec.dv_counts.shape == (240000, 3)
    assert rec.time_us[-1] == 240_000_000
    assert abs(rec.dv_raw[:, 0].mean() / rec.dt - G0) < 0.02  # X up reads ~1 g
