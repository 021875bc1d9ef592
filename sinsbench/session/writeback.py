"""Every write into the block, verified or put back: the pre-launch corrections (0x2300,
:func:`write_corrections`), with the six-position plan's ``S±`` (0x2100 subs 1–6, :class:`ScaleWrite`),
a whole set stored (:func:`restore_coefficients`, ``coeffs restore``) and the corrections folded into
the biases (:func:`fold_corrections`). Each write is announced in the block's write journal
(:mod:`sinsbench.files.write_journal`) before its first byte and marked verified once the block reads
back whole; the write orders (apply = 0 first, the values, read back, then apply), what every outcome
(:class:`WriteOutcome`, :class:`HeldSet`) means, and how an interrupted write is found and repaired by
the next command (:mod:`sinsbench.session.write_repair`) are in docs/reliability.md ("Every write whole
or repaired") and docs/icd.md.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.errors import RestartedError, VerifyError
from sinsbench.files.write_journal import WriteJournal, WriteKind
from sinsbench.protocol.od import ObjectMap
from sinsbench.session.write_intent import announce, block_journal, not_started
from sinsbench.session.write_outcome import FAILURES, HeldSet, WriteCause, WriteOutcome, cause_of

__all__ = [  # the outcome's names, for the callers of the writes
    "FAILURES",
    "HeldSet",
    "ScaleWrite",
    "WriteCause",
    "WriteOutcome",
    "block_journal",
    "fold_corrections",
    "put_back_corrections",
    "read_2300",
    "read_scale",
    "restore_coefficients",
    "wait_for_block",
    "write_corrections",
]

WAIT_FOR_BLOCK_S = 5.0
APPLY = ObjectMap.APPLY_SUB  # the corrections object's sub 8: apply the corrections


def _f32(x: float) -> float:
    return float(np.float32(x))


def _corr_values(c: Corrections, stamp: int, apply: int) -> list[float | int]:
    return [*(_f32(v) for v in c.f_b), *(_f32(v) for v in c.g_b), int(stamp), int(apply)]


ZERO_2300: list[float | int] = [0.0] * 6 + [0, 0]
"""0x2300 as a block powers up: no corrections, stamp 0, apply 0."""


def read_2300(link) -> list[float | int]:
    c, stamp, apply = link.read_corrections()
    return [*(_f32(v) for v in c.f_b), *(_f32(v) for v in c.g_b), stamp, apply]


def _held(
    which: HeldSet, *, message: str, holds: dict[str, object] | None, unverified: bool = False
) -> WriteOutcome:
    """The outcome of a block found holding ``which`` set (``holds``, as read back or as
    written): ok for the new set, rolled back for the previous one."""
    return WriteOutcome(
        ok=which == HeldSet.NEW,
        rolled_back=which == HeldSet.OLD,
        message=message,
        holds=holds,
        holds_set=which,
        unverified=unverified,
    )


def _holds(values: list[float | int]) -> dict[str, object]:
    return {"f_b_m_s2": values[0:3], "g_b_rad_s": values[3:6], "stamp": values[6], "apply": values[7]}


def _which(held: list[float | int], new: list[float | int] | None, old: list[float | int]) -> HeldSet:
    """Name what the block holds (:class:`HeldSet`; NONE: apply 0)."""
    if new is not None and held == new:
        return HeldSet.NEW
    if held == old:
        return HeldSet.OLD
    if held[7] == 0:
        return HeldSet.NONE
    return HeldSet.UNKNOWN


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
        self.maybe: set[HeldSet] = {HeldSet.OLD if old[7] else HeldSet.NONE}  # what the block may apply now
        self.target: HeldSet = HeldSet.OLD
        self.scale_touched = False  # a 0x2100 S± write was sent

    def check(self) -> None:
        if self.power_on is not None:
            now = int(self.link.read(*self.link.od.objects.power_on))
            if now != self.power_on:
                raise RestartedError(self.power_on, now)

    def write(self, sub: int, value: float | int) -> None:
        if sub == APPLY:
            self.maybe.add(HeldSet.NONE if value == 0 else self.target)
        self.link.write(self.link.od.objects.corrections, sub, value)
        self.check()

    def clear_apply(self) -> None:
        """apply = 0, read back (VerifyError when it does not read 0): nothing sent from here on is
        applied until the apply flag is set again."""
        self.write(APPLY, 0)
        if int(self.link.read(*self.link.od.objects.apply)) != 0:
            raise VerifyError("0x2300 sub 8 does not read back 0")
        self.maybe = {HeldSet.NONE}

    def put(self, target: list[float | int], name: HeldSet) -> None:
        """The safe order: apply 0 (read back), subs 1–7, all read back, then the apply flag."""
        self.target = name
        self.clear_apply()
        for sub in range(1, 8):
            self.write(sub, target[sub - 1])
        want = [*target[:7], 0]
        back = read_2300(self.link)
        self.check()
        if back != want:
            raise VerifyError(f"0x2300 reads back {_fmt(back)}, not {_fmt(want)}")
        if target[7]:
            self.write(APPLY, target[7])
            back = read_2300(self.link)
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
        except FAILURES:
            if time.monotonic() > end:
                return None
            time.sleep(0.1)


def _unreadable(w: _Writer, first: str, state: str = "the block does not answer") -> WriteOutcome:
    """The block cannot be read (``state`` says why): say what it may apply, from what was sent (a
    restart: nothing)."""
    maybe = w.maybe | {HeldSet.NONE}  # a block that restarted meanwhile applies nothing
    words = {
        HeldSet.NEW: "the new set (verified before apply was set)",
        HeldSet.OLD: "the previous set",
        HeldSet.NONE: "nothing",
    }
    if maybe == {HeldSet.NONE}:
        return _held(
            HeldSet.NONE,
            message=f"{first}; {state}: block applies nothing (0x2300 sub 8 = 0 was read back "
            "and nothing sent since could set it; a restart clears it too); check it before launch",
            holds=None,
            unverified=True,
        )
    return _held(
        HeldSet.UNKNOWN,
        message=f"{first}; {state}: block state unknown: it applies "
        + " or ".join(words[m] for m in sorted(maybe))
        + "; check 0x2300 before launch",
        holds=None,
        unverified=True,
    )


def _after_restart(link, w: _Writer, now: int, first: str, new: list[float | int] | None) -> WriteOutcome:
    """The block restarted: write nothing from before; undo a write that landed after the restart."""
    why = (
        f"{first}; the block restarted (power-on count {w.power_on} → {now}): a new power-up has a new "
        "turn-on bias, so nothing estimated or read before it is written"
    )
    try:
        held = read_2300(link)
        if int(link.read(*link.od.objects.power_on)) != now:
            raise RestartedError(now, int(link.read(*link.od.objects.power_on)))
    except FAILURES as exc:
        return _unreadable(_restarted_view(w, now), f"{why}; reading its 0x2300 failed ({exc})")
    if held == ZERO_2300:
        which = _which(held, new, w.old)
        return WriteOutcome(
            ok=False,
            rolled_back=False,
            message=f"{why}; its own 0x2300 reads back zero, apply 0: block applies nothing",
            holds=_holds(held),
            holds_set=which,
        )
    # a write sent before the restart landed after it (a link's resend): back to the power-up state
    w2 = _Writer(link, now, held)
    try:
        w2.put(ZERO_2300, HeldSet.NONE)
        back = read_2300(link)
    except FAILURES as exc:
        why = f"{why}; a write landed after the restart and clearing it failed ({exc})"
        return _settle_apply_zero(link, w2, new, w.old, why)
    return WriteOutcome(
        ok=False,
        rolled_back=False,
        message=f"{why}; a write sent before the restart landed after it: cleared (apply 0 first, then zeros), "
        "read back: block applies nothing",
        holds=_holds(back),
        holds_set=_which(back, new, w.old),
    )


def _restarted_view(w: _Writer, now: int) -> _Writer:
    """The writer's view after a restart: the power-on count is ``now`` (nothing is sent)."""
    w2 = _Writer(w.link, now, w.old)
    w2.maybe = w.maybe | {HeldSet.NONE}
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
    except FAILURES:
        pass
    try:
        held = read_2300(link)
    except FAILURES as exc:
        return _unreadable(w, f"{first}; setting apply = 0 could not be confirmed ({exc})")
    which = _which(held, new, old)
    if which in (HeldSet.OLD, HeldSet.NEW):
        return _held(
            which,
            message=f"{first}; but the block holds the {which} set, read back and verified",
            holds=_holds(held),
        )
    if which == HeldSet.NONE:
        return _held(
            HeldSet.NONE,
            message=f"{first}: block applies nothing (0x2300 sub 8 = 0, read back; the values it holds are "
            f"neither set: {_fmt(held)}); do not launch on it before a session verifies a set",
            holds=_holds(held),
            unverified=True,
        )
    return _held(
        HeldSet.UNKNOWN,
        message=f"{first}: block state unknown: values {_fmt(held)}; set 0x2300 sub 8 = 0 before launch",
        holds=_holds(held),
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
    touched 0x2100's ``S±`` too) the set is the ``S±`` with 0x2300: HeldSet.NEW and HeldSet.OLD need both, the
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
                holds_set=HeldSet.UNKNOWN,
                message=f"{out.message}; 0x2100's S± may be the new or the previous ones (a power-up brings "
                "back the stored set)",
            )
        return out
    if w.power_on is not None and now != w.power_on:
        return told(_after_restart(link, w, now, first, new))
    new_s, old_s = (None, None) if scale is None else (scale.new, scale.old)
    try:
        held = read_2300(link)
        held_s = None if scale is None else tuple(read_scale(link))
        w.check()
    except RestartedError as r:
        return told(_after_restart(link, w, r.now, first, new))
    except FAILURES:
        held, held_s = None, None
    s_and = "" if scale is None else "S± and "
    if held is not None and new is not None and held == new and held_s == new_s:
        what = "values" if scale is None else "S± and corrections"
        why = f"{first}; but the block holds the new {what}, read back and verified"
        return _held(HeldSet.NEW, message=why, holds=_with_scale(_holds(held), held_s))
    if held is not None and held == old and held_s == old_s:
        why = f"{first}; the block holds the previous {s_and}0x2300 values, read back and verified"
        return _held(HeldSet.OLD, message=why, holds=_with_scale(_holds(held), held_s))
    try:
        _put_set(w, old_s, old, HeldSet.OLD, "previous", put_s=held_s != old_s)
        what = "0x2300" if scale is None else "S± (0x2100 subs 1–6) and 0x2300"
        why = f"{first}; the previous {what} values were put back and verified"
        return _held(HeldSet.OLD, message=why, holds=_with_scale(_holds(old), old_s))
    except RestartedError as r:
        return told(_after_restart(link, w, r.now, first, new))
    except FAILURES as exc:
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


