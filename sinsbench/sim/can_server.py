"""The virtual block on a CAN bus (ICD §4), through the canopen stack's local node.

canopen's :class:`~canopen.LocalNode` is the SDO server (expedited and segmented), the NMT slave
and the heartbeat producer, on the block's own object dictionary (its profile's EDS, the file the
host's link reads too); the block (:mod:`.block`) answers every read and write through the
node's callbacks, so the ICD's checks and abort codes are the block's own. SDO requests are
handed to a worker thread (so a delayed reply, a fault hook, never blocks the Notifier); a
streaming thread sends the four TPDOs per sample in order while the node is operational, and an
EMCY when a fault bit appears. One python-can bus, one Notifier (canopen's), both owned here.

Pacing: ``speed=1.0`` real time, ``k`` k times faster (sent in bursts of :data:`BURST_S`);
``None`` unpaced: as fast as the host takes the samples, the way a pseudo-terminal's buffer holds
an unpaced UART block. The host's reads are seen on the wire: while the block streams, the CAN link
reads the temperature (0x2011) once a second of the block's time it has taken, so the block runs
at most :data:`LEAD_S` of its time past where it stood when the last such read came (or where its
stream was started). Once a host has polled, the block waits there up to ``hold_s`` (default
:data:`HOLD_S`; None, for tests that must not lose pace: until it polls) of wall time for the
next poll (a host busy with its final fit is not sent what it will never read); a
host that never polled (another tool), or whose polls stopped, gets the rest at the pace a
1 Mbit/s bus carries four 8-byte frames a sample (about 2000 samples/s), until it polls. Unpaced
on an in-process virtual bus the block's frames come faster than any real bus carries them: the
host's bus-load meter counts them against the block's own time
(:class:`~sinsbench.session.bus_meter.FrameMeter`).
"""

from __future__ import annotations

import contextlib
import copy
import math
import queue
import struct
import threading
import time
from collections.abc import Callable

import can
import canopen
import numpy as np
from canopen.sdo import SdoAbortedError

from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.od import HEARTBEAT
from sinsbench.protocol.pdo import PdoLayout
from sinsbench.protocol.samples import STATUS_ACCEL_FAULT, STATUS_GYRO_FAULT, STATUS_TEMPERATURE
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.serving import ThreadedServer

BITS_PER_FRAME = 125  # an 8-byte standard frame with typical bit stuffing
BUS_BITRATE = 1_000_000
BURST_S = 0.05
"""The stream goes out in bursts of this much wall time's samples, s: each burst's frames packed at
once, and the threads that pass a frame on (this one, the bus's receivers, the host's reader) wake
once a burst, not once a frame (per frame, their switching cost more CPU than the frames; the
host reads in batches of about this length anyway)."""
LEAD_S = 2.0
"""Unpaced: block time the stream may run past where the block stood at the host's last 0x2011
read, s (twice the link's poll period, so a host that keeps reading always polls in time)."""
HOLD_S = 2.0
"""Unpaced: wall time the block waits at :data:`LEAD_S` for a host that has polled to poll again
before it goes on at the bus's pace, s: a host whose polls stopped is never starved, and the pause
it sees stays well inside a session's 5 s silence limit (``session.stream.SILENT_S``)."""
UNPACED_BURST = 400
"""Unpaced: samples sent at most per burst while the host keeps up."""
CHUNK = 64
"""Samples whose frames go out under one hold of the network's send lock (an SDO reply or a
heartbeat waits at most one chunk: about 320 frames, a few milliseconds)."""
SDO_UPLOAD = 0x40  # an SDO upload (read) initiate request's command byte (CiA 301)
EMCY_HARDWARE = 0x5000
EMCY_TEMPERATURE = 0x4200


COPYING_BUSES = frozenset({"VirtualBus", "SocketcanBus", "slcanBus"})
"""python-can buses whose ``send`` is done with the message when it returns: the virtual bus
deep-copies it for each receiver, socketcan packs it into a kernel frame, slcan into its ASCII
line. On these the block re-addresses one :class:`can.Message` for every frame it sends."""


