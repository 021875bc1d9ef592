"""An emulated slcan (Lawicel ASCII) USB-CAN adapter on a pseudo-terminal, bridged to a python-can
bus: the virtual block's CAN bus reached from another process through python-can's own ``slcan``
interface (``-i slcan -c /dev/pts/N -b 1000000``), as a bench reaches a real block through a
CANable-class adapter, with no kernel CAN.

The adapter speaks the commands python-can's ``slcanBus`` and common tools send: ``O`` open,
``L`` open listen-only, ``C`` close, ``S0``–``S8`` bit rate (closed only), ``s`` BTR registers,
``t``/``T`` send a standard/extended data frame, ``r``/``R`` remote frames, ``V``/``v``
versions, ``N`` serial number, ``F`` status flags, ``Z`` time stamps (off), an empty command;
each answered ``\\r`` (or ``z\\r``/``Z\\r`` for a sent frame), an unknown or refused one BEL
(``\\a``). While open, every frame of the bus goes to the host as ``tIIILDD…\\r`` (``T…`` for an
extended ID, ``r``/``R`` remote); error frames are not forwarded.
"""

from __future__ import annotations

import contextlib
import functools
import os
import select
import threading
from collections.abc import Callable, Iterator

import can

from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.can_server import BUS_BITRATE, CanBlockServer
from sinsbench.sim.serving import ThreadedServer, open_pty, send_pending

OK, ERROR = b"\r", b"\a"
BITRATES = {0: 10_000, 1: 20_000, 2: 50_000, 3: 100_000, 4: 125_000, 5: 250_000, 6: 500_000, 7: 750_000, 8: 1_000_000}
"""The ``Sn`` codes and their bit rates, bit/s (Lawicel)."""
VERSION = b"V1013\r"
SERIAL = b"NSINS\r"
_DRAIN = 512  # frames forwarded to the host in one write at most


class SlcanAdapter(ThreadedServer):
    """An slcan adapter on a new pseudo-terminal (:attr:`device`), bridged to the python-can bus
    ``interface``/``channel`` (the virtual block's: by default a ``virtual`` bus of this process).

    Args:
        channel: the python-can channel of the bus the adapter sits on.
        interface: its python-can interface.
        bitrate: the bus's bit rate, bit/s; an ``Sn`` for another is refused (BEL), as a
            mismatched adapter would see only errors.
    """

    def __init__(self, channel: str, interface: str = "virtual", bitrate: int = 1_000_000) -> None:
        super().__init__()
        self.bitrate = bitrate
        self.bus = can.Bus(interface=interface, channel=channel)
        self._fd, self._keep_fd, self.device = open_pty()  # the slave kept open: no hang-up
        self.is_open = False
        self.frames_to_host = 0
        self.frames_from_host = 0
        self._out = bytearray()  # bytes for the host not yet written (the pty full)
        self._lock = threading.Lock()

    def options(self) -> str:
        """The python-can options that reach the bus through this adapter."""
        return f"-i slcan -c {self.device} -b {self.bitrate}"

    # --- lifetime --------------------------------------------------------------------------
    def _workers(self) -> list[tuple[Callable[[], None], str]]:
        return [(self._from_host, "slcan-rx"), (self._to_host, "slcan-tx")]

    def _close(self) -> None:
        for fd in (self._fd, self._keep_fd):
            with contextlib.suppress(OSError):
                os.close(fd)
        with contextlib.suppress(Exception):
            self.bus.shutdown()

    # --- host → bus ------------------------------------------------------------------------
    def _from_host(self) -> None:
        buf = b""
        while not self._stop.is_set():
            ready, _, _ = select.select([self._fd], [], [], 0.05)
            if not ready:
                continue
            try:
                chunk = os.read(self._fd, 4096)
            except BlockingIOError:
                continue
            except OSError:
                return
            buf += chunk
            *commands, buf = buf.split(b"\r")
            replies = b"".join(self.command(c.lstrip(b"\n")) for c in commands)
            if replies:
                self._send_to_host(replies)

    def command(self, c: bytes) -> bytes:
        """One command (without its ``\\r``); the adapter's reply."""
        op, arg = c[:1], c[1:]
        try:
            if op in (b"t", b"T", b"r", b"R"):
                if not self.is_open:
                    return ERROR
                self.bus.send(_parse_frame(op, arg))
                self.frames_from_host += 1
                return b"z\r" if op in (b"t", b"r") else b"Z\r"
        except (ValueError, can.CanError):
            return ERROR
        if op in (b"O", b"L"):
            if self.is_open:
                return ERROR
            self.is_open = True
            return OK
        if op == b"C":
            self.is_open = False
            return OK
        if op == b"S":
            code = int(arg) if arg.isdigit() else -1
            if self.is_open or BITRATES.get(code) != self.bitrate:
                return ERROR
            return OK
        if op == b"s":
            return ERROR if self.is_open else OK
        if op == b"V":
            return VERSION
        if op == b"v":
            return b"vSINS\r"
        if op == b"N":
            return SERIAL
        if op == b"F":
            return b"F00\r"
        if op in (b"Z", b"X", b"W", b"M", b"m", b"Q") or c == b"":
            return OK
        return ERROR

    # --- bus → host ------------------------------------------------------------------------
    def _to_host(self) -> None:
        while not self._stop.is_set():
            if self._out:
                self._flush(0.05)
                if len(self._out) > (1 << 20):
                    continue  # the host reads no more: let the bus queue hold the rest
            msg = self.bus.recv(0.05)
            if msg is None:
                continue
            lines = []
            while msg is not None:
                if self.is_open and not msg.is_error_frame:
                    lines.append(_format_frame(msg))
                msg = self.bus.recv(0) if len(lines) < _DRAIN else None
            if lines:
                self.frames_to_host += len(lines)
                self._send_to_host(b"".join(lines))

    def _send_to_host(self, data: bytes) -> None:
        with self._lock:
            self._out += data
        self._flush(0.0)

    def _flush(self, wait_s: float) -> None:
        """Write what waits for the host, as much as the pty takes now (or within ``wait_s``)."""
        with self._lock:
            if not self._out:
                return
            if wait_s > 0:
                _, ready, _ = select.select([], [self._fd], [], wait_s)
                if not ready:
                    return
            send_pending(functools.partial(os.write, self._fd), self._out)


