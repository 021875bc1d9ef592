"""Reading a session's sample stream, and everything checked on it as it comes.

:class:`StreamReader` takes exactly ``n`` device samples at a time however fast they come
(:meth:`~StreamReader.take`), works on tens of milliseconds of them at once, and keeps the live
view's link health current. On every piece it checks the stream's continuity (a restart or a
changed sample period ends the session; a repeated or late sample is told as what it is), counts
samples with a fault status bit or a reserved bit set, tells a lost CAN heartbeat, and ends the
countdown at once when the review can only say NO-GO (:class:`~sinsbench.session.outcomes.CertainNoGo`).
What the link supervision saw is turned into review reasons by :meth:`~StreamReader.supervision_reasons`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.coefficients import CoefficientSet
from sinsbench.core.error_model import compensate
from sinsbench.core.review_limits import ReviewLimits
from sinsbench.errors import StreamStoppedError
from sinsbench.link import BlockLink
from sinsbench.protocol.samples import (
    STATUS_CRC_MISMATCH,
    STATUS_NAMES,
    STATUS_RESERVED,
    STATUS_TEMPERATURE,
    STATUS_UNFIT,
    SampleBatch,
)
from sinsbench.session.outcomes import CertainNoGo, SessionAborted
from sinsbench.session.records import RecordWriter
from sinsbench.session.result import Window
from sinsbench.session.stops import NothingWritten
from sinsbench.session.view import LiveView

BATCH_S = 0.05
"""Seconds of samples the runner handles at a time."""
SILENT_S = 5.0
"""Seconds without a sample, while samples are awaited, after which the block has stopped streaming."""
TEMPERATURE_KEEP_S = 3600.0
"""Block seconds of temperature history kept for the warm-up rate."""


class TemperatureTrack:
    """The block's temperature as the stream carries it (UART: every frame; CANopen: 0x2011 polled,
    held between polls, NaN before the first): one point (block time, mean °C) per batch, for the
    warm-up rate. Block time is unwrapped from the samples' 32-bit µs counter."""

    def __init__(self) -> None:
        self._t: list[float] = []
        self._c: list[float] = []
        self._last_us: int | None = None
        self._wraps = 0
        self.last_c: float | None = None

    def add(self, b: SampleBatch) -> None:
        """Take the temperatures of a batch (non-empty)."""
        us = int(b.time_us[-1])
        if self._last_us is not None and us < self._last_us and self._last_us - us > 2**31:
            self._wraps += 1
        self._last_us = us
        ok = np.isfinite(b.temperature_c)
        if not np.any(ok):
            return
        t = (us + self._wraps * 2**32) * 1e-6
        c = float(np.mean(b.temperature_c[ok]))
        self._t.append(t)
        self._c.append(c)
        self.last_c = float(b.temperature_c[ok][-1])
        if self._t[0] < t - TEMPERATURE_KEEP_S:
            i = int(np.searchsorted(self._t, t - TEMPERATURE_KEEP_S))
            del self._t[:i], self._c[:i]

    def rate(self, window_s: float) -> float | None:
        """The least-squares rate of the temperature over the last
        ``window_s`` of block time, °C/s; None until the points span 90 % of the window."""
        if len(self._t) < 3:
            return None
        t = np.asarray(self._t)
        sel = t >= t[-1] - window_s
        ts, cs = t[sel], np.asarray(self._c)[sel]
        if ts.size < 3 or ts[-1] - ts[0] < 0.9 * window_s:
            return None
        tm = ts - ts.mean()
        return float(tm @ (cs - cs.mean()) / (tm @ tm))


def window(b: SampleBatch, start: int, align: int | None = None, n: int | None = None) -> Window:
    """Where the window ``b`` lies: its stream positions from ``start``, and its first and last
    samples' (sequence, block time), by which a replay finds it in the capture whatever came before
    (``n``: its length, where ``b`` holds only its ends, :meth:`StreamReader.take` ``keep=False``)."""
    return Window(
        start,
        start + (len(b) if n is None else n),
        (int(b.seq[0]), int(b.time_us[0])),
        (int(b.seq[-1]), int(b.time_us[-1])),
        align,
    )


