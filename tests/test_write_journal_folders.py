"""Where the write journal lives and how its folders reach the disk: on a fresh install the folders
a first write makes are fsync'd (each new one and the folder above them) once, when they are made;
the user's folder and the virtual blocks' beside it, whatever the user's folder is called, and a
demo's journal handed down to its write-back, the process's own folder left as it was.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from sinsbench.files.write_journal import JOURNAL_DIR_ENV, Intent, Verified, WriteJournal, WriteKind, journal_dir


def _intent() -> Intent:
    return Intent(
        kind=WriteKind.CORRECTIONS,
        power_on=3,
        stored_crc=1,
        stored_revision=2,
        ram_crc=1,
        previous_2300=[0.0] * 6 + [0, 0],
        new_2300=[1e-4] * 6 + [5, 1],
    )


def _synced(monkeypatch: pytest.MonkeyPatch) -> list[tuple[int, int]]:
    """The (device, inode) of everything fsync'd from now on; os.fsync itself still runs."""
    seen: list[tuple[int, int]] = []
    real = os.fsync

    def fsync(fd: int) -> None:
        st = os.fstat(fd)
        seen.append((st.st_dev, st.st_ino))
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return seen


def _node(p: Path) -> tuple[int, int]:
    st = p.stat()
    return st.st_dev, st.st_ino


def test_a_first_write_fsyncs_every_folder_it_made_and_the_one_above_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "state" / "sinsbench" / "writes"  # a fresh install: none of the three exists
    journal = WriteJournal.for_block(0x4D2, 0x101, 77, folder)
    intent = _intent()
    seen = _synced(monkeypatch)
    journal.begin(intent)
    made = [folder, folder.parent, folder.parent.parent]
    for f in (*made, tmp_path):
        assert _node(f) in seen, f"{f} was not fsync'd after the journal's folders were made"
    assert seen.count(_node(folder.parent)) == 1 and seen.count(_node(tmp_path)) == 1
    assert journal.read() == intent

    seen.clear()  # the folders are there: the next record fsyncs its file and its own folder only
    journal.begin(intent)
    assert _node(folder) in seen and _node(journal.path) in seen
    assert not {_node(f) for f in (folder.parent, folder.parent.parent, tmp_path)} & set(seen)


def test_the_journal_folders_are_where_the_docs_say_and_a_user_folder_named_virtual_is_the_users(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(JOURNAL_DIR_ENV, raising=False)
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))
    assert journal_dir() == tmp_path / "state" / "sinsbench" / "writes"
    assert journal_dir(virtual=True) == tmp_path / "state" / "sinsbench" / "virtual-writes"
    for name in ("virtual", "virtual-writes"):  # a user's own folder, whatever its name
        monkeypatch.setenv(JOURNAL_DIR_ENV, str(tmp_path / name))
        assert journal_dir() == tmp_path / name
        assert journal_dir(virtual=True) == tmp_path / name / "virtual"


def test_a_demo_writes_its_journal_in_the_virtual_folder_and_leaves_the_process_s_folder_alone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A demo's block has a real block's identity (serial 1): its journal goes to the virtual
    blocks' folder, handed down to the write-back, and every later command of the same process
    (a test run, a notebook) still opens the user's folder."""
    from sinsbench.cli import main

    users = tmp_path / "journal"
    monkeypatch.setenv(JOURNAL_DIR_ENV, str(users))
    short = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]
    assert main(["demo", "--yes", "--json", "--history", "off", "--record", str(tmp_path / "r"), *short]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["status"] == "written"
    assert os.environ[JOURNAL_DIR_ENV] == str(users) and journal_dir() == users
    [demo] = (users / "virtual").glob("block-*.json")
    assert isinstance(WriteJournal(demo).read(), Verified)  # the demo's write, verified, in its own folder
    assert not list(users.glob("block-*.json"))  # nothing in the folder a real serial-1 block's commands open


def test_an_acceptance_session_journals_its_virtual_block_s_writes_apart_too(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``accept`` writes into a virtual block of a real block's identity as the demo does."""
    from sinsbench.commands.accept import _one

    users = tmp_path / "journal"
    monkeypatch.setenv(JOURNAL_DIR_ENV, str(users))
    short = {"align_seconds": 12.0, "stages": 1, "stage_seconds": 12.0, "mark_seconds": 1.2, "settle_seconds": 2.0}
    verdict = _one("quiet", tmp_path / "a", "batch", config=short)
    assert verdict["result"].status == "written", verdict["result"].message
    [written] = (users / "virtual").glob("block-*.json")
    assert isinstance(WriteJournal(written).read(), Verified)
    assert not list(users.glob("block-*.json"))
