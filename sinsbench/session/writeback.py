"""Writing corrections into the block and proving they landed; putting back what was there when
they did not. The order of the writes is chosen so that whatever stops them (a power cut, a
pulled cable, Ctrl-C, a killed host) the block applies either nothing or one whole verified set —
never new values mixed with old ones — and every outcome says which (``holds_set``):

* ``"new"``: the session's set is in force, read back.
* ``"old"``: exactly what the block applied before the session, read back (put back, or never
  changed).
* ``"none"``: the block applies no pre-launch corrections (0x2300 sub 8 = 0, read back, or
  provable from the writes sent: nothing sent since the read-back could set it).
* ``"unknown"``: neither could be established; the message lists the values read or what the
  block may be applying.

:func:`write_corrections` writes 0x2300 in this order, on both links:

1. sub 8 (apply) = 0, read back: from here the block applies nothing, whatever its subs 1–7 hold;
2. subs 1–7 (the corrections, the session stamp);
3. all 8 read back (subs 1–7 the new values, sub 8 still 0);
4. sub 8 = 1, and all 8 read back again.

Until step 4 is sent the block applies nothing; after it, the whole set verified in step 3.

After any failure the block is waited for (it may be rebooting) and read. If it holds the new set
the write is done. Otherwise the previous set is put back in the same order (apply = 0 first,
the values, read back, then the previous apply flag, read back); when that cannot be verified the
block is left with apply = 0 (read back when it answers) and the outcome is ``unverified``.

The block's power-on counter (0x2400 sub 4) is read after every write. A block that restarted
has a new turn-on bias and a zeroed 0x2300 of its own: nothing estimated or read before the
restart is ever written to it. Only when a write sent before the restart landed after it (a
link's resend) is it undone, by apply = 0 and zeros (the block's own power-up state).

With the ``S±`` of a plan session (``scale``, 0x2100 subs 1–6: ``S+`` X, Y, Z, ``S-`` X, Y, Z;
ICD §2: pre-operational only, volatile until a store) the block must be pre-operational (the
caller stops the stream; an operational block answers 0x08000022 and nothing changes) and the
order is:

1. 0x2300 sub 8 (apply) = 0, read back;
2. 0x2100 subs 1–6 the new ``S±``, all six read back bit-exact;
3. 0x2300 as above (values, read back, apply = 1, read back), then the ``S±`` read back again.

Nothing is stored (0x1010): the lab set on flash stays the lab's and a power-up brings it back.
After any failure the previous ``S±`` are put back (apply = 0 first, read back) before the
previous 0x2300: the block holds the old ``S±`` with the old 0x2300, or the new with the new —
or, when that cannot be verified, the outcome is ``unverified`` with what was read.

* :func:`fold_corrections`: clear 0x2300 sub 8 (verified) first, then add the corrections to the
  lab biases (0x2100/0x2200 subs 7–9), store, verify values, CRC and revision, then zero 0x2300
  subs 1–7. The folded biases and an applied 0x2300 set are never in force together. Needs
  pre-operational; the full set is backed up to disk first.
* :func:`restore_coefficients`: write a whole set, store and verify (``sinsbench coeffs restore``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.errors import RestartedError, VerifyError
from sinsbench.protocol.od import ObjectMap

WAIT_FOR_BLOCK_S = 5.0
APPLY = ObjectMap.APPLY_SUB  # the corrections object's sub 8: apply the corrections


@dataclass(frozen=True)
class WriteOutcome:
    """What a write-back did.

    Attributes:
        ok: the new values are in the block, verified.
        rolled_back: they were not, and the previous values were put back (verified).
        message: plain words for the operator.
        holds: what the block holds now, read back (None when it could not be read).
        holds_set: ``"new"``, ``"old"``, ``"none"`` (applies nothing) or ``"unknown"``.
        unverified: the write-back failed and the block could not be brought back to the
            previous set, verified: it applies nothing or its state is unknown (session status
            ``unverified``, exit code 9).
        interrupted: the operator interrupted the write (Ctrl-C); the previous set was put back.
    """

    ok: bool
    rolled_back: bool
    message: str
    holds: dict[str, object] | None
    holds_set: str = "unknown"
    unverified: bool = False
    interrupted: bool = False


def _f32(x: float) -> float:
    return float(np.float32(x))


def _corr_values(c: Corrections, stamp: int, apply: int) -> list[float | int]:
    return [*(_f32(v) for v in c.f_b), *(_f32(v) for v in c.g_b), int(stamp), int(apply)]


ZERO_2300: list[float | int] = [0.0] * 6 + [0, 0]
"""0x2300 as a block powers up: no corrections, stamp 0, apply 0."""


def _read_2300(link) -> list[float | int]:
    c, stamp, apply = link.read_corrections()
    return [*(_f32(v) for v in c.f_b), *(_f32(v) for v in c.g_b), stamp, apply]


def _holds(values: list[float | int]) -> dict[str, object]:
    return {"f_b_m_s2": values[0:3], "g_b_rad_s": values[3:6], "stamp": values[6], "apply": values[7]}


def _which(held: list[float | int], new: list[float | int] | None, old: list[float | int]) -> str:
    """Name what the block holds: "new", "old", "none" (apply 0) or "unknown"."""
    if new is not None and held == new:
        return "new"
    if held == old:
        return "old"
    if held[7] == 0:
        return "none"
    return "unknown"


def _fmt(values: list[float | int]) -> str:
    return (
        f"f_b {[f'{v:.6g}' for v in values[0:3]]} m/s², g_b {[f'{v:.6g}' for v in values[3:6]]} rad/s, "
        f"stamp {values[6]}, apply {values[7]}"
    )


class _Writer:
    """0x2300 writes that check the power-on counter after each one, and remember what the block
    may be applying given what was sent (for when it can no longer be read)."""

    def __init__(self, link, power_on: int | None, old: list[float | int]) -> None:
        self.link = link
        self.power_on = power_on
        self.old = old
        self.maybe: set[str] = {"old" if old[7] else "none"}  # what the block may apply now
        self.target = "old"
        self.scale_touched = False  # a 0x2100 S± write was sent

    def check(self) -> None:
        if self.power_on is not None:
            now = int(self.link.read(*self.link.od.objects.power_on))
            if now != self.power_on:
                raise RestartedError(self.power_on, now)

    def write(self, sub: int, value: float | int) -> None:
        if sub == APPLY:
            self.maybe.add("none" if value == 0 else self.target)
        self.link.write(self.link.od.objects.corrections, sub, value)
        self.check()

    def put(self, target: list[float | int], name: str) -> None:
        """The safe order: apply 0 (read back), subs 1–7, all read back, then the apply flag."""
        self.target = name
        self.write(APPLY, 0)
        if int(self.link.read(*self.link.od.objects.apply)) != 0:
            raise VerifyError("0x2300 sub 8 does not read back 0")
        self.maybe = {"none"}  # nothing sent from here until the apply flag can make it apply
        for sub in range(1, 8):
            self.write(sub, target[sub - 1])
        want = [*target[:7], 0]
        back = _read_2300(self.link)
        self.check()
        if back != want:
            raise VerifyError(f"0x2300 reads back {_fmt(back)}, not {_fmt(want)}")
        if target[7]:
            self.write(APPLY, target[7])
            back = _read_2300(self.link)
            self.check()
            if back != list(target):
                raise VerifyError(f"0x2300 reads back {_fmt(back)}, not {_fmt(target)}")
            self.maybe = {name}


def wait_for_block(link, timeout_s: float = WAIT_FOR_BLOCK_S) -> int | None:
    """Wait until the block answers again (after a reboot, say); its power-on counter, or None."""
    end = time.monotonic() + timeout_s
    while True:
        try:
            return int(link.read(*link.od.objects.power_on))
        except Exception:
            if time.monotonic() > end:
                return None
            time.sleep(0.1)


def _unreadable(w: _Writer, first: str) -> WriteOutcome:
    """The block cannot be read: say what it may apply, from what was sent (a restart: nothing)."""
    maybe = w.maybe | {"none"}  # a block that restarted meanwhile applies nothing
    words = {"new": "the new set (verified before apply was set)", "old": "the previous set", "none": "nothing"}
    if maybe == {"none"}:
        return WriteOutcome(
            False,
            False,
            f"{first}; the block does not answer: block applies nothing (0x2300 sub 8 = 0 was read back "
            "and nothing sent since could set it; a restart clears it too); check it before launch",
            None,
            "none",
            unverified=True,
        )
    return WriteOutcome(
        False,
        False,
        f"{first}; the block does not answer: block state unknown: it applies "
        + " or ".join(words[m] for m in sorted(maybe))
        + "; check 0x2300 before launch",
        None,
        "unknown",
        unverified=True,
    )


def _after_restart(link, w: _Writer, now: int, first: str, new: list[float | int] | None) -> WriteOutcome:
    """The block restarted: write nothing from before; undo a write that landed after the restart."""
    why = (
        f"{first}; the block restarted (power-on count {w.power_on} → {now}): a new power-up has a new "
        "turn-on bias, so nothing estimated or read before it is written"
    )
    try:
        held = _read_2300(link)
        if int(link.read(*link.od.objects.power_on)) != now:
            raise RestartedError(now, int(link.read(*link.od.objects.power_on)))
    except Exception as exc:
        return _unreadable(_restarted_view(w, now), f"{why}; reading its 0x2300 failed ({exc})")
    if held == ZERO_2300:
        which = _which(held, new, w.old)
        return WriteOutcome(
            False, False, f"{why}; its own 0x2300 reads back zero, apply 0: block applies nothing", _holds(held), which
        )
    # a write sent before the restart landed after it (a link's resend): back to the power-up state
    w2 = _Writer(link, now, held)
    try:
        w2.put(ZERO_2300, "none")
        back = _read_2300(link)
    except Exception as exc:
        why = f"{why}; a write landed after the restart and clearing it failed ({exc})"
        return _settle_apply_zero(link, w2, new, w.old, why)
    return WriteOutcome(
        False,
        False,
        f"{why}; a write sent before the restart landed after it: cleared (apply 0 first, then zeros), "
        "read back: block applies nothing",
        _holds(back),
        _which(back, new, w.old),
    )


def _restarted_view(w: _Writer, now: int) -> _Writer:
    """The writer's view after a restart: the power-on count is ``now`` (nothing is sent)."""
    w2 = _Writer(w.link, now, w.old)
    w2.maybe = w.maybe | {"none"}
    return w2


