"""The independent SINS-R1 as a minimal CiA 301 slave on raw python-can (ICD §4).

No canopen stack on this side: boot-up, NMT (start, stop, pre-operational, resets), heartbeat per
0x1017, an SDO server (expedited and segmented upload and download; block transfer is refused
with 0x05040001), TPDO1–4 per sample with 0x1800–0x1803 / 0x1A00–0x1A03 readable, EMCY.

Unpaced (``speed=None``) on a python-can ``virtual`` bus, samples go as fast as the other ends of
the bus take the frames (the block waits while a receiver has more than ``max_backlog`` frames
queued — a real bus has a finite rate too); paced, at ``speed`` × real time.
"""

from __future__ import annotations

import contextlib
import struct
import threading
import time
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

from .block import Abort, Entry, IndependentBlock
from .threads import Threaded

NMT_PRE, NMT_OP, NMT_STOPPED, NMT_BOOT = 0x7F, 0x05, 0x04, 0x00
NMT_OFF = -1  # no power: nothing sent, nothing heard
SDO_TOGGLE = 0x05030000
SDO_BAD_COMMAND = 0x05040001
SDO_GENERAL = 0x08000000

_MAPPING = (
    (0x20100120, 0x20100220),
    (0x20100320, 0x20100420),
    (0x20100520, 0x20100620),
    (0x20100710, 0x20100810, 0x20100920),
)


