"""A store's recovery on the virtual block (UART pty, CANopen), read from the block itself: a failed store
never stores a RAM set that was not the stored one (it reloads the stored set, and the previous
0x2300 goes back only onto the set it was estimated against); a second Ctrl-C inside a fold's
recovery, or an escape from the fold, never leaves the previous 0x2300 applied on top of a RAM set
that may be part folded; the next opening of the block then reloads the stored set.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from sinsbench.files.write_journal import Intent, WriteJournal
from sinsbench.protocol.abort import NoReplyError
from sinsbench.session.outcomes import SessionAborted
from sinsbench.session.review import Review
from sinsbench.session.write_intent import block_journal
from sinsbench.session.write_repair import RepairAction, check_block
from sinsbench.session.write_step import WriteBack
from sinsbench.session.writeback import (
    HeldSet,
    ScaleWrite,
    WriteCause,
    fold_corrections,
    restore_coefficients,
    write_corrections,
)

from .test_write_journal_repair import NEW, NEW_STAMP, CountedWrites, _other_set, bench, f32, fresh, scaled, values

__all__ = ["bench"]  # the module's fixture: the virtual block on each link


class StoreFailsOnce:
    """The host's link whose first 0x1010 store gets no reply (not sent: a pulled cable)."""

    def __init__(self, link) -> None:
        self._link, self.stores = link, 0

    def __getattr__(self, name):
        return getattr(self._link, name)

    def store(self) -> None:
        self.stores += 1
        if self.stores == 1:
            raise NoReplyError(0x1010, 1, "store not confirmed (not sent)")
        self._link.store()


class Interrupts(CountedWrites):
    """The host's link where the writes numbered in ``at`` (0x1010 and 0x1011 count as writes)
    raise what ``at`` names instead of reaching the block."""

    def __init__(self, link, at: dict[int, BaseException]) -> None:
        super().__init__(link)
        self.at, self.n = at, 0

    def _counted(self, fn, *args) -> None:
        self.n += 1
        if self.n in self.at:
            raise self.at[self.n]
        fn(*args)


def _held(block) -> list[float | int]:
    with block.lock:
        return [*block.prelaunch, block.stamp, block.apply]


def _repaired_to_the_stored_set(block, link, journal: WriteJournal | None = None) -> None:
    """The next opening finds the pending intent and leaves the stored set in RAM, nothing applied."""
    assert isinstance((journal or block_journal(link)).read(), Intent), "the intent must stay for the next opening"
    repair = check_block(link, journal)
    assert repair.action == RepairAction.RELOADED, repair.message
    assert block.coefficients().crc32() == block.stored_coefficients().crc32() and _held(block)[7] == 0
    assert check_block(link, journal, strict=True).action == RepairAction.CLEAN


@pytest.mark.parametrize("bench", ["uart-pty", "can-virtual"], indirect=True)
@pytest.mark.parametrize("ram", ["verified S±", "foreign"])
def test_a_failed_store_never_stores_a_ram_set_that_was_not_stored(bench, ram: str, tmp_path: Path) -> None:
    block, link, previous, power_on = fresh(bench)
    journal = WriteJournal(tmp_path / "j.json")
    lab = block.coefficients().as_float32()
    if ram == "verified S±":  # the tool's own S±, verified in RAM and never stored
        out = write_corrections(
            link, NEW, NEW_STAMP, previous, power_on, 0.5, ScaleWrite.of(scaled(lab), lab), journal=journal
        )
        assert out.ok, out.message
    else:  # a RAM set nobody wrote
        with block.lock:
            block.accel[0] = f32(block.accel[0] * 1.0001)
    stored_before = block.stored_coefficients().as_float32().crc32()
    ram_before = block.coefficients().as_float32().crc32()
    assert ram_before != stored_before
    link.stop_stream()
    cs = link.read_coefficients()
    failing = StoreFailsOnce(link)
    out = restore_coefficients(
        failing, _other_set(block), cs, power_on, 0.5, previous=link.read_corrections(), journal=journal
    )
    assert failing.stores == 1, "the recovery must not store anything"
    assert block.stored_coefficients().as_float32().crc32() == stored_before, "the stored bank must not change"
    assert block.coefficients().as_float32().crc32() == stored_before, "RAM must be reloaded from the stored bank"
    assert _held(block)[7] == 0, "no 0x2300 estimated against the lost RAM set may apply"
    assert not out.ok and not out.rolled_back and out.holds_set == HeldSet.NONE and out.unverified, out
    assert out.cause == WriteCause.LINK
    _repaired_to_the_stored_set(block, link, journal)