def read_scale(link) -> list[float]:
    return [_f32(link.read(link.od.objects.accelerometer, sub)) for sub in SCALE_SUBS]


def _fmt_scale(values: list[float] | tuple[float, ...]) -> str:
    return f"S+ {[f'{v:.9g}' for v in values[:3]]}, S- {[f'{v:.9g}' for v in values[3:]]}"


def _put_scale(w: _Writer, values: tuple[float, ...]) -> None:
    """0x2100 subs 1–6 written, then read back bit-exact (0x2300 sub 8 is 0, read back, before)."""
    w.scale_touched = True
    for sub, v in zip(SCALE_SUBS, values, strict=True):
        w.link.write(w.link.od.objects.accelerometer, sub, v)
        w.check()
    back = read_scale(w.link)
    w.check()
    if back != list(values):
        raise VerifyError(f"0x2100 subs 1–6 read back {_fmt_scale(back)}, not {_fmt_scale(values)}")


def _with_scale(holds: dict[str, object] | None, s: list[float] | tuple[float, ...] | None) -> dict[str, object] | None:
    if holds is None or s is None:
        return holds
    return {**holds, "scale_pos": list(s[:3]), "scale_neg": list(s[3:])}


def _scale_outcome(link, out: WriteOutcome, scale: ScaleWrite) -> WriteOutcome:
    """A 0x2300 outcome made truthful about 0x2100's ``S±``: HeldSet.NEW needs the new ``S±`` too,
    HeldSet.OLD and HeldSet.NONE the previous ones; anything else is ``unknown`` (unverified)."""
    try:
        held_s = read_scale(link)
    except FAILURES as exc:
        return replace(
            out,
            ok=False,
            rolled_back=False,
            message=f"{out.message}; 0x2100 subs 1–6 could not be read ({exc}): its S± are unknown (a "
            "power-up brings back the stored ones); check them before launch",
            holds_set=HeldSet.UNKNOWN,
            unverified=True,
        )
    holds = _with_scale(out.holds, held_s)
    if out.holds_set == HeldSet.NEW and tuple(held_s) == scale.new:
        return replace(out, holds=holds)
    if out.holds_set in (HeldSet.OLD, HeldSet.NONE) and tuple(held_s) == scale.old:
        return replace(out, holds=holds, ok=False, message=f"{out.message}; 0x2100 S± the previous ones, read back")
    return replace(
        out,
        ok=False,
        rolled_back=False,
        holds=holds,
        holds_set=HeldSet.UNKNOWN,
        unverified=True,
        message=f"{out.message}; but 0x2100 subs 1–6 read back {_fmt_scale(held_s)}, neither the new "
        f"({_fmt_scale(scale.new)}) nor the previous ({_fmt_scale(scale.old)}) S±: block state unknown; "
        "check 0x2100 before launch (a power-up brings back the stored set)",
    )


