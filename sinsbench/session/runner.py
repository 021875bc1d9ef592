"""The pre-launch session: connect, identify, settle, align, count down, review, write back, verify.

Timing is in device samples, never wall-clock time: a block that streams faster than real time
(the virtual one) is handled exactly like one that does not. The runner reads the stream through
any :class:`drivers.base.BlockLink`, keeps the live state in :attr:`Session.view` for a console,
reports every step as an event, writes the record as it goes, and always ends with a result
whose ``status`` is ``written``, ``no-go``, ``aborted``, ``link-error`` or ``unverified`` (the
write-back and its rollback could not be verified: the block applies nothing, or its state is
unknown). Nothing is written to the block before a GO and a confirmation (asked while the stream
is still read, with a timeout); a write that cannot be verified is rolled back. A NO-GO that is
already certain (lost samples, a fault sample) ends the countdown early, and a pose the site
cannot describe is refused in the first seconds of the settle.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sinsbench import __version__
from sinsbench.core.alignment import Alignment
from sinsbench.core.attitude import axis_name, tangent_from_up_and_reference
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.countdown import check_countdown
from sinsbench.core.error_model import compensate
from sinsbench.core.motion import MotionMonitor, check_motion
from sinsbench.core.site import Site
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.estimators import ESTIMATORS, check_session_length, make_estimator
from sinsbench.estimators.batch import BatchEstimator
from sinsbench.estimators.paper import Estimate, PaperConfig, PaperEstimator, StageResult
from sinsbench.files.device_profile import DeviceProfile
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.samples import (
    STATUS_CRC_MISMATCH,
    STATUS_NAMES,
    STATUS_RESERVED,
    STATUS_SPIN_MOTOR,
    STATUS_TEMPERATURE,
    STATUS_UNFIT,
    STATUS_WARM_UP,
    SampleBatch,
)
from sinsbench.session.identity import WrongDeviceError, check_identity, check_mapping, probe_layout, read_identity
from sinsbench.session.records import RecordWriter, corrections_dict
from sinsbench.session.review import Review, review
from sinsbench.session.writeback import (
    WriteOutcome,
    fold_corrections,
    put_back_corrections,
    wait_for_block,
    write_corrections,
)

STATUSES = ("written", "no-go", "aborted", "link-error", "unverified")
_BATCH_S = 0.05  # seconds of samples the runner handles at a time
GRAVITY_MARGIN = 1.0 * MG
"""How far |f| of a still block may differ from the site's gravity beyond the profile's f_b limit,
m/s² (noise, scale-factor errors): more is a wrong site (latitude, height, gravity) or a block whose
vertical correction would exceed its limit anyway."""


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
        PaperConfig(self.stages, self.stage_seconds, self.mark_seconds)  # validates the stage shape


DEAD_LINK_S = 0.5
"""Seconds without a sample, while the session reads the stream, before the view says the link is dead."""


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
    """

    items: list[Any]
    previous: tuple[Corrections, int, int] | None
    timeout_s: float
    deadline: float
    typed: str = ""
    answer: str | None = None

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
    status: str | None = None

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
        if self.still is False:
            out.append("the block is moving")
        return out


def _window(b: SampleBatch, start: int) -> dict[str, Any]:
    """Where a window lies: its stream positions, and its first and last samples' (sequence,
    block time), by which a replay finds it in the capture whatever came before."""
    return {
        "start": start,
        "stop": start + len(b),
        "first": [int(b.seq[0]), int(b.time_us[0])],
        "last": [int(b.seq[-1]), int(b.time_us[-1])],
    }


class SessionAborted(Exception):  # noqa: N818 - it is an outcome, not an error
    """The operator (Ctrl-C, a declined confirmation) or the runner stopped the session."""


class _Motion(Exception):  # noqa: N818
    pass


