"""What a still pose can and cannot observe (method.md §6).

In one still pose, levelling with the same accelerometers absorbs any horizontal accelerometer
bias, so only the vertical (tangent axis 3) accelerometer correction is observable. With the
azimuth surveyed, all three gyro corrections are observable against the Earth rate; with the
azimuth found by gyrocompassing, the east component is absorbed into the azimuth error.

Observability is exact in the tangent frame. A *body* axis is reported observable when it lies
within ``tolerance_rad`` of the observable subspace (for the accelerometers: of the vertical), i.e.
when the unobservable components leak into it with a weight below ``sin(tolerance_rad)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .earth import north_east_t

DEFAULT_TOLERANCE_RAD = float(np.radians(10.0))


@dataclass(frozen=True)
class Observability:
    """Observable directions of one still pose.

    Attributes:
        accel_unobservable_t: unit tangent-frame directions the accelerometer corrections cannot be
            seen along (rows), shape (k, 3).
        gyro_unobservable_t: the same for the gyro corrections, shape (k, 3).
        f_observable_b, g_observable_b: per body axis X, Y, Z.
        f_observable_t, g_observable_t: per tangent axis 1, 2, 3 (an axis is observable when it
            is orthogonal to every unobservable direction).
    """

    accel_unobservable_t: NDArray[np.float64]
    gyro_unobservable_t: NDArray[np.float64]
    f_observable_b: NDArray[np.bool_]
    g_observable_b: NDArray[np.bool_]
    f_observable_t: NDArray[np.bool_]
    g_observable_t: NDArray[np.bool_]

    def project_observable(self, x_t: NDArray[np.float64], which: str) -> NDArray[np.float64]:
        """``x_t`` with its components along the unobservable directions of ``which`` ("f"/"g")
        removed: what the data supports, with nothing claimed where it supports nothing."""
        D = self.accel_unobservable_t if which == "f" else self.gyro_unobservable_t
        x = np.asarray(x_t, dtype=float).copy()
        for d in D:
            x -= np.dot(x, d) * d
        return x


def _flags(
    C_bt: NDArray[np.float64], D: NDArray[np.float64], tol: float
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    if D.size == 0:
        return np.ones(3, bool), np.ones(3, bool)
    leak_b = np.sqrt(np.sum((D @ C_bt) ** 2, axis=0))  # weight of unobservable parts on each body axis
    leak_t = np.sqrt(np.sum(D**2, axis=0))
    return leak_b < np.sin(tol), leak_t < 1e-9


def still_pose(
    C_bt: NDArray[np.float64], azimuth_rad: float, gyrocompassed: bool, tolerance_rad: float = DEFAULT_TOLERANCE_RAD
) -> Observability:
    """Observability of the corrections for a block still at attitude ``C_bt``."""
    accel_D = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    _, east_t = north_east_t(azimuth_rad)
    gyro_D = east_t[None, :] if gyrocompassed else np.zeros((0, 3))
    f_b, f_t = _flags(C_bt, accel_D, tolerance_rad)
    g_b, g_t = _flags(C_bt, gyro_D, tolerance_rad)
    return Observability(accel_D, gyro_D.reshape(-1, 3), f_b, g_b, f_t, g_t)
