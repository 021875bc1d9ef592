"""What a still pose can and cannot observe, as directions (docs/method.md §6: the physics, and why a
direction and not a body axis): the observable directions of a pose and their projector
(:class:`Observability`, :func:`still_pose`, :func:`from_directions`), the directions a fit's
posterior shrank below a ratio of its prior (:func:`shrunk_directions`), and the per-axis flags
kept for people (a body axis within ``tolerance_rad`` of the observable subspace), which do not
decide what is written: the projection ``P_b · value`` onto the observable directions does."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.earth import north_east_t

DEFAULT_TOLERANCE_RAD = float(np.radians(10.0))


@dataclass(frozen=True)
class Observability:
    """Observable directions of one still pose.

    Attributes:
        accel_unobservable_t: unit tangent-frame directions the accelerometer corrections cannot be
            seen along (rows), shape (k, 3).
        gyro_unobservable_t: the same for the gyro corrections, shape (k, 3).
        f_observable_b, g_observable_b: per body axis X, Y, Z: within the tolerance of the
            observable subspace.
        f_observable_t, g_observable_t: per tangent axis 1, 2, 3, the same.
        f_directions_b, g_directions_b: orthonormal body-frame directions (rows) the pose
            observes, shape (m, 3): for the accelerometers the measured up, for the gyros all
            three or, gyrocompassing, north and up.
    """

    accel_unobservable_t: NDArray[np.float64]
    gyro_unobservable_t: NDArray[np.float64]
    f_observable_b: NDArray[np.bool_]
    g_observable_b: NDArray[np.bool_]
    f_observable_t: NDArray[np.bool_]
    g_observable_t: NDArray[np.bool_]
    f_directions_b: NDArray[np.float64]
    g_directions_b: NDArray[np.float64]

    def directions_b(self, which: str) -> NDArray[np.float64]:
        """Observable body directions of ``which`` (``"f"`` or ``"g"``), rows, shape (m, 3)."""
        return self.f_directions_b if which == "f" else self.g_directions_b

    def projector_b(self, which: str) -> NDArray[np.float64]:
        """``P_b`` (3 × 3, body axes): the orthogonal projector onto what the pose observes."""
        D = self.directions_b(which)
        return D.T @ D

    def project_observable(self, x_t: NDArray[np.float64], which: str) -> NDArray[np.float64]:
        """``x_t`` with its components along the unobservable directions of ``which`` ("f"/"g")
        removed: what the data supports, with nothing claimed where it supports nothing."""
        D = self.accel_unobservable_t if which == "f" else self.gyro_unobservable_t
        x = np.asarray(x_t, dtype=float).copy()
        for d in D:
            x -= np.dot(x, d) * d
        return x


def _complement(D: NDArray[np.float64]) -> NDArray[np.float64]:
    """Orthonormal rows spanning the orthogonal complement of the rows of ``D`` (in R³)."""
    D = np.asarray(D, dtype=float).reshape(-1, 3)
    if D.shape[0] == 0:
        return np.eye(3)
    _, s, Vt = np.linalg.svd(D)
    rank = int(np.sum(s > 1e-9))
    return Vt[rank:].reshape(-1, 3)


def _within(D_obs: NDArray[np.float64], tol: float) -> NDArray[np.bool_]:
    """Per coordinate axis: within ``tol`` of the span of the rows of ``D_obs``."""
    if D_obs.shape[0] == 0:
        return np.zeros(3, bool)
    inside = np.sum(D_obs**2, axis=0)  # squared length of each axis' projection onto the span
    return np.clip(1.0 - inside, 0.0, 1.0) < np.sin(tol) ** 2


def shrunk_directions(
    P: NDArray[np.float64], prior: float | NDArray[np.float64], ratio: float
) -> NDArray[np.float64]:
    """The eigen-directions (rows, in ``P``'s own coordinates) along which the data shrank a
    posterior covariance ``P`` (3 × 3) below ``ratio`` of its prior (method.md §6): ``prior`` the
    prior variance of every axis (a number), or the prior 1σ per axis (shape (3,): ``P`` is then
    taken whitened, ``D⁻¹ P D⁻¹``). All three: the axes themselves. Each direction is signed so
    its largest component is positive."""
    if np.ndim(prior) == 0:
        w, V = np.linalg.eigh(P)
        D = V[:, w / prior <= ratio].T.reshape(-1, 3)
    else:
        Dinv = 1.0 / np.asarray(prior, dtype=float)
        w, V = np.linalg.eigh(P * Dinv[:, None] * Dinv[None, :])
        D = V[:, w <= ratio].T.reshape(-1, 3)
    if D.shape[0] == 3:
        return np.eye(3)
    i = np.argmax(np.abs(D), axis=1)
    return D * np.sign(D[np.arange(D.shape[0]), i])[:, None]


def from_directions(
    C_bt: NDArray[np.float64],
    f_directions_b: NDArray[np.float64],
    g_directions_b: NDArray[np.float64],
    tolerance_rad: float = DEFAULT_TOLERANCE_RAD,
) -> Observability:
    """The whole :class:`Observability` from the observable body directions (orthonormal rows)
    at attitude ``C_bt``."""
    fd = np.asarray(f_directions_b, dtype=float).reshape(-1, 3)
    gd = np.asarray(g_directions_b, dtype=float).reshape(-1, 3)
    fd_t, gd_t = fd @ C_bt.T, gd @ C_bt.T
    return Observability(
        _complement(fd_t),
        _complement(gd_t),
        _within(fd, tolerance_rad),
        _within(gd, tolerance_rad),
        _within(fd_t, tolerance_rad),
        _within(gd_t, tolerance_rad),
        fd,
        gd,
    )


def still_pose(
    C_bt: NDArray[np.float64], azimuth_rad: float, gyrocompassed: bool, tolerance_rad: float = DEFAULT_TOLERANCE_RAD
) -> Observability:
    """Observability of the corrections for a block still at attitude ``C_bt`` (from geometry):
    the accelerometers along the measured up (``C_bt[2]``), the gyros along every direction or,
    gyrocompassing, along north and up."""
    north_t, _ = north_east_t(azimuth_rad)
    up_t = np.array([0.0, 0.0, 1.0])
    g_t = np.vstack([north_t, up_t]) if gyrocompassed else np.eye(3)
    return from_directions(C_bt, up_t[None, :] @ C_bt, g_t @ C_bt, tolerance_rad)
