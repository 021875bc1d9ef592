"""The turns between a plan's poses, as the session sees them: the turn the block itself measured
through the slew (its gyros, integrated sample by sample), the check that the pose was reached, and
the words that tell the operator what to turn.

The measured turn: the gyros measure the body's rotation against inertial space; the tangent frame
turns with the Earth at the constant ``w_ie_t``, so over a slew of ``T`` seconds, exactly::

    C_bt(T) = exp(-[w_ie_t×] T) · C_bt(0) · Π_k exp([DTH_k×])

with ``DTH_k`` the lab-compensated angle increments. The turn in the tangent frame (the plan's
``turn_t``) is ``C_bt(T) C_bt(0)'``. Its 1σ per axis comes from what the lab set may have left in
the gyros (a scale-factor residual of :data:`TURN_SCALE_SIGMA` of the angle, a drift of
:data:`~sinsbench.core.alignment.GYRO_DRIFT_PRIOR` over ``T``, the angle random walk) and from the
attitude the turn starts from (the alignment's tilt and azimuth σ, which turn the axis of a turn).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GYRO_DRIFT_PRIOR
from sinsbench.core.attitude import axis_name, prefix_products, rotation_matrix, rotation_vector
from sinsbench.estimators.dwells import PoseCheck

if TYPE_CHECKING:
    from sinsbench.core.plan import Plan

TURN_SCALE_SIGMA = 5e-4
"""1σ of the relative error of a turn the block measures (gyro scale-factor residual after the lab
set, and the integration's coning error at a launcher's rates)."""
POSE_SIGMAS = 5.0
"""A turn measured further than this many σ from the planned one is a pose not reached."""
ESTIMATED_TURN_TOLERANCE_RAD = math.radians(0.5)
"""The 1σ a turn the plan leaves to be estimated (no resolver σ) is checked with, rad: a 5° miss is 10 σ."""


@dataclass(frozen=True)
class TurnCheck(PoseCheck):
    """The turn the block's own gyros measured through the slew into a dwell, against the plan's:
    the fit's :class:`~sinsbench.estimators.dwells.PoseCheck` (``index`` the dwell, 0-based;
    ``miss_t`` the rotation from the planned to the measured pose, ``R_meas R_plan'``; ``sigma_t``
    the plan's σ and the measurement's together; ``reached`` within :data:`POSE_SIGMAS` σ) and
    the span it was measured over.

    Attributes:
        seconds: length of the slew and settle the turn was measured over, s.
    """

    seconds: float = 0.0

    @property
    def error_rad(self) -> float:
        """The angle between the planned and the measured pose, rad."""
        return float(np.linalg.norm(self.miss_t))

    def to_dict(self) -> dict[str, object]:
        """For the events and result.json (SI; ``dwell`` 1-based, as the console says it)."""
        return {
            "dwell": self.index + 1,
            "planned_t_rad": self.planned_t.tolist(),
            "measured_t_rad": self.measured_t.tolist(),
            "error_t_rad": self.miss_t.tolist(),
            "error_rad": self.error_rad,
            "sigma_t_rad": self.sigma_t.tolist(),
            "distance_sigma": self.distance,
            "reached": self.reached,
            "seconds": self.seconds,
        }


def integrate_turn(
    DTH: NDArray[np.float64],
    dt: float,
    C_bt0: NDArray[np.float64],
    w_ie_t: NDArray[np.float64],
    R_b: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(turn_t, C_bt1)``: the tangent-frame turn (rotation vector, rad) over the compensated
    angle increments ``DTH`` (rad, body axes, shape (n, 3), sample time ``dt`` s) from the attitude
    ``C_bt0``, and the attitude after it; ``R_b`` the body turn the increments make, where the
    caller has it already (a :class:`~sinsbench.estimators.dwells.MeasuredTurn`'s), else made here."""
    n = DTH.shape[0]
    if R_b is None:
        R_b = prefix_products(rotation_matrix(DTH))[-1] if n else np.eye(3)
    C1 = rotation_matrix(-np.asarray(w_ie_t, dtype=float) * n * dt) @ C_bt0 @ R_b
    return np.asarray(rotation_vector(C1 @ C_bt0.T), dtype=np.float64), np.asarray(C1, dtype=np.float64)


