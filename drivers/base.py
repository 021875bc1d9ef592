"""The one interface the core and the runner see, whatever the link to the block.

A link gives a stream of :class:`~sinsbench.protocol.samples.SampleBatch` and parameter access
(read, write, store, restore, identity). Every refusal or silence from the block raises
:class:`~sinsbench.protocol.abort.ParameterError` with the ICD abort code and a plain message;
a link that cannot be opened or has died raises :class:`LinkError`.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any

from sinsbench.coefficients import ACCEL_SUBS, GYRO_SUBS, CoefficientSet, Corrections
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.od import RESTORE_SIGNATURE, STORE_SIGNATURE
from sinsbench.protocol.samples import SampleBatch

__all__ = ["BlockIdentity", "BlockLink", "LinkError", "LinkStats", "ParameterError"]


class LinkError(Exception):
    """The link cannot be opened, or has failed (port gone, bus off, node silent)."""


@dataclass
class LinkStats:
    """Link health counters.

    Attributes:
        samples: samples delivered.
        lost: samples missing from the sequence (dropped frames, incomplete PDO sets).
        bad_frames: frames dropped for a bad CRC or a bad header (UART).
        resyncs: times the UART parser had to hunt for the next sync.
        garbage_bytes: bytes dropped while resynchronising.
        discontinuities: sequence jumps that are not losses (reboot, reset).
        timeouts: parameter requests that got no reply in time (each try).
        retries: parameter requests sent again.
        late_replies: replies that arrived after their window and were ignored.
        emcy: emergency messages received, as (code, register, data) (CAN).
        heartbeat_lost: times the heartbeat was missed (CAN).
    """

    samples: int = 0
    lost: int = 0
    bad_frames: int = 0
    resyncs: int = 0
    garbage_bytes: int = 0
    discontinuities: int = 0
    timeouts: int = 0
    retries: int = 0
    late_replies: int = 0
    emcy: list[tuple[int, int, bytes]] = field(default_factory=list)
    heartbeat_lost: int = 0


@dataclass(frozen=True)
class BlockIdentity:
    """Who the block is (ICD 0x1008, 0x1018, 0x2000, 0x2400)."""

    name: str
    vendor_id: int
    product_code: int
    revision: int
    serial: int
    rate_hz: int
    dv_lsb: float
    dth_lsb: float
    coefficient_revision: int
    coefficient_crc: int
    lab_date: int
    power_on_count: int


class BlockLink(abc.ABC):
    """A link to one block. Use as a context manager; not for use from several threads at once
    (the stream may be read from one thread while another does parameter access)."""

    stats: LinkStats

    # --- lifetime --------------------------------------------------------------------------
    @abc.abstractmethod
    def open(self) -> None:
        """Open the link (raises LinkError when it cannot)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Close the link; idempotent."""

    def __enter__(self) -> BlockLink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- stream ----------------------------------------------------------------------------
    @abc.abstractmethod
    def start_stream(self) -> None:
        """Make the block stream samples (operational)."""

    @abc.abstractmethod
    def stop_stream(self) -> None:
        """Stop the stream (pre-operational), as coefficient writes and stores require."""

    @abc.abstractmethod
    def read_samples(self, timeout: float = 0.1, max_samples: int | None = None) -> SampleBatch:
        """Samples received since the last call; waits up to ``timeout`` s for at least one."""

    # --- parameters ------------------------------------------------------------------------
    @abc.abstractmethod
    def read(self, index: int, sub: int = 0) -> Any:
        """An OD entry's value (number or string)."""

    @abc.abstractmethod
    def write(self, index: int, sub: int, value: Any) -> None:
        """Write an OD entry; returns once the block confirmed it."""

    def store(self) -> None:
        """Store all parameters (0x1010 sub 1, "save"); pre-operational only."""
        self.write(0x1010, 1, STORE_SIGNATURE)

    def restore(self) -> None:
        """Restore the lab coefficients (0x1011 sub 1, "load"); pre-operational only."""
        self.write(0x1011, 1, RESTORE_SIGNATURE)

    def identity(self) -> BlockIdentity:
        """Read the block's identity, sampling and coefficient record."""
        r = self.read
        return BlockIdentity(
            name=str(r(0x1008, 0)),
            vendor_id=r(0x1018, 1),
            product_code=r(0x1018, 2),
            revision=r(0x1018, 3),
            serial=r(0x1018, 4),
            rate_hz=r(0x2000, 1),
            dv_lsb=r(0x2000, 2),
            dth_lsb=r(0x2000, 3),
            coefficient_revision=r(0x2400, 2),
            coefficient_crc=r(0x2400, 3),
            lab_date=r(0x2400, 1),
            power_on_count=r(0x2400, 4),
        )

    def read_coefficients(self) -> CoefficientSet:
        """The block's full coefficient set (0x2100 subs 1–21, 0x2200 subs 1–30)."""
        accel = [self.read(0x2100, s) for s in range(1, ACCEL_SUBS + 1)]
        gyro = [self.read(0x2200, s) for s in range(1, GYRO_SUBS + 1)]
        return CoefficientSet.from_od(accel, gyro)

    def read_corrections(self) -> tuple[Corrections, int, int]:
        """0x2300: the pre-launch corrections, the session stamp and the apply flag."""
        v = [self.read(0x2300, s) for s in range(1, 9)]
        return Corrections(v[0:3], v[3:6]), int(v[6]), int(v[7])
