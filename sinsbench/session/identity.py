"""Is the device on the link the block the profile describes? Decided by what the ICD fixes, not
by what one maker happens to put in 0x1018.

The ICD fixes the device name (0x1008), the LSBs (0x2000 subs 2, 3) and the object layout: the
coefficient, correction and record objects with their subs, and on CANopen a TPDO mapping that
carries every 0x2010 sample field once at its ICD width (which TPDO carries which field is read
from the block, as the ICD asks, and may differ). It does not fix the vendor id or the product
code (0x1018 subs 1, 2): a profile may pin them (``vendor_id``, ``product_code``), and only then
are they checked. Anything else that differs raises :class:`WrongDeviceError` (exit 8) saying
what differed and which profile key would describe this block. Pure: the link's reads are
passed in.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from sinsbench.errors import WrongDeviceError
from sinsbench.files.eds import load_od
from sinsbench.protocol import abort
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.od import (
    COB_ID_SUB,
    PRODUCT_CODE,
    TPDO_COMMUNICATION,
    TPDO_MAPPING,
    VENDOR_ID,
    ObjectDictionary,
)

__all__ = [
    "WrongDeviceError",
    "can_probes",
    "check_identity",
    "check_mapping",
    "layout_probes",
    "probe_layout",
    "read_identity",
]


def layout_probes(od: ObjectDictionary) -> tuple[tuple[int, int], ...]:
    """The last sub of each object the session uses, as the EDS has them (SINS-R1: 0x2100 sub 21,
    0x2200 sub 30, 0x2300 sub 8, 0x2400 sub 4): a block that lacks one is not of this layout."""
    o = od.objects
    return tuple((i, od.highest_sub(i)) for i in (o.accelerometer, o.gyro, o.corrections, o.record))


def can_probes(od: ObjectDictionary) -> tuple[tuple[int, int], ...]:
    """CANopen: the TPDO communication and mapping objects (ICD §4), as many as the EDS has."""
    k = range(od.tpdo_count)
    return tuple((TPDO_COMMUNICATION + i, COB_ID_SUB) for i in k) + tuple((TPDO_MAPPING + i, 0) for i in k)


def check_identity(ident: Any, profile: Any) -> None:
    """Compare a block's identity (:class:`sinsbench.link.BlockIdentity`) with the profile.

    Raises:
        WrongDeviceError: naming every entry that differs and the profile key that describes it.
    """
    diffs: list[str] = []
    if ident.name != profile.device_name:
        diffs.append(
            f"its 0x1008 device name is {ident.name!r}, the profile's device_name is {profile.device_name!r}"
        )
    o = profile.objects
    for what, (index, sub), got, want, key, unit in (
        ("dv LSB", o.dv_lsb, ident.dv_lsb, profile.dv_lsb, "sampling.dv_lsb_m_s", "m/s"),
        ("dth LSB", o.dth_lsb, ident.dth_lsb, profile.dth_lsb, "sampling.dth_lsb_rad", "rad"),
    ):
        # REAL32 on the wire: equal to the profile's value to float32 precision
        if not (isinstance(got, (int, float)) and math.isclose(got, want, rel_tol=1e-6)):
            diffs.append(
                f"its {what} (0x{index:04X} sub {sub}) is {got!r} {unit}, the profile's {key} is {want:g} {unit}"
            )
    for what, (index, sub), got, want, key in (
        ("vendor id", VENDOR_ID, ident.vendor_id, profile.vendor_id, "vendor_id"),
        ("product code", PRODUCT_CODE, ident.product_code, profile.product_code, "product_code"),
    ):
        if want is not None and got != want:
            diffs.append(
                f"its 0x{index:04X} {what} (sub {sub}) is 0x{got:08X}, the profile pins {key} = 0x{want:08X} "
                f"(set {key} = 0x{got:08X} in a profile for this maker, or remove the key: the ICD does not fix it)"
            )
    if diffs:
        raise WrongDeviceError(
            f"this block is not a {profile.name} as the profile {profile.path} describes it: " + "; ".join(diffs)
        )


def _absent(exc: ParameterError) -> WrongDeviceError | None:
    if exc.code in (abort.NO_OBJECT, abort.NO_SUBINDEX):
        return WrongDeviceError(
            f"this block has no 0x{exc.index:04X} sub {exc.sub} ({exc.message}): its object dictionary "
            "is not the ICD's layout"
        )
    return None


def read_identity(identity: Callable[[], Any]) -> Any:
    """``identity()`` (a link's :meth:`~sinsbench.link.BlockLink.identity`); a block that has no
    such object or sub-index is not of the ICD's layout (WrongDeviceError)."""
    try:
        return identity()
    except ParameterError as exc:
        wrong = _absent(exc)
        if wrong is not None:
            raise wrong from None
        raise


def probe_layout(read: Callable[[int, int], Any], can: bool = False, od: ObjectDictionary | None = None) -> None:
    """Read the last sub of every object the session uses (:func:`layout_probes`, and
    :func:`can_probes` on CANopen) of the dictionary ``od`` (default: the shipped profile's); a
    block that answers "no such object / sub-index" is not of this layout. Other refusals (a
    general error, a time-out) pass through as ParameterError."""
    od = od or load_od()
    for index, sub in layout_probes(od) + (can_probes(od) if can else ()):
        try:
            read(index, sub)
        except ParameterError as exc:
            wrong = _absent(exc)
            if wrong is not None:
                raise wrong from None
            raise


def check_mapping(mapping: Sequence[tuple[int, Sequence[int]]], od: ObjectDictionary) -> None:
    """A CANopen block's TPDO mapping (per valid TPDO: its COB-ID and its 0x1A0x entries,
    ``index << 16 | sub << 8 | bits``) must carry the sample object's subs 1–9 (ICD 0x2010, ``od``'s
    ``objects.sample``) once each at the widths of ``od`` (the EDS's), and nothing else.

    Raises:
        WrongDeviceError: naming the TPDO and the entry that is not the ICD's.
    """
    sample, fields = od.objects.sample, od.objects.SAMPLE_FIELDS
    seen: dict[int, int] = {}
    problems: list[str] = []
    for cob, entries in mapping:
        for m in entries:
            index, sub, bits = m >> 16, (m >> 8) & 0xFF, m & 0xFF
            where = f"the TPDO on 0x{cob & 0x7FF:03X} maps 0x{index:04X} sub {sub} ({bits} bits)"
            if index != sample or not 1 <= sub <= fields:
                problems.append(f"{where}: not a sample field of the ICD")
                continue
            size = od.entry(sample, sub).size
            if size is None or bits != 8 * size:
                problems.append(f"{where}: the ICD's is {8 * (size or 0)} bits")
            seen[sub] = seen.get(sub, 0) + 1
    missing = [s for s in range(1, fields + 1) if s not in seen]
    twice = [s for s, n in seen.items() if n > 1]
    if missing:
        problems.append(f"0x{sample:04X} subs {missing} are mapped in no TPDO")
    if twice:
        problems.append(f"0x{sample:04X} subs {twice} are mapped more than once")
    if problems:
        last = TPDO_MAPPING + od.tpdo_count - 1
        raise WrongDeviceError(
            f"this block's TPDO mapping (0x{TPDO_MAPPING:04X}–0x{last:04X}) is not the ICD's: " + "; ".join(problems)
        )
