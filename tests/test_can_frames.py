"""The CANopen link's frames in bulk: the reader's queue turned into arrays in one pass gives the
same samples as frames decoded one at a time; the bus-load meter counts the frames the reader
drains (every frame the block sent, a bad one counted and dropped) against the block's time; the
unpaced virtual block runs ahead of its host by at most its lead, and goes on for a host that
never polls."""

from __future__ import annotations

import numpy as np
import pytest

from bench.can_fuzz import LAYOUT, frames_of, garble, sent_samples
from sinsbench.drivers.canopen_link import TEMPERATURE_GIVE_UP, frame_arrays
from sinsbench.protocol.pdo import PdoAssembler
from sinsbench.protocol.samples import SampleBatch
from sinsbench.session.bus_meter import FrameMeter
from sinsbench.sim import can_server

from .conftest import collect, open_link, wait_until


def _rows(b: SampleBatch) -> list[tuple[int, ...]]:
    return [
        (*map(int, b.dv[k]), *map(int, b.dth[k]), int(b.seq[k]), int(b.status[k]), int(b.time_us[k]))
        for k in range(len(b))
    ]


def _queued(seed: int) -> list[tuple[int, bytes]]:
    """A garbled TPDO stream as the link's Notifier queues it: (CAN-ID, payload) with payloads
    cut short, heartbeats (1 byte) and SDO replies between them, some payloads bytearrays."""
    rng = np.random.default_rng(seed)
    ids, data = garble(*frames_of(sent_samples(800, seed)), rng, dup=0.01, reorder=0.01, loss=0.01)
    out: list[tuple[int, bytes]] = []
    for cid, row in zip(ids.tolist(), data, strict=True):
        payload = bytes(row[: int(rng.integers(0, 8))]) if rng.random() < 0.01 else bytes(row)
        out.append((cid, bytearray(payload) if rng.random() < 0.5 else payload))
        if rng.random() < 0.05:
            out.append((0x720, b"\x05"))  # the heartbeat
        if rng.random() < 0.01:
            out.append((0x5A0, bytes(rng.integers(0, 256, 8, dtype=np.uint8))))  # an SDO reply
    return out


@pytest.mark.parametrize("seed", [1, 2])
def test_the_queue_in_bulk_gives_the_samples_of_frames_fed_one_by_one(seed: int) -> None:
    frames = _queued(seed)
    one = PdoAssembler(LAYOUT)
    ref = [r for cid, d in frames if (r := one.feed(cid, d)) is not None]
    bulk = PdoAssembler(LAYOUT)
    parts = [bulk.feed_frames(*frame_arrays(frames[a : a + 499])) for a in range(0, len(frames), 499)]
    assert _rows(SampleBatch.concat(parts)) == ref and len(ref) > 500
    counts = ("incomplete", "suspect", "unanchored", "bad_length")
    assert [getattr(bulk, c) for c in counts] == [getattr(one, c) for c in counts]
    ids, rows, lengths = frame_arrays(frames)
    assert ids.tolist() == [f[0] for f in frames] and lengths.tolist() == [len(f[1]) for f in frames]
    assert [bytes(r[:n]) for r, n in zip(rows, lengths.tolist(), strict=True)] == [bytes(f[1]) for f in frames]
    assert not np.any(rows[np.arange(8) >= lengths[:, None]])  # zero-padded


def test_frame_arrays_cut_an_fd_payload_to_eight_bytes() -> None:
    _, rows, lengths = frame_arrays([(0x1A0, bytes(range(12))), (0x720, b"\x05")])
    assert lengths.tolist() == [8, 1] and rows[0].tolist() == list(range(8)) and rows[1].tolist() == [5] + [0] * 7


def test_the_meter_counts_every_frame_drained_against_the_block_time() -> None:
    """Known truth: the block's own count of the samples it sent (each its four TPDOs). The reader
    counts the frames it drains into the meter, a batch at a time; an extended frame with a TPDO's
    identifier, sent by a second host on the bus, is dropped by the meter and by the assembler;
    the block time counted is the samples' own span."""
    import can

    meter = FrameMeter(window_s=0.0)
    with open_link("can-virtual", start=False) as (_, server, link):
        link.read_layout()
        link.watch_frames(meter)
        link.start_stream()
        got = [collect(link, 200)]
        with can.Bus(interface="virtual", channel=link.channel) as other:
            other.send(can.Message(arbitration_id=0x1A0, data=bytes(8), is_extended_id=True))
        got.append(collect(link, 200))
        link.stop_stream()
        server.stop()  # its threads joined: what it sent is on the link's bus, and nothing more comes
        sent = server.samples_sent
        left = sent - 1 - sum(map(len, got))  # the last waits for a close that never comes
        if left > 0:
            got.append(collect(link, left))
        link.unwatch_frames(meter)
    read = SampleBatch.concat(got)
    assert len(read) == sent - 1 and link.stats.lost == 0 and link.incomplete == 0
    assert np.all(np.diff(read.time_us.astype(np.int64)) == 5000)  # every sample in order, none from the bad frame
    assert meter.dropped == 1
    assert [meter.counts.get(p.cob_id, 0) for p in link.layout] == [sent] * 4
    assert meter.block_s == pytest.approx((len(read) - 1) * 0.005, abs=1e-9)  # the first sample's time to the last's
    share, fps = meter.share(1_000_000)
    assert meter.clock == "block" and fps is not None and share is not None
    assert 800 <= fps < 800 * 1.1  # 200 Hz × 4 TPDOs, and the heartbeats and SDOs beside them


