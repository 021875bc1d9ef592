"""Every row of the ICD through both links (UART on a pty and on loopback TCP, CANopen on a
python-can virtual bus, and on SocketCAN vcan0 where it exists) against the virtual block."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from sinsbench.protocol import abort
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.od import RESTORE_SIGNATURE, STORE, STORE_SIGNATURE
from sinsbench.protocol.samples import STATUS_CORRECTIONS_APPLIED

from .conftest import (
    LINKS,
    TEST_REPLY_TIMEOUT_S,
    collect,
    collect_from,
    open_link,
    set_reply_timeout,
    short_window_for_lost_replies,
    wait_until,
)

pytestmark = pytest.mark.parametrize("kind", LINKS)


def expect_abort(code: int, fn, *args) -> None:
    with pytest.raises(ParameterError) as info:
        fn(*args)
    assert info.value.code == code, f"0x{info.value.code:08X} != 0x{code:08X}"


def preop(link, kind: str) -> None:
    """Stop the stream (a UART block streams from power-up) and drop what was under way."""
    link.stop_stream()
    time.sleep(0.05)
    link.read_samples(0.05)


def test_identity_and_every_readable_entry(kind: str) -> None:
    with open_link(kind, start=False) as (block, _, link):
        ident = link.identity()
        assert ident.name == "SINS-R1"  # a 7-byte string: segmented upload on CAN
        assert (ident.vendor_id, ident.product_code, ident.revision) == (0x53494E53, 0x5231, 0x00010000)
        assert ident.rate_hz == 200 and ident.dv_lsb == pytest.approx(1e-6) and ident.dth_lsb == pytest.approx(1e-9)
        assert ident.coefficient_revision == 1 and ident.power_on_count == 1
        cs = link.read_coefficients()
        assert cs.accel_od() == block.spec.lab.accel_od() and cs.gyro_od() == block.spec.lab.gyro_od()
        assert ident.coefficient_crc == cs.crc32()
        corr, stamp, apply = link.read_corrections()
        assert not corr.f_b.any() and not corr.g_b.any() and stamp == 0 and apply == 0
        assert link.read(0x2011, 0) == 2500  # 25.00 °C
        for sub in range(1, 10):
            link.read(0x2010, sub)
        if kind.startswith("can"):
            assert link.read(0x1017, 0) == 100
            assert [link.read(0x1A03, s) for s in range(4)] == [3, 0x20100710, 0x20100810, 0x20100920]
        else:
            assert link.read(0x2001, 0) == 1  # a UART block streams from power-up


def test_abort_codes(kind: str) -> None:
    with open_link(kind, start=False) as (_, _, link):
        if kind.startswith("uart"):
            preop(link, kind)
        expect_abort(abort.NO_OBJECT, link.read, 0x3000, 0)
        expect_abort(abort.NO_SUBINDEX, link.read, 0x2100, 22)
        expect_abort(abort.READ_ONLY, link.write, 0x1018, 1, 5)
        expect_abort(abort.READ_ONLY, link.write, 0x2400, 2, 5)
        expect_abort(abort.WRONG_LENGTH, link.write_raw, 0x2100, 7, b"\x01\x02")
        for index, sub, bad in [
            (0x2100, 1, 1.2),
            (0x2100, 4, 0.85),
            (0x2100, 7, 0.6),
            (0x2100, 8, math.nan),
            (0x2100, 9, math.inf),
            (0x2100, 10, 0.06),
            (0x2100, 21, -0.06),
            (0x2200, 2, 1.11),
            (0x2200, 7, 2e-3),
            (0x2200, 15, 0.051),
            (0x2200, 22, 2e-4),
            (0x2200, 30, -2e-4),
            (0x2300, 1, 0.06),
            (0x2300, 6, -2e-4),
            (0x2300, 8, 2),
            (0x2000, 1, 300),
        ]:
            expect_abort(abort.OUT_OF_RANGE, link.write, index, sub, bad)
        expect_abort(abort.BAD_SIGNATURE, link.write, 0x1010, 1, 0x12345678)
        expect_abort(abort.BAD_SIGNATURE, link.write, 0x1011, 1, STORE_SIGNATURE)
        # in range, pre-operational: accepted
        link.write(0x2100, 7, 0.25)
        assert link.read(0x2100, 7) == pytest.approx(0.25)


def test_state_rules(kind: str) -> None:
    with open_link(kind) as (block, _, link):
        collect(link, 10)
        assert block.operational
        for index, sub, value in [
            (0x2100, 7, 0.001),
            (0x2200, 1, 1.0),
            (0x1010, 1, STORE_SIGNATURE),
            (0x1011, 1, RESTORE_SIGNATURE),
            (0x2000, 1, 400),
        ]:
            expect_abort(abort.WRONG_STATE, link.write, index, sub, value)
        link.write(0x2300, 1, 0.001)  # 0x2300 is writable in any state
        link.write(0x2300, 8, 1)
        assert link.read(0x2300, 1) == pytest.approx(0.001)
        # every sample the block made after the write was confirmed carries bit 6 (0x2300 sub 8)
        fresh = collect_from(link, block.sample_index, 20)
        assert np.all(fresh.status & STATUS_CORRECTIONS_APPLIED)
        link.write(0x2300, 8, 0)
        assert not np.any(collect_from(link, block.sample_index, 20).status & STATUS_CORRECTIONS_APPLIED)


def test_store_restore_crc_and_power_cycle(kind: str) -> None:
    with open_link(kind, start=False) as (block, _, link):
        preop(link, kind)
        before = link.identity()
        link.write(0x2100, 7, 0.0123)
        link.write(0x2300, 4, 5e-6)
        assert link.read(0x2400, 3) == before.coefficient_crc  # written, not stored
        link.store()
        after = link.identity()
        ram = link.read_coefficients()
        assert after.coefficient_revision == before.coefficient_revision + 1
        assert after.coefficient_crc == ram.crc32() != before.coefficient_crc
        link.write(0x2100, 7, 0.3)
        link.restore()  # RAM back to the stored set, at once
        assert link.read(0x2100, 7) == pytest.approx(0.0123)
        # power cycle: the stored set survives, 0x2300 is volatile
        block.faults.reboot_s = 0.2
        block.power_cut()
        wait_until(lambda: not block.dark, what="the block's reboot")
        if kind.startswith("uart"):
            preop(link, kind)
        ident = link.identity()
        assert ident.power_on_count == 2 and ident.coefficient_revision == after.coefficient_revision
        assert link.read(0x2100, 7) == pytest.approx(0.0123)
        assert link.read(0x2300, 4) == 0.0
        # a store interrupted by a power cut leaves the previous set in force
        if kind.startswith("uart"):
            preop(link, kind)
        link.write(0x2100, 7, 0.05)
        block.faults.cut_during_store = True
        short_window_for_lost_replies(link, block)  # the cut store's reply never comes: 50 ms, not 2 s
        with pytest.raises(ParameterError):
            link.store()
        assert block.power_on_counter == 3 and not block.dark  # cut, and (the wrapper waited) lit again
        if kind.startswith("uart"):
            preop(link, kind)
        assert link.read(0x2100, 7) == pytest.approx(0.0123)
        assert link.read(0x2400, 2) == after.coefficient_revision


def test_sample_rate_change(kind: str) -> None:
    with open_link(kind, start=False) as (_, _, link):
        preop(link, kind)
        link.write(0x2000, 1, 400)
        link.start_stream()
        b = collect(link, 50)
        assert np.all(np.diff(b.time_us.astype(np.int64))[-40:] == 2500)


def test_sequence_and_time_wrap(kind: str) -> None:
    with open_link(kind, start=False) as (block, _, link):
        preop(link, kind)
        block.skip_to(65536 * 65 - 100)  # seq wraps after 100 samples; also past 2**32 µs? no: 21 300 s
        link.start_stream()
        b = collect(link, 300)
        assert np.any(np.diff(b.seq.astype(np.int64)) < 0)  # it wrapped...
        assert link.stats.lost == 0 and link.stats.discontinuities == 0  # ...and nothing was lost
        link.stop_stream()
        start = round((2**32 / 1e6 - 0.2) * 200)  # block time wraps 0.2 s later
        block.skip_to(start)
        link.start_stream()
        # only samples made from `start` on (by sequence number): a CANopen stop is an unconfirmed
        # NMT command, so samples of the first stream may still arrive on a loaded machine
        parts, got = [], 0
        while got < 200:
            b = link.read_samples(0.2)
            b = b[(b.seq.astype(np.int64) - start) % 65536 < 20000]
            parts.append(b)
            got += len(b)
        t = np.concatenate([p.time_us for p in parts]).astype(np.int64)
        d = np.diff(t) % 2**32
        assert np.all(d == 5000) and np.any(np.diff(t) < 0)


def test_lost_samples_are_counted_not_guessed(kind: str) -> None:
    with open_link(kind, start=False) as (block, _, link):
        preop(link, kind)
        block.skip_to(0)
        block.faults.drop_samples = {30, 31, 32, 77}
        link.start_stream()
        b = collect(link, 200)
        assert link.stats.lost == 4
        assert not np.isin(np.array([30, 31, 32, 77]), b.seq.astype(np.int64)).any()
        if kind.startswith("can"):
            assert link.incomplete == 4  # each lost sample lost one of TPDO1–3


def test_a_lost_reply_never_applies_a_write_twice(kind: str) -> None:
    with open_link(kind, start=False) as (block, _, link):
        preop(link, kind)
        short_window_for_lost_replies(link, block)  # the lost replies' tries wait 50 ms, not 2 s
        send_write, armed = link._send_write, []

        def lose_the_confirmation(index, sub, data):  # the store's own reply, not its revision read
            if (index, sub) == STORE and not armed:
                armed.append(True)
                block.faults.drop_replies = 1
            return send_write(index, sub, data)

        link._send_write = lose_the_confirmation
        rev = link.read(0x2400, 2)
        link.store()  # the confirmation is lost; the driver must see the revision moved and stop
        assert link.read(0x2400, 2) == rev + 1
        assert armed and link.stats.timeouts >= 1 and block.faults.drop_replies == 0  # the store's reply was lost
        link._send_write = send_write
        block.faults.drop_replies = 1
        link.write(0x2300, 2, 0.004)
        assert link.read(0x2300, 2) == pytest.approx(0.004)
        assert link.stats.timeouts >= 2 and block.faults.drop_replies == 0


def test_silence_and_forced_aborts(kind: str) -> None:
    with open_link(kind, start=False) as (block, _, link):
        block.faults.abort_codes[(0x2400, 4)] = abort.GENERAL
        expect_abort(abort.GENERAL, link.read, 0x2400, 4)
        block.faults.silent = True
        set_reply_timeout(link, 0.05 if kind.startswith("uart") else 0.1)  # short: no reply is due
        expect_abort(abort.TIMEOUT, link.read, 0x1008, 0)
        assert link.stats.timeouts >= 2
        if kind.startswith("can"):
            wait_until(lambda: not link.heartbeat_ok(), what="the heartbeat loss")  # 3 periods after the last
            assert link.stats.heartbeat_lost == 1
        set_reply_timeout(link, TEST_REPLY_TIMEOUT_S)
        block.faults.silent = False
        assert link.read(0x1008, 0) == "SINS-R1"


def test_the_same_samples_on_every_link(kind: str) -> None:
    """For one seed and scenario, the samples a link delivers are the block's own, count for count."""
    from sinsbench.sim.block import VirtualBlock
    from sinsbench.sim.scenarios import load_scenario

    reference = VirtualBlock(load_scenario("quiet").spec, 7, link="can")
    truth, _ = reference.next_samples(5000)
    with open_link(kind, seed=7) as (_, _, link):
        got = collect(link, 400)[:400]
    first = int(got.seq[0])  # a UART block streams from power-up: the host may join late
    assert first < 4000
    assert got.equal_samples(truth[first : first + 400])