class CanopenBlock(Threaded):
    """Serve an :class:`IndependentBlock` (built with ``link="can"``) on a python-can bus.

    Args:
        block: the block.
        channel: python-can channel (unique per test on ``virtual``).
        interface: python-can interface.
        node_id: CANopen node-ID (default 0x20).
        speed: ``None`` unpaced; else samples at ``speed`` × real time.
        late_replies_s: each SDO answer is sent this long after its request.
        heartbeat_stops_at_s: the heartbeat producer stops for good once this much block time
            (samples since power-up / rate) has passed; PDOs go on.
        fault_at_s: from this block time on every sample carries status bit 0 (accelerometer
            channel fault), announced once by EMCY 0x5000.
        power_off_s: how long the block is silent when it loses power.
        max_backlog: unpaced: frames a receiver may have queued before the block waits.
    """

    def __init__(
        self,
        block: IndependentBlock,
        channel: str,
        interface: str = "virtual",
        node_id: int = 0x20,
        speed: float | None = None,
        late_replies_s: float = 0.0,
        heartbeat_stops_at_s: float | None = None,
        fault_at_s: float | None = None,
        power_off_s: float = 0.2,
        max_backlog: int = 200,
    ) -> None:
        super().__init__([(self._rx, "indep-can-rx"), (self._tx, "indep-can-tx"), (self._heartbeat, "indep-can-hb")])
        self.block = block
        self.node_id = node_id
        self.speed = speed
        self.late_replies_s = late_replies_s
        self.heartbeat_stops_at_s = heartbeat_stops_at_s
        self.fault_at_s = fault_at_s
        self.power_off_s = power_off_s
        self.max_backlog = max_backlog
        self.bus = can.Bus(interface=interface, channel=channel, receive_own_messages=False)
        self._send_lock = threading.Lock()
        self.state = NMT_PRE
        self._sdo: dict[str, Any] | None = None  # a segmented transfer in progress
        self.heartbeats_sent = 0
        self.emcy_sent: list[int] = []
        self._fault_announced = False
        self._add_pdo_objects()
        block.on_power_cycle = self._on_power_cycle

    def _add_pdo_objects(self) -> None:
        e = self.block.entries
        for k in range(4):
            cob = 0x180 + 0x100 * k + self.node_id
            e[(0x1800 + k, 0)] = Entry("u8", "ro", lambda: 5)
            e[(0x1800 + k, 1)] = Entry("u32", "ro", lambda c=cob: c)
            e[(0x1800 + k, 2)] = Entry("u8", "ro", lambda: 0xFE)
            e[(0x1800 + k, 3)] = Entry("u16", "ro", lambda: 0)
            e[(0x1800 + k, 5)] = Entry("u16", "ro", lambda: 0)
            count = len(_MAPPING[k])
            e[(0x1A00 + k, 0)] = Entry("u8", "ro", lambda n=count: n)
            for i, m in enumerate(_MAPPING[k], start=1):
                e[(0x1A00 + k, i)] = Entry("u32", "ro", lambda m=m: m)
        self.block.error_register = lambda: 0x01 if self._fault_announced else 0x00  # type: ignore[method-assign]

    # --- lifetime --------------------------------------------------------------------------
    def _begin(self) -> None:
        self._boot()

    def _end(self) -> None:
        with contextlib.suppress(Exception):
            self.bus.shutdown()

    def _send(self, can_id: int, data: bytes) -> None:
        bus = self.bus
        if self.block.cable_pulled:
            return
        with self._send_lock:
            if isinstance(bus, VirtualBus):
                # What VirtualBus.send does, without its deepcopy of every frame (5 × faster: the
                # block's side must not be what limits an unpaced session).
                ts = time.time()
                for q in list(bus.channel):
                    if q is not bus.queue:
                        q.put(
                            can.Message(
                                timestamp=ts,
                                arbitration_id=can_id,
                                data=data,
                                is_extended_id=False,
                                is_rx=True,
                                channel=bus.channel_id,
                            )
                        )
                return
            with contextlib.suppress(can.CanError):
                bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def _boot(self) -> None:
        self.state = NMT_PRE
        self.block.operational = False
        self._sdo = None
        self._send(0x700 + self.node_id, b"\x00")

    def _on_power_cycle(self) -> None:
        self.state = NMT_OFF
        self.block.operational = False
        time.sleep(self.power_off_s)
        self._fault_announced = False
        self._boot()

    # --- receive ---------------------------------------------------------------------------
    def _rx(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.05)
            except can.CanError:
                continue
            if msg is None or msg.is_extended_id or msg.is_remote_frame or self.block.cable_pulled:
                continue
            if msg.arbitration_id == 0x000 and len(msg.data) >= 2:
                self._nmt(msg.data[0], msg.data[1])
            elif msg.arbitration_id == 0x600 + self.node_id and len(msg.data) == 8 and self.state in (NMT_PRE, NMT_OP):
                reply = self._sdo_request(bytes(msg.data))
                if reply is not None:
                    if self.late_replies_s:
                        time.sleep(self.late_replies_s)
                    self._send(0x580 + self.node_id, reply)

    def _nmt(self, cs: int, node: int) -> None:
        if node not in (0, self.node_id):
            return
        with self.block.lock:
            if cs == 0x01:
                self.state = NMT_OP
            elif cs == 0x02:
                self.state = NMT_STOPPED
            elif cs == 0x80:
                self.state = NMT_PRE
            elif cs == 0x81:  # reset node: application back to its power-on values
                self.block.reset_application()
                self._boot()
                return
            elif cs == 0x82:  # reset communication
                self._boot()
                return
            self.block.operational = self.state == NMT_OP

    # --- SDO server ------------------------------------------------------------------------
    @staticmethod
    def _abort(index: int, sub: int, code: int) -> bytes:
        return struct.pack("<BHBI", 0x80, index, sub, code)

    def _segment(self, op: str, d: bytes) -> tuple[dict[str, Any], int] | bytes:
        """The transfer in progress (``op``: ``up`` or ``down``) that the segment ``d`` continues,
        and its toggle bit; or the abort to answer with (no such transfer, a wrong toggle)."""
        t = self._sdo
        if t is None or t["op"] != op:
            return self._abort(0, 0, SDO_BAD_COMMAND)
        toggle = (d[0] >> 4) & 1
        if toggle != t["toggle"]:
            self._sdo = None
            return self._abort(t["index"], t["sub"], SDO_TOGGLE)
        return t, toggle

    def _sdo_request(self, d: bytes) -> bytes | None:
        ccs = d[0] >> 5
        index, sub = struct.unpack_from("<HB", d, 1)
        if ccs in (0, 3) and self._sdo is not None:  # a segment: its transfer names the entry
            index, sub = self._sdo["index"], self._sdo["sub"]
        if ccs == 4:  # abort from the client
            self._sdo = None
            return None
        try:
            if ccs == 2:  # initiate upload
                self._sdo = None
                value = self.block.read(index, sub)
                if len(value) <= 4:
                    return struct.pack("<BHB", 0x43 | ((4 - len(value)) << 2), index, sub) + value.ljust(4, b"\0")
                self._sdo = {"op": "up", "index": index, "sub": sub, "data": value, "toggle": 0}
                return struct.pack("<BHBI", 0x41, index, sub, len(value))
            if ccs == 3:  # upload segment
                seg = self._segment("up", d)
                if isinstance(seg, bytes):
                    return seg
                t, toggle = seg
                chunk, t["data"] = t["data"][:7], t["data"][7:]
                last = not t["data"]
                t["toggle"] ^= 1
                if last:
                    self._sdo = None
                return bytes([(toggle << 4) | ((7 - len(chunk)) << 1) | int(last)]) + chunk.ljust(7, b"\0")
            if ccs == 1:  # initiate download
                self._sdo = None
                expedited, sized = bool(d[0] & 0x02), bool(d[0] & 0x01)
                if expedited:
                    n = 4 - ((d[0] >> 2) & 0x3) if sized else 4
                    if not self.block.write(index, sub, d[4 : 4 + n]):
                        return None  # power lost: no answer
                    return struct.pack("<BHB", 0x60, index, sub) + b"\0" * 4
                size = struct.unpack_from("<I", d, 4)[0] if sized else None
                self.block.lookup(index, sub)
                self._sdo = {"op": "down", "index": index, "sub": sub, "data": b"", "size": size, "toggle": 0}
                return struct.pack("<BHB", 0x60, index, sub) + b"\0" * 4
            if ccs == 0:  # download segment
                seg = self._segment("down", d)
                if isinstance(seg, bytes):
                    return seg
                t, toggle = seg
                n = 7 - ((d[0] >> 1) & 0x7)
                t["data"] += d[1 : 1 + n]
                t["toggle"] ^= 1
                reply = bytes([0x20 | (toggle << 4)]) + b"\0" * 7
                if d[0] & 0x01:  # last segment
                    self._sdo = None
                    if t["size"] is not None and len(t["data"]) != t["size"]:
                        raise Abort(0x06070010)
                    if not self.block.write(t["index"], t["sub"], t["data"]):
                        return None
                return reply
            return self._abort(index, sub, SDO_BAD_COMMAND)  # block transfer and the rest
        except Abort as exc:
            self._sdo = None
            return self._abort(index, sub, exc.code)

    # --- transmit --------------------------------------------------------------------------
    def _backlog(self) -> int:
        queues = getattr(self.bus, "channel", None)
        own = getattr(self.bus, "queue", None)
        if not isinstance(queues, list):
            return 0
        return max((q.qsize() for q in list(queues) if q is not own), default=0)

    def _send_samples(self, n: int) -> None:
        block = self.block
        if self.fault_at_s is not None and block.block_time_s >= self.fault_at_s:
            block.fault_bits = 0x0001
        samples = block.produce(n)
        nid = self.node_id
        for seq, t_us, dv, dth, status, _temp in samples:
            if status & 0x3 and not self._fault_announced:
                self._fault_announced = True
                self.emcy_sent.append(0x5000)
                self._send(0x080 + nid, struct.pack("<HBH3x", 0x5000, 0x01, status))
            self._send(0x180 + nid, struct.pack("<ii", dv[0], dv[1]))
            self._send(0x280 + nid, struct.pack("<ii", dv[2], dth[0]))
            self._send(0x380 + nid, struct.pack("<ii", dth[1], dth[2]))
            self._send(0x480 + nid, struct.pack("<HHI", seq, status, t_us))

    def _tx(self) -> None:
        t0 = time.monotonic()
        sent = 0
        while not self._stop.is_set():
            if self.state != NMT_OP:
                t0, sent = time.monotonic(), 0
                time.sleep(0.002)
                continue
            if self.speed is None:
                if self._backlog() > self.max_backlog:
                    time.sleep(0.001)
                    continue
                self._send_samples(5)
            else:
                due = int((time.monotonic() - t0) * self.speed * self.block.rate_hz)
                n = min(max(due - sent, 0), 100)
                sent += n
                if n:
                    self._send_samples(n)
                else:
                    time.sleep(0.002)

    def _heartbeat(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            period = self.block.heartbeat_ms / 1000.0
            if period <= 0:
                time.sleep(0.05)
                next_t = time.monotonic()
                continue
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_t = time.monotonic()
            stopped = self.heartbeat_stops_at_s is not None and self.block.block_time_s >= self.heartbeat_stops_at_s
            if self.state in (NMT_PRE, NMT_OP, NMT_STOPPED) and not stopped:
                self._send(0x700 + self.node_id, bytes([self.state]))
                self.heartbeats_sent += 1
