"""The record's CAN capture holds every frame the link received however the record ends and
whenever it is looked at: a record closed without the link's ``stop_capture`` (an exception out of
the session) still has the frames the link held, a record flushed in a phase that reads no
samples (identify, the write-back) has the frames so far in its file, a failure in the capture's
writing thread is said in the record and queues nothing more, and a frame whose DLC is not its
payload's length keeps its DLC in the formats that carry one. Real python-can virtual buses, the
canopen stack, files read back with python-can's ``can.LogReader``."""

from __future__ import annotations

import json
from pathlib import Path

import can
import numpy as np
import pytest

from sinsbench.core.coefficients import Corrections
from sinsbench.files.write_journal import WriteJournal
from sinsbench.session.records import RecordWriter
from sinsbench.session.writeback import write_corrections

from .conftest import collect, open_link, wait_until
from .test_can_capture_bulk import _Keeper, _window

NODE = 0x20
SDO_REPLY = 0x580 + NODE


def _frames(path: Path) -> list[can.Message]:
    return list(can.LogReader(str(path)))


def _same(back: list[can.Message], heard: list[can.Message]) -> bool:
    """Whether ``back`` is ``heard`` from ``back``'s first frame on (identifier, data, 1 µs)."""
    sent = _window(heard, back[0])[: len(back)]
    return len(sent) == len(back) and all(
        (a.arbitration_id, bytes(a.data)) == (b.arbitration_id, bytes(b.data))
        and abs(a.timestamp - b.timestamp) <= 1e-6
        for a, b in zip(back, sent, strict=True)
    )


def test_a_record_closed_without_stop_capture_has_every_frame_the_link_held(tmp_path: Path) -> None:
    rec = RecordWriter(tmp_path)
    keeper = _Keeper()
    with open_link("can-virtual", start=False) as (_block, _server, link):
        link.add_listener(keeper)
        link.start_capture(rec.open_capture("canopen"))
        for _ in range(20):
            link.read(0x2000, 1)  # 20 SDO uploads: 20 replies
        beats = sum(m.arbitration_id == 0x700 + NODE for m in keeper.frames)
        wait_until(lambda: sum(m.arbitration_id == 0x700 + NODE for m in keeper.frames) >= beats + 2, what="heartbeats")
        wait_until(lambda: link._frames.qsize() >= 2, what="heartbeats queued")  # held by the link, unread
        heard = len(keeper.frames)
        rec.close()  # no stop_capture: as when the session raised
        link.remove_listener(keeper)
    back = _frames(tmp_path / "capture.log")
    assert sum(m.arbitration_id == SDO_REPLY for m in back) == 20
    assert len(back) >= 22
    assert _same(back, keeper.frames[:heard] if len(back) <= heard else keeper.frames)


def test_a_streaming_record_closed_without_stop_capture_has_the_frames_not_yet_read(tmp_path: Path) -> None:
    rec = RecordWriter(tmp_path)
    keeper = _Keeper()
    with open_link("can-virtual") as (_block, _server, link):
        link.add_listener(keeper)
        link.start_capture(rec.open_capture("canopen"))
        collect(link, 20)
        wait_until(lambda: link._frames.qsize() > 200, what="frames queued")  # a session that stopped reading
        rec.close()
        link.remove_listener(keeper)
        collect(link, 1)
        assert link._capture is None  # a closed capture records no more: the link lets it go
    back = _frames(tmp_path / "capture.log")
    assert len(back) > 280  # 20 samples read (80 TPDOs) and 200 frames only queued
    assert _same(back, keeper.frames)


def test_identify_reads_no_samples_yet_its_frames_reach_the_file_on_a_flush(tmp_path: Path) -> None:
    rec = RecordWriter(tmp_path)
    keeper = _Keeper()
    path = tmp_path / "capture.log"
    with open_link("can-virtual", start=False) as (_block, _server, link):
        link.add_listener(keeper)
        link.start_capture(rec.open_capture("canopen"))
        link.assembler = None  # before the layout is read (identify)
        wait_until(lambda: link._frames.qsize() >= 2, what="heartbeats queued")
        assert len(link.read_samples(0.0)) == 0  # no samples without a layout, yet the frames drained
        assert link._frames.qsize() < 2
        rec.flush()
        wait_until(lambda: path.stat().st_size > 0, what="the heartbeats in the file")
        back = _frames(path)
        rec.close()
        link.remove_listener(keeper)
    assert sum(m.arbitration_id == 0x700 + NODE for m in back) >= 2
    assert _same(back, keeper.frames)


