"""The compensation model (method.md §2) and its exact inverse."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sinsbench.core.coefficients import CoefficientSet, Corrections, SensorTriad
from sinsbench.core.error_model import compensate, raw_from_true

from .conftest import coefficient_sets

increments = arrays(np.float64, (64, 3), elements=st.floats(-0.2, 0.2, allow_nan=False))


def test_forward_model_matches_eq1_eq2_written_out() -> None:
    """One sample, every term of eqs. 1, 2, 8, 9 written out by hand for axis X."""
    a = SensorTriad([1.01, 1.0, 1.0], [0.98, 1.0, 1.0], [0.1, 0, 0], [0.01, 0.02, 0, 0, 0, 0], [0.03, 0.04, 0, 0, 0, 0])
    g = SensorTriad(
        [1.02, 1.0, 1.0], [0.97, 1.0, 1.0], [1e-4, 0, 0], [0.005, 0.006, 0, 0, 0, 0], [0.007, 0.008, 0, 0, 0, 0]
    )
    F = np.zeros((3, 3))
    F[0, 1], F[0, 2] = 2e-5, 3e-5
    cs = CoefficientSet(a, g, F)
    corr = Corrections([0.001, 0, 0], [2e-6, 0, 0])
    dt = 0.01
    dv = np.array([[0.5, -0.2, 0.3]])
    dth = np.array([[-0.01, 0.02, -0.03]])
    DV, DTH = compensate(dv, dth, dt, cs, corr)
    DVx = 0.98 * 0.5 * 0 + 1.01 * 0.5 + 0.1 * dt + 0.03 * -0.2 + 0.02 * 0.3 + 0.001 * dt
    assert np.isclose(DV[0, 0], DVx, rtol=0, atol=1e-15)
    # Y and Z: unit scale, no misalignment, no bias.
    assert np.allclose(DV[0, 1:], [-0.2, 0.3], rtol=0, atol=1e-15)
    DTHx = 0.97 * -0.01 + 1e-4 * dt + 0.005 * 0.02 + 0.008 * -0.03 + 2e-5 * DV[0, 1] + 3e-5 * DV[0, 2] + 2e-6 * dt
    assert np.isclose(DTH[0, 0], DTHx, rtol=0, atol=1e-16)


@settings(max_examples=200, deadline=None)
@given(cs=coefficient_sets, dv=increments, dth=increments, dt=st.sampled_from([1e-3, 2.5e-3, 5e-3, 1e-2]))
def test_inverse_round_trip_is_exact(cs: CoefficientSet, dv: np.ndarray, dth: np.ndarray, dt: float) -> None:
    """raw → true → raw and true → raw → true agree to floating-point precision, mixed signs included."""
    corr = Corrections([0.01, -0.02, 0.03], [1e-5, -2e-5, 3e-5])
    DV, DTH = compensate(dv, dth, dt, cs, corr)
    dv2, dth2 = raw_from_true(DV, DTH, dt, cs, corr)
    assert np.allclose(dv2, dv, rtol=0, atol=1e-15)
    assert np.allclose(dth2, dth, rtol=0, atol=1e-15)
    DV3, DTH3 = compensate(dv2, dth2, dt, cs, corr)
    assert np.allclose(DV3, DV, rtol=0, atol=1e-15)
    assert np.allclose(DTH3, DTH, rtol=0, atol=1e-15)


def test_inverse_handles_the_sign_split() -> None:
    """With very unequal S+ and S-, the inverse picks the right scale factor on each side of zero."""
    a = SensorTriad([1.1, 1.1, 1.1], [0.9, 0.9, 0.9], np.zeros(3), np.zeros(6), np.zeros(6))
    cs = CoefficientSet(a, SensorTriad.ideal())
    DV = np.array([[1.1, -0.9, 0.0]])
    dv, _ = raw_from_true(DV, np.zeros((1, 3)), 0.01, cs)
    assert np.allclose(dv, [[1.0, -1.0, 0.0]], atol=1e-15)


def test_ideal_set_is_identity() -> None:
    rng = np.random.default_rng(0)
    dv, dth = rng.normal(size=(10, 3)), rng.normal(size=(10, 3))
    DV, DTH = compensate(dv, dth, 0.005, CoefficientSet())
    assert np.array_equal(DV, dv) and np.array_equal(DTH, dth)
