"""CANopen across processes without kernel CAN: the virtual block in a second process behind the
emulated slcan adapter on a pseudo-terminal (``sinsbench sim --link canopen --slcan``), the host on
python-can's real ``slcan`` driver; and the adapter's own slcan protocol, command by command."""

from __future__ import annotations

import os

import can
import pytest

from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.scenarios import load_scenario
from sinsbench.sim.slcan_adapter import SlcanAdapter

from . import test_links
from .conftest import SLCAN_HERE, collect, open_slcan_link


def _ask(fd: int, command: bytes) -> bytes:
    """Send one command on the pty's host side; the adapter's reply (up to its \\r or BEL)."""
    os.write(fd, command + b"\r")
    out = b""
    while not out.endswith((b"\r", b"\a")):
        out += os.read(fd, 1)
    return out


def test_the_adapter_speaks_slcan() -> None:
    import tty

    with SlcanAdapter("slcan-protocol-test") as adapter:
        fd = os.open(adapter.device, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(fd)
        bus = can.Bus(interface="virtual", channel="slcan-protocol-test")
        try:
            assert _ask(fd, b"V") == b"V1013\r"
            assert _ask(fd, b"S6") == b"\a"  # 500 kbit/s: not this bus's rate
            assert _ask(fd, b"S8") == b"\r"
            assert _ask(fd, b"t1A0211") == b"\a"  # not open yet
            assert _ask(fd, b"O") == b"\r"
            assert _ask(fd, b"O") == b"\a"  # already open
            assert _ask(fd, b"S8") == b"\a"  # the rate is set while closed only
            assert _ask(fd, b"t1A03AABBCC") == b"z\r"
            m = bus.recv(5)
            assert m is not None and (m.arbitration_id, bytes(m.data), m.is_extended_id) == (
                0x1A0,
                b"\xaa\xbb\xcc",
                False,
            )
            assert _ask(fd, b"T18FF00A01EE") == b"Z\r"
            m = bus.recv(5)
            assert m is not None and (m.arbitration_id, bytes(m.data), m.is_extended_id) == (0x18FF00A0, b"\xee", True)
            assert _ask(fd, b"t1A0311") == b"\a"  # three bytes announced, one given
            bus.send(can.Message(arbitration_id=0x4A0, data=bytes(range(8)), is_extended_id=False))
            line = b""
            while not line.endswith(b"\r"):
                line += os.read(fd, 1)
            assert line == b"t4A080001020304050607\r"
            assert _ask(fd, b"C") == b"\r"
            assert adapter.frames_from_host == 2 and adapter.frames_to_host == 1
        finally:
            bus.shutdown()
            os.close(fd)


def test_the_same_samples_across_processes_through_slcan() -> None:
    """The block's own samples, count for count, through a second process and python-can's slcan
    driver; parameters read and written through SDO on the same path."""
    reference = VirtualBlock(load_scenario("quiet").spec, 7, link="can")
    truth, _ = reference.next_samples(5000)
    with open_slcan_link(seed=7) as link:
        assert link.read(0x1008, 0) == "SINS-R1"
        link.write(0x2300, 1, 0.0042)
        assert link.read(0x2300, 1) == pytest.approx(0.0042)
        link.start_stream()
        got = collect(link, 300)[:300]
        link.stop_stream()
        assert link.stats.lost == 0 and link.incomplete == 0
    first = int(got.seq[0])
    assert first < 4000
    assert got.equal_samples(truth[first : first + 300])


@pytest.mark.parametrize(
    "name",
    [
        "test_identity_and_every_readable_entry",
        "test_abort_codes",
        "test_lost_samples_are_counted_not_guessed",
        "test_the_same_samples_on_every_link",
    ],
)
def test_the_link_tests_through_python_can_s_slcan_driver(name: str) -> None:
    """Some of the CAN link's own tests (tests/test_links.py), through the slcan driver on a pty."""
    getattr(test_links, name)(SLCAN_HERE)


@pytest.mark.parametrize("args", [["--slcan"], ["--link", "canopen", "--slcan", "-i", "virtual"]])
def test_slcan_wants_canopen_and_no_bus_options(args: list[str]) -> None:
    from sinsbench.cli import main
    from sinsbench.errors import EXIT_USAGE

    assert main(["sim", *args]) == EXIT_USAGE