def _parse_frame(op: bytes, arg: bytes) -> can.Message:
    """A frame command's message: ``t``/``r`` IIIL[DD…], ``T``/``R`` IIIIIIIIL[DD…]."""
    extended = op in (b"T", b"R")
    n = 8 if extended else 3
    can_id, dlc = int(arg[:n], 16), int(arg[n : n + 1])
    if not 0 <= dlc <= 8 or can_id >= (1 << 29 if extended else 1 << 11):
        raise ValueError(f"bad frame command {op + arg!r}")
    if op in (b"r", b"R"):
        return can.Message(arbitration_id=can_id, is_extended_id=extended, is_remote_frame=True, dlc=dlc)
    data = bytes.fromhex(arg[n + 1 : n + 1 + 2 * dlc].decode())
    if len(data) != dlc:
        raise ValueError(f"bad frame command {op + arg!r}")
    return can.Message(arbitration_id=can_id, is_extended_id=extended, data=data)


def _format_frame(msg: can.Message) -> bytes:
    """A received frame as the adapter sends it to the host."""
    if msg.is_extended_id:
        head = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}{msg.dlc:d}"
    else:
        head = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}{msg.dlc:d}"
    body = "" if msg.is_remote_frame else bytes(msg.data).hex().upper()
    return (head + body + "\r").encode()


@contextlib.contextmanager
def serve_behind_slcan(block: VirtualBlock, speed: float | None, node_id: int) -> Iterator[SlcanAdapter]:
    """Serve ``block`` as CANopen node ``node_id`` on a virtual bus of this process behind a new
    :class:`SlcanAdapter` (``speed`` as :class:`~sinsbench.sim.can_server.CanBlockServer`'s),
    until the block of the ``with`` ends."""
    channel = f"sinsbench-slcan-{os.getpid()}-{id(block)}"
    server = CanBlockServer(block, "virtual", channel, node_id, speed)
    server.start()
    try:
        with SlcanAdapter(channel, bitrate=BUS_BITRATE) as adapter:
            yield adapter
    finally:
        server.stop()
