"""The pad physics of the simulator: the
launcher's sway with its lever arm, the pad vibration, the bias wander (Gauss–Markov and random
walk), the warm-up with its temperature coefficients, their continuity over a power-up simulated
in chunks, and the temperature the virtual block serves on its links."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sinsbench.core.attitude import parse_axis, prefix_products, rotation_matrix, rotation_vector
from sinsbench.core.coefficients import CoefficientSet
from sinsbench.core.error_model import compensate
from sinsbench.core.site import Site
from sinsbench.core.units import DEG, DEG_PER_H, G0, PPM, UG
from sinsbench.errors import ConfigError
from sinsbench.protocol.samples import STATUS_TEMPERATURE
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.physics import (
    BlockSpec,
    Bump,
    NoiseModel,
    Sway,
    SwayMode,
    Thermal,
    Vibration,
    gauss_markov_at,
    random_walk_at,
    simulate,
)
from sinsbench.sim.scenarios import load_scenario
from tests.conftest import collect, open_link

SITE = Site(math.radians(35.7), 1190.0, math.radians(47.0), parse_axis("+Y"))
ARCMIN = DEG / 60
X_T, Y_T = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
PAD_SWAY = Sway(
    (SwayMode(X_T, 0.5 * ARCMIN, 0.45), SwayMode(Y_T, 0.3 * ARCMIN, 0.8, 0.7)),
    gust_rms_rad=0.2 * ARCMIN,
    lever_arm_m=8.0,
)
THERMAL = Thermal(
    10.0,
    35.0,
    8.0,
    accel_bias_tc=np.array([12.0, -8.0, 15.0]) * UG,
    gyro_bias_tc=np.array([0.015, -0.01, 0.02]) * DEG_PER_H,
    accel_scale_tc=np.array([20.0, 15.0, -10.0]) * PPM,
    gyro_scale_tc=np.array([8.0, -5.0, 6.0]) * PPM,
)


def still(lab: CoefficientSet, **kw) -> BlockSpec:
    """A noise-free block, X up, whose true set is its lab set (the readings are the physics)."""
    return replace(BlockSpec(SITE, parse_axis("+X"), lab, lab, rate_hz=200.0), **kw)


# --- sway -----------------------------------------------------------------------------------
def test_sway_gyro_increments_integrate_back_to_the_swaying_attitude(lab: CoefficientSet) -> None:
    """The angle increments are exact differences of the attitude: the strapdown integration
    C_k+1 = exp(−w_ie dt)·C_k·exp(Δθ_k) of the compensated counts follows the true swaying attitude
    to 1e-9 rad (the count quantization) all through the record, a bump's turn included."""
    bump = Bump(8.0, parse_axis("+Y"), 2.0, 0.2, rotation_rad=0.05 * DEG, rotation_axis_b=parse_axis("+Z"))
    rec = simulate(still(lab, sway=PAD_SWAY, bumps=(bump,)), 20.0, 1)
    _, DTH = compensate(rec.dv_raw, rec.dth_raw, rec.dt, lab)
    P = prefix_products(rotation_matrix(DTH))
    k = np.arange(1, rec.n)
    C_int = rotation_matrix(-np.multiply.outer(k * rec.dt, SITE.w_ie_t())) @ rec.C_bt[0] @ P[:-1]
    err = np.linalg.norm(rotation_vector(np.swapaxes(C_int, 1, 2) @ rec.C_bt[1:]), axis=1)
    swing = np.linalg.norm(rotation_vector(np.swapaxes(rec.C_bt, 1, 2) @ rec.C_bt[0]), axis=1)
    assert swing.max() > 0.5 * ARCMIN  # the block really sways (so 1e-9 rad means something)
    assert err.max() < 1e-9
    C0 = still(lab).C_bt  # the rest pose at the end carries the bump's turn, not the sway
    assert np.allclose(rec.C_rest, C0 @ rotation_matrix([0.0, 0.0, 0.05 * DEG]), rtol=0, atol=1e-15)


