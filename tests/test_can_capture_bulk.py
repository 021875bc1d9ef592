"""The CAN capture written from the link's drained batches: the candump ``.log`` lines laid out in
numpy are python-can's own ``CanutilsLogWriter``'s, byte for byte (any frame, any timestamp), and
a capture in every format, fed a batch at a time by the link reading a real stream, reads back
through python-can's ``can.LogReader`` as the frames the link's bus received (a listener beside
the link's on its Notifier), and decodes to the samples the link read."""

from __future__ import annotations

import io
import itertools
import math
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from sinsbench.session.can_capture import CandumpText
from sinsbench.session.records import CAN_CAPTURE_FORMATS, RecordWriter
from sinsbench.session.replay import decode_capture

from .conftest import collect, open_link, wait_until
from .test_can_captures import HAVE_ASAMMDF, RELATIVE, TOLERANCE_S

CHANNEL = "bench-0"


def _python_can_text(msgs: list[can.Message]) -> bytes:
    out = io.StringIO()
    w = can.CanutilsLogWriter(out)
    for m in msgs:
        w.on_message_received(m)
    return out.getvalue().encode()


def _columns(msgs: list[can.Message], channel: Any) -> tuple[Any, ...]:
    """The frames as the link hands them: a float stamp for a received standard data frame of
    ``channel`` (laid out in bulk), the message itself for any other."""
    ids = np.array([m.arbitration_id for m in msgs], np.int64)
    rows = np.zeros((len(msgs), 8), np.uint8)
    for k, m in enumerate(msgs):
        rows[k, : min(len(m.data), 8)] = np.frombuffer(bytes(m.data[:8]), np.uint8)
    lengths = np.array([min(len(m.data), 8) for m in msgs], np.int64)
    plain = [
        not (m.is_extended_id or m.is_remote_frame or m.is_error_frame or m.is_fd) and m.is_rx and m.channel == channel
        for m in msgs
    ]
    stamps = [m.timestamp if p else m for m, p in zip(msgs, plain, strict=True)]
    return ids, rows, lengths, stamps


def _frames(rng: np.random.Generator, n: int, t0: float) -> list[can.Message]:
    out = []
    for k in range(n):
        length = int(rng.integers(0, 9))
        data = bytes(rng.integers(0, 256, length, dtype=np.uint8))
        kind = rng.random()
        ts = float(t0 + k * rng.uniform(0, 3e-4))
        if kind < 0.85:
            m = can.Message(timestamp=ts, arbitration_id=int(rng.integers(0, 0x800)), data=data, is_extended_id=False)
        elif kind < 0.89:
            m = can.Message(timestamp=ts, arbitration_id=int(rng.integers(0, 2**29)), data=data)  # extended
        elif kind < 0.92:
            m = can.Message(timestamp=ts, arbitration_id=0x720, is_remote_frame=True, dlc=1, is_extended_id=False)
        elif kind < 0.94:
            m = can.Message(timestamp=ts, is_error_frame=True, is_extended_id=False)
        elif kind < 0.96:
            m = can.Message(timestamp=ts, arbitration_id=0x1A0, data=bytes(12), is_fd=True, is_extended_id=False)
        elif kind < 0.98:
            m = can.Message(timestamp=ts, arbitration_id=0x5A0, data=data, is_extended_id=False, is_rx=False)
        else:
            m = can.Message(timestamp=ts - 5.0, arbitration_id=0x1A0, data=data, is_extended_id=False)  # early
        m.channel = CHANNEL if rng.random() < 0.97 else 1
        out.append(m)
    return out


@pytest.mark.parametrize("t0", [0.0, 7.25, 1_798_000_000.0, 12_345_678_901.5])
def test_the_bulk_lines_are_python_cans(t0: float) -> None:
    rng = np.random.default_rng(int(t0) % 1000)
    msgs = _frames(rng, 3000, t0)
    text = CandumpText()
    got = b"".join(text.lines(*_columns(msgs[a : a + 700], CHANNEL), CHANNEL) for a in range(0, len(msgs), 700))
    assert got == _python_can_text(msgs)


