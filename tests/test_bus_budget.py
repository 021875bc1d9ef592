"""The CAN bus budget of the sample stream: the frame lengths, the load at a sample
rate and bit rate, and a countdown on a bus that cannot carry the stream refused before it
starts, with the figure."""

from __future__ import annotations

import itertools
import json
import os
import random
from pathlib import Path

import pytest

from sinsbench.cli import main
from sinsbench.protocol.bus_budget import (
    BUS_LOAD_LIMIT,
    BusBudgetError,
    check_stream_fits,
    frame_bits,
    stream_load,
    stuffed_frame_bits,
)
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.can_server import CanBlockServer
from sinsbench.sim.scenarios import load_scenario
from tests.conftest import generous_profile, short_settle_args

SINS_R1 = [8, 8, 8, 8]
"""The four 8-byte TPDOs of a SINS-R1 sample (ICD §4)."""


def test_frame_lengths_are_iso_11898s() -> None:
    # 47 + 8n bits unstuffed (3-bit intermission included), stuffing at most (34 + 8n - 1) // 4
    assert frame_bits(8) == (111, 135)
    assert frame_bits(0) == (47, 55)
    assert frame_bits(1) == (55, 65)
    with pytest.raises(ValueError, match="0–8 data bytes"):
        frame_bits(9)


def test_an_exact_frame_length_lies_between_the_bounds() -> None:
    rng = random.Random(7)
    for _ in range(500):
        n = rng.randrange(9)
        data = bytes(rng.randrange(256) for _ in range(n))
        plain, worst = frame_bits(n)
        assert plain <= stuffed_frame_bits(rng.randrange(0x800), data) <= worst
    # all-equal bits stuff every fifth: far above the unstuffed length, within the bound
    assert 120 < stuffed_frame_bits(0x000, bytes(8)) <= 135


def test_1000_hz_is_half_of_1_mbit_and_over_all_of_500_kbit() -> None:
    at_1m = stream_load(SINS_R1, 1000.0, 1_000_000)
    assert at_1m.frames_per_s == 4000
    assert at_1m.share == pytest.approx(0.444) and at_1m.share_worst == pytest.approx(0.540)
    at_500k = stream_load(SINS_R1, 1000.0, 500_000)
    assert at_500k.share_worst == pytest.approx(1.080)
    check_stream_fits(at_1m)
    with pytest.raises(BusBudgetError, match=r"108% of 500 kbit/s.*at least 600 kbit/s"):
        check_stream_fits(at_500k)
    check_stream_fits(stream_load(SINS_R1, 200.0, 500_000))  # the default rate fits 500 kbit/s
    with_hb = stream_load(SINS_R1, 1000.0, 1_000_000, heartbeat_period_s=0.1)
    assert with_hb.frames_per_s == 4010
    assert with_hb.bits_per_s_worst == 540_000 + 10 * 65


def test_the_limit_leaves_room_for_the_sdos() -> None:
    # the largest rate a bus takes: 1 Mbit/s carries 1666 Hz, 500 kbit/s 833 Hz
    assert BUS_LOAD_LIMIT < 1.0
    top = BUS_LOAD_LIMIT * 500_000 / (4 * 135)
    check_stream_fits(stream_load(SINS_R1, top - 1, 500_000))
    with pytest.raises(BusBudgetError):
        check_stream_fits(stream_load(SINS_R1, top + 1, 500_000))


_n = itertools.count()


@pytest.mark.slow
@pytest.mark.parametrize(("bitrate", "refused"), [(500_000, True), (1_000_000, False)])
def test_a_countdown_on_a_bus_too_slow_for_the_stream_is_refused_before_it_starts(
    tmp_path: Path, capsys, bitrate: int, refused: bool
) -> None:
    """A 1000 Hz block at 500 kbit/s: exit 2 with the load, before the session starts (no
    record); at 1 Mbit/s the same block passes the budget and the session runs (a short one: its
    settle ~5 s of still data, not 20 s, conftest's SHORT_SETTLE, at 1000 samples/s)."""
    ch = f"budget-{os.getpid()}-{next(_n)}"
    block = VirtualBlock(load_scenario("quiet-1khz").spec, 3, link="can")
    assert block.rate_hz == 1000
    rec = tmp_path / "r"
    short = ["--align-seconds", "5", "--stages", "1", "--stage-seconds", "5", "--mark-seconds", "1",
             "--settle-seconds", "1"]  # fmt: skip
    with CanBlockServer(block, interface="virtual", channel=ch, speed=None):
        rc = main(["countdown", "--link", "canopen", "-i", "virtual", "-c", ch, "-b", str(bitrate),
                   "--profile", generous_profile(tmp_path, short_settle=True), "--site", "example-range",
                   "--yes", "--json", "--record", str(rec), *short])  # fmt: skip
    cap = capsys.readouterr()
    if refused:
        assert rc == 2, cap.err
        assert "the bus cannot carry the stream" in cap.err and "108% of 500 kbit/s" in cap.err
        assert "4010 frames/s" in cap.err
        assert not (rec / "result.json").exists() and not (rec / "events.jsonl").exists()
    else:
        assert "cannot carry" not in cap.err
        assert (rec / "result.json").exists()
        meta = json.loads((rec / "meta.json").read_text())
        assert meta["link"]["bus_load_worst"] == pytest.approx(0.5407, abs=1e-4)  # 4010 frames/s at 1 Mbit/s


def test_the_measured_load_of_a_real_stream_lies_between_the_bounds() -> None:
    """The meter on a link's Notifier (the virtual block's TPDOs over the canopen stack): frames/s
    and bits, each frame at its exact stuffed length, between unstuffed and worst case."""
    from sinsbench.session.bus_meter import FrameMeter
    from tests.conftest import collect, open_link

    meter = FrameMeter(window_s=0.0)
    with open_link("can-virtual") as (_block, _server, link):
        link.add_listener(meter)
        meter.take()
        collect(link, 300)
        share, fps = meter.share(1_000_000)
        link.remove_listener(meter)
    assert share is not None and fps is not None and fps > 0
    bits_per_frame = share * 1_000_000 / fps
    assert 111 <= bits_per_frame <= 135, bits_per_frame  # 8-byte TPDOs (and 1-byte heartbeats, SDOs)


@pytest.mark.slow
def test_the_live_view_shows_the_measured_bus_load(tmp_path: Path, capsys) -> None:
    short = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]
    assert main(["demo", "--yes", "--record", str(tmp_path / "r"), *short, *short_settle_args(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "bus load" in out and "of 1000 kbit/s measured" in out and "frames/s" in out
