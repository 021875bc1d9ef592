"""A dark block is the block's lateness on either link: the host's reader (UART) or Notifier
(CANopen) is healthy, so every try expires as the block's silence, the retries run out and the
error names the block; one test run on both links."""

from __future__ import annotations

import pytest

from sinsbench.drivers.base import Miss, UnansweredError

from .conftest import NO_REPLY_DUE_S, open_link


@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_a_silent_block_is_the_blocks_lateness_after_its_retries(kind: str) -> None:
    """The block is dark and its stream stopped (what the host receives is replies alone); the
    host is healthy (a long grace: a loaded host only delays the verdict): every try is the
    block's silence, three tries time out, none is the host's."""
    with open_link(kind, start=False, retries=2, host_grace_s=600.0) as (block, _, link):
        link.stop_stream()
        link.read_samples(0.05)
        link.set_reply_window(NO_REPLY_DUE_S)
        block.faults.silent = True
        with pytest.raises(UnansweredError) as info:
            link.read(0x2400, 2)
        assert info.value.late == "block"
        assert info.value.misses == {Miss.SILENT: 3, Miss.NOISE: 0, Miss.HOST_LATE: 0}
        assert link.stats.timeouts == 3 and link.tries.host_late_replies == 0
