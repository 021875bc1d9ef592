"""SINS-R1 UART framing (ICD §3): ``sync (2) | type (1) | length N (1) | payload (N) | crc (2)``.

``sync = A5 5A``; the CRC is CRC-16/CCITT-FALSE over type, length and payload, sent little-endian
like every other multi-byte field. :class:`FrameParser` takes bytes as they arrive, in any
split, and returns the frames they complete. A stream of ``IMU_DATA`` frames is decoded in bulk:
the parser checks a whole run of back-to-back frames at once (sync, type, length and CRC as numpy
column operations) and works frame by frame only where the run breaks (a reply frame, garbage, a
bad CRC). It trusts a length only once the frame checks: a header whose type or length the ICD
does not allow, a bad CRC, a frame cut short by one that checks, or a frame not followed by a
sync is dropped and counted (:class:`ParserStats`), and the hunt resumes from the byte after the
rejected sync (the rule is docs/icd.md, "Resynchronisation")"""

from __future__ import annotations

import struct
from collections.abc import Iterator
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
MAX_VALUE = 32
"""The longest value a VALUE or WRITE frame carries (a string of 32 bytes, ICD §3)."""
PAYLOAD_LENGTHS: dict[int, tuple[int, int]] = {
    IMU_DATA: (IMU_PAYLOAD, IMU_PAYLOAD),
    READ: (4, 4),
    WRITE: (4, 4 + MAX_VALUE),
    VALUE: (4, 4 + MAX_VALUE),
    RESULT: (8, 8),
}
"""The payload lengths each frame type may have, (shortest, longest), bytes (ICD §3): tag, index
and sub (4) before a value, or before the u32 code of a RESULT."""
_NONE, _WAIT = -1, -2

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
    """What the parser has seen; every frame it drops is counted once, by why.

    Attributes:
        frames: frames delivered (every type).
        imu_frames: ``IMU_DATA`` frames delivered.
        bad_crc: frames whose header was legal and whose CRC did not check.
        bad_header: syncs followed by an unknown type or a length the type cannot have.
        truncated: frames cut short: a legal header whose bytes ran into a frame that checks.
        unconfirmed: frames that check but are followed by bytes that are no sync.
        resyncs: times the parser had to hunt for the next sync.
        garbage_bytes: the bytes dropped while doing so (those of the dropped frames too).
    """

    frames: int = 0
    imu_frames: int = 0
    bad_crc: int = 0
    bad_header: int = 0
    truncated: int = 0
    unconfirmed: int = 0
    resyncs: int = 0
    garbage_bytes: int = 0

    @property
    def dropped(self) -> int:
        """Frames dropped, for any of the reasons above."""
        return self.bad_crc + self.bad_header + self.truncated + self.unconfirmed


