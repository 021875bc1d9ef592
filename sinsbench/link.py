"""The one link interface: what the session and the commands may ask of a block, whatever carries
it (UART, CANopen, a link of another make).

:class:`BlockLink` is to a SINS-R1 link what python-can's ``BusABC`` is to a CAN bus: an abstract
base whose every optional capability is a method or attribute **with a default**, so a caller
never asks ``hasattr``: a CANopen-only call (the TPDO mapping, the heartbeat, the boot-ups, the
capture listener) is answered on a UART link by the base's default ("nothing", "no", 0). The
drivers (``drivers/``) implement it; nothing in ``sinsbench`` imports them except the CLI's
composition root (``sinsbench/commands/``), which builds a driver from a :class:`LinkAddress`.

A link gives a stream of :class:`~sinsbench.protocol.samples.SampleBatch` and parameter access
(read, write, store, restore, identity). Every refusal or silence from the block raises
:class:`~sinsbench.protocol.abort.ParameterError` with the ICD abort code and a plain message;
a link that cannot be opened or has died raises :class:`LinkError`.
"""

from __future__ import annotations

import abc
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.errors import LinkError
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.od import ObjectDictionary
from sinsbench.protocol.pdo import PdoLayout
from sinsbench.protocol.samples import SampleBatch, SequenceTracker

__all__ = ["BlockIdentity", "BlockLink", "LinkAddress", "LinkError", "LinkStats", "ParameterError"]


@dataclass
class LinkStats:
    """Link health counters.

    Attributes:
        samples: samples delivered.
        lost: samples missing from the sequence (dropped frames, incomplete PDO sets).
        bad_frames: frames dropped on UART: a bad header, a bad CRC, a frame cut by another, or one no sync follows.
        resyncs: times the UART parser had to hunt for the next sync.
        garbage_bytes: bytes dropped while resynchronising.
        discontinuities: sequence jumps that are not losses (reboot, reset).
        duplicates: samples received twice, identical (a repeated frame), dropped.
        reordered: samples received after a later one (out of order), dropped (counted lost).
        timeouts: parameter requests that got no reply in time (each try).
        retries: parameter requests sent again.
        late_replies: replies that arrived after their window and were ignored.
        emcy: emergency messages received, as (code, register, data) (CAN).
        heartbeat_lost: times the heartbeat was missed (CAN).
        reconnects: times the link was lost and reopened (UART: a cable pulled and put back).
    """

    samples: int = 0
    lost: int = 0
    bad_frames: int = 0
    resyncs: int = 0
    garbage_bytes: int = 0
    discontinuities: int = 0
    duplicates: int = 0
    reordered: int = 0
    timeouts: int = 0
    retries: int = 0
    late_replies: int = 0
    emcy: list[tuple[int, int, bytes]] = field(default_factory=list)
    heartbeat_lost: int = 0
    reconnects: int = 0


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


@dataclass(frozen=True)
class LinkAddress:
    """Where a block is and how it is reached: what the composition root turns into a driver
    (``sinsbench.commands.common.make_link``), and what a session record says of its link.

    Attributes:
        kind: ``"uart"`` or ``"canopen"``.
        port: UART: a pyserial URL or device (``/dev/ttyUSB0``, ``socket://127.0.0.1:PORT``, a pty).
        baudrate: UART line rate, bit/s (None: the profile's).
        interface, channel: CANopen: python-can interface and channel (None: python-can's configuration).
        node_id: CANopen node-ID (None: the profile's).
        bitrate: CAN bit rate, bit/s (None: the profile's).
    """

    kind: Literal["uart", "canopen"]
    port: str | None = None
    baudrate: int | None = None
    interface: str | None = None
    channel: str | None = None
    node_id: int | None = None
    bitrate: int | None = None

    def info(self, default_node_id: int | None = None) -> dict[str, Any]:
        """What a session record says of the link (``meta.json``'s ``link``)."""
        if self.kind == "uart":
            return {"kind": "uart", "port": self.port}
        node = self.node_id if self.node_id is not None else default_node_id
        out: dict[str, Any] = {"kind": "canopen", "interface": self.interface, "channel": self.channel, "node_id": node}
        if self.bitrate is not None:
            out["bitrate"] = self.bitrate
        return out


