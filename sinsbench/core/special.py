"""Functions scipy also has, written here because importing scipy's module for them would cost a
command its start-up: the AR(1) recursion ``scipy.signal.lfilter`` computes (the simulator, and
with it ``sinsbench sim`` and ``demo``, imports no scipy: importing ``scipy.signal`` took 76 % of
a 1.1–2.3 s ``--help`` once, and adds about 1 s after numpy and ``scipy.linalg``;
``tests/test_startup.py`` keeps it out), and Student's t quantile of the history's trend
intervals (``sinsbench history`` prints its table without scipy: a cold ``scipy.special`` costs
0.1–0.4 s). Each is checked against scipy in the tests."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Z975 = 1.959963984540054
"""The standard normal 97.5 % quantile (``scipy.stats.norm.ppf(0.975)``)."""

_T975 = (
    12.706205, 4.302653, 3.182446, 2.776445, 2.570582, 2.446912, 2.364624, 2.306004, 2.262157, 2.228139,
    2.200985, 2.178813, 2.160369, 2.144787, 2.131450, 2.119905, 2.109816, 2.100922, 2.093024, 2.085963,
    2.079614, 2.073873, 2.068658, 2.063899, 2.059539, 2.055529, 2.051831, 2.048407, 2.045230, 2.042272,
)


def t975(dof: int) -> float:
    """Student's t 97.5 % quantile for ``dof`` ≥ 1 degrees of freedom (``scipy.stats.t.ppf(0.975,
    dof)``): a table to 30, then the Cornish–Fisher expansion, within 2e-6 of it."""
    if dof < 1:
        raise ValueError(f"dof must be at least 1, got {dof}")
    if dof <= len(_T975):
        return _T975[dof - 1]
    z, nu = Z975, float(dof)
    return (
        z
        + (z**3 + z) / (4 * nu)
        + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * nu**2)
        + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * nu**3)
    )


def ar1_filter(
    w: NDArray[np.float64], phi: float, x_prev: NDArray[np.float64], block: int = 128
) -> NDArray[np.float64]:
    """``x[k] = phi·x[k-1] + w[k]`` along axis 0 from ``x[-1] = x_prev``, shape (n, ...) (what
    ``scipy.signal.lfilter([1], [1, -phi], w, axis=0, zi=phi·x_prev)`` gives): one matrix product
    per ``block`` samples, the powers of ``phi`` never above 1 (|phi| ≤ 1)."""
    w = np.asarray(w, dtype=float)
    n = w.shape[0]
    out = np.empty_like(w)
    if n == 0:
        return out
    L = min(block, n)
    k = np.arange(L)
    lag = k[:, None] - k[None, :]
    T = np.where(lag >= 0, float(phi) ** np.maximum(lag, 0), 0.0)  # lower-triangular phi^(k-j)
    powers = float(phi) ** (k + 1)
    x = np.asarray(x_prev, dtype=float)
    for s in range(0, n, L):
        m = min(L, n - s)
        out[s : s + m] = T[:m, :m] @ w[s : s + m] + np.multiply.outer(powers[:m], x)
        x = out[s + m - 1]
    return out