def _put_set(
    w: _Writer,
    s: tuple[float, ...] | None,
    values: list[float | int],
    target: HeldSet,
    which: str,
    *,
    put_s: bool = True,
) -> None:
    """One whole set in the safe order: 0x2300 ``values`` alone (``s`` None, :meth:`_Writer.put`), or
    apply = 0 (read back), 0x2100's ``S±`` ``s`` (read back; skipped with ``put_s`` False), the
    0x2300 ``values`` (read back, their apply flag last), then the ``S±`` read back once more.
    ``which`` names ``s`` in an error ("new", "previous")."""
    if s is None:
        w.put(values, target)
        return
    w.clear_apply()
    if put_s:
        _put_scale(w, s)
    w.put(values, target)
    back = read_scale(w.link)
    w.check()
    if tuple(back) != s:
        raise VerifyError(f"0x2100 subs 1–6 read back {_fmt_scale(back)} after 0x2300, not the {which} S±")


_WRITTEN = "corrections written and verified in 0x2300 (apply = 0 first, values read back, then sub 8 = 1)"
_WRITTEN_WITH_SCALE = (
    "S± written to 0x2100 subs 1–6 and corrections to 0x2300, all verified (apply = 0 first, the S± read back, "
    "the corrections read back, then sub 8 = 1); the S± are not stored: a power-up brings back the lab's"
)


