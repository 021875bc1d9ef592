"""Writing corrections into the block and proving they landed; putting back what was there when
they did not. Nothing is left half-written: every outcome says which set the block now holds —
the complete new one or the complete old one, read back — or that it could not be read.

* :func:`write_corrections`: 0x2300 subs 1–6 (the corrections), 7 (session stamp), 8 = 1
  (apply); all read back and compared as the REAL32 values the block stores.
* :func:`fold_corrections`: add the corrections to the lab biases (0x2100/0x2200 subs 7–9),
  store, verify values, CRC and revision, then clear 0x2300 so nothing is applied twice. Needs
  pre-operational; the full set is backed up to disk first.
* :func:`restore_coefficients`: write a whole set, store and verify (``sinsbench coeffs restore``).

After any failure (an abort, a link that stops answering, a power cut between two writes) the
block is first waited for (it may be rebooting), then read: if it already holds the new values
the write is done; otherwise the old ones are put back (0x2300 by writing them; a coefficient
set by restoring the stored bank or storing the backup) and read back.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .coefficients import CoefficientSet, Corrections

WAIT_FOR_BLOCK_S = 5.0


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
        holds_set: ``"new"``, ``"old"`` or ``"unknown"``.
    """

    ok: bool
    rolled_back: bool
    message: str
    holds: dict[str, object] | None
    holds_set: str = "unknown"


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
        plain = [v.item() if hasattr(v, "item") else v for v in values]  # no numpy reprs in the message
        raise VerifyError(f"0x2300 reads back {back}, not {plain}")


def wait_for_block(link, timeout_s: float = WAIT_FOR_BLOCK_S) -> int | None:
    """Wait until the block answers again (after a reboot, say); its power-on counter, or None."""
    end = time.monotonic() + timeout_s
    while True:
        try:
            return int(link.read(0x2400, 4))
        except Exception:
            if time.monotonic() > end:
                return None
            time.sleep(0.1)


def _recover_2300(link, new: list[float | int], old: list[float | int], first: str) -> WriteOutcome:
    if wait_for_block(link) is None:
        return WriteOutcome(
            False,
            False,
            f"{first}; the block does not answer: its 0x2300 is unknown, check it "
            "before launch (0x2300 is volatile: a block that restarts comes up with none applied)",
            None,
            "unknown",
        )
    try:
        now = _read_2300(link)
        if now == new:
            return WriteOutcome(
                True, False, f"{first}; but the block holds the new values, read back and verified", _holds(now), "new"
            )
        _write_2300(link, old)
        return WriteOutcome(
            False, True, f"{first}; the previous 0x2300 values were put back and verified", _holds(old), "old"
        )
    except Exception as exc:
        try:
            held = _read_2300(link)
        except Exception:
            held = None
        which = "new" if held == new else "old" if held == old else "unknown"
        return WriteOutcome(
            False,
            False,
            f"{first}; putting the previous values back failed too ({exc}): the "
            f"block's 0x2300 holds the {which} set" + ("" if which != "unknown" else ", check it before launch"),
            None if held is None else _holds(held),
            which,
        )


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
        return WriteOutcome(
            True, False, "corrections written and verified in 0x2300 (applied: sub 8 = 1)", _holds(new), "new"
        )
    except Exception as exc:
        return _recover_2300(link, new, old, f"the write-back failed ({exc})")


def put_back_corrections(link, previous: tuple[Corrections, int, int]) -> WriteOutcome:
    """Write ``previous`` (corrections, stamp, apply) back to 0x2300 and verify it."""
    old = _corr_values(*previous)
    return _recover_2300(link, [], old, "the write-back was interrupted")


def _write_set(link, cs: CoefficientSet) -> None:
    for sub, v in enumerate(cs.accel_od(), start=1):
        link.write(0x2100, sub, v)
    for sub, v in enumerate(cs.gyro_od(), start=1):
        link.write(0x2200, sub, v)


def _holds_stored(link, target: CoefficientSet, revision: int) -> bool:
    """Whether the block's stored and RAM sets are ``target`` at ``revision`` (read back)."""
    back = link.read_coefficients()
    return (
        back.accel_od() == target.accel_od()
        and back.gyro_od() == target.gyro_od()
        and link.read(0x2400, 3) == target.crc32()
        and link.read(0x2400, 2) == revision
    )


