"""A noisy UART line for the tests and the fuzz bench: :class:`Garbler` garbles a seeded fraction
of the frames of a SINS-R1 byte stream (flipped bytes, cut frames and headers, inserted junk),
:class:`FrameSplitter` cuts a clean stream into its frames as it arrives, and :class:`NoisyLine`
is a proxy thread that copies bytes between two pseudo-terminals, garbling what it copies.

What the garbler does to a frame, each kind as likely as the others:

- ``flip``: one or two adjacent bytes anywhere in the frame (sync, header, payload or CRC) get
  other values: a burst of at most 16 bits, which CRC-16/CCITT always detects where it changes
  neither the type nor the length;
- ``cut``: the frame ends early, anywhere from its first byte (a cut header) to its last;
- ``junk``: 1 to 24 random bytes go in before the frame or inside it, half the time starting with
  a sync and a legal-looking header.

A frame corrupted beyond what CRC-16 detects (errors spread over more than 16 bits) passes its
CRC with a chance of 1 in 65536 whatever the receiver does; the garbler does not make those, so
that "no corrupted frame is ever delivered" is a property of the parser, not of luck.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from dataclasses import dataclass, field

import numpy as np

from sinsbench.protocol.samples import SampleBatch
from sinsbench.protocol.uart_framing import FrameParser, encode_frame, encode_imu, encode_result, encode_value

SYNC = b"\xa5\x5a"
KINDS = ("flip", "cut", "junk")


@dataclass
class GarbleCounts:
    """How many frames the garbler copied and garbled, by kind."""

    frames: int = 0
    garbled: dict[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))

    @property
    def total_garbled(self) -> int:
        return sum(self.garbled.values())


class Garbler:
    """Garbles a fraction ``fraction`` of the frames it is given, seeded by ``seed``."""

    def __init__(self, fraction: float, seed: int) -> None:
        self.fraction = fraction
        self.rng = np.random.default_rng(seed)
        self.counts = GarbleCounts()
        self.keep: set[bytes] | None = None  # when a set: every frame given, as it was given

    def frame(self, frame: bytes) -> bytes:
        """``frame`` as the line delivers it: itself, or garbled."""
        self.counts.frames += 1
        if self.keep is not None:
            self.keep.add(frame)
        if self.rng.random() >= self.fraction:
            return frame
        kind = KINDS[int(self.rng.integers(len(KINDS)))]
        self.counts.garbled[kind] += 1
        return getattr(self, f"_{kind}")(bytearray(frame))

    def frames(self, frames: list[bytes]) -> bytes:
        """A run of frames as the line delivers them."""
        return b"".join(self.frame(f) for f in frames)

    def _flip(self, f: bytearray) -> bytes:
        width = 1 + int(self.rng.integers(2)) if len(f) > 1 else 1
        at = int(self.rng.integers(len(f) - width + 1))
        for i in range(at, at + width):
            f[i] ^= int(self.rng.integers(1, 256))  # never 0: the byte changes
        return bytes(f)

    def _cut(self, f: bytearray) -> bytes:
        return bytes(f[: int(self.rng.integers(len(f)))])

    def _junk(self, f: bytearray) -> bytes:
        junk = self.rng.integers(0, 256, int(self.rng.integers(1, 25)), dtype=np.uint8).tobytes()
        if self.rng.random() < 0.5:  # a false sync and a header a parser could believe
            ftype = int(self.rng.choice([0x01, 0x90, 0x91]))
            length = {0x01: 36, 0x90: int(self.rng.integers(4, 37)), 0x91: 8}[ftype]
            junk = SYNC + bytes([ftype, length]) + junk
        at = int(self.rng.integers(len(f) + 1))
        return bytes(f[:at] + junk + f[at:])


class FrameSplitter:
    """Cuts a clean (ungarbled) byte stream into whole frames as its bytes arrive."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        """The frames ``data`` completes; a frame's remainder waits for the next call."""
        self._buf += data
        out = []
        p = 0
        while len(self._buf) - p >= 4:
            if self._buf[p : p + 2] != SYNC:  # not a clean stream: pass the byte on as it is
                out.append(bytes(self._buf[p : p + 1]))
                p += 1
                continue
            end = p + 6 + self._buf[p + 3]
            if end > len(self._buf):
                break
            out.append(bytes(self._buf[p:end]))
            p = end
        del self._buf[:p]
        return out


def _raw_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