def _settle_apply_zero(
    link, w: _Writer, new: list[float | int] | None, old: list[float | int], first: str
) -> WriteOutcome:
    """The last resort: apply = 0, read back when the block answers; the outcome is unverified
    unless what it then holds is the previous set after all."""
    try:
        w.write(APPLY, 0)
    except RestartedError as r:
        return _after_restart(link, w, r.now, first, new)
    except Exception:
        pass
    try:
        held = _read_2300(link)
    except Exception as exc:
        return _unreadable(w, f"{first}; setting apply = 0 could not be confirmed ({exc})")
    which = _which(held, new, old)
    if which in ("old", "new"):
        return WriteOutcome(
            which == "new",
            which == "old",
            f"{first}; but the block holds the {which} set, read back and verified",
            _holds(held),
            which,
        )
    if which == "none":
        return WriteOutcome(
            False,
            False,
            f"{first}: block applies nothing (0x2300 sub 8 = 0, read back; the values it holds are "
            f"neither set: {_fmt(held)}); do not launch on it before a session verifies a set",
            _holds(held),
            "none",
            unverified=True,
        )
    return WriteOutcome(
        False,
        False,
        f"{first}: block state unknown: values {_fmt(held)}; set 0x2300 sub 8 = 0 before launch",
        _holds(held),
        "unknown",
        unverified=True,
    )


