"""The SINS-R1 object dictionary, read from the shipped EDS (``profiles/sins-r1.eds``), and the
encoding of its values on the wire (little-endian, ICD §2).

The EDS is the single source of the dictionary for both the drivers and the virtual block: types,
access, defaults, the write-check ranges (``LowLimit``/``HighLimit``; canopen's importer skips
REAL32 limits, so they are read here; :attr:`ObjectDictionary.ranges`), the LSBs and the default
rate (0x2000's defaults), the heartbeat default (0x1017), the TPDO mapping (0x1800–, 0x1A00–;
:meth:`ObjectDictionary.tpdo_mapping`), the bit rates and the number of TPDOs (``[DeviceInfo]``).
The manufacturer objects are named by the device profile's ``[objects]`` table
(:class:`ObjectMap`, every one checked to be in the EDS); the CiA 301 communication objects the
ICD uses are named here, once each. The streaming-state object (ICD 0x2001) is UART-only and so
is not in the EDS; :func:`load_od` adds it for the UART link at ``[objects] stream``.
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sinsbench.core.coefficients import ACCEL_SUBS, GYRO_SUBS, Ranges
from sinsbench.protocol.abort import NO_OBJECT, NO_SUBINDEX, OUT_OF_RANGE, WRONG_LENGTH, ParameterError

# CANopen data type codes (CiA 301).
INTEGER16, INTEGER32 = 0x3, 0x4
UNSIGNED8, UNSIGNED16, UNSIGNED32 = 0x5, 0x6, 0x7
REAL32, VISIBLE_STRING = 0x8, 0x9

_FORMATS = {INTEGER16: "<h", INTEGER32: "<i", UNSIGNED8: "<B", UNSIGNED16: "<H", UNSIGNED32: "<I", REAL32: "<f"}
MAX_STRING = 32

STORE_SIGNATURE = 0x65766173  # "save"
RESTORE_SIGNATURE = 0x64616F6C  # "load"

# The CiA 301 communication objects the ICD uses (ICD §2, §4), named once.
ERROR_REGISTER = 0x1001
DEVICE_NAME = 0x1008
STORE = (0x1010, 1)
"""Store parameters, sub 1 "save all" (:data:`STORE_SIGNATURE`)."""
RESTORE = (0x1011, 1)
"""Restore default parameters, sub 1 "restore the lab coefficients" (:data:`RESTORE_SIGNATURE`)."""
HEARTBEAT = 0x1017
"""Producer heartbeat time, ms."""
IDENTITY = 0x1018
VENDOR_ID, PRODUCT_CODE, REVISION_NUMBER, SERIAL_NUMBER = ((IDENTITY, s) for s in range(1, 5))
"""0x1018 subs 1–4."""
TPDO_COMMUNICATION = 0x1800
"""TPDO ``k`` (0-based) communication parameter is ``TPDO_COMMUNICATION + k``; sub 1 its COB-ID."""
TPDO_MAPPING = 0x1A00
"""TPDO ``k`` mapping parameter is ``TPDO_MAPPING + k``; sub 0 the count, subs 1.. the entries."""
COB_ID_SUB = 1
PDO_INVALID = 0x80000000
"""COB-ID bit 31: the PDO is not valid (not sent)."""


def _plain(value: Any) -> Any:
    """A numpy scalar as the Python number it holds (a message shows ``0.3``, not ``np.float64(0.3)``)."""
    return value.item() if hasattr(value, "item") and getattr(value, "shape", None) == () else value


@dataclass(frozen=True)
class Entry:
    """One OD entry.

    Attributes:
        index, sub: address.
        name: parameter name.
        data_type: CANopen type code.
        access: ``ro``, ``rw``, ``const``, ...
        default: default value (Python number or str), or None.
        low, high: write-check range, or None.
        pdo_mappable: whether it may be mapped into a PDO.
    """

    index: int
    sub: int
    name: str
    data_type: int
    access: str
    default: Any
    low: float | None
    high: float | None
    pdo_mappable: bool

    @property
    def writable(self) -> bool:
        return "w" in self.access

    @property
    def size(self) -> int | None:
        """Encoded size in bytes (None for strings)."""
        fmt = _FORMATS.get(self.data_type)
        return struct.calcsize(fmt) if fmt else None

    def encode(self, value: Any) -> bytes:
        """Value → wire bytes; raises ParameterError(OUT_OF_RANGE) for what the type cannot hold."""
        if self.data_type == VISIBLE_STRING:
            data = str(value).encode("ascii", "replace")
            return data[:MAX_STRING]
        fmt = _FORMATS[self.data_type]
        try:
            if self.data_type == REAL32:
                return struct.pack(fmt, float(value))
            return struct.pack(fmt, int(value))
        except (struct.error, OverflowError, ValueError, TypeError):
            raise ParameterError(
                OUT_OF_RANGE, self.index, self.sub, f"{_plain(value)!r} does not fit the entry's type"
            ) from None

    def decode(self, data: bytes) -> Any:
        """Wire bytes → value; raises ParameterError(WRONG_LENGTH) for a wrong length."""
        if self.data_type == VISIBLE_STRING:
            return bytes(data).split(b"\0", 1)[0].decode("ascii", "replace")
        fmt = _FORMATS[self.data_type]
        if len(data) != struct.calcsize(fmt):
            raise ParameterError(WRONG_LENGTH, self.index, self.sub)
        return struct.unpack(fmt, bytes(data))[0]

    def check_range(self, value: Any) -> None:
        """Raise ParameterError(OUT_OF_RANGE) for NaN, infinity or a value outside [low, high]."""
        if self.data_type == REAL32 and not math.isfinite(value):
            raise ParameterError(OUT_OF_RANGE, self.index, self.sub, f"{_plain(value)!r} is not a finite number")
        if (self.low is not None and value < self.low) or (self.high is not None and value > self.high):
            raise ParameterError(
                OUT_OF_RANGE,
                self.index,
                self.sub,
                f"{_plain(value)!r} is outside [{self.low:g}, {self.high:g}] for {self.name}",
            )


class _Address:
    """One sub of one of :class:`ObjectMap`'s objects, read on a map as its ``(index, sub)``:
    ``_Address("record", 2)`` on a map ``o`` is ``(o.record, 2)``."""

    def __init__(self, key: str, sub: int) -> None:
        self.key, self.sub = key, sub

    def __get__(self, objects: ObjectMap, owner: type | None = None) -> tuple[int, int]:
        return (getattr(objects, self.key), self.sub)


@dataclass(frozen=True)
class ObjectMap:
    """The manufacturer objects of the ICD's dictionary (§2) by what they hold. Their indices are
    the device profile's ``[objects]`` table (each one checked to be in the EDS); what each sub
    holds is the ICD's, named here. Addresses are ``(index, sub)`` pairs: ``link.read(*o.apply)``.

    Attributes:
        sampling: rate (sub 1, Hz), dv LSB (sub 2, m/s), dth LSB (sub 3, rad).
        stream: streaming state, UART only (sub 0: 1 streams).
        sample: the sample, subs 1–9 (dv X..Z, dth X..Z, sequence, status word, block time).
        temperature: block temperature, 0.01 °C (sub 0).
        accelerometer, gyro: the coefficient set (layout: :mod:`sinsbench.core.coefficients`).
        corrections: the volatile pre-launch corrections: f_b subs 1–3, g_b 4–6, stamp 7, apply 8.
        record: lab date 1, coefficient revision 2, CRC-32 3, power-on counter 4.
    """

    sampling: int
    stream: int
    sample: int
    temperature: int
    accelerometer: int
    gyro: int
    corrections: int
    record: int

    KEYS = ("sampling", "stream", "sample", "temperature", "accelerometer", "gyro", "corrections", "record")
    """The profile's ``[objects]`` keys, in this order."""
    SAMPLE_FIELDS = 9
    """0x2010-style sample subs 1..9."""
    SEQUENCE_SUB, STATUS_SUB, TIME_SUB = 7, 8, 9
    STAMP_SUB, APPLY_SUB = 7, 8

    @property
    def in_eds(self) -> tuple[tuple[str, int], ...]:
        """(key, index) of the objects an EDS must describe (all but the UART-only stream state)."""
        return tuple((k, getattr(self, k)) for k in self.KEYS if k != "stream")

    rate, dv_lsb, dth_lsb = (_Address("sampling", sub) for sub in (1, 2, 3))
    stream_state = _Address("stream", 0)
    status_word = _Address("sample", STATUS_SUB)
    temperature_value = _Address("temperature", 0)
    stamp, apply = (_Address("corrections", sub) for sub in (STAMP_SUB, APPLY_SUB))
    lab_date, revision, crc, power_on = (_Address("record", sub) for sub in (1, 2, 3, 4))


