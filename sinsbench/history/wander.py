"""What a block's history knows that one session cannot see (pure: stored sessions in, numbers
out; no I/O): the session-to-session scatter of each sensor group's corrections about their trend
tested against the sessions' own σ, the turn-on repeatability and the specified wander (a χ² test;
its Birge ratio, the wander it measures, and the wander's posterior under a fleet prior of blocks
at their spec or beyond it, :func:`group_scatter`, :func:`wander_posterior`), and the prior a new
session takes from it (:func:`block_prior`: the specified wander widened to what the history
expects, and each gyro and observed accelerometer correction's expected value and 1σ). Sessions
less than a month apart are the block's scatter, never its trend (:data:`TREND_SPAN_S`). The
equations are in docs/method.md, "The block's history as a prior".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GyroPrior
from sinsbench.core.allan import WanderSpec
from sinsbench.core.review_limits import HistoryLimits
from sinsbench.core.units import DEG_PER_H, UG
from sinsbench.estimators.batch.config import AccelPrior, BatchConfig
from sinsbench.history.entry import KINDS, SessionEntry

DAY_S = 86400.0
"""A day, s."""
TREND_SPAN_S = 30.0 * DAY_S
"""A line is fitted only through 4 sessions or more spanning this (a month, s): over less, the
sessions are the block's scatter (turn-on, wander), not its drift; a line through three points a
day apart would leave one degree of freedom per axis to test the scatter with."""
WIDENED_TAU_S = 120.0
"""The correlation time of the fleet prior's wander beyond the spec, s (the spec's if shorter; the
fit takes the mixture's, :func:`mixture_tau`):
the history sees the wander's size at each power-up, not how fast it moves, and a shorter τ makes
the end value of a 240–300 s countdown less certain, down to about 100 s (below, it averages out
as white noise). On a block wandering 0.03–0.05 °/h with τ 300 s, the fit's gyro σ/RMS is 1.01
with 120 s, 0.94 with 200 s, 0.87 with the true 300 s and 0.78 with the spec's 600 s."""


WANDER_CEILING = 30.0
"""The most a block may wander, as a multiple of its spec: the fleet prior's wandering blocks are
spread log-uniformly in ``s`` from the spec up to this (a block wandering more is damaged: its
sessions' scatter shows it to any prior, and :func:`wander_posterior` raises the ceiling to it)."""


@dataclass(frozen=True)
class AxisSeries:
    """One correction over the sessions that observed it: times (UNIX s), estimates and their 1σ (SI)."""

    t_s: NDArray[np.float64]
    y: NDArray[np.float64]
    sigma: NDArray[np.float64]

    @property
    def linear(self) -> bool:
        """A line only through four sessions or more spanning :data:`TREND_SPAN_S`."""
        return self.y.size >= 4 and float(np.ptp(self.t_s)) >= TREND_SPAN_S

    def design(self, t_s: float | None = None) -> NDArray[np.float64]:
        t0 = float(self.t_s.mean())
        t = self.t_s if t_s is None else np.array([t_s])
        return np.column_stack([np.ones(t.size), t - t0]) if self.linear else np.ones((t.size, 1))

    def fit(self, extra_var: float) -> tuple[NDArray[np.float64], NDArray[np.float64], float, int]:
        """Weighted least squares with weights ``1 / (σ_i² + extra_var)``: (coefficients,
        covariance, χ², degrees of freedom)."""
        A = self.design()
        w = 1.0 / (self.sigma**2 + extra_var)
        cov = np.asarray(np.linalg.inv(A.T @ (A * w[:, None])), dtype=np.float64)
        x: NDArray[np.float64] = cov @ (A.T @ (w * self.y))
        r = self.y - A @ x
        return x, cov, float(np.sum(w * r**2)), int(self.y.size - A.shape[1])


def series(sessions: Sequence[SessionEntry], kind: str, axis: int) -> AxisSeries:
    """The finite, observed estimates of one correction over ``sessions``."""
    rows = [
        (e.started_s, c.value, c.sigma)
        for e in sessions
        if (c := e.correction(kind, axis)) is not None
        and c.observable
        and math.isfinite(c.value)
        and math.isfinite(c.sigma)
        and c.sigma > 0
    ]
    a = np.array(rows, dtype=float).reshape(-1, 3)
    return AxisSeries(a[:, 0], a[:, 1], a[:, 2])


