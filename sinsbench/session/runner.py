"""The pre-launch session: connect, identify, settle, align, count down, review, write back, verify.

This module is the phase sequence (:class:`Session`); the other parts of a session live beside it:
:mod:`.stream` reads the stream and checks it as it comes, :mod:`.view` is what a console shows,
:mod:`.review` the go/no-go, :mod:`.writeback` the verified write with its rollback,
:mod:`.records` the record folder, :mod:`.result` the typed result (the schema of ``result.json``)
and :mod:`.outcomes` how a session ends early.

Timing is in device samples, never wall-clock time: a block that streams faster than real time
(the virtual one) is handled exactly like one that does not. The runner reads the stream through
any :class:`sinsbench.link.BlockLink`, keeps the live state in :attr:`Session.view` for a console,
reports every step as an event, writes the record as it goes, and always ends with a result
whose ``status`` is ``written``, ``no-go``, ``aborted``, ``link-error`` or ``unverified`` (the
write-back and its rollback could not be verified: the block applies nothing, or its state is
unknown). Nothing is written to the block before a GO and a confirmation (asked while the stream
is still read, with a timeout); a write that cannot be verified is rolled back. A NO-GO that is
already certain (lost samples, a fault sample) ends the countdown early, and a pose the site
cannot describe is refused in the first seconds of the settle.

With a pose plan (``SessionConfig.plan``, issue 13) the countdown runs each pose's stages in turn:
between them the operator is told the next pose, a :class:`~sinsbench.turntable.Turntable` (if
any) drives it, the slew is read as expected motion, and the turn the block's own gyros measured
is checked against the plan before the next pose's stages (:mod:`sinsbench.session.poses`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sinsbench import __version__
from sinsbench.core.alignment import Alignment
from sinsbench.core.attitude import axis_name, tangent_from_up_and_reference
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.countdown import Countdown, check_countdown
from sinsbench.core.earth import W_IE
from sinsbench.core.motion import MotionMonitor, check_motion
from sinsbench.core.site import Site
from sinsbench.core.units import DEG_PER_H, MG, PPM
from sinsbench.estimators import ESTIMATORS, check_session_length, make_estimator
from sinsbench.estimators.base import Estimate, Estimator, StageResult
from sinsbench.estimators.dwells import PlanEstimate, PoseNotReachedError, describe_plan, plan_information
from sinsbench.files.device_profile import DeviceProfile
from sinsbench.link import BlockLink, LinkError
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.samples import STATUS_SPIN_MOTOR, STATUS_WARM_UP, SampleBatch
from sinsbench.session.identity import WrongDeviceError, check_identity, check_mapping, probe_layout, read_identity
from sinsbench.session.outcomes import CertainNoGo, Motion, SessionAborted
from sinsbench.session.poses import (
    TurnCheck,
    check_turn,
    integrate_turn,
    measurement_sigma_t,
    resolve_plan,
    turn_text,
)
from sinsbench.session.records import RecordWriter, session_meta
from sinsbench.session.result import (
    STATUS_ABORTED,
    STATUS_LINK_ERROR,
    STATUS_NO_GO,
    STATUS_UNVERIFIED,
    LinkCounts,
    ReviewSummary,
    SessionResult,
    TemperatureResult,
    Windows,
    WrittenResult,
    write_status,
)
from sinsbench.session.review import NoiseMonitor, Review, review, wander_beyond_dict, wander_warnings
from sinsbench.session.stream import StreamReader, window
from sinsbench.session.view import DEAD_LINK_S, ConfirmState, LiveView
from sinsbench.session.writeback import (
    ScaleWrite,
    WriteOutcome,
    fold_corrections,
    put_back_corrections,
    wait_for_block,
    write_corrections,
)
from sinsbench.turntable import Turntable

if TYPE_CHECKING:
    from sinsbench.core.plan import Dwell, Plan

__all__ = ["DEAD_LINK_S", "ConfirmState", "LiveView", "Session", "SessionAborted", "SessionConfig"]

GRAVITY_MARGIN = 1.0 * MG
"""How far |f| of a still block may differ from the site's gravity beyond the profile's f_b limit,
m/s² (noise, scale-factor errors): more is a wrong site (latitude, height, gravity) or a block whose
vertical correction would exceed its limit anyway."""
TURN_SHOWN_SHARE = 0.5
"""Share of a plan's commanded turn the stream must show turning (rad swept in the pieces read as
turning) before the slew counts as seen."""


@dataclass(frozen=True)
class SettleNoise:
    """White-noise densities measured on a settle window (what the plan preview needs): velocity
    random walk ``accel_vrw`` m/s/√s and angle random walk ``gyro_arw`` rad/√s."""

    accel_vrw: float
    gyro_arw: float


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
        if self.plan_stages is not None and not 1 <= self.plan_stages <= 10:
            raise ValueError(f"stages per pose must be 1..10, got {self.plan_stages!r}")

    @property
    def countdown(self) -> Countdown:
        """The countdown's shape the estimator runs."""
        return Countdown(self.stages, self.stage_seconds, self.mark_seconds)


def _temperature_sum(b: SampleBatch) -> tuple[float, int]:
    """The sum (°C) and the count of the batch's temperatures the link carried."""
    ok = np.isfinite(b.temperature_c)
    return float(b.temperature_c[ok].sum()), int(ok.sum())


