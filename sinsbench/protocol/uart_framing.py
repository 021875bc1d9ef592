"""SINS-R1 UART framing (ICD §3): ``sync (2) | type (1) | length N (1) | payload (N) | crc (2)``.

``sync = A5 5A``; the CRC is CRC-16/CCITT-FALSE over type, length and payload, sent little-endian
like every other multi-byte field. :class:`FrameParser` takes bytes as they arrive, in any
split, and returns the frames they complete. A stream of ``IMU_DATA`` frames is decoded in bulk:
the parser checks a whole run of back-to-back frames at once (sync, type, length and CRC as numpy
column operations) and falls back to frame-by-frame work only where the run breaks (a reply
frame, garbage, a bad CRC), after which it resynchronises on the next sync.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sinsbench.protocol.crc import crc16, crc16_rows
from sinsbench.protocol.samples import SampleBatch

SYNC = b"\xa5\x5a"
IMU_DATA = 0x01
READ = 0x10
WRITE = 0x11
VALUE = 0x90
RESULT = 0x91
IMU_PAYLOAD = 36
IMU_FRAME = IMU_PAYLOAD + 6
OVERHEAD = 6

IMU_DTYPE = np.dtype(
    [
        ("seq", "<u2"),
        ("time_us", "<u4"),
        ("dv", "<i4", (3,)),
        ("dth", "<i4", (3,)),
        ("status", "<u2"),
        ("temp", "<i2"),
        ("reserved", "<u2"),
    ]
)
assert IMU_DTYPE.itemsize == IMU_PAYLOAD


def encode_frame(ftype: int, payload: bytes) -> bytes:
    """One frame of type ``ftype`` around ``payload`` (at most 255 bytes)."""
    if len(payload) > 255:
        raise ValueError(f"payload of {len(payload)} bytes does not fit a frame (255 at most)")
    body = bytes([ftype, len(payload)]) + payload
    return SYNC + body + struct.pack("<H", crc16(body))


def encode_imu(batch: SampleBatch) -> bytes:
    """``IMU_DATA`` frames for every sample of ``batch``, built in bulk."""
    n = len(batch)
    rec = np.zeros(n, IMU_DTYPE)
    rec["seq"] = batch.seq
    rec["time_us"] = batch.time_us
    rec["dv"] = batch.dv
    rec["dth"] = batch.dth
    rec["status"] = batch.status
    temp = np.nan_to_num(batch.temperature_c, nan=0.0) * 100.0
    rec["temp"] = np.clip(np.round(temp), -32768, 32767).astype(np.int16)
    frames = np.zeros((n, IMU_FRAME), np.uint8)
    frames[:, 0], frames[:, 1], frames[:, 2], frames[:, 3] = 0xA5, 0x5A, IMU_DATA, IMU_PAYLOAD
    frames[:, 4 : 4 + IMU_PAYLOAD] = rec.view(np.uint8).reshape(n, IMU_PAYLOAD)
    crc = crc16_rows(frames[:, 2 : 4 + IMU_PAYLOAD])
    frames[:, -2] = crc & 0xFF
    frames[:, -1] = crc >> 8
    return frames.tobytes()


def decode_imu_payloads(payloads: NDArray[np.uint8]) -> SampleBatch:
    """Samples from a (n, 36) array of ``IMU_DATA`` payloads."""
    rec = np.ascontiguousarray(payloads).view(IMU_DTYPE).reshape(-1)
    return SampleBatch(
        rec["seq"].astype(np.uint16),
        rec["time_us"].astype(np.uint32),
        rec["dv"].astype(np.int32),
        rec["dth"].astype(np.int32),
        rec["status"].astype(np.uint16),
        rec["temp"].astype(np.float64) / 100.0,
    )


# --- parameter frames ------------------------------------------------------------------------
def encode_read(tag: int, index: int, sub: int) -> bytes:
    """``READ``: tag u8, index u16, sub u8."""
    return encode_frame(READ, struct.pack("<BHB", tag, index, sub))


def encode_write(tag: int, index: int, sub: int, value: bytes) -> bytes:
    """``WRITE``: tag u8, index u16, sub u8, value bytes."""
    return encode_frame(WRITE, struct.pack("<BHB", tag, index, sub) + value)


def encode_value(tag: int, index: int, sub: int, value: bytes) -> bytes:
    """``VALUE``: the reply to a ``READ``."""
    return encode_frame(VALUE, struct.pack("<BHB", tag, index, sub) + value)


def encode_result(tag: int, index: int, sub: int, code: int) -> bytes:
    """``RESULT``: the reply to a ``WRITE`` (or a failed ``READ``); code 0 = done."""
    return encode_frame(RESULT, struct.pack("<BHBI", tag, index, sub, code))


@dataclass(frozen=True)
class Frame:
    """A non-``IMU_DATA`` frame: its type and payload."""

    ftype: int
    payload: bytes

    def address(self) -> tuple[int, int, int]:
        """(tag, index, sub) of a parameter frame."""
        return struct.unpack_from("<BHB", self.payload)

    @property
    def body(self) -> bytes:
        """What follows tag, index and sub: the value (VALUE/WRITE) or the code (RESULT)."""
        return self.payload[4:]

    @property
    def code(self) -> int:
        """The abort code of a ``RESULT`` (0 = done)."""
        return struct.unpack_from("<I", self.payload, 4)[0]


@dataclass
class ParserStats:
    """What the parser has seen. ``bad_crc`` and ``bad_header`` frames are dropped and counted;
    ``resyncs`` counts every time it had to hunt for the next sync; ``garbage_bytes`` the bytes
    dropped while doing so."""

    frames: int = 0
    imu_frames: int = 0
    bad_crc: int = 0
    bad_header: int = 0
    resyncs: int = 0
    garbage_bytes: int = 0


@dataclass
class FrameParser:
    """Incremental frame parser; ``known_types`` maps type → fixed payload length (None = any)."""

    known_types: dict[int, int | None] = field(
        default_factory=lambda: {IMU_DATA: IMU_PAYLOAD, READ: 4, WRITE: None, VALUE: None, RESULT: 8}
    )
    stats: ParserStats = field(default_factory=ParserStats)
    _buf: bytearray = field(default_factory=bytearray)
    _hunting: bool = False

    def feed(self, data: bytes) -> tuple[SampleBatch, list[Frame]]:
        """Add received bytes; return the samples and the other frames they complete, in order
        within each kind. Incomplete frames wait for the next call."""
        self._buf += data
        buf = np.frombuffer(bytes(self._buf), dtype=np.uint8)
        n = buf.size
        p = 0
        payload_runs: list[NDArray[np.uint8]] = []
        others: list[Frame] = []
        while p + OVERHEAD <= n:
            # Fast path: a run of back-to-back IMU frames starting at p.
            k = (n - p) // IMU_FRAME
            if k >= 2 and buf[p] == 0xA5 and buf[p + 1] == 0x5A and buf[p + 2] == IMU_DATA:
                grid = buf[p : p + k * IMU_FRAME].reshape(k, IMU_FRAME)
                ok = (
                    (grid[:, 0] == 0xA5) & (grid[:, 1] == 0x5A) & (grid[:, 2] == IMU_DATA) & (grid[:, 3] == IMU_PAYLOAD)
                )
                run = int(np.argmin(ok)) if not ok.all() else k
                if run >= 2:
                    g = grid[:run]
                    crc = g[:, -2].astype(np.uint16) | (g[:, -1].astype(np.uint16) << 8)
                    good = crc16_rows(g[:, 2:-2]) == crc
                    m = int(np.argmin(good)) if not good.all() else run
                    if m:
                        payload_runs.append(g[:m, 4:-2].copy())
                        self.stats.frames += m
                        self.stats.imu_frames += m
                        p += m * IMU_FRAME
                        self._hunting = False
                        continue
            # Slow path: one frame, or a resync.
            if buf[p] != 0xA5 or buf[p + 1] != 0x5A:
                p = self._hunt(buf, p, n)
                continue
            ftype, length = int(buf[p + 2]), int(buf[p + 3])
            expected = self.known_types.get(ftype, -1)
            if expected == -1 or (expected is not None and length != expected):
                self.stats.bad_header += 1
                p = self._hunt(buf, p + 1, n, already=1)
                continue
            end = p + OVERHEAD + length
            if end > n:
                break  # wait for the rest
            body = buf[p + 2 : end - 2]
            if crc16(body.tobytes()) != (int(buf[end - 2]) | int(buf[end - 1]) << 8):
                self.stats.bad_crc += 1
                p = self._hunt(buf, p + 1, n, already=1)
                continue
            self.stats.frames += 1
            self._hunting = False
            if ftype == IMU_DATA:
                self.stats.imu_frames += 1
                payload_runs.append(body[2:][None, :].copy())
            else:
                others.append(Frame(ftype, body[2:].tobytes()))
            p = end
        del self._buf[:p]
        imu = decode_imu_payloads(np.concatenate(payload_runs)) if payload_runs else SampleBatch.empty()
        return imu, others

    def reset(self) -> None:
        """Drop a half-received frame (the next bytes start afresh); the counts stay."""
        self._buf.clear()
        self._hunting = False

    def _hunt(self, buf: NDArray[np.uint8], start: int, n: int, already: int = 0) -> int:
        """Drop bytes up to the next sync at or after ``start``; count them and the resync."""
        if not self._hunting:
            self.stats.resyncs += 1
            self._hunting = True
        window = buf[start:n]
        hits = np.flatnonzero((window[:-1] == 0xA5) & (window[1:] == 0x5A))
        if hits.size:
            nxt = start + int(hits[0])
        elif window.size and window[-1] == 0xA5:
            nxt = n - 1  # may be the first half of a sync: keep it for the next bytes
        else:
            nxt = max(n, start)
        self.stats.garbage_bytes += nxt - start + already
        return nxt
