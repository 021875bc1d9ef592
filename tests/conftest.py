"""Shared fixtures and strategies."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import strategies as st

from sinsbench.coefficients import CoefficientSet, SensorTriad
from sinsbench.scenarios import load_coefficients


def _arr(n: int, lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    return st.lists(st.floats(lo, hi, allow_nan=False), min_size=n, max_size=n).map(np.array)


def _triad(bias_max: float) -> st.SearchStrategy[SensorTriad]:
    return st.builds(
        SensorTriad,
        _arr(3, 0.9, 1.1),
        _arr(3, 0.9, 1.1),
        _arr(3, -bias_max, bias_max),
        _arr(6, -0.05, 0.05),
        _arr(6, -0.05, 0.05),
    )


coefficient_sets = st.builds(CoefficientSet, _triad(0.5), _triad(1e-3), _arr(9, -1e-4, 1e-4))
"""Any coefficient set the ICD's write checks accept."""


@pytest.fixture(scope="session")
def lab() -> CoefficientSet:
    """The shipped example lab set."""
    return load_coefficients("sins-r1-lab")
