"""Every write into the block whole or repaired: the host dies at every write of every write kind
(0x2300, the S± with 0x2300, a restore, a fold), on UART and CANopen, and the next opening of the
block finds the journal's intent and leaves one whole set in force, read from the virtual block
itself (the truth); a real ``kill -9`` of ``coeffs restore`` followed by ``sinsbench status``; a
restore with an earlier set applied; the journal file itself.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.cli import main
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.files.write_journal import Intent, Unreadable, Verified, WriteJournal, WriteKind
from sinsbench.session.write_repair import RepairAction, check_block
from sinsbench.session.writeback import (
    HeldSet,
    ScaleWrite,
    WriteCause,
    fold_corrections,
    restore_coefficients,
    wait_for_block,
    write_corrections,
)
from sinsbench.sim.block import Faults, VirtualBlock
from sinsbench.sim.scenarios import load_scenario

from .conftest import generous_profile, open_link

KINDS = ["uart-pty", "can-virtual"]
EARLIER = Corrections(np.array([2.0e-4, -1.0e-4, 3.0e-4]), np.array([3.0e-6, -2.0e-6, 1.0e-6]))  # m/s², rad/s
EARLIER_STAMP = 1_780_000_100
NEW = Corrections(np.array([5.0e-4, 0.0, 0.0]), np.array([4.0e-6, -5.0e-6, 6.0e-6]))
NEW_STAMP = 1_780_000_200
WRITES = {WriteKind.CORRECTIONS: 9, WriteKind.SCALE: 16, WriteKind.RESTORE: 60, WriteKind.FOLD: 60}
"""Writes each kind sends when nothing fails: 0x2300 apply = 0, subs 1–7, apply = 1; apply = 0, six
S±, then 0x2300's nine; apply = 0, the 51 coefficients, the store, 0x2300 subs 1–7 zeroed."""


def f32(x: float) -> float:
    return float(np.float32(x))


def values(c: Corrections, stamp: int, apply: int) -> list[float | int]:
    return [*(f32(v) for v in c.f_b), *(f32(v) for v in c.g_b), stamp, apply]


NEW_2300 = values(NEW, NEW_STAMP, 1)


class HostDied(BaseException):
    """The host's process ends here: nothing it would still send reaches the block."""


class CountedWrites:
    """The host's link whose every write (0x1010 store and 0x1011 restore count as writes) goes
    through :meth:`_counted`, where a subclass decides what becomes of it; the rest is the link's."""

    def __init__(self, link) -> None:
        self._link = link

    def __getattr__(self, name):
        return getattr(self._link, name)

    def _counted(self, fn, *args) -> None:
        fn(*args)

    def write(self, index, sub, value) -> None:
        self._counted(self._link.write, index, sub, value)

    def store(self) -> None:
        self._counted(self._link.store)

    def restore(self) -> None:
        self._counted(self._link.restore)


class Dying(CountedWrites):
    """The host's link, dead from its k-th write on (that write reaches the block): every call
    after it raises :class:`HostDied`, which no ``except`` of the write-back takes for a failure
    it can recover from."""

    def __init__(self, link, k: int) -> None:
        super().__init__(link)
        self._k, self.n, self.dead = k, 0, False

    def __getattr__(self, name):
        if self.dead:
            raise HostDied
        return getattr(self._link, name)

    def _counted(self, fn, *args) -> None:
        if self.dead:
            raise HostDied
        fn(*args)
        self.n += 1
        if self.n == self._k:
            self.dead = True
            raise HostDied

    def read(self, index, sub=0):
        if self.dead:
            raise HostDied
        return self._link.read(index, sub)


@pytest.fixture(scope="module", params=KINDS)
def bench(request):
    with open_link(request.param, start=False, speed=1.0, retries=1) as (block, _server, link):
        yield block, link


def _shipped(block: VirtualBlock) -> CoefficientSet:
    return block.spec.lab.as_float32()


def fresh(bench) -> tuple[VirtualBlock, object, tuple[Corrections, int, int], int]:
    """The block lit and pre-operational, RAM its stored set, an earlier session's 0x2300 applied;
    (block, link, 0x2300 as read, power-on count)."""
    block, link = bench
    block.faults = Faults()
    assert wait_for_block(link, 20.0) is not None
    link.stop_stream()
    link.restore()
    block.preset_corrections(EARLIER, EARLIER_STAMP, 1)
    return block, link, link.read_corrections(), int(link.read(0x2400, 4))


