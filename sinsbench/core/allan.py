"""The Allan deviation of a block's increments and the noise figures read from it (pure numpy): the
overlapping Allan deviation of a whole record (:func:`allan_deviation`) and of a stream kept as
running sums (:class:`AllanAccumulator`: the same numbers at a cost per sample that does not grow),
their χ² intervals from the equivalent degrees of freedom (:func:`edf`, NIST SP 1065 Table 5), the
IEEE Std 952 Annex C fit of the noise terms (:func:`noise_figures`), and the profile's noise and
wander specs (:class:`NoiseSpec`, :class:`WanderSpec`); the method is docs/method.md §7, "The
noise, measured". SI throughout: ``adev`` in m/s² or rad/s, N in m/s/√s or rad/√s, B in m/s² or
rad/s, K in m/s²/√s or rad/s/√s, Q in m/s or rad, R in m/s³ or rad/s².
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.units import DEG_PER_H, DEG_PER_SQRT_H, UG, UG_PER_SQRT_HZ

BIAS_INSTABILITY_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
"""0.664: the flat floor of the Allan deviation of flicker rate noise is this × B (IEEE Std 952)."""

ONE_SIGMA = math.erf(1.0 / math.sqrt(2.0))
"""0.6827: the confidence of a 1σ interval."""

CORRELATION_FACTOR = 2.0
"""Multiplies the fitted figures' σ for the correlation between the overlapping Allan variances at
neighbouring τ (the weighted fit treats them as independent). Measured by Monte Carlo on the
default τ grid (8 per decade): white rate noise of 60 s, 300 s and 1200 s at 200 Hz, 60 seeds × 3
axes (20 for 1200 s), gives a scatter of (N̂ − N)/σ_fit of 2.1, 2.0 and 1.7 (1.5–1.8 for K with
rate random walk); with the factor the stated σ covers the scatter (0.84–1.04 of it). The
non-negative fit leaves N̂ low by 0.1–0.4 of its stated σ (a quantisation term is only ever added)."""


POINTS_PER_DECADE = 8
"""Default τ grid density (log-spaced cluster sizes, duplicates removed)."""

MIN_SAMPLES = 8
"""Fewest samples an Allan deviation is computed from (τ up to T/4 needs at least 4 clusters)."""

# the power-law exponents of the AVAR terms fitted, τ^j
_TERMS = (-2, -1, 0, 1, 2)


@dataclass(frozen=True)
class WanderSpec:
    """The block's specified bias wander (the device profile's ``[noise]`` wander keys), SI: what
    the batch fit carries as the floor of every hypothesis (:class:`~sinsbench.estimators.batch.BatchConfig`,
    the same field names). 240 s of data cannot tell a gyro bias instability of a few tenths of
    °/h from a steady bias, so without a spec the gyro sigma is the white one.

    Attributes:
        accel_bias_instability, gyro_bias_instability: the stationary 1σ of a first-order
            Gauss–Markov bias per axis, m/s² and rad/s (0: none specified). Not the Allan floor: a
            Gauss–Markov bias of 1σ ``s`` has its Allan maximum ≈ 0.62 ``s`` near 1.9 τ.
        accel_bias_tau_s, gyro_bias_tau_s: its correlation times, s.
        accel_rrw, gyro_rrw: the bias random walks, m/s²/√s and rad/s/√s (0: none).
        wander_stated: the figures are the block's whole wander, a zero one meaning none (the
            profile's ``bias_wander = "none"``: a block stated to have no bias wander); False:
            a zero figure is not known. The batch fit then weighs a steady bias as the stated
            spec, not as a guess (``BatchConfig.wander_stated``).
    """

    accel_bias_instability: float = 0.0
    gyro_bias_instability: float = 0.0
    accel_bias_tau_s: float = 600.0
    gyro_bias_tau_s: float = 600.0
    accel_rrw: float = 0.0
    gyro_rrw: float = 0.0
    wander_stated: bool = False

    FIGURES = (
        "accel_bias_instability",
        "gyro_bias_instability",
        "accel_bias_tau_s",
        "gyro_bias_tau_s",
        "accel_rrw",
        "gyro_rrw",
    )
    """The numeric fields, SI (every one a record's ``wander_spec`` carries)."""

    @property
    def given(self) -> bool:
        """Any wander specified at all, a stated none included."""
        figures = (self.accel_bias_instability, self.gyro_bias_instability, self.accel_rrw, self.gyro_rrw)
        return self.wander_stated or any(v > 0.0 for v in figures)

    def to_dict(self) -> dict[str, float | bool]:
        """SI, the field names (what a record's ``meta.json`` and ``result.json`` carry)."""
        return {**{k: float(getattr(self, k)) for k in self.FIGURES}, "wander_stated": self.wander_stated}

    def described(self) -> dict[str, float | bool | str]:
        """:meth:`to_dict` with :meth:`text` under ``"text"``: what a result, ``offline --json`` and
        ``allan --json`` show of it."""
        return {**self.to_dict(), "text": self.text()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> WanderSpec:
        """From :meth:`to_dict` (KeyError, TypeError or ValueError for a malformed one). A dict
        without ``wander_stated`` (a record written before it was carried) is a spec not stated
        as whole, as such a record's session ran."""
        stated = d.get("wander_stated", False)
        if not isinstance(stated, bool):
            raise TypeError(f"wander_stated must be true or false, got {stated!r}")
        return cls(**{k: float(d[k]) for k in cls.FIGURES}, wander_stated=stated)

    def text(self) -> str:
        """For people, in µg and °/h: ``bias instability 5 µg (τ 600 s) · 0.01 °/h (τ 600 s); random walk
        none · none`` (``none specified`` when nothing is, ``stated: no bias wander`` for a stated none)."""
        if not self.given:
            return "none specified"
        figures = (self.accel_bias_instability, self.gyro_bias_instability, self.accel_rrw, self.gyro_rrw)
        if not any(v > 0.0 for v in figures):
            return "stated: no bias wander"

        def gm(s: float, tau: float, scale: float, unit: str) -> str:
            return f"{s / scale:.3g} {unit} (τ {tau:g} s)" if s > 0.0 else "none"

        def rw(q: float, scale: float, unit: str) -> str:
            return f"{q / scale:.3g} {unit}" if q > 0.0 else "none"

        per_sqrt_h = 1.0 / 60.0  # 1/√h in 1/√s
        return (
            f"bias instability {gm(self.accel_bias_instability, self.accel_bias_tau_s, UG, 'µg')} · "
            f"{gm(self.gyro_bias_instability, self.gyro_bias_tau_s, DEG_PER_H, '°/h')}; random walk "
            f"{rw(self.accel_rrw, UG * per_sqrt_h, 'µg/√h')} · {rw(self.gyro_rrw, DEG_PER_H * per_sqrt_h, '°/h/√h')}"
        )


@dataclass(frozen=True)
class NoiseSpec:
    """The block's noise specification (the device profile's ``[noise]``), SI.

    Attributes:
        gyro_arw_max: largest angle random walk N of a gyro, rad/√s (the profile in °/√h).
        accel_vrw_max: largest velocity random walk N of an accelerometer, m/s/√s (µg/√Hz).
        confidence: a figure is a NO-GO when it exceeds its spec at this confidence (its one-sided
            lower bound is above the spec).
        consistency_alpha: the stage-to-stage χ² test flags a bias that moved at this false-alarm
            probability.
        wander: the specified bias wander the batch fit carries (:class:`WanderSpec`; the
            default: none specified).
    """

    gyro_arw_max: float = 0.03 * DEG_PER_SQRT_H
    accel_vrw_max: float = 75.0 * UG_PER_SQRT_HZ
    confidence: float = 0.95
    consistency_alpha: float = 0.001
    wander: WanderSpec = WanderSpec()


@dataclass(frozen=True)
class AllanDeviation:
    """The overlapping Allan deviation of three axes.

    Attributes:
        tau: cluster times, s, shape (m,).
        adev: Allan deviation per τ and axis, in units of rate (m/s² or rad/s), (m, 3).
        ci_low, ci_high: the ``confidence`` interval of ``adev``, same units, (m, 3).
        dof: equivalent χ² degrees of freedom of each point, (m, 3).
        clusters: samples per cluster (τ / dt), (m,).
        dt: sample interval, s.
        n: samples the curve came from.
        confidence: of ``ci_low``..``ci_high`` (0.6827 = 1σ).
    """

    tau: NDArray[np.float64]
    adev: NDArray[np.float64]
    ci_low: NDArray[np.float64]
    ci_high: NDArray[np.float64]
    dof: NDArray[np.float64]
    clusters: NDArray[np.int64]
    dt: float
    n: int
    confidence: float = ONE_SIGMA

    @property
    def avar(self) -> NDArray[np.float64]:
        """The Allan variance, (rate unit)², (m, 3)."""
        return self.adev**2


@dataclass(frozen=True)
class NoiseFigures:
    """Per-axis noise figures read from an Allan deviation (:func:`noise_figures`).

    Every field is shape (3,), SI; each ``*_sigma`` is that figure's 1σ uncertainty.

    Attributes:
        n: white rate noise coefficient N: angle random walk, rad/√s, or velocity random walk,
            m/s/√s (the −½ slope region; σ(τ) = N/√τ).
        b: bias instability B (the fitted flat floor / 0.664), rad/s or m/s².
        b_tau: the τ where the fitted curve is lowest, s.
        b_resolved: False where the floor is not 2σ above zero (no floor within the record: B is
            then an upper bound).
        k: rate random walk K (+½ slope; σ(τ) = K·√(τ/3)), rad/s/√s or m/s²/√s.
        q: quantisation noise Q (σ(τ) = √3·Q/τ), rad or m/s.
        r: rate ramp R (σ(τ) = R·τ/√2), rad/s² or m/s³.
        fit_chi2: the reduced χ² of the Allan-variance fit (about 1 when the noise model fits).
        k_low, k_high: K's interval, ``√(A ± σ_A)`` of its Allan-variance term (0 at the low end
            where the term is within its σ of 0): ``k ± k_sigma`` is its centre and half-width
            only away from 0 (None where the figures came from elsewhere).
        gm, gm_sigma: the stationary 1σ of a first-order Gauss–Markov bias, rad/s or m/s², and its
            1σ (None: not fitted, :func:`noise_figures` ``gauss_markov``).
        gm_tau: its correlation time, s, (3, 3): per axis the best fit's and its 68 % interval
            (NaN: no Gauss–Markov term in the best fit). gm, gm_sigma and the other figures are the
            best fit's, each σ the half-width of its interval over that interval of T_c.
    """

    n: NDArray[np.float64]
    n_sigma: NDArray[np.float64]
    b: NDArray[np.float64]
    b_sigma: NDArray[np.float64]
    b_tau: NDArray[np.float64]
    b_resolved: NDArray[np.bool_]
    k: NDArray[np.float64]
    k_sigma: NDArray[np.float64]
    q: NDArray[np.float64]
    q_sigma: NDArray[np.float64]
    r: NDArray[np.float64]
    r_sigma: NDArray[np.float64]
    fit_chi2: NDArray[np.float64]
    k_low: NDArray[np.float64] | None = None
    k_high: NDArray[np.float64] | None = None
    gm: NDArray[np.float64] | None = None
    gm_sigma: NDArray[np.float64] | None = None
    gm_tau: NDArray[np.float64] | None = None

    @property
    def gm_resolved(self) -> NDArray[np.bool_] | None:
        """Where the Gauss–Markov σ is 2σ above zero (None: not fitted)."""
        if self.gm is None or self.gm_sigma is None:
            return None
        out: NDArray[np.bool_] = self.gm > 2.0 * self.gm_sigma
        return out

    def to_dict(self) -> dict[str, Any]:
        """The figures by name (SI, per axis): what ``result.json`` and ``sinsbench allan --json`` carry
        (the Gauss–Markov bias only where it was fitted: ``gm``, ``gm_sigma``, ``gm_resolved`` and
        ``gm_tau_s``, per axis the correlation time with its 68 % interval or None) and K's interval."""
        keys = ("n", "n_sigma", "b", "b_sigma", "b_resolved", "k", "k_sigma", "fit_chi2")
        out = {k: getattr(self, k) for k in keys}
        if self.gm is not None and self.gm_tau is not None:
            out.update(k_low=self.k_low, k_high=self.k_high)
            tau = [row if np.all(np.isfinite(row)) else None for row in self.gm_tau]  # None: no GM term
            out.update(gm=self.gm, gm_sigma=self.gm_sigma, gm_resolved=self.gm_resolved, gm_tau_s=tau)
        return out

    def n_bounds(self, confidence: float = 0.95) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One-sided bounds of N at ``confidence``: (lower, upper), each (3,): N is above the lower
        one (and below the upper one) with that confidence (a normal approximation of the fit)."""
        z = normal_quantile(confidence)
        return np.maximum(self.n - z * self.n_sigma, 0.0), self.n + z * self.n_sigma


def normal_quantile(p: float) -> float:
    """The standard normal quantile ``z`` with ``Φ(z) = p`` (0 < p < 1), by bisection on erf."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"a probability must be in (0, 1), got {p!r}")
    lo, hi = -40.0, 40.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if 0.5 * (1.0 + math.erf(mid / math.sqrt(2.0))) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def chi2_quantile(p: float, nu: NDArray[np.float64]) -> NDArray[np.float64]:
    """The χ² quantile of probability ``p`` at ``nu`` degrees of freedom (Wilson–Hilferty)."""
    z = normal_quantile(p)
    nu = np.asarray(nu, dtype=float)
    c = 2.0 / (9.0 * nu)
    return nu * np.maximum(1.0 - c + z * np.sqrt(c), 1e-6) ** 3


def cluster_grid(top: int, points_per_decade: int = POINTS_PER_DECADE) -> NDArray[np.int64]:
    """The cluster sizes of the τ grid up to ``top`` samples: ``round(10^(i/points_per_decade))``,
    i = 0, 1, …, duplicates removed. Anchored at one sample, so a curve of any length (and the
    live :class:`AllanAccumulator`) has its points at the same τ."""
    if top < 1:
        return np.zeros(0, dtype=np.int64)
    k = math.floor(math.log10(top) * points_per_decade + 1e-9) + 1
    m = np.unique(np.round(10.0 ** (np.arange(k) / points_per_decade)).astype(np.int64))
    return m[m <= top]


def default_clusters(n: int, points_per_decade: int = POINTS_PER_DECADE) -> NDArray[np.int64]:
    """The default τ grid of ``n`` samples: :func:`cluster_grid` from one sample to a quarter of
    the record (τ from dt to T/4)."""
    if n < MIN_SAMPLES:
        raise ValueError(f"an Allan deviation needs at least {MIN_SAMPLES} samples, got {n}")
    return cluster_grid(n // 4, points_per_decade)


def edf(n_phase: int, m: NDArray[np.float64], alpha: NDArray[np.int64]) -> NDArray[np.float64]:
    """Equivalent degrees of freedom of the overlapping Allan variance (NIST SP 1065 Table 5).

    Args:
        n_phase: number of phase (running-sum) points, samples + 1.
        m: cluster sizes, any shape.
        alpha: power-law exponent of the rate PSD at each point (2 white PM, 0 white FM = white
            rate noise, −1 flicker FM, −2 random-walk FM), broadcast with ``m``.
    """
    big_n = float(n_phase)
    m = np.asarray(m, dtype=float)
    alpha = np.asarray(alpha)
    white_pm = (big_n + 1) * (big_n - 2 * m) / (2 * (big_n - m))
    white_fm = (3 * (big_n - 1) / (2 * m) - 2 * (big_n - 2) / big_n) * (4 * m**2 / (4 * m**2 + 5))
    flicker_fm = np.where(m == 1, 2 * (big_n - 2) ** 2 / (2.3 * big_n - 4.9), 5 * big_n**2 / (4 * m * (big_n + 3 * m)))
    rw_fm = (big_n - 2) / (m * (big_n - 3) ** 2) * ((big_n - 1) ** 2 - 3 * m * (big_n - 1) + 4 * m**2)
    out = np.select([alpha >= 1, alpha == 0, alpha == -1], [white_pm, white_fm, flicker_fm], rw_fm)
    return np.maximum(out, 1.0)


def _noise_type(tau: NDArray[np.float64], adev: NDArray[np.float64]) -> NDArray[np.int64]:
    """The dominant power-law noise (rate PSD exponent α) at each τ from the local log-log slope
    μ of the Allan deviation, per axis: white rate (α = 0) where μ < −¼, flicker (−1) up to +¼,
    random-walk rate (−2) above. The slope is taken over a window of five points (a single
    point's scatter must not pick a noise type); white phase / quantisation (μ ≈ −1) is read as
    white rate, whose dof are the smaller (the conservative side)."""
    if tau.size < 2:
        return np.zeros(adev.shape, dtype=np.int64)
    lt = np.log(tau)
    la = np.log(np.maximum(adev, np.finfo(float).tiny))
    half = 2
    idx = np.arange(tau.size)
    lo = np.clip(idx - half, 0, tau.size - 1)
    hi = np.clip(idx + half, 0, tau.size - 1)
    hi = np.where(hi == lo, np.minimum(lo + 1, tau.size - 1), hi)
    lo = np.where(hi == lo, np.maximum(hi - 1, 0), lo)
    slope = (la[hi] - la[lo]) / (lt[hi] - lt[lo])[:, None]
    return np.select([slope < -0.25, slope <= 0.25], [0, -1], -2).astype(np.int64)


# Not allantools (whose oadev this matches to 3e-8): the record's curve must be the live running
# sums' own numbers (τ grid, dof, intervals) for the noise gate and ``sinsbench allan`` to agree, and
# it is ten lines of numpy in a core that imports nothing but numpy and scipy.
def allan_deviation(
    increments: NDArray[np.float64],
    dt: float,
    taus: NDArray[np.float64] | None = None,
    confidence: float = ONE_SIGMA,
) -> AllanDeviation:
    """The overlapping Allan deviation of per-sample increments, per axis: ``σ²(τ) = Σ (θ_{k+2m} −
    2θ_{k+m} + θ_k)² / (2τ²(N − 2m))`` over the running sums θ (IEEE Std 952-1997 C.6, NIST SP 1065
    eq. 13), one vectorised pass per τ, with χ² intervals from :func:`edf`.

    Args:
        increments: (n, 3) per-sample increments, m/s (velocity) or rad (angle).
        dt: sample interval, s.
        taus: cluster times, s (rounded to whole samples, from dt to T/2, duplicates dropped);
            None: :func:`default_clusters`, log-spaced from one sample to T/4.
        confidence: of the interval (0.6827: 1σ).

    Returns:
        :class:`AllanDeviation` with ``adev`` in units of rate (m/s² or rad/s).

    Raises:
        ValueError: not (n, 3) finite values, fewer than :data:`MIN_SAMPLES` samples, a dt or a τ
            out of range.
    """
    x = np.asarray(increments, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"increments must be an (n, 3) array, got shape {x.shape}")
    n = x.shape[0]
    if n < MIN_SAMPLES:
        raise ValueError(f"an Allan deviation needs at least {MIN_SAMPLES} samples, got {n}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if not np.all(np.isfinite(x)):
        raise ValueError("increments must be finite")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if taus is None:
        m = default_clusters(n)
    else:
        t = np.asarray(taus, dtype=float).ravel()
        if t.size == 0 or not np.all(np.isfinite(t)):
            raise ValueError("taus must be finite cluster times, s")
        m = np.unique(np.round(t / dt).astype(np.int64))
        if m[0] < 1 or 2 * m[-1] > n:
            raise ValueError(f"taus must be from dt = {dt:g} s to T/2 = {n * dt / 2:g} s")
    # running sums of the increments less their mean (the mean rate cancels in the 2nd difference)
    theta = np.zeros((n + 1, 3))
    np.cumsum(x - x.mean(axis=0), axis=0, out=theta[1:])
    avar = np.empty((m.size, 3))
    for j, mj in enumerate(m):  # one vectorised pass over the samples per τ
        d = theta[2 * mj :] - 2.0 * theta[mj : n + 1 - mj] + theta[: n + 1 - 2 * mj]
        avar[j] = np.einsum("ij,ij->j", d, d) / (2.0 * (mj * dt) ** 2 * d.shape[0])
    tau = m.astype(np.float64) * dt
    adev: NDArray[np.float64] = np.sqrt(avar)
    return _with_intervals(tau, adev, m, dt, n, confidence)


def _with_intervals(
    tau: NDArray[np.float64],
    adev: NDArray[np.float64],
    m: NDArray[np.int64],
    dt: float,
    n: int,
    confidence: float,
) -> AllanDeviation:
    """The :class:`AllanDeviation` of measured points, with their dof and intervals."""
    alpha = _noise_type(tau, adev)
    nu = edf(n + 1, m[:, None].astype(float), alpha)
    p = 1.0 - confidence
    lo = adev * np.sqrt(nu / chi2_quantile(1.0 - p / 2.0, nu))
    hi = adev * np.sqrt(nu / chi2_quantile(p / 2.0, nu))
    return AllanDeviation(tau, adev, lo, hi, nu, m.astype(np.int64), float(dt), int(n), float(confidence))


def _subsets(p: int) -> list[NDArray[np.int64]]:
    """Every non-empty subset of ``range(p)``, grouped by size: a (count, size) index array each."""
    return [np.array(list(combinations(range(p), k)), dtype=np.int64) for k in range(1, p + 1)]


_SUBSETS = _subsets(len(_TERMS))
_SUBSETS_GM = _subsets(len(_TERMS) + 1)


def _fit_axis(
    tau: NDArray[np.float64],
    avar: NDArray[np.float64],
    nu: NDArray[np.float64],
    gm_shape: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float]:
    """Non-negative weighted least squares of ``avar ≈ Σ_j A_j τ^j`` (j in _TERMS) for one axis,
    and ``+ A_gm·gm_shape`` when a Gauss–Markov shape (:func:`gauss_markov_shape`) is given.

    Every subset of the terms is solved at once by its normal equations (columns scaled to unit
    weighted norm), and the one with the smallest χ² among those with all coefficients ≥ 0 is
    kept; the weights come from the model of the previous pass (iterated until the coefficients
    change by under 1e-4, at most 10 passes).
    Returns (A (5,) or (6,), covariance, reduced χ², χ²). A term not in the chosen subset is 0,
    with the variance it would have had fitted alongside the chosen ones (an upper bound on it)."""
    columns = [tau**j for j in _TERMS] if gm_shape is None else [*(tau**j for j in _TERMS), gm_shape]
    x_all = np.column_stack(columns)
    p = len(columns)
    subsets = _SUBSETS if gm_shape is None else _SUBSETS_GM
    floor = float(np.max(avar)) * 1e-12
    model = np.maximum(avar, floor)
    chosen = np.zeros(0, dtype=np.int64)
    coefs = np.zeros(p)
    gram = np.eye(p)
    norms = np.ones(p)
    chi2 = 0.0
    for _ in range(10):
        sw = np.sqrt(nu / 2.0) / model  # 1 / σ(avar_i)
        xw = x_all * sw[:, None]
        yw = avar * sw
        norms = np.linalg.norm(xw, axis=0)
        norms[norms == 0.0] = 1.0
        z = xw / norms
        gram, rhs, yy = z.T @ z, z.T @ yw, float(yw @ yw)
        best_chi2, best_idx, best_c = math.inf, chosen, np.zeros(0)
        for idx in subsets:
            if idx.shape[1] > tau.size:
                continue
            g = gram[idx[:, :, None], idx[:, None, :]]
            b = rhs[idx]
            try:
                c = np.linalg.solve(g, b[:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:  # a degenerate subset (terms collinear on this τ grid)
                c = np.einsum("sij,sj->si", np.linalg.pinv(g), b)
            q = yy - 2.0 * np.sum(c * b, axis=1) + np.einsum("si,sij,sj->s", c, g, c)
            q = np.where(np.all(c >= 0.0, axis=1), q, np.inf)
            i = int(np.argmin(q))
            if q[i] < best_chi2 and (math.isinf(best_chi2) or q[i] < best_chi2 - 1e-12 * abs(best_chi2)):
                best_chi2, best_idx, best_c = float(q[i]), idx[i], c[i]
        new = np.zeros(p)
        new[best_idx] = best_c / norms[best_idx]
        converged = np.array_equal(best_idx, chosen) and np.allclose(new, coefs, rtol=1e-4, atol=0.0)
        chosen, coefs, chi2 = best_idx, new, max(best_chi2, 0.0)
        model = np.maximum(x_all @ coefs, floor)
        if converged:
            break
    dof = max(tau.size - chosen.size, 1)
    red = chi2 / dof
    cov_z = np.zeros((p, p))
    cov_z[np.ix_(chosen, chosen)] = np.linalg.pinv(gram[np.ix_(chosen, chosen)])
    for i in range(p):  # an absent term: its variance had it been fitted alongside the chosen ones
        if i not in chosen and chosen.size < tau.size:
            cols = [*chosen.tolist(), i]
            cov_z[i, i] = np.linalg.pinv(gram[np.ix_(cols, cols)])[-1, -1]
    cov = cov_z / np.outer(norms, norms) * max(red, 1.0)
    return coefs, cov, red, chi2


def gauss_markov_shape(tau: NDArray[np.float64], t_c: float) -> NDArray[np.float64]:
    """The Allan variance of a first-order Gauss–Markov rate of unit stationary variance and
    correlation time ``t_c`` (s), at ``tau`` (s): ``(2T/τ)·[1 − (T/2τ)(3 − 4e^(−τ/T) + e^(−2τ/T))]``
    (IEEE Std 952; El-Sheimy, Hou & Niu 2008); ``2τ/3T`` (a rate random walk of K² = 2/T) for
    τ ≪ T and ``2T/τ`` (white rate noise of N² = 2T) for τ ≫ T. Its series below τ/T = 0.01,
    where the closed form cancels."""
    x = np.asarray(tau, dtype=float) / t_c
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        closed = (2.0 / x) * (1.0 - (3.0 - 4.0 * np.exp(-x) + np.exp(-2.0 * x)) / (2.0 * x))
    series = 2.0 * x / 3.0 - x**2 / 2.0 + 7.0 * x**3 / 30.0
    out: NDArray[np.float64] = np.where(x < 0.01, series, closed)
    return out


GM_TAU_PER_DECADE = 4
"""Correlation times tried per decade by the Gauss–Markov fit (:func:`gauss_markov_grid`)."""


def gauss_markov_grid(tau: NDArray[np.float64]) -> NDArray[np.float64]:
    """The correlation times the Gauss–Markov fit tries on a curve of cluster times ``tau`` (s):
    log-spaced, :data:`GM_TAU_PER_DECADE` a decade, from 4 × the shortest τ (shorter, the bias
    is white noise to the curve) to 10 × the longest (longer, it is a rate random walk)."""
    lo, hi = math.log10(4.0 * float(tau[0])), math.log10(10.0 * float(tau[-1]))
    k = max(math.ceil((hi - lo) * GM_TAU_PER_DECADE), 1)
    return np.asarray(10.0 ** np.linspace(lo, hi, k + 1), dtype=np.float64)


# the figures fitted as squares: name → (the A index, the factor from A to the figure squared)
_SQUARES = (("q", 0, 1.0 / 3.0), ("n", 1, 1.0), ("k", 3, 3.0), ("r", 4, 2.0))


def _axis_figures(coef: NDArray[np.float64], cov: NDArray[np.float64]) -> dict[str, tuple[float, float, float]]:
    """One fit's figures by name, each (value, low, high): ``√a`` and the interval ``√(a ± σ_a)``
    (σ_a widened by :data:`CORRELATION_FACTOR`; low 0 where σ_a ≥ a). ``b`` is √A₀ (the flat
    floor, not yet / 0.664), ``gm`` the Gauss–Markov σ where that term was fitted, ``a0`` the flat
    term A₀ itself with its interval ``A₀ ± σ``."""
    var = np.maximum(np.diag(cov), 0.0) * CORRELATION_FACTOR**2
    terms = [*_SQUARES, ("b", 2, 1.0)] + ([("gm", 5, 1.0)] if coef.size > 5 else [])
    out: dict[str, tuple[float, float, float]] = {}
    for key, j, mult in terms:
        a, sa = coef[j] * mult, math.sqrt(var[j]) * mult  # the figure squared and its σ
        out[key] = (math.sqrt(a), math.sqrt(max(a - sa, 0.0)), math.sqrt(a + sa))
    out.setdefault("gm", (0.0, 0.0, 0.0))
    a0, sa0 = float(coef[2]), math.sqrt(var[2])
    out["a0"] = (a0, a0 - sa0, a0 + sa0)
    return out


def _fit_gauss_markov(
    tau: NDArray[np.float64], avar: NDArray[np.float64], nu: NDArray[np.float64]
) -> tuple[dict[str, tuple[float, float, float]], NDArray[np.float64], float, tuple[float, float, float], float]:
    """The curve fitted with a Gauss–Markov term beside the power-law terms, at each correlation
    time of :func:`gauss_markov_grid`, the correlation time profiled out: the best T_c's figures,
    each interval the union of the intervals at every T_c whose χ² is within ``c²`` of the best
    (c: :data:`CORRELATION_FACTOR`, times the best fit's reduced χ² above 1: the 68 % region of
    one parameter, on the information the overlapping points really carry). Returns those
    figures (:func:`_axis_figures`'s names), the best fit's A (6,), its reduced χ², the
    correlation time (best, low, high; s) and the best T_c."""
    grid = gauss_markov_grid(tau)
    fits = [_fit_axis(tau, avar, nu, gauss_markov_shape(tau, t_c)) for t_c in grid]
    chi2 = np.array([f[3] for f in fits])
    best = int(np.argmin(chi2))
    scale = CORRELATION_FACTOR**2 * max(fits[best][2], 1.0)
    kept = np.flatnonzero(chi2 - chi2[best] <= scale)
    per = [_axis_figures(fits[i][0], fits[i][1]) for i in kept]
    top = _axis_figures(fits[best][0], fits[best][1])
    figs = {k: (v[0], min(h[k][1] for h in per), max(h[k][2] for h in per)) for k, v in top.items()}
    with_gm = [int(i) for i, h in zip(kept, per, strict=True) if h["gm"][2] > 0.0]
    t_c = (
        (float(grid[best]), float(grid[min(with_gm)]), float(grid[max(with_gm)]))
        if with_gm and fits[best][0][5] > 0.0
        else (math.nan, math.nan, math.nan)
    )
    return figs, fits[best][0], fits[best][2], t_c, float(grid[best])


def noise_figures(ad: AllanDeviation, gauss_markov: bool = False) -> NoiseFigures:
    """The noise figures of each axis of an Allan deviation: ``σ²(τ) = 3Q²/τ² + N²/τ + (0.664 B)² +
    K²τ/3 + R²τ²/2`` fitted by weighted, non-negative linear least squares (weights ``2σ⁴/ν`` from
    the model itself, iterated), so ``N = √A₋₁``, ``K = √(3A₁)``, ``Q = √(A₋₂/3)``, ``R = √(2A₂)``,
    ``B = √A₀ / 0.664``; their σ from the fit's covariance, widened by the reduced χ² above 1 and by
    :data:`CORRELATION_FACTOR` (docs/method.md §7).

    With ``gauss_markov``, a first-order Gauss–Markov bias (stationary σ, correlation time T_c:
    :func:`gauss_markov_shape`) is fitted beside them, over a grid of T_c, the hypotheses averaged
    by their likelihood (:func:`_fit_gauss_markov`): a bias instability that would otherwise be
    read as a rate random walk (its Allan variance rises as ``2σ²τ/3T_c`` below T_c) is fitted as
    what it is, and K's σ carries how well the curve tells the two apart.

    Args:
        ad: from :func:`allan_deviation`.
        gauss_markov: fit the Gauss–Markov bias too (the ``allan`` command; the live noise gate
            does not).

    Returns:
        :class:`NoiseFigures`, SI (N in rad/√s or m/s/√s, B in rad/s or m/s², ...).
    """
    fig: dict[str, list[float]] = {
        k: [] for k in ("n", "n_s", "k", "k_s", "q", "q_s", "r", "r_s", "b", "b_s", "gm", "gm_s", "b_tau", "chi2")
    }
    k_range: list[tuple[float, float]] = []
    t_cs: list[tuple[float, float, float]] = []
    resolved: list[bool] = []
    model_x = np.column_stack([ad.tau**j for j in _TERMS])
    for axis in range(3):
        avar = ad.adev[:, axis] ** 2
        nu = ad.dof[:, axis]
        t_c = (math.nan, math.nan, math.nan)
        if not np.any(avar > 0.0):
            coef, red = np.zeros(5), 0.0
            figs = _axis_figures(coef, np.zeros((5, 5)))
            model = model_x @ coef
        elif gauss_markov:
            figs, coef, red, t_c, t_best = _fit_gauss_markov(ad.tau, avar, nu)
            model = model_x @ coef[:5] + coef[5] * gauss_markov_shape(ad.tau, t_best)
        else:
            coef, cov, red, _ = _fit_axis(ad.tau, avar, nu)
            figs = _axis_figures(coef, cov)
            model = model_x @ coef
        for key in ("q", "n", "k", "r", "gm"):
            value, lo, hi = figs[key]
            fig[key].append(value)
            fig[f"{key}_s"].append(0.5 * (hi - lo))  # the half-width of the interval
        k_range.append(figs["k"][1:])
        value, lo, hi = figs["b"]
        fig["b"].append(value / BIAS_INSTABILITY_FACTOR)
        fig["b_s"].append(0.5 * (hi - lo) / BIAS_INSTABILITY_FACTOR)
        fig["b_tau"].append(float(ad.tau[int(np.argmin(model))]))
        fig["chi2"].append(float(red))
        _, a0_lo, a0_hi = figs["a0"]
        resolved.append(bool(a0_lo > 0.5 * (a0_hi - a0_lo)))  # a floor 2σ above zero (A₀ − σ > σ)
        t_cs.append(t_c)
    arr = {k: np.array(v, dtype=float) for k, v in fig.items()}
    kr = np.array(k_range, dtype=float)
    return NoiseFigures(
        n=arr["n"],
        n_sigma=arr["n_s"],
        b=arr["b"],
        b_sigma=arr["b_s"],
        b_tau=arr["b_tau"],
        b_resolved=np.array(resolved, dtype=bool),
        k=arr["k"],
        k_sigma=arr["k_s"],
        q=arr["q"],
        q_sigma=arr["q_s"],
        r=arr["r"],
        r_sigma=arr["r_s"],
        fit_chi2=arr["chi2"],
        k_low=kr[:, 0],
        k_high=kr[:, 1],
        gm=arr["gm"] if gauss_markov else None,
        gm_sigma=arr["gm_s"] if gauss_markov else None,
        gm_tau=np.array(t_cs, dtype=float) if gauss_markov else None,
    )


class AllanAccumulator:
    """The overlapping Allan variance of a stream, kept as running sums: the same numbers as
    :func:`allan_deviation` on all the data fed so far, at a cost per sample that does not grow
    with the length (the live noise figures of a countdown of any length).

    Per cluster size m of :func:`cluster_grid` up to ``max_tau_s`` it keeps the sum of the squared
    second differences of the running sum and their count; the last 2m running-sum values are
    kept to continue them across pieces. Pieces are handled a second of samples at a time.

    Args:
        dt: sample interval, s.
        max_tau_s: longest τ kept, s (memory: 2 × max_tau_s / dt running-sum values of 3 axes).
    """

    def __init__(self, dt: float, max_tau_s: float = 120.0) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self.dt = float(dt)
        self.clusters = cluster_grid(max(int(max_tau_s / dt), 1))
        self._chunk = max(round(1.0 / dt), 1)
        self._keep = int(2 * self.clusters[-1]) + 1  # running-sum points the second differences need
        self.reset()

    def reset(self) -> None:
        """Forget everything fed (a new contiguous run starts, after a bump say)."""
        self.n = 0
        self._seg_n = 0  # samples of the current contiguous segment (:meth:`gap`)
        self._ref: NDArray[np.float64] | None = None  # the rate taken out to keep the sums small
        self._new_segment()
        self._sums = np.zeros((self.clusters.size, 3))
        self._counts = np.zeros(self.clusters.size, dtype=np.int64)
        self._pending: list[NDArray[np.float64]] = []
        self._pending_n = 0

    def gap(self) -> None:
        """The next increments are not contiguous with those fed so far (a plan's next pose, after
        a slew): the sums so far are kept, no second difference spans the gap, and the rate taken
        out starts afresh (a turned block reads gravity on other axes). The Allan variance is then
        that of the segments pooled (each τ over the segments long enough for it)."""
        self._flush()
        self._seg_n = 0
        self._ref = None
        self._new_segment()

    @property
    def _tail(self) -> NDArray[np.float64]:
        """The running sum's kept last values (at most 2 × the largest cluster + 1 rows)."""
        return self._buf[max(self._len - self._keep, 0) : self._len]

    def _new_segment(self) -> None:
        # the running sum's last values, kept in a buffer that new points are written into (its
        # last 2m + 1 rows are what the second differences need): no copy of the 2 × max_tau_s of
        # them per second of data, a move of them once in 16 chunks
        self._buf = np.zeros((self._keep + 16 * self._chunk, 3))
        self._len = 1  # θ_0 = 0 to start

    def feed(self, increments: NDArray[np.float64]) -> None:
        """Add (k, 3) per-sample increments (m/s or rad), contiguous with those fed before."""
        x = np.asarray(increments, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"increments must be an (n, 3) array, got shape {x.shape}")
        if not x.shape[0]:
            return
        self._pending.append(x)
        self._pending_n += x.shape[0]
        if self._pending_n >= self._chunk:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        x = np.concatenate(self._pending)
        self._pending, self._pending_n = [], 0
        if self._ref is None:
            self._ref = x.mean(axis=0)
        k, end = x.shape[0], self._len
        start = max(end - self._keep, 0)  # the kept tail: buf[start:end]
        if end + k > self._buf.shape[0]:  # move the tail to the front (a bigger buffer for a big piece)
            tail = self._buf[start:end].copy()
            if tail.shape[0] + k > self._buf.shape[0]:
                self._buf = np.zeros((tail.shape[0] + k + 16 * self._chunk, 3))
            self._buf[: tail.shape[0]] = tail
            start, end = 0, tail.shape[0]
        self._buf[end : end + k] = self._buf[end - 1] + np.cumsum(x - self._ref, axis=0)
        self._len = end + k
        full = self._buf[start : end + k]
        old = end - start  # full[old:] are the new points; full[j] is θ at n_before - old + 1 + j
        n_pts = self._seg_n + 1 + x.shape[0]  # running-sum points of this segment so far
        first = n_pts - full.shape[0]  # the absolute index of full[0]
        for i, m in enumerate(self.clusters):
            lo = max(old, 2 * m - first)  # second differences ending at a new point, full[j - 2m] existing
            if lo >= full.shape[0]:
                continue
            d = full[lo:] - 2.0 * full[lo - m : full.shape[0] - m] + full[lo - 2 * m : full.shape[0] - 2 * m]
            self._sums[i] += np.einsum("ij,ij->j", d, d)
            self._counts[i] += d.shape[0]
        self.n += x.shape[0]
        self._seg_n += x.shape[0]

    def deviation(self, confidence: float = ONE_SIGMA) -> AllanDeviation | None:
        """The Allan deviation of everything fed, at the τ up to T/4 (None: too few samples)."""
        self._flush()
        if self.n < MIN_SAMPLES:
            return None
        use = (self._counts > 0) & (4 * self.clusters <= self.n)
        if not np.any(use):
            return None
        m = self.clusters[use]
        avar = self._sums[use] / (2.0 * (m[:, None] * self.dt) ** 2 * self._counts[use][:, None])
        tau = m.astype(np.float64) * self.dt
        adev: NDArray[np.float64] = np.sqrt(avar)
        return _with_intervals(tau, adev, m, self.dt, self.n, confidence)
