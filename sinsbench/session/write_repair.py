"""The check a command runs on opening a block, before anything else: the block's write journal
(:mod:`sinsbench.files.write_journal`) is read, and a write that never reached its verified end
(the host killed, the power cut, the cable pulled) is found and put right — rolled forward when
the block reads back the whole new set, the previous 0x2300 put back, or the stored set reloaded
into RAM (0x1011) with 0x2300 not applied — and said (:class:`Repair`, with the RAM set the check
read, :class:`RamSet`, which a countdown's identify takes instead of reading it again). A RAM set
that is neither the stored one nor the one the tool last wrote and verified is said too, and
reloaded from the stored bank when the command is a countdown (``strict``). The protocol is in
docs/reliability.md ("Every write whole or repaired").
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum
from pathlib import Path

import numpy as np

from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.errors import LinkError, VerifyError
from sinsbench.files.write_journal import Intent, Unreadable, Verified, WriteJournal, WriteKind
from sinsbench.session.writeback import (
    APPLY,
    FAILURES,
    ZERO_2300,
    HeldSet,
    _with_new_scale,
    put_back_corrections,
    read_2300,
)


class RepairAction(StrEnum):
    """What the check did."""

    CLEAN = "clean"  # nothing pending; RAM is the stored set or the tool's last verified one
    ROLLED_FORWARD = "rolled-forward"  # the pending write's whole new set is in the block, read back
    ROLLED_BACK = "rolled-back"  # the previous set is in the block (unchanged, or put back), read back
    RELOADED = "reloaded"  # 0x2300 apply = 0, the stored set reloaded into RAM (0x1011), read back
    RESTARTED = "restarted"  # the block restarted since: its stored set, nothing applied, read back
    FOREIGN = "foreign"  # RAM is neither the stored set nor the tool's; said, left as it is
    UNCHECKED = "unchecked"  # the block did not answer the check, and nothing was pending for it
    FAILED = "failed"  # the block could not be put right; the journal keeps the intent


@dataclass(frozen=True)
class RamSet:
    """The block's RAM set (0x2100, 0x2200, REAL32) read whole in the power-up ``power_on`` (0x2400 sub 4)."""

    coefficients: CoefficientSet
    power_on: int


@dataclass(frozen=True, kw_only=True)
class Repair:
    """The check's outcome: ``message`` is for the operator (empty when ``CLEAN``); ``ram``: the
    RAM set as the check left it (read whole; after a reload, read back), None when it was not read."""

    action: RepairAction
    message: str = ""
    kind: WriteKind | None = None
    ram: RamSet | None = None

    @property
    def said(self) -> bool:
        """Whether there is something to tell the operator."""
        return self.action != RepairAction.CLEAN


def _crc(x: int) -> str:
    return f"CRC 0x{int(x):08X}"


def _previous(intent: Intent) -> tuple[Corrections, int, int]:
    p = intent.previous_2300
    return Corrections(np.asarray(p[0:3], float), np.asarray(p[3:6], float)), int(p[6]), int(p[7])


class _Check:
    """One opening of one block: what it holds, read once, and the journal."""

    def __init__(self, link, journal: WriteJournal, ident) -> None:
        self.link, self.journal, self.ident = link, journal, ident
        self.ram = link.read_coefficients().as_float32()
        self.ram_crc = self.ram.crc32()
        self.c2300 = read_2300(link)
        self.stored = int(self.ident.coefficient_crc)
        self.power_on = int(self.ident.power_on_count)

    def verified(self, kind: WriteKind, ram_crc: int, c2300: list[float | int]) -> None:
        self.journal.verified(
            Verified(kind=kind, power_on=self.power_on, ram_crc=ram_crc, stored_crc=self.stored, corrections_2300=c2300)
        )

    def holds(self) -> str:
        return (
            f"the block holds its stored set (revision {self.ident.coefficient_revision}, {_crc(self.stored)}) "
            "and applies no 0x2300 corrections"
        )

    def reload(self, why: str, kind: WriteKind | None) -> Repair:
        """apply = 0 (read back), the stored set into RAM (0x1011, pre-operational), RAM read back
        against the stored CRC."""
        o = self.link.od.objects
        self.link.stop_stream()
        self.link.write(o.corrections, APPLY, 0)
        if int(self.link.read(*o.apply)) != 0:
            raise VerifyError("0x2300 sub 8 does not read back 0")
        self.link.restore()
        ram = self.link.read_coefficients().as_float32()
        stored = int(self.link.read(*o.crc))
        if ram.crc32() != stored:
            raise VerifyError(
                f"after 0x1011 the RAM set ({_crc(ram.crc32())}) is still not the stored set ({_crc(stored)})"
            )
        self.stored, self.ram, self.ram_crc = stored, ram, ram.crc32()
        self.journal.clear()
        return Repair(
            action=RepairAction.RELOADED,
            kind=kind,
            message=f"{why}: 0x2300 apply set to 0 and the stored set reloaded into RAM (0x1011), read back: "
            f"{self.holds()}",
        )


