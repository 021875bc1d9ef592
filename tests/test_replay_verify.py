"""Replay verifies the whole record: a record whose events were cut, that has
a line appended, whose ``result.json`` was edited, or that is missing a step of a finished session
is refused (exit 7) naming what differs; no record folder at all is a missing file (exit 3).

The records are real: one short session against the virtual block over a pseudo-terminal and one
over a python-can virtual bus, each copied and damaged one way per test.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from sinsbench.cli import main
from sinsbench.errors import EXIT_CONFIG, EXIT_OK, EXIT_REPLAY
from sinsbench.protocol.samples import STATUS_GYRO_FAULT
from sinsbench.session.records import write_json_atomic
from sinsbench.session.replay import RecordError, replay
from sinsbench.session.runner import Session, SessionConfig
from sinsbench.sim.scenarios import load_scenario

from .conftest import open_link, recording, short_settle_profile

# One worker (--dist loadgroup): the module's recorded session is run once, not once per xdist worker.
pytestmark = pytest.mark.xdist_group("replay-record")

SHORT = SessionConfig(align_seconds=12, stages=3, stage_seconds=12, mark_seconds=1.2, settle_seconds=2, yes=True)


def _session(kind: str, folder: Path, config: SessionConfig = SHORT, prepare=None, confirm=None) -> dict[str, Any]:
    # generous reply windows: the record, not the link's timing, is what these tests are about
    patience = {"reply_timeout": 1.0} if kind.startswith("uart") else {"sdo_timeout": 2.0, "heartbeat_factor": 50.0}
    with open_link(kind, start=False, **patience) as (block, _server, link):
        if prepare is not None:
            prepare(block)
        record = recording(link, kind, folder)
        site = load_scenario("quiet").spec.site
        # the short settle (~5 s, not 20 s, of still data): the record is the point, not the settle
        s = Session(link, short_settle_profile(), site, config, record, confirm=confirm, link_info={"kind": kind})
        result = s.run().to_dict()
        record.close()
    return result


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("replay") / "uart"
    result = _session("uart-pty", folder)
    assert result["status"] == "written", result["message"]
    return folder


@pytest.fixture
def copy(record: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "rec"
    shutil.copytree(record, dst)
    return dst


def _refused(folder: Path, capsys: pytest.CaptureFixture[str], *words: str) -> str:
    assert main(["replay", str(folder)]) == EXIT_REPLAY
    out = capsys.readouterr().out
    assert "refused" in out and "Traceback" not in out
    with pytest.raises(RecordError) as exc:
        replay(folder)
    msg = str(exc.value)
    for w in words:
        assert w in msg, msg
    return msg


def _edit_result(folder: Path, change: Callable[[dict[str, Any]], None]) -> None:
    p = folder / "result.json"
    r = json.loads(p.read_text())
    change(r)
    write_json_atomic(p, r)


def _lines(folder: Path) -> list[str]:
    return (folder / "events.jsonl").read_text().splitlines(keepends=True)


@pytest.mark.slow
def test_an_intact_record_replays(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(copy)]) == EXIT_OK
    r = replay(copy)
    assert r.identical and r.differences == ()
    assert main(["replay", "--json", str(copy)]) == EXIT_OK
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["identical"] and out["differences"] == []


@pytest.mark.slow
def test_a_can_record_replays_and_is_verified_the_same(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "can"
    assert _session("can-virtual", folder)["status"] == "written"
    assert main(["replay", str(folder)]) == EXIT_OK
    lines = _lines(folder)
    (folder / "events.jsonl").write_text("".join(lines[: len(lines) - 3]))
    _refused(folder, capsys, "before the session's 'result' event")


@pytest.mark.slow
def test_a_no_go_and_a_declined_record_replay(tmp_path: Path) -> None:
    """The verification knows the sessions that write nothing: no write-back events, no ``written``.
    (The fault-bit NO-GO runs to the end: a countdown ended early has no estimate to reproduce.)"""
    folder = tmp_path / "nogo"
    r = _session(
        "uart-pty",
        folder,
        replace(SHORT, run_to_end=True),
        prepare=lambda b: setattr(b.faults, "status_bits", STATUS_GYRO_FAULT),
    )
    assert r["status"] == "no-go" and r["written"] is None
    assert replay(folder).identical
    folder = tmp_path / "declined"
    r = _session("uart-pty", folder, replace(SHORT, yes=False), confirm=lambda review: False)
    assert r["status"] == "aborted" and r["review"]["go"]
    assert replay(folder).identical
    # a NO-GO record edited to say it wrote is refused
    _edit_result(folder, lambda res: res.update(status="written"))
    with pytest.raises(RecordError, match="status"):
        replay(folder)


def test_events_cut_in_half_are_refused(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = copy / "events.jsonl"
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    _refused(copy, capsys, "events.jsonl", "truncated")


def test_events_cut_at_a_line_end_are_refused(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lines = _lines(copy)
    (copy / "events.jsonl").write_text("".join(lines[: len(lines) // 2]))
    _refused(copy, capsys, "events.jsonl", "'result' event")


def test_a_garbage_line_appended_is_refused(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    n = len(_lines(copy))
    with (copy / "events.jsonl").open("a") as fh:
        fh.write("garbage{\n")
    _refused(copy, capsys, f"line {n + 1}", "not a JSON event")


def test_an_event_appended_after_the_result_is_refused(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with (copy / "events.jsonl").open("a") as fh:
        fh.write(json.dumps({"event": "written", "t_s": 99.0, "message": "x", "holds": None}) + "\n")
    _refused(copy, capsys, "after the 'result' event")


def test_a_stage_event_removed_is_refused(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lines = [x for x in _lines(copy) if '"index": 2' not in x or '"event": "stage"' not in x]
    (copy / "events.jsonl").write_text("".join(lines))
    _refused(copy, capsys, "stage events [1, 3]")


def test_a_phase_removed_is_refused(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lines = [x for x in _lines(copy) if '"phase": "review"' not in x]
    (copy / "events.jsonl").write_text("".join(lines))
    _refused(copy, capsys, "lacks the phase 'review'")


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda r: r["written"].update(block_holds_set="old"), ("written.block_holds_set",)),
        (lambda r: r["written"].update(verified=False), ("written.verified",)),
        (lambda r: r["written"]["block_holds"].update(apply=0), ("written.block_holds",)),
        (lambda r: r["written"]["corrections"]["g_b_rad_s"].__setitem__(0, 1e-6), ("written.corrections",)),
        (lambda r: r["written"]["block_holds"]["f_b_m_s2"].__setitem__(1, 1e-4), ("written.block_holds",)),
        (lambda r: r.update(written=None), ("no 'written' block",)),
        (lambda r: r.update(status="no-go"), ("status",)),
        (lambda r: r.update(message="all fine"), ("message",)),
        (lambda r: r["review"].update(go=False), ("review",)),
        (lambda r: r["corrections"]["f_b"]["to_write_m_s2"].__setitem__(1, 1e-4), ("to_write",)),
        (lambda r: r["stages"][1]["cumulative"]["g_b_rad_s"].__setitem__(0, 0.0), ("stage 2",)),
        (lambda r: r["block"].update(serial=99), ("identity",)),
    ],
)
def test_an_edited_result_is_refused_naming_what_differs(
    copy: Path, capsys: pytest.CaptureFixture[str], edit, words: tuple[str, ...]
) -> None:
    _edit_result(copy, edit)
    _refused(copy, capsys, *words)


def test_an_edited_sigma_is_not_reproduced(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """σ is in no event: the capture is what says it was not the session's."""
    _edit_result(copy, lambda r: r["corrections"]["g_b"]["sigma_rad_s"].__setitem__(0, 1e-9))
    assert main(["replay", str(copy)]) == EXIT_REPLAY
    assert "g_b σ" in capsys.readouterr().out
    r = replay(copy)
    assert not r.identical and any("g_b σ" in d for d in r.differences)


def test_a_missing_record_folder_is_a_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path / "nope")]) == EXIT_CONFIG
    cap = capsys.readouterr()
    assert "no record folder" in cap.out + cap.err


def test_a_record_with_a_missing_or_non_object_file_is_refused(copy: Path, capsys) -> None:
    (copy / "meta.json").write_text("[1, 2]")
    _refused(copy, capsys, "meta.json", "not a JSON object")
    (copy / "meta.json").unlink()
    _refused(copy, capsys, "meta.json is missing")
