"""``sinsbench sim``: a busy or invalid port, a speed the UART line cannot carry, and a paced
block whose host does not read (the frames a line cannot hold are lost, replies still come)."""

from __future__ import annotations

import socket

import pytest

from sinsbench.cli import main
from sinsbench.errors import EXIT_LINK, EXIT_USAGE

from .conftest import TEST_REPLY_TIMEOUT_S, collect, wait_until


def test_a_busy_tcp_port_is_a_clear_link_error(capsys: pytest.CaptureFixture[str]) -> None:
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    try:
        port = busy.getsockname()[1]
        assert main(["sim", "--tcp", str(port), "--seconds", "0"]) == EXIT_LINK
    finally:
        busy.close()
    err = " ".join(capsys.readouterr().err.split())
    assert f"cannot listen on 127.0.0.1:{port}" in err and "--tcp 0 picks a free port" in err
    assert "Traceback" not in err


def test_a_port_number_out_of_range_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--tcp", "70000", "--seconds", "0"]) == EXIT_USAGE
    assert "argument --tcp: 70000 is outside [0, 65535]" in capsys.readouterr().err


def test_a_speed_the_line_cannot_carry_is_refused_with_the_figure(capsys: pytest.CaptureFixture[str]) -> None:
    # 200 Hz × 11 × 42-byte frames × 10 bits = 924 000 baud > 921 600
    assert main(["sim", "--speed", "11", "--seconds", "0"]) == EXIT_USAGE
    err = " ".join(capsys.readouterr().err.split())
    assert "2200 frames/s of 42 bytes" in err and "100% of a 921600-baud line" in err
    assert "at most --speed 10.4" in err


def test_a_paced_block_whose_host_does_not_read_loses_frames_and_still_answers() -> None:
    """At 10× nobody reads for a while: the block does not pile up an unbounded backlog in front
    of its replies; the frames that did not fit are lost (counted by the host), parameters work."""
    from sinsbench.drivers.uart import UartLink
    from sinsbench.sim.block import VirtualBlock
    from sinsbench.sim.scenarios import load_scenario
    from sinsbench.sim.uart_server import _PACED_IN_FLIGHT, UartBlockServer

    block = VirtualBlock(load_scenario("quiet").spec, 1, link="uart")
    with UartBlockServer.pty(block, speed=10.0) as server:
        wait_until(lambda: server.frames_dropped > 0, timeout=120, what="a full line")
        assert server._in_flight() <= _PACED_IN_FLIGHT + 4 * 64 * 42  # at most one batch beyond the bound
        with UartLink(server.url, reply_timeout=TEST_REPLY_TIMEOUT_S) as link:
            assert link.read_coefficients().crc32() == block.spec.lab.crc32()
            collect(link, 2000)
            assert 0 < link.stats.lost <= server.frames_dropped
            assert link.stats.bad_frames == 0
