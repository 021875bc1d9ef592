"""What a write into the block ended with: :class:`WriteOutcome`, which set the block holds
(:class:`HeldSet`), why a write did not end with the new set (:class:`WriteCause`) and the failures
a write can meet (:data:`FAILURES`). The writes are :mod:`sinsbench.session.writeback`'s; what
each outcome means for the operator is in docs/reliability.md ("Every write whole or repaired").
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from sinsbench.errors import FileError, LinkError, RestartedError, SinsbenchError, VerifyError
from sinsbench.protocol.abort import ParameterError

FAILURES = (SinsbenchError, OSError)
"""What a write can fail with: the link or the block (a refusal, a time-out, a read-back that
differs, a restart) and the port's own errors. Anything else is a bug and is not caught."""


class HeldSet(StrEnum):
    """Which set the block holds after a write (``holds_set``; ``block_holds_set`` of result.json)."""

    NEW = "new"  # the write's set is in force, read back
    OLD = "old"  # exactly what the block held before, read back (put back, or never changed)
    NONE = "none"  # the block applies no pre-launch corrections (0x2300 sub 8 = 0 read back, or provable)
    UNKNOWN = "unknown"  # neither could be established; the message says what was read


class WriteCause(StrEnum):
    """Why a write did not end with the new set: the first failure (``NONE`` when it did)."""

    NONE = "none"
    REFUSED = "refused"  # the block answered with an abort code (a write check, the wrong state)
    MISMATCH = "mismatch"  # the block answered, but what it reads back is not what was written
    LINK = "link"  # no answer in time, the port or the bus failed
    RESTARTED = "restarted"  # the power-on counter moved: the block restarted during the write
    INTERRUPTED = "interrupted"  # Ctrl-C or a signal inside the write
    JOURNAL = "journal"  # the write journal could not be written: nothing was sent


def cause_of(exc: BaseException) -> WriteCause:
    """The :class:`WriteCause` of a failure ``exc`` (a no-reply is a link failure, not a refusal)."""
    if isinstance(exc, FileError):
        return WriteCause.JOURNAL
    if isinstance(exc, RestartedError):
        return WriteCause.RESTARTED
    if isinstance(exc, LinkError | OSError):
        return WriteCause.LINK
    if isinstance(exc, ParameterError):
        return WriteCause.REFUSED
    if isinstance(exc, VerifyError):
        return WriteCause.MISMATCH
    return WriteCause.INTERRUPTED if not isinstance(exc, Exception) else WriteCause.LINK


@dataclass(frozen=True, kw_only=True)
class WriteOutcome:
    """What a write did.

    Attributes:
        ok: the new values are in the block, verified.
        rolled_back: they were not, and the previous values were put back (verified).
        message: plain words for the operator.
        holds: what the block holds now, read back (None when it could not be read).
        holds_set: which set that is (:class:`HeldSet`).
        unverified: the write failed and the block could not be brought back to the previous set,
            verified: it applies nothing or its state is unknown (session status ``unverified``, exit 9).
        interrupted: the operator interrupted the write (Ctrl-C); the previous set was put back.
        cause: the first failure (:class:`WriteCause`); a rolled-back write refused by a healthy
            block, or read back wrong, has its own status (``rolled-back``, exit 10).
    """

    ok: bool
    rolled_back: bool
    message: str
    holds: dict[str, object] | None
    holds_set: HeldSet = HeldSet.UNKNOWN
    unverified: bool = False
    interrupted: bool = False
    cause: WriteCause = WriteCause.NONE
