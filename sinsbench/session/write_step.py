"""The write-back step of a session: :class:`WriteBack` checks that the block has not restarted
since its data were taken, writes the corrections (with the ``S±`` of a plan session, or folded
into the lab biases and stored) through :mod:`.writeback`, puts the previous set back when it
cannot finish or the block restarts meanwhile, and says the outcome; :func:`previous_note` says
what the block still applies when nothing was written."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.estimators.base import Estimate
from sinsbench.estimators.dwells import PlanEstimate
from sinsbench.files.write_journal import WriteJournal
from sinsbench.session.context import SessionContext
from sinsbench.session.outcomes import SessionAborted
from sinsbench.session.review import Review
from sinsbench.session.stops import NothingWritten
from sinsbench.session.view import stamp_text
from sinsbench.session.write_repair import Repair, RepairAction, check_block
from sinsbench.session.writeback import (
    FAILURES,
    HeldSet,
    ScaleWrite,
    WriteOutcome,
    fold_corrections,
    put_back_corrections,
    wait_for_block,
    write_corrections,
)

__all__ = ["WriteBack", "previous_note"]

STALE = (
    "the block restarted since its data were taken (power-on count {} → {}): a new power-up has a "
    "new turn-on bias, so these corrections are not its own"
)


class WriteBack:
    """The write of a GO; ``outcome`` is set as soon as the write-back has one (None: nothing was
    attempted), also when the step then raises."""

    def __init__(self, ctx: SessionContext) -> None:
        self.ctx = ctx
        self.outcome: WriteOutcome | None = None

    def restarted(self) -> int | None:
        """The block's power-on count now when it differs from the session's start (None: same)."""
        now = wait_for_block(self.ctx.link)
        start = self.ctx.view.identity.get("power_on_count")
        return now if now is not None and now != start else None

    def run(
        self, verdict: Review, estimate: Estimate | None, previous: tuple[Corrections, int, int] | None,
        scale: ScaleWrite | None,
    ) -> WriteOutcome:
        """Write ``verdict.to_write`` (and ``scale`` into 0x2100), ``previous`` being 0x2300 as read
        at identify; raises SessionAborted when the block restarted before the write or the write
        was interrupted (``outcome`` then says what the block holds)."""
        ctx = self.ctx
        cfg, link = ctx.config, ctx.link
        stamp = cfg.stamp if cfg.stamp is not None else int(time.time())
        assert previous is not None and ctx.lab is not None
        start = ctx.view.identity.get("power_on_count")
        if cfg.fold:
            ctx.phase("fold", "folding the corrections into the lab biases and storing (pre-operational)")
        elif scale is not None:
            ctx.phase("write", "writing the S± to 0x2100, the corrections to 0x2300 (pre-operational), reading back")
        else:
            ctx.phase("write", "writing the corrections to 0x2300 and reading them back")
        now = self.restarted()
        if now is not None:
            raise NothingWritten(STALE.format(start, now) + "; nothing was written, run the session again")
        journal = self._journal()
        try:
            if cfg.fold:
                link.stop_stream()
                folder = ctx.record.folder if ctx.record is not None else Path(".")
                base = estimate.lab_update if isinstance(estimate, PlanEstimate) and scale else None
                outcome = fold_corrections(
                    link, ctx.lab, verdict.to_write, folder / "coefficients-backup.toml", previous, start,
                    base=base, journal=journal,
                )
            elif scale is not None:  # 0x2100 is pre-operational only (ICD §2): the stream stops
                link.stop_stream()
                outcome = write_corrections(
                    link, verdict.to_write, stamp, previous, start, scale=scale, journal=journal
                )
                self._restream()
            else:
                outcome = write_corrections(link, verdict.to_write, stamp, previous, start, journal=journal)
        except BaseException:  # a second Ctrl-C while the first was being undone: try once more
            if cfg.fold:  # RAM may be part folded: the journal's intent reloads the stored set, apply 0
                outcome = replace(_repaired(link, journal, ctx.lab), interrupted=True)
            else:
                outcome = put_back_corrections(link, previous, start, first="interrupted while writing", scale=scale)
                outcome = replace(outcome, interrupted=True)
        self.outcome = outcome
        if outcome.interrupted:
            raise SessionAborted(f"interrupted while writing; {outcome.message}")
        if outcome.ok and not cfg.fold:  # a fold verified in the stored bank survives a restart
            now = self.restarted()
            if now is not None:  # after the last read-back: its 0x2300 is its own (zero), nothing is written
                back = put_back_corrections(link, previous, start, scale=scale)
                outcome = replace(back, message=STALE.format(start, now) + f"; {back.message}")
                self.outcome = outcome
        kind = "folded" if cfg.fold else "written"
        ctx.event(
            kind if outcome.ok else ("fold-failed" if cfg.fold else "write-failed"),
            message=outcome.message,
            holds=outcome.holds,
            holds_set=outcome.holds_set,
        )
        return outcome

    def _journal(self) -> WriteJournal:
        """The write journal of the block identified, in the session's journal folder."""
        ident = self.ctx.identity
        assert ident is not None  # the identify step came first
        return WriteJournal.for_block(ident.vendor_id, ident.product_code, ident.serial, self.ctx.journal_dir)

    def _restream(self) -> None:
        """The stream back on after a write-back that stopped it for 0x2100 (the block is left
        streaming, as after any session); a failure is said, the write-back's outcome stands."""
        try:
            self.ctx.link.start_stream()
        except Exception as exc:
            self.ctx.event("warning", message=f"the stream could not be started again after the write-back ({exc})")


