"""ICD abort codes (CANopen SDO numbering, used on both links) and the one exception that carries them."""

from __future__ import annotations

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


class ParameterError(Exception):
    """A parameter access the block refused or never answered.

    Attributes:
        code: the ICD abort code (0x05040000 for a time-out).
        index, sub: the object addressed.
        message: plain words for the operator.
    """

    def __init__(self, code: int, index: int = 0, sub: int = 0, message: str | None = None) -> None:
        self.code = int(code)
        self.index = int(index)
        self.sub = int(sub)
        self.message = message or MESSAGES.get(self.code, "refused")
        super().__init__(f"0x{self.index:04X} sub {self.sub}: {self.message} (abort code 0x{self.code:08X})")
