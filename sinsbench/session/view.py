"""What a console shows of a session: :class:`LiveView` (the runner updates it, a console reads
it a few times a second) and :class:`ConfirmState` (the confirmation prompt and its answer)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sinsbench.core.attitude import tangent_from_up_and_reference
from sinsbench.core.coefficients import Corrections
from sinsbench.core.observability import still_pose

DEAD_LINK_S = 0.5
"""Seconds without a sample, while the session reads the stream, before the view says the link is dead."""


def utc(stamp: int) -> str | None:
    """A UNIX time (s: a 0x2300 session stamp, a 0x2400 lab date) as ISO-8601 UTC,
    ``YYYY-MM-DDTHH:MM:SSZ``, as every command shows times; None for 0 (never set)."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(stamp)) if stamp > 0 else None


def stamp_text(stamp: int) -> str:
    """A 0x2300 session stamp (UNIX s) for a sentence: :func:`utc`, or ``none (0)`` for no stamp."""
    return utc(stamp) or "none (0)"


@dataclass
class ConfirmState:
    """What the confirmation shows, and how it ended (the console draws it; it stays on screen).

    Attributes:
        items: the review's items (what will be written, SI, per axis).
        previous: what 0x2300 held at identify: corrections, session stamp, apply flag (None: unread).
        timeout_s: seconds the prompt waits before nothing is written.
        deadline: ``time.monotonic()`` at which it gives up.
        typed: what the operator has typed so far.
        answer: ``None`` while waiting, then ``"yes"``, ``"no"``, ``"timeout"`` or ``"interrupted"``.
        scale: the ``S±`` a plan session writes into 0x2100 subs 1–6 with 0x2300 (result.json's
            ``scale_factors.terms``: previous, new, change and 1σ in ppm), None: none.
    """

    items: list[Any]
    previous: tuple[Corrections, int, int] | None
    timeout_s: float
    deadline: float
    typed: str = ""
    answer: str | None = None
    scale: list[dict[str, Any]] | None = None

    def seconds_left(self, now: float | None = None) -> float:
        return max(self.deadline - (time.monotonic() if now is None else now), 0.0)


