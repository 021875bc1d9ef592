"""CRC-16/CCITT-FALSE (UART frames, ICD §3): one frame by :func:`binascii.crc_hqx`, many at once vectorised."""

from __future__ import annotations

import binascii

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
"""CRC-16/CCITT-FALSE table, for :func:`crc16_rows`."""


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0) of ``data``: the
    standard library's :func:`binascii.crc_hqx` (the same polynomial, unreflected) from 0xFFFF."""
    return binascii.crc_hqx(data, 0xFFFF)


_ROWS_PER_CALL = 512
"""Below this many rows :func:`crc16_rows` calls :func:`binascii.crc_hqx` per row: a frame or a
few dozen (what one read of a line brings) cost ~1 µs each there against ~130 µs for the numpy
steps of one call."""


def crc16_rows(rows: NDArray[np.uint8]) -> NDArray[np.uint16]:
    """CRC-16/CCITT-FALSE of every row of a (frames, bytes) uint8 array: one numpy step per byte
    column instead of a Python loop per frame (few rows: :func:`crc16` per row, faster there)."""
    n, width = rows.shape
    if 0 < width and n < _ROWS_PER_CALL:
        data = np.ascontiguousarray(rows, dtype=np.uint8).tobytes()
        crcs = (binascii.crc_hqx(data[i : i + width], 0xFFFF) for i in range(0, n * width, width))
        return np.fromiter(crcs, dtype=np.uint16, count=n)
    crc = np.full(rows.shape[0], 0xFFFF, dtype=np.uint16)
    for j in range(rows.shape[1]):
        crc = (crc << 8) ^ TABLE[(crc >> 8) ^ rows[:, j]]
    return crc