FIRST = "interrupted while folding"


def _repaired(link, journal: WriteJournal, lab: CoefficientSet | None = None) -> WriteOutcome:
    """After an interrupted fold: the block put right by its write ``journal`` (:func:`check_block`:
    the pending intent reloads the stored set with apply = 0), never the previous 0x2300 on top of
    a RAM set that may be part folded; what it then holds."""
    try:
        repair = check_block(link, journal)
    except FAILURES as exc:
        repair = Repair(action=RepairAction.FAILED, message=f"the block could not be checked ({exc})")
    message = f"{FIRST}; {repair.message or 'the write journal holds no pending write'}"
    if repair.action == RepairAction.ROLLED_FORWARD:
        return WriteOutcome(ok=True, rolled_back=False, message=message, holds=None, holds_set=HeldSet.NEW)
    if repair.action == RepairAction.ROLLED_BACK:
        return WriteOutcome(ok=False, rolled_back=True, message=message, holds=None, holds_set=HeldSet.OLD)
    if repair.action == RepairAction.CLEAN and lab is not None and _stored_crc(link) == lab.crc32():
        # nothing pending: RAM is the stored set (the check says so), and the stored set is the lab's
        return WriteOutcome(ok=False, rolled_back=True, message=message, holds=None, holds_set=HeldSet.OLD)
    held = HeldSet.NONE if repair.action in (RepairAction.RELOADED, RepairAction.RESTARTED) else HeldSet.UNKNOWN
    if held == HeldSet.UNKNOWN:
        message += "; block state unknown: read its set, CRC and 0x2300 before launch"
    return WriteOutcome(ok=False, rolled_back=False, message=message, holds=None, holds_set=held, unverified=True)


def _stored_crc(link) -> int | None:
    """The stored set's CRC-32 (0x2400 sub 3, the identity's), or None when the block cannot say."""
    try:
        return int(link.identity().coefficient_crc)
    except FAILURES:
        return None


def previous_note(previous: tuple[Corrections, int, int] | None) -> str:
    """What the block still applies when this session wrote nothing (``previous``: 0x2300 as read
    at identify; None: unread)."""
    if previous is None:
        return ""
    c, stamp, apply = previous
    if not apply:
        return "; the block applies no pre-launch corrections (0x2300 sub 8 = 0)"
    f = ", ".join(f"{x / MG:+.4f}" for x in c.f_b)
    g = ", ".join(f"{x / DEG_PER_H:+.4f}" for x in c.g_b)
    return (
        f"; the block still applies an earlier session's corrections (0x2300 stamp {stamp_text(stamp)}: "
        f"f_b [{f}] mg, g_b [{g}] °/h)"
    )