def _recover_2300(
    link,
    w: _Writer,
    new: list[float | int] | None,
    old: list[float | int],
    first: str,
    wait_s: float = WAIT_FOR_BLOCK_S,
    scale: ScaleWrite | None = None,
) -> WriteOutcome:
    """After a failed write: accept the new set if it is there (``new`` not None), else put the
    previous one back in the safe order; failing that, apply = 0. With ``scale`` (a write that
    touched 0x2100's ``S±`` too) the set is the ``S±`` with 0x2300: "new" and "old" need both, the
    previous ``S±`` go back first (apply = 0 before them), and every outcome is made truthful about
    the ``S±`` (:func:`_scale_outcome`)."""

    def told(out: WriteOutcome) -> WriteOutcome:
        return out if scale is None else _scale_outcome(link, out, scale)

    now = wait_for_block(link, wait_s)
    if now is None:
        out = _unreadable(w, first)
        if w.scale_touched:
            return replace(
                out,
                holds_set="unknown",
                message=f"{out.message}; 0x2100's S± may be the new or the previous ones (a power-up brings "
                "back the stored set)",
            )
        return out
    if w.power_on is not None and now != w.power_on:
        return told(_after_restart(link, w, now, first, new))
    new_s, old_s = (None, None) if scale is None else (scale.new, scale.old)
    try:
        held = _read_2300(link)
        held_s = None if scale is None else tuple(_read_scale(link))
        w.check()
    except RestartedError as r:
        return told(_after_restart(link, w, r.now, first, new))
    except Exception:
        held, held_s = None, None
    s_and = "" if scale is None else "S± and "
    if held is not None and new is not None and held == new and held_s == new_s:
        what = "values" if scale is None else "S± and corrections"
        why = f"{first}; but the block holds the new {what}, read back and verified"
        return WriteOutcome(True, False, why, _with_scale(_holds(held), held_s), "new")
    if held is not None and held == old and held_s == old_s:
        why = f"{first}; the block holds the previous {s_and}0x2300 values, read back and verified"
        return WriteOutcome(False, True, why, _with_scale(_holds(held), held_s), "old")
    try:
        if scale is None:
            w.put(old, "old")
        else:
            _set_with_scale(w, scale.old, old, "old", "previous", put_s=held_s != scale.old)
        what = "0x2300" if scale is None else "S± (0x2100 subs 1–6) and 0x2300"
        why = f"{first}; the previous {what} values were put back and verified"
        return WriteOutcome(False, True, why, _with_scale(_holds(old), old_s), "old")
    except RestartedError as r:
        return told(_after_restart(link, w, r.now, first, new))
    except Exception as exc:
        why = f"{first}; putting the previous {s_and}values back failed too ({exc})"
        return told(_settle_apply_zero(link, w, new, old, why))