@dataclass(frozen=True)
class ObjectDictionary:
    """The entries by (index, sub); variables at top level have sub 0. ``objects`` names the
    manufacturer objects; ``node_id`` is the one ``$NODEID`` was resolved with."""

    entries: dict[tuple[int, int], Entry]
    eds_path: Path
    objects: ObjectMap
    node_id: int = 0x20
    bitrates: frozenset[int] = frozenset()
    """Bit rates the EDS's ``[DeviceInfo]`` supports (``BaudRate_<kbit/s>=1``), bit/s."""
    tpdo_count: int = 0
    """``[DeviceInfo] NrOfTXPDO``."""

    def entry(self, index: int, sub: int) -> Entry:
        """The entry, or ParameterError with the ICD's 'no such object / sub-index' code."""
        e = self.entries.get((index, sub))
        if e is not None:
            return e
        if any(k[0] == index for k in self.entries):
            raise ParameterError(NO_SUBINDEX, index, sub)
        raise ParameterError(NO_OBJECT, index, sub)

    def __contains__(self, key: tuple[int, int]) -> bool:
        return key in self.entries

    def default(self, index: int, sub: int = 0) -> Any:
        """The EDS's ``DefaultValue`` of an entry."""
        return self.entry(index, sub).default

    def highest_sub(self, index: int) -> int:
        """The last sub of an object (0 for a variable); ParameterError when there is none."""
        subs = [k[1] for k in self.entries if k[0] == index]
        if not subs:
            raise ParameterError(NO_OBJECT, index, 0)
        return max(subs)

    def tpdo_mapping(self) -> list[tuple[int, list[int]]]:
        """The TPDO mapping as the EDS's defaults give it (for :attr:`node_id`): per TPDO
        (0x1800 + k, 0x1A00 + k for k < :attr:`tpdo_count`) its COB-ID and its mapping entries
        (``index << 16 | sub << 8 | bits``), invalid PDOs left out."""
        out = []
        for k in range(self.tpdo_count):
            cob = int(self.default(TPDO_COMMUNICATION + k, COB_ID_SUB))
            if cob & PDO_INVALID:
                continue
            n = int(self.default(TPDO_MAPPING + k, 0))
            out.append((cob, [int(self.default(TPDO_MAPPING + k, i)) for i in range(1, n + 1)]))
        return out

    def limits(self, index: int, subs: range) -> tuple[tuple[float, float], ...]:
        """``(LowLimit, HighLimit)`` of these subs of an object; ParameterError(OUT_OF_RANGE) naming
        the EDS when one has none."""
        out = []
        for sub in subs:
            e = self.entry(index, sub)
            if e.low is None or e.high is None:
                raise ParameterError(OUT_OF_RANGE, index, sub, f"{self.eds_path} gives {e.name} no LowLimit/HighLimit")
            out.append((float(e.low), float(e.high)))
        return tuple(out)

    @property
    def ranges(self) -> Ranges:
        """The ICD's write-check ranges of the coefficient set and the corrections, from the EDS."""
        o = self.objects
        return Ranges(
            self.limits(o.accelerometer, range(1, ACCEL_SUBS + 1)),
            self.limits(o.gyro, range(1, GYRO_SUBS + 1)),
            self.limits(o.corrections, range(1, 7)),
        )


def parse_address(text: str) -> tuple[int, int]:
    """``"0x2300:1"`` or ``"2300sub1"`` → (0x2300, 1); a bare index means sub 0 (an example
    address, not a fact)."""
    m = re.fullmatch(r"(?:0x)?([0-9A-Fa-f]{4})(?:(?::|sub)(\d+|0x[0-9A-Fa-f]+))?", text.strip())
    if not m:
        raise ValueError(f"not an OD address: {text!r} (expected e.g. 0x2300:1)")
    return int(m.group(1), 16), int(m.group(2), 0) if m.group(2) else 0
