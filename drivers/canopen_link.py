"""The SINS-R1 CANopen link (ICD §4) through the canopen stack, over any python-can interface.

* One python-can bus and one Notifier (canopen's ``Network`` owns both) with one listener of the
  link's own (:class:`_Router`): a TPDO frame goes to the reader's queue as it is, and never
  through canopen's dispatch; every other frame to canopen's. Neither the record's capture
  (:meth:`CanopenLink.start_capture`) nor a bus-load meter (:meth:`CanopenLink.watch_frames`) is
  another listener: the reader hands them the frames it drains, a batch at a time (the meter with
  the block time their samples span); any other python-can listener can join the Notifier
  (:meth:`CanopenLink.add_listener`).
* The TPDO layout is read from the block (0x1800–0x1803 COB-IDs, 0x1A00–0x1A03 mappings), not
  assumed; the PDO that maps the sequence counter closes a sample.
* PDO callbacks only put the frame on a queue; the reader (:meth:`read_samples`) drains it in
  batches and assembles them in numpy (:meth:`~sinsbench.protocol.pdo.PdoAssembler.feed_frames`):
  a sample whose TPDOs did not come in order between two closes is dropped and counted, not
  guessed, and lost samples are counted from the sequence counter.
* SDO access raises :class:`~sinsbench.protocol.abort.ParameterError` with the block's abort
  code, or 0x05040000 when it did not answer; writes are retried only after reading back that
  they did not land (as on the UART link). A reply is judged on when the host received it (the
  interface's receive stamp where it stamps on the host's clock, else the moment the Notifier
  handed it on) against when the request left, so a reply that came in time is taken however
  late the Notifier thread ran; a window that ends before the Notifier has looked at the bus
  again is waited out for up to ``host_grace_s`` more, and only a look after the window without
  the reply is the block's silence (:class:`~sinsbench.drivers.base.Miss`).
* Heartbeat supervision: a miss is ``heartbeat_factor`` producer times (0x1017) without a
  heartbeat. While the block streams it is measured on the block's own clock, in bus order: the
  block time of the samples that came since the last heartbeat (a producer that stopped while
  the PDOs go on is a loss, and a host slow to read is not), and a loss needs the host clock to
  agree (a simulated block whose samples run ahead of real time while its heartbeat keeps real
  time is not one).
  While it does not stream, the host clock decides (:meth:`CanopenLink.heartbeat_ok`): nothing at
  all heard from the node for that long. Losses and EMCY are counted in :attr:`stats` and kept in
  :attr:`events`; 0x1017 = 0 (no producer) turns the supervision off.
* Temperature: the PDOs carry none, so while the block streams the reader polls 0x2011 over SDO
  once a second of the block's time (one try, in the reader's own thread, between two reads of
  the frame queue: the PDOs queue meanwhile, and a write-back, from the same thread, never meets
  a poll). The samples carry the last value polled (``SampleBatch.temperature_c``), NaN before
  the first; after :data:`TEMPERATURE_GIVE_UP` polls in a row without a reply it stops polling.
"""

from __future__ import annotations

import contextlib
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import can
import canopen
import numpy as np
from canopen.network import MessageListener
from canopen.sdo import SdoAbortedError, SdoClient, SdoCommunicationError
from canopen.sdo.constants import ABORT_GENERAL_ERROR, RESPONSE_ABORTED
from numpy.typing import NDArray

from sinsbench.files.eds import load_od
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.od import COB_ID_SUB, HEARTBEAT, PDO_INVALID, TPDO_COMMUNICATION, TPDO_MAPPING, ObjectDictionary
from sinsbench.protocol.pdo import PdoAssembler, PdoLayout, frame_arrays
from sinsbench.protocol.samples import SampleBatch

from .base import HOST_GRACE_S, LinkError, Miss, RetryingLink, reply_wait
from .lock import BlockLock, can_lock_key

_BUS_ERROR = -1  # a pseudo CAN-ID on the frame queue: the bus failed (wakes a waiting reader)
_OTHER = 1 << 29  # a pseudo CAN-ID on the frame queue: an extended, remote or error frame (no TPDO; a meter drops it)
_UNSEEN = object()  # the router's channel before the first frame
_DRAIN_FRAMES = 20_000  # frames assembled at most per read (5000 samples: 5 s of a 1000 Hz stream)
TEMPERATURE_POLL_US = 1_000_000
"""Block time between two polls of the temperature (0x2011) while the block streams, µs (1 Hz)."""
TEMPERATURE_GIVE_UP = 3
"""Polls of 0x2011 in a row without a reply (or refused) after which the link stops polling."""
STAMP_TRUST_S = 10.0
"""A frame's receive stamp (python-can's ``Message.timestamp``) is taken as the host's wall clock
when it is at most this much older than the moment the Notifier handed the frame on, s; any other
stamp (an adapter's own clock) is not, and the frame counts as received when it was handed on."""
logging.getLogger("canopen").addHandler(logging.NullHandler())  # a library logs; the program decides where
logging.getLogger("can").addHandler(logging.NullHandler())


