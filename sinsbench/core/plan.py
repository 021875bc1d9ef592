"""Pose plans (method.md §8): a countdown made of still dwells, each in its own pose.

A :class:`Plan` is a list of :class:`Dwell` s. Each dwell after the first carries the commanded
attitude change from the previous dwell as a rotation vector ``turn_t`` (rad) in the TANGENT
frame::

    C_bt_new = R(turn_t) @ C_bt_old

(:func:`~sinsbench.core.attitude.rotation_matrix`), and the 1σ of the launcher's or the table's
resolver per axis, ``turn_sigma_rad`` (rad); ``None`` there means the change is not known and the
fit estimates it. ``stages`` is how many countdown stages of the session's stage length are taken
in that pose (the first dwell also holds the alignment window).

``turn_t`` says the turn at the commanded attitudes; its σ is the resolver's, of the angle. The
turn's axis in body axes is what separates the horizontal accelerometer biases from the tilt
(method.md §8): the fit (:mod:`sinsbench.estimators.dwells`) takes it as the block's gyros measure
it through the slew, or, when the plan states the bearing's mount (``mount_sigma_rad``), as the
block's own axis to that σ. A horizontal bias ``b`` and a tilt ``b / g`` read the same in one pose;
a second pose separates them only if the turn's axis is known to better than ``b / g`` (1e-4 m/s²
is 2″). The angle's σ leaks ``Ω cos L · δα`` into the east gyro.

Built-in plans (:func:`builtin_plan`): ``still`` (one dwell), ``flip`` (180° in azimuth, two
dwells), ``six-position`` (each body axis up and down in turn, from the block's initial attitude),
``elevation`` (the reference axis raised in steps of 30°, three dwells). Plan files:
:mod:`sinsbench.files.plan_file`. No I/O here.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sinsbench.core.attitude import rotation_matrix, rotation_vector

ARCSEC = math.pi / (180.0 * 3600.0)
"""One arcsecond, rad."""

BENCH_TURN_SIGMA_RAD = 2.0 * ARCSEC
"""Default 1σ per axis of a built-in plan's turns (rad): a calibration table's 2″ (the accuracy
a tilt or rate table for INS calibration states). A launcher states its own (``turn_sigma_rad``)."""

BUILTIN_PLANS = ("still", "flip", "six-position", "elevation")
"""The names :func:`builtin_plan` knows."""

DEFAULT_STAGES = {"still": 3, "flip": 2, "six-position": 1, "elevation": 1}
"""Stages per dwell of each built-in plan (the still plan is today's 3 × 60 s countdown)."""


def _turn(turn_t: ArrayLike | None) -> NDArray[np.float64] | None:
    if turn_t is None:
        return None
    v = np.array(turn_t, dtype=float).reshape(-1)
    if v.size != 3 or not np.all(np.isfinite(v)):
        raise ValueError(f"a dwell's turn must be 3 finite numbers (a rotation vector, rad), got {turn_t!r}")
    if float(np.linalg.norm(v)) > math.pi + 1e-9:
        raise ValueError(f"a dwell's turn of {math.degrees(float(np.linalg.norm(v))):.3f}° is more than 180°")
    return v


@dataclass(frozen=True, eq=False)
class Dwell:
    """One still pose of a plan.

    Attributes:
        turn_t: commanded attitude change from the previous dwell, rotation vector in the tangent
            frame, rad (``C_bt_new = R(turn_t) @ C_bt_old``); None for the first dwell.
        turn_sigma_rad: 1σ of the resolver per axis (rad); None: the change is estimated.
        stages: countdown stages taken in this pose (of the session's stage length).
        label: a name for people ("start", "flipped", "+X up").
    """

    turn_t: NDArray[np.float64] | None
    turn_sigma_rad: float | None
    stages: int
    label: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "turn_t", _turn(self.turn_t))
        if isinstance(self.stages, bool) or not isinstance(self.stages, (int, np.integer)) or self.stages < 1:
            raise ValueError(f"dwell {self.label!r}: stages must be a whole number ≥ 1, got {self.stages!r}")
        object.__setattr__(self, "stages", int(self.stages))
        s = self.turn_sigma_rad
        if s is not None and (not math.isfinite(float(s)) or float(s) <= 0):
            raise ValueError(f"dwell {self.label!r}: turn_sigma_rad must be a positive number (rad) or None, got {s!r}")
        if s is not None:
            object.__setattr__(self, "turn_sigma_rad", float(s))

    @property
    def R_t(self) -> NDArray[np.float64]:
        """The commanded turn as a DCM in the tangent frame (identity for the first dwell)."""
        return np.eye(3) if self.turn_t is None else rotation_matrix(self.turn_t)


