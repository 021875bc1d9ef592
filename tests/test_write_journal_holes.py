"""The write journal's rule at its edges, on the virtual block over a python-can virtual bus: a
write begins only in the power-up its previous 0x2300 was read in (a restart just before it, or
while ``coeffs restore`` waits at its prompt, writes nothing); a write put back to a RAM set nobody
wrote never records that set as the tool's (a countdown then reloads the stored set); a countdown
does not start when the link lets it not check a pending write.
"""

from __future__ import annotations

import io
import sys
from pathlib import Path

import pytest

from sinsbench.cli import main
from sinsbench.commands.common import check_writes
from sinsbench.errors import EXIT_LINK, LinkError
from sinsbench.files.write_journal import Intent, Verified, WriteJournal
from sinsbench.protocol.abort import ParameterError
from sinsbench.session.write_repair import RepairAction, check_block
from sinsbench.session.writeback import (
    HeldSet,
    ScaleWrite,
    WriteCause,
    restore_coefficients,
    wait_for_block,
    write_corrections,
)
from sinsbench.sim.block import VirtualBlock

from .conftest import open_link
from .test_write_journal_repair import (
    NEW,
    NEW_STAMP,
    Dying,
    HostDied,
    _backup_and_edit,
    _other_set,
    _pending_mixed_scale,
    f32,
    fresh,
    scaled,
    values,
)


@pytest.fixture(scope="module")
def can_bench():
    with open_link("can-virtual", start=False, speed=1.0, retries=1) as (block, _server, link):
        yield block, link


def _held(block: VirtualBlock) -> list[float | int]:
    with block.lock:
        return [*block.prelaunch, block.stamp, block.apply]


def _make_foreign(block: VirtualBlock) -> int:
    """RAM S+ X 100 ppm up, written by nobody; the foreign RAM set's CRC."""
    with block.lock:
        block.accel[0] = f32(block.accel[0] * 1.0001)
    return block.coefficients().as_float32().crc32()


class RefusedOnce:
    """The host's link whose first write the block refuses (0x08000022, as a block gone operational)."""

    def __init__(self, link) -> None:
        self._link, self.n = link, 0

    def __getattr__(self, name):
        return getattr(self._link, name)

    def write(self, index, sub, value) -> None:
        self.n += 1
        if self.n == 1:
            raise ParameterError(0x08000022, index, sub, "refused")
        self._link.write(index, sub, value)


# --- a write begins only in the power-up its previous 0x2300 was read in --------------------------
def test_a_restart_just_before_the_write_writes_nothing_and_leaves_nothing_to_put_back(can_bench, tmp_path) -> None:
    block, link, previous, start = fresh(can_bench)
    journal = WriteJournal(tmp_path / "j.json")
    block.power_cut()  # after the session's restart check, before the write reads the identity
    assert wait_for_block(link, 20.0) not in (None, start)
    assert _held(block)[7] == 0  # the new power-up applies nothing
    out = write_corrections(link, NEW, NEW_STAMP, previous, start, 0.5, journal=journal)
    assert not out.ok and not out.rolled_back
    assert out.cause == WriteCause.RESTARTED and out.holds_set == HeldSet.NONE
    assert not isinstance(journal.read(), Intent)  # nothing announced for a power-up that is gone
    repair = check_block(link, journal)
    assert repair.action == RepairAction.CLEAN, repair.message
    assert _held(block) == [0.0] * 6 + [0, 0]  # the earlier power-up's corrections never come back
    assert block.coefficients().crc32() == block.stored_coefficients().crc32()


def test_a_restart_while_coeffs_restore_asks_stores_nothing(tmp_path: Path, capsys, monkeypatch) -> None:
    from sinsbench.commands import coeffs

    from .test_operator_commands import served
    from .test_write_journal_repair import EARLIER, EARLIER_STAMP

    with served("can", setup=lambda b: b.preset_corrections(EARLIER, EARLIER_STAMP, 1)) as (block, args):
        edited = _backup_and_edit(args, tmp_path)
        stored, revision = block.stored_coefficients().crc32(), block.read(0x2400, 2)
        cuts: list[int] = []

        def restart_while_reading(_out, _question: str) -> bool:  # the operator reads the diff; power cut
            block.faults.reboot_s = 0.0
            block.power_cut()
            cuts.append(block.read(0x2400, 4))
            return True

        class Terminal(io.StringIO):
            def isatty(self) -> bool:
                return True

        monkeypatch.setattr(coeffs, "_ask", restart_while_reading)
        monkeypatch.setattr(sys, "stdin", Terminal())
        capsys.readouterr()
        assert main(["coeffs", "restore", str(edited), *args]) == EXIT_LINK
        assert cuts  # the prompt was reached
        assert block.stored_coefficients().crc32() == stored and block.read(0x2400, 2) == revision
        assert block.coefficients().crc32() == stored
        assert _held(block) == [0.0] * 6 + [0, 0]  # the restarted block applies nothing


