"""The wire codecs: CRC, UART framing under abuse, the sequence tracker, the EDS against the ICD."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sinsbench.files.device_profile import load_profile
from sinsbench.files.eds import load_od
from sinsbench.files.tomlcheck import ConfigError
from sinsbench.protocol.crc import crc16, crc16_rows
from sinsbench.protocol.od import REAL32, UNSIGNED8, UNSIGNED16, UNSIGNED32, VISIBLE_STRING
from sinsbench.protocol.samples import SampleBatch, SequenceTracker
from sinsbench.protocol.uart_framing import (
    IMU_FRAME,
    Frame,
    FrameParser,
    encode_imu,
    encode_read,
    encode_result,
    encode_value,
)


def batch(n: int, start: int = 0) -> SampleBatch:
    rng = np.random.default_rng(start)
    idx = np.arange(start, start + n)
    return SampleBatch(
        (idx % 65536).astype(np.uint16),
        ((idx * 5000) % 2**32).astype(np.uint32),
        rng.integers(-(2**31), 2**31, (n, 3)).astype(np.int32),
        rng.integers(-(2**31), 2**31, (n, 3)).astype(np.int32),
        rng.integers(0, 256, n).astype(np.uint16),
        np.round(rng.uniform(-40, 80, n), 2),
    )


def test_crc16_ccitt_false_check_value() -> None:
    assert crc16(b"123456789") == 0x29B1  # the catalogue's check value for CRC-16/CCITT-FALSE
    rows = np.frombuffer(b"123456789" * 4, np.uint8).reshape(4, 9)
    assert list(crc16_rows(rows)) == [0x29B1] * 4


def _crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE by its definition, one bit at a time (the reference of both below)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


@pytest.mark.parametrize("n", [64, 600])  # crc16_rows: per row below 512 rows, the numpy table above
@pytest.mark.parametrize("width", [0, 1, 2, 38, 41, 255])
def test_the_scalar_crc_and_the_vectorised_one_agree(width: int, n: int) -> None:
    """One frame (binascii.crc_hqx from 0xFFFF) and many at once (the numpy table) give the same
    CRC for every row, and both are the definition's."""
    rows = np.random.default_rng(width).integers(0, 256, (n, width), dtype=np.uint8)
    vectorised = [int(c) for c in crc16_rows(rows)]
    assert vectorised == [crc16(r.tobytes()) for r in rows]
    assert vectorised[:64] == [_crc16_bitwise(r.tobytes()) for r in rows[:64]]
    assert crc16(memoryview(rows[0].tobytes())) == crc16(bytearray(rows[0].tobytes())) == vectorised[0]


def test_imu_frame_layout_is_the_icd_table() -> None:
    b = batch(1)
    frame = encode_imu(b)
    assert len(frame) == IMU_FRAME and frame[:4] == b"\xa5\x5a\x01\x24"
    seq, t, dvx, dvy, dvz, gx, gy, gz, status, temp, res = struct.unpack("<HI3i3iHhH", frame[4:40])
    assert (seq, t, status, res) == (b.seq[0], b.time_us[0], b.status[0], 0)
    assert [dvx, dvy, dvz] == list(b.dv[0]) and [gx, gy, gz] == list(b.dth[0])
    assert temp == round(b.temperature_c[0] * 100)
    assert struct.unpack("<H", frame[40:])[0] == crc16(frame[2:40])


@settings(max_examples=60, deadline=None)
@given(cuts=st.lists(st.integers(0, 30 * IMU_FRAME), max_size=20))
def test_any_split_of_the_stream_gives_the_same_samples(cuts: list[int]) -> None:
    b = batch(30)
    data = encode_imu(b)
    p = FrameParser()
    out, last = [], 0
    for c in [*sorted(cuts), len(data)]:
        out.append(p.feed(data[last:c])[0])
        last = max(last, c)
    got = SampleBatch.concat(out)
    assert got.equal_samples(b) and np.allclose(got.temperature_c, b.temperature_c)
    assert p.stats.bad_crc == 0 and p.stats.resyncs == 0


def test_garbage_truncation_and_bad_crc_are_dropped_and_counted() -> None:
    b = batch(100)
    data = bytearray(encode_imu(b))
    data[10 * IMU_FRAME + 20] ^= 0x10  # frame 10: payload bit flip -> bad CRC
    data[20 * IMU_FRAME + 41] ^= 0x01  # frame 20: CRC byte flip
    stream = (
        bytes(data[: 50 * IMU_FRAME])
        + b"\x00\x11\xa5\x22 noise \xa5"  # garbage, including lone sync halves
        + bytes(data[50 * IMU_FRAME : 50 * IMU_FRAME + 17])  # frame 50 truncated...
        + encode_value(7, 0x1008, 0, b"SINS-R1")  # ...and a reply frame right after it
        + bytes(data[51 * IMU_FRAME :])
    )
    p = FrameParser()
    got, others = p.feed(stream)
    expect = np.setdiff1d(np.arange(100), [10, 20, 49, 50])
    assert got.equal_samples(b[expect])
    assert len(others) == 1 and others[0].address() == (7, 0x1008, 0) and others[0].body == b"SINS-R1"
    assert p.stats.bad_crc == 3  # 10 and 20, and the truncated 50 (its 42 bytes run into the reply)
    assert p.stats.unconfirmed == 1  # 49 checks, but garbage follows it where a sync should be
    assert p.stats.imu_frames == 96 and p.stats.resyncs >= 3 and p.stats.garbage_bytes > 0
    assert p.stats.dropped == 4


