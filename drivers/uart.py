"""The SINS-R1 UART link (ICD §3) over any pyserial URL: a device node, ``socket://host:port``
(serial-to-Ethernet), a pseudo-terminal.

A reader thread takes bytes as they come, hands them to the bulk frame parser, queues samples
and routes VALUE/RESULT replies to the waiting request by tag. Parameter access: one request at
a time; each try waits ``reply_timeout`` (50 ms, ICD §3) for the reply with its tag; a lost reply
is retried, but a write is never applied twice in effect: before a write is sent again the value
is read back, and a store is re-sent only if the coefficient revision shows it did not happen.

A reply's lateness is judged on when the reader looked at the line, not on when the waiting
thread woke: the reader stamps each read with the time it began (every byte that had arrived by
then is in it). A reply is on time unless the reader had already looked after the window's end
without finding it; a window that ends before the reader has looked again is waited out for up
to ``host_grace_s`` more (the host was late, not the block), and only a look after the window
with no reply in it is the block's silence.
"""

from __future__ import annotations

import contextlib
import math
import select
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import serial

from sinsbench.errors import BadFrameError
from sinsbench.files.eds import load_od
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.od import ObjectDictionary
from sinsbench.protocol.samples import SampleBatch
from sinsbench.protocol.uart_framing import RESULT, VALUE, Frame, FrameParser, encode_read, encode_write

from .base import HOST_GRACE_S, LinkError, Miss, RetryingLink, reply_wait
from .lock import BlockLock, PortBusyError, uart_lock_key

BAUDRATE = 921600
REPLY_TIMEOUT_S = 0.05
READ_BATCH_S = 0.02
"""While no reply is awaited, the reader takes what came every 20 ms (a 1000 Hz block: ~20 frames
a read), not as each frame or each 10 ms poll comes: a 1000 Hz stream over ``socket://`` cost the
reader 6 % of a core at ~90 reads a second (pyserial's read loop alone 2.6 %). A request wakes it at
once. 20 ms of the fastest line (921600 baud) is 1.8 kB, under a tty's 4 kB input buffer."""