def _configured_interface() -> str | None:
    """The interface python-can's own configuration (file, environment) names, if any."""
    try:
        return can.util.load_config().get("interface")
    except Exception:
        return None


def _received(stamp: float) -> float:
    """When the host received a frame the Notifier hands on now, on the monotonic clock, s: from
    its receive stamp ``stamp`` where that is the host's wall clock (:data:`STAMP_TRUST_S`), else now."""
    now = time.monotonic()
    age = time.time() - stamp
    return now - max(age, 0.0) if -0.001 <= age <= STAMP_TRUST_S else now


class _TimedSdoClient(SdoClient):
    """canopen's SDO client, its replies judged on when the host received them, not on when the
    waiting thread woke: each reply is queued with its receive time, and a window that ended is
    settled by the Notifier's next look at the bus (:meth:`looked`) or, failing that, by the
    host's grace. One request at a time (the link's request lock); the stack's own retries are
    off (``MAX_RETRIES`` 1), so a try is one request and its reply or none.

    Attributes:
        miss: why the last request got no reply (:class:`~sinsbench.drivers.base.Miss`).
    """

    def __init__(self, link: CanopenLink, rx_cobid: int, tx_cobid: int, od: Any) -> None:
        super().__init__(rx_cobid, tx_cobid, od)
        self.link = link
        self.miss = Miss.SILENT
        self._pending = False  # a request is out and its reply not yet judged
        self._sent = math.inf  # when the request began to leave (monotonic, s)
        self._deadline = math.inf  # the end of its window: from when it had left (monotonic, s)
        self._heard = -math.inf  # every frame received by then has been handed on (monotonic, s)

    # Notifier thread
    def on_response(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self._pending:
            self.responses.put((bytes(data), _received(timestamp)))
        else:
            self.link.stats.late_replies += 1  # no request waits for it: its own was given up

    def looked(self, at: float) -> None:
        """Every frame the host received by ``at`` (monotonic, s) has been handed on."""
        if self._pending and at >= self._deadline > self._heard:
            self._heard = at
            self.responses.put(None)  # wakes the waiting request: its window can be judged

    # the requesting thread
    def send_request(self, request: bytes | bytearray) -> None:
        self.responses = queue.Queue()
        self._sent, self._deadline, self._heard = time.monotonic(), math.inf, -math.inf
        self._pending = True
        super().send_request(request)
        self._deadline = time.monotonic() + self.RESPONSE_TIMEOUT

    def abort(self, abort_code: int = ABORT_GENERAL_ERROR) -> None:
        super().abort(abort_code)
        self._pending = False  # an abort awaits no reply

    def read_response(self) -> bytes:
        try:
            response = self._await()
        finally:
            self._pending, self._deadline = False, math.inf
        if response is None:
            raise SdoCommunicationError("No SDO response received")
        if response[0] == RESPONSE_ABORTED:
            raise SdoAbortedError(int.from_bytes(response[4:8], "little"))
        return response

    def _await(self) -> bytes | None:
        """The reply received within the window, or None (``miss`` says why)."""
        link, deadline = self.link, self._deadline
        while True:
            now = time.monotonic()
            wait = reply_wait(now, deadline, self._heard, link.notifier_runs(), link.host_grace_s)
            if isinstance(wait, Miss):
                self.miss = wait
                if wait is Miss.HOST_LATE:
                    link.tries.host_late_max_s = max(link.tries.host_late_max_s, now - deadline)
                return None
            try:
                item = self.responses.get(timeout=wait)
            except queue.Empty:
                continue
            if item is None:
                continue
            data, received = item
            if received < self._sent or received > deadline:
                link.stats.late_replies += 1  # before this request: another's; after its window: late
                self._heard = max(self._heard, received)
                continue
            behind = time.monotonic() - deadline
            if behind > 0:  # received in time, handed on after the window: the host was late
                link.tries.host_late_replies += 1
                link.tries.host_late_max_s = max(link.tries.host_late_max_s, behind)
            return data


class _Router(can.Listener):
    """The Notifier's one listener: a TPDO frame (a standard data frame of the layout's COB-IDs)
    to the reader's queue as it is (no canopen dispatch, no copy: python-can makes a message per
    frame received); any other frame to canopen's dispatch, and to the queue too (in bus order,
    for the heartbeat supervision, the bus-load meter and the capture) when it is the heartbeat,
    the block streams or a capture records. A queued frame is (CAN-ID, payload, receive stamp),
    or, for a frame the capture cannot write as one line of many (:meth:`_simple`: an extended,
    remote, error or CAN FD frame, one sent, one of another channel), (CAN-ID or :data:`_OTHER`,
    payload, the message itself). After each frame the waiting SDO request learns the bus was
    looked at; a receive error (bus-off, the interface gone, the bus shut down under the link)
    fails the link at once instead of killing the Notifier thread with a traceback on stderr."""

    def __init__(self, link: CanopenLink, dispatch: can.Listener) -> None:
        self.link = link
        self.dispatch = dispatch  # canopen's MessageListener
        self.put = link._frames.put
        self.ids: frozenset[int] = frozenset()
        self.heartbeat = 0x700 + link.node_id
        self.channel: Any = _UNSEEN
        """The channel of the frames received (python-can's ``Message.channel``), from the first."""

    def _simple(self, msg: can.Message) -> bool:
        """Whether a standard data frame is one the capture writes in bulk: received, not CAN FD,
        its DLC its payload's length (a format that keeps the DLC keeps the frame's own), on the
        channel of the first frame."""
        if msg.channel != self.channel:
            if self.channel is not _UNSEEN:
                return False
            self.channel = msg.channel
        return msg.is_rx and not msg.is_fd and msg.dlc == len(msg.data)

    def on_message_received(self, msg: can.Message) -> None:
        can_id = msg.arbitration_id
        plain = not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id)
        if plain and can_id in self.ids:
            ok = msg.channel is self.channel and msg.is_rx and not msg.is_fd and msg.dlc == len(msg.data)
            self.put((can_id, msg.data, msg.timestamp if ok or self._simple(msg) else msg))  # type: ignore[arg-type]
        else:
            self.dispatch.on_message_received(msg)
            link = self.link
            if plain and (can_id == self.heartbeat or link._streaming or link._capture is not None):
                self.put((can_id, msg.data, msg.timestamp if self._simple(msg) else msg))  # type: ignore[arg-type]
            elif not plain and (link._streaming or link._capture is not None):
                self.put((_OTHER, b"", msg))  # seen on the bus, no frame of the block's (queued while
                # it streams or a capture records: nothing drains the queue otherwise)
        sdo = self.link.sdo_client
        if sdo is not None and sdo._pending:  # every frame received up to this one has been handed on
            sdo.looked(_received(msg.timestamp))

    __call__ = on_message_received  # the Notifier calls the listener: one call a frame, not two

    def on_error(self, exc: Exception) -> None:
        self.link._on_bus_error(exc)


