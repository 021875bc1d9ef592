"""Assembling SINS-R1 samples from TPDOs (ICD §4), live or from a recorded CAN log, and packing
them (the virtual block): both from a mapping (the block's, read from it, or the EDS's defaults).

Each TPDO carries some subs of the sample object (ICD 0x2010, the profile's ``objects.sample``);
the one that carries the sequence counter (sub 7) closes a sample. A sample is accepted only as
its mapping's TPDOs in order between two closes of consecutive sequence numbers, beside samples
whose frames came in order or merely thinned by losses; anything else is dropped and counted,
never guessed (:class:`PdoAssembler`, vectorised over a batch of frames; docs/reliability.md).
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sinsbench.protocol.od import ObjectMap
from sinsbench.protocol.samples import SampleBatch

FIELDS = ObjectMap.SAMPLE_FIELDS
SIGNED = {8: "b", 16: "h", 32: "i"}
UNSIGNED = {8: "B", 16: "H", 32: "I"}


_GAP = -2  # a position in no layout: a frame cut short, or frames left out (breaks the sample around it)
_CUT = -3  # frames left out of a bounded tail (a long run without a close)
_IN_ORDER, _LOSSY, _DISORDER = 2, 1, 0  # how a sample's frames came (see PdoAssembler._codes)
_LOSSY_RUN = 64  # samples a lossy gap between two closes may span and still be told from disorder
_NUMPY = {"b": "i1", "h": "<i2", "i": "<i4", "B": "u1", "H": "<u2", "I": "<u4"}


@functools.lru_cache(maxsize=64)
def _dtype(fmt: str) -> np.dtype[Any]:
    """The numpy record of a TPDO layout's struct format (fields f0, f1, ... packed, little-endian)."""
    return np.dtype([(f"f{i}", _NUMPY[c]) for i, c in enumerate(fmt.lstrip("<"))])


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

    @property
    def size(self) -> int:
        """The frame's payload length, bytes."""
        return _struct(self.fmt).size

    def pack_many(self, fields: list[NDArray[np.integer]]) -> bytes:
        """The frames of ``n`` samples back to back (``n × size`` bytes), from the nine field
        columns (subs 1..9, each of ``n`` values)."""
        rec = np.empty(len(fields[0]), _dtype(self.fmt))
        for i, s in enumerate(self.subs):
            rec[f"f{i}"] = fields[s - 1]
        return rec.tobytes()

    def to_dict(self) -> dict[str, object]:
        return {"cob_id": self.cob_id, "subs": list(self.subs), "fmt": self.fmt}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PdoLayout:
        return cls(int(d["cob_id"]), tuple(int(x) for x in d["subs"]), str(d["fmt"]))


def frame_arrays(
    frames: Sequence[tuple[int, bytes] | tuple[int, bytes, Any]],
) -> tuple[NDArray[np.int64], NDArray[np.uint8], NDArray[np.int64]]:
    """Queued frames (CAN-ID, payload, and whatever a queue keeps beside them) as arrays: CAN-IDs
    (n,), payloads (n, 8) zero-padded, payload lengths (n,), in one pass of numpy over the joined
    payloads (a payload past 8 bytes, CAN FD, is cut to its first 8)."""
    n = len(frames)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros((0, 8), np.uint8), np.zeros(0, np.int64)
    ids_t, datas, *_ = zip(*frames, strict=True)
    ids = np.array(ids_t, np.int64)
    lengths = np.fromiter(map(len, datas), np.int64, n)
    if lengths.max() > 8:
        datas = tuple(bytes(d[:8]) for d in datas)
        lengths = np.minimum(lengths, 8)
    flat = np.frombuffer(b"".join(datas), np.uint8)
    if flat.size == 8 * n:
        return ids, flat.reshape(n, 8), lengths
    rows = np.zeros((n, 8), np.uint8)
    rows[np.arange(8) < lengths[:, None]] = flat  # row-major: each frame's bytes in its row, in order
    return ids, rows, lengths


