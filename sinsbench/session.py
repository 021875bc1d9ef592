"""The pre-launch session: connect, identify, settle, align, count down, review, write back, verify.

Timing is in device samples, never wall-clock time: a block that streams faster than real time
(the virtual one) is handled exactly like one that does not. The runner reads the stream through
any :class:`drivers.base.BlockLink`, keeps the live state in :attr:`Session.view` for a console,
reports every step as an event, writes the record as it goes, and always ends with a result
whose ``status`` is ``written``, ``no-go``, ``aborted`` or ``link-error``. Nothing is written to
the block before a GO and a confirmation; a write that cannot be verified is rolled back.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .alignment import Alignment
from .batch_estimator import BatchEstimator
from .coefficients import CoefficientSet, Corrections
from .device_profile import DeviceProfile
from .error_model import compensate
from .estimators import ESTIMATORS, make_estimator
from .motion import MotionMonitor, check_motion
from .paper_estimator import Estimate, PaperConfig, PaperEstimator, StageResult
from .protocol.abort import ParameterError
from .protocol.samples import (
    STATUS_CRC_MISMATCH,
    STATUS_NAMES,
    STATUS_SPIN_MOTOR,
    STATUS_TEMPERATURE,
    STATUS_UNFIT,
    STATUS_WARM_UP,
    SampleBatch,
)
from .records import RecordWriter, corrections_dict
from .review import Review, review
from .site import Site
from .writeback import WriteOutcome, fold_corrections, put_back_corrections, wait_for_block, write_corrections

STATUSES = ("written", "no-go", "aborted", "link-error")
_BATCH_S = 0.05  # seconds of samples the runner handles at a time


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
    stamp: int | None = None

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {self.estimator!r} (available: {', '.join(ESTIMATORS)})")
        if self.align_seconds <= 0 or self.settle_seconds < 0:
            raise ValueError("--align-seconds must be positive and --settle-seconds not negative")
        PaperConfig(self.stages, self.stage_seconds, self.mark_seconds)  # validates the stage shape


@dataclass
class LiveView:
    """What a console shows; the runner updates it, a console reads it (a few times a second)."""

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
    bad_frames: int = 0
    measured_rate_hz: float = 0.0
    still: bool = True
    motion_events: int = 0
    restarts: int = 0
    status_word: int = 0
    fault_samples: int = 0
    verdict: str | None = None
    reasons: list[str] = field(default_factory=list)
    status: str | None = None

    @property
    def seconds_left(self) -> float:
        """Device seconds left in the current phase."""
        return max(self.phase_total - self.phase_done, 0) / self.rate_hz if self.rate_hz else 0.0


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


class Session:
    """One pre-launch session on an open link.

    Args:
        link: an open :class:`drivers.base.BlockLink`.
        profile: the device profile (identity to expect, review limits).
        site: the launch site.
        config: how to run.
        record: where the record goes (None: no record).
        on_event: called with every event (a dict); for JSON lines or a console log.
        confirm: asked before writing unless ``config.yes``; returns True to write.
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
        if len(batch):
            v.status_word = int(batch.status[-1])
            if len(batch) > 1 and self.dt:
                span = (int(batch.time_us[-1]) - int(batch.time_us[0])) % 2**32
                if span:
                    v.measured_rate_hz = (len(batch) - 1) / (span * 1e-6)
        now = time.monotonic()
        if self.record is not None and now - self._last_flush > 0.25:
            self.record.flush()
            self._last_flush = now

    def _take(self, n: int, check: Callable[[SampleBatch], None] | None = None) -> tuple[SampleBatch, int]:
        """Exactly ``n`` samples of the stream (device samples, however fast they come), and the
        stream index of the first. ``check`` sees each new piece (motion, status, live view)."""
        parts: list[SampleBatch] = []
        got = 0
        start = self._index
        idle_since = time.monotonic()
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
                self._check_continuity(b)  # a CANopen block that rebooted boots silent (pre-operational)
                if time.monotonic() - idle_since > 5.0:
                    raise ParameterError(0x05040000, 0x2010, 0, "the block stopped streaming (no sample for 5 s)")
                continue
            idle_since = time.monotonic()
            if got + len(b) > n:
                self._pending = b[n - got :]
                b = b[: n - got]
            parts.append(b)
            got += len(b)
            self._index += len(b)
            self.view.phase_done = got
            self._update_link_view(b)
            if check is not None:
                check(b)
        return SampleBatch.concat(parts), start

    def _raw(self, b: SampleBatch) -> tuple[np.ndarray, np.ndarray]:
        ident = self.view.identity
        return b.dv * ident["dv_lsb"], b.dth * ident["dth_lsb"]

    def _compensated(self, b: SampleBatch) -> tuple[np.ndarray, np.ndarray]:
        dv, dth = self._raw(b)
        assert self.lab is not None
        return compensate(dv, dth, self.dt, self.lab)

    def _count_faults(self, b: SampleBatch) -> None:
        """Samples unfit for calibration (ICD §1: bits 0, 1, 3) or taken while the block says its
        temperature is out of range or its stored coefficients fail their CRC (bits 4, 5)."""
        self._check_continuity(b)
        mask = STATUS_UNFIT | STATUS_TEMPERATURE | STATUS_CRC_MISMATCH
        unfit = int(np.count_nonzero(b.status & mask))
        if unfit:
            self.view.fault_samples += unfit
            bits = int(np.bitwise_or.reduce(b.status[(b.status & mask) != 0]))
            names = [t for bit, t in STATUS_NAMES.items() if bits & bit]
            self._event("status-fault", samples=unfit, bits=bits, meaning=names)

    def _check_continuity(self, b: SampleBatch) -> None:
        """A restart (sequence or block time jumping back, a CANopen boot-up) or a change of the
        sample period mid-countdown ends the session: the data no longer come from one power-up
        at one rate."""
        if not self._watching:
            return
        st = self.link.stats
        boots = getattr(self.link, "bootups", 0)
        if st.discontinuities > self._discontinuities or boots > self._bootups:
            self._discontinuities, self._bootups = st.discontinuities, boots
            raise SessionAborted(
                "the block restarted mid-countdown (its sequence counter jumped back or it sent a "
                "boot-up): its turn-on bias is new and its 0x2300 is gone; nothing was written"
            )
        if len(b) > 1 and self.dt:
            period = round(self.dt * 1e6)
            step = np.diff(b.time_us.astype(np.int64)) % 2**32
            seq = np.diff(b.seq.astype(np.int64)) % 65536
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
        ident = self.link.identity()
        p = self.profile
        if ident.name != p.device_name or ident.vendor_id != p.vendor_id or ident.product_code != p.product_code:
            self.wrong_device = True
            raise ParameterError(
                0x08000000,
                0x1008,
                0,
                f"this block is {ident.name!r} (vendor 0x{ident.vendor_id:08X}, "
                f"product 0x{ident.product_code:08X}), not a {p.name}",
            )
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
        if hasattr(self.link, "read_layout") and not self.link.layout:
            self.link.read_layout()  # CANopen: the TPDO mapping, from the block, before the stream starts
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
        """Wait for the spin motor, warm-up and a still block."""
        need = max(round(self.config.settle_seconds * self.view.rate_hz), 1)
        self._phase("settle", "waiting for the gyros to spin up and the block to be still", need)
        limits = self.profile.review
        waited = 0
        window: list[SampleBatch] = []
        while True:
            b, _ = self._take(max(round(self.view.rate_hz), 1))
            waited += len(b)
            ready = not np.any(b.status & (STATUS_SPIN_MOTOR | STATUS_WARM_UP))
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
                    return
                window = []
            self.view.phase_done = min(len(data), need)
            if waited * self.dt > self.config.settle_timeout_s:
                raise SessionAborted(f"the block was not still and ready within {self.config.settle_timeout_s:g} s")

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
        self._phase("write", "writing the corrections to 0x2300 and reading them back")
        start = self.view.identity.get("power_on_count")
        now = self._restarted()
        if now is not None:
            raise SessionAborted(stale.format(start, now) + "; nothing was written, run the session again")
        try:
            outcome = write_corrections(self.link, verdict.to_write, stamp, self.previous)
        except BaseException:  # Ctrl-C in the middle: put the old values back before leaving
            back = put_back_corrections(self.link, self.previous)
            self.outcome = back
            raise SessionAborted(f"interrupted while writing; {back.message}") from None
        now = self._restarted()
        if now is not None:  # a power cut during the write-back: 0x2300 must not hold a stale estimate
            back = put_back_corrections(self.link, self.previous)
            outcome = replace(back, message=stale.format(start, now) + f"; {back.message}")
        self._event(
            "written" if outcome.ok else "write-failed",
            message=outcome.message,
            holds=outcome.holds,
            holds_set=outcome.holds_set,
        )
        if outcome.ok and self.config.fold:
            self._phase("fold", "folding the corrections into the lab biases and storing (pre-operational)")
            self.link.stop_stream()
            folder = self.record.folder if self.record is not None else Path(".")
            outcome = fold_corrections(
                self.link, self.lab, verdict.to_write, folder / "coefficients-backup.toml", self.previous
            )
            self._event(
                "folded" if outcome.ok else "fold-failed",
                message=outcome.message,
                holds=outcome.holds,
                holds_set=outcome.holds_set,
            )
        return outcome

    # --- the whole session -----------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Run to the end; never raises for the outcomes of STATUSES (Ctrl-C included)."""
        status, message = "aborted", ""
        try:
            self._identify()
            self._phase("stream", "starting the stream")
            self.link.start_stream()
            lost_before = self.link.stats.lost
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
            self.verdict = verdict
            self.view.verdict = "GO" if verdict.go else "NO-GO"
            self.view.reasons = verdict.reasons
            self._event("review", go=verdict.go, reasons=verdict.reasons, items=[asdict(it) for it in verdict.items])
            if not verdict.go:
                status, message = "no-go", "NO-GO: nothing was written. " + "; ".join(verdict.reasons)
            else:
                if not self.config.yes:
                    self._phase("confirm", "waiting for the operator to confirm the write")
                    if self.confirm is None or not self.confirm(verdict):
                        raise SessionAborted("the operator did not confirm the write")
                self.outcome = self._write(verdict)
                status = "written" if self.outcome.ok else "link-error"
                message = self.outcome.message
        except (SessionAborted, KeyboardInterrupt) as exc:
            status, message = "aborted", str(exc) or "aborted by the operator (Ctrl-C)"
            if self.outcome is None and "nothing was written" not in message:
                message += "; nothing was written"
        except ParameterError as exc:
            status, message = "link-error", f"{exc}; nothing was written" if self.outcome is None else str(exc)
        except Exception as exc:
            from drivers.base import LinkError

            if not isinstance(exc, (LinkError, OSError)):
                raise
            status, message = "link-error", f"{exc}; nothing was written" if self.outcome is None else str(exc)
        self.view.status = status
        self.view.message = message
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
            if est.covariance is not None:
                out["corrections"]["covariance_si"] = est.covariance  # [f_b (m/s²), g_b (rad/s)], 6 × 6
            out["alignment"] = {
                "method": est.alignment.method,
                "azimuth_rad": est.alignment.azimuth_rad,
                "azimuth_sigma_rad": est.alignment.azimuth_sigma_rad,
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
                "block_holds_set": self.outcome.holds_set,  # "new", "old" or "unknown", read back
            }
            if self.outcome is not None and self.verdict is not None
            else None
        )
        return out