# --- a put-back never records a foreign RAM set as the tool's --------------------------------------
def test_a_refused_restore_over_a_foreign_ram_set_leaves_it_foreign(can_bench, tmp_path) -> None:
    block, link, previous, _start = fresh(can_bench)
    journal = WriteJournal(tmp_path / "j.json")
    foreign = _make_foreign(block)
    assert check_block(link, journal).action == RepairAction.FOREIGN  # what coeffs' opening says
    cs = link.read_coefficients()
    out = restore_coefficients(RefusedOnce(link), _other_set(block), cs, previous=previous, journal=journal)
    assert out.rolled_back and out.holds_set == HeldSet.OLD, out.message
    assert block.coefficients().as_float32().crc32() == foreign  # put back as it was
    rec = journal.read()
    assert not (isinstance(rec, Verified) and rec.ram_crc == foreign), rec
    repair = check_block(link, journal, strict=True)  # a countdown's opening
    assert repair.action == RepairAction.RELOADED, repair.message
    assert block.coefficients().crc32() == block.stored_coefficients().crc32() and block.apply == 0


def test_an_interrupted_write_over_a_foreign_ram_set_is_not_made_the_tools(can_bench, tmp_path) -> None:
    block, link, previous, start = fresh(can_bench)
    journal = WriteJournal(tmp_path / "j.json")
    foreign = _make_foreign(block)
    dying = Dying(link, 1)  # the host dies after 0x2300 apply = 0
    with pytest.raises(HostDied):
        write_corrections(dying, NEW, NEW_STAMP, previous, start, 0.5, journal=journal)
    repair = check_block(link, journal)  # a command that is not a countdown puts 0x2300 back
    assert repair.action == RepairAction.ROLLED_BACK, repair.message
    assert _held(block) == values(*previous) and block.coefficients().as_float32().crc32() == foreign
    repair = check_block(link, journal, strict=True)  # a countdown's opening after it
    assert repair.action == RepairAction.RELOADED, repair.message
    assert block.coefficients().crc32() == block.stored_coefficients().crc32() and block.apply == 0


def test_a_refused_write_over_the_tools_own_ram_set_keeps_it_the_tools(can_bench, tmp_path) -> None:
    block, link, previous, start = fresh(can_bench)
    journal = WriteJournal(tmp_path / "j.json")
    lab = block.coefficients().as_float32()
    out = write_corrections(link, NEW, NEW_STAMP, previous, start, 0.5, ScaleWrite.of(scaled(lab), lab), journal)
    assert out.ok, out.message
    own = block.coefficients().as_float32().crc32()
    assert own == scaled(lab).crc32() != block.stored_coefficients().crc32()
    out = write_corrections(RefusedOnce(link), NEW, NEW_STAMP + 1, link.read_corrections(), start, 0.5, journal=journal)
    assert out.rolled_back and not out.ok, out.message
    rec = journal.read()
    assert isinstance(rec, Verified) and rec.ram_crc == own
    assert check_block(link, journal, strict=True).action == RepairAction.CLEAN
    assert block.coefficients().as_float32().crc32() == own


# --- a countdown does not start on a block whose pending write it could not check ------------------
def test_a_countdown_refuses_a_block_whose_journal_check_the_link_broke(can_bench) -> None:
    from sinsbench.files.write_journal import journal_dir

    block, link, _previous, _start = fresh(can_bench)
    _pending_mixed_scale(block)
    mixed = block.coefficients().crc32()
    block.faults.drop_replies = 2  # the check's first identity read fails after its retry
    with pytest.raises(LinkError) as err:
        check_writes(link, strict=True)
    assert err.value.exit_code == EXIT_LINK
    journal = WriteJournal.for_block(block.read(0x1018, 1), block.read(0x1018, 2), block.read(0x1018, 4), journal_dir())
    assert isinstance(journal.read(), Intent)  # the pending write is still known
    assert block.coefficients().crc32() == mixed  # and nothing estimated or written against it
    block.faults.drop_replies = 0
    done = check_writes(link, strict=True)  # the next opening puts it right
    assert done is not None and done["action"] == str(RepairAction.RELOADED)
    assert block.coefficients().crc32() == block.stored_coefficients().crc32()
