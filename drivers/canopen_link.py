"""The SINS-R1 CANopen link (ICD §4) through the canopen stack, over any python-can interface.

* One python-can bus and one Notifier (canopen's ``Network`` owns both); a record logger can
  join that Notifier as another listener (:meth:`CanopenLink.add_listener`).
* The TPDO layout is read from the block (0x1800–0x1803 COB-IDs, 0x1A00–0x1A03 mappings), not
  assumed; the PDO that maps the sequence counter closes a sample.
* PDO callbacks only put the frame on a queue; samples are assembled by the reader
  (:meth:`read_samples`): a sample missing any data PDO since the last closing PDO is lost, not
  guessed, and lost samples are counted from the sequence counter.
* SDO access raises :class:`~sinsbench.protocol.abort.ParameterError` with the block's abort
  code, or 0x05040000 when it did not answer; writes are retried only after reading back that
  they did not land (as on the UART link).
* Heartbeat supervision (a miss is a producer time × ``heartbeat_factor`` without one) and EMCY
  are counted in :attr:`stats` and kept in :attr:`events`.
"""

from __future__ import annotations

import contextlib
import queue
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import can
import canopen
import numpy as np
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.od import ObjectDictionary, default_eds, load_od
from sinsbench.protocol.samples import SampleBatch, SequenceTracker

from .base import BlockLink, LinkError, LinkStats

SAMPLE_INDEX = 0x2010
_FIELD_FMT = {8: "b", 16: "h", 32: "i"}
_UFIELD_FMT = {8: "B", 16: "H", 32: "I"}


@dataclass(frozen=True)
class PdoLayout:
    """One TPDO as the block maps it: its COB-ID and the 0x2010 subs it carries, in order."""

    cob_id: int
    subs: tuple[int, ...]
    fmt: str

    def unpack(self, data: bytes) -> dict[int, int]:
        return dict(zip(self.subs, struct.unpack(self.fmt, bytes(data)[: struct.calcsize(self.fmt)]), strict=True))