class Session:
    """One pre-launch session on an open link.

    Args:
        link: an open :class:`sinsbench.link.BlockLink`.
        profile: the device profile (identity to expect, review limits).
        site: the launch site.
        config: how to run.
        record: where the record goes (None: no record).
        on_event: called with every event (a dict); for JSON lines or a console log.
        confirm: asked before writing unless ``config.yes``, in a thread while the session goes on
            reading the stream; returns True to write; may raise SessionAborted with the reason
            it cannot ask. No answer within the profile's ``confirm_timeout_s`` is a no.
        link_info: how the link was opened, for the record (kind, port or interface/channel).
        history_check: given the block's identity, the estimate and the review, returns the
            review as the block's history sees it (sinsbench/history: a jump may make it NO-GO);
            called after the review, before the confirmation.
        turntable: what turns the block between the poses of ``config.plan``
            (:class:`sinsbench.turntable.Turntable`); None: the operator turns it, told by the
            console, and the session waits for the turn and the stillness after it.
    """

    def __init__(
        self,
        link: BlockLink,
        profile: DeviceProfile,
        site: Site,
        config: SessionConfig | None = None,
        record: RecordWriter | None = None,
        on_event: Callable[[dict[str, Any]], None] | None = None,
        confirm: Callable[[Review], bool] | None = None,
        link_info: dict[str, Any] | None = None,
        history_check: Callable[[dict[str, Any], Estimate, Review], Review] | None = None,
        turntable: Turntable | None = None,
    ) -> None:
        self.link = link
        self.profile = profile
        self.site = site
        self.config = config or SessionConfig()
        self.record = record
        self.on_event = on_event
        self.confirm = confirm
        self.link_info = link_info or {}
        self.history_check = history_check
        self._abort = threading.Event()
        self._t0 = time.monotonic()
        self.stream = StreamReader(
            link, LiveView(stages=self.config.stages), profile.review, self._event, self._abort, record,
            self.config.run_to_end,
        )
        self.windows = Windows()  # the stream windows the estimate used
        self.lab: CoefficientSet | None = None
        self.previous: tuple[Corrections, int, int] | None = None
        self.estimate: Estimate | None = None
        self.verdict: Review | None = None
        self.outcome: WriteOutcome | None = None
        self.dt = 0.0
        self.wrong_device = False
        self.confirm_cancel = threading.Event()  # set when the confirmation stops waiting (a console's cue)
        self._still: MotionMonitor | None = None  # the stillness of the stages, from the alignment on
        self._no_temperature_said = False
        self._warm_rate: float | None = None  # °C/s when the warm-up was judged over
        self._t_align = (0.0, 0)  # temperature sum (°C) and count over the alignment used
        self._t_stages: list[tuple[float, int]] = []  # ... over each stage used
        self._t_end: float | None = None  # the last temperature of the countdown's data, °C
        self.noise: NoiseMonitor | None = None  # the session's own noise, measured (the noise gate)
        self.noise_warnings: list[str] = []
        self.turntable = turntable
        self.plan: Plan | None = None  # the pose plan, once resolved on the first still window
        self.turns: list[TurnCheck] = []  # each later pose's measured turn against the plan's
        self._still_f_b: np.ndarray | None = None  # mean specific force of the last settle window, m/s²
        self._still_noise = (0.0, 0.0)  # the last settle window's increment scatter per sample: m/s, rad
        self._motion_ref: tuple[np.ndarray, np.ndarray] | None = None  # a later pose's still f_b, w_b
        self.scale: ScaleWrite | None = None  # the S± a plan session writes into 0x2100 (subs 1–6)

    @property
    def view(self) -> LiveView:
        """The live state a console shows (the stream reader keeps its link health current)."""
        return self.stream.view

    @view.setter
    def view(self, v: LiveView) -> None:
        self.stream.view = v

    # --- plumbing --------------------------------------------------------------------------
    def abort(self) -> None:
        """Ask the session to stop at the next sample batch (from another thread); writes nothing."""
        self._abort.set()

    def _event(self, kind: str, **data: Any) -> None:
        ev = {"event": kind, "t_s": round(time.monotonic() - self._t0, 3), **data}
        if self.record is not None:
            self.record.event(ev)
        if self.on_event is not None:
            self.on_event(ev)

    def _phase(self, name: str, message: str, total: int = 0) -> None:
        v = self.view
        v.phase, v.message, v.phase_total, v.phase_done = name, message, total, 0
        self._event("phase", phase=name, message=message, samples=total)

    # --- phases ----------------------------------------------------------------------------
    def _identify(self) -> None:
        self._phase("identify", "reading the block's identity and coefficient set")
        p = self.profile
        can = self.link.has_pdo_mapping
        mapping = None
        try:  # by what the ICD fixes: name, LSBs, the objects and (CANopen) the TPDO mapping
            ident = read_identity(self.link.identity)
            check_identity(ident, p)
            probe_layout(self.link.read, can, self.link.od)
            if can:
                mapping = self.link.read_mapping()
                check_mapping(mapping, self.link.od)
        except WrongDeviceError:
            self.wrong_device = True
            raise
        self.view.identity = asdict(ident)
        self.view.rate_hz = float(ident.rate_hz)
        self.view.wander_spec = self.profile.noise.wander.text()
        self.dt = self.stream.dt = 1.0 / ident.rate_hz
        self.lab = self.stream.lab = self.link.read_coefficients()
        if self.lab.crc32() != ident.coefficient_crc:
            self._event(
                "warning",
                message=f"the coefficients read (CRC 0x{self.lab.crc32():08X}) are not the "
                f"stored set (0x{ident.coefficient_crc:08X}): RAM was changed since the last store",
            )
        self.previous = self.link.read_corrections()
        if mapping is not None:
            self.link.read_layout(mapping)  # CANopen: the TPDO mapping checked above, before the stream starts
        if self.record is not None:
            self.record.meta(
                session_meta(
                    __version__,
                    self.link_info,
                    p.path,
                    self.site,
                    asdict(self.config),
                    asdict(ident),
                    [q.to_dict() for q in self.link.layout],
                    self.profile.noise.wander.to_dict(),
                )
            )
            self.record.coefficients("before", self.lab, *self.previous)
        self._event("identity", **asdict(ident))

    def _settle(self) -> None:
        """Wait for the spin motor, warm-up and a still block, then check the pose against the
        site on that first still window (:meth:`_check_pose`), before any alignment. The timer
        counts the still, ready samples gathered so far: it only goes back to 0 when the block
        moves or is not ready, and says so."""
        cfg = self.config
        self.view.align_samples = round(cfg.align_seconds * self.view.rate_hz)  # for the T-minus
        self.view.stage_samples = cfg.countdown.stage_samples(self.dt)
        # "still" only after a real check: two of the detector's windows, long against sway periods
        settle_s = max(self.config.settle_seconds, 2 * self.profile.review.motion_window_s)
        need = max(round(settle_s * self.view.rate_hz), 1)
        self._phase("settle", "waiting for the gyros to spin up and the block to be still", need)
        limits = self.profile.review
        waited = 0
        warming = 0  # still, ready samples spent waiting for the warm-up
        window: list[SampleBatch] = []
        live = {"base": 0, "got": 0, "ready": True}
        busy = STATUS_SPIN_MOTOR | STATUS_WARM_UP

        def progress(piece: SampleBatch) -> None:
            live["got"] += len(piece)
            if np.any(piece.status & busy):
                live["ready"] = False
            self.view.phase_done = min(live["base"] + live["got"], need) if live["ready"] else 0

        while True:
            b, _ = self.stream.take(max(round(self.view.rate_hz), 1), progress, progress=False)
            waited += len(b)
            ready = not np.any(b.status & busy)
            if not ready:
                self.view.message = "waiting for the gyros to spin up and the block to warm up"
            window = [*window, b] if ready else []
            data = SampleBatch.concat(window)
            if len(data) >= need:
                DV, DTH = self.stream.compensated(data[-need:])
                f_ref = DV.mean(0) / self.dt
                m = check_motion(DV, DTH, self.dt, limits.still, w_earth=W_IE)  # |Earth rate|: any azimuth
                self.view.still = not m.moving
                if not m.moving:
                    if self._warm(warming):
                        self._check_pose(f_ref)
                        self._still_f_b = f_ref
                        self._still_noise = (float(np.std(DV, 0).mean()), float(np.std(DTH, 0).mean()))
                        return
                    window = [data[-need:]]  # still: the wait is the warm-up's, not the settle's
                    warming += len(b)
                    waited -= len(b)
                else:
                    window = []
                    self.view.message = f"the block is moving ({m.reason}): waiting for it to be still"
            live["base"], live["got"], live["ready"] = min(sum(len(w) for w in window), need), 0, True
            self.view.phase_done = live["base"]
            if waited * self.dt > self.config.settle_timeout_s:
                raise SessionAborted(f"the block was not still and ready within {self.config.settle_timeout_s:g} s")

    def _warm(self, warming: int) -> bool:
        """Whether the block's temperature has settled: |dT/dt| over the profile's window at most its
        ``temperature.max_rate_c_per_min`` (True, said once, when the link carries no temperature).
        ``warming``: still samples spent waiting for it so far; past the profile's
        ``warm_up_timeout_s`` the session aborts naming the rate. On the way: the view's message and
        a ``warm-up`` event every 10 s of waiting; at the end a ``temperature`` event with |T − T_lab|."""
        tl = self.profile.temperature
        track = self.stream.temperature
        if track.last_c is None:
            if not self._no_temperature_said:
                self._no_temperature_said = True
                self._event("warning", message="the link carries no temperature: the warm-up is not checked")
            return True
        rate = track.rate(tl.window_s)
        v = self.view
        v.temperature_rate_c_per_min = None if rate is None else rate * 60.0
        waited_s = warming * self.dt
        if rate is not None and abs(rate) <= tl.max_rate:
            t = track.last_c
            self._event(
                "temperature",
                temperature_c=t,
                rate_c_per_min=rate * 60.0,
                lab_c=tl.lab_c,
                from_lab_c=abs(t - tl.lab_c),
                waited_s=waited_s,
            )
            self._warm_rate = rate
            return True
        shown = "measuring" if rate is None else f"{rate * 60.0:+.3f} °C/min"
        v.message = (
            f"waiting for the block to warm up: dT/dt {shown} (at most ±{tl.max_rate * 60.0:g} °C/min), "
            f"T {track.last_c:.2f} °C, {waited_s:.0f} of {tl.timeout_s:g} s"
        )
        if rate is not None and int(waited_s // 10) != int((waited_s - self.dt * self.view.rate_hz) // 10):
            self._event("warm-up", temperature_c=track.last_c, rate_c_per_min=rate * 60.0, waited_s=waited_s)
        if waited_s > tl.timeout_s:
            raise SessionAborted(
                f"the block did not warm up within {tl.timeout_s:g} s: its temperature still changes by "
                f"{shown} over {tl.window_s:g} s (at most ±{tl.max_rate * 60.0:g} °C/min, the profile's "
                "temperature.max_rate_c_per_min)"
            )
        return False

    def _check_pose(self, f_b: np.ndarray) -> None:
        """Refuse a pose the site cannot describe, from the mean specific force ``f_b`` (m/s², body
        axes) of the first still window: gravity's magnitude off the site's by more than the
        profile's f_b limit + :data:`GRAVITY_MARGIN` (a wrong latitude, height or gravity), or an
        azimuth reference axis within 5° of the vertical (its azimuth is undefined)."""
        g_meas = float(np.linalg.norm(f_b))
        up_b = f_b / g_meas
        ref = np.asarray(self.site.reference_axis_b, dtype=float)
        ref_up_deg = float(np.degrees(np.arccos(np.clip(abs(np.dot(ref / np.linalg.norm(ref), up_b)), 0.0, 1.0))))
        tol = self.profile.review.f_limit + GRAVITY_MARGIN
        self._event(
            "pose",
            up_b=up_b,
            gravity_measured_m_s2=g_meas,
            gravity_site_m_s2=self.site.g,
            reference_axis_b=ref,
            reference_axis_from_vertical_deg=ref_up_deg,
        )
        if abs(g_meas - self.site.g) > tol:
            raise SessionAborted(
                f"the block measures gravity {g_meas:.5f} m/s², the site's is {self.site.g:.5f} m/s² "
                f"({(g_meas - self.site.g) / MG:+.2f} mg; at most ±{tol / MG:.1f} mg accepted): check the site's "
                "latitude, height and gravity (or the block's calibration)"
            )
        try:
            tangent_from_up_and_reference(up_b, ref)
        except ValueError:
            raise SessionAborted(
                f"the azimuth reference axis {axis_name(ref)} is {ref_up_deg:.1f}° from the vertical in this pose "
                f"(up is {axis_name(np.round(up_b, 3))} in body axes), so it has no azimuth: name a horizontal "
                "body axis (--azimuth-axis, or the site file's reference_axis)"
            ) from None

    def _align(self, est: Estimator) -> Alignment:
        n = round(self.config.align_seconds * self.view.rate_hz)
        self._phase("align", f"coarse alignment on {self.config.align_seconds:g} s of still data", n)

        def check(piece: SampleBatch) -> None:
            self.stream.count_faults(piece)
            self._noise_feed(piece, 0, hold=True)  # counted once the motion check has passed it

        b, start = self.stream.take(n, check)
        dv, dth = self.stream.raw(b)
        DV, DTH = self.stream.compensated(b)
        lim = self.profile.review
        m = check_motion(DV, DTH, self.dt, lim.still)
        if m.moving:
            raise Motion(f"motion during the alignment (at {m.first_window} s: {m.reason})")
        self._noise_release()
        al = est.align(dv, dth, b.temperature_c)
        self._keep_temperature(b)
        self._t_align, self._t_stages = _temperature_sum(b), []
        # the stages are judged against the alignment, whose attitude history the net-turn test continues
        self._still = MotionMonitor(self.dt, al.specific_force_b, al.angular_rate_b, lim.still)
        self._still.seed(DV, DTH)
        self.windows.align.append(window(b, start))
        self._event(
            "aligned",
            method=al.method,
            azimuth_deg=float(np.degrees(al.azimuth_rad)),
            azimuth_sigma_deg=float(np.degrees(al.azimuth_sigma_rad)),
            tilt_sigma_deg=float(np.degrees(al.tilt_sigma_rad)),
        )
        return al

    def _stage(self, est: Estimator, k: int) -> StageResult:
        n = est.stage_samples()
        self.view.stage = k
        self._phase(f"stage {k}", f"countdown stage {k} of {self.view.stages}", n)
        al = est.alignment
        assert al is not None
        # the stage's raw increments so far, filled as they come: a preview sees views, not copies
        buf_dv, buf_dth, buf_t = np.empty((n, 3)), np.empty((n, 3)), np.empty(n)
        last_preview, got = [0], [0]
        monitor = self._still
        assert monitor is not None

        def check(b: SampleBatch) -> None:
            self.stream.count_faults(b)
            m = monitor.feed(*self.stream.compensated(b))
            self.view.still = not m.moving
            if m.moving:
                raise Motion(f"motion in stage {k}: {m.reason}")
            a, done = got[0], got[0] + len(b)
            buf_dv[a:done], buf_dth[a:done] = self.stream.raw(b)
            buf_t[a:done] = b.temperature_c
            got[0] = done
            self._noise_feed(b, k)
            if done - last_preview[0] >= self.view.rate_hz * self.config.mark_seconds:
                last_preview[0] = done
                pv = est.preview(buf_dv[:done], buf_dth[:done], buf_t[:done])
                if pv is not None:
                    self._show(pv.cumulative, pv.f_sigma_b, pv.g_sigma_b)

        b, start = self.stream.take(n, check)
        self._noise_release()
        result = est.run_stage(*self.stream.raw(b), b.temperature_c)
        self._keep_temperature(b)
        self.windows.stages.append(window(b, start, align=len(self.windows.align) - 1))
        self._t_stages.append(_temperature_sum(b))
        t_ok = b.temperature_c[np.isfinite(b.temperature_c)]
        self._t_end = float(t_ok[-1]) if t_ok.size else self._t_end
        t_stage = self._t_stages[-1]
        self._show(result.cumulative, result.f_sigma_b, result.g_sigma_b)
        self._event(
            "stage",
            index=k,
            f_b_m_s2=result.cumulative.f_b,
            g_b_rad_s=result.cumulative.g_b,
            f_sigma_m_s2=result.f_sigma_b,
            g_sigma_rad_s=result.g_sigma_b,
            coupling_g_t_rad_s=None if result.fit is None else result.fit.coupling_g_t,
            temperature_mean_c=t_stage[0] / t_stage[1] if t_stage[1] else None,
            temperature_end_c=self._t_end,
        )
        return result

    def _keep_temperature(self, b: SampleBatch) -> None:
        """Keep in the record the temperatures the estimator was given with a window, where the
        capture does not carry them (CANopen: 0x2011 polled and held by the link, not in the PDOs),
        so a replay gives the estimator the same (:func:`sinsbench.session.replay.replay`)."""
        rec = self.record
        if rec is not None and rec.capture_path is not None and rec.capture_path.suffix != ".bin":
            rec.temperature(b.seq, b.time_us, b.temperature_c)

    def _show(self, c: Corrections, fs: np.ndarray, gs: np.ndarray) -> None:
        v = self.view
        v.running, v.f_sigma, v.g_sigma = c, fs, gs

    def _countdown(self) -> Estimate:
        assert self.lab is not None
        cfg = self.config
        if cfg.plan is not None:
            return self._plan_countdown()
        ident = self.view.identity
        est = make_estimator(
            cfg.estimator, self.lab, self.site, self.dt, cfg.countdown, (ident["dv_lsb"], ident["dth_lsb"]),
            wander=self.profile.noise.wander,
        )
        k = 1
        need_align = True
        self.noise = NoiseMonitor(self.dt, self.profile.noise)
        self.stream.watch()  # a restart from here on ends the session
        while k <= cfg.stages:
            try:
                if need_align:
                    self._settle()
                    self._align(est)
                    need_align = False
                self._stage(est, k)
                k += 1
            except Motion as m:
                self._restart_after(m)
                need_align = True  # the block may have turned: settle and align again, then redo the stage
        return self._finish(est)

    def _restart_after(self, m: Motion) -> None:
        """Motion in a still run: said, then a restart (settle and align again) or, when the
        profile says abort or its restarts are spent, :class:`SessionAborted`."""
        lim = self.profile.review
        self.view.motion_events += 1
        self._event("motion", message=str(m), policy=lim.on_motion)
        if lim.on_motion == "abort" or self.view.restarts >= lim.max_restarts:
            why = (
                "the profile says abort on motion"
                if lim.on_motion == "abort"
                else f"{lim.max_restarts} restarts already"
            )
            raise SessionAborted(f"{m}; {why}") from None
        self.view.restarts += 1
        self.stream.drop_pending()
        if self.noise is not None:
            self.noise.reset()  # a new still run: its noise and stages are measured afresh

    def _finish(self, est: Estimator) -> Estimate:
        """The estimator's result, its observable directions shown."""
        est_result = est.result()
        obs = est_result.observability
        self.view.f_observable, self.view.g_observable = obs.f_observable_b, obs.g_observable_b
        return est_result

    # --- a pose plan (issue 13) ----------------------------------------------------------------
    def _resolve_plan(self, C_bt0: np.ndarray) -> Plan:
        """The plan of ``config.plan`` from the first still pose's attitude ``C_bt0``."""
        cfg = self.config
        assert cfg.plan is not None
        plan = resolve_plan(cfg.plan, C_bt0, cfg.plan_stages)
        self.plan = plan
        self.view.dwells, self.view.stages = plan.poses, plan.total_stages
        self.view.plan = plan.name
        try:  # what the plan will make observable, from the settle window's own noise (per √s)
            noise = SettleNoise(*(x / math.sqrt(self.dt) for x in self._still_noise))
            info = plan_information(plan, self.site, C_bt0, noise, cfg.stage_seconds, cfg.align_seconds)
            preview = describe_plan(plan, info, cfg.stage_seconds, cfg.align_seconds)
        except (ValueError, np.linalg.LinAlgError) as exc:
            preview = [f"plan {plan.name}: {plan.poses} poses (what it makes observable could not be computed: {exc})"]
        self.view.plan_preview = preview
        self._event(
            "plan",
            name=plan.name,
            description=plan.description,
            dwells=[
                {"label": d.label, "turn_t_rad": d.turn_t, "turn_sigma_rad": d.turn_sigma_rad, "stages": d.stages}
                for d in plan.dwells
            ],
            still_seconds=plan.seconds(cfg.stage_seconds, cfg.align_seconds),
            turntable=None if self.turntable is None else self.turntable.name,
            preview=preview,
        )
        return plan

    def _plan_countdown(self) -> Estimate:
        """The countdown of a pose plan: the first dwell as a one-pose countdown (settle, align,
        its stages), then for each later dwell the turn (:meth:`_turn`: told, driven, measured and
        checked), :meth:`Estimator.begin_dwell`, and its stages. A bump in the first dwell restarts
        it as the profile says; in a later one it ends the session (the pose is no longer the
        plan's, and the turns measured so far no longer hold)."""
        assert self.lab is not None
        cfg = self.config
        ident = self.view.identity
        noise = self.noise = NoiseMonitor(self.dt, self.profile.noise)  # the noise gate, as in a one-pose countdown
        self.stream.watch()
        while True:
            self._motion_ref = None
            try:
                self._settle()
                assert self._still_f_b is not None
                C_bt0 = tangent_from_up_and_reference(
                    self._still_f_b / np.linalg.norm(self._still_f_b), np.asarray(self.site.reference_axis_b, float)
                )
                plan = self.plan or self._resolve_plan(C_bt0)
                countdown = Countdown(plan.total_stages, cfg.stage_seconds, cfg.mark_seconds)
                try:
                    est = make_estimator(
                        cfg.estimator, self.lab, self.site, self.dt, countdown, (ident["dv_lsb"], ident["dth_lsb"]),
                        plan=plan, wander=self.profile.noise.wander,
                    )
                except ValueError as exc:  # a multi-pose plan for a single-pose estimator
                    raise SessionAborted(f"{exc}; nothing was written") from None
                al = self._align(est)
                for k in range(1, plan.dwells[0].stages + 1):
                    self._stage(est, k)
                break
            except Motion as m:
                self._restart_after(m)
        k = plan.dwells[0].stages + 1
        C_prev = al.C_bt
        for i, dwell in enumerate(plan.dwells[1:], start=1):
            C_prev = self._turn(i, dwell, C_prev, al)
            noise.new_pose()  # the slew is not fed: the new pose's data are a new segment
            est.begin_dwell(dwell)
            for _ in range(dwell.stages):
                try:
                    self._stage(est, k)
                except Motion as m:
                    self.view.motion_events += 1
                    self._event("motion", message=str(m), policy="abort")
                    raise SessionAborted(
                        f"{m} (pose {i + 1} of plan {plan.name}: a bump after a turn leaves the block off the plan's "
                        "pose); nothing was written"
                    ) from None
                k += 1
        return self._finish(est)

    def _turn(self, i: int, dwell: Dwell, C_prev: np.ndarray, al: Alignment) -> np.ndarray:
        """Into dwell ``i`` (0-based) of the plan: tell the next pose, drive the turntable (if any),
        read the stream through the slew (motion expected, not a fault), wait for it to end and
        for ``settle_seconds`` of stillness after it, then measure the turn the block made from
        every sample since the last stage (:func:`~sinsbench.session.poses.integrate_turn`) and
        check it against the plan (:class:`PoseNotReachedError` beyond its σ). Returns the
        measured attitude of the new pose."""
        assert self.plan is not None and dwell.turn_t is not None
        cfg, lim, tt = self.config, self.profile.review, self.turntable
        turn = np.asarray(dwell.turn_t, dtype=float)
        words = turn_text(turn, C_prev)
        who = f"the {tt.name} turntable turns the block" if tt is not None else "turn the launcher"
        self.view.dwell = i + 1
        self.view.pose = f"next pose: {i + 1} of {self.plan.poses} ({dwell.label}): {who} {words}"
        self._phase("turn", self.view.pose)
        self._event("next-pose", dwell=i + 1, label=dwell.label, turn_t_rad=turn, message=self.view.pose,
                    turntable=None if tt is None else tt.name)
        if tt is not None:  # told the block time of the last sample read: the session's present (Turntable.move)
            stages = self.windows.stages
            tt.move(turn, cfg.slew_rate_rad_s, at_s=stages[-1].last[1] * 1e-6 if stages else None)
        rate = self.view.rate_hz
        piece = max(round(rate * 0.25), 1)
        need = max(round(cfg.settle_seconds * rate), 1)
        w_earth = float(np.linalg.norm(self.site.w_ie_t()))
        slew_s = float(np.linalg.norm(turn)) / cfg.slew_rate_rad_s
        parts: list[SampleBatch] = []
        got, last_turning, table_done = 0, -1, -1  # samples read; the end of the last turning piece; table done at
        swept, angle = 0.0, float(np.linalg.norm(turn))  # rad turned through in the turning pieces; commanded
        while True:
            b, _ = self.stream.take(piece, self.stream.count_faults, progress=False)
            parts.append(b)
            got += len(b)
            DTH = self.stream.compensated(b)[1]
            turning = float(np.linalg.norm(DTH.sum(0))) / (len(b) * self.dt) > w_earth + lim.motion_rate
            self.view.still = not turning
            if turning:
                last_turning = got
                swept += float(np.linalg.norm(DTH.sum(0)))
            if table_done < 0 and (tt is None or tt.wait_done(0.0)):
                table_done = got
            # the slew has ended when the stream has shown it and is still after it (a table's word
            # alone is not enough: the samples read may lag the table by what the link holds
            # queued); a stream that shows no turn for settle_timeout_s after the table's "done" (or,
            # with no table, after the operator was told) is measured as it is: a pose not reached.
            # The stream has shown the slew once it turned through half the commanded angle: a nudge
            # or a noisy gyro's few "turning" pieces read before the slew (queued behind them) are not it
            shown = last_turning >= 0 and swept >= TURN_SHOWN_SHARE * angle
            ended = table_done >= 0 and (shown or (got - table_done) * self.dt > cfg.settle_timeout_s)
            still_from = max(last_turning, table_done) if ended else -1
            self.view.message = f"{self.view.pose} — " + (
                "waiting for the slew to end" if not ended or turning else "the slew has ended: settling"
            )
            if still_from >= 0 and got - still_from >= need:
                DVw, DTHw = self.stream.compensated(SampleBatch.concat(parts[-(need // piece + 2) :])[-need:])
                f_ref, w_ref = DVw.mean(0) / self.dt, DTHw.mean(0) / self.dt
                m = check_motion(DVw, DTHw, self.dt, lim.still, w_earth=w_earth)
                self.view.still = not m.moving
                if not m.moving and float(np.linalg.norm(w_ref)) <= w_earth + lim.motion_rate:
                    break
            late = (got - still_from) * self.dt > cfg.settle_timeout_s if still_from >= 0 else (
                table_done < 0 and got * self.dt > cfg.settle_timeout_s + slew_s
            )
            if late:
                why = "the turntable never said its move was done" if still_from < 0 else "it was never still after it"
                raise SessionAborted(
                    f"pose {i + 1} of plan {self.plan.name}: {why} (within {cfg.settle_timeout_s:g} s, "
                    "the session's settle timeout); nothing was written"
                )
        data = SampleBatch.concat(parts)
        seconds = len(data) * self.dt
        _, DTH = self.stream.compensated(data)
        measured, C_new = integrate_turn(DTH, self.dt, C_prev, self.site.w_ie_t())
        arw = float(np.max(np.std(DTHw, axis=0))) / math.sqrt(self.dt)
        sig = measurement_sigma_t(measured, seconds, arw, al.tilt_sigma_rad, al.azimuth_sigma_rad)
        check = check_turn(i, turn, dwell.turn_sigma_rad, measured, sig, seconds)
        self.turns.append(check)
        reported = None if tt is None else tt.angles.tolist()
        self._event("turned", label=dwell.label, turntable_reported_t_rad=reported, **check.to_dict())
        if not check.reached:  # the plan fit's error, with what the block's gyros measured through the slew
            raise PoseNotReachedError(i, dwell.label, check)
        g_meas = float(np.linalg.norm(f_ref))
        tol = lim.f_limit + GRAVITY_MARGIN
        if abs(g_meas - self.site.g) > tol:
            raise SessionAborted(
                f"pose {i + 1}: the block measures gravity {g_meas:.5f} m/s², the site's is {self.site.g:.5f} m/s² "
                f"({(g_meas - self.site.g) / MG:+.2f} mg; at most ±{tol / MG:.1f} mg accepted); nothing was written"
            )
        self._still_f_b, self._motion_ref = f_ref, (f_ref, w_ref)
        # the stages of this pose are judged against its own still window, the net-turn test's history
        self._still = MotionMonitor(self.dt, f_ref, w_ref, lim.still)
        self._still.seed(DVw, DTHw)
        return C_new

    def _restream(self) -> None:
        """The stream back on after a write-back that stopped it for 0x2100 (the block is left
        streaming, as after any session); a failure is said, the write-back's outcome stands."""
        try:
            self.link.start_stream()
        except Exception as exc:
            self._event("warning", message=f"the stream could not be started again after the write-back ({exc})")

    def _scale_choice(self, est: Estimate) -> Estimate:
        """A plan fit that observed the ``S±`` (``lab_update``): with ``config.write_scale`` they go
        to 0x2100 with 0x2300 and the estimate's ``f_b`` is the bias alone
        (:meth:`~sinsbench.estimators.dwells.PlanEstimate.with_scale_written`); the write-back
        then writes both (:class:`~sinsbench.session.writeback.ScaleWrite`)."""
        if not isinstance(est, PlanEstimate) or est.lab_update is None or not self.config.write_scale:
            return est
        assert self.lab is not None
        self.scale = ScaleWrite.of(est.lab_update, self.lab)
        out = est.with_scale_written()
        self._event("scale-factors", **self._scale_dict(out))
        return out

    def _scale_dict(self, est: Estimate | None = None) -> dict[str, Any]:
        """result.json's ``scale_factors``: per ``S±`` of 0x2100 subs 1–6 the value before, the
        new one, the change and its 1σ in ppm, observed or not; and that ``f_b`` is the bias only."""
        est = est if est is not None else self.estimate
        assert self.scale is not None and isinstance(est, PlanEstimate)
        rel = np.r_[est.scale_pos, est.scale_neg]
        sig = np.r_[est.scale_pos_sigma, est.scale_neg_sigma]
        rows = []
        for i, name in enumerate(f"{p} {a}" for p in ("S+", "S-") for a in "XYZ"):
            old, new = self.scale.old[i], self.scale.new[i]
            rows.append(
                {
                    "name": name,
                    "sub": i + 1,
                    "previous": old,
                    "new": new,
                    "change_ppm": (new / old - 1.0) / PPM,
                    "estimate_ppm": float(rel[i]) / PPM,
                    "sigma_ppm": float(sig[i]) / PPM,
                    "observable": bool(est.scale_observable[i]),
                }
            )
        # stored only by --fold (the S± stored with the folded biases); else RAM until a power-up
        return {"object": "0x2100 subs 1-6", "f_b": "bias only", "stored": self.config.fold, "terms": rows}

    def _restarted(self) -> int | None:
        """The block's power-on count now when it differs from the session's start (None: same)."""
        now = wait_for_block(self.link)
        start = self.view.identity.get("power_on_count")
        return now if now is not None and now != start else None

    def _write(self, verdict: Review) -> WriteOutcome:
        stamp = self.config.stamp if self.config.stamp is not None else int(time.time())
        assert self.previous is not None and self.lab is not None
        stale = (
            "the block restarted since its data were taken (power-on count {} → {}): a new power-up has a "
            "new turn-on bias, so these corrections are not its own"
        )
        start = self.view.identity.get("power_on_count")
        if self.config.fold:
            self._phase("fold", "folding the corrections into the lab biases and storing (pre-operational)")
        elif self.scale is not None:
            self._phase("write", "writing the S± to 0x2100, the corrections to 0x2300 (pre-operational), reading back")
        else:
            self._phase("write", "writing the corrections to 0x2300 and reading them back")
        now = self._restarted()
        if now is not None:
            raise SessionAborted(stale.format(start, now) + "; nothing was written, run the session again")
        try:
            if self.config.fold:
                self.link.stop_stream()
                folder = self.record.folder if self.record is not None else Path(".")
                base = self.estimate.lab_update if isinstance(self.estimate, PlanEstimate) and self.scale else None
                outcome = fold_corrections(
                    self.link, self.lab, verdict.to_write, folder / "coefficients-backup.toml", self.previous, start,
                    base=base,
                )
            elif self.scale is not None:  # 0x2100 is pre-operational only (ICD §2): the stream stops
                self.link.stop_stream()
                outcome = write_corrections(self.link, verdict.to_write, stamp, self.previous, start, scale=self.scale)
                self._restream()
            else:
                outcome = write_corrections(self.link, verdict.to_write, stamp, self.previous, start)
        except BaseException:  # a second Ctrl-C while the first was being undone: try once more
            outcome = put_back_corrections(
                self.link, self.previous, start, first="interrupted while writing",
                scale=None if self.config.fold else self.scale,
            )
            outcome = replace(outcome, interrupted=True)
        self.outcome = outcome
        if outcome.interrupted:
            raise SessionAborted(f"interrupted while writing; {outcome.message}")
        if outcome.ok and not self.config.fold:  # a fold verified in the stored bank survives a restart
            now = self._restarted()
            if now is not None:  # after the last read-back: its 0x2300 is its own (zero), nothing is written
                back = put_back_corrections(self.link, self.previous, start, scale=self.scale)
                outcome = replace(back, message=stale.format(start, now) + f"; {back.message}")
                self.outcome = outcome
        kind = "folded" if self.config.fold else "written"
        self._event(
            kind if outcome.ok else ("fold-failed" if self.config.fold else "write-failed"),
            message=outcome.message,
            holds=outcome.holds,
            holds_set=outcome.holds_set,
        )
        return outcome

    def _supervision_verdict(self, verdict: Review) -> Review:
        """The review, made a NO-GO by what the link supervision saw during the session
        (:meth:`StreamReader.supervision_reasons`)."""
        reasons = self.stream.supervision_reasons()
        if not reasons:
            return verdict
        return replace(verdict, go=False, reasons=[*verdict.reasons, *reasons])

    # --- the noise gate (sinsbench/core/allan.py; issue 12 item 4) -----------------------------
    NOISE_HOLD_S = 5.0
    """Seconds of a stage's newest data the noise gate holds back until the motion check has seen
    them (a bump restarts the stage; it must not read as a noisy block)."""

    def _noise_feed(self, b: SampleBatch, stage: int, hold: bool = False) -> None:
        """Feed the live noise figures (the view's noise line); a NO-GO of the noise gate that is
        certain at the profile's confidence ends the countdown at once (unless ``run_to_end``)."""
        if self.noise is None:
            return
        if self.noise.feed(*self.stream.raw(b), stage=stage, hold_s=None if hold else self.NOISE_HOLD_S):
            self._noise_show()

    def _noise_release(self) -> None:
        """The held data passed the motion check: count them, read the figures, gate."""
        if self.noise is None:
            return
        self.noise.release()
        if self.noise.evaluate():
            self._noise_show()

    def _noise_show(self) -> None:
        assert self.noise is not None
        self.view.noise = self.noise.rows
        if self.noise.reasons and not self.config.run_to_end:
            raise CertainNoGo(self.noise.certain_no_go())

    def _noise_verdict(self, verdict: Review) -> Review:
        """The review with the noise gate's reasons (a NO-GO) and its warnings (said, as events):
        a figure only above its spec by less than the confidence, and the χ² consistency test of
        the stages (a bias that moved: a warning, see docs/method.md), and the batch fit's finding
        that a group's bias wanders beyond the profile's wander spec (a warning)."""
        warnings = []
        if self.noise is not None:
            self.noise.release()
            self.noise.evaluate()
            self.view.noise = self.noise.rows
            warnings += self.noise.warnings
            c = self.noise.consistency(self.config.stage_seconds)
            if c is not None and c.flagged:
                warnings.append(c.message())
        warnings += wander_warnings(self.estimate, self.profile.noise.wander)
        for w in warnings:
            self._event("warning", message=w)
        self.noise_warnings = warnings  # said again in the review event
        self.view.warnings = warnings  # and on the console, in the review and the outcome
        if self.noise is None or not self.noise.reasons:
            return verdict
        return replace(verdict, go=False, reasons=[*verdict.reasons, *self.noise.reasons])

    def _previous_note(self) -> str:
        """What the block still applies when this session wrote nothing (0x2300 as read at identify)."""
        if self.previous is None:
            return ""
        c, stamp, apply = self.previous
        if not apply:
            return "; the block applies no pre-launch corrections (0x2300 sub 8 = 0)"
        f = ", ".join(f"{x / MG:+.4f}" for x in c.f_b)
        g = ", ".join(f"{x / DEG_PER_H:+.4f}" for x in c.g_b)
        return (
            f"; the block still applies an earlier session's corrections (0x2300 stamp {stamp}: "
            f"f_b [{f}] mg, g_b [{g}] °/h)"
        )

    def _confirm_write(self, verdict: Review) -> None:
        """Ask ``self.confirm`` (in a thread) while this thread keeps reading the stream, so the
        view's link health and stillness stay live; no answer within the profile's
        ``session.confirm_timeout_s`` is a no. Raises SessionAborted unless the answer is yes."""
        timeout = self.profile.confirm_timeout_s
        self._phase("confirm", "waiting for the operator to confirm the write")
        v = self.view
        v.confirm = ConfirmState(
            verdict.items, self.previous, timeout, time.monotonic() + timeout,
            scale=None if self.scale is None else self._scale_dict()["terms"],
        )
        self._event("confirm", items=[asdict(it) for it in verdict.items], timeout_s=timeout)
        if self.confirm is None:
            v.confirm.answer = "no"
            raise SessionAborted("there is no prompt to ask the operator in this mode; --yes writes without asking")
        box: dict[str, Any] = {}
        answered = threading.Event()

        def ask() -> None:
            try:
                box["yes"] = bool(self.confirm(verdict)) if self.confirm is not None else False
            except BaseException as exc:  # handed to the session's thread
                box["error"] = exc
            finally:
                answered.set()

        monitor = self._still if self.lab is not None else None  # the stages' monitor goes on
        state = v.confirm
        self.confirm_cancel.clear()
        threading.Thread(target=ask, name="sinsbench-confirm", daemon=True).start()
        v.expect_data = True
        try:
            while not answered.is_set():
                if self._abort.is_set():
                    raise SessionAborted("aborted by the operator")
                left = state.seconds_left()
                if left <= 0:
                    state.answer = "timeout"
                    raise SessionAborted(
                        f"no answer within {timeout:g} s (the profile's session.confirm_timeout_s)"
                    )
                b = self.stream.read(timeout=min(0.1, left))
                if len(b) and monitor is not None:
                    m = monitor.feed(*self.stream.compensated(b))
                    if m.first_window >= 0 or m.accel_dev:
                        v.still = not m.moving
        except BaseException:
            if state.answer is None:
                state.answer = "interrupted"
            raise
        finally:
            v.expect_data = False
            self.confirm_cancel.set()
        if "error" in box:
            state.answer = state.answer or "no"
            raise box["error"]
        state.answer = "yes" if box.get("yes") else "no"
        if not box.get("yes"):
            raise SessionAborted("the operator did not confirm the write (answered no)")
        self._event("confirmed")

    # --- the whole session -----------------------------------------------------------------
    def run(self) -> SessionResult:
        """Run to the end; never raises for the outcomes of :mod:`sinsbench.session.result`'s
        statuses (Ctrl-C included)."""
        status, message = STATUS_ABORTED, ""
        try:
            self._identify()
            self._phase("stream", "starting the stream")
            self.link.start_stream()
            self.stream.started()
            lost_before = self.stream.lost_before or 0
            self.estimate = self._scale_choice(self._countdown())
            self._phase("review", "go/no-go")
            verdict = review(
                self.estimate,
                self.profile.review,
                self.link.stats.lost - lost_before,  # lost during this session's stream
                self.view.fault_samples,
                write_unobservable=self.config.write_unobservable,
            )
            verdict = self._supervision_verdict(verdict)
            verdict = self._noise_verdict(verdict)
            if self.history_check is not None:
                verdict = self.history_check(self.view.identity, self.estimate, verdict)
            self.verdict = verdict
            self.view.verdict = "GO" if verdict.go else "NO-GO"
            self.view.reasons = verdict.reasons
            self._event(
                "review",
                go=verdict.go,
                reasons=verdict.reasons,
                items=[asdict(it) for it in verdict.items],
                warnings=self.noise_warnings,  # the noise gate's: a figure short of certain, a bias that moved
            )
            if not verdict.go:
                status, message = STATUS_NO_GO, "NO-GO: nothing was written. " + "; ".join(verdict.reasons)
            else:
                if not self.config.yes:
                    self._confirm_write(verdict)
                self.outcome = self._write(verdict)
                status = write_status(self.outcome)
                message = self.outcome.message
        except CertainNoGo as exc:
            # what the link supervision saw (reserved status bits, late samples, a lost heartbeat)
            # is said too: it is often why the samples were unfit or lost
            self.verdict = self._supervision_verdict(Review(False, [], exc.reasons))
            reasons = self.verdict.reasons
            self.view.verdict, self.view.reasons = "NO-GO", reasons
            self._event("review", go=False, reasons=reasons, items=[], early=True)
            status = STATUS_NO_GO
            message = "NO-GO, the countdown ended early: nothing was written. " + "; ".join(reasons)
            message += self._previous_note()
        except (SessionAborted, KeyboardInterrupt) as exc:
            status, message = STATUS_ABORTED, str(exc) or "aborted by the operator (Ctrl-C)"
            if self.outcome is None and "nothing was written" not in message:
                message += "; nothing was written" + self._previous_note()
        except WrongDeviceError as exc:
            status, message = STATUS_LINK_ERROR, f"{exc}; nothing was written"
        except ParameterError as exc:
            status, message = STATUS_LINK_ERROR, f"{exc}; nothing was written" if self.outcome is None else str(exc)
        except (LinkError, OSError) as exc:
            status, message = STATUS_LINK_ERROR, f"{exc}; nothing was written" if self.outcome is None else str(exc)
        if self.outcome is not None and self.outcome.unverified:
            status = STATUS_UNVERIFIED  # the block applies nothing, or its state is unknown: never "rolled back"
        self.view.status = status
        self.view.message = message
        self.view.expect_data = False
        result = self._result(status, message)
        self._event("result", status=status, message=message)
        if self.record is not None:
            try:
                cs = self.link.read_coefficients()
                corr = self.link.read_corrections()
                self.record.coefficients("after", cs, *corr)
            except Exception as exc:
                self.record.event({"event": "warning", "message": f"could not read the block back: {exc}"})
            logger = self.record.can_logger
            if logger is not None:
                self.link.stop_capture(logger)
            self.record.result(result.to_dict())
        return result

    def _result(self, status: str, message: str) -> SessionResult:
        out = SessionResult(
            status=status,
            message=message,
            estimator=self.config.estimator,
            block=self.view.identity,
            link=LinkCounts.from_stats(self.link.stats),
            wrong_device=self.wrong_device,
            motion_events=self.view.motion_events,
            restarts=self.view.restarts,
            fault_samples=self.view.fault_samples,
            windows=self.windows,
            record=str(self.record.folder) if self.record is not None else None,
        )
        if self.noise is not None and self.noise.samples:
            out.extra["noise"] = self.noise.to_dict(self.config.stage_seconds)
        out.extra["wander_spec"] = self.profile.noise.wander.described()  # what the estimator was given
        if self.plan is not None:
            out.extra["plan"] = {
                "name": self.plan.name,
                "dwells": [{"label": d.label, "stages": d.stages} for d in self.plan.dwells],
                "turntable": None if self.turntable is None else self.turntable.name,
                "turns": [t.to_dict() for t in self.turns],
            }
        if self.estimate is not None:
            out.set_estimate(self.estimate, self.verdict.to_write if self.verdict is not None else Corrections())
            if self.estimate.temperature_term is not None:  # the batch fit's thermal term, or its fallback
                out.extra["temperature_term"] = self.estimate.temperature_term
            beyond = wander_beyond_dict(self.estimate)  # the batch fit's weight on a wander beyond the spec
            if beyond is not None:
                out.extra["wander_beyond_spec"] = beyond
            if self.scale is not None:
                out.extra["scale_factors"] = self._scale_dict()
        used = [self._t_align, *self._t_stages]
        n_t = sum(n for _, n in used)
        if n_t or self.stream.temperature.last_c is not None:
            tl = self.profile.temperature
            out.temperature = TemperatureResult(
                sum(x for x, _ in used) / n_t if n_t else None,
                self._t_end if self._t_end is not None else self.stream.temperature.last_c,
                tl.lab_c,
                None if self._warm_rate is None else self._warm_rate * 60.0,
            )
        if self.verdict is not None:
            out.review = ReviewSummary(self.verdict.go, self.verdict.reasons)
            if self.outcome is not None:
                o = self.outcome
                out.written = WrittenResult(
                    self.verdict.to_write, o.ok, o.rolled_back, o.holds, o.holds_set, o.unverified, o.interrupted
                )
        return out
