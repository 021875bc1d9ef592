"""A block's drift over its life: a linear trend of one correction against time, its prediction
and how far a new estimate is from it (pure: numpy arrays in, numbers out; no I/O).

Model: session ``i`` at time ``t_i`` (s) estimated ``y_i`` with its own 1σ ``σ_i`` (SI), and

    y_i = a + b (t_i - t0) + e_i,    e_i ~ N(0, σ_i² + τ²),

where ``τ`` is the between-session scatter the sessions' own σ do not explain (turn-on bias,
storage shocks, temperature). ``a``, ``b`` are fitted by weighted least squares with weights
``1 / (σ_i² + τ²)``, and ``τ²`` by Paule–Mandel: the smallest ``τ² ≥ 0`` for which the weighted
residuals' χ² equals its degrees of freedom ``n - p``. With fewer than three sessions, or
sessions spanning less than :data:`MIN_TREND_SPAN_S` (one day: sessions minutes apart are the
block's scatter, not its drift), the trend is a constant (``p = 1``: a line through two points, or
through a morning's sessions, would claim a slope it cannot know), with one it is that session's
value with τ unknown (0).

The predicted true value at ``t`` has the variance ``x(t)ᵀ C x(t) + τ²`` (``C`` the fit's
covariance; the 95 % interval uses Student's t with ``n - p`` degrees of freedom when τ was
estimated); a new session's estimate ``y`` with 1σ ``σ`` is ``z = (y - ŷ) / √(xᵀCx + τ² + σ²)``
standard deviations from the block's trend.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sinsbench.core.special import t975

MIN_TREND_SPAN_S = 86400.0
"""The shortest span of sessions a drift rate is fitted over, s: within a day the sessions show
the block's session-to-session scatter, not how it drifts."""
Z95 = 1.959963984540054
"""Two-sided 95 % normal quantile (the interval's factor when τ is not estimated)."""


@dataclass(frozen=True)
class Trend:
    """A fitted trend of one correction.

    Attributes:
        t0_s: reference time (the sessions' mean time), UNIX s.
        intercept: the trend's value at ``t0_s``, SI.
        slope: its rate of change, SI per second (0 for a constant trend).
        cov: the 2 × 2 covariance of (intercept, slope); the slope's row and column are 0 when
            the trend is a constant.
        tau: the between-session scatter, 1σ, SI.
        n: sessions fitted; dof: their degrees of freedom left (n - parameters).
    """

    t0_s: float
    intercept: float
    slope: float
    cov: NDArray[np.float64]
    tau: float
    n: int
    dof: int

    @property
    def linear(self) -> bool:
        """Whether a drift rate was fitted (three or more sessions over at least :data:`MIN_TREND_SPAN_S`)."""
        return self.dof >= 1 and self.n >= 3 and float(self.cov[1, 1]) > 0.0

    def predict(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(value, 1σ) of the block's true correction at ``t_s`` (UNIX s): the line's own
        uncertainty and the between-session scatter τ."""
        t = np.asarray(t_s, dtype=float) - self.t0_s
        value = self.intercept + self.slope * t
        var = self.cov[0, 0] + 2.0 * self.cov[0, 1] * t + self.cov[1, 1] * t**2 + self.tau**2
        return value, np.sqrt(np.maximum(var, 0.0))

    def z(self, t_s: float, y: float, sigma: float) -> float:
        """How many standard deviations a new estimate ``y`` (1σ ``sigma``) at ``t_s`` is from
        the trend (signed)."""
        value, s = self.predict(t_s)
        total = math.sqrt(float(s) ** 2 + sigma**2)
        return float((y - float(value)) / total) if total > 0 else math.inf * np.sign(y - float(value))

    @property
    def q95(self) -> float:
        """The factor of the 95 % prediction interval ŷ ± q95 · σ: Student's t with the fit's
        degrees of freedom when τ was estimated from them, else the normal quantile."""
        return t975(self.dof) if self.tau > 0.0 and self.dof >= 1 else Z95

    @property
    def slope_sigma(self) -> float:
        return float(math.sqrt(max(self.cov[1, 1], 0.0)))

    def crossing(self, limit: float, after_s: float) -> float | None:
        """The first time after ``after_s`` (UNIX s) at which the trend line reaches ±``limit``,
        or None (a constant trend, a slope not distinguishable from 0 at 2σ, or never)."""
        if not self.linear or self.slope == 0.0 or abs(self.slope) < 2.0 * self.slope_sigma:
            return None
        target = math.copysign(limit, self.slope)
        t = self.t0_s + (target - self.intercept) / self.slope
        if t <= after_s:
            now_value = self.intercept + self.slope * (after_s - self.t0_s)
            return after_s if abs(now_value) >= limit else None
        return float(t)


def _wls(A: NDArray[np.float64], y: NDArray[np.float64], w: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Weighted least squares: (coefficients, covariance (AᵀWA)⁻¹)."""
    N = A.T @ (A * w[:, None])
    cov = np.linalg.inv(N)
    return cov @ (A.T @ (w * y)), cov


def fit_trend(t_s: ArrayLike, y: ArrayLike, sigma: ArrayLike) -> Trend | None:
    """The trend of the module doc through sessions at ``t_s`` (UNIX s) with estimates ``y`` and
    1σ ``sigma`` (SI); None without a session. Non-finite points are left out."""
    t = np.asarray(t_s, dtype=float).ravel()
    yv = np.asarray(y, dtype=float).ravel()
    s = np.asarray(sigma, dtype=float).ravel()
    if not (t.shape == yv.shape == s.shape):
        raise ValueError(f"t_s, y and sigma must have one length, got {t.shape}, {yv.shape}, {s.shape}")
    ok = np.isfinite(t) & np.isfinite(yv) & np.isfinite(s) & (s > 0)
    t, yv, s = t[ok], yv[ok], s[ok]
    n = int(t.size)
    if n == 0:
        return None
    t0 = float(t.mean())
    dt = t - t0
    linear = n >= 3 and float(np.ptp(dt)) >= MIN_TREND_SPAN_S
    A = np.column_stack([np.ones(n), dt]) if linear else np.ones((n, 1))
    p = A.shape[1]
    dof = n - p

    def chi2(tau2: float) -> tuple[float, NDArray, NDArray]:
        w = 1.0 / (s**2 + tau2)
        x, cov = _wls(A, yv, w)
        r = yv - A @ x
        return float(np.sum(w * r**2)), x, cov

    tau2 = 0.0
    q, x, cov = chi2(0.0)
    if dof >= 1 and q > dof:  # Paule–Mandel: χ²(τ²) decreases in τ²; bisect on it
        lo, hi = 0.0, max(float(np.var(yv)) * 4.0, float(np.max(s)) ** 2)
        while chi2(hi)[0] > dof:
            hi *= 4.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if chi2(mid)[0] > dof:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-6 * hi:  # τ to a part in a million: far below what n sessions tell
                break
        tau2 = hi
        q, x, cov = chi2(tau2)
    C = np.zeros((2, 2))
    C[:p, :p] = cov
    slope = float(x[1]) if linear else 0.0
    return Trend(t0, float(x[0]), slope, C, math.sqrt(tau2), n, dof)