class UartLink(RetryingLink):
    """Host side of the UART link.

    Args:
        url: pyserial URL or device path.
        baudrate: line rate (921600 for a SINS-R1).
        reply_timeout: seconds to wait for each reply (ICD: 50 ms).
        retries: tries after the first, for a request that got no reply.
        od: the object dictionary, the profile's EDS plus 0x2001 (default: the shipped SINS-R1 one).
        reconnect_s: how long to keep reopening a port that failed (a pulled cable), s; 0: never.
        host_grace_s: how long past a reply window to wait for the host's own reader, s.
    """

    def __init__(
        self,
        url: str,
        baudrate: int = BAUDRATE,
        reply_timeout: float = REPLY_TIMEOUT_S,
        retries: int = 3,
        od: ObjectDictionary | None = None,
        reconnect_s: float = 10.0,
        host_grace_s: float = HOST_GRACE_S,
    ) -> None:
        super().__init__(od or load_od(uart=True), retries, reply_timeout)
        self.url = url
        self.baudrate = baudrate
        self.parser = FrameParser()
        self._port: serial.SerialBase | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()  # a request was sent (or the link closes): read now
        self._samples: deque[SampleBatch] = deque()
        self._have_samples = threading.Condition()
        self._reply_lock = threading.Condition()
        self._pending: tuple[int, int, int] | None = None
        self._deadline = math.inf  # the end of the awaited reply's window (monotonic, s)
        self._seen = -math.inf  # every byte that had arrived by this time has been parsed (monotonic, s)
        self._reconnecting = False
        self._reply: Frame | None = None
        self._tag = 0
        self._error: Exception | None = None
        self.raw_sink: Callable[[bytes], None] | None = None  # gets every received byte (the record)
        self._capture_lock = threading.Lock()
        self._queued = 0
        self.max_queue = 2000  # samples read but not yet taken; beyond it the reader waits
        self.reconnect_s = reconnect_s
        self._block_lock: BlockLock | None = None
        self.host_grace_s = host_grace_s
        self.reader_gate = threading.Lock()
        """Held by the reader through each read of the line; whoever else holds it stops the reader
        between reads (how a test starves the host's reader without loading the machine)."""

    # --- lifetime --------------------------------------------------------------------------
    def _open_port(self) -> serial.SerialBase:
        """The port, opened exclusively where pyserial can (a device node: ``flock`` on it). A URL
        port reads without blocking (timeout 0): :meth:`_read_some` waits itself."""
        if "://" in self.url:
            return serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0)
        return serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.01, exclusive=True)

    def open(self) -> None:
        """Take the port's lock (:class:`~drivers.lock.PortBusyError` at once when another process
        holds it), then open the port exclusively; LinkError when it cannot be opened."""
        if self._block_lock is None:
            self._block_lock = BlockLock(uart_lock_key(self.url), f"UART {self.url}")
        self._block_lock.acquire()
        try:
            self._port = self._open_port()
        except (serial.SerialException, ValueError, OSError) as exc:
            self._block_lock.release()
            if "exclusively lock" in str(exc):
                raise PortBusyError(f"UART {self.url}", "another program (it opened the device exclusively)") from None
            raise LinkError(f"cannot open UART {self.url!r}: {exc}") from None
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name="sins-r1-uart-rx", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._port is not None:
            with contextlib.suppress(Exception):
                self._port.close()
            self._port = None
        if self._block_lock is not None:
            self._block_lock.release()

    # --- reader ----------------------------------------------------------------------------
    def _reconnect(self, exc: Exception) -> bool:
        """The port failed (a cable pulled, a serial server gone): reopen it for up to
        ``reconnect_s``; True when it is back (counted in ``stats.reconnects``)."""
        self._reconnecting = True  # a request that waits meanwhile is not waiting on a late host
        try:
            return self._reopen(exc)
        finally:
            self._reconnecting = False

    def _reopen(self, exc: Exception) -> bool:
        self.events.append(f"UART {self.url!r} lost: {exc}; reconnecting")
        with contextlib.suppress(Exception):
            self._port.close()  # type: ignore[union-attr]
        end = time.monotonic() + self.reconnect_s
        while not self._stop.is_set() and time.monotonic() < end:
            try:
                self._port = self._open_port()
            except (serial.SerialException, ValueError, OSError):
                time.sleep(0.2)
                continue
            with self._capture_lock:
                self.parser.reset()  # a frame cut by the break is not completed by new bytes
            self.stats.reconnects += 1
            self.events.append(f"UART {self.url!r} back")
            return True
        return False

    def _reader(self) -> None:
        while not self._stop.is_set():
            if self._queued > self.max_queue and self._pending is None:
                time.sleep(0.005)  # backpressure: the block waits for the reader (unless a reply is awaited)
                continue
            if self._pending is None:
                self._wake.wait(READ_BATCH_S)  # let a batch gather; a request sent ends the wait
                self._wake.clear()
            with self.reader_gate:
                if not self._read_once_more():
                    return

    def _read_once_more(self) -> bool:
        """One read of the line, parsed and delivered; False when the port failed for good."""
        if self._stop.is_set():
            return True
        port = self._port
        assert port is not None
        looked = time.monotonic()  # every byte that has arrived by now is in this read
        try:
            data = self._read_some(port)
        except (serial.SerialException, OSError) as exc:
            if self.reconnect_s > 0 and self._reconnect(exc):
                return True
            self._error = LinkError(f"UART {self.url!r} failed: {exc}")
            with self._have_samples:
                self._have_samples.notify_all()
            with self._reply_lock:
                self._reply_lock.notify_all()
            return False
        if not data:
            self._looked(looked)
            return True
        with self._capture_lock:  # the record sees exactly the bytes the live parser sees
            if self.raw_sink is not None:
                self.raw_sink(data)
            imu, frames = self.parser.feed(data)
            self._deliver(imu, frames)
            self._looked(looked)
        return True

    def _looked(self, at: float) -> None:
        """The read that began at ``at`` is parsed: a waiting request may now judge its window."""
        with self._reply_lock:
            self._seen = at
            if self._pending is not None:
                self._reply_lock.notify_all()

    def _read_some(self, port: serial.SerialBase) -> bytes:
        """What came, after at most 10 ms. A device node or pty counts its waiting bytes: return at
        once when one is there, with all that wait (a reply is not held back by the poll:
        ``read(4096)`` waited out 10 ms of the ICD's 50 ms reply window every time). A URL port
        (``socket://``) reads without blocking: all that waits, after waiting up to 10 ms for a first
        byte on its socket (``fileno``), or 1 ms where the URL's handler has none."""
        if "://" not in self.url:
            data = port.read(port.in_waiting or 1)
            if data and port.in_waiting:
                data += port.read(port.in_waiting)
            return data
        data = port.read(65536)
        if data or self._stop.is_set():
            return data
        try:
            fd = port.fileno()
        except (AttributeError, NotImplementedError, OSError):
            time.sleep(0.001)
        else:
            select.select([fd], [], [], 0.01)
        return port.read(65536)

    def _deliver(self, imu: SampleBatch, frames: list[Frame]) -> None:
        ps = self.parser.stats
        self.stats.bad_frames = ps.dropped
        self.stats.resyncs = ps.resyncs
        self.stats.garbage_bytes = ps.garbage_bytes
        if len(imu):
            imu = self._count_sequence(imu)
        if len(imu):
            with self._have_samples:
                self._samples.append(imu)
                self._queued += len(imu)
                self._have_samples.notify_all()
        for fr in frames:
            self._on_reply(fr)

    def _on_reply(self, fr: Frame) -> None:
        if fr.ftype not in (VALUE, RESULT) or len(fr.payload) < 4:
            return
        with self._reply_lock:
            # _seen is still the previous read's start: the reply was not there then. If that was
            # after the window, the reply came late; if not, it may have come in time.
            if self._pending is not None and fr.address() == self._pending and self._seen < self._deadline:
                self._reply = fr
                self._reply_lock.notify_all()
            else:
                self.stats.late_replies += 1

    def start_capture(self, sink: Callable[[bytes], None]) -> None:
        """From now on every received byte also goes to ``sink``; samples received before are
        dropped (and a half-received frame with them), so the stream a caller reads from here on
        is exactly the one the capture decodes to."""
        with self._capture_lock:
            self.raw_sink = sink
            self.parser.reset()
            self.sequence.reset()  # what was dropped here is not a loss of the link
            with self._have_samples:
                self._samples.clear()
                self._queued = 0

    def stop_capture(self, sink: Any) -> None:
        """Stop sending received bytes to ``sink`` (when it is the one capturing)."""
        with self._capture_lock:
            if self.raw_sink is sink:
                self.raw_sink = None

    # --- stream ----------------------------------------------------------------------------
    def start_stream(self) -> None:
        self.sequence.reset()
        self.write(*self.od.objects.stream_state, 1)

    def stop_stream(self) -> None:
        self.write(*self.od.objects.stream_state, 0)

    def read_samples(self, timeout: float = 0.1, max_samples: int | None = None) -> SampleBatch:
        deadline = time.monotonic() + timeout
        with self._have_samples:
            while not self._samples:
                if self._error is not None:
                    raise self._error
                left = deadline - time.monotonic()
                if left <= 0:
                    return SampleBatch.empty()
                self._have_samples.wait(left)
            out = []
            count = 0
            while self._samples and (max_samples is None or count < max_samples):
                b = self._samples.popleft()
                self._queued -= len(b)
                if max_samples is not None and count + len(b) > max_samples:
                    keep = max_samples - count
                    self._samples.appendleft(b[keep:])
                    self._queued += len(b) - keep
                    b = b[:keep]
                out.append(b)
                count += len(b)
        return SampleBatch.concat(out)

    # --- parameters ------------------------------------------------------------------------
    def _transact(self, frame_for_tag: Callable[[int], bytes], index: int, sub: int) -> Frame | None:
        """Send one request and wait for its reply; None on time-out."""
        port = self._port
        if port is None:
            raise LinkError("the UART link is not open")
        if self._error is not None:
            raise self._error
        self._tag = self._tag % 255 + 1
        tag = self._tag
        with self._reply_lock:
            self._pending = (tag, index, sub)
            self._deadline = math.inf
            self._reply = None
        dropped = self.parser.stats.dropped
        try:
            port.write(frame_for_tag(tag))
        except (serial.SerialException, OSError) as exc:
            with self._reply_lock:
                self._pending = None
            raise LinkError(f"UART {self.url!r} failed: {exc}") from None
        self._wake.set()  # the reader reads at once while the reply is awaited
        with self._reply_lock:
            deadline = self._deadline = time.monotonic() + self.reply_window_s  # from when the request left
            host_late = self._await_reply(deadline)
            reply, self._pending, self._deadline = self._reply, None, math.inf
        behind = time.monotonic() - deadline  # how long after its window the reply was taken, or given up
        if reply is not None or host_late:
            self.tries.host_late_max_s = max(self.tries.host_late_max_s, behind)
            self.tries.host_late_replies += reply is not None and behind > 0
        if reply is None:
            self.stats.timeouts += 1
            noisy = self.parser.stats.dropped > dropped
            self._miss = Miss.HOST_LATE if host_late else Miss.NOISE if noisy else Miss.SILENT
        return reply

    def _reader_reads(self) -> bool:
        """Whether the reader is reading the line (not reconnecting, failed, stopped or gone):
        only then can it be late."""
        alive = self._thread is not None and self._thread.is_alive()
        return alive and not (self._reconnecting or self._stop.is_set() or self._error is not None)

    def _await_reply(self, deadline: float) -> bool:
        """Wait (holding ``_reply_lock``) for the reply, or until the reader has looked at the line
        after ``deadline`` without it; True when the host's grace ran out first (the reader had
        not looked since before the deadline: the host was late)."""
        while self._reply is None:
            step = reply_wait(time.monotonic(), deadline, self._seen, self._reader_reads(), self.host_grace_s)
            if isinstance(step, Miss):
                return step is Miss.HOST_LATE
            self._reply_lock.wait(step)
        return False

    def _send_read(self, index: int, sub: int) -> tuple[bool, bytes]:
        reply = self._transact(lambda tag: encode_read(tag, index, sub), index, sub)
        if reply is None:
            return False, b""
        if reply.ftype == RESULT:
            raise ParameterError(reply.code, index, sub)
        return True, reply.body

    def _send_write(self, index: int, sub: int, data: bytes) -> bool:
        reply = self._transact(lambda tag: encode_write(tag, index, sub, data), index, sub)
        if reply is None:
            return False
        if reply.ftype != RESULT:
            raise BadFrameError(f"0x{index:04X} sub {sub}: the block answered a WRITE with a VALUE")
        if reply.code:
            raise ParameterError(reply.code, index, sub)
        return True