def test_sway_attitude_is_the_modes_about_the_pivot(lab: CoefficientSet) -> None:
    """C_bt(t) = R(θ_t(t))·C_bt0 with θ_t the sum of the modes (no gusts here): a closed form."""
    sway = Sway((SwayMode(X_T, 0.5 * ARCMIN, 0.45), SwayMode(Y_T, 0.3 * ARCMIN, 0.8, 0.7)), lever_arm_m=8.0)
    spec = still(lab, sway=sway)
    rec = simulate(spec, 5.0, 1)
    t = np.arange(rec.n) * rec.dt
    theta = np.multiply.outer(0.5 * ARCMIN * np.sin(2 * np.pi * 0.45 * t), X_T) + np.multiply.outer(
        0.3 * ARCMIN * np.sin(2 * np.pi * 0.8 * t + 0.7), Y_T
    )
    assert np.abs(rec.C_bt - rotation_matrix(theta) @ spec.C_bt).max() < 1e-14


def test_lever_arm_acceleration_is_zero_mean_in_velocity(lab: CoefficientSet) -> None:
    """Integrated in the tangent frame with the true attitude, the velocity increments give the
    lever arm's velocity dr/dt = ω × (R·[0, 0, L]) (its peak L·A·2πf for a mode) and nothing that
    grows: the tangential and centripetal acceleration of the sway is zero-mean in velocity."""
    L, A, f = 8.0, 0.5 * ARCMIN, 0.45
    sway = Sway((SwayMode(X_T, A, f),), lever_arm_m=L)
    rec = simulate(still(lab, sway=sway), 30.0, 1)
    DV, _ = compensate(rec.dv_raw, rec.dth_raw, rec.dt, lab)
    C_mid = 0.5 * (rec.C_bt[:-1] + rec.C_bt[1:])
    dv_t = np.einsum("nij,nj->ni", C_mid, DV[:-1]) - np.array([0.0, 0.0, SITE.g]) * rec.dt
    v = np.cumsum(dv_t, axis=0)
    t = np.arange(1, rec.n) * rec.dt
    r_dot = sway.lever_velocity_t(t, 1) - sway.lever_velocity_t(np.zeros(1), 1)
    assert np.abs(r_dot).max() == pytest.approx(2 * L * A * 2 * np.pi * f, rel=0.01)  # from −peak to +peak
    assert np.abs(v - r_dot).max() < 2e-5  # m/s, against a swing of 2 × 3.3e-3 m/s
    still_rec = simulate(still(lab, sway=replace(sway, lever_arm_m=0.0)), 30.0, 1)
    DV0, _ = compensate(still_rec.dv_raw, still_rec.dth_raw, still_rec.dt, lab)
    v0 = np.cumsum(np.einsum("nij,nj->ni", C_mid, DV0[:-1]) - np.array([0.0, 0.0, SITE.g]) * rec.dt, axis=0)
    assert np.abs(v0).max() < 2e-5  # no lever arm: the swaying block reads gravity only


# --- continuity over a power-up -------------------------------------------------------------
def _everything(lab: CoefficientSet) -> BlockSpec:
    noise = NoiseModel(
        accel_bias_instability=200 * UG,
        accel_bias_tau=5.0,
        gyro_bias_instability=2 * DEG_PER_H,
        gyro_bias_tau=5.0,
        accel_rrw=2e-4,
        gyro_rrw=1e-6,
    )
    return still(lab, sway=PAD_SWAY, noise=noise, thermal=replace(THERMAL, fluctuation_c=0.5, fluctuation_tau_s=3.0))