class StreamReader:
    """The stream of one session on an open link (:class:`drivers.base.BlockLink`).

    Args:
        link: the open link.
        view: the live view it keeps current.
        limits: the profile's review limits (samples lost that make a NO-GO certain).
        event: reports an event (kind, then its data).
        abort: set from another thread to stop at the next piece.
        record: the record, flushed a few times a second (None: no record).
        run_to_end: never end the countdown early on a certain NO-GO.
    """

    def __init__(
        self,
        link: BlockLink,
        view: LiveView,
        limits: ReviewLimits,
        event: Callable[..., None],
        abort: threading.Event,
        record: RecordWriter | None = None,
        run_to_end: bool = False,
    ) -> None:
        self.link = link
        self.view = view
        self.limits = limits
        self._event = event
        self._abort = abort
        self.record = record
        self.run_to_end = run_to_end
        self.dt = 0.0  # s, known once the identity is read
        self.lab: CoefficientSet | None = None  # the lab set the samples are compensated with
        self.index = 0  # samples taken from the stream so far
        self._pending = SampleBatch.empty()
        self._last_flush = 0.0
        self._discontinuities = 0
        self._bootups = 0
        self._watching = False
        self._heartbeat_lost = 0  # the link's count the session has reported so far
        self._reserved_bits = 0  # reserved status bits (8–15) seen in the session's samples
        self._reserved_samples = 0
        self._repeats = (link.stats.duplicates, link.stats.reordered)  # what the session has told so far
        self._reordered0 = link.stats.reordered  # the link's count before this session
        self.lost_before: int | None = None  # link.stats.lost when this session's stream started
        self.heartbeat_before = 0  # link.stats.heartbeat_lost when this session's stream started
        self.temperature = TemperatureTrack()

    # --- the stream ---------------------------------------------------------------------------
    def started(self) -> None:
        """The session's stream has started: what is lost or missed from here is this session's."""
        st = self.link.stats
        self.heartbeat_before = st.heartbeat_lost
        self.lost_before = self.view.lost_base = st.lost  # a certain NO-GO ends the countdown early

    def watch(self) -> None:
        """From here a restart of the block ends the session (the countdown has begun)."""
        self._discontinuities = self.link.stats.discontinuities
        self._bootups = self.link.bootups
        self._heartbeat_lost = self.link.stats.heartbeat_lost
        self._watching = True

    def drop_pending(self) -> None:
        """Forget the samples read ahead (after a bump the stage starts on fresh samples)."""
        self._pending = SampleBatch.empty()

    def update_view(self, batch: SampleBatch) -> None:
        """The view's link health after reading ``batch`` (possibly empty); flush the record."""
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
            self.temperature.add(batch)
            v.temperature_c = self.temperature.last_c
            if len(batch) > 1 and self.dt:
                span = (int(batch.time_us[-1]) - int(batch.time_us[0])) % 2**32
                if span:
                    v.measured_rate_hz = (len(batch) - 1) / (span * 1e-6)
        now = time.monotonic()
        if self.record is not None and now - self._last_flush > 0.25:
            self.record.flush()
            self._last_flush = now

    def read(self, timeout: float) -> SampleBatch:
        """Whatever the link has within ``timeout`` s (while the session waits, not measuring):
        counted as taken, the view kept current."""
        b: SampleBatch = self.link.read_samples(timeout=timeout)
        self.index += len(b)
        self.update_view(b)
        return b

    def take(
        self, n: int, check: Callable[[SampleBatch], None] | None = None, progress: bool = True, keep: bool = True
    ) -> tuple[SampleBatch, int]:
        """Exactly ``n`` samples of the stream (device samples, however fast they come), and the
        stream index of the first. ``check`` sees each new piece (motion, status, live view);
        ``progress=False`` leaves the view's phase progress to the caller. ``keep=False``: the
        samples are not kept (``check`` keeps what it needs of them), the batch returned holds only
        the first and the last (the window's ends, :func:`window`)."""
        parts: list[SampleBatch] = []
        last = SampleBatch.empty()
        got = 0
        start = self.index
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
                want = min(n - got, round(BATCH_S * self.view.rate_hz)) if self.view.rate_hz else 0
                if 0 < len(b) < want:
                    time.sleep(BATCH_S)
                    b = SampleBatch.concat([b, self.link.read_samples(timeout=0.0)])
            if not len(b):
                self.update_view(b)  # the heartbeat, and how long the link has been silent
                self.check_continuity(b)  # a CANopen block that rebooted boots silent (pre-operational)
                if time.monotonic() - idle_since > SILENT_S:
                    raise StreamStoppedError(SILENT_S)
                continue
            idle_since = time.monotonic()
            if got + len(b) > n:
                self._pending = b[n - got :]
                b = b[: n - got]
            if keep or not parts:
                parts.append(b if keep else b[:1])
            last = b
            got += len(b)
            self.index += len(b)
            if progress:
                self.view.phase_done = got
            self.update_view(b)
            if check is not None:
                check(b)
            self.check_certain_no_go()
        self.view.expect_data = False
        if not keep and n:
            parts.append(last[-1:])
        return SampleBatch.concat(parts), start

    # --- the samples, in SI -------------------------------------------------------------------
    def raw(self, b: SampleBatch) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Raw increments (counts × the block's LSBs), m/s and rad."""
        ident = self.view.identity
        return b.dv * ident["dv_lsb"], b.dth * ident["dth_lsb"]

    def compensated(self, b: SampleBatch) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Increments compensated with the lab set, m/s and rad."""
        dv, dth = self.raw(b)
        assert self.lab is not None
        return compensate(dv, dth, self.dt, self.lab)

    # --- the checks ---------------------------------------------------------------------------
    def check_certain_no_go(self) -> None:
        """End the countdown at once when the review can only say NO-GO (unless ``run_to_end``):
        more samples lost since the stream started than the profile accepts, or a fault sample."""
        if self.run_to_end or self.lost_before is None:
            return
        lim = self.limits
        reasons = []
        lost = self.link.stats.lost - self.lost_before
        if lost > lim.max_lost_samples:
            reasons.append(f"{lost} samples were lost (at most {lim.max_lost_samples} accepted)")
        if self.view.fault_samples:
            reasons.append(
                f"{self.view.fault_samples} samples carried a fault status bit (sensor fault, over-range, "
                "temperature out of range or a coefficient CRC mismatch)"
            )
        if reasons:
            raise CertainNoGo(reasons)

    def count_faults(self, b: SampleBatch) -> None:
        """Samples unfit for calibration (ICD §1: bits 0, 1, 3), taken while the block says its
        temperature is out of range or its stored coefficients fail their CRC (bits 4, 5), or with
        a reserved bit set (8–15, which the ICD says read 0: the block is not speaking the ICD)."""
        self.check_continuity(b)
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

    def check_continuity(self, b: SampleBatch) -> None:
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
            said = [e for e in self.link.events if e.startswith("heartbeat lost")]
            self._event("heartbeat-lost", count=st.heartbeat_lost, message=said[-1] if said else "heartbeat lost")
        boots = self.link.bootups
        if st.discontinuities > self._discontinuities or boots > self._bootups:
            jumps = self.link.sequence.jumps
            how = (
                "it sent a boot-up"
                if boots > self._bootups
                else f"its sequence counter jumped back: {jumps[-1]}"
                if jumps
                else "its sequence counter jumped back"
            )
            self._discontinuities, self._bootups = st.discontinuities, boots
            raise NothingWritten(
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
                raise NothingWritten(
                    f"the block's sample period changed: {int(step[i])} µs between samples "
                    f"{int(b.seq[i])} and {int(b.seq[i + 1])}, {period} µs expected at "
                    f"{self.view.rate_hz:g} Hz; nothing was written"
                )

    def supervision_reasons(self) -> list[str]:
        """What the link supervision saw during the session that makes it a NO-GO: a heartbeat lost
        (the node's own liveness failed while its PDOs went on: what it will do with a write cannot
        be trusted), samples that came out of order, or samples with reserved status bits (not
        this ICD's block)."""
        reasons = []
        lost = self.link.stats.heartbeat_lost - self.heartbeat_before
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
        return reasons
