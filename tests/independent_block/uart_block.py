"""The independent SINS-R1 served over a pseudo-terminal (ICD §3).

The host opens :attr:`UartBlock.port` (the pty's slave path) with pyserial. One thread reads
requests from the master side and answers each at once (or ``late_replies_s`` later), between two
chunks of ``IMU_DATA`` frames that the transmit thread writes. Unpaced (``speed=None``) the stream
goes as fast as the reader takes it; paced, at ``speed`` × real time. Either way the block keeps at
most ``MAX_UNREAD`` bytes unread by the host, as a real line at 921600 baud holds little: an
answer never waits behind more than ~50 frames.
"""

from __future__ import annotations

import binascii
import contextlib
import fcntl
import os
import select
import struct
import termios
import threading
import time
import tty

from .block import Abort, IndependentBlock
from .threads import Threaded

SYNC = b"\xa5\x5a"
IMU_DATA, READ, WRITE, VALUE, RESULT = 0x01, 0x10, 0x11, 0x90, 0x91
CHUNK = 10  # samples per write in unpaced mode
MAX_UNREAD = 2048  # unpaced: bytes the host may leave unread before the block waits (~50 frames)


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0)."""
    return binascii.crc_hqx(data, 0xFFFF)


def frame(ftype: int, payload: bytes) -> bytes:
    """One UART frame: sync, type, length, payload, CRC (little-endian) over type..payload."""
    body = bytes([ftype, len(payload)]) + payload
    return SYNC + body + struct.pack("<H", crc16_ccitt_false(body))


def imu_frame(seq: int, t_us: int, dv: tuple[int, ...], dth: tuple[int, ...], status: int, temp: int) -> bytes:
    return frame(IMU_DATA, struct.pack("<HI3i3iHhH", seq, t_us, *dv, *dth, status, temp, 0))


class UartBlock(Threaded):
    """Serve an :class:`IndependentBlock` on a pty.

    Args:
        block: the block (built with ``link="uart"``).
        speed: ``None`` unpaced (the block keeps at most ``MAX_UNREAD`` bytes unread by the host,
            so an answer is never queued behind more than a real line would hold); else samples
            at ``speed`` × the sample rate (1 = real time).
        late_replies_s: every answer is sent this long after its request came.
    """

    def __init__(self, block: IndependentBlock, speed: float | None = None, late_replies_s: float = 0.0) -> None:
        super().__init__([(self._rx, "indep-uart-rx"), (self._tx, "indep-uart-tx")])
        self.block = block
        self.speed = speed
        self.late_replies_s = late_replies_s
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline until the host opens it
        os.set_blocking(self.master, False)
        self.port = os.ttyname(self._slave)
        self._write_lock = threading.Lock()  # one writer at a time: frames are never interleaved
        self._rx_buf = bytearray()
        self.requests = 0
        self.bad_requests = 0
        block.on_power_cycle = self._on_power_cycle

    def _end(self) -> None:
        for fd in (self.master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def _on_power_cycle(self) -> None:
        self._rx_buf.clear()  # a request half received is lost with the power

    # --- receive ---------------------------------------------------------------------------
    def _rx(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.master], [], [], 0.05)
                if not ready:
                    continue
                data = os.read(self.master, 4096)
            except OSError:
                time.sleep(0.01)  # no host on the slave side yet / it closed: keep serving
                continue
            if self.block.cable_pulled:
                continue  # nothing reaches the block
            self._rx_buf += data
            self._parse()

    def _parse(self) -> None:
        buf = self._rx_buf
        while True:
            start = buf.find(SYNC)
            if start < 0:
                del buf[: max(len(buf) - 1, 0)]
                return
            del buf[:start]
            if len(buf) < 4:
                return
            n = buf[3]
            if len(buf) < 6 + n:
                return
            body = bytes(buf[2 : 4 + n])
            (crc,) = struct.unpack("<H", buf[4 + n : 6 + n])
            if crc != crc16_ccitt_false(body):
                self.bad_requests += 1
                del buf[:1]  # hunt for the next sync
                continue
            del buf[: 6 + n]
            self._handle(body[0], body[2:])

    def _handle(self, ftype: int, payload: bytes) -> None:
        if ftype not in (READ, WRITE) or len(payload) < 4:
            self.bad_requests += 1
            return
        self.requests += 1
        _tag, index, sub = struct.unpack("<BHB", payload[:4])
        head = payload[:4]
        reply: bytes | None
        if ftype == READ:
            try:
                value = self.block.read(index, sub)
                reply = frame(VALUE, head + value[:32])
            except Abort as exc:
                reply = frame(RESULT, head + struct.pack("<I", exc.code))
        else:
            try:
                landed = self.block.write(index, sub, payload[4:])  # False: power lost, no answer
                reply = frame(RESULT, head + struct.pack("<I", 0)) if landed else None
            except Abort as exc:
                reply = frame(RESULT, head + struct.pack("<I", exc.code))
        if reply is not None:
            # Answered from this thread, between two chunks of the stream (the host sends one
            # request at a time, so a late answer may hold this thread).
            if self.late_replies_s:
                time.sleep(self.late_replies_s)
            self._write_all(reply)

    # --- transmit --------------------------------------------------------------------------
    def _write_all(self, data: bytes) -> None:
        with self._write_lock:
            self._write_locked(data)

    def _write_locked(self, data: bytes) -> None:
        view = memoryview(data)
        while view and not self._stop.is_set():
            try:
                _, ready, _ = select.select([], [self.master], [], 0.05)
                if not ready:
                    continue
                n = os.write(self.master, view)
            except BlockingIOError:
                continue
            except OSError:
                time.sleep(0.01)
                continue
            view = view[n:]

    def _unread(self) -> int:
        """Bytes written to the line that the host has not read yet."""
        try:
            return struct.unpack("i", fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0"))[0]
        except OSError:
            return 0

    def _tx(self) -> None:
        t0 = time.monotonic()
        sent = 0  # samples sent since t0 (paced mode)
        while not self._stop.is_set():
            if self.block.cable_pulled:
                time.sleep(0.01)
                continue
            block = self.block
            n = 0
            if not block.operational:
                t0, sent = time.monotonic(), 0
            elif self._unread() < MAX_UNREAD:  # paced too: a real line holds only so much
                if self.speed is None:
                    n = CHUNK
                else:
                    due = int((time.monotonic() - t0) * self.speed * block.rate_hz)
                    n = min(max(due - sent, 0), 5 * CHUNK)
                    sent += n
            if n:
                self._write_all(b"".join(imu_frame(*s) for s in block.produce(n)))
            else:
                time.sleep(0.001)
