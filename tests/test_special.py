"""The functions sinsbench writes itself rather than import scipy's for them (sinsbench.core.special)
give scipy's numbers: the AR(1) recursion ``scipy.signal.lfilter`` computes, Student's t quantile."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter
from scipy.stats import norm, t

from sinsbench.core.special import Z975, ar1_filter, t975


@pytest.mark.parametrize("n", [0, 1, 127, 128, 129, 5000])
def test_the_ar1_filter_is_scipys_lfilter(n: int) -> None:
    rng = np.random.default_rng(11)
    phi = float(np.exp(-0.01 / 60.0))
    w = rng.standard_normal((n, 3))
    x0 = rng.standard_normal(3)
    want = lfilter([1.0], [1.0, -phi], w, axis=0, zi=(phi * x0)[None, :])[0] if n else np.zeros((0, 3))
    np.testing.assert_allclose(ar1_filter(w, phi, x0), want, rtol=1e-12, atol=1e-12)


def test_t975_is_scipys_quantile() -> None:
    assert Z975 == pytest.approx(float(norm.ppf(0.975)), rel=1e-15)
    worst = max(abs(t975(d) - float(t.ppf(0.975, d))) for d in range(1, 400))
    assert worst < 2e-6
    with pytest.raises(ValueError, match="dof"):
        t975(0)
