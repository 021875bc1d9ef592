"""A late host told apart from a late block on the UART: a reply is judged on when the host's
reader looked at the line against when the request left. The host's reader is starved on purpose
by holding its gate (``UartLink.reader_gate``), not by loading the machine."""

from __future__ import annotations

import time

from sinsbench.drivers.base import Miss, UnansweredError

from .conftest import ask_in_thread, assert_taken_first_as_host_late, open_link, wait_until

WINDOW_S = 0.05  # the ICD's reply window: each try below expires while the reader is held or the block is dark


def _quiet(link) -> None:
    """Stop the stream, so that what the reader reads is replies alone."""
    link.stop_stream()
    link.read_samples(0.05)


def test_a_reply_the_starved_reader_sees_late_is_taken_and_told_as_the_hosts() -> None:
    """The block answers in time, but the host's reader does not look until well after the
    window: the reply is taken on the first try (the bytes may have come in time: the host was
    late, not the block), nothing is retried or counted as a time-out."""
    with open_link("uart-pty", start=False, host_grace_s=600.0) as (block, server, link):
        _quiet(link)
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


def test_a_reader_starved_past_the_grace_ends_the_request_as_the_hosts_lateness() -> None:
    """The reader never looks: no try is the block's silence; the tries lost to the host's
    lateness run out at ``NOISY_TRIES`` times ``retries + 1`` and the error names the host."""
    from sinsbench.drivers.base import NOISY_TRIES

    with open_link("uart-pty", start=False, retries=1, host_grace_s=0.05) as (_, server, link):
        _quiet(link)
        link.set_reply_window(WINDOW_S)
        result: dict = {}
        with link.reader_gate:
            t = ask_in_thread(link, result)
            t.join(60.0)
        err = result["error"]
        assert isinstance(err, UnansweredError) and err.code == 0x05040000
        assert err.late == "host"
        assert err.misses == {Miss.SILENT: 0, Miss.NOISE: 0, Miss.HOST_LATE: NOISY_TRIES * 2}
        assert "host's own reader late" in err.message
        # the block answered every try meanwhile: once the reader runs, each reply is too late
        wait_until(lambda: link.stats.late_replies == NOISY_TRIES * 2, what="the held replies read")
        assert server.requests >= NOISY_TRIES * 2