VALUE_1008 = encode_value(7, 0x1008, 0, b"SINS-R1")


@pytest.mark.parametrize(
    ("head", "counter"),
    [
        (b"\xa5\x5a\x90\xff", "bad_header"),  # a VALUE cannot carry 255 bytes (a value is 32 at most)
        (b"\xa5\x5a\x91\x09", "bad_header"),  # a RESULT is 8 bytes, never 9
        (b"\xa5\x5a\x77\x04", "bad_header"),  # no such type
        (encode_imu(batch(1))[:4], "truncated"),  # a legal IMU header whose 36 bytes never came
        (encode_imu(batch(1))[:12], "truncated"),  # an IMU frame cut inside its payload
        (encode_imu(batch(1))[:30], "bad_crc"),  # ... so late that its 42 bytes are all here
        (encode_value(3, 0x1008, 0, b"S" * 32)[:8], "truncated"),  # a long reply cut short
        (encode_value(3, 0x2300, 8, b"\x01")[:7], "bad_crc"),  # a short one: it ends in the next
    ],
)
def test_a_reply_behind_a_garbled_header_is_delivered_at_once(head: bytes, counter: str) -> None:
    """The parser never waits on a length it has not verified: the reply behind the garbled or
    cut header comes out of this very feed, and the dropped frame is counted by why."""
    p = FrameParser()
    got, others = p.feed(head + VALUE_1008)
    assert len(got) == 0 and others == [Frame(0x90, VALUE_1008[4:-2])]
    assert getattr(p.stats, counter) == 1 and p.stats.dropped == 1
    assert p.stats.resyncs == 1 and p.stats.garbage_bytes == len(head)


def test_a_cut_frame_whose_crc_checks_by_chance_is_not_taken() -> None:
    """A frame cut short and run into the next one, where the next one's bytes that land in the
    cut one's CRC field happen to check (1 in 65536; made so here): the next frame starts inside
    the cut one, runs past its end and checks too, so the cut one is dropped (truncated) and the
    whole ones delivered, at once or, while the next is still arriving, once it is here."""
    b = batch(3)
    cut = 20
    head = encode_imu(b[:1])[:cut]
    nxt = encode_imu(b[1:2])
    # the cut frame's CRC field is the next frame's bytes 20-21 (the top of its dv Z): set them
    crc = crc16(head[2:] + nxt[: IMU_FRAME - cut - 2])
    top = int(b.dv[1, 2]) & 0xFFFF | crc << 16
    b.dv[1, 2] = top - (1 << 32) if top >= 1 << 31 else top
    stream = head + encode_imu(b[1:])
    fake = stream[:IMU_FRAME]
    assert crc16(fake[2:40]) == struct.unpack("<H", fake[40:])[0]  # the cut one checks
    p = FrameParser()
    got, _ = p.feed(stream)
    assert got.equal_samples(b[1:]) and p.stats.truncated == 1 and p.stats.dropped == 1
    p = FrameParser()
    got1, _ = p.feed(stream[: cut + IMU_FRAME - 3])
    got2, _ = p.feed(stream[cut + IMU_FRAME - 3 :])
    assert len(got1) == 0 and SampleBatch.concat([got1, got2]).equal_samples(b[1:])
    assert p.stats.truncated == 1


def test_a_frame_with_junk_after_it_is_not_taken() -> None:
    """A frame that checks but is followed by neither a sync nor the end of what came may hold
    inserted junk that checks by chance: it is dropped and counted (``unconfirmed``)."""
    b = batch(3)
    data = encode_imu(b)
    p = FrameParser()
    got, others = p.feed(data[:IMU_FRAME] + b"\x00\x13" + data[IMU_FRAME:] + VALUE_1008)
    assert got.equal_samples(b[1:]) and len(others) == 1 and p.stats.unconfirmed == 1


@pytest.mark.parametrize("length", [4, 5, 36])
def test_every_legal_value_length_is_a_frame(length: int) -> None:
    p = FrameParser()
    _, others = p.feed(encode_value(1, 0x1008, 0, bytes(range(length - 4))))
    assert len(others) == 1 and len(others[0].payload) == length and p.stats.dropped == 0


def test_reply_frames_decode() -> None:
    p = FrameParser()
    _, frames = p.feed(encode_read(1, 0x2100, 7) + encode_result(2, 0x2100, 7, 0x06090030))
    assert frames[0].address() == (1, 0x2100, 7)
    assert frames[1].code == 0x06090030


def test_sequence_tracker_wraps_and_counts() -> None:
    t = SequenceTracker()
    assert t.update(np.array([65533, 65534, 65535, 0, 1], np.uint16)) == 0
    assert t.update(np.array([4, 5], np.uint16)) == 2  # 2, 3 lost across batches
    assert t.update(np.array([5], np.uint16)) == 0 and t.discontinuities == 1  # a repeat
    assert t.lost == 2


