"""Writing corrections into the block and proving they landed; putting back what was there when
they did not. Nothing is left half-written: every outcome says what the block now holds.

* :func:`write_corrections`: 0x2300 subs 1–6 (the corrections), 7 (session stamp), 8 = 1
  (apply); all read back and compared as the REAL32 values the block stores.
* :func:`fold_corrections`: add the corrections to the lab biases (0x2100/0x2200 subs 7–9),
  store, verify values, CRC and revision, then clear 0x2300 so nothing is applied twice. Needs
  pre-operational; the full set is backed up to disk first.
* :func:`restore_coefficients`: write a whole set, store and verify (``sinsbench coeffs restore``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .coefficients import CoefficientSet, Corrections
from .protocol.abort import ParameterError


class VerifyError(Exception):
    """What was read back is not what was written."""


@dataclass(frozen=True)
class WriteOutcome:
    """What a write-back did.

    Attributes:
        ok: the new values are in the block, verified.
        rolled_back: they were not, and the previous values were put back (verified).
        message: plain words for the operator.
        holds: what the block holds now, read back (None when it could not be read).
    """

    ok: bool
    rolled_back: bool
    message: str
    holds: dict[str, object] | None


def _f32(x: float) -> float:
    return float(np.float32(x))


def _corr_values(c: Corrections, stamp: int, apply: int) -> list[float | int]:
    return [*(_f32(v) for v in c.f_b), *(_f32(v) for v in c.g_b), int(stamp), int(apply)]


def _read_2300(link) -> list[float | int]:
    c, stamp, apply = link.read_corrections()
    return [*(_f32(v) for v in c.f_b), *(_f32(v) for v in c.g_b), stamp, apply]


def _holds(values: list[float | int]) -> dict[str, object]:
    return {"f_b_m_s2": values[0:3], "g_b_rad_s": values[3:6], "stamp": values[6], "apply": values[7]}


def _write_2300(link, values: list[float | int]) -> None:
    for sub, v in enumerate(values, start=1):
        link.write(0x2300, sub, v)
    back = _read_2300(link)
    if back != list(values):
        raise VerifyError(f"0x2300 reads back {back}, not {list(values)}")


def write_corrections(
    link,
    corrections: Corrections,
    stamp: int,
    previous: tuple[Corrections, int, int],
) -> WriteOutcome:
    """Write and verify the pre-launch corrections; on any failure put ``previous`` back."""
    new = _corr_values(corrections, stamp, 1)
    old = _corr_values(*previous)
    try:
        _write_2300(link, new)
        return WriteOutcome(True, False, "corrections written and verified in 0x2300 (applied: sub 8 = 1)", _holds(new))
    except (ParameterError, VerifyError, OSError, Exception) as exc:  # any link failure: roll back
        first = f"the write-back failed ({exc})"
    try:
        _write_2300(link, old)
        return WriteOutcome(False, True, f"{first}; the previous 0x2300 values were put back and verified", _holds(old))
    except Exception as exc:
        try:
            now = _holds(_read_2300(link))
        except Exception:
            now = None
        return WriteOutcome(
            False,
            False,
            f"{first}; putting the previous values back failed too ({exc}): "
            "the block's 0x2300 is in an unknown state, check it before launch",
            now,
        )


def put_back_corrections(link, previous: tuple[Corrections, int, int]) -> WriteOutcome:
    """Write ``previous`` (corrections, stamp, apply) back to 0x2300 and verify it."""
    old = _corr_values(*previous)
    try:
        _write_2300(link, old)
        return WriteOutcome(False, True, "the previous 0x2300 values were put back and verified", _holds(old))
    except Exception as exc:
        return WriteOutcome(
            False,
            False,
            f"putting the previous 0x2300 values back failed ({exc}): check the block's 0x2300 before launch",
            None,
        )


def _write_set(link, cs: CoefficientSet) -> None:
    for sub, v in enumerate(cs.accel_od(), start=1):
        link.write(0x2100, sub, v)
    for sub, v in enumerate(cs.gyro_od(), start=1):
        link.write(0x2200, sub, v)


def _store_and_verify(link, cs: CoefficientSet, revision_before: int) -> None:
    link.store()
    back = link.read_coefficients()
    if back.accel_od() != cs.accel_od() or back.gyro_od() != cs.gyro_od():
        raise VerifyError("the coefficients read back differ from those written")
    crc, rev = link.read(0x2400, 3), link.read(0x2400, 2)
    if crc != cs.crc32():
        raise VerifyError(f"the stored CRC is 0x{crc:08X}, not 0x{cs.crc32():08X}")
    if rev != (revision_before + 1) & 0xFFFF:
        raise VerifyError(f"the coefficient revision is {rev}, not {revision_before + 1}")


def restore_coefficients(link, cs: CoefficientSet, backup: CoefficientSet) -> WriteOutcome:
    """Write a whole set, store it and verify; on failure write and store ``backup`` again.
    The block must be pre-operational (the caller stops the stream)."""
    target = cs.as_float32()
    rev = link.read(0x2400, 2)
    try:
        _write_set(link, target)
        _store_and_verify(link, target, rev)
        return WriteOutcome(
            True,
            False,
            f"coefficients stored and verified (revision {rev + 1}, CRC 0x{target.crc32():08X})",
            {"crc": target.crc32(), "revision": rev + 1},
        )
    except Exception as exc:
        first = f"storing the new set failed ({exc})"
    try:
        old = backup.as_float32()
        rev2 = link.read(0x2400, 2)
        _write_set(link, old)
        _store_and_verify(link, old, rev2)
        return WriteOutcome(
            False,
            True,
            f"{first}; the previous set was stored again and verified (CRC 0x{old.crc32():08X})",
            {"crc": old.crc32(), "revision": rev2 + 1},
        )
    except Exception as exc:
        return WriteOutcome(
            False,
            False,
            f"{first}; storing the previous set back failed too ({exc}): read the block's set and CRC before launch",
            None,
        )


def fold_corrections(link, lab: CoefficientSet, corrections: Corrections, backup_path: Path) -> WriteOutcome:
    """Fold the corrections into the lab biases and store (see the module doc)."""
    backup_path.write_text(lab.to_toml(), encoding="utf-8")
    folded = CoefficientSet(
        replace(lab.accel, bias=lab.accel.bias + corrections.f_b),
        replace(lab.gyro, bias=lab.gyro.bias + corrections.g_b),
        lab.F,
    )
    problems = folded.range_violations()
    if problems:
        return WriteOutcome(
            False, False, "folding would put biases out of range: " + "; ".join(problems) + "; nothing was stored", None
        )
    outcome = restore_coefficients(link, folded, lab)
    if not outcome.ok:
        return outcome
    try:
        _write_2300(link, _corr_values(Corrections(), 0, 0))
    except Exception as exc:
        return WriteOutcome(
            False,
            False,
            f"the folded set is stored, but clearing 0x2300 failed ({exc}): the "
            "corrections may be applied twice; write 0x2300 sub 8 = 0 before launch",
            outcome.holds,
        )
    return WriteOutcome(
        True,
        False,
        f"corrections folded into the lab biases and stored; {outcome.message}; "
        f"0x2300 cleared; backup of the previous set: {backup_path}",
        outcome.holds,
    )