def _write(
    link,
    w: _Writer,
    new: list[float | int],
    old: list[float | int],
    wait_s: float,
    scale: ScaleWrite | None = None,
) -> WriteOutcome:
    """0x2300 in the safe order, with ``scale`` the ``S±`` first (docs/reliability.md); on any
    failure the previous set (the previous ``S±`` and 0x2300) back."""
    try:
        w.check()
        _put_set(w, None if scale is None else scale.new, new, HeldSet.NEW, "new")
        return _held(
            HeldSet.NEW,
            message=_WRITTEN if scale is None else _WRITTEN_WITH_SCALE,
            holds=_with_scale(_holds(new), None if scale is None else scale.new),
        )
    except RestartedError as r:
        out = _after_restart(link, w, r.now, "the write-back stopped", new)
        return replace(out if scale is None else _scale_outcome(link, out, scale), cause=WriteCause.RESTARTED)
    except FAILURES as exc:
        out = _recover_2300(link, w, new, old, f"the write-back failed ({exc})", wait_s, scale)
        return replace(out, cause=cause_of(exc))
    except KeyboardInterrupt:  # Ctrl-C or a signal (the session raises it): the previous set back first
        out = _recover_2300(link, w, None, old, "interrupted while writing", wait_s, scale)
        return replace(out, interrupted=True, cause=WriteCause.INTERRUPTED)


