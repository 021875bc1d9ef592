"""Strapdown navigation in the tangent frame, for a block that stays (nearly) still.

State: attitude ``C_bt`` (body to tangent), velocity ``v_t`` (m/s) and position ``p_t`` (m)
relative to the start, all in the Earth-fixed tangent frame ``t``. Per sample ``k``::

    C_{k+1} = R(-w_ie_t dt) C_k R(DTH_k)               attitude (body rate less Earth rate)
    v_{k+1} = R(-2 w_ie_t dt) v_k + C_mid DV_k + g_t dt  velocity (Coriolis 2Ω×v, gravity)
    p_{k+1} = p_k + (v_k + v_{k+1}) dt / 2               position (trapezoid)

``R(x) = exp([x×])``; ``C_mid`` is the mean of ``C_k`` and ``C_{k+1}``. The recursions are solved
without a Python loop: the attitude by a prefix product of the body rotations (the Earth-rate
factor commutes out in closed form), the velocity by moving to a frame turning at ``2 w_ie_t``
where the recursion becomes a cumulative sum.

Deliberate simplifications, right for a still or vibrating block and documented here:
* no coning or sculling correction (increments of a still block do not cone);
* gravity is the constant local value (no free-air feedback of the computed height): the omitted
  vertical-channel divergence is about ``(T / 570 s)² / 2`` of the vertical error, 5 % at 180 s.
* the Coriolis term is the physical ``2 w_ie × v``; the paper's eq. 4 writes ``w_ie × v`` (its
  effect on a still block is below 1e-6 m/s² for velocities under 1 cm/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sinsbench.core.attitude import prefix_products, rotation_matrix
from sinsbench.core.earth import gravity_t


@dataclass(frozen=True)
class NavSolution:
    """Navigation history, one row per epoch (``n + 1`` epochs for ``n`` samples).

    Attributes:
        t: time since the start, s.
        C_bt: attitude, shape (n+1, 3, 3).
        v_t: velocity in the tangent frame, m/s, shape (n+1, 3).
        p_t: position relative to the start in the tangent frame, m, shape (n+1, 3).
    """

    t: NDArray[np.float64]
    C_bt: NDArray[np.float64]
    v_t: NDArray[np.float64]
    p_t: NDArray[np.float64]

    @property
    def radial_error(self) -> NDArray[np.float64]:
        """Eq. 10: ``E = sqrt(Ex² + Ey² + Ez²)`` of the position error, m (the block is still)."""
        return radial_error(self.p_t)


def radial_error(p_t: ArrayLike) -> NDArray[np.float64]:
    """Eq. 10, m, for position errors of shape (..., 3)."""
    p = np.asarray(p_t, dtype=float)
    return np.sqrt(np.einsum("...i,...i->...", p, p))


def attitude_history(DTH: NDArray[np.float64], dt: float, C_bt0: ArrayLike, w_ie_t: ArrayLike) -> NDArray[np.float64]:
    """``C_bt`` at every epoch (n+1, 3, 3) from compensated angle increments ``DTH`` (rad)."""
    DTH = np.atleast_2d(np.asarray(DTH, dtype=float))
    n = DTH.shape[0]
    w = np.asarray(w_ie_t, dtype=float)
    P = np.empty((n + 1, 3, 3))
    P[0] = np.eye(3)
    P[1:] = prefix_products(rotation_matrix(DTH))
    k = np.arange(n + 1)[:, None]
    E = rotation_matrix(-w[None, :] * dt * k)
    return E @ np.asarray(C_bt0, dtype=float)[None] @ P


def navigate(
    DV: NDArray[np.float64],
    DTH: NDArray[np.float64],
    dt: float,
    C_bt0: ArrayLike,
    w_ie_t: ArrayLike,
    g: float,
    v0_t: ArrayLike | None = None,
) -> NavSolution:
    """Stationary strapdown navigation from compensated increments ``DV`` (m/s), ``DTH`` (rad).

    Args:
        DV, DTH: compensated increments, shape (n, 3).
        dt: sample time, s.
        C_bt0: initial attitude (from alignment).
        w_ie_t: Earth rate in the tangent frame, rad/s.
        g: local gravity magnitude, m/s².
        v0_t: initial velocity, m/s (default zero: the block is still).
    """
    DV = np.atleast_2d(np.asarray(DV, dtype=float))
    n = DV.shape[0]
    w = np.asarray(w_ie_t, dtype=float)
    C = attitude_history(DTH, dt, C_bt0, w)
    C_mid = 0.5 * (C[:-1] + C[1:])
    u = np.einsum("nij,nj->ni", C_mid, DV) + gravity_t(g) * dt  # (n, 3)
    k = np.arange(n + 1)[:, None]
    Q = rotation_matrix(2.0 * w[None, :] * dt * k)  # (n+1, 3, 3)
    wq = np.zeros((n + 1, 3))
    if v0_t is not None:
        wq[0] = np.asarray(v0_t, dtype=float)
    wq[1:] = wq[0] + np.cumsum(np.einsum("nij,nj->ni", Q[1:], u), axis=0)
    v = np.einsum("nji,nj->ni", Q, wq)  # Q_k^T w_k
    p = np.zeros((n + 1, 3))
    p[1:] = np.cumsum(0.5 * (v[:-1] + v[1:]) * dt, axis=0)
    return NavSolution(t=np.arange(n + 1) * dt, C_bt=C, v_t=v, p_t=p)