class CanopenLink(RetryingLink):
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
        od: the block's object dictionary, the profile's EDS (default: the shipped SINS-R1 one);
            the canopen stack's node reads the same file.
        bus_factory: opens the bus (under the node's lock) instead of ``can.Bus`` with
            ``interface``, ``channel``, ``bitrate`` and ``bus_kwargs`` (the CLI's python-can options).
        host_grace_s: how long past a reply window to wait for the Notifier to look at the bus, s.
    """

    has_pdo_mapping = True
    has_heartbeat = True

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
        od: ObjectDictionary | None = None,
        bus_factory: Callable[[], can.BusABC] | None = None,
        host_grace_s: float = HOST_GRACE_S,
        **bus_kwargs: Any,
    ) -> None:
        super().__init__(od or load_od(node_id=node_id), retries, sdo_timeout)
        self.interface = interface
        self.channel = channel
        self.node_id = node_id
        self.bitrate = bitrate
        self.heartbeat_factor = heartbeat_factor
        self._bus = bus
        self._bus_kwargs = bus_kwargs
        self._bus_factory = bus_factory
        self.layout: list[PdoLayout] = []
        self.network: canopen.Network | None = None
        self.node: canopen.RemoteNode | None = None
        self._frames: queue.SimpleQueue[tuple[int, bytes, Any]] = queue.SimpleQueue()
        self._drain_lock = threading.RLock()  # one drain at a time: the reader's, or the capture's pull
        self._capture: Any = None  # the record's capture, written from the drained frames
        self._watchers: list[Any] = []  # bus-load meters the reader counts its drained frames into
        self._watch_us: int | None = None  # block time of the last sample counted into them, µs
        self._router: _Router | None = None
        self._held = SampleBatch.empty()  # samples assembled beyond a read's max_samples
        self.assembler: PdoAssembler | None = None
        self._last_heartbeat: float | None = None  # host clock of the last heartbeat
        self._hb_ref_us: int | None = None  # block time of the first sample after the last heartbeat
        self._heartbeat_period = 0.1
        self._heartbeat_missing = False
        self._streaming = False
        self.bootups = 0
        self._block_lock: BlockLock | None = None
        self._bus_error: LinkError | None = None
        self.temperature_c = math.nan  # the last 0x2011 polled, °C (NaN: none yet)
        self._temp_poll_us: int | None = None  # block time of the last poll
        self._temp_failures = 0
        self.host_grace_s = host_grace_s
        self.sdo_client: _TimedSdoClient | None = None
        self.notifier_gate = threading.Lock()
        """Held by the Notifier through each receive from the bus; whoever else holds it stops the
        Notifier between receives (how a test starves the host's reader without loading the machine)."""

    # --- lifetime --------------------------------------------------------------------------
    def open(self) -> None:
        if self._bus is None and self._block_lock is None:  # a bus handed in is the caller's to guard
            self._block_lock = BlockLock(
                can_lock_key(self.interface, self.channel, self.node_id),
                f"CAN {self.interface or 'default'} {self.channel or 'default'} node 0x{self.node_id:02X}",
            )
        if self._block_lock is not None:
            self._block_lock.acquire()  # PortBusyError at once when another process holds the node
        net = canopen.Network()
        net.NOTIFIER_CYCLE = 0.1  # s: close() waits one receive at most on a quiet bus (canopen's 1 s)
        try:
            if self._bus is not None:
                net.bus = self._bus
            elif self._bus_factory is not None:
                net.bus = self._bus_factory()
            else:
                kwargs: dict[str, Any] = dict(self._bus_kwargs)
                if self.interface is not None:
                    kwargs["interface"] = self.interface
                if self.channel is not None:
                    kwargs["channel"] = self.channel
                kwargs.setdefault("bitrate", self.bitrate)
                net.bus = can.Bus(**kwargs)
            self._watch_receives(net.bus)
            self._router = _Router(self, MessageListener(net))
            self._router.ids = frozenset(p.cob_id for p in self.layout)
            net.listeners = [self._router]  # type: ignore[list-item]  # canopen's dispatch behind the link's own
            net.connect()
        except (can.CanError, OSError, ValueError, NotImplementedError, ImportError) as exc:
            if self._block_lock is not None:
                self._block_lock.release()
            if self.interface is None and not _configured_interface():
                raise LinkError(
                    "no CAN interface: give --interface and --channel, or name them in python-can's "
                    "configuration (~/.canrc, or CAN_INTERFACE and CAN_CHANNEL)"
                ) from None
            configured = "(from python-can's configuration)"
            iface = configured if self.interface is None else repr(self.interface)
            chan = configured if self.channel is None else repr(self.channel)
            raise LinkError(f"cannot open CAN interface {iface} channel {chan}: {exc}") from None
        self.network = net
        self._bus_error = None
        node = canopen.RemoteNode(self.node_id, canopen.import_od(str(self.od.eds_path), self.node_id))
        sdo = _TimedSdoClient(self, node.sdo.rx_cobid, node.sdo.tx_cobid, node.object_dictionary)
        node.sdo = node.sdo_channels[0] = self.sdo_client = sdo
        net.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = self.reply_window_s
        node.sdo.MAX_RETRIES = 1  # retries are ours: never resend a write blindly
        node.nmt.add_heartbeat_callback(self._on_heartbeat)
        node.emcy.add_callback(self._on_emcy)
        self.node = node
        self._last_heartbeat = time.monotonic()  # grace: the first one is due within a period

    def close(self) -> None:
        if self.network is not None:
            bus = self.network.bus
            with contextlib.suppress(Exception):
                self.network.disconnect()  # the Notifier is stopped (its thread joined) before the bus is shut
            if bus is not None:
                vars(bus).pop("recv", None)  # the bus's own recv back (a bus handed in goes as it came)
        self.network = None
        self.sdo_client = None
        self.node = None
        if self._block_lock is not None:
            self._block_lock.release()

    def _watch_receives(self, bus: can.BusABC) -> None:
        """Wrap the bus's ``recv`` (the Notifier's one call into the bus) on this instance: each
        receive runs under :attr:`notifier_gate`, and one that returns nothing tells the waiting
        SDO request that every frame received before it began has been handed on (on a quiet bus
        no frame would say so)."""
        recv, gate, monotonic = bus.recv, self.notifier_gate, time.monotonic

        def watched_recv(timeout: float | None = None) -> can.Message | None:
            with gate:
                began = monotonic()
                msg = recv(timeout)
            if msg is None:
                sdo = self.sdo_client
                if sdo is not None and sdo._pending:
                    sdo.looked(began)
            return msg

        bus.recv = watched_recv  # type: ignore[method-assign]

    def notifier_runs(self) -> bool:
        """Whether the Notifier is receiving from the bus (the link open, the bus not failed): only
        then can the host's own reader be late."""
        return self.network is not None and self._bus_error is None

    def set_reply_window(self, seconds: float) -> None:
        """Wait ``seconds`` for each SDO reply from now on (also on an open link)."""
        self.reply_window_s = seconds
        if self.node is not None:
            self.node.sdo.RESPONSE_TIMEOUT = seconds

    def add_listener(self, listener: can.Listener) -> None:
        """Attach a python-can listener (a logger, say) to the link's one Notifier."""
        if self.network is None or self.network.notifier is None:
            raise LinkError("the CAN link is not open")
        self.network.notifier.add_listener(listener)

    def watch_frames(self, listener: Any) -> bool:
        """Count every frame the reader drains into ``listener`` (a bus-load meter:
        :class:`~sinsbench.session.bus_meter.FrameMeter`), a batch at a time with the block time
        its samples span (``listener.count(ids, rows, lengths, block_s)``): no per-frame work in
        the Notifier. While the block streams every frame is drained; before, only heartbeats."""
        if listener not in self._watchers:
            self._watchers.append(listener)
        return True

    def unwatch_frames(self, listener: Any) -> None:
        with contextlib.suppress(ValueError):
            self._watchers.remove(listener)

    def nmt_state(self) -> str | None:
        return None if self.node is None else str(self.node.nmt.state)

    def start_capture(self, listener: Any) -> None:
        """Record every frame to ``listener`` from now on; frames that came before are dropped, so
        the samples a caller reads from here on are all in the capture. A record's capture (one
        with ``write_frames(ids, rows, lengths, stamps, channel)``, the
        :class:`~sinsbench.session.can_capture.CanCapture`) is handed the frames as the reader
        drains them, a batch at a time (every frame received is queued while it records); those
        still queued are handed on after each SDO transfer, by
        :meth:`stop_capture`, and whenever the capture calls its ``pull``, set here (its flush
        and its stop do); any other python-can listener joins the Notifier."""
        if callable(getattr(listener, "write_frames", None)):
            self._capture = listener
            if hasattr(listener, "pull"):
                listener.pull = self._hand_on
        else:
            self.add_listener(listener)
        while True:
            try:
                self._frames.get_nowait()
            except queue.Empty:
                break
        if self.assembler is not None:
            self.assembler.reset()
        self._held = SampleBatch.empty()
        self.sequence.reset()  # what was dropped here is not a loss of the link
        self._hb_ref_us = None  # nor were the heartbeats dropped with it
        self._watch_us = None

    def remove_listener(self, listener: can.Listener) -> None:
        """Detach a listener added by :meth:`add_listener` or a capture (:meth:`stop_capture`),
        before closing its file."""
        if listener is self._capture:
            self.stop_capture(listener)
            return
        if self.network is not None and self.network.notifier is not None:
            with contextlib.suppress(ValueError):
                self.network.notifier.remove_listener(listener)

    def stop_capture(self, listener: Any) -> None:
        """Stop recording to ``listener``: a record's capture is handed every frame queued so far
        first (their samples are kept for the next read); a listener leaves the Notifier."""
        if listener is not self._capture:
            self.remove_listener(listener)
            return
        try:
            self._hand_on()
        finally:
            self._capture = None
            if getattr(listener, "pull", None) == self._hand_on:
                listener.pull = None

    def _hand_on(self, wait: bool = True) -> None:
        """Hand the capture every frame queued so far; their samples are kept for the next read.
        ``wait=False``: not while another thread drains (it hands them on itself)."""
        if not self._drain_lock.acquire(blocking=wait):
            return
        try:
            frames = self._drain(2**62, 0.0)
            if frames:
                self._held = SampleBatch.concat([self._held, *self._assemble(self.assembler, frames)])
        except LinkError:
            pass  # the bus failed: what came before the failure was handed on (read_samples says it)
        finally:
            self._drain_lock.release()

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

    def _on_bus_error(self, exc: Exception) -> None:
        if self._bus_error is None:
            self._bus_error = LinkError(f"CAN bus error: {exc}")
            self.events.append(f"CAN bus error: {exc}")
            self._frames.put((_BUS_ERROR, b"", math.nan))
        # The Notifier calls recv again at once; on a dead bus that would spin a core until close()
        # stops it. Nothing is lost by waiting here: the bus carries nothing any more.
        time.sleep(0.05)

    # --- PDO layout ------------------------------------------------------------------------
    def read_mapping(self) -> list[tuple[int, list[int]]]:
        """The block's valid TPDOs as it maps them: (COB-ID, 0x1A0x entries) from 0x1800–0x1803 and
        0x1A00–0x1A03, as read (an identity check compares them with the ICD's)."""
        mapping = []
        for k in range(self.od.tpdo_count):
            cob = int(self.read(TPDO_COMMUNICATION + k, COB_ID_SUB))
            if cob & PDO_INVALID:
                continue  # PDO not valid
            count = int(self.read(TPDO_MAPPING + k, 0))
            mapping.append((cob, [int(self.read(TPDO_MAPPING + k, i)) for i in range(1, count + 1)]))
        return mapping

    def read_layout(self, mapping: list[tuple[int, list[int]]] | None = None) -> list[PdoLayout]:
        """Take the TPDO layout from the block (or from ``mapping`` as :meth:`read_mapping` gave it)
        and subscribe to it. Raises LinkError when the mapping is not one this link can assemble."""
        assert self.network is not None
        layout = []
        for cob, entries in self.read_mapping() if mapping is None else mapping:
            try:
                layout.append(PdoLayout.from_mapping(cob, entries, self.od.objects.sample))
            except ValueError as exc:
                raise LinkError(f"TPDO on 0x{cob & 0x7FF:03X}: {exc}") from None
        try:
            assembler = PdoAssembler(layout)
        except ValueError as exc:
            raise LinkError(str(exc)) from None
        self.layout, self.assembler = layout, assembler
        if self._router is not None:
            self._router.ids = frozenset(p.cob_id for p in layout)
        self._heartbeat_period = int(self.read(HEARTBEAT, 0)) / 1000.0  # 0: the block sends none
        return layout

    # --- stream ----------------------------------------------------------------------------
    def start_stream(self) -> None:
        if not self.layout:
            self.read_layout()
        assert self.node is not None
        self.sequence.reset()
        assert self.assembler is not None
        self.assembler.reset()
        self._held = SampleBatch.empty()
        self._hb_ref_us = None
        self._watch_us = None
        self._temp_poll_us = None  # poll at the first sample
        self._streaming = True
        self.node.nmt.state = "OPERATIONAL"

    def stop_stream(self) -> None:
        assert self.node is not None
        self._streaming = False
        self.node.nmt.state = "PRE-OPERATIONAL"

    @property
    def heartbeat_window_s(self) -> float:
        """Time without a heartbeat that counts as a loss, s (0: not supervised)."""
        return self.heartbeat_factor * self._heartbeat_period

    def _heartbeat_lost(self, gap_s: float, clock: str) -> None:
        if not self._heartbeat_missing:
            self.stats.heartbeat_lost += 1
            self.events.append(
                f"heartbeat lost: none for {gap_s:.2f} s of {clock} "
                f"({self.heartbeat_factor:g} × the producer time of {self._heartbeat_period * 1e3:.0f} ms allowed)"
            )
        self._heartbeat_missing = True

    def _supervise(self, time_us: int | None) -> None:
        """The reader took a heartbeat (None) or a sample stamped ``time_us`` (block time, µs), in
        bus order: count a loss when the block's own time ran past the window without a heartbeat."""
        if time_us is None:
            self._hb_ref_us, self._heartbeat_missing = None, False  # measured from the next sample
            return
        window_us = self.heartbeat_window_s * 1e6
        if self._hb_ref_us is None:
            self._hb_ref_us = time_us
            return
        gap_us = (time_us - self._hb_ref_us) % 2**32
        if gap_us >= 2**31:  # block time went back: a restart, not a heartbeat question
            self._hb_ref_us = time_us
        elif window_us > 0 and gap_us > window_us and self._host_gap_s() >= self.heartbeat_window_s:
            # both clocks: the block's (a host slow to read is not a loss) and the host's (a
            # simulated block whose samples run ahead of real time while its heartbeat keeps
            # real time is not one either); for a real block the two agree
            self._heartbeat_lost(gap_us * 1e-6, "the block's time while its PDOs kept coming")

    def _host_gap_s(self) -> float:
        """Host seconds since the last heartbeat was received (inf: none yet)."""
        last = self._last_heartbeat
        return time.monotonic() - last if last is not None else math.inf

    def heartbeat_missing(self) -> bool:
        """Whether the supervision (block clock while streaming, host clock otherwise) last found the
        heartbeat missing; asking does not count a loss, so a console may ask on every refresh."""
        return self._heartbeat_missing

    def wait_for_heartbeat(self, timeout: float) -> str | None:
        """The NMT state the block's next heartbeat reports, None when none came within ``timeout`` s."""
        if self.node is None:
            raise LinkError("the CAN link is not open")
        try:
            return str(self.node.nmt.wait_for_heartbeat(timeout=timeout))
        except canopen.nmt.NmtError:
            return None

    def heartbeat_ok(self) -> bool:
        """Whether a heartbeat came within the window on the host clock; counts a loss when not.
        Always True when 0x1017 is 0. The reader asks it only while the block is not streaming
        (a streaming block is supervised on its own clock, see the module doc)."""
        window = self.heartbeat_window_s
        if window <= 0:
            return True
        last = self._last_heartbeat
        gap = time.monotonic() - last if last is not None else math.inf
        if gap >= window:
            self._heartbeat_lost(gap, "host time")
        else:
            self._heartbeat_missing = False
        return gap < window

    @property
    def incomplete(self) -> int:
        """Samples dropped because their TPDOs did not all come, in order, once each."""
        return self.assembler.incomplete if self.assembler is not None else 0

    @property
    def suspect(self) -> int:
        """Samples dropped whose TPDOs came in order, beside a sample whose did not."""
        return self.assembler.suspect if self.assembler is not None else 0

    def read_samples(self, timeout: float = 0.1, max_samples: int | None = None) -> SampleBatch:
        if self._bus_error is not None:
            raise self._bus_error
        asm = self.assembler
        if asm is None:  # no layout yet: what is queued (heartbeats, SDO replies) to the capture
            with self._drain_lock:
                if frames := self._drain(_DRAIN_FRAMES, 0.0):
                    self._assemble(None, frames)
            return SampleBatch.empty()
        limit = _DRAIN_FRAMES if max_samples is None else max(4 * max_samples, 4)
        with self._drain_lock:
            parts, got, self._held = [self._held], len(self._held), SampleBatch.empty()
            deadline = time.monotonic() + timeout
            while got == 0:
                frames = self._drain(limit, deadline - time.monotonic())
                if not frames:
                    break
                for b in self._assemble(asm, frames):
                    parts.append(b)
                    got += len(b)
        if not got:
            if not self._streaming:
                self.heartbeat_ok()
            return SampleBatch.empty()
        batch = SampleBatch.concat(parts)
        if max_samples is not None and len(batch) > max_samples:
            batch, self._held = batch[:max_samples], batch[max_samples:]  # the rest for the next read
        batch = self._count_sequence(batch)
        if not len(batch):
            return batch
        batch = replace(batch, temperature_c=np.full(len(batch), self.temperature_c))  # held since the last poll
        self._poll_temperature(int(batch.time_us[-1]))
        return batch

    def _drain(self, limit: int, wait_s: float) -> list[tuple[int, bytes, Any]]:
        """Up to ``limit`` frames from the queue: all that wait, or the first to come within
        ``wait_s`` seconds and those behind it."""
        q = self._frames
        get = q.get_nowait
        try:
            frames = [q.get(timeout=wait_s) if wait_s > 0 else get()]
        except queue.Empty:
            return []
        while (n := min(q.qsize(), limit - len(frames))) > 0:  # this thread alone takes from the queue:
            frames += [get() for _ in range(n)]  # the n it holds are there
        return frames

    def _assemble(self, asm: PdoAssembler | None, frames: list[tuple[int, bytes, Any]]) -> list[SampleBatch]:
        """The samples of a run of queued frames, assembled in one vectorised pass (and the frames
        handed to the capture); the heartbeat supervision sees them in bus order at the run's
        grain (a heartbeat among them restarts the block-time measure from the run's last sample)."""
        ids, data, lengths = frame_arrays(frames)
        failed = np.flatnonzero(ids == _BUS_ERROR)
        end = int(failed[0]) if failed.size else len(frames)  # the frames received before the bus failed
        capture = self._capture
        if capture is not None and getattr(capture, "stopped", False):  # its file closed: records no more
            self._capture = capture = None
        if capture is not None and end:
            stamps = [f[2] for f in frames[:end]]
            capture.write_frames(ids[:end], data[:end], lengths[:end], stamps, self._router_channel())
        if failed.size:
            raise self._bus_error or LinkError("CAN bus error")
        if asm is None:
            return []
        b = asm.feed_frames(ids, data, lengths)
        if self._watchers:
            self._count_watched(ids, data, lengths, b)
        beat = bool(np.any(ids == 0x700 + self.node_id))
        if len(b):
            self._supervise(int(b.time_us[0]))
        if beat:
            self._supervise(None)
        if len(b):
            self._supervise(int(b.time_us[-1]))
        return [b] if len(b) else []

    def _router_channel(self) -> Any:
        """The channel of the frames received (None before the first)."""
        ch = self._router.channel if self._router is not None else _UNSEEN
        return None if ch is _UNSEEN else ch

    def _count_watched(
        self, ids: NDArray[np.int64], data: NDArray[np.uint8], lengths: NDArray[np.int64], b: SampleBatch
    ) -> None:
        """The drained frames into each watcher, with the block time from the last sample counted
        before them to the last of theirs (the first batch, or after block time went back: from
        its own first sample), so the sum is the block time from the first sample to the last."""
        block_s = 0.0
        if len(b):
            last = int(b.time_us[-1])
            step = (last - self._watch_us) % 2**32 if self._watch_us is not None else 2**31
            if step >= 2**31:  # none before, or a restart
                step = (last - int(b.time_us[0])) % 2**32
            block_s = step * 1e-6
            self._watch_us = last
        for w in list(self._watchers):
            w.count(ids, data, lengths, block_s)

    def _poll_temperature(self, time_us: int) -> None:
        """Read 0x2011 (0.01 °C) once when a second of block time has passed since the last poll."""
        if not self._streaming or self._temp_failures >= TEMPERATURE_GIVE_UP:
            return
        last = self._temp_poll_us
        if last is not None and (time_us - last) % 2**32 < TEMPERATURE_POLL_US:
            return
        self._temp_poll_us = time_us
        index, sub = self.od.objects.temperature_value
        try:
            with self._request:  # one try: a poll is never worth the retries a write gets
                ok, data = self._send_read(index, sub)
            entry = self.od.entry(index, sub)
            if ok:
                self.temperature_c = int(entry.decode(data[: entry.size] if entry.size is not None else data)) / 100.0
                self._temp_failures = 0
                return
        except ParameterError:
            pass
        self._temp_failures += 1
        if self._temp_failures == TEMPERATURE_GIVE_UP:
            self.events.append(
                f"0x{index:04X} (temperature) did not answer {TEMPERATURE_GIVE_UP} polls in a row: no longer polled"
            )

    # --- parameters ------------------------------------------------------------------------
    def _sdo(self, op: str, index: int, sub: int, data: bytes = b"") -> tuple[bool, bytes]:
        node = self.node
        if node is None:
            raise LinkError("the CAN link is not open")
        if self._bus_error is not None:
            raise self._bus_error
        try:
            if op == "r":
                return True, node.sdo.upload(index, sub)
            node.sdo.download(index, sub, data)
            return True, b""
        except SdoAbortedError as exc:
            raise ParameterError(exc.code, index, sub) from None
        except SdoCommunicationError:
            self.stats.timeouts += 1
            self._miss = self.sdo_client.miss if self.sdo_client is not None else Miss.SILENT
            return False, b""
        except can.CanError as exc:
            self.events.append(f"CAN bus error: {exc}")  # also when the Notifier has not met it yet
            raise LinkError(f"CAN bus error: {exc}") from None
        finally:
            if self._capture is not None:  # the transfer's frames to the capture now: a write-back
                self._hand_on(wait=False)  # reads no samples (what streams meanwhile is kept for the next read)

    def _send_read(self, index: int, sub: int) -> tuple[bool, bytes]:
        return self._sdo("r", index, sub)

    def _send_write(self, index: int, sub: int, data: bytes) -> bool:
        return self._sdo("w", index, sub, data)[0]
