"""Where the plan fit's unknowns sit (:class:`Layout`), how one dwell's attitude follows from the
last one's through a turn (:class:`Tie`: the turn the block's gyros measured through the slew,
:class:`MeasuredTurn`, the resolver's angle about that axis, the bearing's stated mount to the
block; :func:`plan_ties`), the turns a pose check accepts (:func:`commanded_ties`), the
square-mounted nominal attitude (:func:`square_mount`), and whether a plan models the scale
factors (:func:`models_scale`); docs/method.md §8."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import prefix_products, rotation_matrix, rotation_vector
from sinsbench.core.plan import Plan, level_turn

TURN_GYRO_SCALE_SIGMA = 5e-4
"""1σ of the relative error of the angle the gyros measure through a slew (scale-factor residual
after the lab set, coning at a launcher's rates)."""
TURN_GYRO_AXIS_SIGMA = 1e-4
"""1σ of the direction of the turn's axis the gyros measure, rad (their misalignment residual after
the lab set: 0.006°; g times it is 0.1 mg, the accelerometer prior: a turn whose axis only the gyros
know separates no horizontal accelerometer bias)."""


MOUNT_WOBBLE = 0.25
"""1σ of a bearing's wobble about its stated mount, across its axis, as a share of the turn's
resolver σ (of the mount's σ when the angle is estimated)."""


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
    mount: bool = False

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
    def mu(self) -> slice:
        """The bearing's mount to the block (a rotation vector, body axes, rad), when stated."""
        start = 3 * self.dwells + (12 if self.scale else 6)
        return slice(start, start + 3)

    @property
    def size(self) -> int:
        return 3 * self.dwells + (12 if self.scale else 6) + (3 if self.mount else 0)

    def psi(self, k: int) -> slice:
        return slice(3 * k, 3 * k + 3)


@dataclass(frozen=True)
class Tie:
    """One statement of how dwell k's attitude follows from dwell k-1's: ``C_k = R(δ) L C_{k-1} Q``
    with the miss ``δ`` (tangent frame, rad; ``C_{k-1}' δ`` in the body axes of dwell k-1) of
    information ``weight`` (3 × 3, 1/rad², those body axes; zero along a direction the statement
    says nothing of: a free turn is all zero) after the part ``L C_{k-1} G g_b`` the gyro
    correction makes (``G`` s, body axes; None: none) and the part ``C_{k-1} G_mount μ`` the
    bearing's mount ``μ`` makes (``G_mount = I - Q``: a turn about the bearing ``exp([μ×]) e``;
    None: none).

    The turn the gyros measured: ``L = exp(-[w_ie_t×] T)``, ``Q`` the body rotation they
    integrated; the resolver's angle: ``Q`` the commanded angle about the measured axis, weighed
    along that axis only; a stated mount: ``Q`` about the block's own axis, weighed about every
    axis."""

    L: NDArray[np.float64]
    Q: NDArray[np.float64]
    weight: NDArray[np.float64]
    G: NDArray[np.float64] | None = None
    G_mount: NDArray[np.float64] | None = None

    @property
    def free(self) -> bool:
        return not bool(np.any(self.weight))

    def predict(self, C_prev: NDArray[np.float64]) -> NDArray[np.float64]:
        """The attitude the statement puts the block in from ``C_prev``."""
        return self.L @ C_prev @ self.Q

    def weight_t(self, C_prev: NDArray[np.float64]) -> NDArray[np.float64]:
        """:attr:`weight` in the tangent frame, from the attitude ``C_prev`` before the turn."""
        return np.asarray(C_prev @ self.weight @ C_prev.T, dtype=np.float64)


@dataclass(frozen=True)
class MeasuredTurn:
    """The turn the block's gyros measured through a slew (lab-compensated increments, integrated
    sample by sample): the body rotation ``R_b`` (from the body at the start to the body at the
    end), over ``seconds`` s, ``M`` (s, 3 × 3) such that a gyro correction ``g_b`` turns the true
    rotation by ``M g_b`` (start body axes), and the 1σ of the white angle noise, ``arw_rad``
    (rad, over the slew)."""

    R_b: NDArray[np.float64]
    seconds: float
    M: NDArray[np.float64] = field(default_factory=lambda: np.zeros((3, 3)))
    arw_rad: float = 0.0

    def to_dict(self) -> dict[str, object]:
        """For the session's events (SI), read back by :meth:`from_dict` (the replay)."""
        return {"R_b": self.R_b.tolist(), "M_s": self.M.tolist(), "seconds": self.seconds, "arw_rad": self.arw_rad}

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> MeasuredTurn:
        """The turn :meth:`to_dict` wrote; ValueError (or KeyError, TypeError) for a malformed one."""
        R = np.asarray(d["R_b"], dtype=float)
        M = np.asarray(d["M_s"], dtype=float)
        if R.shape != (3, 3) or M.shape != (3, 3) or not (np.all(np.isfinite(R)) and np.all(np.isfinite(M))):
            raise ValueError("a measured turn's R_b and M_s are 3 × 3 finite numbers")
        return cls(R, float(d["seconds"]), M, float(d["arw_rad"]))  # type: ignore[arg-type]

    def cov_b(self) -> NDArray[np.float64]:
        """Covariance of the measured rotation (start body axes, rad²): the scale residual along
        the axis, the misalignment residual across it, the angle noise about every axis."""
        phi = rotation_vector(self.R_b)
        th = float(np.linalg.norm(phi))
        a = phi / th if th > 1e-12 else np.array([0.0, 0.0, 1.0])
        P = np.outer(a, a)
        return np.asarray(
            (TURN_GYRO_SCALE_SIGMA * th) ** 2 * P
            + (TURN_GYRO_AXIS_SIGMA * max(th, 1e-3)) ** 2 * (np.eye(3) - P)
            + self.arw_rad**2 * np.eye(3),
            dtype=np.float64,
        )


def measure_turn(DTH: NDArray[np.float64], dt: float, arw: float) -> MeasuredTurn:
    """The :class:`MeasuredTurn` of the compensated angle increments ``DTH`` (rad, body axes, (n, 3))
    at sample time ``dt`` s, the gyros' white noise ``arw`` rad/√s."""
    n = DTH.shape[0]
    if n == 0:
        return MeasuredTurn(np.eye(3), 0.0)
    P = prefix_products(rotation_matrix(DTH))
    before = np.concatenate([np.eye(3)[None], P[:-1]])
    return MeasuredTurn(P[-1], n * dt, before.sum(0) * dt, arw * math.sqrt(n * dt))


def slew_turn(phi_b: NDArray[np.float64], seconds: float, arw: float = 0.0, steps: int = 64) -> MeasuredTurn:
    """The :class:`MeasuredTurn` of a slew at a constant rate through the body rotation vector
    ``phi_b`` (rad) over ``seconds`` s: what the plan's preview takes for a turn not yet made."""
    d = np.tile(np.asarray(phi_b, float) / steps, (steps, 1))
    t = measure_turn(d, seconds / steps, arw)
    return MeasuredTurn(t.R_b, seconds, t.M, t.arw_rad)


def square_mount(C_bt: NDArray[np.float64], within_rad: float = math.radians(1.0)) -> NDArray[np.float64]:
    """``C_bt`` with its up put exactly on the nearest body axis when within ``within_rad``: the
    nominal attitude of a block mounted square on its launcher or table. Otherwise ``C_bt``
    itself."""
    up = C_bt[2]
    i = int(np.argmax(np.abs(up)))
    if abs(up[i]) < math.cos(within_rad):
        return np.asarray(C_bt, dtype=float)
    e = np.zeros(3)
    e[i] = math.copysign(1.0, up[i])
    return rotation_matrix(level_turn(C_bt, e)) @ C_bt


def own_axis_turn(turn_t: NDArray[np.float64], C_bt: NDArray[np.float64]) -> NDArray[np.float64]:
    """The body rotation of the commanded turn ``turn_t`` (tangent, rad) made about the block's own
    axis nearest its axis at ``C_bt`` (a launcher's bearing or a table's axis the block is mounted
    square on), by the commanded angle."""
    th = float(np.linalg.norm(turn_t))
    a_b = C_bt.T @ (np.asarray(turn_t, float) / th)
    i = int(np.argmax(np.abs(a_b)))
    e = np.zeros(3)
    e[i] = math.copysign(1.0, a_b[i])
    return rotation_matrix(th * e)


def _axis_weight(a_t: NDArray[np.float64], along: float | None, across: float | None) -> NDArray[np.float64]:
    P = np.outer(a_t, a_t)
    W = np.zeros((3, 3))
    if along is not None:
        W += P / along**2
    if across is not None:
        W += (np.eye(3) - P) / across**2
    return W


def _across(angle: float, mount_sigma_rad: float) -> float:
    """1σ across the axis of a turn by ``angle`` whose axis is known to ``mount_sigma_rad``."""
    return max(2.0 * math.sin(min(angle, math.pi) / 2.0), 1e-9) * mount_sigma_rad


def plan_ties(
    plan: Plan,
    C_nominal0: NDArray[np.float64],
    measured: list[MeasuredTurn | None] | None = None,
    free: bool = False,
    w_ie_t: NDArray[np.float64] | None = None,
) -> list[tuple[Tie, ...]]:
    """The ties into each dwell (empty for the first) from the plan's commanded attitudes from
    ``C_nominal0`` and the turns the gyros measured (``measured[k]``, None where not measured):
    the measured turn with its σ (:meth:`MeasuredTurn.cov_b`, its gyro term in ``g_b``); the
    resolver's angle about that axis (or the commanded axis, when nothing was measured) with the
    dwell's ``turn_sigma_rad``; and, when the plan states the bearing's mount
    (:attr:`~sinsbench.core.plan.Plan.mount_sigma_rad`), the turn about the block's own axis to
    that σ. ``free``: no tie at all (the pose check). ``w_ie_t``: the Earth rate (tangent, rad/s) the
tangent frame turns at during a measured slew."""
    att = plan.attitudes(C_nominal0)
    out: list[tuple[Tie, ...]] = [()]
    zero = np.zeros((3, 3))
    for k in range(1, plan.poses):
        d = plan.dwells[k]
        turn = np.asarray(d.turn_t, float)
        th = float(np.linalg.norm(turn))
        C = att[k - 1]
        if free:
            out.append((Tie(d.R_t, np.eye(3), zero),))
            continue
        ties: list[Tie] = []
        m = None if measured is None or k >= len(measured) else measured[k]
        if m is not None:
            L = rotation_matrix(-(np.zeros(3) if w_ie_t is None else np.asarray(w_ie_t, float)) * m.seconds)
            ties.append(Tie(L, m.R_b, np.asarray(np.linalg.inv(m.cov_b()), dtype=np.float64), m.M))
            phi = rotation_vector(C.T @ L @ C @ m.R_b)  # the turn against the Earth, body axes
            a_b = phi / max(float(np.linalg.norm(phi)), 1e-12)
        else:
            a_b = C.T @ turn / th
        if plan.mount_sigma_rad is not None:  # about the bearing: its mount μ (fitted, one for all turns), its wobble
            Q = own_axis_turn(turn, C)
            a = rotation_vector(Q) / th
            wobble = MOUNT_WOBBLE * (plan.mount_sigma_rad if d.turn_sigma_rad is None else d.turn_sigma_rad)
            W = _axis_weight(a, d.turn_sigma_rad, _across(th, wobble))
            ties.append(Tie(np.eye(3), Q, W, None, np.eye(3) - Q))
        elif d.turn_sigma_rad is not None:
            Q = rotation_matrix(th * a_b * math.copysign(1.0, float(a_b @ (C.T @ turn))))
            ties.append(Tie(np.eye(3), Q, _axis_weight(a_b, d.turn_sigma_rad, None)))
        if not ties:
            ties.append(Tie(d.R_t, np.eye(3), zero))
        out.append(tuple(ties))
    return out


def commanded_ties(
    plan: Plan, k: int, C_prev: NDArray[np.float64], tolerance_rad: float
) -> list[tuple[Tie, NDArray[np.float64]]]:
    """The turns into dwell ``k`` a pose check accepts from the attitude ``C_prev``, each with the
    covariance of its miss (tangent, rad²): the turn as the console says it (about the tangent
    axes) and the same angle about the block's own nearest axis (both, when the plan states no
    mount: an operator may turn either way, and a block a fraction of a degree off square tells
    them apart by twice its tilt); with a stated mount, the turn about the block's own axis to the
    mount's σ. Along the axis, the dwell's resolver σ (``tolerance_rad`` when the turn is
    estimated)."""
    d = plan.dwells[k]
    turn = np.asarray(d.turn_t, float)
    th = float(np.linalg.norm(turn))
    along = tolerance_rad if d.turn_sigma_rad is None else d.turn_sigma_rad
    Q = own_axis_turn(turn, C_prev)
    a_own = rotation_vector(Q) / th
    if plan.mount_sigma_rad is not None:
        W = _axis_weight(a_own, along, _across(th, plan.mount_sigma_rad))
        return [(Tie(np.eye(3), Q, W), np.asarray(C_prev @ np.linalg.inv(W) @ C_prev.T, dtype=np.float64))]
    iso = np.eye(3) * along**2
    W_iso = np.eye(3) / along**2
    return [(Tie(d.R_t, np.eye(3), W_iso), iso), (Tie(np.eye(3), Q, W_iso), iso)]
