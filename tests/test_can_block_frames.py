"""The virtual CAN block's frames as the ICD lays them out, whether it re-addresses one python-can
message for every frame (a bus that copies or serialises on send: python-can's virtual bus, its
slcan driver) or builds one a frame (any other bus): heard by a plain python-can bus on the
block's virtual channel (or the slcan adapter's far side), every TPDO is the one the ICD's §4
packing of a twin block's samples gives, in order, bit-exact."""

from __future__ import annotations

import struct

import can
import pytest

from sinsbench.sim import can_server
from sinsbench.sim.harness import new_block, serve
from sinsbench.sim.scenarios import load_scenario
from sinsbench.sim.slcan_adapter import SlcanAdapter

from .conftest import HANG_S

SAMPLES = 300
NODE = 0x20
TPDOS = (0x180 + NODE, 0x280 + NODE, 0x380 + NODE, 0x480 + NODE)


def _icd_frames(n: int) -> list[tuple[int, bytes]]:
    """The TPDOs of a twin block's first ``n`` samples, packed as the ICD's table says: TPDO1 dv X,
    Y (i32), TPDO2 dv Z, dth X, TPDO3 dth Y, Z, TPDO4 sequence (u16), status (u16), time (u32, µs)."""
    twin = new_block(load_scenario("quiet").spec, 1, "can")
    b, _ = twin.next_samples(n)
    out = []
    for k in range(n):
        dv, dth = b.dv[k].tolist(), b.dth[k].tolist()
        out += [
            (TPDOS[0], struct.pack("<ii", dv[0], dv[1])),
            (TPDOS[1], struct.pack("<ii", dv[2], dth[0])),
            (TPDOS[2], struct.pack("<ii", dth[1], dth[2])),
            (TPDOS[3], struct.pack("<HHI", int(b.seq[k]), int(b.status[k]), int(b.time_us[k]))),
        ]
    return out


def _hear(ear: can.BusABC) -> list[can.Message]:
    """Start the block from ``ear``'s bus (NMT), hear its frames until SAMPLES samples' TPDOs came."""
    ear.send(can.Message(arbitration_id=0, data=[0x01, NODE], is_extended_id=False))  # NMT start
    heard: list[can.Message] = []
    while sum(m.arbitration_id in TPDOS for m in heard) < 4 * SAMPLES:
        msg = ear.recv(HANG_S)
        assert msg is not None, "the block stopped sending"
        heard.append(msg)
    ear.send(can.Message(arbitration_id=0, data=[0x80, NODE], is_extended_id=False))  # NMT pre-operational
    return heard


def _check(heard: list[can.Message]) -> None:
    tpdos = [m for m in heard if m.arbitration_id in TPDOS]
    assert all(not (m.is_extended_id or m.is_remote_frame or m.is_error_frame) and m.dlc == 8 for m in tpdos)
    assert [(m.arbitration_id, bytes(m.data)) for m in tpdos] == _icd_frames(SAMPLES)
    first = next(k for k, m in enumerate(heard) if m.arbitration_id in TPDOS)
    beats = [bytes(m.data) for m in heard[first:] if m.arbitration_id == 0x700 + NODE]
    assert beats and set(beats) <= {b"\x05"}  # operational: every heartbeat among the TPDOs says so
    assert len({id(m) for m in heard}) == len(heard)  # each receiver got a message of its own


@pytest.mark.parametrize("reuse", [True, False], ids=["one-message", "a-message-a-frame"])
def test_the_block_sends_the_icds_frames(reuse: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    if not reuse:
        monkeypatch.setattr(can_server, "COPYING_BUSES", frozenset())
    block = new_block(load_scenario("quiet").spec, 1, "can")
    channel = f"block-frames-{reuse}"
    with serve(block, "can", None, channel=channel, node_id=NODE) as served:
        assert can_server.copies_on_send(served.server.network.bus) is reuse
        ear = can.Bus(interface="virtual", channel=channel)
        try:
            heard = _hear(ear)
        finally:
            ear.shutdown()
    _check(heard)


def test_the_block_on_python_cans_slcan_driver_sends_the_icds_frames() -> None:
    """The block's own bus python-can's ``slcan`` interface (an adapter's ASCII lines on a pty, as
    ``demo -i slcan -c …`` serves it), the one message re-addressed: heard on the adapter's far side."""
    with SlcanAdapter("block-frames-slcan") as adapter:
        bus = can.Bus(interface="slcan", channel=adapter.device, bitrate=1_000_000, sleep_after_open=0)
        assert can_server.copies_on_send(bus)
        ear = can.Bus(interface="virtual", channel="block-frames-slcan")
        try:
            block = new_block(load_scenario("quiet").spec, 1, "can")
            with serve(block, "can", None, node_id=NODE, bus=bus):
                heard = _hear(ear)
        finally:
            ear.shutdown()
    _check(heard)
