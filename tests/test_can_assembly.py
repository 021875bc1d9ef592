"""The TPDO assembler (ICD §4): a sample only as its mapping's TPDOs in order between two closes of
consecutive sequence numbers, beside samples that came so too; the batched path delivers the same
samples however the frames are cut into batches, and the same as frames decoded one by one."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from bench.can_fuzz import LAYOUT, frames_of, garble, mixed, run, sent_samples
from sinsbench.protocol.pdo import PdoAssembler
from sinsbench.protocol.samples import SampleBatch


def _decoded_one_by_one(ids: np.ndarray, data: np.ndarray) -> list[tuple[int, ...]]:
    """Every sample of a clean stream, each frame unpacked with struct on its own."""
    fmts = {p.cob_id: (p.fmt, p.subs) for p in LAYOUT}
    rows, v = [], [0] * 9
    for cid, d in zip(ids.tolist(), data, strict=True):
        fmt, subs = fmts[cid]
        for s, x in zip(subs, struct.unpack_from(fmt, bytes(d)), strict=True):
            v[s - 1] = x
        if cid == LAYOUT[-1].cob_id:
            rows.append(tuple(v))
    return rows


def _rows(b: SampleBatch) -> list[tuple[int, ...]]:
    return [
        (*map(int, b.dv[k]), *map(int, b.dth[k]), int(b.seq[k]), int(b.status[k]), int(b.time_us[k]))
        for k in range(len(b))
    ]


def test_a_clean_stream_gives_every_sample_but_the_last_still_undecided() -> None:
    sent = sent_samples(3000, 5)
    ids, data = frames_of(sent)
    asm = PdoAssembler(LAYOUT)
    got = asm.feed_frames(ids, data, np.full(ids.size, 8))
    assert _rows(got) == _decoded_one_by_one(ids, data)[:-1]  # the last waits for the next close
    assert asm.incomplete == asm.suspect == asm.unanchored == asm.bad_length == 0
    more = asm.feed_frames(*frames_of(sent_samples(3001, 5)[3000:]), np.full(4, 8))
    assert _rows(more) == _decoded_one_by_one(ids, data)[-1:]


@pytest.mark.parametrize("batch", [1, 3, 7, 64, 1000])
def test_the_same_samples_however_the_frames_are_batched(batch: int) -> None:
    rng = np.random.default_rng(batch)
    sent = sent_samples(2000, 3)
    ids, data = garble(*frames_of(sent), rng, dup=0.02, reorder=0.02, loss=0.02)
    lengths = np.where(rng.random(ids.size) < 0.01, rng.integers(0, 8, ids.size), 8)  # some cut short
    whole = PdoAssembler(LAYOUT)
    ref = whole.feed_frames(ids, data, lengths)
    asm = PdoAssembler(LAYOUT)
    if batch == 1:  # the one-frame call
        rows = [r for k in range(ids.size) if (r := asm.feed(int(ids[k]), bytes(data[k, : lengths[k]]))) is not None]
    else:
        parts = [
            asm.feed_frames(ids[a : a + batch], data[a : a + batch], lengths[a : a + batch])
            for a in range(0, ids.size, batch)
        ]
        rows = _rows(SampleBatch.concat(parts))
    assert rows == _rows(ref)
    counts = ("incomplete", "suspect", "unanchored", "bad_length")
    assert [getattr(asm, c) for c in counts] == [getattr(whole, c) for c in counts]
    assert whole.bad_length == int(np.count_nonzero(lengths < 8))


@pytest.mark.parametrize(("dup", "reorder"), [(0.02, 0.0), (0.0, 0.02), (0.01, 0.01)])
def test_fuzz_no_mixed_sample(dup: float, reorder: float) -> None:
    """200 k frames, 2 % of them repeated or moved up to three frames later: every delivered sample
    is one that was sent, and every dropped one is counted."""
    r = run(200_000, 11, dup=dup, reorder=reorder, loss=0.0)
    assert r.mixed == 0
    assert 0.6 * r.sent < r.delivered < r.sent


def test_every_dropped_sample_is_counted() -> None:
    rng = np.random.default_rng(2)
    sent = sent_samples(5000, 2)
    ids, data = garble(*frames_of(sent), rng, dup=0.01, reorder=0.01, loss=0.0)
    asm = PdoAssembler(LAYOUT)
    got = asm.feed_frames(ids, data, np.full(ids.size, 8))
    assert mixed(got, sent) == 0
    # every sample sent is delivered, dropped (its close came) or lost with its close; one waits
    assert len(got) + asm.incomplete + asm.suspect + asm.unanchored + 1 == np.count_nonzero(ids == 0x4A0)


def test_the_issue_s_sequence_is_dropped() -> None:
    """TPDO1–3 of n, a repeated TPDO2, TPDO1 of n+1 before TPDO4 of n: neither n nor n+1 is used."""
    sent = sent_samples(6, 1)
    ids, data = frames_of(sent)
    f = list(range(ids.size))
    n = 2  # sample 2's frames are 8..11
    order = [*f[: 4 * n + 3], 4 * n + 1, 4 * n + 4, 4 * n + 3, *f[4 * n + 5 :]]
    asm = PdoAssembler(LAYOUT)
    got = asm.feed_frames(ids[order], data[order], np.full(len(order), 8))
    assert mixed(got, sent) == 0
    assert 2 not in got.seq and 3 not in got.seq


def test_the_link_gives_at_most_max_samples_and_keeps_the_rest() -> None:
    """A read with ``max_samples`` returns no more; the samples assembled beyond it come next, in
    order, none lost."""
    from .conftest import collect, open_link

    with open_link("can-virtual") as (_, _, link):
        collect(link, 50)
        parts = []
        while sum(len(p) for p in parts) < 200:
            b = link.read_samples(0.5, max_samples=7)
            assert len(b) <= 7
            parts.append(b)
        seq = SampleBatch.concat(parts).seq.astype(np.int64)
        assert np.all(np.diff(seq) % 65536 == 1) and link.stats.lost == 0