@dataclass(frozen=True)
class ScaleWrite:
    """The accelerometers' ``S±`` for 0x2100 subs 1–6 (``S+`` X, Y, Z then ``S-`` X, Y, Z): the new
    values and what the block held before (as read at identify), REAL32-exact."""

    new: tuple[float, ...]
    old: tuple[float, ...]

    @classmethod
    def of(cls, new: CoefficientSet, old: CoefficientSet) -> ScaleWrite:
        """From the new and the previous coefficient sets (their accelerometers' ``S±``)."""

        def six(cs: CoefficientSet) -> tuple[float, ...]:
            return tuple(_f32(v) for v in (*cs.accel.scale_pos, *cs.accel.scale_neg))

        return cls(six(new), six(old))


SCALE_SUBS = range(1, 7)
"""0x2100's ``S+`` X, Y, Z (subs 1–3) and ``S-`` X, Y, Z (subs 4–6)."""


def _read_scale(link) -> list[float]:
    return [_f32(link.read(link.od.objects.accelerometer, sub)) for sub in SCALE_SUBS]


def _fmt_scale(values: list[float] | tuple[float, ...]) -> str:
    return f"S+ {[f'{v:.9g}' for v in values[:3]]}, S- {[f'{v:.9g}' for v in values[3:]]}"


def _put_scale(w: _Writer, values: tuple[float, ...]) -> None:
    """0x2100 subs 1–6 written, then read back bit-exact (0x2300 sub 8 is 0, read back, before)."""
    w.scale_touched = True
    for sub, v in zip(SCALE_SUBS, values, strict=True):
        w.link.write(w.link.od.objects.accelerometer, sub, v)
        w.check()
    back = _read_scale(w.link)
    w.check()
    if back != list(values):
        raise VerifyError(f"0x2100 subs 1–6 read back {_fmt_scale(back)}, not {_fmt_scale(values)}")


def _with_scale(holds: dict[str, object] | None, s: list[float] | tuple[float, ...] | None) -> dict[str, object] | None:
    if holds is None or s is None:
        return holds
    return {**holds, "scale_pos": list(s[:3]), "scale_neg": list(s[3:])}