@pytest.mark.parametrize("bench", ["can-virtual"], indirect=True)
def test_a_failed_store_over_the_stored_set_puts_the_previous_0x2300_back(bench, tmp_path: Path) -> None:
    block, link, previous, power_on = fresh(bench)
    journal = WriteJournal(tmp_path / "j.json")
    stored_before = block.stored_coefficients().as_float32().crc32()
    failing = StoreFailsOnce(link)
    out = restore_coefficients(
        failing, _other_set(block), link.read_coefficients(), power_on, 0.5, previous=previous, journal=journal
    )
    assert out.rolled_back and out.holds_set == HeldSet.OLD and not out.unverified, out.message
    assert failing.stores == 1
    assert block.stored_coefficients().as_float32().crc32() == stored_before == block.coefficients().crc32()
    assert _held(block) == values(*previous)
    assert check_block(link, journal, strict=True).action == RepairAction.CLEAN


SECOND_CTRL_C = {
    "Ctrl-C twice": {20: KeyboardInterrupt(), 21: KeyboardInterrupt()},
    "no reply, then Ctrl-C": {20: NoReplyError(0x2100, 19, "lost"), 21: KeyboardInterrupt()},
}
"""Write 1 is 0x2300 apply = 0, writes 2–52 the folded set: the fold stops inside the set (20), and
the recovery's first write (21, the 0x1011 that reloads the stored set) is interrupted."""


@pytest.mark.parametrize("bench", ["can-virtual"], indirect=True)
@pytest.mark.parametrize("case", list(SECOND_CTRL_C))
def test_a_second_ctrl_c_in_a_folds_recovery_leaves_nothing_applied(bench, case: str, tmp_path: Path) -> None:
    block, link, previous, power_on = fresh(bench)
    lab = link.read_coefficients()
    try:
        out = fold_corrections(
            Interrupts(link, SECOND_CTRL_C[case]), lab, NEW, tmp_path / "backup.toml", previous, power_on, 0.5
        )
    except KeyboardInterrupt:
        pytest.fail("the second Ctrl-C escaped the fold's recovery: its outcome says nothing of what the block holds")
    assert out.interrupted and out.unverified and out.cause == WriteCause.INTERRUPTED, out
    assert not out.rolled_back and out.holds_set == HeldSet.UNKNOWN, out.message
    assert block.coefficients().crc32() not in (lab.as_float32().crc32(), block.stored_coefficients().crc32())
    assert _held(block)[7] == 0, "the previous 0x2300 must not apply on a part-folded set"
    _repaired_to_the_stored_set(block, link)


def _write_back(link, lab, power_on: int, folder: Path) -> WriteBack:
    """A fold's write-back step over ``link``, with what a session's context gives it."""
    ctx: Any = SimpleNamespace(
        config=SimpleNamespace(fold=True, stamp=NEW_STAMP),
        link=link,
        view=SimpleNamespace(identity={"power_on_count": power_on}),
        lab=lab,
        record=SimpleNamespace(folder=folder),
        identity=link.identity(),
        journal_dir=None,  # the user's journal folder (the test's own, tests/conftest.py)
        phase=lambda *a, **k: None,
        event=lambda *a, **k: None,
    )
    return WriteBack(ctx)


ESCAPES = {
    "Ctrl-C twice": {20: KeyboardInterrupt(), 21: KeyboardInterrupt()},
    "an exit no write handler takes": {20: SystemExit(1)},
}


@pytest.mark.parametrize("bench", ["can-virtual"], indirect=True)
@pytest.mark.parametrize("case", list(ESCAPES))
def test_an_interrupted_fold_step_never_puts_the_previous_0x2300_on_a_part_folded_set(
    bench, case: str, tmp_path: Path
) -> None:
    block, link, previous, power_on = fresh(bench)
    lab = link.read_coefficients()
    step = _write_back(Interrupts(link, ESCAPES[case]), lab, power_on, tmp_path)
    verdict = Review(go=True, items=[], to_write=NEW)
    with pytest.raises(SessionAborted):
        step.run(verdict, None, previous, None)
    out = step.outcome
    assert out is not None and out.interrupted and out.unverified and not out.rolled_back, out
    assert out.holds_set in (HeldSet.NONE, HeldSet.UNKNOWN), out.message
    stored = block.stored_coefficients().crc32()
    assert stored == lab.as_float32().crc32(), "nothing new is stored"
    held = _held(block)
    assert held[7] == 0 or (held == values(*previous) and block.coefficients().crc32() == stored)
    if case == "an exit no write handler takes":  # the step put it right itself, from the journal's intent
        assert out.holds_set == HeldSet.NONE and block.coefficients().crc32() == stored
        assert check_block(link, strict=True).action == RepairAction.CLEAN
    else:
        _repaired_to_the_stored_set(block, link)
