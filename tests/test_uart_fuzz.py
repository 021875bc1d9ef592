"""The UART parser under a garbled line: every frame it delivers is one that was sent, every frame
sent intact is delivered (but for the ones the resynchronisation rule gives up, counted), and every
frame it drops is counted. A seeded fuzz of a few MB and a hypothesis search over small streams;
the 50 MB run is ``bench/fuzz_uart.py``."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sinsbench.protocol.samples import SampleBatch
from sinsbench.protocol.uart_framing import IMU_FRAME, FrameParser, encode_frame, encode_imu, encode_value
from tests.line_noise import KINDS, Garbler, fuzz


@pytest.mark.parametrize(("fraction", "seed"), [(0.02, 11), (0.2, 12), (0.5, 13)])
def test_a_garbled_stream_never_yields_a_frame_that_was_not_sent(fraction: float, seed: int) -> None:
    r = fuzz(40_000, fraction, seed)  # ~1.6 MB each
    assert r.bytes_in > 1_500_000 and abs(r.garbled / r.sent - fraction) < 0.02
    assert r.foreign == 0
    # what was garbled is lost, and a little more: a frame followed by no sync (junk, a cut sync)
    assert r.sent - r.garbled - r.intact_lost <= r.delivered <= r.sent - r.garbled + r.garbled // 10
    assert r.intact_lost <= 0.05 * r.garbled
    # every frame that did not come out is counted as dropped (a garbled frame may count twice:
    # its cut header and its rest)
    assert r.dropped >= r.sent - r.delivered - r.garbled // 10


def _imu_frames(n: int, seed: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    i = np.arange(n)
    blob = encode_imu(
        SampleBatch(
            i.astype(np.uint16),
            (i * 5000).astype(np.uint32),
            rng.integers(-(2**31), 2**31, (n, 3)).astype(np.int32),
            rng.integers(-(2**31), 2**31, (n, 3)).astype(np.int32),
            np.zeros(n, np.uint16),
            np.full(n, 25.0),
        )
    )
    return [blob[k : k + IMU_FRAME] for k in range(0, len(blob), IMU_FRAME)]


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    fraction=st.sampled_from([0.1, 0.3, 0.6, 1.0]),
    cuts=st.lists(st.integers(0, 2000), max_size=12),
)
def test_any_garbling_in_any_split_delivers_only_frames_sent_in_order(
    seed: int, fraction: float, cuts: list[int]
) -> None:
    """Forty frames (IMU and replies), garbled, fed in any split: what comes out is a
    subsequence of what was sent, and the reply at the end is never held back by what came
    before it."""
    frames = _imu_frames(40, seed % 1000)
    frames[7] = encode_value(9, 0x1008, 0, b"SINS-R1")
    frames[23] = encode_value(10, 0x2300, 8, b"\x01")
    last = encode_value(11, 0x2400, 2, b"\x07\x00")
    line = Garbler(fraction, seed).frames(frames) + last
    p = FrameParser()
    samples: list[bytes] = []
    replies: list[bytes] = []
    prev = 0
    for c in [*sorted(cuts), len(line)]:
        imu, others = p.feed(line[prev:c])
        prev = max(prev, c)
        if len(imu):
            blob = encode_imu(imu)
            samples += [blob[k : k + IMU_FRAME] for k in range(0, len(blob), IMU_FRAME)]
        replies += [encode_frame(f.ftype, f.payload) for f in others]
    assert replies and replies[-1] == last  # the reply behind the garbage comes out with the last byte
    for got in (samples, replies):  # in the order sent (within each kind), each at most once
        it = iter([*frames, last])
        assert all(g in it for g in got)


def test_the_garbler_makes_each_kind_and_changes_what_it_garbles() -> None:
    frames = _imu_frames(3000, 5)
    g = Garbler(0.3, 5)
    out = [g.frame(f) for f in frames]
    assert set(g.counts.garbled) == set(KINDS) and min(g.counts.garbled.values()) > 250
    assert sum(o != f for o, f in zip(out, frames, strict=True)) == g.counts.total_garbled
