"""Where the plan fit's unknowns sit (:class:`Layout`) and how one dwell's attitude follows from the
last one's through the commanded turn (:class:`Tie`, :func:`plan_ties`), the square-mounted
nominal attitude (:func:`square_mount`), and whether a plan models the scale factors
(:func:`models_scale`); docs/method.md §8."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import rotation_matrix
from sinsbench.core.plan import Plan, level_turn


def models_scale(attitudes: list[NDArray[np.float64]], cos_limit: float = math.cos(math.radians(30.0))) -> bool:
    """Whether the poses put every body axis both up and down (within 30°): the plans whose fit
    carries the ``s±`` (with fewer poses a scale error is part of the still pose's bias)."""
    up = np.array([C[2] for C in attitudes])
    return bool(np.all(up.max(0) > cos_limit) and np.all(up.min(0) < -cos_limit))


@dataclass(frozen=True)
class Layout:
    """Where each unknown sits in ``x``."""

    dwells: int
    scale: bool

    @property
    def f(self) -> slice:
        return slice(3 * self.dwells, 3 * self.dwells + 3)

    @property
    def g(self) -> slice:
        return slice(3 * self.dwells + 3, 3 * self.dwells + 6)

    @property
    def s_pos(self) -> slice:
        return slice(3 * self.dwells + 6, 3 * self.dwells + 9)

    @property
    def s_neg(self) -> slice:
        return slice(3 * self.dwells + 9, 3 * self.dwells + 12)

    @property
    def size(self) -> int:
        return 3 * self.dwells + (12 if self.scale else 6)

    def psi(self, k: int) -> slice:
        return slice(3 * k, 3 * k + 3)


@dataclass(frozen=True)
class Tie:
    """How dwell k's attitude follows from dwell k-1's: ``C_k = L @ C_{k-1} @ Q`` with the miss
    ``δ`` (rotation vector, 1σ ``sigma_rad`` per axis; None: free). A turn about axes fixed to
    the block (``frame="body"``): ``L = I``, ``Q = C_nom' R(turn_t) C_nom`` at the commanded
    attitude of the dwell before; about axes fixed to the Earth (``"tangent"``): ``L = R(turn_t)``,
    ``Q = I``."""

    L: NDArray[np.float64]
    Q: NDArray[np.float64]
    sigma_rad: float | None

    def predict(self, C_prev: NDArray[np.float64]) -> NDArray[np.float64]:
        """The commanded attitude after the turn from ``C_prev``."""
        return self.L @ C_prev @ self.Q


def square_mount(C_bt: NDArray[np.float64], within_rad: float = math.radians(1.0)) -> NDArray[np.float64]:
    """``C_bt`` with its up put exactly on the nearest body axis when within ``within_rad``: the
    nominal attitude of a block mounted square on its launcher or table (a levelled attitude
    carries the horizontal accelerometer bias as a tilt of ``b / g``; a turn about a body axis is
    about that axis exactly). Otherwise ``C_bt`` itself."""
    up = C_bt[2]
    i = int(np.argmax(np.abs(up)))
    if abs(up[i]) < math.cos(within_rad):
        return np.asarray(C_bt, dtype=float)
    e = np.zeros(3)
    e[i] = math.copysign(1.0, up[i])
    return rotation_matrix(level_turn(C_bt, e)) @ C_bt


def plan_ties(plan: Plan, C_nominal0: NDArray[np.float64], frame: str = "body", free: bool = False) -> list[Tie | None]:
    """The :class:`Tie` into each dwell (None for the first) from the plan's commanded attitudes
    from ``C_nominal0``; ``free``: every turn estimated (the pose check)."""
    if frame not in ("body", "tangent"):
        raise ValueError(f"turn frame {frame!r}: 'body' or 'tangent'")
    att = plan.attitudes(C_nominal0)
    out: list[Tie | None] = [None]
    for k in range(1, plan.poses):
        d = plan.dwells[k]
        R = d.R_t
        sig = None if free else d.turn_sigma_rad
        if frame == "body":
            out.append(Tie(np.eye(3), att[k - 1].T @ R @ att[k - 1], sig))
        else:
            out.append(Tie(R, np.eye(3), sig))
    return out
