"""The virtual block on a UART: a pseudo-terminal, or a loopback TCP port (``socket://``).

One thread serves the link: it answers READ/WRITE frames (VALUE/RESULT with the same tag) and
streams IMU_DATA frames while the block is operational. Pacing: ``speed=1.0`` streams in real
time, ``speed=k`` k times faster; ``speed=None`` streams as fast as the host reads (the next
frames are made only when the last ones have left, so a slow reader slows the block's device
time down instead of losing data).

Paced, the block keeps its own time as a real one does: a host that does not read (or reads
slower than the block sends) loses the frames beyond 64 kB in flight — it sees them lost by the
sequence counter — so a reply never waits behind more than those, not behind everything
streamed since the host last read.
:func:`line_share` says how much of a line rate a stream needs.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import os
import select
import socket
import termios
import time
from collections.abc import Callable

import numpy as np

from sinsbench.protocol import abort
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.uart_framing import (
    IMU_FRAME,
    READ,
    WRITE,
    FrameParser,
    encode_imu,
    encode_result,
    encode_value,
)
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.serving import ThreadedServer, open_pty, send_pending

IN_PROCESS_REPLY_TIMEOUT_S = 2.0
"""Reply timeout for a host link to a virtual block in the same process (the demo, ``accept``), s.
The ICD's 50 ms is what a real block's firmware meets; the virtual block's replies share the CPU
with the host's own threads, so on a loaded machine 50 ms would measure the load, not the block."""

UART_BITS_PER_BYTE = 10  # 8N1: a start bit, 8 data bits, a stop bit


def line_share(rate_hz: float, speed: float, baudrate: int) -> float:
    """Share of a UART line (``baudrate``, 8N1) that IMU_DATA frames at ``rate_hz`` × ``speed`` need."""
    return rate_hz * speed * IMU_FRAME * UART_BITS_PER_BYTE / baudrate


_MAX_BATCH = 64  # samples per write when unpaced
_MAX_IN_FLIGHT = 4096  # bytes: unpaced, the block runs ahead of the reader by at most this much
_PACED_IN_FLIGHT = 65536  # bytes: paced, frames beyond this many not taken by the host are lost