def test_two_chunks_are_one_long_run(lab: CoefficientSet) -> None:
    """Sway (modes and gusts), wander and temperature are functions of the time since power-up and
    of the power-up's seed: two chunks with their own seeds join into the long run exactly (the
    counts to the one count the quantization carry loses at the seam)."""
    spec = _everything(lab)
    a = simulate(spec, 20.0, 11, power_seed=7)
    b1 = simulate(spec, 10.0, 12, a.turn_on, power_seed=7)
    b2 = simulate(spec, 10.0, 13, a.turn_on, start_s=10.0, power_seed=7)
    for name in ("C_bt", "wander_accel", "wander_gyro", "gm_accel", "gm_gyro", "temperature_c"):
        joined = np.concatenate([getattr(b1, name), getattr(b2, name)])
        assert np.allclose(joined, getattr(a, name), rtol=0, atol=1e-15 * max(1.0, np.abs(joined).max())), name
    for name in ("dv_counts", "dth_counts"):
        joined = np.concatenate([getattr(b1, name), getattr(b2, name)])
        assert np.abs(np.cumsum(joined, 0) - np.cumsum(getattr(a, name), 0)).max() <= 1, name
    assert np.allclose(b2.truth_end.f_b, a.truth_end.f_b, rtol=1e-12) and np.allclose(
        b2.truth_end.g_b, a.truth_end.g_b, rtol=1e-12
    )
    # the wander and the temperature's fluctuation really move (continuity of a constant cannot fail)
    assert np.abs(a.wander_accel[-1] - a.wander_accel[0]).max() > 50 * UG
    fluct = a.temperature_c - THERMAL.temperature((np.arange(a.n) + 0.5) * a.dt)
    assert 0.2 < fluct.std() < 1.0


def test_the_virtual_block_reads_the_same_whatever_its_chunk_length(lab: CoefficientSet) -> None:
    """The block simulates its physics in chunks, each with its own seed: with the power-up's seed
    for the continuous parts, 5 s chunks and 20 s chunks give the same samples (to the carry lost at
    each seam) and the same temperatures, across the seams at 5, 10, 15 and 20 s."""
    spec = _everything(lab)
    short, long_ = VirtualBlock(spec, seed=3, link="uart", chunk_s=5.0), VirtualBlock(
        spec, seed=3, link="uart", chunk_s=20.0
    )
    (bs, _), (bl, _) = short.next_samples(5000), long_.next_samples(5000)
    assert np.array_equal(bs.temperature_c, bl.temperature_c)
    assert np.abs(np.cumsum(bs.dv.astype(np.int64) - bl.dv, 0)).max() <= 4
    assert np.abs(np.cumsum(bs.dth.astype(np.int64) - bl.dth, 0)).max() <= 4


def test_the_blocks_gauss_markov_bias_does_not_restart_at_every_chunk(lab: CoefficientSet) -> None:
    """Found on main: the virtual block drew a new stationary Gauss–Markov bias for every physics
    chunk (60 s by default), so the bias jumped at every seam; now it is one process of the
    power-up, and 2 s chunks read as 10 s chunks do."""
    spec = still(lab, noise=NoiseModel(gyro_bias_instability=5 * DEG_PER_H, gyro_bias_tau=100.0))
    a, b = VirtualBlock(spec, seed=3, link="uart", chunk_s=2.0), VirtualBlock(spec, seed=3, link="uart", chunk_s=10.0)
    (ba, _), (bb, _) = a.next_samples(2000), b.next_samples(2000)
    assert np.abs(np.cumsum(ba.dth.astype(np.int64) - bb.dth, 0)).max() <= 6


# --- wander ----------------------------------------------------------------------------------
def test_random_walk_variance_grows_with_time() -> None:
    """A bias random walk of q per √s: the variance of its change over τ is q²·τ (overlapping
    differences of one seeded 4000 s run, three axes; within 30 %), ten times more at 10 × τ."""
    q = 1e-5
    t = np.arange(0.0, 4000.0, 0.5)
    b = random_walk_at(t, 5, 3, q)
    assert np.all(b[0] == 0)
    var = {}
    for tau in (10.0, 100.0):
        lag = int(tau / 0.5)
        var[tau] = np.mean((b[lag:] - b[:-lag]) ** 2)
        assert var[tau] == pytest.approx(q * q * tau, rel=0.3)
    assert var[100.0] / var[10.0] == pytest.approx(10.0, rel=0.4)


