"""Strapdown navigation and coarse alignment against closed-form truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sinsbench.core.alignment import align
from sinsbench.core.attitude import parse_axis, rotation_matrix, tangent_from_up_and_reference
from sinsbench.core.earth import W_IE, earth_rate_t, gravity_t
from sinsbench.core.navigation import attitude_history, navigate
from sinsbench.core.site import Site

LAT = math.radians(35.7)
AZ = math.radians(30.0)
G = 9.7962
DT = 0.01


def still_increments(C_bt: np.ndarray, n: int, w_ie_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    DV = np.tile(C_bt.T @ np.array([0, 0, G]) * DT, (n, 1))
    DTH = np.tile(C_bt.T @ w_ie_t * DT, (n, 1))
    return DV, DTH


def reference_loop(DV, DTH, C0, w, g):
    """Plain per-sample loop of the same recursion, the independent reference for the scan."""
    C, v, p = C0.copy(), np.zeros(3), np.zeros(3)
    Ew, Ec = rotation_matrix(-w * DT), rotation_matrix(-2 * w * DT)
    for k in range(DV.shape[0]):
        C_new = Ew @ C @ rotation_matrix(DTH[k])
        v_new = Ec @ v + 0.5 * (C + C_new) @ DV[k] + gravity_t(g) * DT
        p = p + 0.5 * (v + v_new) * DT
        C, v = C_new, v_new
    return C, v, p


def test_still_block_navigates_to_zero() -> None:
    w = earth_rate_t(LAT, AZ)
    C0 = tangent_from_up_and_reference([0.2, -0.1, 0.97], parse_axis("+X"))
    DV, DTH = still_increments(C0, 6000, w)
    sol = navigate(DV, DTH, DT, C0, w, G)
    assert np.allclose(sol.C_bt[-1], C0, atol=1e-12)
    assert np.abs(sol.v_t).max() < 1e-9 and np.abs(sol.p_t).max() < 1e-8


def test_scan_equals_the_per_sample_loop() -> None:
    rng = np.random.default_rng(3)
    w = earth_rate_t(LAT, AZ)
    C0 = tangent_from_up_and_reference([0.0, 0.0, 1.0], parse_axis("+X"))
    DV, DTH = still_increments(C0, 2000, w)
    DV = DV + rng.normal(size=DV.shape) * 1e-3
    DTH = DTH + rng.normal(size=DTH.shape) * 1e-4
    sol = navigate(DV, DTH, DT, C0, w, G)
    C, v, p = reference_loop(DV, DTH, C0, w, G)
    assert np.allclose(sol.C_bt[-1], C, atol=1e-12)
    assert np.allclose(sol.v_t[-1], v, atol=1e-11)
    assert np.allclose(sol.p_t[-1], p, atol=1e-10)


def test_vertical_accelerometer_bias_gives_half_b_t_squared() -> None:
    w = earth_rate_t(LAT, AZ)
    C0 = tangent_from_up_and_reference([1.0, 0, 0], parse_axis("+Y"))  # X up
    DV, DTH = still_increments(C0, 6000, w)
    b = 1e-3
    DV[:, 0] += b * DT  # X (up) reads 1 mm/s² too much
    sol = navigate(DV, DTH, DT, C0, w, G)
    T = 60.0
    # rel 1e-4: Coriolis turns a little of the vertical velocity sideways (second order in 2 W_ie T)
    assert sol.v_t[-1, 2] == pytest.approx(b * T, rel=1e-4)
    assert sol.p_t[-1, 2] == pytest.approx(0.5 * b * T**2, rel=1e-4)
    assert np.hypot(*sol.v_t[-1, :2]) == pytest.approx(W_IE * math.cos(LAT) * b * T**2, rel=0.05)


def test_horizontal_gyro_bias_tilts_gravity_into_velocity() -> None:
    """A gyro residual eps about tangent axis 1 tilts the frame: v2 = +g eps t²/2 (method.md §6)."""
    w = earth_rate_t(LAT, AZ)
    C0 = tangent_from_up_and_reference([0, 0, 1.0], parse_axis("+X"))  # Z up, X along axis 1
    DV, DTH = still_increments(C0, 6000, w)
    eps = 1e-6
    DTH[:, 0] += eps * DT
    sol = navigate(DV, DTH, DT, C0, w, G)
    T = 60.0
    assert sol.v_t[-1, 1] == pytest.approx(-G * eps * T**2 / 2, rel=1e-3)


def test_attitude_history_keeps_a_still_block_still() -> None:
    w = earth_rate_t(LAT, AZ)
    C0 = tangent_from_up_and_reference([0.3, 0.3, 0.9], parse_axis("+Y"))
    _, DTH = still_increments(C0, 24000, w)
    C = attitude_history(DTH, DT, C0, w)
    assert np.abs(C - C0).max() < 1e-11  # rad: rounding over 24 000 samples


@pytest.mark.parametrize(("up", "ref"), [("+X", "+Y"), ("+Z", "+X"), ([0.3, -0.2, 0.93], "+X")])
def test_alignment_recovers_the_true_attitude(up, ref) -> None:
    up_b = parse_axis(up) if isinstance(up, str) else np.array(up) / np.linalg.norm(up)
    site = Site(LAT, 100.0, AZ, parse_axis(ref), G)
    C_true = tangent_from_up_and_reference(up_b, site.reference_axis_b)
    DV, DTH = still_increments(C_true, 3000, site.w_ie_t())
    al = align(DV, DTH, DT, site)
    assert al.method == "surveyed"
    assert np.allclose(al.C_bt, C_true, atol=1e-12)


def test_gyrocompass_finds_the_azimuth_with_an_honest_sigma() -> None:
    rng = np.random.default_rng(4)
    site = Site(LAT, 0.0, AZ, parse_axis("+X"), G)
    C_true = tangent_from_up_and_reference([0, 0, 1.0], site.reference_axis_b)
    arw = 5.8e-6  # rad/√s (0.02 °/h/√h)
    errs, sigmas = [], []
    for _ in range(40):
        DV, DTH = still_increments(C_true, 6000, site.w_ie_t())
        DTH = DTH + rng.normal(size=DTH.shape) * arw * math.sqrt(DT)
        al = align(DV, DTH, DT, site.with_azimuth(None), gyro_drift_sigma=0.0)
        errs.append((al.azimuth_rad - AZ + math.pi) % (2 * math.pi) - math.pi)
        sigmas.append(al.azimuth_sigma_rad)
        assert al.azimuth_sigma_rad == al.azimuth_noise_sigma_rad  # no east-gyro prior: the noise alone
    assert al.method == "gyrocompass"
    expected = arw / math.sqrt(60.0) / (W_IE * math.cos(LAT))
    assert np.mean(sigmas) == pytest.approx(expected, rel=0.3)
    assert 0.6 < np.sqrt(np.mean(np.square(errs))) / expected < 1.5


def test_alignment_refuses_a_moving_block_and_a_vertical_reference() -> None:
    site = Site(LAT, 0.0, AZ, parse_axis("+Z"), G)
    C = tangent_from_up_and_reference([0, 0, 1.0], parse_axis("+X"))
    DV, DTH = still_increments(C, 100, site.w_ie_t())
    with pytest.raises(ValueError, match="vertical"):
        align(DV, DTH, DT, site)
    with pytest.raises(ValueError, match="still"):
        align(DV * 3, DTH, DT, Site(LAT, 0.0, AZ, parse_axis("+X"), G))
