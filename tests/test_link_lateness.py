"""Whose lateness an unanswered request is, told the same on either link: a dark block's (the
host's reader, UART, or Notifier, CANopen, healthy: every try expires as the block's silence) and
a starved host's (its reader or Notifier held past the grace: every try is lost to the host);
each test runs on both links."""

from __future__ import annotations

import pytest

from sinsbench.drivers.base import NOISY_TRIES, Miss, UnansweredError
from sinsbench.protocol import abort

from .conftest import NO_REPLY_DUE_S, ask_in_thread, open_link, wait_until

GATES = {"uart-pty": "reader_gate", "can-virtual": "notifier_gate"}
"""The link's gate that holds its receiving thread (the UART reader, the CANopen Notifier)."""
WINDOW_S = 0.05  # the ICD's reply window, for tries meant to expire while the host is held


def quiet(link) -> None:
    """Stop the stream, so that what the host receives is replies alone."""
    link.stop_stream()
    link.read_samples(0.05)


@pytest.mark.parametrize("kind", list(GATES))
def test_a_silent_block_is_the_blocks_lateness_after_its_retries(kind: str) -> None:
    """The block is dark; the host is healthy (a long grace: a loaded host only delays the
    verdict): every try is the block's silence, three tries time out, none is the host's."""
    with open_link(kind, start=False, retries=2, host_grace_s=600.0) as (block, _, link):
        quiet(link)
        link.set_reply_window(NO_REPLY_DUE_S)
        block.faults.silent = True
        with pytest.raises(UnansweredError) as info:
            link.read(0x2400, 2)
        assert info.value.late == "block"
        assert info.value.misses == {Miss.SILENT: 3, Miss.NOISE: 0, Miss.HOST_LATE: 0}
        assert link.stats.timeouts == 3 and link.tries.host_late_replies == 0


@pytest.mark.parametrize("kind", list(GATES))
def test_a_host_starved_past_the_grace_ends_the_request_as_the_hosts_lateness(kind: str) -> None:
    """The host's reader or Notifier never looks: no try is the block's silence; the tries lost to
    the host's lateness run out at ``NOISY_TRIES`` times ``retries + 1`` and the error names the
    host; the block answered every try meanwhile, so each reply is counted late once the host
    looks again."""
    with open_link(kind, start=False, retries=1, host_grace_s=0.05) as (_, server, link):
        quiet(link)
        link.set_reply_window(WINDOW_S)
        result: dict = {}
        with getattr(link, GATES[kind]):
            t = ask_in_thread(link, result)
            t.join(60.0)
        err = result["error"]
        assert isinstance(err, UnansweredError) and err.code == abort.TIMEOUT
        assert err.late == "host"
        assert err.misses == {Miss.SILENT: 0, Miss.NOISE: 0, Miss.HOST_LATE: NOISY_TRIES * 2}
        wait_until(lambda: link.stats.late_replies == NOISY_TRIES * 2, what="the held replies received")
        if kind == "can-virtual":  # the Notifier stamps how far behind the window it received
            assert link.tries.host_late_max_s >= 0.05
        else:  # the UART server counts the requests it answered
            assert server.requests >= NOISY_TRIES * 2