def test_gauss_markov_wander_has_its_level_and_correlation_time() -> None:
    sigma, tau = 3e-6, 10.0
    t = np.arange(0.0, 3000.0, 0.05)
    x = gauss_markov_at(t, 9, 2, sigma, tau)
    assert x.std() == pytest.approx(sigma, rel=0.15)
    lag = int(tau / 0.05)
    r = np.mean(x[:-lag] * x[lag:]) / np.mean(x * x)
    assert r == pytest.approx(math.exp(-1), abs=0.12)


def test_truth_end_is_the_truth_plus_the_wander_at_the_end(lab: CoefficientSet) -> None:
    """Without temperature effects, what an estimate referred to the end should find is the
    constant truth minus the bias the sensor adds at the last sample (the gyros' g-sensitivity
    sees the accelerometers' part, as the lab compensation with the corrections applied does)."""
    rec = simulate(still(lab, noise=_everything(lab).noise), 30.0, 2, power_seed=4)
    b_a, b_g = rec.wander_accel[-1], rec.wander_gyro[-1]
    assert np.allclose(rec.truth_end.f_b, rec.truth.f_b - b_a, rtol=0, atol=1e-9)
    assert np.allclose(rec.truth_end.g_b, rec.truth.g_b - b_g + lab.F @ b_a, rtol=0, atol=1e-12)
    assert np.abs(b_a).max() > 10 * UG and np.abs(b_g).max() > 0.1 * DEG_PER_H


# --- temperature -----------------------------------------------------------------------------
def test_warm_up_curve_and_thermal_bias_at_the_end_equal_truth_end(lab: CoefficientSet) -> None:
    """T(t) = end + (start − end)·exp(−t/τ) per sample; at the end of the record the compensated
    readings plus truth_end are the true gravity and Earth rate (the thermal bias and scale
    change, as this pose sees them, are in truth_end), and truth_end − truth is the closed form."""
    spec = still(lab, thermal=THERMAL)
    rec = simulate(spec, 100.0, 1)
    t_mid = (np.arange(rec.n) + 0.5) * rec.dt
    assert rec.temperature_c.shape == (rec.n,)
    assert np.allclose(rec.temperature_c, 35.0 - 25.0 * np.exp(-t_mid / 8.0), rtol=0, atol=1e-12)
    dT = rec.temperature_c[-1] - 25.0
    C = spec.C_bt
    f_true, w_true = C.T @ [0.0, 0.0, SITE.g], C.T @ SITE.w_ie_t()
    expected_f = -(THERMAL.accel_bias_tc + THERMAL.accel_scale_tc * f_true) * dT
    expected_g = -(THERMAL.gyro_bias_tc + THERMAL.gyro_scale_tc * w_true) * dT - lab.F @ expected_f
    assert np.allclose(rec.truth_end.f_b - rec.truth.f_b, expected_f, rtol=1e-3, atol=1e-9)
    assert np.allclose(rec.truth_end.g_b - rec.truth.g_b, expected_g, rtol=1e-3, atol=1e-13)
    assert abs(expected_f[0]) > 200 * UG  # X up: 20 ppm/°C of 1 g plus 12 µg/°C, over 10 °C
    # the block compensated with truth_end reads the true gravity and Earth rate at the end
    DV, DTH = compensate(rec.dv_raw, rec.dth_raw, rec.dt, lab, rec.truth_end)
    last = slice(-1000, None)  # the last 5 s: settled to 4e-4 °C
    T_s = 1000 * rec.dt
    assert np.allclose(DV[last].sum(0) / T_s, f_true, rtol=0, atol=0.1 * UG)
    assert np.allclose(DTH[last].sum(0) / T_s, w_true, rtol=0, atol=1e-3 * DEG_PER_H)
    DV0, _ = compensate(rec.dv_raw, rec.dth_raw, rec.dt, lab, rec.truth)
    assert np.abs(DV0[last].sum(0) / T_s - f_true).max() > 200 * UG  # the constant truth does not


