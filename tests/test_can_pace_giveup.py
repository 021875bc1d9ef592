"""The unpaced virtual CAN block against a host whose temperature polls give up mid-stream: the
block's wait for the next poll stays inside the session's silence limit, so the session goes on
without temperatures and writes (the block's pace: ``sinsbench.sim.can_server``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from sinsbench.session.stream import SILENT_S
from sinsbench.sim import can_server
from tests.test_session import run


def test_the_blocks_hold_for_a_host_that_stopped_polling_is_shorter_than_the_silence_limit() -> None:
    assert can_server.HOLD_S < SILENT_S


@pytest.mark.slow
def test_a_session_whose_temperature_polls_give_up_mid_stream_is_still_written(tmp_path: Path) -> None:
    """Every 0x2011 read is refused (SDO abort 0x08000020) once the block streams: the link gives
    up after its third failure; the block, having seen the host poll, holds at its lead, then goes
    on at the bus's pace; the session gets its samples and writes, and says the temperatures
    stopped."""

    def refuse_temperature(block) -> None:
        idx, sub = block.od.objects.temperature_value
        block.faults.abort_codes[(idx, sub)] = 0x08000020

    result, _block, _folder, _held = run("can-virtual", tmp_path, prepare=refuse_temperature, short_settle=True)
    assert result["status"] == "written", result.get("message")
    assert result["link"]["lost"] == 0
