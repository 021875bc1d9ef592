"""CRC-16/CCITT-FALSE (UART frames, ICD §3), scalar and vectorised over many frames at once."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def _table() -> NDArray[np.uint16]:
    t = np.zeros(256, dtype=np.uint32)
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        t[b] = c & 0xFFFF
    return t.astype(np.uint16)


TABLE = _table()
_TABLE_LIST = [int(x) for x in TABLE]


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0) of ``data``."""
    crc = 0xFFFF
    t = _TABLE_LIST
    for b in bytes(data):
        crc = ((crc << 8) & 0xFFFF) ^ t[((crc >> 8) ^ b) & 0xFF]
    return crc


def crc16_rows(rows: NDArray[np.uint8]) -> NDArray[np.uint16]:
    """CRC-16/CCITT-FALSE of every row of a (frames, bytes) uint8 array: one numpy step per byte
    column instead of a Python loop per frame."""
    crc = np.full(rows.shape[0], 0xFFFF, dtype=np.uint16)
    for j in range(rows.shape[1]):
        crc = (crc << 8) ^ TABLE[(crc >> 8) ^ rows[:, j]]
    return crc
