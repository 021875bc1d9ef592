"""Least-squares fits of an accumulated error against time, with honest standard deviations.

The quantities fitted (velocity error, angle error) are sums of white sensor noise: random walks.
Their samples are strongly correlated, so the textbook ``s² (U'U)^-1`` would understate the
spread. Here the noise intensity ``q`` (unit²/s) is estimated from the fit residuals *of the
increments* between marks, which are independent for a random walk, and the covariance of the
estimate is the sandwich ``H Σ H'`` with ``H`` the estimator's matrix and
``Σ_jk = q · min(t_j, t_k)`` the random-walk covariance. The estimate itself is the paper's.

No fixed floor: with no residual degrees of freedom the intensity is not measured and is NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

MIN_NOISE_DOF = 9
"""Degrees of freedom a measured noise variance needs before its sigma is trusted: the paper's
own 10 marks per stage give 9 to each one-parameter fit, the batch estimator needs 10 sub-means
(9), and the alignment's sigmas use 10 sub-means (9). With ``ν`` degrees of freedom a measured
sigma scatters by about ``1/√(2ν)`` (24 % at 9); below that a short session's own scatter can
make its sigma several times too small (at 3 s, 33 ×)."""


@dataclass(frozen=True)
class Fit:
    """One fitted axis.

    Attributes:
        coef: fitted coefficients: ``[slope]`` (unit/s) or ``[slope, curvature]`` (unit/s, unit/s²).
        cov: their covariance.
        sigma: their standard deviations.
        singular_values: of the design matrix (shows the excitation of the fit).
        noise_intensity: estimated random-walk intensity ``q``, unit²/s (NaN with no residual
            degrees of freedom).
        dof: residual degrees of freedom behind ``noise_intensity``.
        solver: ``"ols"`` (normal equations) or ``"svd"`` (SVD least squares).
    """

    coef: NDArray[np.float64]
    cov: NDArray[np.float64]
    sigma: NDArray[np.float64]
    singular_values: NDArray[np.float64]
    noise_intensity: float
    solver: str
    dof: int = 0


def design(t: NDArray[np.float64], quadratic: bool) -> NDArray[np.float64]:
    """Design matrix through the origin: ``[t]`` or ``[t, t²/2]``, shape (n, p)."""
    t = np.asarray(t, dtype=float)
    return np.column_stack([t, 0.5 * t**2]) if quadratic else t[:, None]


def fit_random_walk(
    t: NDArray[np.float64], y: NDArray[np.float64], quadratic: bool = False, solver: str = "ols"
) -> Fit:
    """Fit ``y(t)`` (with ``y(0) = 0``) by least squares through the origin.

    Args:
        t: mark times, s, starting at 0, shape (n,).
        y: accumulated error at the marks, shape (n,).
        quadratic: fit ``[t, t²/2]`` instead of ``[t]``.
        solver: ``"ols"``: ``(U'U)^-1 U'y`` (the paper's eq. 3, for the well-excited axis);
            ``"svd"``: minimum-norm least squares through the SVD (Golub & Van Loan), which stays
            sound when ``U'U`` is ill-conditioned.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    U = design(t, quadratic)
    sv = np.linalg.svd(U, compute_uv=False)
    if solver == "ols":
        H = np.linalg.solve(U.T @ U, U.T)
    elif solver == "svd":
        H = np.linalg.pinv(U)
    else:
        raise ValueError(f"unknown solver {solver!r}")
    coef = H @ y
    # Random-walk intensity from the increments' residuals.
    dT = np.diff(t)
    r = np.diff(y) - np.diff(U, axis=0) @ coef
    dof = r.size - coef.size
    q = float(np.sum(r**2 / dT) / dof) if dof > 0 else float("nan")
    Sigma = q * np.minimum.outer(t - t[0], t - t[0])
    cov = H @ Sigma @ H.T
    return Fit(coef, cov, np.sqrt(np.diag(cov)), np.asarray(sv, dtype=np.float64), q, solver, max(dof, 0))