class NoisyLine:
    """A proxy between a block's pseudo-terminal (``block_url``) and a new one for the host
    (:attr:`url`): a thread copies every byte each way and garbles a seeded fraction of the
    frames, the block's to the host with ``fraction``, the host's requests with
    ``request_fraction`` (default the same). Use as a context manager."""

    def __init__(self, block_url: str, fraction: float, seed: int, request_fraction: float | None = None) -> None:
        self.to_host = Garbler(fraction, seed)
        self.to_block = Garbler(fraction if request_fraction is None else request_fraction, seed + 1)
        self._block = os.open(block_url, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self._block)
        self._master, self._slave, self.url = _raw_pty()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="noisy-line", daemon=True)

    def __enter__(self) -> NoisyLine:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        for fd in (self._master, self._slave, self._block):
            os.close(fd)

    def _run(self) -> None:
        ways = {
            self._block: (self._master, self.to_host, FrameSplitter()),
            self._master: (self._block, self.to_block, FrameSplitter()),
        }
        while not self._stop.is_set():
            ready, _, _ = select.select(list(ways), [], [], 0.05)
            for src in ready:
                try:
                    data = os.read(src, 65536)
                except OSError:
                    continue
                dst, garbler, splitter = ways[src]
                out = garbler.frames(splitter.feed(data))
                while out:
                    try:
                        out = out[os.write(dst, out) :]
                    except BlockingIOError:
                        select.select([], [dst], [], 0.05)


# --- the fuzz: garbled streams through a parser, every delivered frame checked --------------
@dataclass
class FuzzResult:
    """What a fuzz run sent and what the parser made of it.

    Attributes:
        bytes_in: bytes fed to the parser (the garbled stream).
        sent, garbled: frames sent, and how many of them the garbler garbled.
        delivered: frames the parser delivered (samples and replies).
        foreign: delivered frames that are no frame that was sent (must be 0).
        intact_lost: frames sent intact that the parser did not deliver.
        dropped: the parser's own count of what it dropped (its ``stats.dropped``).
        cpu_s: the parser's CPU time, s (process time around the feeds).
    """

    bytes_in: int = 0
    sent: int = 0
    garbled: int = 0
    delivered: int = 0
    foreign: int = 0
    intact_lost: int = 0
    dropped: int = 0
    cpu_s: float = 0.0


def fuzz_stream(n_frames: int, fraction: float, seed: int) -> tuple[list[bytes], list[bool], bytes]:
    """A seeded stream of ``n_frames`` frames, IMU_DATA with a VALUE or RESULT reply now and then
    (1 in 20), garbled: (the frames sent, whether each went out intact, the line's bytes)."""
    rng = np.random.default_rng(seed)
    i = np.arange(n_frames)
    imu = encode_imu(
        SampleBatch(
            (i % 65536).astype(np.uint16),
            (i * 5000 % 2**32).astype(np.uint32),
            rng.integers(-(2**31), 2**31, (n_frames, 3)).astype(np.int32),
            rng.integers(-(2**31), 2**31, (n_frames, 3)).astype(np.int32),
            rng.integers(0, 256, n_frames).astype(np.uint16),
            np.round(rng.uniform(-40, 80, n_frames), 2),
        )
    )
    frames = [imu[k : k + 42] for k in range(0, len(imu), 42)]
    for k in np.flatnonzero(rng.random(n_frames) < 0.05):
        tag, index, sub = int(rng.integers(1, 256)), int(rng.integers(0x1000, 0x2500)), int(rng.integers(0, 32))
        if rng.random() < 0.5:
            value = rng.integers(0, 256, int(rng.choice([1, 2, 4, 7, 32])), dtype=np.uint8).tobytes()
            frames[k] = encode_value(tag, index, sub, value)
        else:
            frames[k] = encode_result(tag, index, sub, int(rng.integers(0, 2**32)))
    garbler = Garbler(fraction, seed + 1)
    line = [garbler.frame(f) for f in frames]
    return frames, [a == b for a, b in zip(line, frames, strict=True)], b"".join(line)


def fuzz(n_frames: int, fraction: float, seed: int, chunk: int = 4096) -> FuzzResult:
    """Feed one seeded garbled stream (:func:`fuzz_stream`) to a new ``FrameParser`` in seeded
    chunks of 1 to ``2 * chunk`` bytes and check every frame it delivers against those sent."""
    frames, intact, line = fuzz_stream(n_frames, fraction, seed)
    rng = np.random.default_rng(seed + 2)
    cuts = np.cumsum(rng.integers(1, 2 * chunk, len(line) // chunk + 2))
    parser = FrameParser()
    got: list[bytes] = []
    t0 = time.process_time()
    last = 0
    for c in [*cuts[cuts < len(line)].tolist(), len(line)]:
        imu, others = parser.feed(line[last:c])
        last = c
        if len(imu):
            blob = encode_imu(imu)
            got += [blob[k : k + 42] for k in range(0, len(blob), 42)]
        got += [encode_frame(f.ftype, f.payload) for f in others]
    cpu = time.process_time() - t0
    sent = set(frames)
    delivered = set(got)
    return FuzzResult(
        bytes_in=len(line),
        sent=len(frames),
        garbled=intact.count(False),
        delivered=len(got),
        foreign=sum(1 for g in got if g not in sent),
        intact_lost=sum(1 for f, ok in zip(frames, intact, strict=True) if ok and f not in delivered),
        dropped=parser.stats.dropped,
        cpu_s=cpu,
    )