def test_batches_of_a_few_frames_are_python_cans_too() -> None:
    rng = np.random.default_rng(11)
    msgs = _frames(rng, 600, 1_798_000_000.0)
    cuts = np.cumsum(rng.integers(1, 24, 100))  # batches of 1 to 23 frames: either side of the few
    cuts = [0, *cuts[cuts < len(msgs)].tolist(), len(msgs)]
    text = CandumpText()
    got = b"".join(text.lines(*_columns(msgs[a:b], CHANNEL), CHANNEL) for a, b in itertools.pairwise(cuts))
    assert got == _python_can_text(msgs)


def test_the_microseconds_round_as_python_formats_them() -> None:
    rng = np.random.default_rng(5)
    ts = np.concatenate([rng.uniform(0, 2e9, 20_000), rng.uniform(0, 10, 5000), np.arange(1, 200) / 2**21 + 1.7e9])
    msgs = [can.Message(timestamp=float(t), arbitration_id=0x1A0, data=b"\x01", is_extended_id=False) for t in ts]
    for m in msgs:
        m.channel = CHANNEL
    msgs.sort(key=lambda m: m.timestamp)
    assert CandumpText().lines(*_columns(msgs, CHANNEL), CHANNEL) == _python_can_text(msgs)


@pytest.mark.parametrize("tick_s", [1e-7, 1e-9])
def test_tick_stamps_from_zero_round_as_python_formats_them(tick_s: float) -> None:
    ts = np.arange(100_000) * tick_s  # a clock of 100 ns or 1 ns ticks from 0: many products near a half
    msgs = [can.Message(timestamp=float(t), arbitration_id=0x1A0, data=b"\x01", is_extended_id=False) for t in ts]
    for m in msgs:
        m.channel = CHANNEL
    assert CandumpText().lines(*_columns(msgs, CHANNEL), CHANNEL) == _python_can_text(msgs)


@pytest.mark.parametrize("t0", [0.0, 7.0, 1000.0, 1.7e9])
def test_stamps_on_and_beside_a_half_microsecond_round_as_python_formats_them(t0: float) -> None:
    k = np.random.default_rng(int(t0) % 97).integers(0, 10**6, 1000)
    half = t0 + (k + 0.5) / 1e6  # the double nearest each half, and its neighbours either side
    ts = np.sort(np.concatenate([half, np.nextafter(half, np.inf), np.nextafter(half, 0.0)]))
    msgs = [can.Message(timestamp=float(t), arbitration_id=0x1A0, data=b"\x01", is_extended_id=False) for t in ts]
    for m in msgs:
        m.channel = CHANNEL
    assert CandumpText().lines(*_columns(msgs, CHANNEL), CHANNEL) == _python_can_text(msgs)


def test_a_stamp_not_laid_out_in_bulk_is_written_as_python_can_writes_it() -> None:
    stamps = [5.0, math.nan, 6.0, math.inf, 2e18, 7.0]  # NaN, infinite, past 1e18 s: written, not dropped
    msgs = [
        can.Message(timestamp=t, arbitration_id=0x1A0 + k, data=bytes([k]), is_extended_id=False)
        for k, t in enumerate(stamps)
    ]
    for m in msgs:
        m.channel = CHANNEL
    got = CandumpText().lines(*_columns(msgs, CHANNEL), CHANNEL)
    assert got == _python_can_text(msgs)
    assert len(got.splitlines()) == len(stamps)


class _Fan:
    """Hands each batch the link drains to every record's capture: one stream, every format."""

    def __init__(self, captures: list[Any]) -> None:
        self.captures = captures

    def write_frames(self, *batch: Any) -> None:
        for c in self.captures:
            c.write_frames(*batch)


class _Keeper(can.Listener):
    """On the link's own Notifier beside its router: every frame the link's bus received, in the
    order python-can handed them on (the truth the captures are compared with)."""

    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append(msg)


@pytest.fixture(scope="module")
def drained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    formats = [f for f in CAN_CAPTURE_FORMATS if f != "mf4" or HAVE_ASAMMDF]
    root = tmp_path_factory.mktemp("drained")
    records = {f: RecordWriter(root / f.replace(".", "-")) for f in formats}
    fan = _Fan([r.open_capture("canopen", f) for f, r in records.items()])
    keeper = _Keeper()
    with open_link("can-virtual") as (_block, _server, link):
        link.add_listener(keeper)
        link.start_capture(fan)
        live = collect(link, 120)
        link.read(0x2000, 1)  # an SDO upload on the capture
        link.stop_capture(fan)
        link.remove_listener(keeper)
        layout = [p.to_dict() for p in link.layout]
    for r in records.values():
        r.close()
    return {"records": records, "heard": list(keeper.frames), "live": live, "layout": layout}