@dataclass(frozen=True)
class Scatter:
    """One sensor group's scatter between sessions against what its spec allows.

    Attributes:
        kind: ``f_b`` or ``g_b``.
        sessions: the most sessions any of its axes had; dof: the degrees of freedom pooled over axes.
        chi2: Σ r² / (σ_i² + turn_on² + spec²) over the axes' residuals about their trends.
        threshold: the χ² quantile at ``1 - alpha`` with ``dof`` degrees of freedom; alpha: the
            test's false-alarm rate.
        spec: the specified bias instability (1σ), SI; turn_on: the turn-on repeatability, SI.
        measured: the wander the history measures: the ``s`` for which Σ r² / (σ_i² + turn_on² + s²)
            equals ``dof`` (0 when the scatter is within the sessions' σ and the turn-on), SI.
        expected: the wander a next session is fitted with: √E[s² | the residuals] under the
            fleet prior (:func:`wander_posterior`), SI.
        p_beyond: the posterior probability that the block wanders beyond its spec, under that prior.
        expected_beyond: √E[s² | the residuals, beyond the spec], SI.
    """

    kind: str
    sessions: int
    dof: int
    chi2: float
    threshold: float
    spec: float
    turn_on: float
    measured: float
    expected: float = math.nan
    alpha: float = math.nan
    p_beyond: float = math.nan
    expected_beyond: float = math.nan

    @property
    def beyond(self) -> bool:
        """The scatter is beyond the spec at the test's false-alarm rate."""
        return self.dof >= 1 and self.chi2 > self.threshold

    @property
    def birge(self) -> float:
        """The Birge ratio √(χ²/dof) against the spec (1 for a block within it)."""
        return math.sqrt(self.chi2 / self.dof) if self.dof >= 1 else math.nan

    @property
    def factor(self) -> float:
        """The measured wander over the specified one (inf without a spec)."""
        return self.measured / self.spec if self.spec > 0 else math.inf

    def _unit(self, x: float) -> str:
        return f"{x / UG:.1f} µg" if self.kind == "f_b" else f"{x / DEG_PER_H:.3f} °/h"

    def message(self) -> str:
        times = f"{self.factor:.1f} × the profile's {self._unit(self.spec)}" if self.spec > 0 else "no spec given"
        return (
            f"{self.kind} wanders beyond its spec: {self._unit(self.measured)} (1σ) measured over {self.sessions} "
            f"sessions, {times} (Birge ratio {self.birge:.2f}, χ² {self.chi2:.1f} on {self.dof} dof, false-alarm "
            f"rate {self.alpha:g}); its next sessions' fits carry {self._unit(self.expected)}, the wander its "
            f"history expects (beyond the spec with probability {self.p_beyond:.2f} on the fleet prior)"
        )

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "sessions": self.sessions,
            "dof": self.dof,
            "chi2": self.chi2,
            "threshold": self.threshold,
            "birge": self.birge,
            "spec_si": self.spec,
            "turn_on_si": self.turn_on,
            "measured_si": self.measured,
            "expected_si": self.expected,
            "p_beyond": self.p_beyond,
            "expected_beyond_si": self.expected_beyond,
            "alpha": self.alpha,
            "factor": self.factor,
            "beyond": self.beyond,
        }


def pooled_chi2(axes: Sequence[AxisSeries], extra_var: float) -> tuple[float, int]:
    """Σ r² / (σ_i² + ``extra_var``) over the axes' residuals about their weighted fits, and the
    degrees of freedom those leave (the review's test statistic)."""
    q, dof = 0.0, 0
    for a in axes:
        _, _, qa, da = a.fit(extra_var)
        q, dof = q + qa, dof + da
    return q, dof