def _with_new_scale(ram: CoefficientSet, s: tuple[float, ...]) -> CoefficientSet:
    accel = replace(ram.accel, scale_pos=np.asarray(s[:3]), scale_neg=np.asarray(s[3:]))
    return CoefficientSet(accel, ram.gyro, ram.F)


def write_corrections(
    link,
    corrections: Corrections,
    stamp: int,
    previous: tuple[Corrections, int, int],
    power_on: int | None = None,
    wait_s: float = WAIT_FOR_BLOCK_S,
    scale: ScaleWrite | None = None,
    journal: WriteJournal | None = None,
) -> WriteOutcome:
    """Write and verify the pre-launch corrections (0x2300) in the safe order; on any failure put
    ``previous`` (corrections, stamp, apply as read before) back. ``power_on``: the power-on count
    the data were taken at (None: not checked). A Ctrl-C inside is caught: the previous set is put
    back and the outcome says ``interrupted``. ``scale``: the ``S±`` to write into 0x2100 subs 1–6
    with them (the block pre-operational). ``journal``: the block's write journal (default
    :func:`block_journal`), which holds the intent from before the first write until the block
    reads back whole."""
    new = _corr_values(corrections, stamp, 1)
    old = _corr_values(*previous)
    kind = WriteKind.CORRECTIONS if scale is None else WriteKind.SCALE
    try:
        entry = announce(
            link,
            journal,
            kind,
            old,
            power_on=power_on,
            new_2300=new,
            new_scale=None if scale is None else list(scale.new),
            old_scale=None if scale is None else list(scale.old),
        )
    except FAILURES as exc:
        return not_started(exc, "the write-back")
    out = _write(link, _Writer(link, power_on, old), new, old, wait_s, scale)
    ram_crc = entry.intent.ram_crc if scale is None else _with_new_scale(entry.ram, scale.new).as_float32().crc32()
    return entry.finish(out, ram_crc, new)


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
    w.maybe = {HeldSet.OLD, HeldSet.NONE, HeldSet.NEW}  # called when it is not known how far a write got
    w.scale_touched = scale is not None
    return _recover_2300(link, w, None, old, first, wait_s, scale)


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


@dataclass(frozen=True)
class _Before:
    """What the block held before a store, as the write's intent recorded it: the stored set's CRC
    and the RAM set's CRC (REAL32)."""

    stored_crc: int
    ram_crc: int


