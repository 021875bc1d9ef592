"""A write announced in the block's write journal (:mod:`sinsbench.files.write_journal`): the
intent made durable before the first write (:func:`announce`), and its verified end
(:meth:`Announced.finish`). The protocol is in docs/reliability.md ("Every write whole or repaired").
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from sinsbench.core.coefficients import CoefficientSet
from sinsbench.errors import FileError
from sinsbench.files.write_journal import Intent, Verified, WriteJournal, WriteKind
from sinsbench.session.write_outcome import HeldSet, WriteOutcome, cause_of


def block_journal(link) -> WriteJournal:
    """The write journal of the block on ``link`` (by its 0x1018 vendor, product and serial)."""
    ident = link.identity()
    return WriteJournal.for_block(ident.vendor_id, ident.product_code, ident.serial)


@dataclass(frozen=True)
class Announced:
    """A write announced in the journal: the intent and the RAM set the block held before it."""

    journal: WriteJournal
    intent: Intent
    ram: CoefficientSet

    def finish(self, out: WriteOutcome, new_ram_crc: int, new_2300: list[float | int]) -> WriteOutcome:
        """A write that ended with a whole set read back (the new one, or the previous one put back)
        gives way to a :class:`Verified` record; anything else stays pending for the next command."""
        if not (out.ok or out.rolled_back):
            return replace(
                out,
                message=f"{out.message}; the write journal keeps the intent: the next command that "
                "opens this block repairs it",
            )
        ram_crc, corr = (new_ram_crc, new_2300) if out.ok else (self.intent.ram_crc, self.intent.previous_2300)
        try:
            self.journal.verified(
                Verified(
                    kind=self.intent.kind,
                    power_on=self.intent.power_on,
                    ram_crc=ram_crc,
                    stored_crc=int(_stored_crc_after(out, self.intent)),
                    corrections_2300=list(corr),
                )
            )
        except FileError as exc:  # the intent stays: the next open finds the whole set and rolls forward
            return replace(out, message=f"{out.message}; {exc}")
        return out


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
    new_2300: list[float | int] | None = None,
    new_scale: list[float] | None = None,
    old_scale: list[float] | None = None,
    target: CoefficientSet | None = None,
) -> Announced:
    """Read what the block holds (identity, RAM set) and make the intent durable before any write."""
    ident = link.identity()
    journal = journal or WriteJournal.for_block(ident.vendor_id, ident.product_code, ident.serial)
    ram = link.read_coefficients().as_float32()
    intent = Intent(
        kind=kind,
        power_on=int(ident.power_on_count),
        stored_crc=int(ident.coefficient_crc),
        stored_revision=int(ident.coefficient_revision),
        ram_crc=ram.crc32(),
        previous_2300=list(previous_2300),
        new_2300=None if new_2300 is None else list(new_2300),
        new_scale=new_scale,
        old_scale=old_scale,
        target_crc=None if target is None else target.as_float32().crc32(),
    )
    journal.begin(intent)
    return Announced(journal, intent, ram)


def not_started(exc: BaseException, what: str) -> WriteOutcome:
    """The block could not be read, or the journal not written, before the first write."""
    return WriteOutcome(
        ok=False,
        rolled_back=False,
        message=f"{what} could not begin ({exc}); nothing was written",
        holds=None,
        holds_set=HeldSet.OLD,
        cause=cause_of(exc),
    )