def _settled(
    c: _Check, intent: Intent, action: RepairAction, message: str, c2300: list[float | int], strict: bool
) -> Repair:
    """The pending write settled (its new set in the block, or the set from before): the journal
    cleared when RAM is the stored set; a :class:`Verified` only when the RAM set is one the tool
    made from a set of its own (``intent.ram_own``); else RAM is foreign: said, and reloaded from the
    stored bank when ``strict``."""
    kind = intent.kind
    if c.ram_crc == c.stored:
        c.journal.clear()
    elif intent.ram_own:
        c.verified(kind, c.ram_crc, c2300)
    else:
        why = (
            f"{message}; but the block's RAM set ({_crc(c.ram_crc)}) is neither its stored set ({_crc(c.stored)}) "
            "nor one this tool wrote and verified"
        )
        if strict:
            return c.reload(f"{why}: a countdown never estimates against it", kind)
        c.journal.clear()
        message = f"{why}: a countdown reloads the stored set (0x1011) first"
    return Repair(action=action, kind=kind, message=message)


def _holds_new_ram(ram: CoefficientSet, intent: Intent) -> bool:
    """Whether the RAM set read (REAL32) is the whole one a 0x2300 or S± write leaves: every entry
    as before the write (its CRC-32, ``intent.ram_crc``) but, for the S±, 0x2100 subs 1–6, which
    are the new ones."""
    if intent.kind == WriteKind.CORRECTIONS:
        return ram.crc32() == intent.ram_crc
    if intent.new_scale is None or intent.old_scale is None:
        return False
    if ram.accel_od()[:6] != list(intent.new_scale):
        return False
    return _with_new_scale(ram, tuple(intent.old_scale)).as_float32().crc32() == intent.ram_crc


def _pending(c: _Check, intent: Intent, strict: bool) -> Repair:
    """A write announced and never verified: put it right."""
    what = f"an interrupted {intent.kind} write was found in the write journal ({c.journal.path})"
    kind = intent.kind
    if c.power_on != intent.power_on:
        if c.ram_crc == c.stored and c.c2300[7] == 0:
            c.journal.clear()
            which = ""
            if intent.target_crc is not None:
                which = " (the new one)" if c.stored == intent.target_crc else " (the one stored before the write)"
            return Repair(
                action=RepairAction.RESTARTED,
                kind=kind,
                message=f"{what}; the block restarted since (power-on count {intent.power_on} → {c.power_on}), "
                f"so its RAM came back from its stored set{which}: {c.holds()}, read back; nothing to put right",
            )
        return c.reload(f"{what}; the block restarted since and does not hold its stored set alone", kind)
    if kind in (WriteKind.CORRECTIONS, WriteKind.SCALE):
        if c.c2300 == intent.new_2300 and _holds_new_ram(c.ram, intent):
            done = (
                f"{what}; the block holds the whole new set"
                + (" (S± and 0x2300)" if kind == WriteKind.SCALE else " (0x2300)")
                + ", read back: the write is done"
            )
            return _settled(c, intent, RepairAction.ROLLED_FORWARD, done, c.c2300, strict)
        if c.c2300 == intent.previous_2300 and c.ram_crc == intent.ram_crc:
            before = f"{what}; the block holds the set from before the write, read back: nothing to put right"
            return _settled(c, intent, RepairAction.ROLLED_BACK, before, c.c2300, strict)
        if kind == WriteKind.CORRECTIONS and c.ram_crc == intent.ram_crc:
            out = put_back_corrections(c.link, _previous(intent), intent.power_on, first=what)
            if out.holds_set == HeldSet.OLD:
                return _settled(c, intent, RepairAction.ROLLED_BACK, out.message, list(intent.previous_2300), strict)
        return c.reload(f"{what}; the block holds a mix of the new and the previous set", kind)
    # a store (restore, fold): the block's two banks hold one whole set each; RAM and 0x2300 may be mixed
    if c.stored == intent.target_crc and c.ram_crc == c.stored and c.c2300[7] == 0:
        if c.c2300 != ZERO_2300:
            for sub in range(1, 8):
                c.link.write(c.link.od.objects.corrections, sub, 0)
        c.journal.clear()
        return Repair(
            action=RepairAction.ROLLED_FORWARD,
            kind=kind,
            message=f"{what}; the new set is stored and in RAM, read back: {c.holds()}; the write is done",
        )
    if c.stored == intent.stored_crc and c.ram_crc == intent.ram_crc and c.c2300 == intent.previous_2300:
        before = f"{what}; the block holds the set from before the write, read back: nothing to put right"
        return _settled(c, intent, RepairAction.ROLLED_BACK, before, c.c2300, strict)
    which = "the new set" if c.stored == intent.target_crc else "the set from before the write"
    return c.reload(f"{what}; the block's stored bank holds {which} but RAM or 0x2300 does not match it", kind)


