"""The shape of a pre-launch countdown (alignment, stages, marks, settle) and its bounds.

:class:`Countdown` is the one description of the countdown's shape every estimator and the
session share (stages, their length, the mark interval); :func:`check_countdown` bounds a whole
session's shape for the command line.

Every length is checked before anything is opened: finite, inside its bound, and a stage a whole
number of marks (the estimators take ``round(stage / mark)`` marks, so 20 s of 6 s marks would
silently run 18 s). Messages name the command-line option, since that is where people set them.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

ALIGN_MAX_S = 3600.0
"""Longest alignment window, s (the paper's is 60 s)."""
STAGES_MAX = 10
"""Most countdown stages (the paper's is 3)."""
STAGE_MAX_S = 3600.0
"""Longest stage, s (the paper's is 60 s)."""
MARK_MIN_S = 0.01
"""Shortest mark interval, s: one sample at the slowest rate the ICD offers (100 Hz)."""
MARKS_MAX = 1000
"""Most marks in a stage (the random-walk fit holds a marks × marks covariance; the paper has 10)."""
SETTLE_MAX_S = 600.0
"""Longest still-data requirement before the alignment, s."""
SETTLE_TIMEOUT_MAX_S = 3600.0
"""Longest wait for a still block, s."""
STAMP_MAX = 2**32 - 1
"""Largest session stamp (0x2300 sub 7 is UNSIGNED32)."""


@dataclass(frozen=True)
class Countdown:
    """The countdown's shape: ``stages`` stages of ``stage_seconds`` each, the velocity and angle
    errors stored every ``mark_seconds`` (the paper's 3 × 60 s, marks every 6 s).

    Attributes:
        stages: number of stages (3).
        stage_seconds: length of a stage, s (60).
        mark_seconds: interval between marks, s (6).
    """

    stages: int = 3
    stage_seconds: float = 60.0
    mark_seconds: float = 6.0

    def __post_init__(self) -> None:
        if self.stages < 1:
            raise ValueError(f"stages must be at least 1, got {self.stages}")
        if self.mark_seconds <= 0 or self.stage_seconds < 2 * self.mark_seconds:
            raise ValueError(f"a stage of {self.stage_seconds} s needs at least two marks of {self.mark_seconds} s")

    def samples(self, dt: float) -> tuple[int, int]:
        """(samples per mark, marks per stage) at sample time ``dt`` (s)."""
        per_mark = round(self.mark_seconds / dt)
        return per_mark, round(self.stage_seconds / self.mark_seconds)

    def stage_samples(self, dt: float) -> int:
        """Samples in one stage at sample time ``dt`` (s): whole marks."""
        per_mark, marks = self.samples(dt)
        return per_mark * marks


def _finite(option: str, value: float, unit: str = "seconds") -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{option} {value!r} is not a finite number of {unit}")
    return float(value)


def _within(option: str, value: float, lo: float, hi: float, lo_open: bool = True) -> None:
    if value > hi or value < lo or (lo_open and value == lo):
        raise ValueError(f"{option} {value:g} s is outside {'(' if lo_open else '['}{lo:g}, {hi:g}] s")


def whole_marks(stage_seconds: float, mark_seconds: float) -> int:
    """The number of marks in a stage; ValueError when the stage is not a whole number of marks,
    naming the nearest valid stage lengths and mark intervals."""
    ratio = stage_seconds / mark_seconds
    n = round(ratio)
    if n >= 1 and abs(ratio - n) <= 1e-9 * ratio:
        return n
    near = sorted({max(math.floor(ratio), 1), max(math.ceil(ratio), 1)})
    stages = " or ".join(f"{k * mark_seconds:g}" for k in near)
    marks = " or ".join(f"{stage_seconds / k:.6g}" for k in near)
    raise ValueError(
        f"--stage-seconds {stage_seconds:g} is not a whole number of --mark-seconds {mark_seconds:g} marks "
        f"({ratio:.4g} marks; nothing is rounded): use --stage-seconds {stages}, or --mark-seconds {marks}"
    )


def check_countdown(
    align_seconds: float,
    stages: int,
    stage_seconds: float,
    mark_seconds: float,
    settle_seconds: float = 0.0,
    settle_timeout_s: float = 300.0,
    stamp: int | None = None,
) -> None:
    """Raise ValueError, naming the option, for a countdown shape out of bounds (module doc)."""
    align = _finite("--align-seconds", align_seconds)
    _within("--align-seconds", align, 0.0, ALIGN_MAX_S)
    if isinstance(stages, bool) or not isinstance(stages, numbers.Integral):
        raise ValueError(f"--stages {stages!r} is not a whole number")
    if not 1 <= stages <= STAGES_MAX:
        raise ValueError(f"--stages {stages} is outside [1, {STAGES_MAX}]")
    stage = _finite("--stage-seconds", stage_seconds)
    _within("--stage-seconds", stage, 0.0, STAGE_MAX_S)
    mark = _finite("--mark-seconds", mark_seconds)
    _within("--mark-seconds", mark, MARK_MIN_S, STAGE_MAX_S / 2, lo_open=False)
    if stage < 2 * mark * (1 - 1e-9):
        raise ValueError(
            f"a stage of --stage-seconds {stage:g} needs at least two marks of --mark-seconds {mark:g}: "
            f"use --stage-seconds {2 * mark:g} or more, or --mark-seconds {stage / 2:g} or less"
        )
    marks = whole_marks(stage, mark)
    if marks > MARKS_MAX:
        raise ValueError(
            f"--stage-seconds {stage:g} holds {marks} marks of --mark-seconds {mark:g}; at most {MARKS_MAX} "
            f"(a mark interval of at least {stage / MARKS_MAX:g} s)"
        )
    timeout = _finite("settle_timeout_s", settle_timeout_s)
    _within("settle_timeout_s", timeout, 0.0, SETTLE_TIMEOUT_MAX_S)
    settle = _finite("--settle-seconds", settle_seconds)
    _within("--settle-seconds", settle, 0.0, min(SETTLE_MAX_S, timeout), lo_open=False)
    if stamp is not None and (
        isinstance(stamp, bool) or not isinstance(stamp, numbers.Integral) or not 0 <= stamp <= STAMP_MAX
    ):
        raise ValueError(f"session stamp {stamp!r} is not a UNIX time in [0, {STAMP_MAX}] (0x2300 sub 7)")