class CanopenLink(BlockLink):
    """Host side of the CANopen link.

    Args:
        interface, channel: python-can interface and channel; ``None`` for both takes them from
            python-can's configuration (file or environment), as python-can does.
        node_id: the block's node-ID (default 0x20).
        bitrate: bus bit rate (1 Mbit/s for a SINS-R1).
        sdo_timeout: seconds to wait for an SDO reply.
        retries: tries after the first for an SDO that got no reply.
        heartbeat_factor: heartbeat periods without one before the link counts a loss.
        bus: an already opened python-can bus to use instead.
    """

    def __init__(
        self,
        interface: str | None = "virtual",
        channel: str | None = "sinsbench",
        node_id: int = 0x20,
        bitrate: int = 1_000_000,
        sdo_timeout: float = 0.3,
        retries: int = 2,
        heartbeat_factor: float = 3.0,
        bus: can.BusABC | None = None,
        **bus_kwargs: Any,
    ) -> None:
        self.interface = interface
        self.channel = channel
        self.node_id = node_id
        self.bitrate = bitrate
        self.sdo_timeout = sdo_timeout
        self.reply_window_s = sdo_timeout
        self.retries = retries
        self.heartbeat_factor = heartbeat_factor
        self._bus = bus
        self._bus_kwargs = bus_kwargs
        self.od: ObjectDictionary = load_od()
        self.stats = LinkStats()
        self.sequence = SequenceTracker()
        self.events: deque[str] = deque(maxlen=1000)
        self.layout: list[PdoLayout] = []
        self.network: canopen.Network | None = None
        self.node: canopen.RemoteNode | None = None
        self._frames: queue.SimpleQueue[tuple[int, bytes]] = queue.SimpleQueue()
        self._partial: dict[int, int] = {}
        self._seen_pdos: set[int] = set()
        self._closing = 0
        self._data_cobs: set[int] = set()
        self._request = threading.Lock()
        self._last_heartbeat: float | None = None
        self._heartbeat_period = 0.1
        self._heartbeat_missing = False
        self.incomplete = 0
        self.bootups = 0

    # --- lifetime --------------------------------------------------------------------------
    def open(self) -> None:
        net = canopen.Network()
        try:
            if self._bus is not None:
                net.bus = self._bus
                net.connect()
            else:
                kwargs: dict[str, Any] = dict(self._bus_kwargs)
                if self.interface is not None:
                    kwargs["interface"] = self.interface
                if self.channel is not None:
                    kwargs["channel"] = self.channel
                kwargs.setdefault("bitrate", self.bitrate)
                net.connect(**kwargs)
        except (can.CanError, OSError, ValueError, NotImplementedError, ImportError) as exc:
            raise LinkError(f"cannot open CAN interface {self.interface!r} channel {self.channel!r}: {exc}") from None
        self.network = net
        node = canopen.RemoteNode(self.node_id, canopen.import_od(str(default_eds()), self.node_id))
        net.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = self.sdo_timeout
        node.sdo.MAX_RETRIES = 1  # retries are ours: never resend a write blindly
        node.nmt.add_heartbeat_callback(self._on_heartbeat)
        node.emcy.add_callback(self._on_emcy)
        self.node = node
        self._last_heartbeat = time.monotonic()  # grace: the first one is due within a period

    def close(self) -> None:
        if self.network is not None:
            with contextlib.suppress(Exception):
                self.network.disconnect()
        self.network = None
        self.node = None

    def add_listener(self, listener: can.Listener) -> None:
        """Attach a python-can listener (a logger, say) to the link's one Notifier."""
        if self.network is None or self.network.notifier is None:
            raise LinkError("the CAN link is not open")
        self.network.notifier.add_listener(listener)

    # --- callbacks (Notifier thread: nothing blocking) --------------------------------------
    def _on_heartbeat(self, state: int) -> None:
        now = time.monotonic()
        if state == 0:
            self.bootups += 1
            self.events.append("boot-up: the block restarted (volatile 0x2300 is gone)")
        self._last_heartbeat = now

    def _on_emcy(self, err: canopen.emcy.EmcyError) -> None:
        self.stats.emcy.append((err.code, err.register, bytes(err.data)))
        self.events.append(f"EMCY 0x{err.code:04X} (register 0x{err.register:02X}): {err.get_desc()}")

    def _on_pdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self._frames.put((can_id, bytes(data)))

    # --- PDO layout ------------------------------------------------------------------------
    def read_layout(self) -> list[PdoLayout]:
        """Read the TPDO COB-IDs and mappings from the block (0x1800–0x1803, 0x1A00–0x1A03) and
        subscribe to them. Raises LinkError when the mapping is not one this link can assemble."""
        assert self.network is not None
        layout = []
        for k in range(4):
            cob = int(self.read(0x1800 + k, 1))
            if cob & 0x80000000:
                continue  # PDO not valid
            count = int(self.read(0x1A00 + k, 0))
            subs, fmt = [], "<"
            for i in range(1, count + 1):
                m = int(self.read(0x1A00 + k, i))
                index, sub, bits = m >> 16, (m >> 8) & 0xFF, m & 0xFF
                if index != SAMPLE_INDEX or bits not in _FIELD_FMT:
                    raise LinkError(
                        f"TPDO{k + 1} maps 0x{index:04X} sub {sub} ({bits} bits): not a SINS-R1 sample field"
                    )
                subs.append(sub)
                fmt += _UFIELD_FMT[bits] if sub >= 7 else _FIELD_FMT[bits]
            layout.append(PdoLayout(cob & 0x7FF, tuple(subs), fmt))
        mapped = sorted(s for p in layout for s in p.subs)
        if mapped != list(range(1, 10)):
            raise LinkError(f"the TPDOs map 0x2010 subs {mapped}, not 1–9 once each")
        for p in self.layout:
            self.network.unsubscribe(p.cob_id, self._on_pdo)
        self.layout = layout
        self._closing = next(p.cob_id for p in layout if 7 in p.subs)
        self._data_cobs = {p.cob_id for p in layout if p.cob_id != self._closing}
        for p in layout:
            self.network.subscribe(p.cob_id, self._on_pdo)
        self._heartbeat_period = max(int(self.read(0x1017, 0)), 1) / 1000.0
        return layout

    # --- stream ----------------------------------------------------------------------------
    def start_stream(self) -> None:
        if not self.layout:
            self.read_layout()
        assert self.node is not None
        self.sequence.reset()
        self._partial.clear()
        self._seen_pdos.clear()
        self.node.nmt.state = "OPERATIONAL"

    def stop_stream(self) -> None:
        assert self.node is not None
        self.node.nmt.state = "PRE-OPERATIONAL"

    def heartbeat_ok(self) -> bool:
        """Whether a heartbeat came within ``heartbeat_factor`` producer periods (counts a loss)."""
        last = self._last_heartbeat
        ok = last is not None and time.monotonic() - last < self.heartbeat_factor * self._heartbeat_period
        if not ok and not self._heartbeat_missing:
            self.stats.heartbeat_lost += 1
            self.events.append("heartbeat lost")
        self._heartbeat_missing = not ok
        return ok

    def read_samples(self, timeout: float = 0.1, max_samples: int | None = None) -> SampleBatch:
        layout = {p.cob_id: p for p in self.layout}
        rows: list[tuple[int, ...]] = []
        deadline = time.monotonic() + timeout
        while max_samples is None or len(rows) < max_samples:
            try:
                left = deadline - time.monotonic()
                can_id, data = (
                    self._frames.get(timeout=max(left, 0.0)) if not rows and left > 0 else self._frames.get_nowait()
                )
            except queue.Empty:
                break
            p = layout.get(can_id)
            if p is None:
                continue
            if can_id != self._closing:
                if can_id in self._seen_pdos:  # the closing PDO of the last sample never came
                    self._partial.clear()
                    self._seen_pdos.clear()
                self._partial.update(p.unpack(data))
                self._seen_pdos.add(can_id)
                continue
            fields = p.unpack(data)
            if self._seen_pdos != self._data_cobs:
                self.incomplete += 1
            else:
                v = {**self._partial, **fields}
                rows.append(tuple(v[s] for s in range(1, 10)))
            self._partial.clear()
            self._seen_pdos.clear()
        if not rows:
            self.heartbeat_ok()
            return SampleBatch.empty()
        a = np.array(rows, dtype=np.int64)
        batch = SampleBatch(
            a[:, 6].astype(np.uint16),
            a[:, 8].astype(np.uint32),
            a[:, 0:3].astype(np.int32),
            a[:, 3:6].astype(np.int32),
            a[:, 7].astype(np.uint16),
            np.full(len(rows), np.nan),
        )
        self.stats.lost += self.sequence.update(batch.seq)
        self.stats.discontinuities = self.sequence.discontinuities
        self.stats.samples += len(batch)
        return batch

    # --- parameters ------------------------------------------------------------------------
    def _sdo(self, op: str, index: int, sub: int, data: bytes = b"") -> tuple[bool, bytes]:
        node = self.node
        if node is None:
            raise LinkError("the CAN link is not open")
        try:
            if op == "r":
                return True, node.sdo.upload(index, sub)
            node.sdo.download(index, sub, data)
            return True, b""
        except SdoAbortedError as exc:
            raise ParameterError(exc.code, index, sub) from None
        except SdoCommunicationError:
            self.stats.timeouts += 1
            return False, b""
        except can.CanError as exc:
            raise LinkError(f"CAN bus error: {exc}") from None

    def _send_read(self, index: int, sub: int) -> tuple[bool, bytes]:
        return self._sdo("r", index, sub)

    def _send_write(self, index: int, sub: int, data: bytes) -> bool:
        return self._sdo("w", index, sub, data)[0]