def _store_verified(
    link, cs: CoefficientSet, backup: CoefficientSet, before: _Before, power_on: int, wait_s: float
) -> WriteOutcome:
    """Write a whole set, store it and verify (values, CRC, revision + 1); on failure leave the
    block holding the set stored ``before`` the write, verified (:func:`_recover_stored`).
    Pre-operational (the caller). A block whose power-on count is no longer ``power_on``
    restarted: nothing more is written to it and nothing is stored (a restore, 0x1011, reloads its
    RAM from the stored bank)."""
    target, old = cs.as_float32(), backup.as_float32()
    try:
        rev = int(link.read(*link.od.objects.revision))
    except FAILURES as exc:
        return not_started(exc, "the store")
    interrupted, cause = False, WriteCause.NONE
    try:
        _write_set(link, target, power_on)
        link.store()
        if not _holds_stored(link, target, (rev + 1) & 0xFFFF):
            raise VerifyError("what the block holds after the store is not the set written")
        _same_power_up(link, power_on)
        return _held(
            HeldSet.NEW,
            message=f"coefficients stored and verified (revision {rev + 1}, CRC 0x{target.crc32():08X})",
            holds={"crc": target.crc32(), "revision": rev + 1},
        )
    except FAILURES as exc:
        first, cause = f"storing the new set failed ({exc})", cause_of(exc)
    except KeyboardInterrupt:  # Ctrl-C or a signal: leave one whole set, as after any failure
        first, interrupted, cause = "interrupted while storing the new set", True, WriteCause.INTERRUPTED
    try:
        out = _recover_stored(link, target, old, before, rev, first, power_on, wait_s)
    except KeyboardInterrupt:  # a second Ctrl-C while the set was being put right: nothing more is sent
        interrupted, cause = True, WriteCause.INTERRUPTED
        out = _held(
            HeldSet.UNKNOWN,
            message=f"{first}; interrupted again while the stored set was being put back: block state unknown: "
            "its RAM set may be part new, part previous; read its set and CRC before launch",
            holds=None,
            unverified=True,
        )
    return replace(out, interrupted=interrupted and not out.ok, cause=WriteCause.NONE if out.ok else cause)


def _reloaded(link, stored_crc: int, before: _Before, rev: int, first: str) -> WriteOutcome:
    """The stored bank holds the set from before the write: RAM reloaded from it (0x1011) and read
    back against its CRC; the previous set (OLD) only when RAM held that stored set before too."""
    link.restore()
    ram_crc = link.read_coefficients().as_float32().crc32()
    if ram_crc != stored_crc or int(link.read(*link.od.objects.crc)) != stored_crc:
        raise VerifyError(f"after 0x1011 the RAM set (CRC 0x{ram_crc:08X}) is not the stored set (0x{stored_crc:08X})")
    stored: dict[str, object] = {"crc": stored_crc, "revision": rev}
    why = f"{first}; the block still stores the set from before the write (revision {rev}, CRC 0x{stored_crc:08X})"
    if before.ram_crc == stored_crc:
        return _held(HeldSet.OLD, message=f"{why}; RAM restored from it and verified", holds=stored)
    return _held(
        HeldSet.NONE,
        message=f"{why}; RAM reloaded from it (0x1011) and verified; the RAM set before the write "
        f"(CRC 0x{before.ram_crc:08X}) was never stored and is gone, so no 0x2300 estimated against it is applied",
        holds=stored,
        unverified=True,
    )


def _recover_stored(
    link,
    target: CoefficientSet,
    old: CoefficientSet,
    before: _Before,
    rev: int,
    first: str,
    power_on: int,
    wait_s: float,
) -> WriteOutcome:
    """After a failed store: the new set if it is stored and in RAM; else the set stored before
    the write, reloaded into RAM (:func:`_reloaded`); a stored bank that holds neither is stored
    again only with ``old`` whose CRC is the one stored before the write (never a RAM set that was
    not stored)."""
    now = wait_for_block(link, wait_s)
    if now is None:
        return _held(
            HeldSet.UNKNOWN,
            message=f"{first}; the block does not answer: block state unknown: read its set and CRC before launch",
            holds=None,
            unverified=True,
        )
    restarted = now != power_on
    try:
        link.stop_stream()  # a block that rebooted may stream again (UART)
        stored_crc, now_rev = int(link.read(*link.od.objects.crc)), int(link.read(*link.od.objects.revision))
        stored: dict[str, object] = {"crc": stored_crc, "revision": now_rev}
        if stored_crc == target.crc32() and now_rev == (rev + 1) & 0xFFFF:
            if restarted:
                link.restore()  # RAM from the stored bank: undoes a write that landed after the restart
            if _holds_stored(link, target, now_rev):
                why = f"{first}; but the new set is stored (revision {now_rev}, CRC 0x{stored_crc:08X}), read back"
                return _held(HeldSet.NEW, message=f"{why} and verified", holds=stored)
        if stored_crc == before.stored_crc:  # nothing new is stored, nothing to store again
            return _reloaded(link, stored_crc, before, now_rev, first)
        if restarted:
            raise VerifyError(
                f"the block restarted (power-on count {power_on} → {now}) and stores neither set "
                f"(CRC 0x{stored_crc:08X}); nothing from before the restart is written to it"
            )
        if old.crc32() != before.stored_crc:
            raise VerifyError(
                f"the block stores neither the new set nor the one from before (CRC 0x{stored_crc:08X}), and the "
                f"set at hand (CRC 0x{old.crc32():08X}) is not the one stored before (0x{before.stored_crc:08X}): "
                "nothing is stored in its place"
            )
        _write_set(link, old, now)
        link.store()
        rev2 = int(link.read(*link.od.objects.revision))
        if _holds_stored(link, old, rev2):
            return _reloaded(link, old.crc32(), before, rev2, f"{first}; the previous set was stored again")
        raise VerifyError("the previous set does not read back")
    except FAILURES as exc:
        return _held(
            HeldSet.UNKNOWN,
            message=f"{first}; putting the previous set back failed too ({exc}): block state unknown: read the "
            "block's set and CRC before launch",
            holds=None,
            unverified=True,
        )