class BlockLink(abc.ABC):
    """A link to one block. Use as a context manager. The stream may be read from one thread
    while another does parameter access; parameter requests are serialised. A write is never
    applied twice in effect (the drivers share how: ``drivers.base.RetryingLink``).

    Optional capabilities, with the defaults of a link that has none of them (a UART one):
    :attr:`has_pdo_mapping` (the stream travels in TPDOs the block maps: :meth:`read_mapping`,
    :meth:`read_layout`, :attr:`layout`), :attr:`has_heartbeat` (:meth:`heartbeat_missing`,
    :meth:`wait_for_heartbeat`), :attr:`bootups`, :meth:`stop_capture`. Every link has
    :attr:`stats`, :attr:`sequence` (its loss counter, whose ``jumps`` tell restarts) and
    :attr:`events` (what it saw, in words), set up by :meth:`__init__`.
    """

    has_pdo_mapping: bool = False
    """Whether the stream travels in TPDOs whose mapping the block defines (CANopen)."""
    has_heartbeat: bool = False
    """Whether the block sends a heartbeat the link supervises (CANopen)."""
    bootups: int = 0
    """Boot-up messages seen since the link opened (a restart the block announced; CANopen)."""
    layout: Sequence[PdoLayout] = ()
    """The TPDO layout the link assembles samples from (CANopen, once read)."""

    def __init__(self, od: ObjectDictionary, retries: int, reply_window_s: float) -> None:
        """``od``: the block's object dictionary (the profile's EDS); ``retries``: tries after the
        first for a request that got no reply; ``reply_window_s``: how long each try waits, s."""
        self.od = od
        self.retries = retries
        self.reply_window_s = reply_window_s
        self.stats = LinkStats()
        self.sequence = SequenceTracker()
        self.events: deque[str] = deque(maxlen=1000)
        self._request = threading.Lock()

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

    def set_reply_window(self, seconds: float) -> None:
        """Wait ``seconds`` for each reply from now on (also on an open link)."""
        self.reply_window_s = seconds

    # --- stream ----------------------------------------------------------------------------
    def heartbeat_missing(self) -> bool:
        """Whether the block's liveness signal is missing right now (never counts a loss itself).
        A link without one (UART) says False."""
        return False

    def wait_for_heartbeat(self, timeout: float) -> str | None:
        """The NMT state the block's next heartbeat reports (``"OPERATIONAL"``, ...), or None when
        none came within ``timeout`` s, or the link has no heartbeat (UART)."""
        return None

    @abc.abstractmethod
    def start_stream(self) -> None:
        """Make the block stream samples (operational); loss counting restarts with the stream."""

    @abc.abstractmethod
    def stop_stream(self) -> None:
        """Stop the stream (pre-operational), as coefficient writes and stores require."""

    @abc.abstractmethod
    def read_samples(self, timeout: float = 0.1, max_samples: int | None = None) -> SampleBatch:
        """Samples received since the last call; waits up to ``timeout`` s for at least one."""

    @abc.abstractmethod
    def start_capture(self, sink: Any) -> None:
        """Record the raw link from now on (UART: a bytes callable; CAN: a python-can listener);
        whatever was received before is dropped, so what is read from here on is in the record."""

    def stop_capture(self, sink: Any) -> None:
        """Stop recording to ``sink`` (before its file is closed). The default does nothing."""
        return None

    def watch_frames(self, listener: Any) -> bool:
        """Let ``listener``, a bus-load meter (:class:`~sinsbench.session.bus_meter.FrameMeter`: its
        ``count(ids, rows, lengths, block_s)``), count every frame the link receives; False where
        the link carries no frames (UART), True once it is attached."""
        return False

    def unwatch_frames(self, listener: Any) -> None:
        """Detach a listener :meth:`watch_frames` attached. The default does nothing."""
        return None

    def nmt_state(self) -> str | None:
        """The block's network-management state as the link last saw it (CANopen: ``OPERATIONAL``,
        ``PRE-OPERATIONAL``, ...); None where the link has none (UART)."""
        return None

    def heartbeat_ok(self) -> bool:
        """Check the liveness signal on the host's clock now (a link without one: True)."""
        return True

    def read_mapping(self) -> list[tuple[int, list[int]]]:
        """The block's valid TPDOs as it maps them: (COB-ID, mapping entries). A link without
        PDOs (UART) has none."""
        return []

    def read_layout(self, mapping: list[tuple[int, list[int]]] | None = None) -> list[PdoLayout]:
        """Take the TPDO layout from the block (or from ``mapping``) and assemble samples by it.
        A link without PDOs (UART) has nothing to take: []."""
        return []

    def _count_sequence(self, batch: SampleBatch) -> SampleBatch:
        """Pass a received batch through :attr:`sequence`: the batch without repeated and late
        samples; the losses, duplicates, reordered samples and restarts counted in :attr:`stats`."""
        stats, tracker = self.stats, self.sequence
        batch, lost = tracker.feed(batch)
        stats.lost += lost
        stats.discontinuities, stats.duplicates, stats.reordered = (
            tracker.discontinuities,
            tracker.duplicates,
            tracker.reordered,
        )
        stats.samples += len(batch)
        return batch

    # --- parameters ------------------------------------------------------------------------
    @abc.abstractmethod
    def read(self, index: int, sub: int = 0) -> Any:
        """An OD entry's value (number or string); ParameterError when the block refused or did
        not answer."""

    @abc.abstractmethod
    def write(self, index: int, sub: int, value: Any) -> None:
        """Write an OD entry; returns once the block confirmed it (never applied twice in effect)."""

    @abc.abstractmethod
    def write_raw(self, index: int, sub: int, data: bytes) -> None:
        """Write wire bytes as they are (no encoding: a wrong length reaches the block)."""

    @abc.abstractmethod
    def store(self) -> None:
        """Store all parameters (0x1010 sub 1, "save"); pre-operational only."""

    @abc.abstractmethod
    def restore(self) -> None:
        """Restore the lab coefficients (0x1011 sub 1, "load"); pre-operational only."""

    @abc.abstractmethod
    def identity(self) -> BlockIdentity:
        """Read the block's identity, sampling and coefficient record."""

    @abc.abstractmethod
    def read_coefficients(self) -> CoefficientSet:
        """The block's full coefficient set (0x2100, 0x2200)."""

    @abc.abstractmethod
    def read_corrections(self) -> tuple[Corrections, int, int]:
        """0x2300: the pre-launch corrections, the session stamp and the apply flag."""