def scaled(cs: CoefficientSet) -> CoefficientSet:
    """``cs`` with its accelerometers' S± 150 ppm larger (REAL32)."""
    accel = replace(cs.accel, scale_pos=cs.accel.scale_pos * 1.00015, scale_neg=cs.accel.scale_neg * 1.00015)
    return CoefficientSet(accel, cs.gyro, cs.F).as_float32()


def _other_set(block: VirtualBlock) -> CoefficientSet:
    """A set to store that differs from what the block stores now (biases 0.3 mg and 2 °/h apart)."""
    now = block.stored_coefficients()
    shipped = _shipped(block)
    if now.crc32() != shipped.crc32():
        return shipped
    return shipped.with_bias(
        accel_bias=shipped.accel.bias + np.array([3e-3, 0, 0]), gyro_bias=shipped.gyro.bias + np.array([0, 1e-5, 0])
    ).as_float32()


def write_of(
    kind: WriteKind,
    link,
    lab: CoefficientSet,
    other: CoefficientSet,
    previous,
    power_on: int,
    journal: WriteJournal,
    folder: Path,
) -> None:
    """Run one write of ``kind`` on a block whose RAM holds ``lab``: a new 0x2300; with S± 150 ppm
    up; ``other`` stored; NEW folded into ``lab``."""
    if kind == WriteKind.CORRECTIONS:
        write_corrections(link, NEW, NEW_STAMP, previous, power_on, 0.5, journal=journal)
    elif kind == WriteKind.SCALE:
        scale = ScaleWrite.of(scaled(lab), lab)
        write_corrections(link, NEW, NEW_STAMP, previous, power_on, 0.5, scale, journal=journal)
    elif kind == WriteKind.RESTORE:
        restore_coefficients(link, other, lab, power_on, 0.5, previous=previous, journal=journal)
    else:
        fold_corrections(link, lab, NEW, folder / "backup.toml", previous, power_on, 0.5, journal=journal)


def killed_then_reopened(bench, kind: WriteKind, k: int, folder: Path) -> None:
    """The host dies at the k-th write of ``kind``; the next opening of the block (the check every
    command runs) puts it right; then the block holds one whole set, read from the block."""
    block, link, previous, power_on = fresh(bench)
    old_ram, old_stored = block.coefficients().as_float32(), block.stored_coefficients().as_float32()
    old_2300 = values(*previous)
    journal = WriteJournal(folder / f"{kind}-{k}.json")
    dying = Dying(link, k)
    try:
        write_of(kind, dying, old_ram, _other_set(block), previous, power_on, journal, folder)
    except HostDied:
        pass
    assert dying.dead, f"the {kind} write sent {dying.n} writes, fewer than {k}"
    assert isinstance(journal.read(), Intent), "the intent must survive the host"

    repair = check_block(link, journal)
    assert repair.action != RepairAction.FAILED, repair.message
    assert repair.said and repair.kind == kind, repair
    ram, stored = block.coefficients().as_float32(), block.stored_coefficients().as_float32()
    with block.lock:
        held = [*block.prelaunch, block.stamp, block.apply]
    target_ram = scaled(old_ram) if kind == WriteKind.SCALE else None
    whole = {
        "previous": ram.crc32() == old_ram.crc32() and held == old_2300 and stored.crc32() == old_stored.crc32(),
        "stored, nothing applied": ram.crc32() == stored.crc32() and held[7] == 0,
        "new 0x2300": kind == WriteKind.CORRECTIONS and ram.crc32() == old_ram.crc32() and held == NEW_2300,
        "new S± and 0x2300": target_ram is not None and ram.crc32() == target_ram.crc32() and held[7] == 1,
    }
    assert any(whole.values()), (repair.message, held, ram.crc32(), stored.crc32())
    if kind == WriteKind.SCALE and held[7] == 1:  # applied: only with the S± they were estimated for
        assert ram.crc32() in (old_ram.crc32(), target_ram.crc32())
        assert (ram.crc32() == target_ram.crc32()) == (held[6] == NEW_STAMP)
    if kind in (WriteKind.RESTORE, WriteKind.FOLD) and held[7] == 1:  # an applied 0x2300 only on its own set
        assert held == old_2300 and ram.crc32() == old_ram.crc32() == stored.crc32()
    assert not isinstance(journal.read(), Intent | Unreadable), "the journal must not keep a repaired intent"
    assert check_block(link, journal).action == RepairAction.CLEAN  # the next opening finds nothing to do


