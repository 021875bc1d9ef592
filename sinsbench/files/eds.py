"""Reading an EDS file (CiA 306) into the :class:`~sinsbench.protocol.od.ObjectDictionary`: the
file found (the shipped ``profiles/sins-r1.eds`` or a profile's own), read as bounded text, checked
to be an EDS, imported by canopen, its raw ``LowLimit``/``HighLimit`` read (canopen skips REAL32
limits) and every object of the ICD's dictionary checked to be there. A bad file is a
:class:`~sinsbench.errors.ConfigError` naming it (exit 3), never a traceback. The dictionary
itself, and how values are coded on the wire, are :mod:`sinsbench.protocol.od`'s."""

from __future__ import annotations

import configparser
from functools import lru_cache
from pathlib import Path

import canopen
from canopen.objectdictionary import ODArray, ODRecord, ODVariable

from sinsbench.errors import ConfigError
from sinsbench.files.resources import profiles_dir
from sinsbench.files.tomlcheck import load_toml, read_text_file
from sinsbench.protocol.od import (
    DEVICE_NAME,
    IDENTITY,
    REAL32,
    UNSIGNED8,
    Entry,
    ObjectDictionary,
    ObjectMap,
)


def default_eds() -> Path:
    """The shipped SINS-R1 EDS."""
    return profiles_dir() / "sins-r1.eds"


MAX_EDS_BYTES = 4 << 20
"""The largest EDS read (4 MiB; the SINS-R1 one is ~30 KiB)."""

REQUIRED_OBJECTS = (DEVICE_NAME, IDENTITY)
"""The communication objects an EDS must describe, besides every object of :attr:`ObjectMap.in_eds`."""


@lru_cache(maxsize=1)
def _shipped_objects() -> ObjectMap:
    """The shipped device profile's ``[objects]`` (what :func:`load_od` names without a profile),
    read from its table here, since the profile's loader (which checks it) builds on this module."""
    table = load_toml(profiles_dir() / "sins-r1.toml")["objects"]
    return ObjectMap(**{k: int(table[k]) for k in ObjectMap.KEYS})


def _read_eds_text(path: Path) -> str:
    """The EDS as text; ConfigError naming the file for a missing, unreadable or binary one."""
    return read_text_file(path, "an EDS", MAX_EDS_BYTES, "a CANopen EDS, INI text")


def _parse_ini(path: Path, text: str) -> configparser.RawConfigParser:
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


def load_od(
    eds: Path | None = None, node_id: int = 0x20, uart: bool = False, objects: ObjectMap | None = None
) -> ObjectDictionary:
    """Read the object dictionary from an EDS (default: the shipped SINS-R1 one), its manufacturer
    objects named by ``objects`` (default: the shipped profile's ``[objects]``; a device profile
    passes its own, :meth:`~sinsbench.files.device_profile.DeviceProfile.od`).

    A file that is missing, binary, not INI text, not an EDS (no ``[FileInfo]``, ``[DeviceInfo]``,
    ``[MandatoryObjects]``), that canopen cannot import, or that lacks an object of the ICD's
    dictionary (:data:`REQUIRED_OBJECTS`, :attr:`ObjectMap.in_eds`) raises
    :class:`~sinsbench.files.tomlcheck.ConfigError` naming the file (the CLI's exit 3), never a traceback."""
    path = Path(eds) if eds is not None else default_eds()
    try:
        st = path.stat()
        stamp = (st.st_mtime_ns, st.st_size)  # a file rewritten in place is read again
    except OSError:
        stamp = (0, 0)  # reading it names the problem
    return _load_od(path, stamp, node_id, uart, objects or _shipped_objects())


@lru_cache(maxsize=16)
def _load_od(path: Path, stamp: tuple[int, int], node_id: int, uart: bool, objects: ObjectMap) -> ObjectDictionary:
    import io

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
    absent += [f"0x{i:04X} (the profile's objects.{key})" for key, i in objects.in_eds if i not in od]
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
        dtype = int(var.data_type or 0)
        entries[(var.index, sub)] = Entry(
            var.index, sub, var.name, dtype, var.access_type, var.default, lo, hi, bool(var.pdo_mappable)
        )

    for index in od:
        obj = od[index]
        if isinstance(obj, ODVariable):
            add(obj, 0, f"{index:04X}")
        elif isinstance(obj, (ODRecord, ODArray)):
            for sub in obj:
                add(obj[sub], sub, f"{index:04X}sub{sub:X}")
    if uart:
        entries[objects.stream_state] = Entry(*objects.stream_state, "Streaming state", UNSIGNED8, "rw", 1, 0, 1, False)
    info = cp["DeviceInfo"]
    bitrates = frozenset(
        int(k.split("_", 1)[1]) * 1000
        for k, v in info.items()
        if k.startswith("BaudRate_") and k.split("_", 1)[1].isdigit() and v.strip() == "1"
    )
    try:
        tpdos = int(info.get("NrOfTXPDO", "0"), 0)
    except ValueError:
        raise ConfigError(f"{path}: [DeviceInfo] NrOfTXPDO = {info.get('NrOfTXPDO')!r} is not a number") from None
    return ObjectDictionary(entries, path, objects, node_id, bitrates, tpdos)
