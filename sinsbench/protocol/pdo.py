"""Assembling SINS-R1 samples from TPDOs (ICD §4), live or from a recorded CAN log, and packing
them (the virtual block): both from a mapping (the block's, read from it, or the EDS's defaults).

Each TPDO carries some subs of the sample object (ICD 0x2010, the profile's ``objects.sample``);
the one that carries the sequence counter (sub 7) closes a sample. A sample missing any data PDO
since the last closing PDO is lost, not guessed; a data PDO that repeats before the closing one
means the closing one of the previous sample never came.
"""

from __future__ import annotations

import functools
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sinsbench.protocol.od import ObjectMap
from sinsbench.protocol.samples import SampleBatch

FIELDS = ObjectMap.SAMPLE_FIELDS
SIGNED = {8: "b", 16: "h", 32: "i"}
UNSIGNED = {8: "B", 16: "H", 32: "I"}


@functools.lru_cache(maxsize=64)
def _struct(fmt: str) -> struct.Struct:
    """The compiled struct of a TPDO layout (every frame of a stream is packed or read with it)."""
    return struct.Struct(fmt)


@dataclass(frozen=True)
class PdoLayout:
    """One TPDO as the block maps it: its COB-ID and the sample subs it carries, in order."""

    cob_id: int
    subs: tuple[int, ...]
    fmt: str

    @classmethod
    def from_mapping(cls, cob_id: int, entries: list[int], sample_index: int) -> PdoLayout:
        """From the 0x1A0x mapping entries (``index << 16 | sub << 8 | bits``) of a block whose
        sample object is ``sample_index`` (the profile's ``[objects] sample``); ValueError when an
        entry is not a sample field."""
        subs, fmt = [], "<"
        for m in entries:
            index, sub, bits = m >> 16, (m >> 8) & 0xFF, m & 0xFF
            if index != sample_index or bits not in SIGNED or not 1 <= sub <= FIELDS:
                raise ValueError(f"0x{cob_id:03X} maps 0x{index:04X} sub {sub} ({bits} bits): not a sample field")
            subs.append(sub)
            fmt += UNSIGNED[bits] if sub >= ObjectMap.SEQUENCE_SUB else SIGNED[bits]
        return cls(cob_id & 0x7FF, tuple(subs), fmt)

    @property
    def closes(self) -> bool:
        """Whether this TPDO carries the sequence counter (closes a sample)."""
        return ObjectMap.SEQUENCE_SUB in self.subs

    def pack(self, fields: tuple[int, ...] | list[int]) -> bytes:
        """The frame of one sample, from its nine field values (subs 1..9)."""
        return _struct(self.fmt).pack(*(fields[s - 1] for s in self.subs))

    def unpack(self, data: bytes) -> dict[int, int]:
        """The fields of a frame (at least ``struct.calcsize(fmt)`` bytes long)."""
        return dict(zip(self.subs, _struct(self.fmt).unpack_from(data), strict=True))

    def to_dict(self) -> dict[str, object]:
        return {"cob_id": self.cob_id, "subs": list(self.subs), "fmt": self.fmt}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PdoLayout:
        return cls(int(d["cob_id"]), tuple(int(x) for x in d["subs"]), str(d["fmt"]))


@dataclass
class PdoAssembler:
    """Feeds PDO frames in bus order, returns complete samples."""

    layout: list[PdoLayout]
    incomplete: int = 0
    bad_length: int = 0
    _by_cob: dict[int, tuple[struct.Struct, tuple[int, ...], int]] = field(default_factory=dict)
    _closing: int = -1
    _data_mask: int = 0
    _values: list[int] = field(default_factory=lambda: [0] * FIELDS)
    _seen: int = 0  # bit i: the i-th TPDO of the layout came since the last closing one

    def __post_init__(self) -> None:
        mapped = sorted(s for p in self.layout for s in p.subs)
        if mapped != list(range(1, FIELDS + 1)):
            raise ValueError(f"the TPDOs map sample subs {mapped}, not 1–{FIELDS} once each")
        # per COB-ID: its compiled struct, the positions of its fields in the sample, its bit
        self._by_cob = {
            p.cob_id: (_struct(p.fmt), tuple(s - 1 for s in p.subs), 1 << i) for i, p in enumerate(self.layout)
        }
        self._closing = next(p.cob_id for p in self.layout if p.closes)
        self._data_mask = sum(bit for c, (_, _, bit) in self._by_cob.items() if c != self._closing)

    def reset(self) -> None:
        """Drop a partly received sample (a new stream run)."""
        self._seen = 0

    def feed(self, can_id: int, data: bytes) -> tuple[int, ...] | None:
        """One frame; returns the nine sample values of a sample it completes, else None. Per
        frame: one dict look-up, one compiled unpack into the sample's list, a bit mask of the
        TPDOs seen (no dict built per frame: this runs 4000 times a second of a 1000 Hz stream)."""
        p = self._by_cob.get(can_id)
        if p is None:
            return None
        st, pos, bit = p
        if len(data) < st.size:  # a frame cut short: dropped, counted, and its sample lost
            self.bad_length += 1
            self._seen = 0
            return None
        v = self._values
        for i, x in zip(pos, st.unpack_from(data), strict=True):
            v[i] = x
        if can_id != self._closing:
            if self._seen & bit:  # the closing PDO of the last sample never came: this one starts a new one
                self._seen = 0
            self._seen |= bit
            return None
        complete = self._seen == self._data_mask
        self._seen = 0
        if not complete:
            self.incomplete += 1
            return None
        return tuple(v)


def rows_to_batch(rows: list[tuple[int, ...]]) -> SampleBatch:
    """Samples from rows of the nine sample values (subs 1..9); no temperature on CAN."""
    if not rows:
        return SampleBatch.empty()
    a = np.array(rows, dtype=np.int64)
    return SampleBatch(
        a[:, 6].astype(np.uint16),
        a[:, 8].astype(np.uint32),
        a[:, 0:3].astype(np.int32),
        a[:, 3:6].astype(np.int32),
        a[:, 7].astype(np.uint16),
        np.full(len(rows), np.nan),
    )