FAST_STEPS = {
    WriteKind.CORRECTIONS: range(1, 10),
    WriteKind.SCALE: range(1, 17),
    WriteKind.RESTORE: (1, 2, 30, 52, 53, 54, 60),
    WriteKind.FOLD: (1, 2, 52, 53, 60),
}
"""Every write of 0x2300 and of the S±; for a store, the writes where what the block holds
differs: apply = 0, the first, a middle and the last coefficient, the store, the first and last
zeroing of 0x2300."""


def _cases(slow: bool):
    for kind, steps in FAST_STEPS.items():
        every = range(1, WRITES[kind] + 1)
        for k in every if slow else steps:
            if slow and k in steps:
                continue
            yield pytest.param(kind, k, id=f"{kind}-{k}")


@pytest.mark.parametrize(("kind", "k"), list(_cases(slow=False)))
@pytest.mark.parametrize("bench", KINDS, indirect=True)
def test_a_host_killed_at_a_write_is_repaired_by_the_next_opening(bench, kind: WriteKind, k: int, tmp_path) -> None:
    killed_then_reopened(bench, kind, k, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "k"), list(_cases(slow=True)))
@pytest.mark.parametrize("bench", KINDS, indirect=True)
def test_a_host_killed_at_every_other_store_write_is_repaired(bench, kind: WriteKind, k: int, tmp_path) -> None:
    killed_then_reopened(bench, kind, k, tmp_path)


@pytest.mark.parametrize("bench", ["can-virtual"], indirect=True)
def test_a_write_that_finished_leaves_a_verified_record_and_a_clean_opening(bench, tmp_path) -> None:
    block, link, previous, power_on = fresh(bench)
    lab = block.coefficients().as_float32()
    journal = WriteJournal(tmp_path / "j.json")
    out = write_corrections(
        link, NEW, NEW_STAMP, previous, power_on, 0.5, ScaleWrite.of(scaled(lab), lab), journal=journal
    )
    assert out.ok and out.holds_set == HeldSet.NEW, out.message
    rec = journal.read()
    assert isinstance(rec, Verified) and rec.ram_crc == scaled(lab).crc32() == block.coefficients().crc32()
    # RAM is not the stored set, but it is the one the tool wrote and verified: a countdown may use it
    assert check_block(link, journal, strict=True).action == RepairAction.CLEAN
    # a RAM set nobody wrote: said; a countdown (strict) reloads the stored set first
    with block.lock:
        block.accel[0] = f32(block.accel[0] * 1.0001)
    said = check_block(link, journal)
    assert said.action == RepairAction.FOREIGN and block.coefficients().crc32() != block.stored_coefficients().crc32()
    done = check_block(link, journal, strict=True)
    assert done.action == RepairAction.RELOADED, done.message
    assert block.coefficients().crc32() == block.stored_coefficients().crc32() and block.apply == 0


@pytest.mark.parametrize("bench", ["can-virtual"], indirect=True)
def test_an_unreadable_journal_is_repaired_as_an_unknown_write(bench, tmp_path) -> None:
    block, link, _previous, _power_on = fresh(bench)
    journal = WriteJournal(tmp_path / "j.json")
    journal.path.write_text('{"format": 1, "state": "pend')  # cut short by hand
    assert isinstance(journal.read(), Unreadable)
    out = check_block(link, journal)
    assert out.action == RepairAction.RELOADED and block.apply == 0, out.message
    assert journal.read() is None


def test_the_journal_survives_as_whole_records(tmp_path: Path) -> None:
    j = WriteJournal.for_block(0x4D2, 0x101, 77, tmp_path)
    assert j.read() is None and j.path.name == "block-000004d2-00000101-77.json"
    intent = Intent(
        kind=WriteKind.SCALE,
        power_on=3,
        stored_crc=1,
        stored_revision=2,
        ram_crc=1,
        previous_2300=[0.0] * 6 + [0, 0],
        new_2300=[1e-4] * 6 + [5, 1],
        new_scale=[1.0001] * 6,
        old_scale=[1.0] * 6,
    )
    j.begin(intent)
    assert j.read() == intent
    assert json.loads(j.path.read_text())["state"] == "pending"
    j.verified(Verified(kind=WriteKind.SCALE, power_on=3, ram_crc=9, stored_crc=1, corrections_2300=[0] * 8))
    back = j.read()
    assert isinstance(back, Verified) and back.ram_crc == 9
    assert [p.name for p in tmp_path.iterdir()] == [j.path.name]  # no temporary file left beside it
    j.clear()
    assert j.read() is None