def _scale_outcome(link, out: WriteOutcome, scale: ScaleWrite) -> WriteOutcome:
    """A 0x2300 outcome made truthful about 0x2100's ``S±``: "new" needs the new ``S±`` too,
    "old" and "none" the previous ones; anything else is ``unknown`` (unverified)."""
    try:
        held_s = _read_scale(link)
    except Exception as exc:
        return replace(
            out,
            ok=False,
            rolled_back=False,
            message=f"{out.message}; 0x2100 subs 1–6 could not be read ({exc}): its S± are unknown (a "
            "power-up brings back the stored ones); check them before launch",
            holds_set="unknown",
            unverified=True,
        )
    holds = _with_scale(out.holds, held_s)
    if out.holds_set == "new" and tuple(held_s) == scale.new:
        return replace(out, holds=holds)
    if out.holds_set in ("old", "none") and tuple(held_s) == scale.old:
        return replace(out, holds=holds, ok=False, message=f"{out.message}; 0x2100 S± the previous ones, read back")
    return replace(
        out,
        ok=False,
        rolled_back=False,
        holds=holds,
        holds_set="unknown",
        unverified=True,
        message=f"{out.message}; but 0x2100 subs 1–6 read back {_fmt_scale(held_s)}, neither the new "
        f"({_fmt_scale(scale.new)}) nor the previous ({_fmt_scale(scale.old)}) S±: block state unknown; "
        "check 0x2100 before launch (a power-up brings back the stored set)",
    )


def _set_with_scale(
    w: _Writer, s: tuple[float, ...], values: list[float | int], target: str, which: str, *, put_s: bool = True
) -> None:
    """apply = 0 (read back), 0x2100's ``S±`` ``s`` (read back; skipped with ``put_s`` False), the
    0x2300 ``values`` (read back, their apply flag last), then the ``S±`` read back once more.
    ``which`` names ``s`` in an error ("new", "previous")."""
    w.write(APPLY, 0)
    if int(w.link.read(*w.link.od.objects.apply)) != 0:
        raise VerifyError("0x2300 sub 8 does not read back 0")
    w.maybe = {"none"}
    if put_s:
        _put_scale(w, s)
    w.put(values, target)
    back = _read_scale(w.link)
    w.check()
    if tuple(back) != s:
        raise VerifyError(f"0x2100 subs 1–6 read back {_fmt_scale(back)} after 0x2300, not the {which} S±")


def _write_with_scale(
    link,
    w: _Writer,
    new: list[float | int],
    old: list[float | int],
    scale: ScaleWrite,
    wait_s: float,
) -> WriteOutcome:
    """The module doc's order with the ``S±``; on any failure the previous ``S±`` and 0x2300."""
    try:
        w.check()
        _set_with_scale(w, scale.new, new, "new", "new")
        return WriteOutcome(
            True,
            False,
            "S± written to 0x2100 subs 1–6 and corrections to 0x2300, all verified (apply = 0 first, the S± read "
            "back, the corrections read back, then sub 8 = 1); the S± are not stored: a power-up brings back "
            "the lab's",
            _with_scale(_holds(new), list(scale.new)),
            "new",
        )
    except RestartedError as r:
        return _scale_outcome(link, _after_restart(link, w, r.now, "the write-back stopped", new), scale)
    except Exception as exc:
        return _recover_2300(link, w, new, old, f"the write-back failed ({exc})", wait_s, scale)
    except BaseException:  # Ctrl-C: the previous set back before leaving
        out = _recover_2300(link, w, None, old, "interrupted while writing", wait_s, scale)
        return replace(out, interrupted=True)


def write_corrections(
    link,
    corrections: Corrections,
    stamp: int,
    previous: tuple[Corrections, int, int],
    power_on: int | None = None,
    wait_s: float = WAIT_FOR_BLOCK_S,
    scale: ScaleWrite | None = None,
) -> WriteOutcome:
    """Write and verify the pre-launch corrections in the safe order (see the module doc); on any
    failure put ``previous`` (corrections, stamp, apply as read before) back. ``power_on``: the
    power-on count the data were taken at (None: not checked). A Ctrl-C inside is caught: the
    previous set is put back and the outcome says ``interrupted``. ``scale``: the ``S±`` to write
    into 0x2100 subs 1–6 with them (the block pre-operational; see the module doc)."""
    new = _corr_values(corrections, stamp, 1)
    old = _corr_values(*previous)
    w = _Writer(link, power_on, old)
    if scale is not None:
        return _write_with_scale(link, w, new, old, scale, wait_s)
    try:
        w.check()
        w.put(new, "new")
        return WriteOutcome(
            True,
            False,
            "corrections written and verified in 0x2300 (apply = 0 first, values read back, then sub 8 = 1)",
            _holds(new),
            "new",
        )
    except RestartedError as r:
        return _after_restart(link, w, r.now, "the write-back stopped", new)
    except Exception as exc:
        return _recover_2300(link, w, new, old, f"the write-back failed ({exc})", wait_s)
    except BaseException:  # Ctrl-C: put the previous set back before leaving
        out = _recover_2300(link, w, None, old, "interrupted while writing", wait_s)
        return replace(out, interrupted=True)


