"""A batch of samples as the block streams them (ICD §1), whatever the link."""

from __future__ import annotations

from dataclasses import dataclass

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
    """Counts lost samples from the 16-bit sequence counter, across wraps and batches.

    A forward jump of ``d`` (mod 65536) loses ``d - 1`` samples; a jump backwards or a repeat
    (``d`` of 0 or beyond ``max_gap``) is a discontinuity (a reboot, a resync), counted apart.
    """

    max_gap: int = 30000
    last: int | None = None
    lost: int = 0
    received: int = 0
    discontinuities: int = 0

    def reset(self) -> None:
        """Forget the last sequence number (a new stream run starts); the counts stay."""
        self.last = None

    def update(self, seq: NDArray[np.uint16]) -> int:
        """Take the next batch's sequence numbers; return the samples lost before and within it."""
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
        self.received += int(s.size)
        self.last = int(s[-1])
        return lost
