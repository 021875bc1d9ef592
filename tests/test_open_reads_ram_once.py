"""A countdown's opening reads the block's RAM set once: the write journal's check reads it whole
and hands it on, and identify takes it when the block is still in that power-up (counted at the
virtual block, which answers every read of 0x2100 and 0x2200). A block that restarted between the
two reloaded its RAM from the stored bank: identify then reads it again and holds the stored set.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from sinsbench.cli import _parser
from sinsbench.commands.common import OpenedBlock, open_block, profile_from_args, site_from_args
from sinsbench.files.write_journal import Verified, WriteJournal, WriteKind, journal_dir
from sinsbench.session.identify import identify
from sinsbench.session.runner import Session
from sinsbench.session.writeback import wait_for_block
from sinsbench.sim.block import VirtualBlock

from .test_operator_commands import served
from .test_write_journal_repair import f32


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[VirtualBlock, list[str], list[tuple[int, int]]]]:
    """A block served on a pty, the countdown's CLI options for it, and every (index, sub) the
    block is asked for from then on (its own read still answers)."""
    with served("uart") as (block, args):
        reads: list[tuple[int, int]] = []
        real = block.read

        def read(index: int, sub: int) -> Any:
            reads.append((index, sub))
            return real(index, sub)

        monkeypatch.setattr(block, "read", read)
        yield block, ["countdown", *args, "--site", "example-range"], reads


def _opened(argv: list[str]) -> tuple[OpenedBlock, Session]:
    args = _parser("countdown").parse_args(argv)
    profile = profile_from_args(args)
    opened = open_block(args, profile)
    return opened, Session(opened.link, profile, site_from_args(args), opened_ram=opened.ram)


def _whole_set_reads(reads: list[tuple[int, int]]) -> int:
    """How many times the whole RAM set was read: the first entries of 0x2100 and 0x2200, each read
    once a set (identify's layout probe reads only the last sub of each object)."""
    accel, gyro = reads.count((0x2100, 1)), reads.count((0x2200, 1))
    assert accel == gyro, reads
    return accel


def test_a_countdown_s_opening_and_identify_read_the_ram_set_once(counted) -> None:
    block, argv, reads = counted
    opened, session = _opened(argv)
    try:
        identify(session.ctx, opened.info)
    finally:
        opened.link.close()
    assert _whole_set_reads(reads) == 1
    assert session.lab is not None and session.lab.crc32() == block.coefficients().crc32()  # the block's own set


def test_a_block_restarted_after_the_opening_is_read_again_by_identify(counted) -> None:
    block, argv, reads = counted
    with block.lock:  # a RAM set the tool wrote and verified in this power-up: the opening keeps it
        block.accel[0] = f32(block.accel[0] * 1.0001)
    own = block.coefficients().crc32()
    folder = journal_dir()
    WriteJournal.for_block(block.read(0x1018, 1), block.read(0x1018, 2), block.read(0x1018, 4), folder).verified(
        Verified(
            kind=WriteKind.SCALE,
            power_on=block.read(0x2400, 4),
            ram_crc=own,
            stored_crc=block.read(0x2400, 3),
            corrections_2300=[0.0] * 6 + [0, 0],
        )
    )
    reads.clear()
    opened, session = _opened(argv)
    try:
        assert opened.ram is not None and opened.ram.coefficients.crc32() == own
        block.faults.reboot_s = 0.0
        block.power_cut()  # RAM back from the stored bank, before identify
        assert wait_for_block(opened.link, 20.0) is not None
        identify(session.ctx, opened.info)
    finally:
        opened.link.close()
    assert _whole_set_reads(reads) == 2
    stored = block.stored_coefficients().crc32()
    assert session.lab is not None and session.lab.crc32() == stored == block.coefficients().crc32() != own
