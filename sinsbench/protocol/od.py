"""The SINS-R1 object dictionary, read from the shipped EDS (``profiles/sins-r1.eds``), and the
encoding of its values on the wire (little-endian, ICD §2).

The EDS is the single source of the dictionary for both the drivers and the virtual block: types,
access, defaults and the write-check ranges (``LowLimit``/``HighLimit``; canopen's importer skips
REAL32 limits, so they are read here). 0x2001 (streaming state) is UART-only and so is not in the
EDS; :func:`load_od` adds it for the UART link.
"""

from __future__ import annotations

import configparser
import math
import re
import struct
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import canopen
from canopen.objectdictionary import ODArray, ODRecord, ODVariable

from sinsbench.files.resources import profiles_dir
from sinsbench.protocol.abort import NO_OBJECT, NO_SUBINDEX, OUT_OF_RANGE, WRONG_LENGTH, ParameterError

# CANopen data type codes (CiA 301).
INTEGER16, INTEGER32 = 0x3, 0x4
UNSIGNED8, UNSIGNED16, UNSIGNED32 = 0x5, 0x6, 0x7
REAL32, VISIBLE_STRING = 0x8, 0x9

_FORMATS = {INTEGER16: "<h", INTEGER32: "<i", UNSIGNED8: "<B", UNSIGNED16: "<H", UNSIGNED32: "<I", REAL32: "<f"}
MAX_STRING = 32

STORE_SIGNATURE = 0x65766173  # "save"
RESTORE_SIGNATURE = 0x64616F6C  # "load"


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


@dataclass(frozen=True)
class ObjectDictionary:
    """The entries by (index, sub); variables at top level have sub 0."""

    entries: dict[tuple[int, int], Entry]
    eds_path: Path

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


def default_eds() -> Path:
    """The shipped SINS-R1 EDS."""
    return profiles_dir() / "sins-r1.eds"


MAX_EDS_BYTES = 4 << 20
"""The largest EDS read (4 MiB; the SINS-R1 one is ~30 KiB)."""

REQUIRED_OBJECTS = (0x1008, 0x1018, 0x2000, 0x2010, 0x2100, 0x2200, 0x2300, 0x2400)
"""The objects of the ICD's dictionary (§2) an EDS must describe (0x2001 is UART-only)."""


def _read_eds_text(path: Path) -> str:
    """The EDS as text; ConfigError naming the file for a missing, unreadable or binary one."""
    from sinsbench.files.tomlcheck import read_text_file

    return read_text_file(path, "an EDS", MAX_EDS_BYTES, "a CANopen EDS, INI text")


def _parse_ini(path: Path, text: str) -> configparser.RawConfigParser:
    from sinsbench.files.tomlcheck import ConfigError

    cp = configparser.RawConfigParser()
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    try:
        cp.read_string(text, str(path))
    except configparser.Error as exc:
        first = str(exc).splitlines()[0]
        raise ConfigError(f"{path}: not an EDS (expected a CANopen EDS, INI sections and keys): {first}") from None
    missing = [sec for sec in ("FileInfo", "DeviceInfo", "MandatoryObjects") if not cp.has_section(sec)]
    if missing:
        raise ConfigError(f"{path}: not an EDS (expected a CANopen EDS): it has no [{missing[0]}] section")
    return cp


def _raw_limits(cp: configparser.RawConfigParser) -> dict[str, tuple[str | None, str | None]]:
    out = {}
    for sec in cp.sections():
        if cp.has_option(sec, "LowLimit") or cp.has_option(sec, "HighLimit"):
            out[sec.upper()] = (cp.get(sec, "LowLimit", fallback=None), cp.get(sec, "HighLimit", fallback=None))
    return out


@lru_cache(maxsize=8)
def load_od(eds: Path | None = None, node_id: int = 0x20, uart: bool = False) -> ObjectDictionary:
    """Read the object dictionary from an EDS (default: the shipped SINS-R1 one).

    A file that is missing, binary, not INI text, not an EDS (no ``[FileInfo]``, ``[DeviceInfo]``,
    ``[MandatoryObjects]``), that canopen cannot import, or that lacks an object of the ICD's
    dictionary (:data:`REQUIRED_OBJECTS`) raises :class:`~sinsbench.files.tomlcheck.ConfigError` naming
    the file (the CLI's exit 3), never a traceback."""
    import io

    from sinsbench.files.tomlcheck import ConfigError

    path = Path(eds) if eds is not None else default_eds()
    text = _read_eds_text(path)
    cp = _parse_ini(path, text)
    source = io.StringIO(text)
    source.name = "od.eds"  # canopen picks the format by the name; the content was checked above
    try:
        od = canopen.import_od(source, node_id)
    except RecursionError:
        raise ConfigError(f"{path}: not an EDS canopen can read (nested too deeply)") from None
    except Exception as exc:  # canopen raises ValueError, KeyError, ObjectDictionaryError, ... for a bad EDS
        raise ConfigError(f"{path}: not an EDS canopen can read: {type(exc).__name__}: {exc}") from None
    absent = [f"0x{i:04X}" for i in REQUIRED_OBJECTS if i not in od]
    if absent:
        raise ConfigError(f"{path}: the EDS lacks object(s) {', '.join(absent)} of the SINS-R1 dictionary (ICD §2)")
    try:
        limits = _raw_limits(cp)
    except configparser.Error as exc:
        raise ConfigError(f"{path}: a LowLimit/HighLimit cannot be read: {exc}") from None
    entries: dict[tuple[int, int], Entry] = {}

    def add(var: ODVariable, sub: int, section: str) -> None:
        lo_s, hi_s = limits.get(section.upper(), (None, None))
        conv = float if var.data_type == REAL32 else (lambda s: int(s, 0))
        try:
            lo, hi = (None if lo_s is None else conv(lo_s)), (None if hi_s is None else conv(hi_s))
        except ValueError:
            raise ConfigError(f"{path}: [{section}] LowLimit/HighLimit {lo_s!r}/{hi_s!r} is not a number") from None
        entries[(var.index, sub)] = Entry(
            var.index, sub, var.name, var.data_type, var.access_type, var.default, lo, hi, bool(var.pdo_mappable)
        )

    for index in od:
        obj = od[index]
        if isinstance(obj, ODVariable):
            add(obj, 0, f"{index:04X}")
        elif isinstance(obj, (ODRecord, ODArray)):
            for sub in obj:
                add(obj[sub], sub, f"{index:04X}sub{sub:X}")
    if uart:
        entries[(0x2001, 0)] = Entry(0x2001, 0, "Streaming state", UNSIGNED8, "rw", 1, 0, 1, False)
    return ObjectDictionary(entries, path)


def parse_address(text: str) -> tuple[int, int]:
    """``"0x2300:1"`` or ``"2300sub1"`` → (0x2300, 1); a bare index means sub 0."""
    m = re.fullmatch(r"(?:0x)?([0-9A-Fa-f]{4})(?:(?::|sub)(\d+|0x[0-9A-Fa-f]+))?", text.strip())
    if not m:
        raise ValueError(f"not an OD address: {text!r} (expected e.g. 0x2300:1)")
    return int(m.group(1), 16), int(m.group(2), 0) if m.group(2) else 0
