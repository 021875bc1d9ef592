"""The six-position plan fit against an external six-position calibration of the same dwells
(`bench/plans.py --external`): the Ferraris equations, written here from the paper (without the
bench extra), and imucal's own ``FerrarisCalibration`` (with it; skipped without), on one seed of a
square block, where the Ferraris model (each axis exactly along gravity) holds."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from numpy.typing import NDArray

from bench.plans import PLAN_CASES, case_spec, compare_six_position, dwell_axes

SEED = 90_000


def textbook_ferraris(
    f_dwells: list[NDArray[np.float64]], attitudes: list[NDArray[np.float64]], g: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The accelerometer part of the Ferraris calibration (Ferraris et al. 1995, eqs. 19–23): the
    mean of each axis-up and axis-down dwell as columns ``U_p``, ``U_n``; bias ``diag(U_p + U_n)/2``;
    scale ``K_a`` the row norms of ``U_p − U_n`` over ``2g``."""
    where = dwell_axes(attitudes)
    U_p = np.column_stack([f_dwells[where[f"{a}_p"]].mean(0) for a in "xyz"])
    U_n = np.column_stack([f_dwells[where[f"{a}_a"]].mean(0) for a in "xyz"])
    U_d = U_p - U_n
    return np.sqrt(np.sum(U_d**2, axis=1)) / (2 * g), np.diag(U_p + U_n) / 2


def _check(r) -> None:  # type: ignore[no-untyped-def]
    """Ours and the external calibration agree to a fifth of our σ on the mean scale (S+ + S-)/2
    and the up/down bias f_b + g (S+ − S-)/2, and ours is within 4 σ of the truth."""
    assert np.all(np.abs(r.mean_scale - r.ext_mean_scale) < 0.2 * r.mean_scale_sigma)
    assert np.all(np.abs(r.updown_bias - r.ext_updown_bias) < 0.2 * r.updown_bias_sigma)
    assert np.all(np.abs(r.mean_scale - r.true_mean_scale) < 4 * r.mean_scale_sigma)
    assert np.all(np.abs(r.updown_bias - r.true_updown_bias) < 4 * r.updown_bias_sigma)
    assert np.max(np.abs(r.true_mean_scale) / r.mean_scale_sigma) > 5  # a drift to find (not 0 = 0)
    assert np.max(np.abs(r.true_updown_bias) / r.updown_bias_sigma) > 5


def test_the_plan_fit_agrees_with_the_ferraris_equations_on_a_square_block() -> None:
    spec, plan = case_spec(PLAN_CASES[2])
    _check(compare_six_position(spec, plan, SEED, None, external=textbook_ferraris))


NO_IMUCAL = importlib.util.find_spec("imucal") is None


@pytest.mark.skipif(NO_IMUCAL, reason="imucal is the bench extra (pip install -e '.[bench]'); the CI installs .[test]")
def test_the_plan_fit_agrees_with_imucal_s_ferraris_calibration_on_a_square_block() -> None:
    spec, plan = case_spec(PLAN_CASES[2])
    _check(compare_six_position(spec, plan, SEED, None))