@dataclass
class FrameParser:
    """Incremental frame parser.

    ``known_types`` maps a frame type to its payload length: an int for a fixed length, None for
    the ICD's range of that type (:data:`PAYLOAD_LENGTHS`); any other type or length is not a
    frame. A frame is delivered only once its header is legal and its CRC checks, when no other
    frame that checks starts inside it and runs past its end (then it was cut short), and when a
    sync or the end of the bytes received so far follows it (docs/icd.md, "Resynchronisation").
    """

    known_types: dict[int, int | None] = field(
        default_factory=lambda: {IMU_DATA: IMU_PAYLOAD, READ: None, WRITE: None, VALUE: None, RESULT: None}
    )
    stats: ParserStats = field(default_factory=ParserStats)
    _buf: bytearray = field(default_factory=bytearray)
    _hunting: bool = False
    _lo: list[int] = field(init=False, repr=False)
    _hi: list[int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._lo, self._hi = [1] * 256, [0] * 256  # an unknown type has no legal length
        for ftype, length in self.known_types.items():
            self._lo[ftype], self._hi[ftype] = PAYLOAD_LENGTHS[ftype] if length is None else (length, length)

    def feed(self, data: bytes) -> tuple[SampleBatch, list[Frame]]:
        """Add received bytes; return the samples and the other frames they complete, in order
        within each kind. Incomplete frames wait for the next call, unless a frame that checks
        starts inside one: then the one is cut short, dropped and counted, and the other taken."""
        self._buf += data
        raw = bytes(self._buf)
        buf = np.frombuffer(raw, dtype=np.uint8)
        n = buf.size
        p = 0
        payload_runs: list[NDArray[np.uint8]] = []
        others: list[Frame] = []
        while p + OVERHEAD <= n:
            # Fast path: a run of back-to-back IMU frames starting at p. A frame is taken here only
            # when the next one's header follows it (the last of the run goes the slow way).
            k = (n - p) // IMU_FRAME
            if k >= 2 and raw[p] == 0xA5 and raw[p + 1] == 0x5A and raw[p + 2] == IMU_DATA:
                grid = buf[p : p + k * IMU_FRAME].reshape(k, IMU_FRAME)
                ok = (
                    (grid[:, 0] == 0xA5) & (grid[:, 1] == 0x5A) & (grid[:, 2] == IMU_DATA) & (grid[:, 3] == IMU_PAYLOAD)
                )
                run = int(np.argmin(ok)) if not ok.all() else k
                if run >= 2:
                    g = grid[: run - 1]
                    crc = g[:, -2].astype(np.uint16) | (g[:, -1].astype(np.uint16) << 8)
                    good = crc16_rows(g[:, 2:-2]) == crc
                    m = int(np.argmin(good)) if not good.all() else run - 1
                    if m:
                        payload_runs.append(g[:m, 4:-2].copy())
                        self.stats.frames += m
                        self.stats.imu_frames += m
                        p += m * IMU_FRAME
                        self._hunting = False
                        continue
            # Slow path: one frame, or a resync.
            if raw[p] != 0xA5 or raw[p + 1] != 0x5A:
                p = self._hunt(raw, p, n)
                continue
            ftype, length = raw[p + 2], raw[p + 3]
            if not self._lo[ftype] <= length <= self._hi[ftype]:
                self.stats.bad_header += 1
                p = self._hunt(raw, p + 1, n, already=1)
                continue
            end = p + OVERHEAD + length
            if end > n:  # wait for the rest, unless a frame that checks has begun inside it
                q = self._frame_inside(raw, p, n, n)
                if q < 0:
                    break
                p = self._cut_short(p, q)
                continue
            if crc16(raw[p + 2 : end - 2]) != raw[end - 2] | raw[end - 1] << 8:
                self.stats.bad_crc += 1
                p = self._hunt(raw, p + 1, n, already=1)
                continue
            q = self._overlap(raw, p, end, n)
            if q == _WAIT:
                break  # a frame that may run past this one's end is still arriving
            if q >= 0:
                p = self._cut_short(p, q)
                continue
            if not raw.startswith(SYNC[: n - end], end):
                self.stats.unconfirmed += 1  # what follows is no sync: its CRC may check by chance
                p = self._hunt(raw, p + 1, n, already=1)
                continue
            self.stats.frames += 1
            self._hunting = False
            if ftype == IMU_DATA:
                self.stats.imu_frames += 1
                payload_runs.append(buf[p + 4 : end - 2][None, :].copy())
            else:
                others.append(Frame(ftype, raw[p + 4 : end - 2]))
            p = end
        del self._buf[:p]
        imu = decode_imu_payloads(np.concatenate(payload_runs)) if payload_runs else SampleBatch.empty()
        return imu, others

    def reset(self) -> None:
        """Drop a half-received frame (the next bytes start afresh); the counts stay."""
        self._buf.clear()
        self._hunting = False

    # --- resynchronisation -------------------------------------------------------------------
    def _checks(self, raw: bytes, q: int, n: int) -> int:
        """The end of the frame at sync ``q`` when it is all here and checks; :data:`_WAIT` when
        its header is legal and its bytes are still to come; :data:`_NONE` otherwise (no legal
        header, a bad CRC, or a header not yet received)."""
        if q + 4 > n:
            return _NONE
        length = raw[q + 3]
        if not self._lo[raw[q + 2]] <= length <= self._hi[raw[q + 2]]:
            return _NONE
        end = q + OVERHEAD + length
        if end > n:
            return _WAIT
        return end if crc16(raw[q + 2 : end - 2]) == raw[end - 2] | raw[end - 1] << 8 else _NONE

    def _syncs(self, raw: bytes, start: int, stop: int) -> Iterator[int]:
        """Every sync that begins in [start, stop) (its second byte may be at ``stop``)."""
        q = raw.find(SYNC, start, stop + 1)
        while q >= 0:
            yield q
            q = raw.find(SYNC, q + 1, stop + 1)

    def _frame_inside(self, raw: bytes, p: int, stop: int, n: int) -> int:
        """The first sync after the one at ``p`` and before ``stop`` that begins a frame which is
        all here and checks; -1 when there is none."""
        for q in self._syncs(raw, p + 2, stop):
            if self._checks(raw, q, n) >= 0:
                return q
        return -1

    def _overlap(self, raw: bytes, p: int, end: int, n: int) -> int:
        """For the frame at ``p`` that checks and ends at ``end``: the sync of a frame that also
        checks, begins inside it and runs past its end (the two cannot both have been sent: this
        one was cut short and its CRC checks by chance); :data:`_WAIT` while such a frame is
        still arriving; -1 when there is none."""
        for q in self._syncs(raw, p + 2, end):
            got = self._checks(raw, q, n)
            if got == _WAIT:
                return _WAIT
            if got > end:
                return q
        return -1

    def _cut_short(self, p: int, q: int) -> int:
        """The frame at ``p`` was cut short by the one at ``q``: drop and count it."""
        self.stats.truncated += 1
        if not self._hunting:
            self.stats.resyncs += 1
            self._hunting = True
        self.stats.garbage_bytes += q - p
        return q

    def _hunt(self, raw: bytes, start: int, n: int, already: int = 0) -> int:
        """Drop bytes up to the next sync at or after ``start``; count them and the resync."""
        if not self._hunting:
            self.stats.resyncs += 1
            self._hunting = True
        nxt = raw.find(SYNC, start, n)
        if nxt < 0:
            nxt = n - 1 if n > start and raw[n - 1] == 0xA5 else max(n, start)  # keep a first half of a sync
        self.stats.garbage_bytes += nxt - start + already
        return nxt