def _window(heard: list[can.Message], first: can.Message) -> list[can.Message]:
    """The frames the link received from the capture's first on."""
    key = (first.arbitration_id, bytes(first.data))
    start = next(
        k
        for k, m in enumerate(heard)
        if abs(m.timestamp - first.timestamp) <= 1e-6 and (m.arbitration_id, bytes(m.data)) == key
    )
    return heard[start:]


@pytest.mark.parametrize("fmt", [f for f in CAN_CAPTURE_FORMATS if f != "mf4" or HAVE_ASAMMDF])
def test_a_capture_from_the_drained_batches_round_trips(drained: dict[str, Any], fmt: str) -> None:
    path: Path = drained["records"][fmt].capture_path
    back = list(can.LogReader(str(path)))
    assert len(back) > 480
    if fmt in RELATIVE:  # no absolute time in the file: the first frame found by its content
        head = [(m.arbitration_id, bytes(m.data)) for m in back[:8]]
        ear = drained["heard"]
        start = next(
            k for k in range(len(ear)) if [(m.arbitration_id, bytes(m.data)) for m in ear[k : k + 8]] == head
        )
        sent = _window(ear, ear[start])
    else:
        sent = _window(drained["heard"], back[0])
    sent = sent[: len(back)]
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in back] == [
        (m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in sent
    ]
    t_back, t_sent = np.array([m.timestamp for m in back]), np.array([m.timestamp for m in sent])
    if fmt in RELATIVE:
        t_back, t_sent = t_back - t_back[0], t_sent - t_sent[0]
    assert float(np.max(np.abs(t_back - t_sent))) <= TOLERANCE_S.get(fmt, 1e-6)
    if fmt == "log":  # line for line what python-can's own writer makes of the same frames
        assert path.read_bytes() == _python_can_text(sent)
    got = decode_capture(path, drained["layout"])
    live = drained["live"]
    for name in ("seq", "time_us", "dv", "dth", "status"):
        assert np.array_equal(getattr(got, name)[: len(live)], getattr(live, name)), name


def test_every_frame_received_before_the_bus_failed_is_in_the_capture(tmp_path: Path) -> None:
    from sinsbench.drivers.base import LinkError

    rec = RecordWriter(tmp_path)
    keeper = _Keeper()
    with open_link("can-virtual") as (_block, _server, link):
        link.add_listener(keeper)
        capture = rec.open_capture("canopen")
        link.start_capture(capture)
        collect(link, 50)
        wait_until(lambda: link._frames.qsize() > 200, what="frames queued")  # not yet read when
        link.network.bus.shutdown()  # the bus fails (bus-off, as a real adapter fails)
        wait_until(lambda: link._bus_error is not None, what="the bus error")
        with pytest.raises(LinkError):
            link.read_samples(0.1)
        link.stop_capture(capture)  # what was queued before the failure goes to the capture
        rec.close()
    back = list(can.LogReader(str(rec.capture_path)))
    sent = _window(keeper.frames, back[0])
    assert len(back) > 200
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [(m.arbitration_id, bytes(m.data)) for m in sent]


def test_a_capture_stopped_before_the_link_lets_go_takes_nothing_more(tmp_path: Path) -> None:
    """A record closed while the link still hands its capture frames (a session that failed before
    its end): the file is whole as closed, and what comes after is dropped, not queued forever."""
    rec = RecordWriter(tmp_path)
    with open_link("can-virtual") as (_block, _server, link):
        capture = rec.open_capture("canopen")
        link.start_capture(capture)
        collect(link, 50)
        rec.close()
        size = rec.capture_path.stat().st_size
        collect(link, 50)
        assert capture._queue.qsize() == 0 and rec.capture_path.stat().st_size == size
        link.stop_capture(capture)
    assert len(list(can.LogReader(str(rec.capture_path)))) >= 200