def _restricted_loglik(axes: Sequence[AxisSeries], base: float, s2: NDArray[np.float64]) -> NDArray[np.float64]:
    """ln L(s²) on a grid of excess variances ``s2`` (SI²): the restricted likelihood of each
    axis' weighted fit (its trend's parameters integrated out), pooled over ``axes``, beside the
    sessions' σ_i² and ``base`` (the turn-on variance); up to a constant."""
    ll = np.zeros(s2.size)
    for a in axes:  # a handful of axes; the grid is vectorised
        A = a.design()
        W = 1.0 / (a.sigma[None, :] ** 2 + base + s2[:, None])  # (grid, sessions)
        N = np.einsum("ki,ip,iq->kpq", W, A, A)
        b = np.einsum("ki,ip,i->kp", W, A, a.y)
        x = np.linalg.solve(N, b[:, :, None])[:, :, 0]
        r = a.y[None, :] - x @ A.T
        ll += 0.5 * (np.sum(np.log(W), axis=1) - np.linalg.slogdet(N)[1] - np.sum(W * r**2, axis=1))
    return ll


@dataclass(frozen=True)
class WanderPosterior:
    """What a history says of a sensor group's wander ``s`` under the fleet prior of
    :func:`wander_posterior`.

    Attributes:
        beyond: the posterior probability that the block wanders beyond its spec.
        bayes: the Bayes factor of a wander beyond the spec against the spec (the data's odds).
        s2_beyond: E[s² | the residuals, beyond the spec], SI².
        s2: E[s² | the residuals], the mixture's: ``(1 − beyond) spec² + beyond · s2_beyond``, SI².
    """

    beyond: float
    bayes: float
    s2_beyond: float
    s2: float


def wander_posterior(
    axes: Sequence[AxisSeries], base: float, spec: float, at_spec: float, points: int = 241, measured: float = 0.0
) -> WanderPosterior:
    """The posterior of the excess variance ``s²`` of the residuals of ``axes`` about their trends
    (beside the sessions' σ_i² and ``base``, the turn-on variance) under a fleet prior: a block is
    at its specified wander ``spec`` with probability ``at_spec``; else it wanders beyond it, ``s``
    log-uniform from ``spec`` to :data:`WANDER_CEILING` × ``spec`` (with no spec, ``s = 0`` or
    log-uniform from a tenth of the median √(σ_i² + base), a wander the sessions cannot see, up
    to the ceiling's multiple of that; the ceiling rises to three times ``measured``, the wander the
    sessions' scatter shows, where that is more). The likelihood is the restricted one
    (:func:`_restricted_loglik`), the beyond component integrated on ``points`` values even in
    ``ln s``. The mixture's mean ``s2`` is the variance a next power-up's wander has, as far as
    the history knows: the spec's on a block whose sessions agree with it, the measured one once
    they favour a wander."""
    v = float(np.median(np.concatenate([a.sigma**2 for a in axes]))) + base
    lo = spec if spec > 0 else 0.1 * math.sqrt(v)
    top = max(WANDER_CEILING * lo, 3.0 * measured)  # a block shown to wander more is carried at what it shows
    s2 = lo**2 * np.logspace(0.0, 2.0 * math.log10(top / lo), points)
    ll = _restricted_loglik(axes, base, np.concatenate([[spec**2], s2]))
    ref = float(ll.max())
    L = np.exp(ll - ref)
    u = np.log(s2)
    span = float(u[-1] - u[0])
    m_beyond = float(np.trapezoid(L[1:], u)) / span  # the beyond component's marginal likelihood (× e^-ref)
    if m_beyond <= 0.0:  # the spec's likelihood beyond every wander's by more than a float holds
        return WanderPosterior(0.0, 0.0, lo**2, spec**2)
    s2_beyond = float(np.trapezoid(L[1:] * s2, u)) / span / m_beyond
    # in logs: the spec's likelihood L[0] underflows to 0 on a block far beyond its spec
    log_odds = math.log(m_beyond) + ref - float(ll[0]) + math.log((1.0 - at_spec) / at_spec)
    beyond = 1.0 / (1.0 + math.exp(-log_odds)) if log_odds > -700.0 else 0.0
    bayes = math.exp(log_odds) * at_spec / (1.0 - at_spec) if log_odds < 700.0 else math.inf
    return WanderPosterior(beyond, bayes, s2_beyond, (1.0 - beyond) * spec**2 + beyond * s2_beyond)


