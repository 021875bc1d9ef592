"""The go/no-go limits of a session (SI): what :func:`sinsbench.session.review.review` checks an
estimate against and how the session treats motion. A device profile's ``[review]`` section
sets them (:func:`sinsbench.files.device_profile.load_profile` builds this type and checks each
value against its floor)."""

from __future__ import annotations

from dataclasses import dataclass

from sinsbench.core.motion import StillLimits
from sinsbench.core.units import DEG, DEG_PER_H, MG, UG


@dataclass(frozen=True)
class ReviewLimits:
    """The go/no-go limits of a session, SI. The defaults are the shipped SINS-R1 profile's
    ``[review]``: what a profile without a ``[review]`` section (or without one of its keys) gets.

    Attributes:
        f_limit, g_limit: largest |f_b| (m/s²) and |g_b| (rad/s) accepted, per axis.
        f_sigma_max, g_sigma_max: largest 1σ of an observable correction, m/s² and rad/s.
        max_lost_samples: samples lost during alignment and stages before it is a no-go.
        on_motion: ``"restart"`` the stage or ``"abort"`` the session on motion.
        max_restarts: stage restarts allowed before the session aborts.
        motion_accel: mean specific-force deviation over a ``motion_window_s`` window that counts
            as motion, m/s² (:mod:`sinsbench.core.motion`).
        motion_rate: a slew: the settle's least-squares rate off the Earth rate's magnitude, rad/s.
        motion_scatter: specific-force standard deviation within 1 s that counts as motion (a
            jolt), m/s².
        motion_angle: a net turn: the window's mean attitude (from the gyros) off the line of the
            attitude before it, rad; zero-mean sway leaves at most 0.22 of its amplitude in it.
        motion_window_s: the sliding window of the mean-force and net-turn tests, s (long against
            sway periods).
        gyro_prior: prior 1σ of each gyro correction without a history, rad/s: what the block may
            have drifted by since the lab (the batch fit's gyro prior and, gyrocompassing, the east
            gyro's, which sets the azimuth sigma); a block with a history gets its history's.
    """

    f_limit: float = 1.0 * MG
    g_limit: float = 10.0 * DEG_PER_H
    f_sigma_max: float = 30.0 * UG
    g_sigma_max: float = 1.0 * DEG_PER_H
    max_lost_samples: int = 0
    on_motion: str = "restart"
    max_restarts: int = 3
    motion_accel: float = 2.0 * MG
    motion_rate: float = 0.005 * DEG
    motion_scatter: float = 0.5
    motion_angle: float = 0.025 * DEG
    motion_window_s: float = 10.0
    gyro_prior: float = 10.0 * DEG_PER_H

    @property
    def still(self) -> StillLimits:
        """The motion limits as the detector takes them."""
        return StillLimits(
            self.motion_accel, self.motion_angle, self.motion_rate, self.motion_scatter, self.motion_window_s
        )


@dataclass(frozen=True)
class HistoryLimits:
    """What the fleet history checks in a session's review (``[history]``; sinsbench/history/check.py).

    Attributes:
        jump_sigma: a new estimate more than this many σ from the block's trend is a jump.
        on_jump: ``"no-go"`` (nothing is written) or ``"warn"`` (said, and the review stands).
        min_sessions: earlier trusted sessions of the block needed before it checks.
        due_days: a trend that leaves the review's limits within this many days says the block
            is due for lab calibration (a warning only).
        accel_turn_on, gyro_turn_on: the block's turn-on repeatability, 1σ per axis, m/s² and rad/s:
            the scatter between power-ups its spec allows beside its wander (sinsbench/history/wander.py).
        wander_alpha: the false-alarm rate of the history's test of a wander beyond the spec.
        at_spec: the fleet prior's share of blocks at their wander spec (the rest wander beyond
            it): what the σ a history hands a next session rests on.
    """

    jump_sigma: float = 5.0
    on_jump: str = "no-go"
    min_sessions: int = 3
    due_days: float = 180.0
    accel_turn_on: float = 30.0 * UG
    gyro_turn_on: float = 0.2 * DEG_PER_H
    wander_alpha: float = 0.05
    at_spec: float = 0.5


@dataclass(frozen=True)
class TemperatureLimits:
    """The block's temperature in a session (``[temperature]`` of the device profile).

    Attributes:
        lab_c: the temperature of the lab calibration (T_lab), °C: the session reports |T − T_lab|.
        max_rate: the warm-up is over when |dT/dt| over ``window_s`` is at most this, °C/s (the
            profile gives °C/min).
        window_s: the span of block time the rate is fitted over, s.
        timeout_s: block seconds a still block may take to warm up before the session aborts.
    """

    lab_c: float = 25.0
    max_rate: float = 0.1 / 60.0
    window_s: float = 20.0
    timeout_s: float = 1800.0