def test_the_unpaced_block_waits_at_its_lead_for_the_hosts_poll(monkeypatch: pytest.MonkeyPatch) -> None:
    """Unpaced, the block runs at most LEAD_S of its time past where it stood at the host's last
    temperature poll: a host that read once and then reads nothing finds it held there (the
    wall-clock fallback put out of reach); reading on, it polls and the block goes on."""
    monkeypatch.setattr(can_server, "HOLD_S", 1e6)
    with open_link("can-virtual") as (block, server, link):
        first = collect(link, 1)  # the reader polls 0x2011 at its first sample
        wait_until(lambda: server.held, what="the block held")
        at = block.sample_index
        assert at == server._polled_at + round(can_server.LEAD_S * block.rate_hz)  # exactly its lead past the poll
        more = collect(link, at)
        assert block.sample_index > at and len(more) >= at - len(first)


def test_a_host_that_never_polls_still_gets_the_stream() -> None:
    """A link whose temperature polls gave up sends the block no poll: past its lead the block
    streams at a 1 Mbit/s bus's pace, never held; the host is never starved."""
    with open_link("can-virtual", start=False) as (block, server, link):
        link._temp_failures = TEMPERATURE_GIVE_UP
        link.start_stream()
        lead = round(can_server.LEAD_S * block.rate_hz)
        b = collect(link, 2 * lead)
        assert len(b) >= 2 * lead and link.stats.lost == 0 and not server.held


def test_the_screen_gives_the_load_counted_on_the_block_s_time() -> None:
    """Frames counted with the block time they span: the load is their stuffed bits per second of
    that time, and the live view's line says it is the block's time (no 'unpaced' caveat: that is
    the load a real bus would carry)."""
    from sinsbench.console import bus_text
    from sinsbench.protocol.bus_budget import stuffed_frame_bits

    meter = FrameMeter(window_s=0.0)
    ids = np.repeat(np.array([0x1A0, 0x2A0, 0x3A0, 0x4A0]), 100)
    meter.count(ids, np.zeros((400, 8), np.uint8), np.full(400, 8), 0.25)  # 800 frames a block second
    meter.count(np.array([0x1A0 | 1 << 29]), np.zeros((1, 8), np.uint8), np.array([0]), 0.25)  # an extended one
    text = bus_text(meter, 1_000_000, virtual=True, paced_fps=200 * 4).plain
    bits = sum(100 * stuffed_frame_bits(i, bytes(8)) for i in (0x1A0, 0x2A0, 0x3A0, 0x4A0))
    assert f"bus load {bits / 0.5 / 1e6:.1%} of 1000 kbit/s measured (800 frames/s of the block's time)" in text
    assert "unpaced" not in text and meter.clock == "block" and meter.dropped == 1


def test_a_window_without_frames_keeps_the_last_load() -> None:
    """While the session does not read (its final fit) the link counts nothing: the meter keeps
    the last window's figure rather than show an empty bus."""
    meter = FrameMeter(window_s=0.0)
    meter.count(np.full(8, 0x1A0), np.zeros((8, 8), np.uint8), np.full(8, 8), 0.01)
    first = meter.share(1_000_000)
    assert first[1] == pytest.approx(800.0) and meter.share(1_000_000) == first and meter.clock == "block"


def test_a_stream_faster_than_the_host_s_clock_is_measured_once_it_spans_the_window() -> None:
    """An unpaced block can send a block second's frames in a fraction of the host's: the figure
    comes once the frames span the window on the block's clock, not only after the host's."""
    meter = FrameMeter(window_s=3600.0)  # an hour of the host's clock: never passed here
    meter.count(np.full(8, 0x1A0), np.zeros((8, 8), np.uint8), np.full(8, 8), 1800.0)
    assert meter.share(1_000_000) == (None, None)  # half the window of the block's time
    meter.count(np.full(8, 0x1A0), np.zeros((8, 8), np.uint8), np.full(8, 8), 1800.0)
    share, fps = meter.share(1_000_000)
    assert fps == pytest.approx(16 / 3600.0) and share is not None and meter.clock == "block"