def group_scatter(
    sessions: Sequence[SessionEntry], kind: str, spec: float, turn_on: float, alpha: float, at_spec: float
) -> Scatter | None:
    """The scatter test of the module doc on one sensor group; None with no degree of freedom."""
    from scipy.stats import chi2 as chi2_dist  # here, not at import: the CLI starts without scipy

    axes = [a for i in range(3) if (a := series(sessions, kind, i)).y.size >= 2]
    if not axes:
        return None
    base = turn_on**2
    q, dof = pooled_chi2(axes, base + spec**2)
    if dof < 1:
        return None
    measured = 0.0
    if pooled_chi2(axes, base)[0] > dof:  # Paule–Mandel: χ²(s²) falls with s²; bisect on it
        lo, hi = 0.0, max(float(max(np.var(a.y) for a in axes)) * 4.0, 1e-30)
        while pooled_chi2(axes, base + hi)[0] > dof:
            hi *= 4.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if pooled_chi2(axes, base + mid)[0] > dof else (lo, mid)
            if hi - lo <= 1e-6 * hi:
                break
        measured = math.sqrt(hi)
    n = max(a.y.size for a in axes)
    post = wander_posterior(axes, base, spec, at_spec, measured=measured)
    threshold = float(chi2_dist.ppf(1.0 - alpha, dof))
    return Scatter(
        kind=kind,
        sessions=n,
        dof=dof,
        chi2=q,
        threshold=threshold,
        spec=spec,
        turn_on=turn_on,
        measured=measured,
        expected=math.sqrt(post.s2),
        alpha=alpha,
        p_beyond=post.beyond,
        expected_beyond=math.sqrt(post.s2_beyond),
    )


def scatters(sessions: Sequence[SessionEntry], spec: WanderSpec, limits: HistoryLimits) -> list[Scatter]:
    """Both sensor groups' scatter tests (those with a degree of freedom)."""
    out = []
    for kind in KINDS:
        s, on = (
            (spec.accel_bias_instability, limits.accel_turn_on)
            if kind == "f_b"
            else (spec.gyro_bias_instability, limits.gyro_turn_on)
        )
        sc = group_scatter(sessions, kind, s, on, limits.wander_alpha, limits.at_spec)
        if sc is not None:
            out.append(sc)
    return out


def mixture_tau(spec: float, tau_spec: float, sc: Scatter) -> float:
    """The correlation time the fit takes for the mixture's wander ``sc.expected``, s: the one
    that keeps the mixture's walk intensity ``2 s²/τ`` (what a countdown shorter than τ sees of a
    Gauss–Markov bias), ``spec`` at ``tau_spec`` with probability ``1 − p_beyond`` and
    ``expected_beyond`` at :data:`WIDENED_TAU_S` (at most ``tau_spec``) with ``p_beyond``."""
    tau_w = min(tau_spec, WIDENED_TAU_S)
    q = (1.0 - sc.p_beyond) * spec**2 / tau_spec + sc.p_beyond * sc.expected_beyond**2 / tau_w
    return float(sc.expected**2 / q) if q > 0 else tau_spec  # between tau_w and tau_spec: a weighted mean


def widened(spec: WanderSpec, found: Sequence[Scatter], seen: tuple[str, ...] = ("f_b",)) -> WanderSpec:
    """The specified wander with each group set to the wander its history expects where that is
    more (:attr:`Scatter.expected`, the mixture's mean), with the correlation time
    :func:`mixture_tau`: a block is warned of only when the test is sure, but its sigmas carry
    what the history knows either way, below the warning's threshold too. A group in ``seen``
    (the accelerometers) keeps its spec: a countdown's own data weigh a vertical wander beyond
    it (the fit's grid of Gauss–Markov hypotheses), and a scatter between power-ups beyond the
    spec may as well be a turn-on beyond its stated repeatability, which no countdown sees; a
    gyro wander beyond the spec is not seen in a countdown, so the history's is carried."""
    for sc in found:
        if sc.kind in seen:
            continue
        if sc.kind == "f_b" and sc.expected > spec.accel_bias_instability:
            tau = mixture_tau(spec.accel_bias_instability, spec.accel_bias_tau_s, sc)
            spec = replace(spec, accel_bias_instability=sc.expected, accel_bias_tau_s=tau)
        elif sc.kind == "g_b" and sc.expected > spec.gyro_bias_instability:
            tau = mixture_tau(spec.gyro_bias_instability, spec.gyro_bias_tau_s, sc)
            spec = replace(spec, gyro_bias_instability=sc.expected, gyro_bias_tau_s=tau)
    return spec


