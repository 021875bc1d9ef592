"""A pending write is rolled forward only when the block holds the whole set its intent names:
0x2300 (and the S±) new and every other RAM entry as it was before the write, read back from the
virtual block. A block that holds the new 0x2300 (and S±) but one other entry changed (an entry the
write never touched) holds a mixed set: the next opening reloads the stored set with nothing
applied, and never records the mixed RAM set as one the tool verified.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from sinsbench.files.write_journal import Intent, Verified, WriteJournal, WriteKind
from sinsbench.session.write_repair import RepairAction, check_block

from .conftest import open_link
from .test_write_journal_repair import NEW_2300, WRITES, Dying, HostDied, f32, fresh, scaled, write_of


@pytest.fixture(scope="module", params=["uart-pty", "can-virtual"])
def bench(request):
    with open_link(request.param, start=False, speed=1.0, retries=1) as (block, _server, link):
        yield block, link


def _written_whole_then_killed(bench, kind: WriteKind, folder: Path) -> WriteJournal:
    """Every write of ``kind`` lands and the host dies on the last one, before the journal hears of
    it: the intent is still pending for a block that holds the whole new set."""
    block, link, previous, power_on = fresh(bench)
    lab = block.coefficients().as_float32()
    journal = WriteJournal(folder / "j.json")
    dying = Dying(link, WRITES[kind])
    with pytest.raises(HostDied):
        write_of(kind, dying, lab, lab, previous, power_on, journal, folder)
    assert isinstance(journal.read(), Intent)
    with block.lock:
        assert [*block.prelaunch, block.stamp, block.apply] == NEW_2300
    want = lab if kind == WriteKind.CORRECTIONS else scaled(lab)
    assert block.coefficients().as_float32().crc32() == want.crc32()  # the whole new set, as the intent names it
    return journal


@pytest.mark.parametrize(
    ("kind", "index", "sub"),
    [
        (WriteKind.CORRECTIONS, 0x2200, 8),  # the Y gyro's bias
        (WriteKind.SCALE, 0x2100, 7),  # the X accelerometer's bias (the S± are subs 1-6)
        (WriteKind.SCALE, 0x2200, 30),  # the last entry of the set, F ZZ
    ],
    ids=["0x2300-gyro-bias-Y", "scale-accel-bias-X", "scale-F-ZZ"],
)
def test_a_mixed_ram_set_behind_a_whole_new_0x2300_is_reloaded_not_rolled_forward(
    bench, kind: WriteKind, index: int, sub: int, tmp_path: Path
) -> None:
    block, link = bench
    journal = _written_whole_then_killed(bench, kind, tmp_path)
    stored = block.stored_coefficients().as_float32().crc32()
    with block.lock:  # one entry the write never touched is not what it was
        triad = block.accel if index == 0x2100 else block.gyro
        triad[sub - 1] = f32(triad[sub - 1] + 1e-4)
    mixed = block.coefficients().as_float32().crc32()
    assert mixed != stored

    repair = check_block(link, journal)
    assert repair.action == RepairAction.RELOADED and repair.kind == kind, repair.message
    assert block.coefficients().as_float32().crc32() == stored and block.apply == 0
    rec = journal.read()
    assert not (isinstance(rec, Verified) and rec.ram_crc == mixed), "a mixed set recorded as the tool's"
    assert check_block(link, journal, strict=True).action == RepairAction.CLEAN