def test_block_sets_the_temperature_status_bit_per_sample(lab: CoefficientSet) -> None:
    """A block heating past 70 °C: its samples carry the temperature of their moment and the
    status bit from the moment it leaves the range, not from the whole batch."""
    hot = Thermal(60.0, 80.0, 5.0)
    block = VirtualBlock(still(lab, thermal=hot), link="uart")
    batch, idx = block.next_samples(1000)  # 5 s at 200 Hz
    T = hot.temperature((idx + 0.5) / 200.0)
    assert np.allclose(batch.temperature_c, np.round(T * 100) / 100, rtol=0, atol=1e-9)
    flagged = (batch.status & STATUS_TEMPERATURE) != 0
    assert np.array_equal(flagged, np.round(T * 100) / 100 > 70.0)
    assert flagged.any() and not flagged.all()
    assert block.read(*block.o.temperature_value) == round(T[-1] * 100)


def test_the_blocks_truth_now_follows_the_warm_up(lab: CoefficientSet) -> None:
    """VirtualBlock.truth_now: the truth referred to the latest sample it produced (mid-chunk and
    at a chunk's end, where it is that record's truth_end)."""
    block = VirtualBlock(still(lab, thermal=THERMAL), link="uart", chunk_s=5.0)
    C = still(lab).C_bt
    f_true = C.T @ [0.0, 0.0, SITE.g]
    for n in (300, 700):  # to 1.5 s (mid-chunk), then to 5 s (the chunk's last sample)
        _, idx = block.next_samples(n)
        dT = THERMAL.temperature(np.array([(idx[-1] + 0.5) / 200.0]))[0] - 25.0
        expected = block.truth().f_b - (THERMAL.accel_bias_tc + THERMAL.accel_scale_tc * f_true) * dT
        assert np.allclose(block.truth_now().f_b, expected, rtol=1e-3, atol=1e-9)
    assert np.array_equal(block.truth_now().f_b, block._chunk(0).truth_end.f_b)


@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_host_reads_the_warm_up_on_the_link(kind: str, lab: CoefficientSet) -> None:
    """Through a real link: the per-sample temperature in the UART frames follows the warm-up
    curve, and 0x2011 (UART and CANopen) reads the block's current temperature."""
    warm = Thermal(10.0, 35.0, 2.0)
    with open_link(kind, spec=still(lab, thermal=warm)) as (block, _server, link):
        got = collect(link, 400)
        if kind.startswith("uart"):
            n = got.time_us.astype(np.int64) // 5000 - 1
            T = warm.temperature((n + 0.5) / 200.0)
            assert np.allclose(got.temperature_c, np.round(T * 100) / 100, rtol=0, atol=1e-6)
            assert got.temperature_c.max() - got.temperature_c.min() > 1.0  # it warms within the batch
        before = block.sample_index
        centi = int(link.read(*link.od.objects.temperature_value))
        after = block.sample_index
        lo = warm.temperature(np.array([max(before - 1, 0) + 0.5]) / 200.0)[0]
        hi = warm.temperature(np.array([after + 0.5]) / 200.0)[0]
        assert round(lo * 100) - 1 <= centi <= round(hi * 100) + 1
        assert centi > 1000  # not the constant 25 °C either: above the 10 °C of power-up and climbing
        assert centi != 2500


# --- vibration -------------------------------------------------------------------------------
def test_pad_vibration_on_all_three_axes(lab: CoefficientSet) -> None:
    """axis None: each body axis vibrates on its own with the PSD; a 1000 Hz block sees the whole
    20–200 Hz band, a 200 Hz block only 20–90 Hz (0.62 of the rms)."""
    vib = Vibration(None, (0.01**2) / 180.0, (20.0, 200.0), 0.0, 100.0)
    assert vib.rms_m_s2 == pytest.approx(0.01 * G0)
    ideal = CoefficientSet()
    fast = simulate(replace(still(ideal), rate_hz=1000.0, vibrations=(vib,)), 20.0, 3)
    a = fast.dv_raw / fast.dt
    a = a - a.mean(0)
    assert a.std(0) == pytest.approx(np.full(3, vib.rms_m_s2), rel=0.03)
    corr = np.corrcoef(a.T)
    assert np.abs(corr[np.triu_indices(3, 1)]).max() < 0.05
    slow = simulate(replace(still(ideal), vibrations=(vib,)), 20.0, 3)
    b = slow.dv_raw / slow.dt
    assert (b - b.mean(0)).std(0) == pytest.approx(np.full(3, vib.rms_m_s2 * math.sqrt(70 / 180)), rel=0.03)