def put_back_corrections(
    link,
    previous: tuple[Corrections, int, int],
    power_on: int | None = None,
    wait_s: float = WAIT_FOR_BLOCK_S,
    first: str = "the write-back was interrupted",
    scale: ScaleWrite | None = None,
) -> WriteOutcome:
    """Put ``previous`` (corrections, stamp, apply) back in the safe order and verify it; a block
    that restarted since ``power_on`` gets nothing from before. ``scale``: the write-back wrote
    0x2100's ``S±`` too: the previous ones go back first."""
    old = _corr_values(*previous)
    w = _Writer(link, power_on, old)
    w.maybe = {"old", "none", "new"}  # called when it is not known how far a write got
    if scale is not None:
        w.scale_touched = True
        return _recover_2300(link, w, None, old, first, wait_s, scale)
    return _recover_2300(link, w, None, old, first, wait_s)


def _same_power_up(link, power_on: int) -> None:
    now = int(link.read(*link.od.objects.power_on))
    if now != power_on:
        raise RestartedError(power_on, now)


def _write_set(link, cs: CoefficientSet, power_on: int) -> None:
    """Write a whole set into RAM, the power-on counter read after each write: a block that
    restarted (its RAM reloaded from the stored bank) gets no more of it, and is never stored."""
    o = link.od.objects
    for index, od in ((o.accelerometer, cs.accel_od()), (o.gyro, cs.gyro_od())):
        for sub, v in enumerate(od, start=1):
            link.write(index, sub, v)
            _same_power_up(link, power_on)


def _holds_stored(link, target: CoefficientSet, revision: int) -> bool:
    """Whether the block's stored and RAM sets are ``target`` at ``revision`` (read back)."""
    back = link.read_coefficients()
    return (
        back.accel_od() == target.accel_od()
        and back.gyro_od() == target.gyro_od()
        and link.read(*link.od.objects.crc) == target.crc32()
        and link.read(*link.od.objects.revision) == revision
    )


def restore_coefficients(
    link,
    cs: CoefficientSet,
    backup: CoefficientSet,
    power_on: int | None = None,
    wait_s: float = WAIT_FOR_BLOCK_S,
) -> WriteOutcome:
    """Write a whole set, store it and verify (values, CRC, revision + 1); on failure leave the
    block holding ``backup`` (the stored set before), verified. Pre-operational (the caller).
    ``power_on`` (default: read at the start): a block whose power-on count is no longer this one
    restarted: nothing more is written to it and nothing is stored (its RAM is reloaded from its
    stored bank by a restore, which undoes a write that landed after the restart)."""
    target, old = cs.as_float32(), backup.as_float32()
    try:
        rev = int(link.read(*link.od.objects.revision))
        if power_on is None:
            power_on = int(link.read(*link.od.objects.power_on))
    except Exception as exc:
        return WriteOutcome(
            False, False, f"the coefficient revision could not be read ({exc}); no coefficient was written", None, "old"
        )
    interrupted = False
    try:
        _write_set(link, target, power_on)
        link.store()
        if not _holds_stored(link, target, (rev + 1) & 0xFFFF):
            raise VerifyError("what the block holds after the store is not the set written")
        _same_power_up(link, power_on)
        return WriteOutcome(
            True,
            False,
            f"coefficients stored and verified (revision {rev + 1}, CRC 0x{target.crc32():08X})",
            {"crc": target.crc32(), "revision": rev + 1},
            "new",
        )
    except Exception as exc:
        first = f"storing the new set failed ({exc})"
    except BaseException:  # Ctrl-C: leave one whole set, as after any failure
        first, interrupted = "interrupted while storing the new set", True
    out = _recover_stored(link, target, old, rev, first, power_on, wait_s)
    return replace(out, interrupted=interrupted and not out.ok)


