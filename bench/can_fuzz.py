"""The CAN TPDO fuzz: a seeded stream of SINS-R1 TPDO frames with duplicates, reorders and losses,
whose every sample is known, fed to the assembler in batches; it counts the samples delivered and
the mixed ones (a delivered sample that differs from the one sent with its block time).

    python -m bench.can_fuzz [--frames 2000000] [--seed 1]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sinsbench.protocol.pdo import PdoAssembler, PdoLayout
from sinsbench.protocol.samples import SampleBatch

LAYOUT = [
    PdoLayout.from_mapping(0x1A0, [0x20100120, 0x20100220], 0x2010),
    PdoLayout.from_mapping(0x2A0, [0x20100320, 0x20100420], 0x2010),
    PdoLayout.from_mapping(0x3A0, [0x20100520, 0x20100620], 0x2010),
    PdoLayout.from_mapping(0x4A0, [0x20100710, 0x20100810, 0x20100920], 0x2010),
]
PERIOD_US = 1000


def sent_samples(n: int, seed: int) -> SampleBatch:
    """``n`` samples at 1000 Hz with random counts and status (the block time identifies each)."""
    rng = np.random.default_rng(seed)
    i = np.arange(n, dtype=np.int64)
    return SampleBatch(
        (i % 65536).astype(np.uint16),
        (i * PERIOD_US).astype(np.uint32),
        rng.integers(-(2**31), 2**31, (n, 3)).astype(np.int32),
        rng.integers(-(2**31), 2**31, (n, 3)).astype(np.int32),
        rng.integers(0, 256, n).astype(np.uint16),
        np.full(n, np.nan),
    )


def frames_of(b: SampleBatch) -> tuple[NDArray[np.int64], NDArray[np.uint8]]:
    """The four TPDOs of each sample in order (ICD §4): CAN-IDs (4n,) and payloads (4n, 8)."""
    n = len(b)
    data = np.zeros((n, 4, 8), np.uint8)
    data[:, 0] = b.dv[:, :2].astype("<i4").view(np.uint8).reshape(n, 8)
    data[:, 1, :4] = b.dv[:, 2:3].astype("<i4").view(np.uint8).reshape(n, 4)
    data[:, 1, 4:] = b.dth[:, 0:1].astype("<i4").view(np.uint8).reshape(n, 4)
    data[:, 2] = b.dth[:, 1:].astype("<i4").view(np.uint8).reshape(n, 8)
    data[:, 3, :2] = b.seq[:, None].astype("<u2").view(np.uint8).reshape(n, 2)
    data[:, 3, 2:4] = b.status[:, None].astype("<u2").view(np.uint8).reshape(n, 2)
    data[:, 3, 4:] = b.time_us[:, None].astype("<u4").view(np.uint8).reshape(n, 4)
    ids = np.tile(np.array([p.cob_id for p in LAYOUT], np.int64), n)
    return ids, data.reshape(4 * n, 8)


def garble(
    ids: NDArray[np.int64], data: NDArray[np.uint8], rng: np.random.Generator, dup: float, reorder: float, loss: float
) -> tuple[NDArray[np.int64], NDArray[np.uint8]]:
    """The frames as a faulty path delivers them: each frame lost with probability ``loss``, moved
    1–3 frames later with ``reorder``, repeated 0–3 frames later with ``dup``."""
    n = ids.size
    key = np.arange(n, dtype=np.float64)
    moved = rng.random(n) < reorder
    key[moved] += rng.integers(1, 4, int(moved.sum())) + 0.5
    twice = np.flatnonzero(rng.random(n) < dup)
    keys = np.concatenate([key, twice + rng.integers(0, 4, twice.size) + 0.5])
    src = np.concatenate([np.arange(n), twice])
    keep = rng.random(src.size) >= loss
    src, keys = src[keep], keys[keep]
    order = src[np.argsort(keys, kind="stable")]
    return ids[order], data[order]


@dataclass(frozen=True)
class FuzzResult:
    frames: int
    sent: int
    delivered: int
    mixed: int
    incomplete: int
    cpu_s: float


def run(
    frames: int, seed: int, dup: float = 0.01, reorder: float = 0.01, loss: float = 0.0, batch: int = 400
) -> FuzzResult:
    """Fuzz ``frames`` frames (about; a quarter as many samples are sent) through the assembler
    in batches of ``batch`` frames; mixed counts the delivered samples not equal to the one sent
    at their block time."""
    rng = np.random.default_rng(seed)
    sent = sent_samples(frames // 4, seed)
    ids, data = garble(*frames_of(sent), rng, dup, reorder, loss)
    asm = PdoAssembler(LAYOUT)
    lengths = np.full(ids.size, 8)
    t = time.process_time()
    got = SampleBatch.concat(
        [
            asm.feed_frames(ids[a : a + batch], data[a : a + batch], lengths[a : a + batch])
            for a in range(0, ids.size, batch)
        ]
    )
    cpu = time.process_time() - t
    return FuzzResult(int(ids.size), len(sent), len(got), mixed(got, sent), asm.incomplete, cpu)


def mixed(got: SampleBatch, sent: SampleBatch) -> int:
    """Delivered samples that are not, field for field, the sample sent at their block time."""
    k = got.time_us.astype(np.int64) // PERIOD_US
    inside = (k < len(sent)) & (got.time_us.astype(np.int64) % PERIOD_US == 0)
    kk = np.where(inside, k, 0)
    same = (
        inside
        & (got.seq == sent.seq[kk])
        & (got.status == sent.status[kk])
        & np.all(got.dv == sent.dv[kk], axis=1)
        & np.all(got.dth == sent.dth[kk], axis=1)
    )
    return int(np.count_nonzero(~same))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=2_000_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dup", type=float, default=0.01, help="share of frames repeated 0-3 frames later")
    ap.add_argument("--reorder", type=float, default=0.01, help="share of frames moved 1-3 frames later")
    ap.add_argument("--loss", type=float, default=0.0, help="share of frames lost")
    args = ap.parse_args(argv)
    r = run(args.frames, args.seed, args.dup, args.reorder, args.loss)
    print(
        f"{r.frames:,} frames ({r.sent:,} samples sent, {args.dup:.1%} repeated, {args.reorder:.1%} moved 1-3 "
        f"frames, {args.loss:.1%} lost): "
        f"{r.delivered:,} delivered, {r.mixed} mixed, {r.incomplete:,} dropped as incomplete; "
        f"{r.frames / r.cpu_s:,.0f} frames/s of CPU"
    )
    return 0 if r.mixed == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