# --- the real thing: kill -9 of a command, then the next command ---------------------------------
def _backup_and_edit(args: list[str], tmp_path: Path) -> Path:
    backup = tmp_path / "b.toml"
    assert main(["coeffs", "backup", str(backup), *args]) == 0
    text = backup.read_text()
    cs = CoefficientSet.from_od(*_od(text))
    new = cs.with_bias(accel_bias=cs.accel.bias + np.array([3e-3, 0, 0]))
    edited = tmp_path / "new.toml"
    edited.write_text(new.to_toml() + text[text.index("\n[backup]") :])
    return edited


def _od(text: str) -> tuple[list[float], list[float]]:
    from sinsbench.files.coefficient_file import coefficients_from_toml

    cs = coefficients_from_toml(text)
    return cs.accel_od(), cs.gyro_od()


@pytest.mark.parametrize("k", [1, 30, 53])
def test_kill_9_in_coeffs_restore_then_status_puts_the_block_right(k: int, tmp_path: Path, capsys) -> None:
    """``coeffs restore --yes`` in its own process against a block on loopback TCP with an earlier
    0x2300 applied; the block SIGKILLs the host right after accepting the restore's k-th write (1:
    apply = 0; 30: half the coefficients; 53: the store). Then ``sinsbench status``, the next
    command, finds the journal's intent and says what it did; the block holds one whole set."""
    from sinsbench.sim.uart_server import UartBlockServer

    block = VirtualBlock(load_scenario("quiet").spec, 4, link="uart", serial=5)
    block.preset_corrections(EARLIER, EARLIER_STAMP, 1)
    box: dict = {}
    with UartBlockServer.tcp(block, speed=None) as server:
        args = ["--profile", generous_profile(tmp_path), "--link", "uart", "--port", server.url]
        edited = _backup_and_edit(args, tmp_path)
        before = block.stored_coefficients().crc32()
        # the restore's writes come after its stop of the stream (0x2001 = 0)
        block.faults.after_write.append(
            (1, lambda b: b.faults.after_write.append((k, lambda _b: os.kill(box["pid"], signal.SIGKILL))))
        )
        proc = subprocess.Popen(
            [sys.executable, "-m", "sinsbench.cli", "coeffs", "restore", str(edited), "--yes", *args],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        box["pid"] = proc.pid
        assert proc.wait(120) == -signal.SIGKILL
        capsys.readouterr()
        assert main(["status", *args]) == 0
        err = capsys.readouterr().err
    assert "interrupted restore write" in err, err
    ram, stored = block.coefficients().as_float32(), block.stored_coefficients().as_float32()
    assert ram.crc32() == stored.crc32() and block.apply == 0  # one whole set in force, no stale 0x2300
    assert stored.crc32() != before if k == 53 else stored.crc32() == before


@pytest.mark.parametrize("kind", ["uart", "canopen"])
def test_restore_with_an_earlier_set_applied_clears_it_and_says_so(kind: str, tmp_path: Path, capsys) -> None:
    from .test_operator_commands import served

    with served(
        "uart" if kind == "uart" else "can", setup=lambda b: b.preset_corrections(EARLIER, EARLIER_STAMP, 1)
    ) as (block, args):
        edited = _backup_and_edit(args, tmp_path)
        capsys.readouterr()
        assert main(["coeffs", "restore", str(edited), "--yes", *args]) == 0
        out = capsys.readouterr().out
        assert "0x2300 is applied (sub 8 = 1)" in out and "0x2300 cleared" in out
        with block.lock:
            held = [*block.prelaunch, block.stamp, block.apply]
        assert held == [0.0] * 6 + [0, 0]
        assert block.coefficients().crc32() == block.stored_coefficients().crc32() == block.read(0x2400, 3)


def test_a_refused_write_on_a_healthy_link_is_rolled_back_with_exit_10(tmp_path: Path, capsys) -> None:
    """The block refuses a coefficient of a restore (it went operational: 0x08000022): the previous
    set stays stored, RAM reloaded from it, the earlier 0x2300 put back; rolled-back, exit 10, not 4."""
    from .test_operator_commands import served

    with served("uart", setup=lambda b: b.preset_corrections(EARLIER, EARLIER_STAMP, 1)) as (block, args):
        edited = _backup_and_edit(args, tmp_path)
        before = block.stored_coefficients().crc32()

        def streaming(b: VirtualBlock) -> None:  # from here 0x2100 is refused (0x08000022)
            b.operational = True

        block.faults.after_write.append((4, streaming))  # the stream stop, apply = 0, two coefficients
        capsys.readouterr()
        assert main(["coeffs", "restore", str(edited), "--yes", *args]) == 10
        assert block.stored_coefficients().crc32() == before == block.coefficients().crc32()
        assert block.apply == 1 and block.stamp == EARLIER_STAMP


# --- every command that opens a block checks it first -------------------------------------------
def _pending_mixed_scale(block: VirtualBlock) -> None:
    """What a host killed in the middle of the S± leaves: S+ X new in RAM, the rest old, an earlier
    0x2300 applied, and the journal's intent (the block is pre-operational for 0x2100)."""
    from sinsbench.files.write_journal import journal_dir

    journal = WriteJournal.for_block(block.read(0x1018, 1), block.read(0x1018, 2), block.read(0x1018, 4), journal_dir())
    lab = block.coefficients().as_float32()
    new = scaled(lab)
    block.preset_corrections(EARLIER, EARLIER_STAMP, 1)
    journal.begin(
        Intent(
            kind=WriteKind.SCALE,
            power_on=block.read(0x2400, 4),
            stored_crc=block.read(0x2400, 3),
            stored_revision=block.read(0x2400, 2),
            ram_crc=lab.crc32(),
            previous_2300=values(EARLIER, EARLIER_STAMP, 1),
            new_2300=NEW_2300,
            new_scale=[*new.accel.scale_pos, *new.accel.scale_neg],
            old_scale=[*lab.accel.scale_pos, *lab.accel.scale_neg],
        )
    )
    with block.lock:
        block.accel[0] = f32(new.accel.scale_pos[0])


@pytest.mark.parametrize(
    "command",
    [["status"], ["coeffs", "read"], ["monitor", "--seconds", "0.5"]],
    ids=["status", "coeffs", "monitor"],
)
def test_every_command_that_opens_a_block_repairs_a_pending_write_first(command: list[str], capsys) -> None:
    from .test_operator_commands import served

    with served("uart") as (block, args):
        _pending_mixed_scale(block)
        assert block.coefficients().crc32() != block.stored_coefficients().crc32()
        capsys.readouterr()
        assert main([*command, *args]) == 0
        err = capsys.readouterr().err
        assert "interrupted scale write" in err and "reloaded into RAM (0x1011)" in err, err
        assert block.coefficients().crc32() == block.stored_coefficients().crc32() and block.apply == 0


@pytest.mark.slow
def test_a_countdown_repairs_first_and_estimates_against_the_stored_set(tmp_path: Path, capsys) -> None:
    from .test_operator_commands import served

    with served("uart", speed=None) as (block, args):
        _pending_mixed_scale(block)
        args[1] = generous_profile(tmp_path, short_settle=True)
        short = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]
        capsys.readouterr()
        rc = main(
            ["countdown", *args, "--site", "example-range", "--yes", "--json", "--record", str(tmp_path / "r"), *short]
        )
        captured = capsys.readouterr()
        assert "interrupted scale write" in captured.err
        result = json.loads(captured.out.strip().splitlines()[-1])
        assert rc == 0 and result["status"] == "written", result["message"]
        meta = json.loads((tmp_path / "r" / "meta.json").read_text())
        assert "write_repair" in json.dumps(meta)
        before = (tmp_path / "r" / "coefficients-before.toml").read_text()
        from sinsbench.files.coefficient_file import coefficients_from_toml

        assert coefficients_from_toml(before).as_float32().crc32() == block.stored_coefficients().crc32()


@pytest.mark.parametrize("bench", ["can-virtual"], indirect=True)
def test_a_journal_that_cannot_be_written_stops_the_write_before_the_block_sees_it(bench, tmp_path) -> None:
    block, link, previous, power_on = fresh(bench)
    (tmp_path / "a-file").write_text("")
    journal = WriteJournal(tmp_path / "a-file" / "j.json")  # its folder is a file: mkdir fails
    landed: list[int] = []
    block.faults.after_write.append((1, lambda _b: landed.append(1)))
    out = write_corrections(link, NEW, NEW_STAMP, previous, power_on, 0.5, journal=journal)
    assert not out.ok and not out.rolled_back and out.holds_set == HeldSet.OLD and out.cause == WriteCause.JOURNAL
    assert not landed  # not one write reached the block
    with block.lock:
        assert [*block.prelaunch, block.stamp, block.apply] == values(*previous)
