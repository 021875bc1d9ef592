"""A write announced in the block's write journal (:mod:`sinsbench.files.write_journal`): the
intent made durable before the first write (:func:`announce`), and its verified end
(:meth:`Announced.finish`). The protocol is in docs/reliability.md ("Every write whole or repaired").
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from sinsbench.core.coefficients import CoefficientSet
from sinsbench.errors import FileError, RestartedError
from sinsbench.files.write_journal import Intent, Record, Verified, WriteJournal, WriteKind
from sinsbench.session.write_outcome import HeldSet, WriteOutcome, cause_of


def block_journal(link, folder: Path | None = None) -> WriteJournal:
    """The write journal of the block on ``link`` (by its 0x1018 vendor, product and serial), in
    ``folder`` (default :func:`~sinsbench.files.write_journal.journal_dir`)."""
    ident = link.identity()
    return WriteJournal.for_block(ident.vendor_id, ident.product_code, ident.serial, folder)


@dataclass(frozen=True)
class Announced:
    """A write announced in the journal: the intent, the RAM set the block held before it, and
    the journal's record from before the intent (None: there was none)."""

    journal: WriteJournal
    intent: Intent
    ram: CoefficientSet
    earlier: Record | None = None

    def finish(self, out: WriteOutcome, new_ram_crc: int, new_2300: list[float | int]) -> WriteOutcome:
        """A write that ended with its new set read back gives way to a :class:`Verified` record (a
        store's, or one made on a RAM set of the tool's own: ``intent.ram_own``); one
        put back to the set from before gives way to what the journal said of that set before
        (:meth:`_put_back`); anything else stays pending for the next command."""
        if not (out.ok or out.rolled_back):
            return replace(
                out,
                message=f"{out.message}; the write journal keeps the intent: the next command that "
                "opens this block repairs it",
            )
        try:
            if out.ok and (self.intent.ram_own or self.intent.target_crc is not None):
                self.journal.verified(self._verified(new_ram_crc, new_2300, _stored_crc_after(out, self.intent)))
            elif out.ok:  # written over a RAM set nobody wrote: never recorded as the tool's
                self.journal.clear()
            else:
                self._put_back()
        except FileError as exc:  # the intent stays: the next open finds the whole set and rolls forward
            return replace(out, message=f"{out.message}; {exc}")
        return out

    def _verified(self, ram_crc: int, corr: list[float | int], stored_crc: int) -> Verified:
        i = self.intent
        return Verified(
            kind=i.kind, power_on=i.power_on, ram_crc=ram_crc, stored_crc=int(stored_crc), corrections_2300=list(corr)
        )

    def _put_back(self) -> None:
        """The journal after the block was put back to the set from before the write: none when
        that RAM set was the stored one; a :class:`Verified` only when the tool had verified that
        RAM set in this power-up; an earlier pending intent pending again; else none (a RAM set
        nobody wrote is never recorded as the tool's: the next opening says it, a countdown
        reloads the stored set)."""
        i = self.intent
        if isinstance(self.earlier, Intent):
            self.journal.begin(self.earlier)
        elif i.ram_crc == i.stored_crc:
            self.journal.clear()
        elif i.ram_own:
            self.journal.verified(self._verified(i.ram_crc, i.previous_2300, i.stored_crc))
        else:
            self.journal.clear()


def _stored_crc_after(out: WriteOutcome, intent: Intent) -> int:
    """The stored set's CRC after a verified write: the new one after a store that verified."""
    if out.ok and intent.target_crc is not None:
        return intent.target_crc
    return intent.stored_crc


def announce(
    link,
    journal: WriteJournal | None,
    kind: WriteKind,
    previous_2300: list[float | int],
    *,
    power_on: int | None = None,
    new_2300: list[float | int] | None = None,
    new_scale: list[float] | None = None,
    old_scale: list[float] | None = None,
    target: CoefficientSet | None = None,
) -> Announced:
    """Read what the block holds (identity, RAM set, the journal's record) and make the intent
    durable before any write. ``power_on``: the power-up ``previous_2300`` (and the data the write
    is made of) were read in (None: the one read now); a block in another power-up is refused with
    :class:`RestartedError` before anything is written or announced."""
    ident = link.identity()
    now = int(ident.power_on_count)
    if power_on is not None and now != int(power_on):
        raise RestartedError(int(power_on), now)
    journal = journal or WriteJournal.for_block(ident.vendor_id, ident.product_code, ident.serial)
    earlier = journal.read()
    ram = link.read_coefficients().as_float32()
    ram_crc = ram.crc32()
    stored_crc = int(ident.coefficient_crc)
    own = ram_crc == stored_crc or (
        isinstance(earlier, Verified) and earlier.power_on == now and earlier.ram_crc == ram_crc
    )
    intent = Intent(
        kind=kind,
        power_on=now,
        stored_crc=stored_crc,
        stored_revision=int(ident.coefficient_revision),
        ram_crc=ram_crc,
        previous_2300=list(previous_2300),
        ram_own=own,
        new_2300=None if new_2300 is None else list(new_2300),
        new_scale=new_scale,
        old_scale=old_scale,
        target_crc=None if target is None else target.as_float32().crc32(),
    )
    journal.begin(intent)
    return Announced(journal, intent, ram, earlier)


def not_started(exc: BaseException, what: str) -> WriteOutcome:
    """The block could not be read, or the journal not written, before the first write; a block
    that restarted since the write's data were read holds its stored set and applies no 0x2300."""
    restarted = isinstance(exc, RestartedError)
    return WriteOutcome(
        ok=False,
        rolled_back=False,
        message=f"{what} could not begin ({exc}); nothing was written"
        + ("; a restarted block holds its stored set and applies no 0x2300 corrections" if restarted else ""),
        holds=None,
        holds_set=HeldSet.NONE if restarted else HeldSet.OLD,
        cause=cause_of(exc),
    )