def _checked(c: _Check, rec: Intent | Verified | Unreadable | None, strict: bool) -> Repair:
    """What the journal's record ``rec`` asks of the block ``c`` read (:func:`check_block`)."""
    if isinstance(rec, Intent):
        return _pending(c, rec, strict)
    if isinstance(rec, Unreadable):
        return c.reload(f"the write journal {rec.path} cannot be read ({rec.reason})", None)
    own = isinstance(rec, Verified) and rec.power_on == c.power_on and rec.ram_crc == c.ram_crc
    if c.ram_crc == c.stored or own:
        return Repair(action=RepairAction.CLEAN)
    why = (
        f"the block's RAM set ({_crc(c.ram_crc)}) is neither its stored set ({_crc(c.stored)}) nor one "
        "this tool wrote and verified"
    )
    if strict:
        return c.reload(f"{why}; a countdown never estimates against it", None)
    return Repair(action=RepairAction.FOREIGN, message=f"{why}; a countdown reloads the stored set (0x1011) first")


def check_block(
    link, journal: WriteJournal | None = None, *, strict: bool = False, folder: Path | None = None
) -> Repair:
    """Find and put right what an interrupted write left in the block on ``link`` (module doc);
    ``journal``: the block's (default: its file in ``folder``, else in the user's journal folder).
    ``strict`` (a countdown): a RAM set that is neither the stored one nor the tool's last verified
    one is reloaded from the stored bank too; otherwise it is only said. Never raises for a block
    that cannot be put right: the outcome is ``FAILED`` and says why (the journal keeps the intent).
    A link that fails raises its :class:`LinkError` when a write is pending for the block, and is
    ``UNCHECKED`` when none is (or the block's identity could not be read)."""
    rec = None
    try:
        ident = link.identity()
        journal = journal or WriteJournal.for_block(ident.vendor_id, ident.product_code, ident.serial, folder)
        rec = journal.read()
        c = _Check(link, journal, ident)
        return replace(_checked(c, rec, strict), ram=RamSet(c.ram, c.power_on))
    except LinkError as exc:
        if isinstance(rec, Intent | Unreadable):
            raise  # a write is pending on a block that does not answer: the link's error; the intent stays
        return Repair(  # the command meets the same link on its own first read, and says it its way
            action=RepairAction.UNCHECKED,
            message=f"the write journal could not be checked: the block did not answer ({exc})",
        )
    except FAILURES as exc:
        return Repair(
            action=RepairAction.FAILED,
            message=f"the check of the block's write journal could not finish ({exc}); the journal keeps what it "
            "holds and the next command that opens this block tries again",
        )