def restore_coefficients(link, cs: CoefficientSet, backup: CoefficientSet) -> WriteOutcome:
    """Write a whole set, store it and verify (values, CRC, revision + 1); on failure leave the
    block holding ``backup`` (the stored set before), verified. Pre-operational (the caller)."""
    target, old = cs.as_float32(), backup.as_float32()
    rev = int(link.read(0x2400, 2))
    try:
        _write_set(link, target)
        link.store()
        if not _holds_stored(link, target, (rev + 1) & 0xFFFF):
            raise VerifyError("what the block holds after the store is not the set written")
        return WriteOutcome(
            True,
            False,
            f"coefficients stored and verified (revision {rev + 1}, CRC 0x{target.crc32():08X})",
            {"crc": target.crc32(), "revision": rev + 1},
            "new",
        )
    except Exception as exc:
        first = f"storing the new set failed ({exc})"
    if wait_for_block(link) is None:
        return WriteOutcome(
            False, False, f"{first}; the block does not answer: read its set and CRC before launch", None, "unknown"
        )
    try:
        link.stop_stream()  # a block that rebooted may stream again (UART)
        stored_crc, now_rev = int(link.read(0x2400, 3)), int(link.read(0x2400, 2))
        if stored_crc == target.crc32() and now_rev == (rev + 1) & 0xFFFF and _holds_stored(link, target, now_rev):
            return WriteOutcome(
                True,
                False,
                f"{first}; but the new set is stored (revision {now_rev}, CRC "
                f"0x{stored_crc:08X}), read back and verified",
                {"crc": stored_crc, "revision": now_rev},
                "new",
            )
        if stored_crc == old.crc32():
            link.restore()  # RAM from the stored (old) bank: nothing new is stored, nothing to store again
            if _holds_stored(link, old, now_rev):
                return WriteOutcome(
                    False,
                    True,
                    f"{first}; the block still stores the previous set (revision "
                    f"{now_rev}, CRC 0x{stored_crc:08X}); RAM restored from it and verified",
                    {"crc": stored_crc, "revision": now_rev},
                    "old",
                )
        _write_set(link, old)
        link.store()
        rev2 = int(link.read(0x2400, 2))
        if _holds_stored(link, old, rev2):
            return WriteOutcome(
                False,
                True,
                f"{first}; the previous set was stored again and verified (revision {rev2}, CRC 0x{old.crc32():08X})",
                {"crc": old.crc32(), "revision": rev2},
                "old",
            )
        raise VerifyError("the previous set does not read back")
    except Exception as exc:
        return WriteOutcome(
            False,
            False,
            f"{first}; putting the previous set back failed too ({exc}): read the block's set and CRC before launch",
            None,
            "unknown",
        )


def fold_corrections(
    link,
    lab: CoefficientSet,
    corrections: Corrections,
    backup_path: Path,
    previous: tuple[Corrections, int, int] | None = None,
) -> WriteOutcome:
    """Fold the corrections into the lab biases and store (see the module doc). ``previous`` is
    what 0x2300 held before the session (put back if the fold fails after clearing it)."""
    backup_path.write_text(lab.to_toml(), encoding="utf-8")
    folded = CoefficientSet(
        replace(lab.accel, bias=lab.accel.bias + corrections.f_b),
        replace(lab.gyro, bias=lab.gyro.bias + corrections.g_b),
        lab.F,
    )
    problems = folded.range_violations()
    if problems:
        return WriteOutcome(
            False,
            False,
            "folding would put biases out of range: " + "; ".join(problems) + "; nothing was stored",
            None,
            "old",
        )
    outcome = restore_coefficients(link, folded, lab)
    if not outcome.ok:
        return outcome
    cleared = _corr_values(Corrections(), 0, 0)
    try:
        _write_2300(link, cleared)
    except Exception as exc:
        back = _recover_2300(link, cleared, cleared, f"clearing 0x2300 after the fold failed ({exc})")
        if back.holds_set == "unknown":
            return WriteOutcome(
                False,
                False,
                f"the folded set is stored, but {back.message}: the corrections "
                "may be applied twice; write 0x2300 sub 8 = 0 before launch",
                outcome.holds,
                "unknown",
            )
    return WriteOutcome(
        True,
        False,
        f"corrections folded into the lab biases and stored; {outcome.message}; "
        f"0x2300 cleared; backup of the previous set: {backup_path}",
        outcome.holds,
        "new",
    )
