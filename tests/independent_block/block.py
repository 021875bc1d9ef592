"""The object dictionary and state of an independent SINS-R1 (ICD §1–§2), shared by both links.

Written from the ICD alone. Choices where the ICD is silent (each one a plain reading of it):

* Write checks in this order: no such object / sub, read-only, wrong length, pre-operational
  only, value (range, NaN, signature).
* Sub 0 of every record object reads its highest sub (U8, ro), as CiA 301 has it.
* 0x2001 exists on UART only and 0x1017 on CAN only (ICD: "UART only" / "CAN only"); elsewhere
  they answer "no such object".
* 0x1011 "restore lab coefficients" puts the stored (in-force) bank back into RAM, at once;
  nothing is stored, the revision does not change.
* 0x1010 stores the coefficient set only (0x2100, 0x2200) into the other bank, then switches.
* 0x2300 sub 8 accepts 0 and 1 only; 0x2001 0 and 1 only.
* The power-on counter given to the block is its value after the power-up it starts with; every
  power cycle adds 1.
"""

from __future__ import annotations

import math
import struct
import threading
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .physics import DTH_LSB, DV_LSB, StillBlockPhysics

# Abort codes (ICD §2, CANopen SDO numbering).
NO_OBJECT = 0x06020000
NO_SUB = 0x06090011
READ_ONLY = 0x06010002
OUT_OF_RANGE = 0x06090030
BAD_LENGTH = 0x06070010
WRONG_STATE = 0x08000022
BAD_SIGNATURE = 0x08000020
WRITE_ONLY = 0x06010001

STORE_SIG = 0x65766173  # "save"
RESTORE_SIG = 0x64616F6C  # "load"

RATES_HZ = (100, 200, 400, 1000)

_FMT = {"u8": "<B", "u16": "<H", "u32": "<I", "i16": "<h", "i32": "<i", "f32": "<f"}


class Abort(Exception):  # noqa: N818 - the ICD's word for a refusal
    """The block refuses an access with an ICD abort code."""

    def __init__(self, code: int) -> None:
        super().__init__(f"abort 0x{code:08X}")
        self.code = code


@dataclass
class Entry:
    """One OD entry: type (``u8`` … ``f32``, ``str``), access ``ro``/``rw``, pre-op-only flag,
    a value check (returns False when out of range), and get/set hooks."""

    kind: str
    access: str
    get: Callable[[], object]
    set: Callable[[object], None] | None = None
    check: Callable[[object], bool] | None = None
    preop_only: bool = False

    def encode(self, value: object) -> bytes:
        if self.kind == "str":
            return str(value).encode("ascii")
        return struct.pack(_FMT[self.kind], value)

    def size(self) -> int | None:
        return None if self.kind == "str" else struct.calcsize(_FMT[self.kind])

    def decode(self, data: bytes) -> object:
        return struct.unpack(_FMT[self.kind], data)[0]


def _f32(x: float) -> float:
    return float(np.float32(x))


def coefficient_crc(values: list[float]) -> int:
    """IEEE CRC-32 over the REAL32 little-endian values (0x2100 subs 1–21 then 0x2200 subs 1–30)."""
    return zlib.crc32(b"".join(struct.pack("<f", v) for v in values)) & 0xFFFFFFFF


def lab_values(b_lab: np.ndarray, bg_lab: np.ndarray) -> list[float]:
    """The 51 REAL32 values of a simple lab set: unit scale factors, no misalignment, no F."""
    accel = [1.0] * 6 + [float(x) for x in b_lab] + [0.0] * 12
    gyro = [1.0] * 6 + [float(x) for x in bg_lab] + [0.0] * 12 + [0.0] * 9
    return [_f32(v) for v in accel + gyro]


def _coef_check(index: int, sub: int) -> Callable[[object], bool]:
    def finite(lo: float, hi: float) -> Callable[[object], bool]:
        return lambda v: math.isfinite(v) and lo <= v <= hi  # type: ignore[arg-type]

    if index == 0x2100:
        if sub <= 6:
            return finite(0.9, 1.1)
        if sub <= 9:
            return finite(-0.5, 0.5)
        return finite(-0.05, 0.05)
    if sub <= 6:
        return finite(0.9, 1.1)
    if sub <= 9:
        return finite(-1e-3, 1e-3)
    if sub <= 21:
        return finite(-0.05, 0.05)
    return finite(-1e-4, 1e-4)