def test_a_write_backs_sdo_frames_are_in_the_file_before_the_session_ends(tmp_path: Path) -> None:
    rec = RecordWriter(tmp_path / "record")
    keeper = _Keeper()
    path = tmp_path / "record" / "capture.log"
    want = Corrections([1e-3, -2e-3, 5e-4], [1e-6, 0.0, -3e-6])
    with open_link("can-virtual") as (_block, _server, link):
        link.add_listener(keeper)
        link.start_capture(rec.open_capture("canopen"))
        collect(link, 20)
        previous = link.read_corrections()
        out = write_corrections(link, want, 1_800_000_000, previous, journal=WriteJournal(tmp_path / "j.json"))
        assert out.ok, out.message  # the stream went on meanwhile and nothing read its samples
        replies = [bytes(m.data) for m in keeper.frames if m.arbitration_id == SDO_REPLY]
        rec.flush()

        def written() -> list[bytes]:
            return [bytes(m.data) for m in _frames(path) if m.arbitration_id == SDO_REPLY]

        wait_until(lambda: len(written()) >= len(replies), what="the write-back's SDO replies in the file")
        back = written()[: len(replies)]
        live = collect(link, 20)  # the samples that streamed meanwhile are still read, in order
        rec.close()
        link.remove_listener(keeper)
    downloads = [r for r in replies if r[0] == 0x60 and r[1:3] == (0x2300).to_bytes(2, "little")]
    assert len(downloads) >= 8  # 0x2300 subs 1–8 written, each confirmed
    assert back == replies
    assert np.all(np.diff(live.seq.astype(np.int64)) % 2**16 == 1)


def test_a_failed_capture_is_said_in_the_record_and_queues_nothing(tmp_path: Path) -> None:
    rec = RecordWriter(tmp_path)
    with open_link("can-virtual") as (_block, _server, link):
        capture = rec.open_capture("canopen")
        link.start_capture(capture)
        collect(link, 20)
        capture._file.close()  # the file gone under the capture (as a disk that failed)
        wait_until(
            lambda: capture.error is not None, step=lambda: link.read_samples(0.05), what="the capture's failure"
        )
        assert capture.stopped
        collect(link, 200)  # 800 TPDOs more, none queued for a writer that is gone
        assert capture._queue.qsize() == 0
        rec.flush()
        rec.flush()
        rec.result({"status": "aborted"})
        rec.close()
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    warnings = [e for e in events if e["event"] == "warning" and "capture.log" in e["message"]]
    assert len(warnings) == 1  # said once
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["capture"]["error"] == capture.error
    assert "closed file" in capture.error


@pytest.mark.parametrize("fmt", ["asc", "blf", "trc", "log"])
def test_a_frame_whose_dlc_is_not_its_length_keeps_its_dlc(tmp_path: Path, fmt: str) -> None:
    rec = RecordWriter(tmp_path)
    with open_link("can-virtual", start=False) as (_block, _server, link):
        capture = rec.open_capture("canopen", fmt)
        link.start_capture(capture)
        other = can.Bus(interface="virtual", channel=link.channel)  # another node on the same bus
        try:
            other.send(can.Message(arbitration_id=0x321, data=b"\x01\x02", dlc=8, is_extended_id=False))
            other.send(can.Message(arbitration_id=0x322, data=b"\x03\x04", is_extended_id=False))
        finally:
            other.shutdown()
        link.read(0x2000, 1)  # a reply after them: both were received
        link.stop_capture(capture)
        rec.close()
    back = {m.arbitration_id: m for m in _frames(tmp_path / f"capture.{fmt}")}
    assert bytes(back[0x321].data[:2]) == b"\x01\x02" and bytes(back[0x322].data) == b"\x03\x04"
    assert back[0x322].dlc == 2
    if fmt != "log":  # candump lines carry the payload, not a DLC
        assert back[0x321].dlc == 8
