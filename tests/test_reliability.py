"""Power cuts at every step of the write-back and of the --fold store: afterwards the block holds
the complete old set or the complete new one, read back, and the session's record says which."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.coefficients import CoefficientSet
from sinsbench.sim.scenarios import load_scenario

from .conftest import short_window_for_lost_replies
from .test_session import SHORT, ZERO, run


def cut_at(phase: str, after_writes: int | None, during_store: bool = False):
    """An on_event hook that arms the block's power cut when ``phase`` starts."""
    box = {}

    def hook(ev):
        if ev.get("event") == "phase" and ev.get("phase") == phase:
            blk = box["block"]
            blk.faults.reboot_s = 0.3
            blk.faults.power_cut_after_writes = after_writes
            blk.faults.cut_during_store = during_store

    return box, hook


def run_with_cut(kind, tmp_path, phase, after, during_store=False, config=SHORT):
    box, hook = cut_at(phase, after, during_store)

    def short_for_the_cut(link):  # the cut write's reply dies: its try waits 50 ms, not the 2 s window
        short_window_for_lost_replies(link, box["block"])
        return link

    return run(
        kind,
        tmp_path,
        config=config,
        on_event=hook,
        prepare=lambda b: box.__setitem__("block", b),
        wrap=short_for_the_cut,
        short_settle=True,  # the cut is in the write or the fold: ~5 s of settle, not 20 s
    )


# A whole session per case: the session's part (its status, result and record after a cut in the
# write) is the same at every step, and the write-back's own safety at every step of all nine is
# test_writeback_safety's matrix. Here the steps where the write-back does something else: apply
# = 0 (1), the first value (2), a value 0.0 that reads back as sent after the restart (3), the
# stamp (8) and apply = 1 (9).
@pytest.mark.slow
@pytest.mark.parametrize("after", [1, 2, 3, 8, 9])
def test_a_power_cut_after_each_write_back_step_leaves_the_old_set(after: int, tmp_path: Path) -> None:
    result, block, folder, (held, apply) = run_with_cut("uart-pty", tmp_path, "write", after)
    assert block.power_on_counter == 2  # the cut happened
    assert result["status"] == "link-error"
    assert result["written"]["block_holds_set"] == "old" and not result["written"]["verified"]
    assert held == ZERO and apply == 0  # 0x2300 is volatile: the rebooted block applies nothing
    rec = json.loads((folder / "result.json").read_text())
    assert rec["written"]["block_holds_set"] == "old"


@pytest.mark.slow
@pytest.mark.parametrize("after", [1, 9])
def test_the_same_on_canopen(after: int, tmp_path: Path) -> None:
    result, block, _, (held, apply) = run_with_cut("can-virtual", tmp_path, "write", after)
    assert block.power_on_counter == 2
    assert result["written"]["block_holds_set"] == "old" and held == ZERO and apply == 0


def _sets():
    lab = load_scenario("quiet").spec.lab.as_float32()
    return lab


@pytest.mark.slow
@pytest.mark.parametrize(
    ("after", "during_store"),
    # the writes at the fold's phase boundaries (apply = 0, the coefficients, the store, the zeroing
    # of 0x2300) and a cut inside the store; 30, an interior coefficient write, was the same code
    # path as its neighbours (test_writeback_safety's fold matrix cuts the interior too)
    [(1, False), (2, False), (52, False), (53, False), (54, False), (61, False), (None, True)],
)
def test_a_power_cut_at_each_fold_step_leaves_one_complete_set(after, during_store, tmp_path: Path) -> None:
    cfg = replace(SHORT, fold=True)
    result, block, folder, (held, apply) = run_with_cut("uart-pty", tmp_path, "fold", after, during_store, cfg)
    assert block.power_on_counter == 2
    lab = _sets()
    c = result["corrections"]
    folded = CoefficientSet(
        replace(lab.accel, bias=lab.accel.bias + np.asarray(c["f_b"]["to_write_m_s2"])),
        replace(lab.gyro, bias=lab.gyro.bias + np.asarray(c["g_b"]["to_write_rad_s"])),
        lab.F,
    )
    folded = folded.as_float32()
    stored, ram = block.stored_coefficients(), block.coefficients()
    which = result["written"]["block_holds_set"]
    assert which in ("old", "new"), result["message"]
    expect = folded if which == "new" else lab
    assert stored.accel_od() == expect.accel_od() and stored.gyro_od() == expect.gyro_od()
    assert ram.accel_od() == stored.accel_od() and ram.gyro_od() == stored.gyro_od()  # RAM is the stored set
    assert block.read(0x2400, 3) == stored.crc32()
    if which == "new":
        assert held == ZERO and apply == 0  # nothing applied twice
    assert json.loads((folder / "result.json").read_text())["written"]["block_holds_set"] == which
