"""The CAN bus budget of the sample stream: what share of a bus the TPDOs need (pure; no I/O).

A classical CAN data frame with an 11-bit identifier and ``n`` data bytes is, before bit
stuffing, ``47 + 8 n`` bits: SOF 1, identifier 11, RTR 1, IDE 1, r0 1, DLC 4, data ``8 n``,
CRC 15, CRC delimiter 1, ACK slot and delimiter 2, EOF 7, plus the 3-bit intermission before
the next frame (ISO 11898-1). Stuffing (a complementary bit after five equal ones) covers SOF to
the end of the CRC, ``34 + 8 n`` bits, so at worst it adds ``(34 + 8 n - 1) // 4`` bits
(the well-known bound): an 8-byte frame is 111 bits unstuffed and **135 bits worst case**.

The budget is taken at the worst case, not at a "typical" stuffing: the SINS-R1's counts are
small signed integers whose upper bytes are all zeros or all ones, the patterns that stuff
most, so its real frames sit near the worst case (:func:`stuffed_frame_bits` gives a frame's
exact length: a still virtual block's TPDOs measure 118–126 bits, mean 122, where random data
would be 114). At 1000 Hz the four 8-byte TPDOs are
4000 frames/s: 444 kbit/s unstuffed, 540 kbit/s worst case — 54 % of 1 Mbit/s, 108 % of
500 kbit/s.

A stream is refused when its worst case exceeds :data:`BUS_LOAD_LIMIT` of the bit rate: the
TPDOs (COB-IDs 0x180+ID … 0x480+ID) win arbitration over the SDOs (0x580+ID, 0x600+ID) and the
heartbeat (0x700+ID), so on a bus near full the write-back's SDO replies are the frames that
wait.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from sinsbench.errors import UsageError

BUS_LOAD_LIMIT = 0.90
"""The largest worst-case share of the bit rate the stream may take (the rest: SDO, heartbeat, EMCY)."""
HEARTBEAT_DLC = 1
"""A CiA 301 heartbeat frame carries one byte (the NMT state)."""


class BusBudgetError(UsageError):
    """The bus cannot carry the stream (the CLI's exit 2: a configuration to change)."""


def frame_bits(dlc: int) -> tuple[int, int]:
    """(bits unstuffed, bits with the worst-case stuffing) of a classical CAN data frame with an
    11-bit identifier and ``dlc`` data bytes, the 3-bit intermission included."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"a classical CAN frame carries 0–8 data bytes, not {dlc}")
    plain = 47 + 8 * dlc
    stuffable = 34 + 8 * dlc
    return plain, plain + (stuffable - 1) // 4


@dataclass(frozen=True)
class BusLoad:
    """The load a stream puts on a bus.

    Attributes:
        bitrate: the bus bit rate, bit/s.
        frames_per_s: frames per second.
        bits_per_s: bits per second unstuffed (the least any data could take).
        bits_per_s_worst: bits per second with the worst-case stuffing of every frame.
    """

    bitrate: int
    frames_per_s: float
    bits_per_s: float
    bits_per_s_worst: float

    @property
    def share(self) -> float:
        """Unstuffed share of the bit rate (0.44 = 44 %)."""
        return self.bits_per_s / self.bitrate

    @property
    def share_worst(self) -> float:
        """Worst-case share of the bit rate."""
        return self.bits_per_s_worst / self.bitrate

    def describe(self) -> str:
        return (
            f"{self.frames_per_s:g} frames/s, {self.bits_per_s_worst / 1e3:.0f} kbit/s worst case "
            f"({self.bits_per_s / 1e3:.0f} kbit/s unstuffed): {self.share_worst:.0%} of {self.bitrate / 1e3:g} kbit/s"
        )


def stream_load(
    pdo_dlcs: Iterable[int], rate_hz: float, bitrate: int, heartbeat_period_s: float | None = None
) -> BusLoad:
    """The load of a sample stream: one frame of each of ``pdo_dlcs`` data bytes per sample at
    ``rate_hz`` (Hz) on a bus of ``bitrate`` bit/s, and a heartbeat every ``heartbeat_period_s``
    seconds (None or 0: none)."""
    if bitrate <= 0:
        raise ValueError(f"a bit rate must be positive, not {bitrate}")
    if rate_hz < 0:
        raise ValueError(f"a sample rate must not be negative, not {rate_hz}")
    bits = [frame_bits(d) for d in pdo_dlcs]
    frames = rate_hz * len(bits)
    plain = rate_hz * sum(b[0] for b in bits)
    worst = rate_hz * sum(b[1] for b in bits)
    if heartbeat_period_s:
        hb_plain, hb_worst = frame_bits(HEARTBEAT_DLC)
        frames += 1.0 / heartbeat_period_s
        plain += hb_plain / heartbeat_period_s
        worst += hb_worst / heartbeat_period_s
    return BusLoad(bitrate, frames, plain, worst)


def check_stream_fits(load: BusLoad, limit: float = BUS_LOAD_LIMIT) -> None:
    """BusBudgetError, with the figure, when the stream's worst case exceeds ``limit`` of the bus."""
    if load.share_worst > limit:
        need = load.bits_per_s_worst / limit
        raise BusBudgetError(
            f"the bus cannot carry the stream: {load.describe()}, over the {limit:.0%} the stream may take "
            f"(the SDO write-back and the heartbeat need the rest); it needs at least {need / 1e3:.0f} kbit/s, "
            "or a lower sample rate (0x2000 sub 1)"
        )


CRC15_POLY = 0x4599
"""The CAN CRC-15 generator polynomial (x¹⁵ + x¹⁴ + x¹⁰ + x⁸ + x⁷ + x⁴ + x³ + 1)."""


def _bits(value: int, n: int) -> list[int]:
    return [(value >> (n - 1 - i)) & 1 for i in range(n)]


def stuffed_frame_bits(can_id: int, data: bytes) -> int:
    """The exact length in bits of a classical data frame with an 11-bit ``can_id`` and ``data``
    on the wire: the stuffed SOF…CRC, then the 13 unstuffed bits after it (CRC delimiter, ACK,
    EOF) and the 3-bit intermission."""
    if not 0 <= can_id <= 0x7FF:
        raise ValueError(f"0x{can_id:X} is not an 11-bit identifier")
    if len(data) > 8:
        raise ValueError(f"a classical CAN frame carries 0–8 data bytes, not {len(data)}")
    head = [0, *_bits(can_id, 11), 0, 0, 0, *_bits(len(data), 4)]
    for b in data:
        head += _bits(b, 8)
    crc = 0
    for bit in head:
        top = ((crc >> 14) & 1) ^ bit
        crc = (crc << 1) & 0x7FFF
        if top:
            crc ^= CRC15_POLY
    stream = head + _bits(crc, 15)
    stuffed, run, last = 0, 0, -1
    for bit in stream:
        if bit == last:
            run += 1
        else:
            last, run = bit, 1
        if run == 5:
            stuffed += 1
            last, run = 1 - bit, 1  # the stuff bit starts the next run
    return len(stream) + stuffed + 13