@dataclass(frozen=True, eq=False)
class Plan:
    """A pose plan: dwells in order.

    Attributes:
        name: the plan's name (a built-in's, or the file's ``name``).
        dwells: the dwells; the first has no turn.
        description: for people.
        mount_sigma_rad: the bearing's mount to the block, stated: every turn is about the block's
            own axis nearest the commanded one (a launcher's bearing or a table's axis the block is
            surveyed square on) to this 1σ per axis, rad; None (the default): not stated, the turn's
            axis is what the block's gyros measure through the slew.
    """

    name: str
    dwells: tuple[Dwell, ...]
    description: str = ""
    mount_sigma_rad: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "dwells", tuple(self.dwells))
        m = self.mount_sigma_rad
        if m is not None and (not math.isfinite(float(m)) or not 0 < float(m) <= math.radians(10.0)):
            raise ValueError(
                f"plan {self.name!r}: mount_sigma_rad must be more than 0 and at most 10° (rad) or None, got {m!r}"
            )
        if m is not None:
            object.__setattr__(self, "mount_sigma_rad", float(m))
        if not self.dwells:
            raise ValueError(f"plan {self.name!r} has no dwell")
        if self.dwells[0].turn_t is not None:
            raise ValueError(f"plan {self.name!r}: the first dwell has no turn (it is where the block stands)")
        for i, d in enumerate(self.dwells[1:], start=2):
            if d.turn_t is None:
                raise ValueError(f"plan {self.name!r}: dwell {i} ({d.label!r}) needs its turn from dwell {i - 1}")

    @property
    def total_stages(self) -> int:
        """Stages over all dwells."""
        return sum(d.stages for d in self.dwells)

    @property
    def poses(self) -> int:
        """Number of dwells."""
        return len(self.dwells)

    def turn_for(self, index: int) -> NDArray[np.float64]:
        """The commanded turn into dwell ``index`` (0-based), rotation vector, tangent frame, rad;
        zeros for the first dwell."""
        d = self.dwells[index]
        return np.zeros(3) if d.turn_t is None else np.array(d.turn_t)

    def attitudes(self, C_bt0: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """The commanded ``C_bt`` of every dwell from the first one's ``C_bt0``."""
        out = [np.asarray(C_bt0, dtype=float)]
        for d in self.dwells[1:]:
            out.append(d.R_t @ out[-1])
        return out

    def stage_dwell(self, stage: int) -> int:
        """The dwell (0-based) of countdown stage ``stage`` (0-based)."""
        ends = np.cumsum([d.stages for d in self.dwells])
        if not 0 <= stage < ends[-1]:
            raise IndexError(f"stage {stage} is outside the plan's {int(ends[-1])} stages")
        return int(np.searchsorted(ends, stage, side="right"))

    def seconds(self, stage_seconds: float, align_seconds: float = 0.0) -> float:
        """Still time of the plan, s: every dwell's stages plus the alignment window (slews not
        counted)."""
        return align_seconds + self.total_stages * stage_seconds


def single_pose_only(estimator: str, dwell: Dwell) -> None:
    """What a single-pose estimator does on :meth:`~sinsbench.estimators.base.Estimator.begin_dwell`:
    accept the first dwell, ValueError for any later one."""
    if dwell.turn_t is not None:
        raise ValueError(
            f"the {estimator} estimator is single-pose only: it cannot take dwell {dwell.label!r} of a pose plan "
            "(use --estimator batch, whose fit takes every dwell)"
        )


def _turn_between(C_from: NDArray[np.float64], C_to: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vector (tangent frame, rad) of ``C_to @ C_from'``."""
    return rotation_vector(C_to @ C_from.T)


def level_turn(C_bt: NDArray[np.float64], axis_b: NDArray[np.float64]) -> NDArray[np.float64]:
    """The smallest tangent-frame rotation (rotation vector, rad) that puts the body direction
    ``axis_b`` (any length: a body axis, or a measured mean specific force) up, from ``C_bt``; a
    half turn about tangent axis 1 (or 2) when it points straight down. ``R(level_turn(C, f)) @ C``
    is ``C`` levelled on the force ``f``."""
    a = np.asarray(axis_b, dtype=float)
    a_t = C_bt @ (a / np.linalg.norm(a))
    up = np.array([0.0, 0.0, 1.0])
    c = float(np.clip(a_t @ up, -1.0, 1.0))
    k = np.cross(a_t, up)
    s = float(np.linalg.norm(k))
    if s < 1e-12:
        if c > 0:
            return np.zeros(3)
        # straight down: a half turn about the horizontal axis nearest tangent axis 1
        h = np.array([1.0, 0.0, 0.0]) - a_t[0] * a_t
        if np.linalg.norm(h) < 1e-6:
            h = np.array([0.0, 1.0, 0.0])
        return math.pi * h / np.linalg.norm(h)
    return math.atan2(s, c) * k / s


def six_position_attitudes(C_bt0: NDArray[np.float64]) -> list[tuple[str, NDArray[np.float64]]]:
    """``(label, C_bt)`` of the six-position plan from ``C_bt0``: each body axis up and down in
    turn, a, −a, b, −b, c, −c with a the axis nearest up at ``C_bt0`` and b, c the next two in
    cyclic order (a half turn, then a quarter turn, …). The order matters: a, b, c, −a, −b, −c
    (quarter turns only) turns the block about one fixed direction, and a bias along the body's
    (1, 1, 1) with opposite ``S±`` errors then reads as a tilt in every pose (unobservable). When
    no body axis is within 1° of up at ``C_bt0``, the block's own pose comes first (a seventh
    dwell)."""
    C0 = np.asarray(C_bt0, dtype=float)
    up_b = C0[2]
    i = int(np.argmax(np.abs(up_b)))
    sign = 1.0 if up_b[i] > 0 else -1.0
    axes = [(i, sign), ((i + 1) % 3, 1.0), ((i + 2) % 3, 1.0)]
    order = [p for j, s in axes for p in ((j, s), (j, -s))]
    out: list[tuple[str, NDArray[np.float64]]] = []
    C = C0
    if abs(up_b[i]) < math.cos(math.radians(1.0)):
        out.append(("start", C0))
    for j, s in order:
        e = np.zeros(3)
        e[j] = s
        C = rotation_matrix(level_turn(C, e)) @ C
        out.append((f"{'+' if s > 0 else '-'}{'XYZ'[j]} up", C))
    return out


def plan_from_attitudes(
    name: str,
    poses: list[tuple[str, NDArray[np.float64]]],
    stages: int,
    turn_sigma_rad: float | None,
    description: str = "",
    mount_sigma_rad: float | None = None,
) -> Plan:
    """A plan through the given ``(label, C_bt)`` poses (the first is where the block stands)."""
    dwells = [Dwell(None, None, stages, poses[0][0])]
    for (_, Ca), (label, Cb) in itertools.pairwise(poses):
        dwells.append(Dwell(_turn_between(Ca, Cb), turn_sigma_rad, stages, label))
    return Plan(name, tuple(dwells), description, mount_sigma_rad)


def builtin_plan(
    name: str,
    C_bt0: NDArray[np.float64] | None = None,
    stages: int | None = None,
    turn_sigma_rad: float | None = BENCH_TURN_SIGMA_RAD,
    mount_sigma_rad: float | None = None,
) -> Plan:
    """A named built-in plan (:data:`BUILTIN_PLANS`) from the block's initial attitude ``C_bt0``
    (needed by ``six-position``; the others are turns in the tangent frame that do not depend on
    it). ``stages`` per dwell (default :data:`DEFAULT_STAGES`), ``turn_sigma_rad`` the 1σ per axis
    of every turn (rad; None: estimated), ``mount_sigma_rad`` the bearing's stated mount
    (:attr:`Plan.mount_sigma_rad`). ValueError for an unknown name."""
    if name not in BUILTIN_PLANS:
        raise ValueError(f"unknown plan {name!r} (built-in: {', '.join(BUILTIN_PLANS)}; or a plan file)")
    n = DEFAULT_STAGES[name] if stages is None else stages
    if name == "still":
        return Plan("still", (Dwell(None, None, n, "still"),), "one pose: today's countdown", mount_sigma_rad)
    if name == "flip":
        return Plan(
            "flip",
            (Dwell(None, None, n, "start"), Dwell(np.array([0.0, 0.0, math.pi]), turn_sigma_rad, n, "flipped 180°")),
            "two poses 180° apart in azimuth: the east gyro apart from the azimuth; the horizontal accelerometer "
            "biases too when the bearing's mount is stated (method.md §8)",
            mount_sigma_rad,
        )
    if name == "elevation":
        step = math.radians(30.0)
        # tangent axis 1 raised: a rotation about tangent axis 2 by −step (right-handed)
        return Plan(
            "elevation",
            tuple(
                [Dwell(None, None, n, "0°")]
                + [Dwell(np.array([0.0, -step, 0.0]), turn_sigma_rad, n, f"{30 * k}°") for k in (1, 2)]
            ),
            "the reference axis raised 0°, 30°, 60° (a launcher's elevation)",
            mount_sigma_rad,
        )
    if C_bt0 is None:
        raise ValueError("the six-position plan needs the block's initial attitude C_bt0")
    return plan_from_attitudes(
        "six-position",
        six_position_attitudes(C_bt0),
        n,
        turn_sigma_rad,
        "each body axis up and down in turn (±g): the ± scale factors too, with accurate turns",
        mount_sigma_rad,
    )