def _put_2300_back(link, w: _Writer, old: list[float | int], first: str, wait_s: float) -> WriteOutcome:
    """The previous 0x2300 back (:func:`_recover_2300`); a Ctrl-C meanwhile sends nothing more and
    says what the block may apply, from what was sent."""
    try:
        return _recover_2300(link, w, None, old, first, wait_s)
    except KeyboardInterrupt:
        out = _unreadable(w, first, "interrupted again while the previous 0x2300 was being put back")
        return replace(out, interrupted=True, cause=WriteCause.INTERRUPTED)


def _store_with_2300(
    link,
    target: CoefficientSet,
    backup: CoefficientSet,
    previous: tuple[Corrections, int, int] | None,
    power_on: int | None,
    wait_s: float,
    journal: WriteJournal | None,
    kind: WriteKind,
) -> WriteOutcome:
    """A whole set stored with 0x2300 kept out of it: apply = 0 (read back) before a single
    coefficient changes, the set stored and verified, then 0x2300 subs 1–7 zeroed (corrections
    estimated against the set before never apply on top of the new one). When the store fails with
    the previous set stored and in RAM, the previous 0x2300 goes back (or nothing is applied)."""
    try:
        prev = previous if previous is not None else link.read_corrections()
        old = _corr_values(*prev)
        entry = announce(link, journal, kind, old, power_on=power_on, target=target)
    except FAILURES as exc:
        return not_started(exc, "the store")
    start = power_on if power_on is not None else entry.intent.power_on
    w = _Writer(link, start, old)
    # 1. nothing applied from 0x2300 before a single coefficient changes
    try:
        w.check()
        w.clear_apply()
    except RestartedError as r:
        out = _after_restart(link, w, r.now, "the store stopped before any coefficient was written", None)
        return entry.finish(replace(out, cause=WriteCause.RESTARTED), entry.intent.ram_crc, old)
    except FAILURES as exc:
        out = _put_2300_back(link, w, old, f"clearing 0x2300 apply before the store failed ({exc})", wait_s)
        return entry.finish(replace(out, cause=cause_of(exc)), entry.intent.ram_crc, old)
    except KeyboardInterrupt:
        out = _put_2300_back(link, w, old, "interrupted before the store", wait_s)
        return entry.finish(replace(out, interrupted=True, cause=WriteCause.INTERRUPTED), entry.intent.ram_crc, old)
    # 2. the set, stored and verified (or the previous set, verified)
    before = _Before(entry.intent.stored_crc, entry.intent.ram_crc)
    outcome = _store_verified(link, target, backup, before, start, wait_s)
    if outcome.ok:
        # 3. 0x2300 subs 1–7 to zero (apply is 0 already; a restart zeroes them too)
        note = "0x2300 cleared (apply 0, corrections and stamp zero, read back)"
        try:
            w.check()
            for sub in range(1, 8):
                w.write(sub, 0)
            if read_2300(link) != ZERO_2300:
                note = "0x2300 apply = 0 (its values could not be zeroed)"
        except RestartedError:
            note = "the block restarted after the store: its own 0x2300 is zero"
        except (*FAILURES, KeyboardInterrupt) as exc:  # the set is stored and verified, apply is 0
            note = f"0x2300 apply = 0, read back before the store (zeroing its values failed: {exc!r})"
        out = replace(outcome, message=f"{outcome.message}; {note}")
        return entry.finish(out, target.as_float32().crc32(), ZERO_2300)
    if outcome.holds_set != HeldSet.OLD:  # the stored set is unknown: apply stays 0
        out = replace(outcome, message=f"{outcome.message}; 0x2300 sub 8 = 0 was read back before the store")
        return entry.finish(out, entry.intent.ram_crc, old)
    # the previous set is stored and in RAM, verified: put the previous 0x2300 back (or leave nothing applied)
    back = _put_2300_back(link, w, old, outcome.message, wait_s)
    out = replace(
        back,
        rolled_back=back.holds_set == HeldSet.OLD,
        interrupted=outcome.interrupted or back.interrupted,
        cause=outcome.cause,
    )
    return entry.finish(out, entry.intent.ram_crc, old)


