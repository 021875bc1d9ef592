"""A late host told apart from a late block on the UART: a reply is judged on when the host's
reader looked at the line against when the request left. The host's reader is starved on purpose
by holding its gate (``UartLink.reader_gate``), not by loading the machine."""

from __future__ import annotations

import time

from .conftest import ask_in_thread, assert_taken_first_as_host_late, open_link, wait_until
from .test_link_lateness import quiet

WINDOW_S = 0.05  # the ICD's reply window: each try below expires while the reader is held or the block is dark


def test_a_reply_the_starved_reader_sees_late_is_taken_and_told_as_the_hosts() -> None:
    """The block answers in time, but the host's reader does not look until well after the
    window: the reply is taken on the first try (the bytes may have come in time: the host was
    late, not the block), nothing is retried or counted as a time-out."""
    with open_link("uart-pty", start=False, host_grace_s=600.0) as (block, server, link):
        quiet(link)
        link.set_reply_window(WINDOW_S)
        before = server.requests
        result: dict = {}
        with link.reader_gate:  # the reader stops between reads
            t = ask_in_thread(link, result)
            wait_until(lambda: server.requests > before, what="the block got the request")
            wait_until(lambda: link._port.in_waiting > 0, what="the block's reply on the host's line")
            wait_until(lambda: time.monotonic() > link._deadline, what="the window's end")
        t.join(30.0)
        assert_taken_first_as_host_late(link, result, block.read(0x2400, 2))