@dataclass
class PdoAssembler:
    """Assembles samples from TPDO frames in bus order.

    A sample is accepted only as its mapping's TPDOs in the mapping's order, once each, closed by
    the TPDO that carries the sequence counter, right after the closing TPDO of the previous
    sequence number (so every frame between the two closes is of the one sample between them),
    and only when the samples beside it came so too: the data TPDOs carry no sequence number, so a
    frame of one sample that takes the place of the same TPDO of the next shows only as a frame
    missing or extra beside it. Anything else is dropped and counted. A sample is delivered when
    the next one's closing TPDO has come (one sample late).

    The first sample after :meth:`reset` is accepted without a previous close only when its
    TPDOs are the very first frames (a stream that starts); otherwise it counts in ``unanchored``.

    Attributes:
        incomplete: samples dropped because their own TPDOs did not come in order, once each,
            since the previous close, or their sequence number does not follow it.
        suspect: samples dropped whose own TPDOs came so, beside a sample whose did not.
        unanchored: samples dropped for want of a previous close (after a reset).
        bad_length: frames of a mapped COB-ID cut shorter than their mapping (each breaks its sample).
    """

    layout: list[PdoLayout]
    incomplete: int = 0
    suspect: int = 0
    unanchored: int = 0
    bad_length: int = 0

    def __post_init__(self) -> None:
        mapped = sorted(s for p in self.layout for s in p.subs)
        if mapped != list(range(1, FIELDS + 1)):
            raise ValueError(f"the TPDOs map sample subs {mapped}, not 1–{FIELDS} once each")
        if len({p.cob_id for p in self.layout}) != len(self.layout):
            raise ValueError("two TPDOs share a COB-ID")
        if not self.layout[-1].closes:
            raise ValueError("the TPDO that maps the sequence counter is not the last one sent")
        nt = len(self.layout)
        self._nt = nt
        self._lut = np.full(0x800, -1, np.int64)  # COB-ID -> position in the layout (-1: not a TPDO)
        self._size = np.zeros(nt, np.int64)
        for k, p in enumerate(self.layout):
            self._lut[p.cob_id] = k
            self._size[k] = _struct(p.fmt).size
        self._dtypes = [_dtype(p.fmt) for p in self.layout]
        names, formats, offsets = [], [], []  # one sample's frames side by side, 8 bytes each
        for k, p in enumerate(self.layout):
            d = self._dtypes[k]
            for i, sub in enumerate(p.subs):
                names.append(f"s{sub}")
                formats.append(d[f"f{i}"])
                offsets.append(8 * k + _struct("<" + p.fmt[1 : 1 + i]).size)
        self._sample_dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": 8 * nt})
        close = self.layout[-1]
        i = close.subs.index(ObjectMap.SEQUENCE_SUB)
        self._seq_field, self._seq_mod = f"f{i}", 1 << (8 * _struct("<" + close.fmt[1 + i]).size)
        self._pattern = np.array([nt - 1, *range(nt - 1)], np.int64)  # the previous close, then TPDO 1..nt-1
        self.reset()

    def reset(self) -> None:
        """Drop a partly received sample and what came before (a new stream run)."""
        self._tail_pos = np.zeros(0, np.int64)  # frames kept for the next batch, as layout positions
        self._tail_rows = np.zeros((0, 8), np.uint8)
        self._tail_code: list[int] = []  # per close in the tail: _IN_ORDER, _LOSSY or _DISORDER
        self._before_clean = True  # the close before the tail's first was not _DISORDER (none: a start)
        self._origin = True  # the tail starts with the first frame since the reset

    def feed(self, can_id: int, data: bytes) -> tuple[int, ...] | None:
        """One frame: the nine values (subs 1..9) of the sample it lets through, else None
        (:meth:`feed_frames` with one frame)."""
        b = self.feed_frames(*frame_arrays([(can_id, bytes(data))]))
        if not len(b):
            return None
        return (*map(int, b.dv[-1]), *map(int, b.dth[-1]), int(b.seq[-1]), int(b.status[-1]), int(b.time_us[-1]))

    def feed_frames(
        self, ids: NDArray[np.integer], data: NDArray[np.uint8], lengths: NDArray[np.integer]
    ) -> SampleBatch:
        """Frames in bus order as arrays: CAN-IDs (n,), payloads (n, 8) zero-padded, payload
        lengths (n,); the samples they let through (no temperature: the TPDOs carry none). Frames
        of other COB-IDs are ignored; what is not yet decided waits for the next batch."""
        ids = np.asarray(ids, np.int64)
        pos = self._lut[ids & 0x7FF]
        pos[(ids >> 11) != 0] = -1  # an extended ID (or a marker) is no TPDO
        rows, lengths = np.asarray(data, np.uint8), np.asarray(lengths, np.int64)
        mine = pos >= 0
        if not mine.all():
            pos, rows, lengths = pos[mine], rows[mine], lengths[mine]
        short = lengths < self._size[pos]
        if short.any():
            self.bad_length += int(np.count_nonzero(short))
            pos = np.where(short, _GAP, pos)
        pos = np.concatenate([self._tail_pos, pos])
        rows = np.concatenate([self._tail_rows, rows])
        nt, m = self._nt, len(self._tail_code)
        closes = np.flatnonzero(pos == nt - 1)
        new = closes[m:]
        if new.size == 0:
            self._keep_tail(pos, rows, closes, self._tail_code, self._before_clean)
            return SampleBatch.empty()
        seq_all = rows[closes, : self._size[-1]].copy().view(self._dtypes[-1])[self._seq_field].ravel()
        seq_all = seq_all.astype(np.int64)
        prev = np.concatenate([seq_all[:1] - 1, seq_all[:-1]])[m:]
        window = new[:, None] + np.arange(-nt, 0)
        ok = (new >= nt) & np.all(pos[np.maximum(window, 0)] == self._pattern, axis=1)
        ok &= (seq_all[m:] - prev) % self._seq_mod == 1
        if m == 0:  # the first close since the reset (or a long gap): none before it
            ok[0] = self._origin and new[0] == nt - 1 and np.array_equal(pos[:nt], np.arange(nt))
            self.unanchored += int(not ok[0])
            self.incomplete += int(np.count_nonzero(~ok[1:]))
        else:
            self.incomplete += int(np.count_nonzero(~ok))
        new_code = np.full(ok.size, _IN_ORDER) if ok.all() else self._codes(pos, closes, seq_all, m, ok)
        code = np.concatenate([np.array(self._tail_code, np.int64), new_code])
        ok_all, clean = code == _IN_ORDER, code != _DISORDER
        before = np.concatenate([[self._before_clean], clean[:-1]])
        first = max(
            m - 1, 0
        )  # the tail's last close waited for this batch; every later one but the last is decided now
        decide = np.arange(first, closes.size - 1)
        accept = ok_all[decide] & before[decide] & clean[decide + 1]
        self.suspect += int(np.count_nonzero(ok_all[decide] & ~accept))
        good = closes[decide[accept]]
        self._keep_tail(pos, rows, closes, code[-3:].tolist(), self._before_clean)
        if good.size == 0:
            return SampleBatch.empty()
        if good[-1] - good[0] == nt * (good.size - 1):  # every sample in a row: one slice
            frames = rows[good[0] - (nt - 1) : good[-1] + 1]
        else:
            frames = rows[good[:, None] + np.arange(-(nt - 1), 1)]  # each sample's frames, in layout order
        rec = frames.reshape(good.size, 8 * nt).view(self._sample_dtype).ravel()
        return SampleBatch(
            rec["s7"].astype(np.uint16),
            rec["s9"].astype(np.uint32),
            np.stack([rec["s1"], rec["s2"], rec["s3"]], axis=1).astype(np.int32),
            np.stack([rec["s4"], rec["s5"], rec["s6"]], axis=1).astype(np.int32),
            rec["s8"].astype(np.uint16),
            np.full(good.size, np.nan),
        )

    def _codes(
        self, pos: NDArray[np.int64], closes: NDArray[np.intp], seq: NDArray[np.int64], m: int, ok: NDArray[np.bool_]
    ) -> NDArray[np.int64]:
        """Per new close (``closes[m:]``): _IN_ORDER (``ok``), _LOSSY (not in order, but the frames
        since the previous close are what a lossy path leaves of the samples between: the TPDOs of
        each in order, some missing or cut short) or _DISORDER (a frame repeated, reordered, of
        another sample: the samples beside it are suspect)."""
        nt = self._nt
        keep = pos != _GAP
        p = pos[keep]
        at = np.cumsum(keep) - 1  # index in p of each frame
        c = at[closes]
        step_back = np.zeros(p.size, np.int64)
        step_back[1:] = (p[1:] <= p[:-1]) & (p[1:] != nt - 1) & (p[:-1] != nt - 1)
        step_back[p == _CUT] = _LOSSY_RUN * nt  # frames left out of the tail: never a lossy run
        back = np.cumsum(step_back)
        code = np.where(ok, _IN_ORDER, _DISORDER)
        if c.size > 1:
            d = (seq[1:] - seq[:-1]) % self._seq_mod
            lossy = (d >= 1) & (d <= _LOSSY_RUN) & (back[c[1:]] - back[c[:-1]] <= d - 1)
            lossy &= closes[1:] - closes[:-1] <= _LOSSY_RUN * nt
            new_lossy = lossy[max(m - 1, 0) :] if m else np.concatenate([[False], lossy])
            code = np.where(ok, _IN_ORDER, np.where(new_lossy, _LOSSY, _DISORDER))
        return code

    def _keep_tail(
        self,
        pos: NDArray[np.int64],
        rows: NDArray[np.uint8],
        closes: NDArray[np.intp],
        code: list[int],
        before: bool,
    ) -> None:
        """Keep for the next batch what its decisions need: the last close (undecided) and the
        frames after it, and the one before it with its sample's frames when the last sample came
        in order (bounded: frames after the last close beyond a sample's are replaced by a gap)."""
        nt = self._nt
        origin = self._origin and closes.size == 0
        if closes.size == 0:
            start = 0
        elif closes.size >= 2 and code[-1] == _IN_ORDER:
            start = int(closes[-2])
            before = code[-3] != _DISORDER if len(code) >= 3 else before
            code = code[-2:]
        elif code[-1] == _IN_ORDER:  # the first sample of a stream: its frames from the first on
            start = int(closes[-1]) - (nt - 1)
            code = code[-1:]
        else:
            start = int(closes[-1])
            before = code[-2] != _DISORDER if len(code) >= 2 else before
            code = code[-1:]
        pos, rows = pos[start:], rows[start:]
        last = int(closes[-1]) - start if closes.size else -1
        if pos.size - last - 1 > _LOSSY_RUN * nt + nt:
            pos = np.concatenate([pos[: last + 1], [_CUT], pos[-nt:]])
            rows = np.concatenate([rows[: last + 1], np.zeros((1, 8), np.uint8), rows[-nt:]])
            origin = False
        self._tail_pos, self._tail_rows, self._tail_code, self._before_clean, self._origin = (
            pos,
            rows,
            code,
            before,
            origin,
        )