def restore_coefficients(
    link,
    cs: CoefficientSet,
    backup: CoefficientSet,
    power_on: int | None = None,
    wait_s: float = WAIT_FOR_BLOCK_S,
    previous: tuple[Corrections, int, int] | None = None,
    journal: WriteJournal | None = None,
) -> WriteOutcome:
    """Store the whole set ``cs`` (``coeffs restore``) and verify it (values, CRC, revision + 1),
    0x2300 cleared first and zeroed after (:func:`_store_with_2300`); on failure the block holds
    the set it stored before, reloaded into RAM and verified, with ``previous`` (0x2300 as read;
    default read now) back only when RAM held that stored set before too (else apply stays 0);
    ``backup`` (what its RAM held) is stored again only if its CRC is the one stored before.
    Pre-operational (the caller). ``power_on`` (default: read at the start): a block that
    restarted since gets nothing more and nothing is stored."""
    return _store_with_2300(link, cs, backup, previous, power_on, wait_s, journal, WriteKind.RESTORE)


def fold_corrections(
    link,
    lab: CoefficientSet,
    corrections: Corrections,
    backup_path: Path,
    previous: tuple[Corrections, int, int] | None = None,
    power_on: int | None = None,
    wait_s: float = WAIT_FOR_BLOCK_S,
    base: CoefficientSet | None = None,
    journal: WriteJournal | None = None,
) -> WriteOutcome:
    """Fold the corrections into the lab biases (0x2100/0x2200 subs 7–9) and store, as
    :func:`restore_coefficients` stores a set: the folded biases and an applied 0x2300 are never in
    force together. ``previous`` is what 0x2300 held before; ``power_on`` as for
    :func:`write_corrections`. ``base``: the set the biases are added to (a plan session's lab set
    with its new ``S±``; default ``lab``): stored, so a fold stores the ``S±`` too; ``lab`` stays
    the backup, written to ``backup_path`` first. Pre-operational (the caller)."""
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
            ok=False,
            rolled_back=False,
            message="folding would put biases out of range: " + "; ".join(problems) + "; nothing was stored",
            holds=None,
            holds_set=HeldSet.OLD,
            cause=WriteCause.REFUSED,
        )
    prev = previous or (Corrections(), 0, 0)
    out = _store_with_2300(link, folded, lab, prev, power_on, wait_s, journal, WriteKind.FOLD)
    if not out.ok:
        return out
    return replace(
        out,
        message=f"corrections folded into the lab biases and stored; {out.message}; backup of the previous set: "
        f"{backup_path}",
    )
