"""ICD abort codes (CANopen SDO numbering, used on both links) and the exceptions that carry them.

:class:`ParameterError` (the block refused an access) and :class:`NoReplyError` (it did not
answer in time) are part of the tree of :mod:`sinsbench.errors`; they live here, beside the codes
and their words.
"""

from __future__ import annotations

from sinsbench.errors import EXIT_LINK, LinkError, SinsbenchError

NO_OBJECT = 0x06020000
NO_SUBINDEX = 0x06090011
READ_ONLY = 0x06010002
WRITE_ONLY = 0x06010001
OUT_OF_RANGE = 0x06090030
WRONG_LENGTH = 0x06070010
WRONG_STATE = 0x08000022
BAD_SIGNATURE = 0x08000020
GENERAL = 0x08000000
TIMEOUT = 0x05040000

MESSAGES = {
    NO_OBJECT: "no such object",
    NO_SUBINDEX: "no such sub-index",
    READ_ONLY: "the entry is read-only",
    WRITE_ONLY: "the entry is write-only",
    OUT_OF_RANGE: "value out of range, NaN or infinite",
    WRONG_LENGTH: "wrong length for the type",
    WRONG_STATE: "writable only in pre-operational; the block is operational",
    BAD_SIGNATURE: "store/restore with the wrong signature",
    GENERAL: "general error",
    TIMEOUT: "no reply in time",
}


class ParameterError(SinsbenchError):
    """A parameter access the block refused (:class:`NoReplyError`: never answered) (exit 4).

    Attributes:
        code: the ICD abort code (0x05040000 for a time-out).
        index, sub: the object addressed.
        message: plain words for the operator.
    """

    exit_code = EXIT_LINK
    lead = "the block refused or did not answer: "

    def __init__(self, code: int, index: int = 0, sub: int = 0, message: str | None = None) -> None:
        self.code = int(code)
        self.index = int(index)
        self.sub = int(sub)
        self.message = message or MESSAGES.get(self.code, "refused")
        super().__init__(f"0x{self.index:04X} sub {self.sub}: {self.message} (abort code 0x{self.code:08X})")


class NoReplyError(ParameterError, LinkError):
    """The block did not answer a parameter request in time (after the link's retries): a link
    error that carries the ICD's time-out code, 0x05040000 (exit 4)."""

    def __init__(self, index: int, sub: int, message: str | None = None) -> None:
        super().__init__(TIMEOUT, index, sub, message)