class UartBlockServer(ThreadedServer):
    """Serve ``block`` over a byte link. Create with :meth:`pty` or :meth:`tcp`, then :meth:`start`."""

    def __init__(self, block: VirtualBlock, speed: float | None = 1.0, seed: int = 0) -> None:
        super().__init__()
        self.block = block
        self.speed = speed
        self.url = ""
        self._rng = np.random.default_rng(seed)
        self._parser = FrameParser(known_types={READ: 4, WRITE: None})
        self._out = bytearray()
        self._replies: list[tuple[float, bytes]] = []
        self._fd: int | None = None  # pty master
        self._keep_fd: int | None = None  # pty slave, kept open so the master never sees EOF
        self._listener: socket.socket | None = None
        self._conn: socket.socket | None = None
        self.frames_sent = 0
        self.frames_dropped = 0  # paced: frames a full line could not take (the host did not read)
        self.requests = 0

    # --- transports ------------------------------------------------------------------------
    @classmethod
    def pty(cls, block: VirtualBlock, speed: float | None = 1.0, seed: int = 0) -> UartBlockServer:
        """On a new pseudo-terminal; ``url`` is the slave device path for pyserial."""
        srv = cls(block, speed, seed)
        srv._fd, srv._keep_fd, srv.url = open_pty()
        return srv

    @classmethod
    def tcp(cls, block: VirtualBlock, port: int = 0, speed: float | None = 1.0, seed: int = 0) -> UartBlockServer:
        """On a loopback TCP port (127.0.0.1 only); ``url`` is ``socket://127.0.0.1:PORT``."""
        srv = cls(block, speed, seed)
        lst = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            lst.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            lst.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 16384)
            lst.bind(("127.0.0.1", port))  # OSError EADDRINUSE on a busy port: the caller says so
            lst.listen(1)
        except BaseException:
            lst.close()
            raise
        lst.setblocking(False)
        srv._listener = lst
        srv.url = f"socket://127.0.0.1:{lst.getsockname()[1]}"
        return srv

    # --- lifetime --------------------------------------------------------------------------
    def _workers(self) -> list[tuple[Callable[[], None], str]]:
        return [(self._run, "sins-r1-uart")]

    def _close(self) -> None:
        for closer in (self._conn, self._listener):
            if closer is not None:
                with contextlib.suppress(OSError):
                    closer.close()
        for fd in (self._fd, self._keep_fd):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._fd = self._keep_fd = None

    # --- byte I/O --------------------------------------------------------------------------
    def _rx(self) -> bytes:
        if self._fd is not None:
            try:
                return os.read(self._fd, 65536)
            except (BlockingIOError, InterruptedError):
                return b""
            except OSError:
                return b""
        if self._conn is None and self._listener is not None:
            try:
                self._conn, _ = self._listener.accept()
                self._conn.setblocking(False)
                self._conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._out.clear()
            except (BlockingIOError, InterruptedError):
                return b""
        if self._conn is not None:
            try:
                data = self._conn.recv(65536)
            except (BlockingIOError, InterruptedError):
                return b""
            except OSError:
                data = b""
            if data == b"":
                with contextlib.suppress(OSError):
                    self._conn.close()
                self._conn = None
            return data or b""
        return b""

    def _tx(self) -> None:
        if not self._out:
            return
        if self._fd is not None:
            send_pending(functools.partial(os.write, self._fd), self._out)
        elif self._conn is not None:
            send_pending(self._conn.send, self._out)
        else:
            self._out.clear()

    def _in_flight(self) -> int:
        """Bytes written but not yet taken by the reader (our buffer plus the kernel's queue)."""
        queued = 0
        target = self._fd if self._fd is not None else self._conn
        if target is not None:
            with contextlib.suppress(OSError, ValueError):
                buf = fcntl.ioctl(target, termios.TIOCOUTQ, b"\0\0\0\0")
                queued = int.from_bytes(buf, "little")
        return len(self._out) + queued

    def _wait(self, timeout: float) -> None:
        fds = [x for x in (self._fd, self._conn, self._listener) if x is not None]
        wfds = [x for x in (self._fd, self._conn) if x is not None] if self._out else []
        if fds:
            with contextlib.suppress(OSError, ValueError):
                select.select(fds, wfds, [], timeout)
        else:
            time.sleep(timeout)

    # --- protocol --------------------------------------------------------------------------
    def _handle(self, data: bytes) -> None:
        _, frames = self._parser.feed(data)
        for fr in frames:
            self.requests += 1
            if self.block.dark:
                continue
            tag, index, sub = fr.address()
            power = self.block.power_on_counter
            try:
                if fr.ftype == READ:
                    reply = encode_value(tag, index, sub, self.block.read_raw(index, sub))
                else:
                    self.block.write_raw(index, sub, fr.body)
                    reply = encode_result(tag, index, sub, 0)
            except ParameterError as exc:
                reply = encode_result(tag, index, sub, exc.code)
            except Exception:  # a bug in the block must not kill the link
                reply = encode_result(tag, index, sub, abort.GENERAL)
            # The write cut the power (the power-on count moved: whatever the clock says by now, the
            # reply died with the power), the block is dark, or the fault hook loses the reply.
            if self.block.power_on_counter != power or self.block.dark or self.block.take_reply_drop():
                continue
            self._replies.append((time.monotonic() + self.block.faults.reply_delay_s, reply))

    def _stream(self, n: int) -> None:
        batch, idx = self.block.next_samples(n)
        keep = self.block.keep_mask(idx, self._rng)
        if self.speed is not None and self._in_flight() > _PACED_IN_FLIGHT:  # paced, and the host does not read
            self.frames_dropped += int(keep.sum())
            keep[:] = False  # lost, as on a line: the block's time goes on
        data = bytearray(encode_imu(batch[keep]))
        p = self.block.faults.corrupt_probability
        if p > 0:
            for k in np.flatnonzero(self._rng.random(int(keep.sum())) < p):
                pos = int(k) * IMU_FRAME + int(self._rng.integers(2, IMU_FRAME))
                data[pos] ^= 1 << int(self._rng.integers(0, 8))
        self._out += data
        self.frames_sent += int(keep.sum())

    def _run(self) -> None:
        t_ref = time.monotonic()
        dev_ref = self.block.sample_index
        paced = self.speed
        while not self._stop.is_set():
            data = self._rx()
            if data:
                self._handle(data)
            now = time.monotonic()
            due = [r for r in self._replies if r[0] <= now]
            if due:
                self._replies = [r for r in self._replies if r[0] > now]
                for _, reply in due:
                    self._out += reply
            blk = self.block
            streaming = blk.operational and not blk.dark
            if self.speed is None and self._listener is not None and self._conn is None:
                streaming = False  # unpaced and nobody connected: nobody to be as fast as
            if not streaming or self.speed != paced:  # a new pace (``speed`` set while serving) starts from now
                t_ref, dev_ref, paced = now, blk.sample_index, self.speed
            elif self.speed is None:
                if self._in_flight() < _MAX_IN_FLIGHT:
                    self._stream(_MAX_BATCH)
            else:
                if blk.sample_index < dev_ref:  # rebooted
                    t_ref, dev_ref = now, blk.sample_index
                target = dev_ref + int((now - t_ref) * blk.rate_hz * self.speed)
                n = min(target - blk.sample_index, 4 * _MAX_BATCH)
                if n > 0:
                    self._stream(n)
            self._tx()
            if self.speed is None and streaming and self._in_flight() < _MAX_IN_FLIGHT:
                continue
            self._wait(0.002)
