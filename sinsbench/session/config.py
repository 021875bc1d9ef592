"""How a session runs: :class:`SessionConfig`, the countdown's shape, the pose plan, what is written
and whether the operator is asked, checked when it is made (the bounds are
:func:`sinsbench.core.countdown.check_countdown`'s)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from sinsbench.core.alignment import GyroPrior
from sinsbench.core.countdown import Countdown, check_countdown
from sinsbench.estimators import ESTIMATORS, check_session_length

__all__ = ["SessionConfig"]


@dataclass(frozen=True)
class SessionConfig:
    """How the session runs.

    Attributes:
        align_seconds: alignment window, s (device time).
        stages, stage_seconds, mark_seconds: the countdown (3 × 60 s, marks every 6 s).
        settle_seconds: still data needed before the alignment starts, s.
        settle_timeout_s: device seconds to wait for a still block before giving up.
        estimator: ``"batch"`` (the default) or ``"paper"`` (:mod:`sinsbench.estimators`).
        write_unobservable: write what the fit gave for unobservable corrections instead of 0.
        fold: fold the corrections into the lab biases and store them (needs pre-operational).
        yes: do not ask for confirmation before writing.
        run_to_end: run the countdown to its end even when a NO-GO is already certain (lost
            samples beyond the limit, a fault sample); by default such a session ends at once.
        stamp: session stamp written to 0x2300 sub 7 (UNIX time; default: now).
        plan: a pose plan, a built-in's name (``flip``, ``six-position``, ...) or a plan file
            (:mod:`sinsbench.core.plan`); None: today's one pose. Resolved on the first still
            window (the six-position plan's turns depend on the block's attitude).
        plan_stages: stages per dwell of a built-in plan (None: the plan's own).
        slew_rate_rad_s: the cruise rate a turntable is commanded to turn at between poses, rad/s.
        write_scale: after a plan that observed the accelerometers' ``S±`` (the six-position
            plan), write them into 0x2100 subs 1–6 with 0x2300, verified, not stored (``f_b`` is
            then the bias alone); False: 0x2300 only, the scale errors folded into ``f_b`` at the
            launch pose.
        gyro_prior: the batch fit's gyro prior (:func:`sinsbench.estimators.make_estimator`): the
            profile's 1σ (rad/s, ``[review] gyro_prior_deg_h``) or what the block's history knows
            (:class:`~sinsbench.core.alignment.GyroPrior`, handed in by the command); None: the
            estimator's default. Kept in the record, so a replay runs with the same.
    """

    align_seconds: float = 60.0
    stages: int = 3
    stage_seconds: float = 60.0
    mark_seconds: float = 6.0
    settle_seconds: float = 5.0
    settle_timeout_s: float = 300.0
    estimator: str = "batch"
    write_unobservable: bool = False
    fold: bool = False
    yes: bool = False
    run_to_end: bool = False
    stamp: int | None = None
    plan: str | None = None
    plan_stages: int | None = None
    slew_rate_rad_s: float = math.radians(3.0)
    write_scale: bool = True
    gyro_prior: float | GyroPrior | None = None

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {self.estimator!r} (available: {', '.join(ESTIMATORS)})")
        # too short to measure its noise first (it names the shortest session), then the bounds
        check_session_length(self.estimator, self.align_seconds, self.stages, self.stage_seconds, self.mark_seconds)
        check_countdown(  # finite, bounded, whole marks (sinsbench.core.countdown)
            self.align_seconds,
            self.stages,
            self.stage_seconds,
            self.mark_seconds,
            self.settle_seconds,
            self.settle_timeout_s,
            self.stamp,
        )
        Countdown(self.stages, self.stage_seconds, self.mark_seconds)  # validates the stage shape
        if not (math.isfinite(self.slew_rate_rad_s) and self.slew_rate_rad_s > 0):
            raise ValueError(f"the slew rate must be a positive number of rad/s, got {self.slew_rate_rad_s!r}")
        if isinstance(self.gyro_prior, float | int) and not (math.isfinite(self.gyro_prior) and self.gyro_prior > 0):
            raise ValueError(f"the gyro prior must be a positive number of rad/s, got {self.gyro_prior!r}")
        if self.plan_stages is not None and not 1 <= self.plan_stages <= 10:
            raise ValueError(f"stages per pose must be 1..10, got {self.plan_stages!r}")

    @property
    def countdown(self) -> Countdown:
        """The countdown's shape the estimator runs."""
        return Countdown(self.stages, self.stage_seconds, self.mark_seconds)