def copies_on_send(bus: can.BusABC) -> bool:
    """Whether ``bus`` copies or serialises a message on ``send`` (:data:`COPYING_BUSES`, by the
    class python-can made it of), so one message may be sent again and again."""
    return type(bus).__name__ in COPYING_BUSES and type(bus).__module__.startswith("can.interfaces.")


class CanBlockServer(ThreadedServer):
    """Serve ``block`` as CANopen node ``node_id`` on a python-can bus.

    Args:
        block: the block.
        interface, channel: python-can interface and channel (``virtual``/any name in tests,
            ``socketcan``/``vcan0`` on a bench); ignored when ``bus`` is given.
        node_id: CANopen node-ID (SINS-R1 default 0x20).
        speed: pacing (see the module doc).
        bus: an already opened python-can bus to use instead.
    """

    def __init__(
        self,
        block: VirtualBlock,
        interface: str = "virtual",
        channel: str = "sinsbench",
        node_id: int = 0x20,
        speed: float | None = 1.0,
        seed: int = 0,
        bus: can.BusABC | None = None,
        **bus_kwargs: object,
    ) -> None:
        super().__init__()
        self.block = block
        self.node_id = node_id
        self.speed = speed
        self._rng = np.random.default_rng(seed)
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.1  # s: stopping waits one receive at most (canopen's 1 s)
        if bus is not None:
            self.network.bus = bus
        self._bus_args = dict(interface=interface, channel=channel, bitrate=BUS_BITRATE, **bus_kwargs)
        self.node = canopen.LocalNode(node_id, canopen.import_od(str(block.od.eds_path), node_id))
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        self._requests: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._booted_power = 0
        self._nmt_lock = threading.RLock()  # a boot and an NMT command never interleave
        self.samples_sent = 0
        self.emcy_sent: list[int] = []
        self._emcy_state = (False, False)  # (hardware fault, temperature) last reported by EMCY
        self._request_power = 0  # the power-on count when the SDO request in hand arrived
        self._layout: list[PdoLayout] | None = None
        self._polled_at = 0  # the block's sample index at the host's last 0x2011 read or the stream's start
        self._host_polls = False  # a poll came since the stream was started
        self._polled = threading.Event()  # set by a poll: wakes a held stream
        self.held = False
        """Unpaced: the stream waits at :data:`LEAD_S` past the host's last poll (held, not yet at
        the bus's pace)."""
        self.hold_s: float | None = HOLD_S
        """Unpaced: wall time the stream waits there for a host that has polled, s; None: until it
        polls again, however long it takes (a test whose every sample must be where the host's
        reads put it, on a machine whose load may stall the host for seconds)."""
        index, sub = block.od.objects.temperature_value
        self._poll_request = bytes([SDO_UPLOAD, index & 0xFF, index >> 8, sub])

    # --- lifetime --------------------------------------------------------------------------
    def _open(self) -> None:
        self.network.connect(**self._bus_args) if self.network.bus is None else self.network.connect()
        self.network.add_node(self.node)
        # Route SDO and NMT through our handlers: silence and delays are the block's to decide.
        self.network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        self.network.subscribe(self.node.sdo.rx_cobid, self._sdo_request)
        self.node.sdo.send_response = self._send_sdo_response  # type: ignore[method-assign]  # the reply-loss fault hook
        self.network.unsubscribe(0, self.node.nmt.on_command)
        self.network.subscribe(0, self._nmt_command)
        self._boot()

    def _workers(self) -> list[tuple[Callable[[], None], str]]:
        return [(self._sdo_worker, "sins-r1-sdo"), (self._stream, "sins-r1-tpdo")]

    def _wake(self) -> None:
        self._requests.put(None)

    def _close(self) -> None:
        with contextlib.suppress(Exception):
            self.node.nmt.stop_heartbeat()
        with contextlib.suppress(Exception):
            self.network.disconnect()

    # --- NMT -------------------------------------------------------------------------------
    def _boot(self) -> None:
        """Boot-up message, pre-operational, heartbeat (from the heartbeat object). Pre-operational
        before the boot-up goes out, and NMT commands wait for the boot to end: a host that
        answers the boot-up with a start at once (a loaded machine preempting this thread between
        the two) was otherwise put back to pre-operational by the rest of the boot, its start lost."""
        with self._nmt_lock:
            self._booted_power = self.block.power_on_counter
            self.block.operational = False
            self.node.nmt.stop_heartbeat()
            self.node.nmt.state = "INITIALISING"  # sends the boot-up message
            self.node.nmt.state = "PRE-OPERATIONAL"  # starts the heartbeat

    def _nmt_command(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.block.dark:
            return
        cmd = data[0] if data else 0
        with self._nmt_lock:
            if cmd in (0x81, 0x82):  # reset node / communication: reboot
                if cmd == 0x81:
                    self.block.power_up()
                self._boot()
                return
            self.node.nmt.on_command(can_id, data, timestamp)
            self.block.operational = self.node.nmt.state == "OPERATIONAL"
            if cmd == 0x01:  # a start (also to a streaming block): a new host's lead from here
                self._lead_from_here()

    # --- SDO -------------------------------------------------------------------------------
    def _lead_from_here(self) -> None:
        """The unpaced lead counted from the block's present, no poll from its host yet."""
        self._polled_at, self._host_polls = self.block.sample_index, False

    def _sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if data[:4] == self._poll_request:  # the host's temperature poll: it has read this far
            self._polled_at, self._host_polls = self.block.sample_index, True
            self._polled.set()
        self._requests.put(bytes(data))  # nothing blocking in the Notifier thread

    def _send_sdo_response(self, response: bytes) -> None:
        # A power cut takes the reply too: one during this request moved the power-on count (the
        # block may already be lit again on a loaded machine, so "dark" alone is not enough).
        cut = self.block.power_on_counter != self._request_power
        if not cut and not self.block.dark and not self.block.take_reply_drop():
            self.network.send_message(self.node.sdo.tx_cobid, response)

    def _sdo_worker(self) -> None:
        while not self._stop.is_set():
            req = self._requests.get()
            if req is None:
                return
            if self.block.dark:
                continue
            delay = self.block.faults.reply_delay_s
            if delay > 0:
                time.sleep(delay)
            self._request_power = self.block.power_on_counter
            self.node.sdo.on_request(self.node.sdo.rx_cobid, bytearray(req), time.time())

    def _on_read(self, index: int, subindex: int, od: object) -> object:
        try:
            return self.block.read(index, subindex)
        except ParameterError as exc:
            raise SdoAbortedError(exc.code) from None

    def _on_write(self, index: int, subindex: int, od: object, data: bytes) -> None:
        try:
            self.block.write_raw(index, subindex, bytes(data))
        except ParameterError as exc:
            raise SdoAbortedError(exc.code) from None
        if index == HEARTBEAT:
            self.node.nmt.on_write(index=index, data=data)

    # --- PDO and EMCY ----------------------------------------------------------------------
    def _tpdos(self) -> list[PdoLayout]:
        """The TPDOs as the block's EDS maps them (its defaults), for this node-ID."""
        if self._layout is None:
            od = self.block.od
            self._layout = [
                PdoLayout.from_mapping(cob - od.node_id + self.node_id, entries, od.objects.sample)
                for cob, entries in od.tpdo_mapping()
            ]
        return self._layout

    def _send_samples(self, n: int) -> None:
        batch, idx = self.block.next_samples(n)
        n = len(batch)  # none when a scheduled fault has just cut the power
        if n == 0:
            return
        keep = self.block.keep_mask(idx, self._rng)
        corrupt = self._rng.random(n) < self.block.faults.corrupt_probability
        tpdos = self._tpdos()
        data_pdos = [j for j, p in enumerate(tpdos) if not p.closes]
        columns = [*batch.dv.T, *batch.dth.T, batch.seq, batch.status, batch.time_us]
        frames = [(p.cob_id, p.size, p.pack_many(columns)) for p in tpdos]  # every frame packed at once
        bus, lock, message = self.network.bus, self.network.send_lock, can.Message
        assert bus is not None
        beat = 0 if self.block.faults.heartbeat_stopped else round(self.block.rate_hz * self.block.heartbeat_ms / 1000)
        lost = np.full(n, -1)
        broken = ~keep | corrupt
        lost[broken] = np.array(data_pdos)[self._rng.integers(0, len(data_pdos), int(broken.sum()))]  # never arrives
        beats = ((idx % beat == 0) if beat else np.zeros(n, bool)).tolist()
        missing_of = lost.tolist()
        heartbeat = message(arbitration_id=0x700 + self.node_id, data=b"\x05", is_extended_id=False)
        reuse = copies_on_send(bus)
        msg = message(is_extended_id=False, check=False)
        for first in range(0, n, CHUNK):
            # one python-can send per frame: a loop is what the bus API offers
            with lock:
                for k in range(first, min(first + CHUNK, n)):
                    if beats[k]:  # the heartbeat producer also runs on the block's own clock
                        bus.send(heartbeat if reuse else copy.copy(heartbeat))
                    missing = missing_of[k]
                    for j, (cob, size, data) in enumerate(frames):
                        if j != missing:
                            if not reuse:
                                msg = message(is_extended_id=False, check=False)
                            # the payload as immutable bytes: the virtual bus's deepcopy takes them as they are
                            msg.arbitration_id, msg.dlc = cob, size
                            msg.data = data[k * size : (k + 1) * size]  # type: ignore[assignment]
                            bus.send(msg)
        self.samples_sent += n
        self._emcy(int(batch.status[-1]) if n else 0)

    def _emcy(self, status: int) -> None:
        hw = bool(status & (STATUS_ACCEL_FAULT | STATUS_GYRO_FAULT))
        temp = bool(status & STATUS_TEMPERATURE)
        state = (hw, temp)
        if state == self._emcy_state:
            return
        self._emcy_state = state
        register = (0x01 if (hw or temp) else 0) | (0x08 if temp else 0)
        if hw:
            self.node.emcy.send(EMCY_HARDWARE, register, struct.pack("<H", status) + b"\0\0\0")
            self.emcy_sent.append(EMCY_HARDWARE)
        elif temp:
            self.node.emcy.send(EMCY_TEMPERATURE, register, struct.pack("<H", status) + b"\0\0\0")
            self.emcy_sent.append(EMCY_TEMPERATURE)
        else:
            self.node.emcy.reset()
            self.emcy_sent.append(0)

    def _stream(self) -> None:
        rate_bus = BUS_BITRATE / (4 * BITS_PER_FRAME)  # samples/s a 1 Mbit/s bus carries
        t_ref, dev_ref = time.monotonic(), self.block.sample_index
        was_dark = False
        pace = self.speed
        while not self._stop.is_set():
            blk = self.block
            now = time.monotonic()
            if blk.dark:
                if not was_dark:
                    with contextlib.suppress(Exception):
                        self.node.nmt.stop_heartbeat()
                was_dark = True
                time.sleep(0.005)
                continue
            if was_dark or blk.power_on_counter != self._booted_power:
                was_dark = False
                self._boot()
            if blk.faults.heartbeat_stopped:
                self.node.nmt.stop_heartbeat()  # the fault hook (idempotent): the producer stops, the rest goes on
            if not blk.operational:
                t_ref, dev_ref = now, blk.sample_index
                self._lead_from_here()  # the lead counts from where the stream starts
                time.sleep(0.002)
                continue
            if blk.sample_index < dev_ref or self.speed != pace:  # rebooted, or a new pace: from now on
                t_ref, dev_ref, pace = now, blk.sample_index, self.speed
                self._lead_from_here()
            if self.speed is None:
                ahead = self._polled_at + round(LEAD_S * blk.rate_hz) - blk.sample_index
                self.held = ahead <= 0 and now < t_ref
                if ahead > 0:  # the host keeps up: as fast as it takes them
                    self._send_samples(min(ahead, UNPACED_BURST))
                    hold = (math.inf if self.hold_s is None else self.hold_s) if self._host_polls else 0.0
                    t_ref, dev_ref = time.monotonic() + hold, blk.sample_index
                    continue
                per_s = rate_bus  # held (a host that polls) for hold_s, then the bus's pace
            else:
                per_s = blk.rate_hz * self.speed
            target = dev_ref + int(max(now - t_ref, 0.0) * per_s)
            n = min(target - blk.sample_index, 200)
            if n >= max(1, round(per_s * BURST_S)):
                self._send_samples(n)
            elif self.speed is None:
                self._polled.wait(BURST_S / 2)
                self._polled.clear()
            else:
                time.sleep(BURST_S / 2)