class _CertainNoGo(Exception):  # noqa: N818
    """The review can only say NO-GO: the countdown ends early (its reasons, in plain words)."""

    def __init__(self, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.reasons = reasons


class Session:
    """One pre-launch session on an open link.

    Args:
        link: an open :class:`drivers.base.BlockLink`.
        profile: the device profile (identity to expect, review limits).
        site: the launch site.
        config: how to run.
        record: where the record goes (None: no record).
        on_event: called with every event (a dict); for JSON lines or a console log.
        confirm: asked before writing unless ``config.yes``, in a thread while the session goes on
            reading the stream; returns True to write; may raise SessionAborted with the reason
            it cannot ask. No answer within the profile's ``confirm_timeout_s`` is a no.
        link_info: how the link was opened, for the record (kind, port or interface/channel).
    """

    def __init__(
        self,
        link: Any,
        profile: DeviceProfile,
        site: Site,
        config: SessionConfig | None = None,
        record: RecordWriter | None = None,
        on_event: Callable[[dict[str, Any]], None] | None = None,
        confirm: Callable[[Review], bool] | None = None,
        link_info: dict[str, Any] | None = None,
    ) -> None:
        self.link = link
        self.profile = profile
        self.site = site
        self.config = config or SessionConfig()
        self.record = record
        self.on_event = on_event
        self.confirm = confirm
        self.link_info = link_info or {}
        self.view = LiveView(stages=self.config.stages)
        self._abort = threading.Event()
        self._pending = SampleBatch.empty()
        self._index = 0  # samples taken from the stream so far
        self._t0 = time.monotonic()
        self._last_flush = 0.0
        self.windows: dict[str, Any] = {"align": [], "stages": []}  # stream index ranges used
        self.lab: CoefficientSet | None = None
        self.previous: tuple[Corrections, int, int] | None = None
        self.estimate: Estimate | None = None
        self.verdict: Review | None = None
        self.outcome: WriteOutcome | None = None
        self.dt = 0.0
        self._discontinuities = 0
        self._bootups = 0
        self._watching = False
        self.wrong_device = False
        self._heartbeat_lost = 0  # the link's count the session has reported so far
        self._reserved_bits = 0  # reserved status bits (8–15) seen in the session's samples
        self._reserved_samples = 0
        self._repeats = (link.stats.duplicates, link.stats.reordered)  # what the session has told so far
        self._reordered0 = link.stats.reordered  # the link's count before this session
        self._lost_before: int | None = None  # link.stats.lost when this session's stream started
        self._heartbeat_before = 0  # link.stats.heartbeat_lost when this session's stream started
        self.confirm_cancel = threading.Event()  # set when the confirmation stops waiting (a console's cue)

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

    def _update_link_view(self, batch: SampleBatch) -> None:
        st = self.link.stats
        v = self.view
        v.samples, v.lost, v.bad_frames = st.samples, st.lost, st.bad_frames
        # CANopen: the link supervises the heartbeat on the block's own clock (a miss while PDOs still
        # flow counts too); asking here only reads its state, so a loaded host counts no false loss
        v.heartbeat_missing = self.link.heartbeat_missing()
        v.heartbeat_lost = st.heartbeat_lost
        if len(batch):
            v.last_data_at = time.monotonic()
            v.status_word = int(batch.status[-1])
            if len(batch) > 1 and self.dt:
                span = (int(batch.time_us[-1]) - int(batch.time_us[0])) % 2**32
                if span:
                    v.measured_rate_hz = (len(batch) - 1) / (span * 1e-6)
        now = time.monotonic()
        if self.record is not None and now - self._last_flush > 0.25:
            self.record.flush()
            self._last_flush = now

    def _take(
        self, n: int, check: Callable[[SampleBatch], None] | None = None, progress: bool = True
    ) -> tuple[SampleBatch, int]:
        """Exactly ``n`` samples of the stream (device samples, however fast they come), and the
        stream index of the first. ``check`` sees each new piece (motion, status, live view);
        ``progress=False`` leaves the view's phase progress to the caller."""
        parts: list[SampleBatch] = []
        got = 0
        start = self._index
        idle_since = time.monotonic()
        self.view.expect_data = True  # from here a silent link shows as dead in the view
        while got < n:
            if self._abort.is_set():
                raise SessionAborted("aborted by the operator")
            if len(self._pending):
                b, self._pending = self._pending, SampleBatch.empty()
            else:
                b = self.link.read_samples(timeout=0.2)
                # Work on tens of milliseconds of samples at a time, not on every trickle: the
                # live view refreshes a few times a second, and small numpy batches cost CPU.
                want = min(n - got, round(_BATCH_S * self.view.rate_hz)) if self.view.rate_hz else 0
                if 0 < len(b) < want:
                    time.sleep(_BATCH_S)
                    b = SampleBatch.concat([b, self.link.read_samples(timeout=0.0)])
            if not len(b):
                self._update_link_view(b)  # the heartbeat, and how long the link has been silent
                self._check_continuity(b)  # a CANopen block that rebooted boots silent (pre-operational)
                if time.monotonic() - idle_since > 5.0:
                    sample = self.link.od.objects.sample
                    raise ParameterError(0x05040000, sample, 0, "the block stopped streaming (no sample for 5 s)")
                continue
            idle_since = time.monotonic()
            if got + len(b) > n:
                self._pending = b[n - got :]
                b = b[: n - got]
            parts.append(b)
            got += len(b)
            self._index += len(b)
            if progress:
                self.view.phase_done = got
            self._update_link_view(b)
            if check is not None:
                check(b)
            self._check_certain_no_go()
        self.view.expect_data = False
        return SampleBatch.concat(parts), start

    def _check_certain_no_go(self) -> None:
        """End the countdown at once when the review can only say NO-GO (unless ``run_to_end``):
        more samples lost since the stream started than the profile accepts, or a fault sample."""
        if self.config.run_to_end or self._lost_before is None:
            return
        lim = self.profile.review
        reasons = []
        lost = self.link.stats.lost - self._lost_before
        if lost > lim.max_lost_samples:
            reasons.append(f"{lost} samples were lost (at most {lim.max_lost_samples} accepted)")
        if self.view.fault_samples:
            reasons.append(
                f"{self.view.fault_samples} samples carried a fault status bit (sensor fault, over-range, "
                "temperature out of range or a coefficient CRC mismatch)"
            )
        if reasons:
            raise _CertainNoGo(reasons)

    def _raw(self, b: SampleBatch) -> tuple[np.ndarray, np.ndarray]:
        ident = self.view.identity
        return b.dv * ident["dv_lsb"], b.dth * ident["dth_lsb"]

    def _compensated(self, b: SampleBatch) -> tuple[np.ndarray, np.ndarray]:
        dv, dth = self._raw(b)
        assert self.lab is not None
        return compensate(dv, dth, self.dt, self.lab)

    def _count_faults(self, b: SampleBatch) -> None:
        """Samples unfit for calibration (ICD §1: bits 0, 1, 3), taken while the block says its
        temperature is out of range or its stored coefficients fail their CRC (bits 4, 5), or with
        a reserved bit set (8–15, which the ICD says read 0: the block is not speaking the ICD)."""
        self._check_continuity(b)
        mask = STATUS_UNFIT | STATUS_TEMPERATURE | STATUS_CRC_MISMATCH | STATUS_RESERVED
        reserved = b.status & STATUS_RESERVED
        if np.any(reserved):
            self._reserved_samples += int(np.count_nonzero(reserved))
            self._reserved_bits |= int(np.bitwise_or.reduce(reserved))
        unfit = int(np.count_nonzero(b.status & mask))
        if unfit:
            self.view.fault_samples += unfit
            bits = int(np.bitwise_or.reduce(b.status[(b.status & mask) != 0]))
            names = [t for bit, t in STATUS_NAMES.items() if bits & bit]
            self._event("status-fault", samples=unfit, bits=bits, meaning=names)

    def _check_continuity(self, b: SampleBatch) -> None:
        """A restart (sequence or block time jumping back, a CANopen boot-up) or a change of the
        sample period mid-countdown ends the session: the data no longer come from one power-up
        at one rate. A repeated sample or one that came late (the link dropped it) is not a
        restart: it is told as what it is, and a late one counts among the lost."""
        st = self.link.stats
        seen = (st.duplicates, st.reordered)
        if seen != self._repeats:
            (dup0, late0), self._repeats = self._repeats, seen
            self._event(
                "sequence",
                duplicates=seen[0],
                reordered=seen[1],
                message=f"{seen[0] - dup0} repeated sample(s) (same sequence, time and counts) and "
                f"{seen[1] - late0} sample(s) out of order dropped by the link; not a restart",
            )
        if not self._watching:
            return
        if st.heartbeat_lost > self._heartbeat_lost:  # acted on at the review (a NO-GO); told now
            self._heartbeat_lost = st.heartbeat_lost
            said = [e for e in getattr(self.link, "events", []) if e.startswith("heartbeat lost")]
            self._event("heartbeat-lost", count=st.heartbeat_lost, message=said[-1] if said else "heartbeat lost")
        boots = getattr(self.link, "bootups", 0)
        if st.discontinuities > self._discontinuities or boots > self._bootups:
            jumps = getattr(getattr(self.link, "sequence", None), "jumps", [])
            how = (
                "it sent a boot-up"
                if boots > self._bootups
                else f"its sequence counter jumped back: {jumps[-1]}"
                if jumps
                else "its sequence counter jumped back"
            )
            self._discontinuities, self._bootups = st.discontinuities, boots
            raise SessionAborted(
                f"the block restarted mid-countdown ({how}): its turn-on bias is new and its 0x2300 "
                "is gone; nothing was written"
            )
        if len(b) > 1 and self.dt:
            period = round(self.dt * 1e6)
            step = np.mod(np.diff(b.time_us.astype(np.int64)), 2**32)
            seq = np.mod(np.diff(b.seq.astype(np.int64)), 65536)
            bad = np.abs(step - seq * period) > max(2, period // 100)
            if np.any(bad):
                i = int(np.argmax(bad))
                raise SessionAborted(
                    f"the block's sample period changed: {int(step[i])} µs between samples "
                    f"{int(b.seq[i])} and {int(b.seq[i + 1])}, {period} µs expected at "
                    f"{self.view.rate_hz:g} Hz; nothing was written"
                )

    # --- phases ----------------------------------------------------------------------------
    def _identify(self) -> None:
        self._phase("identify", "reading the block's identity and coefficient set")
        p = self.profile
        can = hasattr(self.link, "read_mapping")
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
        self.dt = 1.0 / ident.rate_hz
        self.lab = self.link.read_coefficients()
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
                {
                    "sinsbench": __version__,
                    "link": self.link_info,
                    "profile": str(p.path),
                    "site": {
                        "latitude_rad": self.site.latitude_rad,
                        "height_m": self.site.height_m,
                        "azimuth_rad": self.site.azimuth_rad,
                        "reference_axis_b": self.site.reference_axis_b,
                        "gravity_m_s2": self.site.gravity_m_s2,
                    },
                    "config": asdict(self.config),
                    "identity": asdict(ident),
                    "pdo_layout": [q.to_dict() for q in getattr(self.link, "layout", [])],
                }
            )
            self.record.coefficients("before", self.lab, *self.previous)
        self._event("identity", **asdict(ident))

    def _settle(self) -> None:
        """Wait for the spin motor, warm-up and a still block, then check the pose against the
        site on that first still window (:meth:`_check_pose`), before any alignment. The timer
        counts the still, ready samples gathered so far: it only goes back to 0 when the block
        moves or is not ready, and says so."""
        cfg = self.config
        per_mark, marks = PaperConfig(cfg.stages, cfg.stage_seconds, cfg.mark_seconds).samples(self.dt)
        self.view.align_samples = round(cfg.align_seconds * self.view.rate_hz)  # for the T-minus
        self.view.stage_samples = per_mark * marks
        need = max(round(self.config.settle_seconds * self.view.rate_hz), 1)
        self._phase("settle", "waiting for the gyros to spin up and the block to be still", need)
        limits = self.profile.review
        waited = 0
        window: list[SampleBatch] = []
        live = {"base": 0, "got": 0, "ready": True}
        busy = STATUS_SPIN_MOTOR | STATUS_WARM_UP

        def progress(piece: SampleBatch) -> None:
            live["got"] += len(piece)
            if np.any(piece.status & busy):
                live["ready"] = False
            self.view.phase_done = min(live["base"] + live["got"], need) if live["ready"] else 0

        while True:
            b, _ = self._take(max(round(self.view.rate_hz), 1), progress, progress=False)
            waited += len(b)
            ready = not np.any(b.status & busy)
            if not ready:
                self.view.message = "waiting for the gyros to spin up and the block to warm up"
            window = [*window, b] if ready else []
            data = SampleBatch.concat(window)
            if len(data) >= need:
                DV, DTH = self._compensated(data[-need:])
                f_ref, w_ref = DV.mean(0) / self.dt, DTH.mean(0) / self.dt
                m = check_motion(
                    DV, DTH, self.dt, f_ref, w_ref, limits.motion_accel, limits.motion_rate, limits.motion_scatter
                )
                self.view.still = not m.moving
                if not m.moving:
                    self._check_pose(f_ref)
                    return
                window = []
                self.view.message = "the block is moving: waiting for it to be still"
            live["base"], live["got"], live["ready"] = min(sum(len(w) for w in window), need), 0, True
            self.view.phase_done = live["base"]
            if waited * self.dt > self.config.settle_timeout_s:
                raise SessionAborted(f"the block was not still and ready within {self.config.settle_timeout_s:g} s")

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

    def _align(self, est: PaperEstimator | BatchEstimator) -> Alignment:
        n = round(self.config.align_seconds * self.view.rate_hz)
        self._phase("align", f"coarse alignment on {self.config.align_seconds:g} s of still data", n)
        b, start = self._take(n, self._count_faults)
        dv, dth = self._raw(b)
        DV, DTH = self._compensated(b)
        f_ref, w_ref = DV.mean(0) / self.dt, DTH.mean(0) / self.dt
        lim = self.profile.review
        m = check_motion(DV, DTH, self.dt, f_ref, w_ref, lim.motion_accel, lim.motion_rate, lim.motion_scatter)
        if m.moving:
            raise _Motion(f"motion during the alignment (window {m.first_window})")
        al = est.align(dv, dth)
        self.windows["align"].append(_window(b, start))
        self._event(
            "aligned",
            method=al.method,
            azimuth_deg=float(np.degrees(al.azimuth_rad)),
            azimuth_sigma_deg=float(np.degrees(al.azimuth_sigma_rad)),
            tilt_sigma_deg=float(np.degrees(al.tilt_sigma_rad)),
        )
        return al

    def _stage(self, est: PaperEstimator | BatchEstimator, k: int) -> StageResult:
        n = est.stage_samples()
        self.view.stage = k
        self._phase(f"stage {k}", f"countdown stage {k} of {self.config.stages}", n)
        al = est.alignment
        assert al is not None
        lim = self.profile.review
        parts: list[SampleBatch] = []
        last_preview = [0]
        monitor = MotionMonitor(
            self.dt, al.specific_force_b, al.angular_rate_b, lim.motion_accel, lim.motion_rate, lim.motion_scatter
        )

        def check(b: SampleBatch) -> None:
            self._count_faults(b)
            m = monitor.feed(*self._compensated(b))
            self.view.still = not m.moving
            if m.moving:
                raise _Motion(
                    f"motion in stage {k}: specific force off by {m.accel_dev:.3f} m/s², rate off by "
                    f"{np.degrees(m.rate_dev):.4f} °/s, scatter {m.scatter:.3f} m/s²"
                )
            parts.append(b)
            done = sum(len(p) for p in parts)
            if done - last_preview[0] >= self.view.rate_hz * self.config.mark_seconds:
                last_preview[0] = done
                data = SampleBatch.concat(parts)
                pv = est.preview(*self._raw(data))
                if pv is not None:
                    self._show(pv.cumulative, pv.f_sigma_b, pv.g_sigma_b)

        b, start = self._take(n, check)
        result = est.run_stage(*self._raw(b))
        self.windows["stages"].append({**_window(b, start), "align": len(self.windows["align"]) - 1})
        self._show(result.cumulative, result.f_sigma_b, result.g_sigma_b)
        self._event(
            "stage",
            index=k,
            f_b_m_s2=result.cumulative.f_b,
            g_b_rad_s=result.cumulative.g_b,
            f_sigma_m_s2=result.f_sigma_b,
            g_sigma_rad_s=result.g_sigma_b,
            coupling_g_t_rad_s=result.coupling_g_t,
        )
        return result

    def _show(self, c: Corrections, fs: np.ndarray, gs: np.ndarray) -> None:
        v = self.view
        v.running, v.f_sigma, v.g_sigma = c, fs, gs

    def _countdown(self) -> Estimate:
        assert self.lab is not None
        cfg = self.config
        est = make_estimator(
            cfg.estimator, self.lab, self.site, self.dt, PaperConfig(cfg.stages, cfg.stage_seconds, cfg.mark_seconds)
        )
        lim = self.profile.review
        k = 1
        need_align = True
        self._discontinuities = self.link.stats.discontinuities  # a restart from here on ends the session
        self._bootups = getattr(self.link, "bootups", 0)
        self._heartbeat_lost = self.link.stats.heartbeat_lost
        self._watching = True
        while k <= cfg.stages:
            try:
                if need_align:
                    self._settle()
                    self._align(est)
                    need_align = False
                self._stage(est, k)
                k += 1
            except _Motion as m:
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
                self._pending = SampleBatch.empty()
                need_align = True  # the block may have turned: settle and align again, then redo the stage
        est_result = est.result()
        obs = est_result.observability
        self.view.f_observable, self.view.g_observable = obs.f_observable_b, obs.g_observable_b
        return est_result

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
        else:
            self._phase("write", "writing the corrections to 0x2300 and reading them back")
        now = self._restarted()
        if now is not None:
            raise SessionAborted(stale.format(start, now) + "; nothing was written, run the session again")
        try:
            if self.config.fold:
                self.link.stop_stream()
                folder = self.record.folder if self.record is not None else Path(".")
                outcome = fold_corrections(
                    self.link, self.lab, verdict.to_write, folder / "coefficients-backup.toml", self.previous, start
                )
            else:
                outcome = write_corrections(self.link, verdict.to_write, stamp, self.previous, start)
        except BaseException:  # a second Ctrl-C while the first was being undone: try once more
            outcome = put_back_corrections(self.link, self.previous, start, first="interrupted while writing")
            outcome = replace(outcome, interrupted=True)
        self.outcome = outcome
        if outcome.interrupted:
            raise SessionAborted(f"interrupted while writing; {outcome.message}")
        if outcome.ok and not self.config.fold:  # a fold verified in the stored bank survives a restart
            now = self._restarted()
            if now is not None:  # after the last read-back: its 0x2300 is its own (zero), nothing is written
                back = put_back_corrections(self.link, self.previous, start)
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

    def _supervision_verdict(self, verdict: Review, heartbeat_before: int) -> Review:
        """The review, made a NO-GO by what the link supervision saw: a heartbeat lost during the
        session (the node's own liveness failed while its PDOs went on: what it will do with a
        write cannot be trusted), or samples with reserved status bits (not this ICD's block)."""
        reasons = []
        lost = self.link.stats.heartbeat_lost - heartbeat_before
        if lost:
            reasons.append(
                f"the CANopen heartbeat was lost {lost} time(s) during the session (link.heartbeat_lost): "
                "the block's supervision failed"
            )
        late = self.link.stats.reordered - self._reordered0
        if late:
            reasons.append(f"{late} sample(s) came out of order (dropped; they are among the lost)")
        if self._reserved_samples:
            bits = [i for i in range(8, 16) if self._reserved_bits >> i & 1]
            reasons.append(
                f"{self._reserved_samples} samples had reserved status bit(s) {', '.join(map(str, bits))} "
                f"set (status 0x{self._reserved_bits:04X}; the ICD says bits 8–15 read 0)"
            )
        if not reasons:
            return verdict
        return replace(verdict, go=False, reasons=[*verdict.reasons, *reasons])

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
        v.confirm = ConfirmState(verdict.items, self.previous, timeout, time.monotonic() + timeout)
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

        al = self.estimate.alignment if self.estimate is not None else None
        lim = self.profile.review
        monitor = (
            MotionMonitor(
                self.dt, al.specific_force_b, al.angular_rate_b, lim.motion_accel, lim.motion_rate, lim.motion_scatter
            )
            if al is not None and self.lab is not None
            else None
        )
        self.confirm_cancel.clear()
        threading.Thread(target=ask, name="sinsbench-confirm", daemon=True).start()
        v.expect_data = True
        try:
            while not answered.is_set():
                if self._abort.is_set():
                    raise SessionAborted("aborted by the operator")
                left = v.confirm.seconds_left()
                if left <= 0:
                    v.confirm.answer = "timeout"
                    raise SessionAborted(
                        f"no answer within {timeout:g} s (the profile's session.confirm_timeout_s)"
                    )
                b = self.link.read_samples(timeout=min(0.1, left))
                self._index += len(b)
                self._update_link_view(b)
                if len(b) and monitor is not None:
                    m = monitor.feed(*self._compensated(b))
                    if m.first_window >= 0 or m.accel_dev:
                        v.still = not m.moving
        except BaseException:
            if v.confirm.answer is None:
                v.confirm.answer = "interrupted"
            raise
        finally:
            v.expect_data = False
            self.confirm_cancel.set()
        if "error" in box:
            v.confirm.answer = v.confirm.answer or "no"
            raise box["error"]
        v.confirm.answer = "yes" if box.get("yes") else "no"
        if not box.get("yes"):
            raise SessionAborted("the operator did not confirm the write (answered no)")
        self._event("confirmed")

    # --- the whole session -----------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Run to the end; never raises for the outcomes of STATUSES (Ctrl-C included)."""
        status, message = "aborted", ""
        try:
            self._identify()
            self._phase("stream", "starting the stream")
            self.link.start_stream()
            lost_before = self.link.stats.lost
            heartbeat_before = self._heartbeat_before = self.link.stats.heartbeat_lost
            self._lost_before = self.view.lost_base = lost_before  # a certain NO-GO ends the countdown early
            self.estimate = self._countdown()
            self._phase("review", "go/no-go")
            verdict = review(
                self.estimate,
                self.profile.review,
                self.link.stats.lost - lost_before,  # lost during this session's stream
                self.view.fault_samples,
                self.view.motion_events,
                write_unobservable=self.config.write_unobservable,
            )
            verdict = self._supervision_verdict(verdict, heartbeat_before)
            self.verdict = verdict
            self.view.verdict = "GO" if verdict.go else "NO-GO"
            self.view.reasons = verdict.reasons
            self._event("review", go=verdict.go, reasons=verdict.reasons, items=[asdict(it) for it in verdict.items])
            if not verdict.go:
                status, message = "no-go", "NO-GO: nothing was written. " + "; ".join(verdict.reasons)
            else:
                if not self.config.yes:
                    self._confirm_write(verdict)
                self.outcome = self._write(verdict)
                status = "written" if self.outcome.ok else "link-error"
                message = self.outcome.message
        except _CertainNoGo as exc:
            # what the link supervision saw (reserved status bits, late samples, a lost heartbeat)
            # is said too: it is often why the samples were unfit or lost
            self.verdict = self._supervision_verdict(Review(False, [], exc.reasons), self._heartbeat_before)
            reasons = self.verdict.reasons
            self.view.verdict, self.view.reasons = "NO-GO", reasons
            self._event("review", go=False, reasons=reasons, items=[], early=True)
            status = "no-go"
            message = "NO-GO, the countdown ended early: nothing was written. " + "; ".join(reasons)
            message += self._previous_note()
        except (SessionAborted, KeyboardInterrupt) as exc:
            status, message = "aborted", str(exc) or "aborted by the operator (Ctrl-C)"
            if self.outcome is None and "nothing was written" not in message:
                message += "; nothing was written" + self._previous_note()
        except WrongDeviceError as exc:
            status, message = "link-error", f"{exc}; nothing was written"
        except ParameterError as exc:
            status, message = "link-error", f"{exc}; nothing was written" if self.outcome is None else str(exc)
        except Exception as exc:
            from drivers.base import LinkError

            if not isinstance(exc, (LinkError, OSError)):
                raise
            status, message = "link-error", f"{exc}; nothing was written" if self.outcome is None else str(exc)
        if self.outcome is not None and self.outcome.unverified:
            status = "unverified"  # the block applies nothing, or its state is unknown: never "rolled back"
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
            if logger is not None and hasattr(self.link, "remove_listener"):
                self.link.remove_listener(logger)
            self.record.result(result)
        return result

    def _result(self, status: str, message: str) -> dict[str, Any]:
        est = self.estimate
        st = self.link.stats
        out: dict[str, Any] = {
            "status": status,
            "wrong_device": self.wrong_device,
            "message": message,
            "estimator": self.config.estimator,
            "block": self.view.identity,
            "link": {
                "samples": st.samples,
                "lost": st.lost,
                "bad_frames": st.bad_frames,
                "resyncs": st.resyncs,
                "garbage_bytes": st.garbage_bytes,
                "timeouts": st.timeouts,
                "retries": st.retries,
                "emcy": [list(e[:2]) for e in st.emcy],
                "heartbeat_lost": st.heartbeat_lost,
                "duplicates": st.duplicates,
                "reordered": st.reordered,
            },
            "motion_events": self.view.motion_events,
            "restarts": self.view.restarts,
            "fault_samples": self.view.fault_samples,
            "windows": self.windows,
            "record": str(self.record.folder) if self.record is not None else None,
        }
        if est is not None:
            written = self.verdict.to_write if self.verdict is not None else Corrections()
            out["corrections"] = {
                "f_b": {
                    "value_m_s2": est.corrections.f_b,
                    "sigma_m_s2": est.f_sigma_b,
                    "observable": est.f_observable_b,
                    "to_write_m_s2": written.f_b,
                },
                "g_b": {
                    "value_rad_s": est.corrections.g_b,
                    "sigma_rad_s": est.g_sigma_b,
                    "observable": est.g_observable_b,
                    "to_write_rad_s": written.g_b,
                },
            }
            # What the pose observes, as directions: the written vector is P_b · value (method.md §6).
            for kind, unit, w in (("f_b", "m_s2", written.f_b), ("g_b", "rad_s", written.g_b)):
                D, along, along_sigma = est.along_observable(kind[0])
                out["corrections"][kind] |= {
                    "observable_directions_b": D,  # unit rows, body axes
                    f"along_directions_{unit}": along,  # the estimate along each, and its 1σ
                    f"along_directions_sigma_{unit}": along_sigma,
                    "projector_b": est.observability.projector_b(kind[0]),
                    f"to_write_t_{unit}": est.alignment.C_bt @ np.asarray(w, dtype=float),  # tangent frame
                }
            if est.covariance is not None:
                out["corrections"]["covariance_si"] = est.covariance  # [f_b (m/s²), g_b (rad/s)], 6 × 6
            out["alignment"] = {
                "method": est.alignment.method,
                "azimuth_rad": est.alignment.azimuth_rad,
                "azimuth_sigma_rad": est.alignment.azimuth_sigma_rad,
                "azimuth_noise_sigma_rad": est.alignment.azimuth_noise_sigma_rad,
                "gyro_drift_prior_rad_s": est.alignment.gyro_drift_prior_rad_s,
                "up_b": est.alignment.up_b,
                "C_bt": est.alignment.C_bt,
            }
            out["stages"] = [
                {
                    "index": s.index,
                    "f_t_m_s2": s.f_t,
                    "f_t_sigma_m_s2": s.f_t_sigma,
                    "g_t_rad_s": s.g_t,
                    "g_t_sigma_rad_s": s.g_t_sigma,
                    "coupling_g_t_rad_s": s.coupling_g_t,
                    "cumulative": corrections_dict(s.cumulative),
                    "tv_m_s": s.tv,
                    "ta_rad": s.ta,
                    "singular_values": s.singular_values,
                }
                for s in est.stages
            ]
        if self.verdict is not None:
            out["review"] = {"go": self.verdict.go, "reasons": self.verdict.reasons}
        out["written"] = (
            {
                "corrections": corrections_dict(self.verdict.to_write),
                "verified": self.outcome.ok,
                "rolled_back": self.outcome.rolled_back,
                "block_holds": self.outcome.holds,
                "block_holds_set": self.outcome.holds_set,  # "new", "old", "none" (applies nothing), "unknown"
                "unverified": self.outcome.unverified,
                "interrupted": self.outcome.interrupted,
            }
            if self.outcome is not None and self.verdict is not None
            else None
        )
        return out
