"""The test of a history's prior against the session's data (method.md §10, "A short countdown on
the history's prior"): per sensor group the data's own estimate (the same fit without that prior)
against the prior, a χ² over the directions the data observe (:func:`group_test`), and the fit
that keeps only the priors the data agree with (:func:`checked_solution`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GyroPrior
from sinsbench.core.observability import shrunk_directions
from sinsbench.estimators.batch.config import BatchConfig
from sinsbench.estimators.batch.solution import BatchSolution

if TYPE_CHECKING:
    from sinsbench.estimators.batch.accumulator import _Accumulator

GROUPS = ("f_b", "g_b")
"""The sensor groups tested, in the state's order (accelerometers, gyros)."""


@dataclass(frozen=True)
class GroupTest:
    """One sensor group's prior against the data alone.

    Attributes:
        kind: ``f_b`` or ``g_b``.
        chi2: ``rᵀ (D (P_d + P_0) Dᵀ)⁻¹ r``, ``r = D (x_d − μ_0)``: ``x_d``, ``P_d`` the data's own
            estimate and covariance, ``μ_0``, ``P_0`` the prior's, ``D`` the directions the data observe.
        dof: the number of those directions; threshold: the χ² quantile at ``1 − alpha``.
        alpha: the test's false-alarm rate.
    """

    kind: str
    chi2: float
    dof: int
    threshold: float
    alpha: float

    @property
    def agrees(self) -> bool:
        return self.dof < 1 or self.chi2 <= self.threshold

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": self.kind, "chi2": self.chi2, "dof": self.dof, "threshold": self.threshold,
            "alpha": self.alpha, "agrees": self.agrees,
        }  # fmt: skip


def group_test(
    x_d: NDArray[np.float64],
    P_d: NDArray[np.float64],
    prior: GyroPrior,
    prior_sigma: float,
    ratio: float,
    kind: str,
    alpha: float,
) -> GroupTest:
    """The χ² of :class:`GroupTest` for one group: ``x_d`` (3,), ``P_d`` (3, 3) the data's estimate
    and covariance (SI), ``prior`` the history's, ``prior_sigma`` the fit's own isotropic prior
    1σ (the observability test's: a direction the data shrank below ``ratio`` of it is observed)."""
    from scipy.stats import chi2 as chi2_dist  # here, not at import: the CLI starts without scipy

    D = shrunk_directions(P_d, prior_sigma**2, ratio)
    if D.shape[0] == 0 or not np.all(np.isfinite(P_d)):
        return GroupTest(kind, 0.0, 0, math.inf, alpha)
    r = D @ (np.asarray(x_d, dtype=float) - np.asarray(prior.mean_b))
    S = D @ (P_d + np.diag(np.square(prior.sigma_b))) @ D.T
    q = float(r @ np.linalg.solve(S, r))
    n = int(D.shape[0])
    return GroupTest(kind, q, n, float(chi2_dist.ppf(1.0 - alpha, n)), alpha)


@dataclass(frozen=True)
class PriorCheck:
    """What became of a history's prior: each tested group's :class:`GroupTest` and the groups
    whose prior the final fit kept (a group the data disagree with is fitted from the data alone)."""

    tests: tuple[GroupTest, ...]
    kept: tuple[str, ...]

    @property
    def dropped(self) -> tuple[str, ...]:
        return tuple(t.kind for t in self.tests if t.kind not in self.kept)

    def to_dict(self) -> dict[str, object]:
        return {"tests": [t.to_dict() for t in self.tests], "kept": list(self.kept), "dropped": list(self.dropped)}


def fallback_messages(check: dict[str, object] | None) -> list[str]:
    """The review's words for each group whose prior the data disagreed with (``check`` an
    :attr:`~sinsbench.estimators.base.Estimate.history_prior`); empty when every prior was kept."""
    tests = check.get("tests", []) if check is not None else []
    out = []
    for t in tests if isinstance(tests, list) else []:
        if not t["agrees"]:
            name = "accelerometers" if t["kind"] == "f_b" else "gyros"
            out.append(
                f"the {name}' corrections disagree with the block's history (χ² {t['chi2']:.1f} on {t['dof']} dof, "
                f"above {t['threshold']:.1f} at α = {t['alpha']:g}): its prior was dropped and they were fitted "
                "from this session's data alone (a short countdown then gives what its own seconds give)"
            )
    return out


def _without(cfg: BatchConfig, kinds: tuple[str, ...]) -> BatchConfig:
    if "f_b" in kinds:
        cfg = replace(cfg, accel_prior=None)
    if "g_b" in kinds:
        cfg = replace(cfg, gyro_prior=None)
    return cfg


def _refit(acc: _Accumulator, cfg: BatchConfig) -> BatchSolution:
    """The final fit over the same data and alignment under ``cfg`` (the final fit starts its
    filters afresh from the blocks, so only the configuration differs)."""
    other = acc.copy()
    other.cfg = cfg
    return other.solution(final=True)


def checked_solution(acc: _Accumulator, sol: BatchSolution) -> tuple[BatchSolution, PriorCheck | None]:
    """``sol`` (the fit with the history's priors) kept, or refitted without the priors the data
    disagree with, and the check; no check when the configuration has none to test."""
    cfg = acc.cfg
    priors = {"f_b": cfg.accel_prior, "g_b": cfg.gyro_prior}
    kinds = tuple(k for k in GROUPS if priors[k] is not None)
    if not cfg.prior_check or not kinds:
        return sol, None
    alone = _refit(acc, _without(cfg, kinds))
    tests = []
    for k in kinds:
        s = slice(3, 6) if k == "f_b" else slice(6, 9)
        p = priors[k]
        assert p is not None
        tests.append(
            group_test(
                alone.x[s], alone.P[s, s], p, cfg.prior_f_sigma if k == "f_b" else cfg.prior_g_sigma,
                cfg.unobservable_ratio, k, cfg.prior_alpha,
            )
        )
    kept = tuple(t.kind for t in tests if t.agrees)
    check = PriorCheck(tuple(tests), kept)
    if kept == kinds:
        return sol, check
    if not kept:
        return alone, check
    return _refit(acc, _without(cfg, check.dropped)), check