def measurement_sigma_t(
    turn_t: NDArray[np.float64], seconds: float, gyro_arw: float, tilt_sigma_rad: float, azimuth_sigma_rad: float
) -> NDArray[np.float64]:
    """1σ per tangent axis of a turn the block measured (rad): scale-factor residual, gyro drift
    prior and angle random walk (``gyro_arw`` rad/√s) over ``seconds``, and the starting attitude's
    tilt and azimuth σ (rad) turning the turn's axis."""
    angle = float(np.linalg.norm(turn_t))
    gyro = np.hypot(np.hypot(TURN_SCALE_SIGMA * angle, GYRO_DRIFT_PRIOR * seconds), gyro_arw * math.sqrt(seconds))
    attitude = np.array([tilt_sigma_rad, tilt_sigma_rad, azimuth_sigma_rad]) * 2.0 * math.sin(min(angle, math.pi) / 2)
    return np.asarray(np.hypot(gyro, attitude), dtype=np.float64)


def check_turn(
    index: int,
    planned_t: NDArray[np.float64],
    turn_sigma_rad: float | None,
    measured_t: NDArray[np.float64],
    sigma_meas_t: NDArray[np.float64],
    seconds: float,
) -> TurnCheck:
    """The measured turn into dwell ``index`` (0-based) against the planned one with the plan's ``turn_sigma_rad``
    per axis (None: :data:`ESTIMATED_TURN_TOLERANCE_RAD`) and the measurement's ``sigma_meas_t``."""
    planned = np.asarray(planned_t, dtype=float)
    measured = np.asarray(measured_t, dtype=float)
    err = np.asarray(rotation_vector(rotation_matrix(measured) @ rotation_matrix(planned).T), dtype=np.float64)
    s_plan = ESTIMATED_TURN_TOLERANCE_RAD if turn_sigma_rad is None else float(turn_sigma_rad)
    sigma = np.sqrt(np.square(sigma_meas_t) + s_plan**2)
    d = float(np.sqrt(np.sum(np.square(err / sigma))))
    return TurnCheck(index, planned, measured, err, sigma, d, d <= POSE_SIGMAS, float(seconds))


def resolve_plan(spec: str, C_bt0: NDArray[np.float64], stages: int | None = None) -> Plan:
    """The plan ``spec`` names: a built-in's name (:data:`~sinsbench.core.plan.BUILTIN_PLANS`,
    ``stages`` per dwell, None: its own), a shipped plan's or a plan file (its own stages), from the first pose's
    attitude ``C_bt0``. ValueError for an unknown name, ConfigError for a bad file."""
    from sinsbench.core.plan import BUILTIN_PLANS, builtin_plan
    from sinsbench.files.plan_file import load_plan

    if spec in BUILTIN_PLANS:
        return builtin_plan(spec, C_bt0, stages)
    return load_plan(spec, C_bt0)  # a shipped plan's name (profiles/plans/) or a path


def turn_text(turn_t: NDArray[np.float64], C_bt: NDArray[np.float64]) -> str:
    """What to turn, for the operator: the angle and the axis (in azimuth when about the vertical,
    else the tangent-frame axis), and which body axis points up after it."""
    turn = np.asarray(turn_t, dtype=float)
    angle = float(np.linalg.norm(turn))
    if angle < 1e-9:
        return "no turn"
    axis = turn / angle
    deg = f"{math.degrees(angle):.1f}°"
    if abs(axis[2]) > 0.9999:
        what = f"{deg} in azimuth ({'counter-clockwise' if axis[2] > 0 else 'clockwise'} seen from above)"
    elif abs(axis[2]) < 1e-4:
        what = f"{deg} in tilt, about the horizontal tangent axis [{axis[0]:+.3f}, {axis[1]:+.3f}, 0]"
    else:
        what = f"{deg} about the tangent axis [{axis[0]:+.3f}, {axis[1]:+.3f}, {axis[2]:+.3f}]"
    up_b = (rotation_matrix(turn) @ C_bt)[2]
    near = np.round(up_b, 3)
    return f"{what}: then {axis_name(near) if np.count_nonzero(near) == 1 else np.round(up_b, 3).tolist()} points up"