@dataclass
class LiveView:
    """What a console shows; the runner updates it, a console reads it (a few times a second).

    ``still`` is None until a stillness check has run. ``last_data_at`` (``time.monotonic()``) and
    ``expect_data`` tell a dead link from a phase that does not read the stream. ``align_samples``
    and ``stage_samples`` give the T-minus of the whole countdown, in device time."""

    phase: str = "connect"
    message: str = ""
    stage: int = 0
    stages: int = 3
    phase_done: int = 0
    phase_total: int = 0
    rate_hz: float = 0.0
    identity: dict[str, Any] = field(default_factory=dict)
    running: Corrections | None = None
    f_sigma: np.ndarray | None = None
    g_sigma: np.ndarray | None = None
    f_observable: np.ndarray | None = None
    g_observable: np.ndarray | None = None
    samples: int = 0
    lost: int = 0
    lost_base: int = 0  # samples lost before this session's stream started
    bad_frames: int = 0
    measured_rate_hz: float = 0.0
    still: bool | None = None
    motion_events: int = 0
    restarts: int = 0
    status_word: int = 0
    fault_samples: int = 0
    heartbeat_lost: int = 0
    heartbeat_missing: bool = False
    last_data_at: float | None = None
    expect_data: bool = False
    align_samples: int = 0
    stage_samples: int = 0
    confirm: ConfirmState | None = None
    verdict: str | None = None
    reasons: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # the review's: a noise figure unsure, a bias moved, wander
    status: str | None = None
    history_predicted: dict[str, tuple[float, float]] = field(default_factory=dict)  # name → this block's trend (SI)
    temperature_c: float | None = None  # the block's latest temperature, °C (None: the link carries none yet)
    temperature_rate_c_per_min: float | None = None  # its rate over the profile's window, °C/min
    noise: list[Any] = field(default_factory=list)  # the noise table against the spec (review.NoiseRow), live
    wander_spec: str = ""  # the specified bias wander the estimator carries, µg and °/h (WanderSpec.text)

    def observe_pose(
        self, up_b: Any, reference_axis_b: Any, azimuth_rad: float | None, gyrocompassed: bool = False
    ) -> None:
        """What a still pose observes, shown before any estimate (the estimate's own observability
        replaces it; what is shown already is kept): the accelerometers along the measured up
        ``up_b`` (body axes); the gyros along every axis with a surveyed azimuth (rad, of
        ``reference_axis_b``), along north and up once gyrocompassing has found one
        (``gyrocompassed``); with no azimuth yet the gyros wait."""
        C_bt = tangent_from_up_and_reference(np.asarray(up_b, float), np.asarray(reference_axis_b, float))
        obs = still_pose(C_bt, 0.0 if azimuth_rad is None else azimuth_rad, gyrocompassed)
        if self.f_observable is None:
            self.f_observable = obs.f_observable_b
        if self.g_observable is None and azimuth_rad is not None:
            self.g_observable = obs.g_observable_b

    def noise_text(self) -> str:
        """The noise figures against the spec on one line (empty before the first reading), such as
        ``VRW 50.0 50.6 50.0 µg/√Hz (spec ≤ 75.0 µg/√Hz) pass · ARW 0.0196 0.0200 0.0203 °/√h (spec ≤
        0.0300 °/√h) pass``, each triad with its worst row's status (fail, unmeasured, unsure, pass)."""
        out = []
        order = ["fail", "unmeasured", "unsure", "pass"]
        for kind in ("VRW", "ARW"):
            rows = [r for r in self.noise if r.name.startswith(kind)]
            if not rows:
                continue
            d = 1 if kind == "VRW" else 4
            worst = min((r.status for r in rows), key=order.index)
            values = " ".join(f"{r.value:.{d}f}" for r in rows)
            out.append(f"{kind} {values} {rows[0].unit} (spec ≤ {rows[0].spec:.{d}f} {rows[0].unit}) {worst}")
        return " · ".join(out)
    plan: str = ""  # the pose plan's name ("" : one pose)
    dwell: int = 0  # the plan's pose under way (1-based; 0: none yet)
    dwells: int = 0  # the plan's poses
    pose: str = ""  # what the operator is told to turn for the next pose
    plan_preview: list[str] = field(default_factory=list)  # what the plan makes observable, its time (lines)

    @property
    def seconds_left(self) -> float:
        """Device seconds left in the current phase."""
        return max(self.phase_total - self.phase_done, 0) / self.rate_hz if self.rate_hz else 0.0

    @property
    def t_minus_s(self) -> float | None:
        """Device seconds to the end of the countdown (settle counted at its shortest), 0 after
        it, None before the stream or when the plan is not known yet."""
        if not self.rate_hz or not self.stage_samples:
            return None
        left = max(self.phase_total - self.phase_done, 0)
        to_run = self.stages - max(self.stage - 1, 0)  # after a bump, stage k is run again
        if self.phase == "settle":
            after = self.align_samples + to_run * self.stage_samples
        elif self.phase == "align":
            after = to_run * self.stage_samples
        elif self.phase.startswith("stage"):
            after = max(self.stages - self.stage, 0) * self.stage_samples
        elif self.phase == "turn":  # a plan's slew: its length is the table's, the stages left are known
            after = max(self.stages - self.stage, 0) * self.stage_samples
        elif self.phase in ("review", "confirm", "write", "fold", "done"):
            return 0.0
        else:
            return None
        return (left + after) / self.rate_hz

    @property
    def session_lost(self) -> int:
        """Samples lost since this session's stream started."""
        return max(self.lost - self.lost_base, 0)

    def no_data_s(self, now: float | None = None) -> float:
        """Seconds since the last sample while the session expects samples (0: data flowing)."""
        if not self.expect_data or self.last_data_at is None:
            return 0.0
        return max((time.monotonic() if now is None else now) - self.last_data_at, 0.0)

    def trouble(self, now: float | None = None) -> list[str]:
        """What is wrong right now, in plain words (empty: nothing)."""
        out = []
        dead = self.no_data_s(now)
        if dead > DEAD_LINK_S:
            out.append(f"no data for {dead:.1f} s")
        if self.session_lost:
            out.append(f"{self.session_lost} samples lost")
        if self.fault_samples:
            out.append(f"{self.fault_samples} samples with a fault status bit")
        if self.heartbeat_missing:
            out.append("CAN heartbeat missing")
        elif self.heartbeat_lost:
            out.append(f"CAN heartbeat lost {self.heartbeat_lost} times")
        if self.still is False and self.phase != "turn":  # a plan's slew is expected motion, not trouble
            out.append("the block is moving")
        return out