# --- the EDS against the ICD tables ---------------------------------------------------------
ICD_ROWS = [  # (index, sub, type, access) straight from ICD §2 (the UART-only 0x2001 aside)
    (0x1008, 0, VISIBLE_STRING, "ro"),
    (0x1010, 1, UNSIGNED32, "rw"),
    (0x1011, 1, UNSIGNED32, "rw"),
    (0x1017, 0, UNSIGNED16, "rw"),
    *[(0x1018, s, UNSIGNED32, "ro") for s in range(1, 5)],
    (0x2000, 1, UNSIGNED16, "rw"),
    (0x2000, 2, REAL32, "ro"),
    (0x2000, 3, REAL32, "ro"),
    *[(0x2010, s, 0x4, "ro") for s in range(1, 7)],
    (0x2010, 7, UNSIGNED16, "ro"),
    (0x2010, 8, UNSIGNED16, "ro"),
    (0x2010, 9, UNSIGNED32, "ro"),
    (0x2011, 0, 0x3, "ro"),
    *[(0x2100, s, REAL32, "rw") for s in range(1, 22)],
    *[(0x2200, s, REAL32, "rw") for s in range(1, 31)],
    *[(0x2300, s, REAL32, "rw") for s in range(1, 7)],
    (0x2300, 7, UNSIGNED32, "rw"),
    (0x2300, 8, UNSIGNED8, "rw"),
    (0x2400, 1, UNSIGNED32, "ro"),
    (0x2400, 2, UNSIGNED16, "ro"),
    (0x2400, 3, UNSIGNED32, "ro"),
    (0x2400, 4, UNSIGNED32, "ro"),
]
ICD_RANGES = {  # write-check ranges, ICD §2
    **{(0x2100, s): (0.9, 1.1) for s in range(1, 7)},
    **{(0x2100, s): (-0.5, 0.5) for s in range(7, 10)},
    **{(0x2100, s): (-0.05, 0.05) for s in range(10, 22)},
    **{(0x2200, s): (0.9, 1.1) for s in range(1, 7)},
    **{(0x2200, s): (-1e-3, 1e-3) for s in range(7, 10)},
    **{(0x2200, s): (-0.05, 0.05) for s in range(10, 22)},
    **{(0x2200, s): (-1e-4, 1e-4) for s in range(22, 31)},
    **{(0x2300, s): (-0.05, 0.05) for s in range(1, 4)},
    **{(0x2300, s): (-1e-4, 1e-4) for s in range(4, 7)},
}


def test_the_eds_is_the_icd() -> None:
    od = load_od()
    for index, sub, dtype, access in ICD_ROWS:
        e = od.entry(index, sub)
        assert e.data_type == dtype, (hex(index), sub)
        assert e.writable == ("w" in access), (hex(index), sub)
    for (index, sub), (lo, hi) in ICD_RANGES.items():
        e = od.entry(index, sub)
        assert (e.low, e.high) == (lo, hi), (hex(index), sub)
    assert od.entry(0x1008, 0).default == "SINS-R1"
    assert od.entry(0x2000, 2).default == pytest.approx(1e-6) and od.entry(0x2000, 3).default == pytest.approx(1e-9)
    # the TPDO mapping objects say what ICD §4 says
    maps = [[od.entry(0x1A00 + k, i).default for i in range(1, od.entry(0x1A00 + k, 0).default + 1)] for k in range(4)]
    assert maps == [
        [0x20100120, 0x20100220],
        [0x20100320, 0x20100420],
        [0x20100520, 0x20100620],
        [0x20100710, 0x20100810, 0x20100920],
    ]
    assert [od.entry(0x1800 + k, 1).default for k in range(4)] == [0x1A0, 0x2A0, 0x3A0, 0x4A0]  # 0x180+ID ...
    assert (0x2001, 0) in load_od(uart=True) and (0x2001, 0) not in od


def test_the_device_profile_and_its_errors(tmp_path) -> None:
    prof = load_profile()
    assert prof.name == "SINS-R1" and prof.uart_reply_timeout_s == 0.05 and prof.can_node_id == 0x20
    assert prof.is_preop_only(0x2100, 13) and prof.is_preop_only(0x2000, 1) and not prof.is_preop_only(0x2300, 1)
    text = prof.path.read_text()
    for old, new, key in [
        ("node_id = 0x20", "node_id = 300", "canopen.node_id"),
        ("baudrate = 921600\n", "", "uart.baudrate"),
        ("rates_hz = [100, 200, 400, 1000]", "rates_hz = [100, -200]", "sampling.rates_hz"),
        ('eds = "sins-r1.eds"', 'eds = "nope.eds"', "'eds'"),
        ("heartbeat_ms = 100", "heartbeat_ms = 100\nheartbeet = 1", "canopen.heartbeet"),
    ]:
        bad = tmp_path / "p.toml"
        (tmp_path / "sins-r1.eds").write_text((prof.eds).read_text())
        bad.write_text(text.replace(old, new))
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            load_profile(bad)