@dataclass(frozen=True)
class BlockPrior:
    """What a new session of a block takes from its history.

    Attributes:
        sessions: the trusted earlier sessions it rests on.
        wander: the specified wander, widened where the history measured more (:func:`widened`):
            what the session's fit carries.
        scatter: the groups' scatter tests.
        gyro: each gyro correction's expected value and 1σ at the session's time (None: fewer
            than ``min_sessions`` sessions observed every gyro axis).
        accel: the same of the accelerometer corrections on the axes the history observed
            (:func:`accel_prior`; None: none observed in ``min_sessions`` sessions).
    """

    sessions: int
    wander: WanderSpec
    scatter: tuple[Scatter, ...] = ()
    gyro: GyroPrior | None = None
    accel: AccelPrior | None = None

    @property
    def beyond(self) -> list[Scatter]:
        return [s for s in self.scatter if s.beyond]


def predict(a: AxisSeries, now_s: float, extra_var: float) -> tuple[float, float]:
    """One correction at ``now_s`` (UNIX s) as its history predicts it, and the 1σ of that for a new
    power-up: the trend's own uncertainty and ``extra_var`` (the turn-on and wander variance), SI."""
    x, cov, _, _ = a.fit(extra_var)
    d = a.design(now_s)[0]
    return float(d @ x), math.sqrt(float(d @ cov @ d) + extra_var)


def gyro_prior(
    sessions: Sequence[SessionEntry], now_s: float, wander: WanderSpec, turn_on: float, min_sessions: int
) -> GyroPrior | None:
    """Each gyro correction at ``now_s`` (UNIX s) as the history predicts it: the trend through the
    sessions (weights ``1 / (σ_i² + turn_on² + s²)``, ``s`` the gyro wander ``wander`` states), and
    its 1σ: the trend's own uncertainty, the turn-on repeatability and the wander (a new power-up
    draws both afresh). None unless every axis has ``min_sessions`` sessions."""
    extra = turn_on**2 + wander.gyro_bias_instability**2
    mean, sig = [], []
    for i in range(3):
        a = series(sessions, "g_b", i)
        if a.y.size < max(min_sessions, 1):
            return None
        m, s = predict(a, now_s, extra)
        mean.append(m)
        sig.append(s)
    return GyroPrior((mean[0], mean[1], mean[2]), (sig[0], sig[1], sig[2]))


def accel_prior(
    sessions: Sequence[SessionEntry], now_s: float, wander: WanderSpec, turn_on: float, min_sessions: int
) -> AccelPrior | None:
    """The accelerometer corrections' prior as :func:`gyro_prior`'s, on the axes the history
    observed in ``min_sessions`` sessions or more (one pose observes the vertical alone); any other
    axis is 0 ± the fit's own prior (``BatchConfig.prior_f_sigma``). None when no axis has them."""
    extra = turn_on**2 + wander.accel_bias_instability**2
    mean, sig = [0.0, 0.0, 0.0], [BatchConfig().prior_f_sigma] * 3
    known = False
    for i in range(3):
        a = series(sessions, "f_b", i)
        if a.y.size >= max(min_sessions, 1):
            mean[i], sig[i] = predict(a, now_s, extra)
            known = True
    return AccelPrior((mean[0], mean[1], mean[2]), (sig[0], sig[1], sig[2])) if known else None


def block_prior(sessions: Sequence[SessionEntry], now_s: float, spec: WanderSpec, limits: HistoryLimits) -> BlockPrior:
    """The prior of the module doc from a block's trusted earlier sessions (see
    :func:`sinsbench.history.check.baseline`), at ``now_s`` (UNIX s)."""
    if len(sessions) < limits.min_sessions:
        return BlockPrior(len(sessions), spec)
    found = tuple(scatters(sessions, spec, limits))
    expected = widened(spec, found, seen=())  # a next power-up's wander, as the history knows it
    n = limits.min_sessions
    return BlockPrior(
        len(sessions),
        widened(spec, found),
        found,
        gyro_prior(sessions, now_s, expected, limits.gyro_turn_on, n),
        accel_prior(sessions, now_s, expected, limits.accel_turn_on, n),
    )
