"""Where the write journal lives and how its folders reach the disk: on a fresh install the folders
a first write makes are fsync'd (each new one and the folder above them) once, when they are made.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from sinsbench.files.write_journal import Intent, WriteJournal, WriteKind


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
