"""The pose check (docs/method.md §8): the measured turn into a dwell against the commanded one
(:func:`check_turn`, :class:`PoseCheck`) and the error a pose not reached raises
(:class:`PoseNotReachedError`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import rotation_matrix, rotation_vector
from sinsbench.core.plan import Plan
from sinsbench.errors import SessionAborted
from sinsbench.estimators.dwells.config import PlanConfig
from sinsbench.estimators.dwells.equations import _miss
from sinsbench.estimators.dwells.fit import PlanSolution
from sinsbench.estimators.dwells.ties import Tie, commanded_ties


class PoseNotReachedError(SessionAborted, ValueError):
    """A dwell's measured pose differs from the plan's beyond its σ (:meth:`PlanEstimator.run_stage`,
    and the session's own check of the turn it measured through the slew): the session stops,
    nothing is written (in the tree of :mod:`sinsbench.errors`, exit 6).

    Attributes:
        index: the dwell (0-based).
        label: its label.
        planned_t, measured_t: the commanded and measured turns from the previous dwell, rotation
            vectors, tangent frame, rad.
        miss_t: the rotation from where the plan put the block to where it is (tangent frame, rad).
        sigma_t: 1σ per axis of the comparison (resolver and measurement together), rad.
        distance: the miss in σ (Mahalanobis).
    """

    def __init__(self, index: int, label: str, check: PoseCheck) -> None:
        self.index, self.label = index, label
        self.planned_t, self.measured_t, self.miss_t = check.planned_t, check.measured_t, check.miss_t
        self.sigma_t, self.distance = check.sigma_t, check.distance
        measured_t, planned_t, miss, sigma_t, distance = (
            self.measured_t,
            self.planned_t,
            self.miss_t,
            self.sigma_t,
            self.distance,
        )
        deg = ", ".join(f"{math.degrees(float(v)):.3f}" for v in measured_t)
        plan = ", ".join(f"{math.degrees(float(v)):.3f}" for v in planned_t)
        off = ", ".join(f"{math.degrees(float(v)):+.3f}" for v in miss)
        sig = ", ".join(f"{math.degrees(float(v)):.3f}" for v in sigma_t)
        super().__init__(
            f"pose {index + 1} ({label!r}) not reached: the block turned [{deg}]° (tangent axes 1, 2, 3, rotation "
            f"vector) where the plan commands [{plan}]°: off by [{off}]° "
            f"({math.degrees(float(np.linalg.norm(miss))):.2f}° in all), {distance:.1f} σ (1σ [{sig}]°)"
        )


@dataclass(frozen=True)
class PoseCheck:
    """The measured turn into a dwell against the plan's (:func:`check_turn`). Rotation vectors,
    tangent frame, rad; ``sigma_t`` 1σ per axis of the comparison; ``distance`` in σ."""

    index: int
    planned_t: NDArray[np.float64]
    measured_t: NDArray[np.float64]
    miss_t: NDArray[np.float64]
    sigma_t: NDArray[np.float64]
    distance: float
    reached: bool


def _heading_second_order(tie: Tie, heading_var: float) -> NDArray[np.float64]:
    """The second-order part of a tangent-frame turn's miss a heading error ``h`` (variance
    ``heading_var``, rad²) makes: ``½ h² (R_t ẑ × ẑ)``, an RMS of ``√3/2 σ_h² sin(tilt)`` about the
    turn's horizontal axis (a turn about the block's own axis has none: a heading error turns both
    poses alike)."""
    up = np.array([0.0, 0.0, 1.0])
    n = np.cross(tie.L @ up, up)
    return np.asarray(np.outer(n, n) * (math.sqrt(3.0) / 2.0 * heading_var) ** 2, dtype=np.float64)


def check_turn(sol: PlanSolution, k: int, plan: Plan, config: PlanConfig | None = None) -> PoseCheck:
    """The measured turn into dwell ``k`` of a fit whose turns were left free (``sol``) against
    the turns ``plan`` commands (:func:`~.ties.commanded_ties`: as the console says it, or about
    the block's own axis; the one nearer in σ), each with its resolver σ (an estimated turn: the
    estimated-turn tolerance) and the fit's own σ of the levelled poses (which carries what the
    biases the levelling cannot see do to them): reached when within :attr:`PlanConfig.pose_sigmas` σ."""
    cfg = config or PlanConfig()
    x, lay = sol.x, sol.layout
    C_prev = rotation_matrix(-x[lay.psi(k - 1)]) @ sol.refs[k - 1]
    C_k = rotation_matrix(-x[lay.psi(k)]) @ sol.refs[k]
    measured = rotation_vector(C_k @ C_prev.T)

    def check(tie: Tie, cov: NDArray[np.float64]) -> PoseCheck:
        _, J = _miss(sol.refs, tie, x, k, lay)
        miss = rotation_vector(C_k @ tie.predict(C_prev).T)  # exact: a heading known to 1° bends a linear miss
        S = J @ sol.P @ J.T + cov + _heading_second_order(tie, float(sol.P[lay.psi(k - 1), lay.psi(k - 1)][2, 2]))
        d = float(np.sqrt(miss @ np.linalg.solve(S, miss)))
        planned = rotation_vector(tie.predict(C_prev) @ C_prev.T)
        m = measured
        th = float(np.linalg.norm(m))
        if th > math.pi / 2 and float(m @ planned) < 0:  # 184° said as 184°, not as −176°
            m = -m * (2 * math.pi - th) / th
        return PoseCheck(k, planned, m, miss, np.sqrt(np.diag(S)), d, d <= cfg.pose_sigmas)

    ties = commanded_ties(plan, k, sol.refs[k - 1], cfg.estimated_turn_tolerance_rad)
    return min((check(tie, cov) for tie, cov in ties), key=lambda c: c.distance)
