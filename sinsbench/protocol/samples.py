"""A batch of samples as the block streams them (ICD §1), whatever the link."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

STATUS_ACCEL_FAULT = 1 << 0
STATUS_GYRO_FAULT = 1 << 1
STATUS_SPIN_MOTOR = 1 << 2
STATUS_OVER_RANGE = 1 << 3
STATUS_TEMPERATURE = 1 << 4
STATUS_CRC_MISMATCH = 1 << 5
STATUS_CORRECTIONS_APPLIED = 1 << 6
STATUS_WARM_UP = 1 << 7
STATUS_UNFIT = STATUS_ACCEL_FAULT | STATUS_GYRO_FAULT | STATUS_OVER_RANGE
"""A sample with any of these bits is not fit for calibration (ICD §1)."""
STATUS_RESERVED = 0xFF00
"""Bits 8–15: reserved, read 0 (ICD §1); a sample with one set is not from a block of this ICD."""

STATUS_NAMES = {
    STATUS_ACCEL_FAULT: "accelerometer channel fault",
    STATUS_GYRO_FAULT: "gyro channel fault",
    STATUS_SPIN_MOTOR: "gyro spin motor not at speed",
    STATUS_OVER_RANGE: "over-range",
    STATUS_TEMPERATURE: "temperature out of range",
    STATUS_CRC_MISMATCH: "coefficient CRC mismatch",
    STATUS_CORRECTIONS_APPLIED: "pre-launch corrections applied",
    STATUS_WARM_UP: "warm-up not complete",
    **{1 << i: f"reserved bit {i} (the ICD says it reads 0)" for i in range(8, 16)},
}


@dataclass(frozen=True)
class SampleBatch:
    """Consecutive samples received from a block.

    Attributes:
        seq: sequence counter, uint16, wraps.
        time_us: block time, µs, uint32, wraps.
        dv: velocity increment counts X, Y, Z, int32, shape (n, 3).
        dth: angle increment counts X, Y, Z, int32, shape (n, 3).
        status: status word, uint16.
        temperature_c: block temperature, °C (NaN where the link does not carry it).
    """

    seq: NDArray[np.uint16]
    time_us: NDArray[np.uint32]
    dv: NDArray[np.int32]
    dth: NDArray[np.int32]
    status: NDArray[np.uint16]
    temperature_c: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.seq.shape[0])

    @classmethod
    def empty(cls) -> SampleBatch:
        """A batch of no samples."""
        return cls(
            np.zeros(0, np.uint16),
            np.zeros(0, np.uint32),
            np.zeros((0, 3), np.int32),
            np.zeros((0, 3), np.int32),
            np.zeros(0, np.uint16),
            np.zeros(0),
        )

    @classmethod
    def concat(cls, batches: list[SampleBatch]) -> SampleBatch:
        """One batch of several, in order."""
        batches = [b for b in batches if len(b)]
        if not batches:
            return cls.empty()
        if len(batches) == 1:
            return batches[0]
        return cls(*(np.concatenate([getattr(b, f) for b in batches]) for f in cls.__dataclass_fields__))

    def __getitem__(self, s: slice | NDArray[np.bool_] | NDArray[np.int64]) -> SampleBatch:
        return SampleBatch(self.seq[s], self.time_us[s], self.dv[s], self.dth[s], self.status[s], self.temperature_c[s])

    def equal_samples(self, other: SampleBatch) -> bool:
        """Same sequence, time, counts and status (temperature aside: not every link carries it)."""
        return all(
            np.array_equal(getattr(self, f), getattr(other, f)) for f in ("seq", "time_us", "dv", "dth", "status")
        )


@dataclass
class SequenceTracker:
    """Counts lost samples from the 16-bit sequence counter, across wraps and batches, and tells a
    repeated or late sample from a restart.

    A forward jump of ``d`` (mod 65536) loses ``d - 1`` samples. A sample that does not move the
    sequence forward (``d`` of 0 or beyond ``max_gap``) is, by :meth:`feed`:

    * a **duplicate** when it equals, field for field (sequence, block time, counts, status), one
      of the last ``history`` samples: dropped and counted in ``duplicates`` (a repeated frame);
    * **reordered** when its sequence number is at most ``reorder_max`` behind, is one that was
      missing among the recent samples, and its block time fits its sequence number at the
      stream's sample period: dropped (it was already counted lost) and counted in ``reordered``;
    * else a **discontinuity** (a restart: the sequence and time jumping back, a reset), kept and
      counted in ``discontinuities``; the history starts again from it.

    :meth:`reset` starts again (a new stream run, a new capture): what came before is neither
    lost nor compared with, so a replay of a capture decides as the live link did.
    """

    max_gap: int = 30000
    reorder_max: int = 64
    history: int = 256
    last: int | None = None
    lost: int = 0
    discontinuities: int = 0
    duplicates: int = 0
    reordered: int = 0
    jumps: list[str] = field(default_factory=list)
    _tail: list[SampleBatch] = field(default_factory=list)  # the recent batches, at least ``history`` samples
    _tail_n: int = 0
    _top: tuple[int, int] | None = None  # (sequence, block time) of the newest sample kept
    _period_us: int | None = None

    def reset(self) -> None:
        """Forget the last sequence number and the recent samples (a new stream run or capture
        starts); the counts stay."""
        self.last, self._tail, self._tail_n, self._top, self._period_us = None, [], 0, None, None

    def update(self, seq: NDArray[np.uint16]) -> int:
        """Take the next batch's sequence numbers; return the samples lost before and within it.
        (Sequence numbers only: a repeat or a jump back is a discontinuity; see :meth:`feed`.)"""
        if seq.size == 0:
            return 0
        s = seq.astype(np.int64)
        prev = np.empty_like(s)
        prev[0] = s[0] - 1 if self.last is None else self.last
        prev[1:] = s[:-1]
        d = (s - prev) % 65536
        jumps = (d == 0) | (d > self.max_gap)
        lost = int(np.sum(np.where(jumps, 0, d - 1)))
        self.discontinuities += int(np.sum(jumps))
        self.lost += lost
        self.last = int(s[-1])
        return lost

    def feed(self, b: SampleBatch) -> tuple[SampleBatch, int]:
        """Take the next batch: (the batch without duplicates and late samples, samples lost)."""
        if not len(b):
            return b, 0
        s = b.seq.astype(np.int64)
        prev = np.empty_like(s)
        prev[0] = s[0] - 1 if self._top is None else self._top[0]
        prev[1:] = s[:-1]
        d = (s - prev) % 65536
        if np.any((d == 0) | (d > self.max_gap)):
            b = b[self._classify(b)]  # rare: sample by sample (each kept one is learned there)
        else:
            self._learn(b)
        before = self.discontinuities
        lost = self.update(b.seq)
        self.discontinuities = before  # _classify counted the restarts
        return b, lost

    def _learn(self, b: SampleBatch) -> None:
        """Keep the recent samples (by reference: cheap on the common path), the newest one, and
        the sample period of the last step."""
        n = len(b)
        if not n:
            return
        self._tail.append(b)
        self._tail_n += n
        while len(self._tail) > 1 and self._tail_n - len(self._tail[0]) >= self.history:
            self._tail_n -= len(self._tail.pop(0))
        s, t = int(b.seq[-1]), int(b.time_us[-1])
        prev = (int(b.seq[-2]), int(b.time_us[-2])) if n > 1 else self._top
        if prev is not None and (s - prev[0]) % 65536 == 1:
            self._period_us = (t - prev[1]) % 2**32
        self._top = (s, t)

    def _recent(self) -> SampleBatch:
        """The last ``history`` samples kept, as one batch."""
        r = SampleBatch.concat(self._tail)[-self.history :]
        self._tail, self._tail_n = [r], len(r)
        return r

    def _classify(self, b: SampleBatch) -> NDArray[np.bool_]:
        keep = np.ones(len(b), bool)
        for i in range(len(b)):
            if self._top is None:
                self._learn(b[i : i + 1])
                continue
            s, t = int(b.seq[i]), int(b.time_us[i])
            top_s, top_t = self._top
            d = (s - top_s) % 65536
            if 1 <= d <= self.max_gap:
                self._learn(b[i : i + 1])
                continue
            recent = self._recent()
            same = np.flatnonzero(recent.seq == s)
            if any(b[i : i + 1].equal_samples(recent[j : j + 1]) for j in same):
                self.duplicates += 1
                keep[i] = False
                continue
            back = (top_s - s) % 65536
            span = (top_s - int(recent.seq[0])) % 65536
            period = self._period_us
            if (
                same.size == 0
                and 1 <= back <= min(self.reorder_max, span - 1)
                and period
                and abs((top_t - t) % 2**32 - back * period) <= max(2, period // 100)
            ):
                self.reordered += 1
                keep[i] = False
                continue
            self.discontinuities += 1
            self.jumps.append(f"sequence {top_s} → {s}, block time {top_t * 1e-6:.6f} s → {t * 1e-6:.6f} s")
            self._tail, self._tail_n, self._top, self._period_us = [], 0, None, None  # a new timeline
            self._learn(b[i : i + 1])
        return keep