class IndependentBlock:
    """A SINS-R1 block's object dictionary and state; the links call :meth:`read`, :meth:`write`,
    :meth:`produce` and :meth:`power_cycle`. Thread-safe (one lock).

    Args:
        physics: the sensors.
        link: ``"uart"`` or ``"can"`` (which of 0x2001 / 0x1017 exists).
        vendor_id, product_code, revision, serial: 0x1018 subs 1–4.
        b_lab, bg_lab: the lab set's biases (m/s², rad/s), stored in bank 0.
        earlier_set: ``(f_b, g_b, stamp)`` applied at power-up (0x2300 subs 1–7, apply = 1): a
            session earlier the same day with no power cycle since.
        lie_on_sub: ``(index, sub)`` of a REAL32 that silently stores ``written + lie_delta``.
        power_cut_after_writes: the block loses power right after this many counted writes (the
            write lands, its answer is never sent; an interrupted store leaves the old bank).
        power_cut_index: which writes count (an index; ``None``: every write); the same count
            drives ``cable_pulled_after_writes``.
        cable_pulled_after_writes: the link goes dead (cable pulled, both directions) right after
            this many counted writes; the block keeps power and everything it holds.
        restart_bias_f, restart_bias_g: raw bias added at every restart (a new turn-on bias).
        status_bits: status word bits every sample carries (a fault, or reserved bits 8–15 set
            by a block that breaks the ICD).
        on_power_cycle: called (from the link's thread) after each power cycle.
    """

    def __init__(
        self,
        physics: StillBlockPhysics,
        link: str,
        vendor_id: int = 0x000004D2,
        product_code: int = 0x00000101,
        revision: int = 0x00010002,
        serial: int = 4242,
        b_lab: np.ndarray | None = None,
        bg_lab: np.ndarray | None = None,
        earlier_set: tuple[list[float], list[float], int] | None = None,
        lie_on_sub: tuple[int, int] | None = None,
        lie_delta: float = 2e-6,
        power_cut_after_writes: int | None = None,
        power_cut_index: int | None = 0x2300,
        cable_pulled_after_writes: int | None = None,
        status_bits: int = 0,
        restart_bias_f: np.ndarray | None = None,
        restart_bias_g: np.ndarray | None = None,
        power_on_count: int = 57,
        coefficient_revision: int = 4,
        lab_date: int = 1_767_225_600,
        temperature_centi_c: int = 2350,
    ) -> None:
        self.physics = physics
        self.link = link
        self.lock = threading.RLock()
        self.vendor_id, self.product_code, self.revision, self.serial = vendor_id, product_code, revision, serial
        values = lab_values(
            np.zeros(3) if b_lab is None else np.asarray(b_lab), np.zeros(3) if bg_lab is None else np.asarray(bg_lab)
        )
        self.banks: list[list[float] | None] = [values, None]
        self.bank_crc: list[int | None] = [coefficient_crc(values), None]
        self.active_bank = 0
        self.coefficient_revision = coefficient_revision
        self.lab_date = lab_date
        self.power_on_count = power_on_count
        self.temperature = temperature_centi_c
        self.lie_on_sub = lie_on_sub
        self.lie_delta = lie_delta
        self.power_cut_after_writes = power_cut_after_writes
        self.power_cut_index = power_cut_index
        self.counted_writes = 0
        self.cable_pulled_after_writes = cable_pulled_after_writes
        self.cable_pulled = False  # the links neither send nor hear anything once True
        self._cut_pending = False  # the write being applied is the one the power is lost after
        self.power_cycles = 0
        self.restart_bias_f = np.zeros(3) if restart_bias_f is None else np.asarray(restart_bias_f, float)
        self.restart_bias_g = np.zeros(3) if restart_bias_g is None else np.asarray(restart_bias_g, float)
        self.on_power_cycle: Callable[[], None] | None = None
        self.write_log: list[tuple[int, int, bytes]] = []  # every write the block accepted
        self.heartbeat_ms = 100
        self.fault_bits = status_bits  # status bits forced on in every sample (0: none)
        self._power_up()
        if earlier_set is not None:
            f, g, stamp = earlier_set
            self.corr[0:3] = [_f32(x) for x in f]
            self.corr[3:6] = [_f32(x) for x in g]
            self.stamp = int(stamp)
            self.apply = 1
        self.entries = self._build()

    # --- state -----------------------------------------------------------------------------
    def _power_up(self) -> None:
        """Everything volatile at its power-up value."""
        stored = self.banks[self.active_bank]
        assert stored is not None
        self.ram = list(stored)
        self.corr = [0.0] * 6
        self.stamp = 0
        self.apply = 0
        self.rate_hz = 200
        self.operational = self.link == "uart"  # UART streams from power-up; CAN boots pre-operational
        self.seq_total = 0
        self.time_us = 0.0  # block time since power-up, µs
        self.last = (0, 0, 0, 0, 0, 0, 0, 0, 0)
        self.physics.reset_carry()
        self.heartbeat_ms = 100

    def reset_application(self) -> None:
        """NMT reset node: volatile state back to its power-up values (no power lost)."""
        with self.lock:
            self._power_up()

    def power_cycle(self) -> None:
        """Power lost and back: volatile state gone, power-on counter + 1, a new turn-on bias."""
        with self.lock:
            self.power_on_count = (self.power_on_count + 1) & 0xFFFFFFFF
            self.power_cycles += 1
            self.physics.turn_on_f = self.physics.turn_on_f + self.restart_bias_f
            self.physics.turn_on_g = self.physics.turn_on_g + self.restart_bias_g
            self._power_up()
        if self.on_power_cycle is not None:
            self.on_power_cycle()

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def block_time_s(self) -> float:
        """Seconds of samples since power-up (block time)."""
        return self.time_us * 1e-6

    def status_word(self) -> int:
        return (0x40 if self.apply == 1 else 0) | self.fault_bits

    def produce(self, n: int) -> list[tuple[int, int, tuple[int, ...], tuple[int, ...], int, int]]:
        """The next ``n`` samples: (sequence, block time µs, dv counts, dth counts, status, temperature)."""
        with self.lock:
            dv, dth = self.physics.next(n, self.dt)
            status = self.status_word()
            out = []
            for k in range(n):
                seq = self.seq_total & 0xFFFF
                t_us = round(self.time_us) & 0xFFFFFFFF
                self.seq_total += 1
                self.time_us += 1e6 / self.rate_hz
                a = tuple(int(x) for x in dv[k])
                w = tuple(int(x) for x in dth[k])
                out.append((seq, t_us, a, w, status, self.temperature))
            if out:
                seq, t_us, a, w, status, _ = out[-1]
                self.last = (*a, *w, seq, status, t_us)
            return out

    # --- object dictionary -----------------------------------------------------------------
    def _build(self) -> dict[tuple[int, int], Entry]:
        e: dict[tuple[int, int], Entry] = {}

        def const(kind: str, value: object) -> Entry:
            return Entry(kind, "ro", lambda: value)

        e[(0x1000, 0)] = const("u32", 0x00000000)
        e[(0x1001, 0)] = Entry("u8", "ro", lambda: self.error_register())
        e[(0x1008, 0)] = const("str", "SINS-R1")
        e[(0x1010, 0)] = const("u8", 1)
        e[(0x1010, 1)] = Entry("u32", "rw", lambda: 1, self._store, preop_only=True)
        e[(0x1011, 0)] = const("u8", 1)
        e[(0x1011, 1)] = Entry("u32", "rw", lambda: 1, self._restore, preop_only=True)
        if self.link == "can":
            e[(0x1017, 0)] = Entry("u16", "rw", lambda: self.heartbeat_ms, self._set_heartbeat)
        e[(0x1018, 0)] = const("u8", 4)
        e[(0x1018, 1)] = Entry("u32", "ro", lambda: self.vendor_id)
        e[(0x1018, 2)] = Entry("u32", "ro", lambda: self.product_code)
        e[(0x1018, 3)] = Entry("u32", "ro", lambda: self.revision)
        e[(0x1018, 4)] = Entry("u32", "ro", lambda: self.serial)
        e[(0x2000, 0)] = const("u8", 3)
        e[(0x2000, 1)] = Entry(
            "u16", "rw", lambda: self.rate_hz, self._set_rate, check=lambda v: v in RATES_HZ, preop_only=True
        )
        e[(0x2000, 2)] = const("f32", DV_LSB)
        e[(0x2000, 3)] = const("f32", DTH_LSB)
        if self.link == "uart":
            e[(0x2001, 0)] = Entry(
                "u8", "rw", lambda: int(self.operational), self._set_streaming, lambda v: v in (0, 1)
            )
        e[(0x2010, 0)] = const("u8", 9)
        for sub in range(1, 10):
            kind = "i32" if sub <= 6 else ("u16" if sub <= 8 else "u32")
            e[(0x2010, sub)] = Entry(kind, "ro", lambda s=sub: self.last[s - 1])
        e[(0x2011, 0)] = Entry("i16", "ro", lambda: self.temperature)
        e[(0x2100, 0)] = const("u8", 21)
        e[(0x2200, 0)] = const("u8", 30)
        for index, count, base in ((0x2100, 21, 0), (0x2200, 30, 21)):
            for sub in range(1, count + 1):
                k = base + sub - 1
                e[(index, sub)] = Entry(
                    "f32",
                    "rw",
                    lambda k=k: self.ram[k],
                    lambda v, k=k: self.ram.__setitem__(k, _f32(v)),
                    check=_coef_check(index, sub),
                    preop_only=True,
                )
        e[(0x2300, 0)] = const("u8", 8)
        for sub in range(1, 7):
            lim = 0.05 if sub <= 3 else 1e-4
            e[(0x2300, sub)] = Entry(
                "f32",
                "rw",
                lambda s=sub: self.corr[s - 1],
                lambda v, s=sub: self.corr.__setitem__(s - 1, _f32(v)),
                check=lambda v, lim=lim: math.isfinite(v) and abs(v) <= lim,
            )
        e[(0x2300, 7)] = Entry("u32", "rw", lambda: self.stamp, lambda v: setattr(self, "stamp", int(v)))
        e[(0x2300, 8)] = Entry(
            "u8", "rw", lambda: self.apply, lambda v: setattr(self, "apply", int(v)), lambda v: v in (0, 1)
        )
        e[(0x2400, 0)] = const("u8", 4)
        e[(0x2400, 1)] = Entry("u32", "ro", lambda: self.lab_date)
        e[(0x2400, 2)] = Entry("u16", "ro", lambda: self.coefficient_revision)
        e[(0x2400, 3)] = Entry("u32", "ro", lambda: self.bank_crc[self.active_bank])
        e[(0x2400, 4)] = Entry("u32", "ro", lambda: self.power_on_count)
        return e

    def error_register(self) -> int:
        return 0

    def _set_heartbeat(self, v: object) -> None:
        self.heartbeat_ms = int(v)  # type: ignore[call-overload]

    def _set_rate(self, v: object) -> None:
        self.rate_hz = int(v)  # type: ignore[call-overload]

    def _set_streaming(self, v: object) -> None:
        self.operational = bool(v)

    def _store(self, v: object) -> None:
        if v != STORE_SIG:
            raise Abort(BAD_SIGNATURE)
        other = 1 - self.active_bank
        self.banks[other] = list(self.ram)
        self.bank_crc[other] = coefficient_crc(self.ram)
        if self._cut_pending:
            return  # power lost before the new bank's CRC was checked: the old bank stays in force
        self.active_bank = other
        self.coefficient_revision = (self.coefficient_revision + 1) & 0xFFFF

    def _restore(self, v: object) -> None:
        if v != RESTORE_SIG:
            raise Abort(BAD_SIGNATURE)
        stored = self.banks[self.active_bank]
        assert stored is not None
        self.ram = list(stored)

    def lookup(self, index: int, sub: int) -> Entry:
        entry = self.entries.get((index, sub))
        if entry is None:
            if any(i == index for i, _ in self.entries):
                raise Abort(NO_SUB)
            raise Abort(NO_OBJECT)
        return entry

    def read(self, index: int, sub: int) -> bytes:
        """The entry's value on the wire (raises :class:`Abort`)."""
        with self.lock:
            entry = self.lookup(index, sub)
            return entry.encode(entry.get())

    def write(self, index: int, sub: int, data: bytes) -> bool:
        """Apply a write (raises :class:`Abort`); returns False when the block lost power right
        after it (no answer must be sent; :meth:`power_cycle` has run)."""
        with self.lock:
            entry = self.lookup(index, sub)
            if entry.access == "ro" or entry.set is None:
                raise Abort(READ_ONLY)
            size = entry.size()
            if size is not None and len(data) != size:
                raise Abort(BAD_LENGTH)
            if entry.preop_only and self.operational:
                raise Abort(WRONG_STATE)
            value = entry.decode(data) if entry.kind != "str" else data.decode("ascii", "replace")
            if entry.check is not None and not entry.check(value):
                raise Abort(OUT_OF_RANGE)
            counted = self.power_cut_index is None or index == self.power_cut_index
            if counted:
                self.counted_writes += 1
            cut = (
                counted
                and self.power_cut_after_writes is not None
                and self.counted_writes == self.power_cut_after_writes
            )
            self._cut_pending = cut
            try:
                if self.lie_on_sub == (index, sub) and entry.kind == "f32":
                    value = float(value) + self.lie_delta  # type: ignore[arg-type]
                entry.set(value)
            finally:
                self._cut_pending = False
            self.write_log.append((index, sub, bytes(data)))
        if counted and self.counted_writes == self.cable_pulled_after_writes:
            self.cable_pulled = True
            return False
        if cut:
            self.power_cycle()
            return False
        return True

    # --- for the tests ---------------------------------------------------------------------
    def corrections(self) -> tuple[np.ndarray, np.ndarray, int, int]:
        """0x2300 as the block holds it: (f_b m/s², g_b rad/s, stamp, apply)."""
        with self.lock:
            return np.array(self.corr[0:3]), np.array(self.corr[3:6]), self.stamp, self.apply
