"""UART parser fuzz: at least 50 MB of garbled SINS-R1 streams (2 %, 20 % and 50 % of frames
garbled: flipped bytes, cut frames and headers, inserted junk; ``tests/line_noise.py``) through
``FrameParser`` in seeded chunks; prints frames delivered, dropped, intact frames given up, and
the parser's CPU time, and fails if any delivered frame is not one that was sent. Then the
parser's speed on a clean stream against a plain numpy decode of the same chunks.

    python -m bench.fuzz_uart [--megabytes 60] [--seed 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sinsbench.protocol.crc import crc16_rows
from sinsbench.protocol.uart_framing import IMU_FRAME, FrameParser, decode_imu_payloads, encode_imu
from tests.line_noise import FuzzResult, fuzz

from .common import machine, table
from .speed import _batch

FRACTIONS = (0.02, 0.2, 0.5)
PIECE_FRAMES = 100_000  # ~4 MB a piece


def garbled(megabytes: float, seed: int) -> list[tuple[float, FuzzResult]]:
    """``megabytes`` of garbled stream, split evenly over :data:`FRACTIONS`, in pieces."""
    out = []
    per = megabytes * 1e6 / len(FRACTIONS)
    for k, frac in enumerate(FRACTIONS):
        total = FuzzResult()
        piece = 0
        while total.bytes_in < per:
            r = fuzz(PIECE_FRAMES, frac, seed + 1000 * k + 10 * piece)
            for name in vars(total):
                setattr(total, name, getattr(total, name) + getattr(r, name))
            piece += 1
        out.append((frac, total))
    return out


def _baseline(data: bytes, chunk: int) -> None:
    """The plain numpy decode the parser is measured against: each chunk cut at frame bounds
    (known here, not found), sync and CRC checked, payloads decoded; no state, no resync."""
    step = chunk // IMU_FRAME * IMU_FRAME
    for k in range(0, len(data), step):
        g = np.frombuffer(data[k : k + step], np.uint8).reshape(-1, IMU_FRAME)
        crc = g[:, -2].astype(np.uint16) | (g[:, -1].astype(np.uint16) << 8)
        ok = (g[:, 0] == 0xA5) & (g[:, 1] == 0x5A) & (crc16_rows(g[:, 2:-2]) == crc)
        decode_imu_payloads(g[ok, 4:-2])


def clean_speed(n: int = 200_000, chunk: int = 4096, repeats: int = 3) -> tuple[float, float]:
    """Frames a second, (parser, numpy baseline), best of ``repeats``, on a clean stream fed in
    ``chunk``-byte reads (a 1000 Hz line brings ~1.8 kB in 20 ms)."""
    data = encode_imu(_batch(n))
    best_p = best_b = 0.0
    for _ in range(repeats):
        p = FrameParser()
        t = time.process_time()
        for k in range(0, len(data), chunk):
            p.feed(data[k : k + chunk])
        best_p = max(best_p, n / (time.process_time() - t))
        assert p.stats.imu_frames == n and p.stats.dropped == 0
        t = time.process_time()
        _baseline(data, chunk)
        best_b = max(best_b, n / (time.process_time() - t))
    return best_p, best_b


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--megabytes", type=float, default=60.0, help="garbled stream to fuzz, MB (≥ 50)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    print(f"machine: {machine()}\n")
    rows = []
    foreign = 0
    for frac, r in garbled(args.megabytes, args.seed):
        foreign += r.foreign
        rows.append(
            [
                f"{100 * frac:.0f} %",
                f"{r.bytes_in / 1e6:.1f} MB",
                f"{r.sent:,}",
                f"{r.garbled:,}",
                f"{r.delivered:,}",
                f"{r.dropped:,}",
                f"{r.intact_lost:,} ({100 * r.intact_lost / r.sent:.2f} %)",
                f"{r.foreign}",
                f"{r.cpu_s:.1f} s ({r.bytes_in / 1e6 / r.cpu_s:.0f} MB/s)",
            ]
        )
    head = ["garbled", "stream", "frames sent", "garbled", "delivered", "dropped", "intact given up", "foreign", "CPU"]
    print(table(head, rows))
    p, b = clean_speed()
    print(f"\nclean stream, 4 kB reads: parser {p:,.0f} frames/s, numpy baseline {b:,.0f} frames/s ({p / b:.2f})")
    if foreign:
        print(f"FAIL: {foreign} delivered frames were never sent")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
