"""Link-specific behaviour: corrupted UART bytes, late replies, EMCY and boot-up on CANopen."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sinsbench.protocol import abort
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.samples import STATUS_GYRO_FAULT, SampleBatch
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.scenarios import load_scenario

from .conftest import TEST_REPLY_TIMEOUT_S, VCAN0, collect, open_link, set_reply_timeout, wait_until

CAN_KINDS = ["can-virtual", VCAN0]


@pytest.mark.parametrize("kind", ["uart-pty", "uart-tcp"])
def test_corrupted_frames_are_counted_and_never_become_samples(kind: str) -> None:
    truth, _ = VirtualBlock(load_scenario("quiet").spec, 3, link="uart").next_samples(30000)
    with open_link(kind, seed=3, start=False) as (block, _server, link):
        block.faults.corrupt_probability = 0.05
        got = collect(link, 3000)
    assert link.stats.bad_frames > 50  # ~5 % of what was sent
    seq = got.seq.astype(np.int64)
    first = int(seq[0])
    # every sample delivered is one the block sent, bit for bit
    index = first + np.cumsum(np.r_[0, np.diff(seq) % 65536])
    assert got.equal_samples(truth[index])
    # each corrupted frame cost exactly one sample and was counted once, as a bad frame and as lost;
    # a frame corrupted before the first good sample or after the last one read (where close()
    # happens to cut the stream) is a bad frame that no sequence gap can show
    assert link.stats.lost <= link.stats.bad_frames <= link.stats.lost + 2
    assert int(index[-1] - index[0] + 1 - len(got)) <= link.stats.lost


@pytest.mark.parametrize("kind", ["uart-pty"])
def test_a_reply_after_its_window_is_ignored_and_counted(kind: str) -> None:
    with open_link(kind, start=False, retries=0, reply_timeout=0.05) as (block, _, link):
        block.faults.reply_delay_s = 0.12  # never within the 50 ms window, however loaded the machine
        with pytest.raises(ParameterError) as info:
            link.read(0x1008, 0)
        assert info.value.code == abort.TIMEOUT
        time.sleep(0.2)
        block.faults.reply_delay_s = 0.0
        set_reply_timeout(link, TEST_REPLY_TIMEOUT_S)  # this reply is due: wait for it generously
        assert link.read(0x1018, 4) == 1  # the late reply to 0x1008 is not taken for this one
        assert link.stats.late_replies == 1


@pytest.mark.parametrize("kind", CAN_KINDS)
def test_emcy_is_surfaced(kind: str) -> None:
    with open_link(kind) as (block, _, link):
        collect(link, 20)
        block.faults.status_bits = STATUS_GYRO_FAULT
        wait_until(lambda: len(link.stats.emcy) >= 1, what="the gyro-fault EMCY", step=lambda: link.read_samples(0.1))
        with block.lock:  # both at once: no sample in between is fault-free (that would be an EMCY reset)
            block.faults.status_bits = 0
            block.faults.temperature_c = 85.0
        wait_until(lambda: len(link.stats.emcy) >= 2, what="the temperature EMCY", step=lambda: link.read_samples(0.1))
    codes = [c for c, _, _ in link.stats.emcy]
    assert codes[:2] == [0x5000, 0x4200]
    assert any("EMCY 0x5000" in e for e in link.events)


@pytest.mark.parametrize("kind", CAN_KINDS)
def test_a_reboot_is_seen_as_a_boot_up(kind: str) -> None:
    with open_link(kind) as (block, _, link):
        collect(link, 20)
        block.faults.reboot_s = 0.1
        block.power_cut()
        wait_until(lambda: link.bootups >= 1, what="the boot-up message")
        assert link.bootups == 1
        assert any("boot-up" in e for e in link.events)
        assert link.read(0x2400, 4) == 2  # power-on counter
        assert not block.operational  # a CANopen block boots pre-operational


def test_python_can_configuration_is_honoured(monkeypatch: pytest.MonkeyPatch) -> None:
    """With no interface or channel given, the link takes python-can's own configuration
    (here its environment variables), as every python-can program does."""
    from sinsbench.drivers.canopen_link import CanopenLink
    from sinsbench.sim.can_server import CanBlockServer

    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-config")
    block = VirtualBlock(load_scenario("quiet").spec, 1, link="can")
    with CanBlockServer(block, interface="virtual", channel="from-config"):
        link = CanopenLink(interface=None, channel=None, sdo_timeout=TEST_REPLY_TIMEOUT_S)  # a reply is due
        link.open()
        try:
            assert link.read(0x1008, 0) == "SINS-R1"
        finally:
            link.close()


@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_what_is_read_after_start_capture_is_in_the_capture(kind: str, tmp_path) -> None:
    """Samples queued before the record started are dropped, so a replay finds every window."""
    from sinsbench.session.records import RecordWriter
    from sinsbench.session.replay import decode_capture

    with open_link(kind) as (_block, _server, link):
        time.sleep(0.3)  # an unpaced block has queued hundreds of samples by now
        rec = RecordWriter(tmp_path)
        sink = rec.open_uart_capture() if kind.startswith("uart") else rec.open_can_capture()
        link.start_capture(sink)
        got = collect(link, 300)
        link.stop_capture(sink)
        rec.close_capture()
        layout = [p.to_dict() for p in link.layout]
    decoded = decode_capture(rec.capture_path, layout)
    key = decoded.seq.astype(np.int64) << 32 | decoded.time_us
    live = got.seq.astype(np.int64) << 32 | got.time_us
    assert np.isin(live, key).all()


def test_a_uart_cable_pulled_and_put_back(tmp_path) -> None:
    """The serial-to-Ethernet server drops the connection mid-stream: the link reopens the port,
    counts it, and the stream goes on; what was lost in the gap is counted, not invented."""
    with open_link("uart-tcp") as (_block, server, link):
        before = collect(link, 200)
        server._conn.close()  # the cable: pulled
        wait_until(lambda: link.stats.reconnects > 0, what="the reconnect", step=lambda: link.read_samples(0.1))
        after = collect(link, 400)
        assert link.stats.reconnects == 1
        assert any("back" in e for e in link.events)
        assert link.identity().name == "SINS-R1"  # parameters work again too
    got = SampleBatch.concat([before, after])
    index = got.time_us.astype(np.int64) // 5000 - 1  # sample number since power-up (200 Hz; no wrap here)
    truth, _ = VirtualBlock(load_scenario("quiet").spec, 1, link="uart").next_samples(int(index.max()) + 1)
    assert got.equal_samples(truth[index])  # every sample one the block sent


@pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_bus_gone_under_the_link_fails_it_at_once_without_a_notifier_traceback() -> None:
    """Bus-off (here: the host's bus shut down under the running Notifier): the next read raises
    LinkError naming the bus error, parameters too; the Notifier thread does not die with a traceback."""
    from sinsbench.drivers.base import LinkError

    with open_link("can-virtual") as (_block, _server, link):
        collect(link, 20)
        link.network.bus.shutdown()
        with pytest.raises(LinkError, match="CAN bus error"):
            wait_until(lambda: False, timeout=30, what="the bus error", step=lambda: link.read_samples(0.1))
        with pytest.raises(LinkError, match="closed bus"):
            link.read(0x1008, 0)
        assert any("CAN bus error" in e for e in link.events)


@pytest.mark.parametrize("kind", ["uart-pty", "uart-tcp", "can-virtual"])
def test_a_store_cut_by_the_power_is_never_confirmed_however_soon_the_block_is_back(kind: str) -> None:
    """The reply to a store that cut the power dies with the power, even when the block is lit
    again before the reply would go out (a loaded machine delays the reply past a short reboot;
    here the reboot takes no time at all)."""
    with open_link(kind, start=False) as (block, _, link):
        if kind.startswith("uart"):
            link.stop_stream()
        block.faults.reboot_s = 0.0
        link.write(0x2100, 7, 0.05)
        block.faults.cut_during_store = True
        with pytest.raises(ParameterError, match="restarted during the store"):
            link.store()
        assert block.power_on_counter == 2 and block.read(0x2400, 2) == 1  # the store did not happen
