"""The SINS-R1 block's behaviour, independent of the link: its object dictionary with the ICD's
write checks and abort codes, the pre-operational/operational rules, the two-bank coefficient
store with CRC and revision, the volatile pre-launch corrections, identity, the status word, and
its samples, produced from the simulated physics in device time (not wall time).

Write checks run in this order: the object exists, it is writable, the value has the type's
length, the state allows the write, the value is in range, a store/restore signature is right.
Thread-safe: the link servers call it from their own threads.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from sinsbench.core.coefficients import ACCEL_SUBS, CORRECTION_SUBS, GYRO_SUBS, CoefficientSet, Corrections
from sinsbench.files.device_profile import DeviceProfile, load_profile
from sinsbench.protocol import abort
from sinsbench.protocol.abort import ParameterError
from sinsbench.protocol.od import (
    DEVICE_NAME,
    ERROR_REGISTER,
    HEARTBEAT,
    PRODUCT_CODE,
    RESTORE,
    RESTORE_SIGNATURE,
    REVISION_NUMBER,
    SERIAL_NUMBER,
    STORE,
    STORE_SIGNATURE,
    TPDO_COMMUNICATION,
    TPDO_MAPPING,
    VENDOR_ID,
    Entry,
    ObjectDictionary,
)
from sinsbench.protocol.samples import (
    STATUS_CORRECTIONS_APPLIED,
    STATUS_CRC_MISMATCH,
    STATUS_SPIN_MOTOR,
    STATUS_TEMPERATURE,
    STATUS_WARM_UP,
    SampleBatch,
)
from sinsbench.sim.physics import BlockSpec, SimRecord, simulate, still_truth

TEMPERATURE_RANGE_C = (-40.0, 70.0)


@dataclass
class Faults:
    """Fault-injection hooks (for the reliability tests and demos). All off by default.

    Attributes:
        drop_samples: absolute sample numbers whose frames the link does not send.
        drop_probability: chance that a sample's frame(s) are lost.
        corrupt_probability: chance that a sample's UART frame has a byte flipped (CAN: its TPDO
            is lost instead, the bus's CRC would discard it).
        silent: the block sends nothing at all (no samples, replies or heartbeat).
        reply_delay_s: delay before every parameter reply, s.
        drop_replies: the next this many parameter replies are lost (the request still acts).
        abort_codes: forced abort code per (index, sub) address.
        power_cut_after_writes: cut the power after this many more accepted writes (a store counts).
        cut_during_store: the next store is interrupted by a power cut before the bank switch.
        status_bits: ORed into every sample's status word.
        nv_crc_mismatch: the stored bank fails its CRC check (status bit 5).
        temperature_c: overrides the block temperature, °C.
        at: (device time in s since power-up, action) pairs: each action runs once, on the block,
            when its device time comes (a fault at a chosen moment of the block's own time, however
            fast or slow the host reads).
        spin_up_s: the gyro spin motor reaches speed this long after power-up (status bit 2).
        warm_up_s: warm-up completes this long after power-up (status bit 7).
        reboot_s: how long the block is dark after a power cut, s (device time).
        lie_on: addresses whose writes store a different value every time (a block that silently
            corrupts an entry: REAL32 values are offset by a growing amount, integers by 1).
        after_write: (k, action) pairs: each action runs once, on the block, right after the k-th
            accepted write from when it was armed (its reply is then sent only if the block is
            still lit: a cut or a pulled cable takes it).
        heartbeat_stopped: the CANopen heartbeat producer stops (PDOs and SDOs go on).
        repeat_samples: absolute sample numbers the link sends twice, identical (a repeated frame).
        late_samples: absolute sample numbers the link sends after the next one (out of order).
    """

    drop_samples: set[int] = field(default_factory=set)
    drop_probability: float = 0.0
    corrupt_probability: float = 0.0
    silent: bool = False
    reply_delay_s: float = 0.0
    drop_replies: int = 0
    abort_codes: dict[tuple[int, int], int] = field(default_factory=dict)
    power_cut_after_writes: int | None = None
    cut_during_store: bool = False
    status_bits: int = 0
    nv_crc_mismatch: bool = False
    temperature_c: float | None = None
    at: list[tuple[float, Callable[[VirtualBlock], None]]] = field(default_factory=list)
    spin_up_s: float = 0.0
    warm_up_s: float = 0.0
    reboot_s: float = 0.5
    lie_on: set[tuple[int, int]] = field(default_factory=set)
    after_write: list[tuple[int, Callable[[VirtualBlock], None]]] = field(default_factory=list)
    heartbeat_stopped: bool = False
    repeat_samples: set[int] = field(default_factory=set)
    late_samples: set[int] = field(default_factory=set)


@dataclass
class Bank:
    """One non-volatile coefficient bank: the 0x2100 and 0x2200 values (REAL32), revision, CRC."""

    accel: list[float]
    gyro: list[float]
    revision: int
    crc: int


def _f32(x: float) -> float:
    return float(np.float32(x))


if TYPE_CHECKING:
    from sinsbench.sim.physics import Slew


class VirtualBlock:
    """A SINS-R1 block.

    Args:
        spec: the physics (its ``lab`` is the set stored in the block at delivery).
        seed: seed of the first power-up; each later power-up uses ``seed + n``.
        link: ``"can"`` (boots pre-operational) or ``"uart"`` (streams from power-up, has 0x2001).
        serial: identity serial number.
        chunk_s: physics is simulated this many seconds ahead at a time.
        lab_date: 0x2400 sub 1, UNIX time.
        profile: the device profile (its EDS: the dictionary, identity and defaults; its objects,
            sample rates, pre-operational-only entries).
    """

    def __init__(
        self,
        spec: BlockSpec,
        seed: int = 1,
        link: str = "can",
        serial: int = 1,
        chunk_s: float = 60.0,
        lab_date: int = 1_780_000_000,
        profile: DeviceProfile | None = None,
    ) -> None:
        if link not in ("can", "uart"):
            raise ValueError(f"link must be 'can' or 'uart', got {link!r}")
        self.link = link
        self.profile = profile or load_profile()
        self.od: ObjectDictionary = self.profile.od(uart=link == "uart")
        stored = spec.lab.as_float32()
        self.spec = replace(spec, lab=stored)
        self.seed = seed
        self.serial = serial
        self.chunk_s = chunk_s
        self.lab_date = lab_date
        self.faults = Faults()
        od, self.o = self.od, self.od.objects
        # the EDS's identity (another make: set these)
        self.device_name, self.vendor_id, self.product_code = (
            str(od.default(DEVICE_NAME)),
            int(od.default(*VENDOR_ID)),
            int(od.default(*PRODUCT_CODE)),
        )
        self.revision = int(od.default(*REVISION_NUMBER))
        self.lock = threading.RLock()
        crc = stored.crc32()
        self.banks = [
            Bank(stored.accel_od(), stored.gyro_od(), 1, crc),
            Bank(stored.accel_od(), stored.gyro_od(), 0, 0),
        ]
        self.active_bank = 0
        self.power_on_counter = 0
        self.heartbeat_ms = int(od.default(HEARTBEAT))
        self.events: list[str] = []
        self._lies = 0
        self.power_up()

    # --- power -----------------------------------------------------------------------------
    def power_up(self, dark_until: float = 0.0) -> None:
        """Boot: RAM from the active bank, volatile objects cleared, a new turn-on bias."""
        with self.lock:
            if self.spec.slews and hasattr(self, "sample_index"):  # the block keeps the attitude it was turned to
                now = self.device_time_s
                self.spec = replace(self.spec, slews=tuple(replace(s, time_s=s.time_s - now) for s in self.spec.slews))
            self.power_on_counter += 1
            bank = self.banks[self.active_bank]
            self.accel = list(bank.accel)
            self.gyro = list(bank.gyro)
            self.prelaunch = [0.0] * 6
            self.stamp = 0
            self.apply = 0
            self.operational = self.link == "uart"
            self.rate_hz = round(self.spec.rate_hz)
            self.sample_index = 0  # samples since power-up
            self.dark_until = dark_until  # monotonic time until which the block is off (after a cut)
            self._segment = 0  # a new segment of physics starts at every sample-rate change
            self._seg_start = 0  # sample index where the segment starts
            self._seg_time_s = 0.0  # its time since power-up, s
            self._chunks: dict[tuple[int, int], SimRecord] = {}
            self._turn_on: Corrections | None = None
            self._last_status = 0
            self._chunk(0)  # the first physics chunk is ready before anyone asks
            self.events.append(f"power-up #{self.power_on_counter}")

    def power_cut(self) -> None:
        """Cut the power now: the block goes dark for ``faults.reboot_s`` and then boots."""
        with self.lock:
            self.events.append("power cut")
            until = time.monotonic() + self.faults.reboot_s
            self.dark_until = until  # dark first: a link thread must never see the new power-up lit
            self.power_up(dark_until=until)

    @property
    def dark(self) -> bool:
        """Whether the block is off or silenced (sends nothing)."""
        return self.faults.silent or time.monotonic() < self.dark_until

    # --- coefficients ----------------------------------------------------------------------
    def coefficients(self) -> CoefficientSet:
        """The coefficient set in RAM (what the block compensates with)."""
        with self.lock:
            return CoefficientSet.from_od(self.accel, self.gyro)

    def stored_coefficients(self) -> CoefficientSet:
        """The set in the active non-volatile bank."""
        with self.lock:
            b = self.banks[self.active_bank]
            return CoefficientSet.from_od(b.accel, b.gyro)

    def preset_corrections(self, c: Corrections, stamp: int, apply: int = 1) -> None:
        """Start from an earlier session's 0x2300 in this power-up (what a second session of the
        day finds): ``c`` (m/s², rad/s), the stamp and the apply flag, as REAL32."""
        with self.lock:
            self.prelaunch = [_f32(v) for v in (*c.f_b, *c.g_b)]
            self.stamp, self.apply = int(stamp), int(apply)

    def corrections(self) -> Corrections:
        """The volatile pre-launch corrections, 0x2300 subs 1–6."""
        with self.lock:
            return Corrections(np.array(self.prelaunch[:3]), np.array(self.prelaunch[3:]))

    def _store(self) -> None:
        new = 1 - self.active_bank
        old = self.banks[self.active_bank]
        data = CoefficientSet.from_od(self.accel, self.gyro)
        self.banks[new] = Bank(list(self.accel), list(self.gyro), (old.revision + 1) & 0xFFFF, data.crc32())
        if self.faults.cut_during_store:
            self.faults.cut_during_store = False
            self.banks[new].crc ^= 0xFFFFFFFF  # half-written: its CRC does not check, no switch
            self.power_cut()
            return
        self.active_bank = new
        self.events.append(f"store: revision {self.banks[new].revision}")

    # --- object dictionary -----------------------------------------------------------------
    def _get(self, index: int, sub: int) -> Any:
        o = self.o
        if index == o.accelerometer and 1 <= sub <= ACCEL_SUBS:
            return self.accel[sub - 1]
        if index == o.gyro and 1 <= sub <= GYRO_SUBS:
            return self.gyro[sub - 1]
        if index == o.corrections and 1 <= sub <= CORRECTION_SUBS:
            return self.prelaunch[sub - 1]
        bank = self.banks[self.active_bank]
        crc = bank.crc ^ (0xFFFFFFFF if self.faults.nv_crc_mismatch else 0)
        fixed = {
            (ERROR_REGISTER, 0): 0x01 if self._last_status & 0x3 else 0,
            (DEVICE_NAME, 0): self.device_name,
            STORE: 1,
            RESTORE: 1,
            (HEARTBEAT, 0): self.heartbeat_ms,
            VENDOR_ID: self.vendor_id,
            PRODUCT_CODE: self.product_code,
            REVISION_NUMBER: self.revision,
            SERIAL_NUMBER: self.serial,
            o.rate: self.rate_hz,
            o.dv_lsb: self.spec.dv_lsb,
            o.dth_lsb: self.spec.dth_lsb,
            o.stream_state: int(self.operational),
            o.temperature_value: round(self._temperature() * 100),
            o.stamp: self.stamp,
            o.apply: self.apply,
            o.lab_date: self.lab_date,
            o.revision: bank.revision,
            o.crc: crc,
            o.power_on: self.power_on_counter,
        }
        if (index, sub) in fixed:
            return fixed[(index, sub)]
        if index == o.sample and 1 <= sub <= o.SAMPLE_FIELDS:
            last = self._latest
            return last[sub - 1] if last is not None else 0
        return self.od.entry(index, sub).default

    _latest: tuple[int, ...] | None = None

    def read(self, index: int, sub: int) -> Any:
        """The value of an entry; ParameterError with the ICD code when there is none."""
        with self.lock:
            entry = self.od.entry(index, sub)
            forced = self.faults.abort_codes.get((index, sub))
            if forced:
                raise ParameterError(forced, index, sub)
            if "r" not in entry.access and entry.access != "const":
                raise ParameterError(abort.WRITE_ONLY, index, sub)
            return self._get(index, sub)

    def read_raw(self, index: int, sub: int) -> bytes:
        """The wire bytes of an entry's value."""
        return self.od.entry(index, sub).encode(self.read(index, sub))

    def _writable(self, index: int, sub: int) -> Entry:
        """The entry, if it exists, is writable and no fault hook forces an abort on it."""
        entry = self.od.entry(index, sub)
        forced = self.faults.abort_codes.get((index, sub))
        if forced:
            raise ParameterError(forced, index, sub)
        if not entry.writable:
            raise ParameterError(abort.READ_ONLY, index, sub)
        return entry

    def write_raw(self, index: int, sub: int, data: bytes) -> None:
        """Write wire bytes to an entry, with every ICD check; ParameterError on refusal."""
        with self.lock:
            entry = self._writable(index, sub)
            if entry.size is not None and len(data) != entry.size:
                raise ParameterError(abort.WRONG_LENGTH, index, sub)
            self.write(index, sub, entry.decode(data))

    def write(self, index: int, sub: int, value: Any) -> None:
        """Write a value (already decoded) with the state, range and signature checks."""
        with self.lock:
            entry = self._writable(index, sub)
            if self.operational and self.profile.is_preop_only(index, sub):
                raise ParameterError(abort.WRONG_STATE, index, sub)
            entry.check_range(value)
            if (index, sub) == self.o.rate and value not in self.profile.rates_hz:
                raise ParameterError(
                    abort.OUT_OF_RANGE, index, sub, f"{value} Hz is not one of {self.profile.rates_hz}"
                )
            if (index, sub) in (STORE, RESTORE):
                expected = STORE_SIGNATURE if (index, sub) == STORE else RESTORE_SIGNATURE
                if value != expected:
                    raise ParameterError(abort.BAD_SIGNATURE, index, sub)
            if (index, sub) in self.faults.lie_on:
                self._lies += 1
                value = value + 1 if isinstance(value, int) else value + 1e-6 * self._lies
            self._apply_write(index, sub, value)
            self._count_write()

    def _apply_write(self, index: int, sub: int, value: Any) -> None:
        o = self.o
        if index == o.accelerometer:
            self.accel[sub - 1] = _f32(value)
        elif index == o.gyro:
            self.gyro[sub - 1] = _f32(value)
        elif index == o.corrections:
            if sub <= CORRECTION_SUBS:
                self.prelaunch[sub - 1] = _f32(value)
            elif sub == o.STAMP_SUB:
                self.stamp = int(value)
            else:
                self.apply = int(value)
        elif (index, sub) == STORE:
            self._store()
        elif (index, sub) == RESTORE:
            bank = self.banks[self.active_bank]
            self.accel, self.gyro = list(bank.accel), list(bank.gyro)
        elif (index, sub) == o.rate:
            if int(value) != self.rate_hz:
                self._seg_time_s += (self.sample_index - self._seg_start) / self.rate_hz
                self._seg_start = self.sample_index
                self._segment += 1
                self._chunks.clear()
                self.rate_hz = int(value)  # physics continues at the new rate
        elif (index, sub) == o.stream_state:
            self.operational = bool(value)
        elif (index, sub) == (HEARTBEAT, 0):
            self.heartbeat_ms = int(value)
        elif 0 <= index - TPDO_COMMUNICATION < self.od.tpdo_count or 0 <= index - TPDO_MAPPING < self.od.tpdo_count:
            pass  # accepted; the block's PDO layout is fixed (ICD §4): the EDS's

    def _count_write(self) -> None:
        for item in list(self.faults.after_write):
            k, action = item
            if k <= 1:
                self.faults.after_write.remove(item)
                action(self)
            else:
                self.faults.after_write[self.faults.after_write.index(item)] = (k - 1, action)
        n = self.faults.power_cut_after_writes
        if n is not None:
            if n <= 1:
                self.faults.power_cut_after_writes = None
                self.power_cut()
            else:
                self.faults.power_cut_after_writes = n - 1

    def take_reply_drop(self) -> bool:
        """Whether the reply about to be sent is to be lost (fault hook ``drop_replies``)."""
        with self.lock:
            if self.faults.drop_replies > 0:
                self.faults.drop_replies -= 1
                return True
            return False

    def skip_to(self, sample_index: int) -> None:
        """Move device time on to ``sample_index`` samples since power-up (to reach a wrap quickly)."""
        with self.lock:
            self.sample_index = int(sample_index)

    # --- turning the block (a turntable or launcher: sinsbench.sim.turntable) -----------------
    @property
    def device_time_s(self) -> float:
        """Time of the next sample's start since power-up, s (device time)."""
        with self.lock:
            return self._seg_time_s + (self.sample_index - self._seg_start) / self.rate_hz

    def attitude(self, t_s: float | None = None) -> np.ndarray:
        """The block's true ``C_bt`` at device time ``t_s`` (default: now)."""
        from sinsbench.sim.physics import attitude_at

        with self.lock:
            return attitude_at(self.spec, self.device_time_s if t_s is None else t_s)

    def turn(
        self, rotation_b: np.ndarray, rate_rad_s: float, accel_rad_s2: float, start_s: float | None = None
    ) -> Slew:
        """Start turning the block now (device time), or at device time ``start_s`` when that is
        later, by the rotation vector ``rotation_b`` (rad, about an axis fixed to the block, in body
        axes) at ``rate_rad_s`` with ``accel_rad_s2`` (:class:`~sinsbench.sim.physics.Slew`); the
        samples from then on follow it, on every link. Returns the slew (its ``time_s``, ``end_s``)."""
        from sinsbench.sim.physics import Slew

        with self.lock:
            now = self.device_time_s
            if self.spec.slews and self.spec.slews[-1].end_s > now:
                raise RuntimeError("the block is still turning")
            if start_s is not None and start_s > now:
                now = float(start_s)
            rot = np.asarray(rotation_b, dtype=float).reshape(3)
            angle = float(np.linalg.norm(rot))
            axis = rot / angle if angle > 0 else np.array([0.0, 0.0, 1.0])
            slew = Slew(now, axis, angle, float(rate_rad_s), float(accel_rad_s2))
            self.spec = replace(self.spec, slews=(*self.spec.slews, slew))
            self._chunks.clear()  # the same seeds: samples before the turn come out the same
            self.events.append(f"turn: {np.degrees(angle):.3f}° over {slew.duration_s:.2f} s")
            return slew

    # --- samples ---------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """Sample time, s."""
        return 1.0 / self.rate_hz

    def _temperature(self) -> float:
        """The block's temperature now (at the latest sample it produced), °C: the fault hook's,
        else the physics' (the warm-up curve of ``spec.thermal``, or the constant ``temperature_c``)."""
        if self.faults.temperature_c is not None:
            return self.faults.temperature_c
        if self.spec.thermal is None:
            return self.spec.temperature_c
        return float(self._sample_temperatures(max(self.sample_index - 1, self._seg_start), 1)[0])

    def _power_seed(self) -> int:
        """Seed of this power-up's continuous physics (sway, wander, warm-up): one per power-up,
        so chunks and rate changes join without a step."""
        return self.seed + 100_000 * (self.power_on_counter - 1)

    def _chunk(self, k: int) -> SimRecord:
        """Chunk ``k`` of the current rate segment: ``chunk_s`` of physics from a fixed boundary,
        so the samples are the same however the host reads them."""
        key = (self._segment, k)
        rec = self._chunks.get(key)
        if rec is None:
            spec = replace(self.spec, rate_hz=float(self.rate_hz))
            seed = self.seed + 100_000 * (self.power_on_counter - 1) + 1000 * self._segment + k
            rec = simulate(
                spec,
                self.chunk_s,
                seed,
                self._turn_on,
                start_s=self._seg_time_s + k * self.chunk_s,
                power_seed=self._power_seed(),
            )
            if self._turn_on is None:
                self._turn_on = rec.turn_on
            if len(self._chunks) >= 3:
                self._chunks.pop(next(iter(self._chunks)))
            self._chunks[key] = rec
        return rec

    def _counts(self, start: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Raw counts of samples ``start .. start + n - 1`` (indices since power-up)."""
        dv, dth, _ = self._samples(start, n)
        return dv, dth

    def _sample_temperatures(self, start: int, n: int) -> np.ndarray:
        """The physics' temperature of samples ``start .. start + n - 1``, °C."""
        return self._samples(start, n)[2]

    def _samples(self, start: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Raw counts and temperatures (°C) of samples ``start .. start + n - 1`` (indices since power-up)."""
        per = round(self.chunk_s * self.rate_hz)
        dv = np.empty((n, 3), np.int64)
        dth = np.empty((n, 3), np.int64)
        temp = np.empty(n)
        i = 0
        while i < n:
            rel = start + i - self._seg_start
            k, a = divmod(rel, per)
            m = min(per - a, n - i)
            rec = self._chunk(k)
            dv[i : i + m] = rec.dv_counts[a : a + m]
            dth[i : i + m] = rec.dth_counts[a : a + m]
            temp[i : i + m] = rec.temperature_c[a : a + m]
            i += m
        return dv, dth, temp

    def _ram_delta(self, rec: SimRecord, ram: CoefficientSet | None = None) -> Corrections:
        """What the truth changes by when the block compensates with its RAM set (0x2100/0x2200 as
        written since power-up, a plan session's ``S±`` say), or with ``ram``, instead of the stored
        set the physics' truth is computed against: the corrections are those of the set in force."""
        ram = CoefficientSet.from_od(self.accel, self.gyro) if ram is None else ram
        lab = self.spec.lab
        if ram.accel_od() == lab.accel_od() and ram.gyro_od() == lab.gyro_od():
            return Corrections()
        spec = replace(self.spec, rate_hz=float(self.rate_hz))
        new = still_truth(replace(spec, lab=ram), rec.C_rest, rec.turn_on)
        old = still_truth(spec, rec.C_rest, rec.turn_on)
        return Corrections(new.f_b - old.f_b, new.g_b - old.g_b)

    def truth(self) -> Corrections:
        """The corrections a still-pose estimate should find in this power-up (the simulator's
        truth), for the coefficient set in RAM (what the block compensates with)."""
        with self.lock:
            per = round(self.chunk_s * self.rate_hz)
            rec = self._chunk((self.sample_index - self._seg_start) // per)
            return rec.truth + self._ram_delta(rec)

    def truth_now(self, sample: int | None = None, coefficients: CoefficientSet | None = None) -> Corrections:
        """:meth:`truth` plus the bias wander and the temperature's effect at the latest sample the
        block produced, or at ``sample`` (its number since power-up) of the present power-up
        (what an estimate referred to this moment should find; the simulator's truth),
        in the launcher's rest pose at the end of that sample's physics chunk (a bump's turn later in
        the chunk included: the still-pose truth depends on the pose only through scale factors),
        for the coefficient set in RAM (what the block compensates with), or for ``coefficients``
        (the RAM set with the true ``S±``, say: the bias alone)."""
        with self.lock:
            per = round(self.chunk_s * self.rate_hz)
            last = max(self.sample_index - 1, self._seg_start) if sample is None else int(sample)
            k, a = divmod(last - self._seg_start, per)
            rec = self._chunk(k)
            if a == rec.n - 1:
                return rec.truth_end + self._ram_delta(rec, coefficients)
            ram = CoefficientSet.from_od(self.accel, self.gyro) if coefficients is None else coefficients
            spec = replace(self.spec, rate_hz=float(self.rate_hz), lab=ram)
            th = spec.thermal
            if th is None:
                return still_truth(spec, rec.C_rest, rec.turn_on, rec.wander_accel[a], rec.wander_gyro[a])
            dT = float(rec.temperature_c[a]) - th.lab_c
            return still_truth(
                spec,
                rec.C_rest,
                rec.turn_on,
                rec.wander_accel[a],
                rec.wander_gyro[a],
                1.0 + dT * th.accel_scale_tc,
                1.0 + dT * th.gyro_scale_tc,
            )

    def next_samples(self, n: int) -> tuple[SampleBatch, np.ndarray]:
        """The next ``n`` samples and their absolute sample numbers (device time advances by ``n dt``);
        one more when the last would be a late sample (``Faults.late_samples``)."""
        with self.lock:
            due = [a for a in self.faults.at if a[0] <= self.sample_index / self.rate_hz]
            for item in due:
                self.faults.at.remove(item)
                item[1](self)
            if self.dark:
                return SampleBatch.empty(), np.zeros(0, np.int64)
            start = self.sample_index
            if n >= 1 and start + n - 1 in self.faults.late_samples:
                # a late sample goes out after the next one, so it is never the last of a batch:
                # one more sample (a batch of one would otherwise send it on time, unnoticed)
                n += 1
            dv, dth, temp_phys = self._samples(start, n)
            idx = np.arange(start, start + n)
            t_s = (idx + 1) / self.rate_hz
            status = np.full(n, self.faults.status_bits, dtype=np.uint16)
            if self.apply == 1:
                status |= STATUS_CORRECTIONS_APPLIED
            if self.faults.nv_crc_mismatch:
                status |= STATUS_CRC_MISMATCH
            lo, hi = TEMPERATURE_RANGE_C
            forced = self.faults.temperature_c
            temp = np.round((np.full(n, forced) if forced is not None else temp_phys) * 100) / 100.0  # 0.01 °C
            status[(temp < lo) | (temp > hi)] |= STATUS_TEMPERATURE
            status[t_s < self.faults.spin_up_s] |= STATUS_SPIN_MOTOR
            status[t_s < self.faults.warm_up_s] |= STATUS_WARM_UP
            batch = SampleBatch(
                (idx & 0xFFFF).astype(np.uint16),
                (np.round(t_s * 1e6).astype(np.int64) & 0xFFFFFFFF).astype(np.uint32),
                dv.astype(np.int32),
                dth.astype(np.int32),
                status,
                temp,
            )
            self.sample_index += n
            if n:
                self._latest = (
                    *batch.dv[-1],
                    *batch.dth[-1],
                    int(batch.seq[-1]),
                    int(status[-1]),
                    int(batch.time_us[-1]),
                )
                self._last_status = int(status[-1])
            if self.faults.late_samples or self.faults.repeat_samples:
                order = np.arange(n)
                for k in np.flatnonzero(np.isin(idx[:-1], list(self.faults.late_samples))):
                    order[k], order[k + 1] = order[k + 1], order[k]
                order = np.repeat(order, 1 + np.isin(idx[order], list(self.faults.repeat_samples)))
                batch, idx = batch[order], idx[order]
            return batch, idx

    def keep_mask(self, idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Which of these samples' frames the link sends (fault hooks ``drop_*``)."""
        keep = np.ones(idx.shape[0], bool)
        if self.faults.drop_samples:
            keep &= ~np.isin(idx, np.fromiter(self.faults.drop_samples, dtype=np.int64))
        if self.faults.drop_probability > 0:
            keep &= rng.random(idx.shape[0]) >= self.faults.drop_probability
        return keep