def _recover_stored(
    link, target: CoefficientSet, old: CoefficientSet, rev: int, first: str, power_on: int, wait_s: float
) -> WriteOutcome:
    now = wait_for_block(link, wait_s)
    if now is None:
        return WriteOutcome(
            False,
            False,
            f"{first}; the block does not answer: block state unknown: read its set and CRC before launch",
            None,
            "unknown",
            unverified=True,
        )
    restarted = now != power_on
    try:
        link.stop_stream()  # a block that rebooted may stream again (UART)
        stored_crc, now_rev = int(link.read(*link.od.objects.crc)), int(link.read(*link.od.objects.revision))
        if stored_crc == target.crc32() and now_rev == (rev + 1) & 0xFFFF:
            if restarted:
                link.restore()  # RAM from the stored bank: undoes a write that landed after the restart
            if _holds_stored(link, target, now_rev):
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
        if restarted:
            raise VerifyError(
                f"the block restarted (power-on count {power_on} → {now}) and stores neither set "
                f"(CRC 0x{stored_crc:08X}); nothing from before the restart is written to it"
            )
        _write_set(link, old, now)
        link.store()
        rev2 = int(link.read(*link.od.objects.revision))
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
            f"{first}; putting the previous set back failed too ({exc}): block state unknown: read the "
            "block's set and CRC before launch",
            None,
            "unknown",
            unverified=True,
        )


def fold_corrections(
    link,
    lab: CoefficientSet,
    corrections: Corrections,
    backup_path: Path,
    previous: tuple[Corrections, int, int] | None = None,
    power_on: int | None = None,
    wait_s: float = WAIT_FOR_BLOCK_S,
    base: CoefficientSet | None = None,
) -> WriteOutcome:
    """Fold the corrections into the lab biases and store (see the module doc). ``previous`` is
    what 0x2300 held before (its apply flag is cleared first, and put back if the fold fails
    with the lab set still stored); ``power_on`` as for :func:`write_corrections`. ``base``: the
    set the biases are added to (a plan session's lab set with its new ``S±``; default ``lab``):
    stored, so a fold stores the ``S±`` too; ``lab`` stays the backup."""
    backup_path.write_text(lab.to_toml(), encoding="utf-8")
    into = lab if base is None else base
    folded = CoefficientSet(
        replace(into.accel, bias=into.accel.bias + corrections.f_b),
        replace(into.gyro, bias=into.gyro.bias + corrections.g_b),
        into.F,
    )
    problems = folded.range_violations(link.od.ranges)
    if problems:
        return WriteOutcome(
            False,
            False,
            "folding would put biases out of range: " + "; ".join(problems) + "; nothing was stored",
            None,
            "old",
        )
    old = _corr_values(*(previous or (Corrections(), 0, 0)))
    w = _Writer(link, power_on, old)
    # 1. nothing applied from 0x2300 before a single bias changes
    try:
        w.check()
        w.write(APPLY, 0)
        if int(link.read(*link.od.objects.apply)) != 0:
            raise VerifyError("0x2300 sub 8 does not read back 0")
        w.maybe = {"none"}
    except RestartedError as r:
        return _after_restart(link, w, r.now, "the fold stopped before any bias was written", None)
    except Exception as exc:
        return _recover_2300(link, w, None, old, f"clearing 0x2300 apply before the fold failed ({exc})", wait_s)
    except BaseException:
        out = _recover_2300(link, w, None, old, "interrupted before the fold", wait_s)
        return replace(out, interrupted=True)
    # 2. the folded biases, stored and verified (or the lab set, verified)
    outcome = restore_coefficients(link, folded, lab, power_on, wait_s)
    if outcome.ok:
        # 3. 0x2300 subs 1–7 to zero (apply is 0 already; a restart zeroes them too)
        note = "0x2300 cleared"
        try:
            w.check()
            for sub in range(1, 8):
                w.write(sub, 0)
            if _read_2300(link) != ZERO_2300:
                note = "0x2300 apply = 0 (its values could not be zeroed)"
        except RestartedError:
            note = "the block restarted after the store: its own 0x2300 is zero"
        except BaseException as exc:  # a failure or Ctrl-C here: the fold is stored and verified, apply is 0
            note = f"0x2300 apply = 0, read back before the fold (zeroing its values failed: {exc!r})"
        return WriteOutcome(
            True,
            False,
            f"corrections folded into the lab biases and stored; {outcome.message}; {note}; "
            f"backup of the previous set: {backup_path}",
            outcome.holds,
            "new",
        )
    if outcome.holds_set != "old":  # the stored set is unknown: apply stays 0
        return replace(outcome, message=f"{outcome.message}; 0x2300 sub 8 = 0 was read back before the fold")
    # the lab set is stored and in RAM, verified: put the previous 0x2300 back (or leave nothing applied)
    back = _recover_2300(link, w, None, old, outcome.message, wait_s)
    return replace(back, rolled_back=back.holds_set == "old", interrupted=outcome.interrupted)
