"""The pose check (docs/method.md §8): the measured turn into a dwell against the commanded one
(:func:`check_turn`, :class:`PoseCheck`) and the error a pose not reached raises
(:class:`PoseNotReachedError`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import rotation_matrix, rotation_vector
from sinsbench.errors import SessionAborted
from sinsbench.estimators.dwells.config import PlanConfig
from sinsbench.estimators.dwells.equations import _miss
from sinsbench.estimators.dwells.fit import PlanSolution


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


def check_turn(
    sol: PlanSolution,
    k: int,
    planned_t: NDArray[np.float64],
    turn_sigma_rad: float | None,
    config: PlanConfig | None = None,
) -> PoseCheck:
    """The measured turn into dwell ``k`` of a fit whose turns were left free (``sol``) against
    the commanded ``planned_t`` with the resolver's ``turn_sigma_rad`` (None: the estimated-turn
    tolerance): reached when within :attr:`PlanConfig.pose_sigmas` σ."""
    cfg = config or PlanConfig()
    miss, J = _miss(sol.refs, sol.ties, sol.x, k, sol.layout)
    s_plan = cfg.estimated_turn_tolerance_rad if turn_sigma_rad is None else turn_sigma_rad
    S = J @ sol.P @ J.T + np.eye(3) * s_plan**2
    d = float(np.sqrt(miss @ np.linalg.solve(S, miss)))
    x, lay = sol.x, sol.layout
    C_prev = rotation_matrix(-x[lay.psi(k - 1)]) @ sol.refs[k - 1]
    C_k = rotation_matrix(-x[lay.psi(k)]) @ sol.refs[k]
    measured = rotation_vector(C_k @ C_prev.T)
    th = float(np.linalg.norm(measured))
    if th > math.pi / 2 and float(measured @ planned_t) < 0:  # 184° said as 184°, not as −176°
        measured = -measured * (2 * math.pi - th) / th
    return PoseCheck(k, np.asarray(planned_t, float), measured, miss, np.sqrt(np.diag(S)), d, d <= cfg.pose_sigmas)
