"""Every write whole or repaired against a SINS-R1 written from the ICD alone (tests/independent_block):
its two flash banks, 0x1011 and the S± writes as the ICD states them, through sinsbench's own
drivers over a pseudo-terminal and the canopen stack. The host dies at writes of every kind, or the
block loses power mid-store, and the next opening of the block leaves one whole set in force, read
from the block itself.
"""

from __future__ import annotations

import zlib
from pathlib import Path
from struct import pack

import numpy as np
import pytest

from sinsbench.core.coefficients import CoefficientSet
from sinsbench.files.write_journal import Intent, Unreadable, WriteJournal, WriteKind
from sinsbench.session.write_repair import RepairAction, check_block
from sinsbench.session.writeback import restore_coefficients, wait_for_block

from .independent_block import make_block
from .test_independent_block import driver_link, shipped
from .test_write_journal_repair import EARLIER, EARLIER_STAMP, NEW_2300, Dying, HostDied, scaled, values, write_of

LINKS = ["uart", "can"]
STEPS = {
    WriteKind.CORRECTIONS: (1, 2, 8, 9),
    WriteKind.SCALE: (1, 2, 4, 7, 8, 16),
    WriteKind.RESTORE: (1, 2, 52, 53, 60),
    WriteKind.FOLD: (1, 30, 53),
}
"""Where what the block holds differs: apply = 0; the first, a middle and the last value; the
store; the end."""


def crc(values: list[float]) -> int:
    return zlib.crc32(pack(f"<{len(values)}f", *values)) & 0xFFFFFFFF


@pytest.fixture(scope="module", params=LINKS)
def bench(request):
    block = make_block(shipped(seed=3), request.param)
    with driver_link(request.param, block) as lnk:
        yield block, lnk


def _truth(block) -> tuple[int, int, list[float | int]]:
    """(RAM set CRC, stored set CRC, 0x2300) straight from the block."""
    with block.lock:
        return crc(block.ram), int(block.bank_crc[block.active_bank]), [*block.corr, block.stamp, block.apply]


def _fresh(bench):
    block, link = bench
    block.power_cut_after_writes = None
    assert wait_for_block(link, 20.0) is not None
    link.stop_stream()
    link.restore()
    link.write(0x2300, 8, 0)
    for sub, v in enumerate(values(EARLIER, EARLIER_STAMP, 1), start=1):
        link.write(0x2300, sub, v)
    previous = link.read_corrections()
    return block, link, previous, int(link.read(0x2400, 4))


def _other(lab: CoefficientSet) -> CoefficientSet:
    """A set to store that is not ``lab``: its X bias 3 mm/s² up, or down again (the fixture's block
    keeps what the last case stored, so the cases alternate between two sets)."""
    up = lab.accel.bias[0] < 1e-3
    return lab.with_bias(accel_bias=lab.accel.bias + np.array([3e-3 if up else -3e-3, 0, 0])).as_float32()


@pytest.mark.parametrize(("kind", "k"), [(kind, k) for kind, ks in STEPS.items() for k in ks])
def test_a_host_killed_mid_write_on_the_independent_block_is_repaired(bench, kind, k, tmp_path: Path) -> None:
    block, link, previous, power_on = _fresh(bench)
    lab = link.read_coefficients().as_float32()
    old_ram, old_stored, old_2300 = _truth(block)
    journal = WriteJournal(tmp_path / "j.json")
    dying = Dying(link, k)
    try:
        write_of(kind, dying, lab, _other(lab), previous, power_on, journal, tmp_path)
    except HostDied:
        pass
    assert dying.dead and isinstance(journal.read(), Intent)
    repair = check_block(link, journal)
    assert repair.said and repair.action != RepairAction.FAILED, repair.message
    ram, stored, held = _truth(block)
    whole = (
        (ram == old_ram and stored == old_stored and held == old_2300)  # the previous set, unchanged or put back
        or (ram == stored and held[7] == 0)  # the stored set (new or previous), nothing applied
        or (kind == WriteKind.CORRECTIONS and ram == old_ram and held == NEW_2300)  # rolled forward
        or (kind == WriteKind.SCALE and ram == scaled(lab).crc32() and held == NEW_2300)
    )
    assert whole, (repair.message, held, ram, stored)
    assert not isinstance(journal.read(), Intent | Unreadable)
    assert check_block(link, journal).action == RepairAction.CLEAN


@pytest.mark.parametrize("k", [pytest.param(2, marks=pytest.mark.slow), pytest.param(40, marks=pytest.mark.slow), 53])
def test_a_power_cut_mid_store_leaves_one_bank_and_the_next_opening_says_so(bench, k: int, tmp_path: Path) -> None:
    """The block loses power right after the restore's k-th write (53: the store, cut before the
    bank switch): it comes back with one whole stored set in RAM and 0x2300 zero; the journal's
    intent is found and closed, and said."""
    block, link, previous, power_on = _fresh(bench)
    lab = link.read_coefficients().as_float32()
    old_stored = _truth(block)[1]
    journal = WriteJournal(tmp_path / "j.json")
    block.power_cut_index = None  # every write counts
    block.counted_writes = 0
    block.power_cut_after_writes = k
    out = restore_coefficients(link, _other(lab), lab, power_on, 5.0, previous, journal)
    block.power_cut_index = 0x2300
    assert block.power_cycles >= 1 and not out.ok, out.message
    ram, stored, held = _truth(block)
    assert ram == stored == old_stored and held[7] == 0  # the interrupted store switched no bank
    repair = check_block(link, journal)
    assert repair.action in (RepairAction.RESTARTED, RepairAction.CLEAN), repair.message
    assert not isinstance(journal.read(), Intent | Unreadable)
