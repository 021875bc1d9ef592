"""A late host told apart from a late block on CANopen: an SDO reply is judged on when the host
received the frame (the virtual bus stamps it on the host's clock as it arrives) against when
the request left. The host's Notifier is starved on purpose by holding its gate
(``CanopenLink.notifier_gate``), not by loading the machine."""

from __future__ import annotations

import time

import can
import pytest

from sinsbench.drivers.base import Miss, UnansweredError

from .conftest import (
    TEST_REPLY_TIMEOUT_S,
    ask_in_thread,
    assert_taken_first_as_host_late,
    open_link,
    wait_until,
)

WINDOW_S = 0.05  # the ICD's reply window, for tries meant to expire (the reader held or the block dark)


def _sdo_replies(link) -> can.BusABC:
    """A second host on the link's virtual bus that sees the block's SDO replies alone."""
    cob = link.sdo_client.tx_cobid
    return can.Bus(interface="virtual", channel=link.channel, can_filters=[{"can_id": cob, "can_mask": 0x7FF}])


def test_a_reply_received_in_time_is_taken_however_late_the_notifier_hands_it_on() -> None:
    """The block answers within the window, but the host's Notifier does not receive from the bus
    until well after it: the reply is taken on the first try (it reached the host in time: the
    host was late, not the block), nothing is retried, timed out or counted late."""
    with open_link("can-virtual", start=False, host_grace_s=600.0) as (block, _, link):
        link.set_reply_window(TEST_REPLY_TIMEOUT_S)  # the block's reply is due within it
        observer = _sdo_replies(link)
        try:
            result: dict = {}
            with link.notifier_gate:  # the Notifier stops between receives
                t = ask_in_thread(link, result)
                reply = observer.recv(30.0)
                assert reply is not None, "the block did not answer on the bus"
                wait_until(lambda: time.monotonic() > link.sdo_client._deadline, what="the window's end")
            t.join(30.0)
        finally:
            observer.shutdown()
        assert_taken_first_as_host_late(link, result, block.read(0x2400, 2))


def test_a_reply_received_after_its_window_is_the_blocks_and_never_taken_later() -> None:
    """The block answers after the window (received late, the Notifier running): the try is the
    block's silence, the reply is counted late and not taken for the next request."""
    with open_link("can-virtual", start=False, retries=0, host_grace_s=600.0) as (block, _, link):
        link.set_reply_window(WINDOW_S)
        block.faults.reply_delay_s = 0.12  # never within the 50 ms window, however loaded the machine
        with pytest.raises(UnansweredError) as info:
            link.read(0x1008, 0)
        assert info.value.late == "block" and info.value.misses[Miss.SILENT] == 1
        wait_until(lambda: link.stats.late_replies == 1, what="the late reply received")
        block.faults.reply_delay_s = 0.0
        link.set_reply_window(TEST_REPLY_TIMEOUT_S)  # this reply is due: wait for it generously
        assert link.read(0x1018, 4) == 1  # the late reply to 0x1008 is not taken for this one
        assert link.stats.late_replies == 1 and link.tries.host_late_replies == 0