# --- scenarios -------------------------------------------------------------------------------
def test_pad_scenarios_carry_their_physics() -> None:
    sway = load_scenario("pad-sway").spec.sway
    assert sway is not None and sway.lever_arm_m == 8.0 and sway.gust_rms_rad == 0
    assert [(m.amplitude_rad / ARCMIN, m.freq_hz) for m in sway.modes] == [
        pytest.approx((0.5, 0.45)),
        pytest.approx((0.3, 0.8)),
    ]
    gusty = load_scenario("gusty").spec
    assert gusty.sway is not None and gusty.sway.lever_arm_m == 20.0 and gusty.sway.gust_rms_rad > 0
    assert gusty.vibrations[0].axis_b is None and gusty.vibrations[0].rms_m_s2 == pytest.approx(0.01 * G0, rel=1e-3)
    th = load_scenario("warm-up").spec.thermal
    assert th is not None and (th.start_c, th.end_c, th.tau_s) == (10.0, 35.0, 300.0)
    quiet, noisy = load_scenario("quiet").spec, load_scenario("noisy-block").spec
    # three times the profile's noise spec (0.03 °/√h, 75 µg/√Hz: 1.5 × quiet's), the rest quiet's
    assert noisy.noise.gyro_arw == pytest.approx(3 * 1.5 * quiet.noise.gyro_arw)
    assert noisy.noise.accel_vrw == pytest.approx(3 * 1.5 * quiet.noise.accel_vrw)
    assert noisy.noise.gyro_bias_instability == quiet.noise.gyro_bias_instability
    wander = load_scenario("wander").spec.noise
    assert wander.gyro_rrw > 0 and wander.accel_rrw > 0
    assert wander.gyro_bias_instability > quiet.noise.gyro_bias_instability
    for name in ("pad-sway", "gusty", "warm-up", "noisy-block", "wander"):
        true = load_scenario(name).spec.true  # the drift (the truth) is quiet's
        assert true.accel_od() == quiet.true.accel_od() and true.gyro_od() == quiet.true.gyro_od()


BAD = [
    ('[sway]\n[[sway.mode]]\naxis = "+Z"\namplitude_arcmin = 0.5\nfreq_hz = 0.4\n', "sway.mode[0].axis"),
    ("[sway]\nlever_arm = 8.0\n", "sway.lever_arm"),
    ("[sway]\n[[sway.mode]]\naxis = \"+X\"\namplitude_arcmin = 0.5\n", "sway.mode[0].freq_hz"),
    ("[thermal]\nstart_c = 10.0\nend_c = 35.0\ntau_s = 0.0\n", "thermal.tau_s"),
    ("[thermal]\nstart_c = 10.0\nend_c = 35.0\ntau_s = 300.0\naccel_bias_tc_ug_per_c = [1.0, 2.0]\n", "accel_bias_tc"),
    ("[noise]\ngyro_rrw_deg_h_per_sqrt_h = -1.0\n", "noise.gyro_rrw_deg_h_per_sqrt_h"),
]


@pytest.mark.parametrize(("extra", "key"), BAD)
def test_bad_pad_keys_are_named(tmp_path, extra: str, key: str) -> None:
    from sinsbench.files.resources import find_profile

    base = find_profile("scenarios", "quiet").read_text()
    base = base[: base.index("[noise]")]  # quiet without its noise table (a [noise] of the case's own)
    p = tmp_path / "bad.toml"
    p.write_text(base + "\n" + extra)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.").replace("[", r"\[").replace("]", r"\]")):
        load_scenario(p)
