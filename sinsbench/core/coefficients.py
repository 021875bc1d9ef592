"""The block's coefficient set (method.md §2) in the SINS-R1 object-dictionary layout, and the
pre-launch corrections.

Object-dictionary layout (ICD §2):

* accelerometer object (SINS-R1: 0x2100) sub 1–3 ``S+`` X, Y, Z; 4–6 ``S-``; 7–9 bias ``b``
  (m/s²); 10–15 ``M+`` XY, XZ, YX, YZ, ZX, ZY; 16–21 ``M-`` in the same order.
* gyro object (SINS-R1: 0x2200) sub 1–3 ``K+``; 4–6 ``K-``; 7–9 bias ``bg`` (rad/s); 10–15
  ``N+``; 16–21 ``N-``; 22–30 ``F`` row-major XX … ZZ (rad/s per m/s²).

The object indices themselves are the device profile's (``[objects]``) and the write-check
ranges the EDS's (``LowLimit``/``HighLimit``): the loader gives them to this module as a
:class:`Ranges` (:attr:`sinsbench.protocol.od.ObjectDictionary.ranges`); nothing here knows a
device's numbers.

The TOML file format written by :func:`dumps_toml` is this project's own; it keeps full float64
precision (Python's shortest round-trip repr).
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FORMAT = "sinsbench-coefficients/1"

# (row, column) of the six off-diagonal entries in OD order XY, XZ, YX, YZ, ZX, ZY.
OFFDIAG = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
OFFDIAG_NAMES = ("XY", "XZ", "YX", "YZ", "ZX", "ZY")

ACCEL_SUBS = 21
"""Values of the accelerometer object, subs 1..21 (the model's S±, b, M±)."""
GYRO_SUBS = 30
"""Values of the gyro object, subs 1..30 (K±, bg, N±, F)."""
CORRECTION_SUBS = 6
"""Values of the corrections object, subs 1..6 (f_b, g_b)."""

Limits = tuple[tuple[float, float], ...]
"""``(low, high)`` per sub, in sub order."""


@dataclass(frozen=True)
class Ranges:
    """A block's write-check ranges (ICD §2), ``(low, high)`` per sub: the accelerometer object's
    21, the gyro object's 30 and the corrections' 6 (f_b X..Z in m/s², g_b X..Z in rad/s). Read
    from the EDS by :attr:`sinsbench.protocol.od.ObjectDictionary.ranges`."""

    accel: Limits
    gyro: Limits
    corrections: Limits

    def __post_init__(self) -> None:
        for name, n in (("accel", ACCEL_SUBS), ("gyro", GYRO_SUBS), ("corrections", CORRECTION_SUBS)):
            if len(getattr(self, name)) != n:
                raise ValueError(f"Ranges.{name}: expected {n} (low, high) pairs, got {len(getattr(self, name))}")

    @staticmethod
    def _largest(limits: Limits) -> float:
        return min(min(hi, -lo) for lo, hi in limits)

    @property
    def f_b_max(self) -> float:
        """The largest |f_b| the block accepts on every axis, m/s²."""
        return self._largest(self.corrections[:3])

    @property
    def g_b_max(self) -> float:
        """The largest |g_b| the block accepts on every axis, rad/s."""
        return self._largest(self.corrections[3:])


def _offdiag_matrix(diag: NDArray[np.float64], off: NDArray[np.float64]) -> NDArray[np.float64]:
    A = np.diag(diag)
    for (i, j), value in zip(OFFDIAG, off, strict=True):
        A[i, j] = value
    return A


def _vec(x: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    a = np.array(x, dtype=float).reshape(-1)
    if a.size != n:
        raise ValueError(f"{name}: expected {n} values, got {a.size}")
    return a


@dataclass(frozen=True)
class SensorTriad:
    """Coefficients of one sensor triad: positive/negative scale factors, bias, misalignments.

    For the accelerometers: ``S±`` (dimensionless), ``b`` (m/s²), ``M±`` (dimensionless).
    For the gyros: ``K±``, ``bg`` (rad/s), ``N±``. Misalignments are in OD order XY … ZY.
    """

    scale_pos: NDArray[np.float64]
    scale_neg: NDArray[np.float64]
    bias: NDArray[np.float64]
    mis_pos: NDArray[np.float64]
    mis_neg: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name, n in (("scale_pos", 3), ("scale_neg", 3), ("bias", 3), ("mis_pos", 6), ("mis_neg", 6)):
            object.__setattr__(self, name, _vec(getattr(self, name), n, name))

    @classmethod
    def ideal(cls) -> SensorTriad:
        """Unit scale factors, no bias, no misalignment."""
        return cls(np.ones(3), np.ones(3), np.zeros(3), np.zeros(6), np.zeros(6))

    @property
    def A_pos(self) -> NDArray[np.float64]:
        """3×3 matrix applied to the positive parts: diagonal ``S+``, off-diagonal ``M+``."""
        return _offdiag_matrix(self.scale_pos, self.mis_pos)

    @property
    def A_neg(self) -> NDArray[np.float64]:
        """3×3 matrix applied to the negative parts: diagonal ``S-``, off-diagonal ``M-``."""
        return _offdiag_matrix(self.scale_neg, self.mis_neg)

    def to_od(self) -> list[float]:
        """The 21 values in OD sub order 1..21."""
        return [
            float(x) for x in np.concatenate([self.scale_pos, self.scale_neg, self.bias, self.mis_pos, self.mis_neg])
        ]

    @classmethod
    def from_od(cls, values: ArrayLike) -> SensorTriad:
        """From the 21 values of OD subs 1..21."""
        v = _vec(values, 21, "triad")
        return cls(v[0:3], v[3:6], v[6:9], v[9:15], v[15:21])


@dataclass(frozen=True)
class CoefficientSet:
    """The lab coefficient set stored in the block: accelerometer and gyro triads plus ``F``.

    ``F`` is the gyro acceleration sensitivity, 3×3, rad/s per m/s², multiplying the compensated
    ``DV`` (method.md §2); zero for optical gyros.
    """

    accel: SensorTriad = field(default_factory=SensorTriad.ideal)
    gyro: SensorTriad = field(default_factory=SensorTriad.ideal)
    F: NDArray[np.float64] = field(default_factory=lambda: np.zeros((3, 3)))

    def __post_init__(self) -> None:
        object.__setattr__(self, "F", _vec(self.F, 9, "F").reshape(3, 3))

    # --- object dictionary -------------------------------------------------------------
    def accel_od(self) -> list[float]:
        """Values of 0x2100 subs 1..21."""
        return self.accel.to_od()

    def gyro_od(self) -> list[float]:
        """Values of 0x2200 subs 1..30."""
        return self.gyro.to_od() + [float(x) for x in self.F.reshape(-1)]

    @classmethod
    def from_od(cls, accel: ArrayLike, gyro: ArrayLike) -> CoefficientSet:
        """From the values of 0x2100 subs 1..21 and 0x2200 subs 1..30."""
        a = _vec(accel, ACCEL_SUBS, "0x2100")
        g = _vec(gyro, GYRO_SUBS, "0x2200")
        return cls(SensorTriad.from_od(a), SensorTriad.from_od(g[:21]), g[21:30].reshape(3, 3))

    def as_float32(self) -> CoefficientSet:
        """The set as the block stores it: every value rounded to REAL32."""
        a = np.asarray(self.accel_od(), dtype=np.float32).astype(float)
        g = np.asarray(self.gyro_od(), dtype=np.float32).astype(float)
        return CoefficientSet.from_od(a, g)

    def crc32(self) -> int:
        """ICD 0x2400 sub 3: IEEE CRC-32 over the REAL32 values of 0x2100 then 0x2200, sub order."""
        data = struct.pack(f"<{ACCEL_SUBS + GYRO_SUBS}f", *(self.accel_od() + self.gyro_od()))
        return zlib.crc32(data) & 0xFFFFFFFF

    def range_violations(self, ranges: Ranges) -> list[str]:
        """Write-check violations against a block's ``ranges``, one plain sentence each; empty
        when every value is valid."""
        problems: list[str] = []

        def check(name: str, values: NDArray[np.float64], limits: Limits) -> None:
            for i, (x, (lo, hi)) in enumerate(zip(np.asarray(values).reshape(-1), limits, strict=True)):
                if not math.isfinite(x) or not lo <= x <= hi:
                    problems.append(f"{name}[{i}] = {float(x)!r} is outside [{lo:g}, {hi:g}]")

        for prefix, triad, lim in (("accel", self.accel, ranges.accel), ("gyro", self.gyro, ranges.gyro)):
            check(f"{prefix}.scale_pos", triad.scale_pos, lim[0:3])
            check(f"{prefix}.scale_neg", triad.scale_neg, lim[3:6])
            check(f"{prefix}.bias", triad.bias, lim[6:9])
            check(f"{prefix}.mis_pos", triad.mis_pos, lim[9:15])
            check(f"{prefix}.mis_neg", triad.mis_neg, lim[15:21])
        check("F", self.F, ranges.gyro[21:30])
        return problems

    def with_bias(self, accel_bias: ArrayLike | None = None, gyro_bias: ArrayLike | None = None) -> CoefficientSet:
        """A copy with the given accelerometer (m/s²) and/or gyro (rad/s) biases."""
        accel = self.accel if accel_bias is None else replace(self.accel, bias=np.asarray(accel_bias, float))
        gyro = self.gyro if gyro_bias is None else replace(self.gyro, bias=np.asarray(gyro_bias, float))
        return CoefficientSet(accel, gyro, self.F)

    # --- TOML ----------------------------------------------------------------------------
    def to_toml(self) -> str:
        """This set as a TOML document of the sinsbench coefficient format."""
        return dumps_toml(self)


@dataclass(frozen=True)
class Corrections:
    """Pre-launch corrections (method.md eqs. 8, 9): additive ``f_b`` (m/s²) and ``g_b`` (rad/s),
    body axes X, Y, Z. ICD 0x2300 subs 1–3 and 4–6."""

    f_b: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    g_b: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "f_b", _vec(self.f_b, 3, "f_b"))
        object.__setattr__(self, "g_b", _vec(self.g_b, 3, "g_b"))

    def __add__(self, other: Corrections) -> Corrections:
        return Corrections(self.f_b + other.f_b, self.g_b + other.g_b)

    def range_violations(self, ranges: Ranges) -> list[str]:
        """Write-check violations of the corrections' subs 1–6 against a block's ``ranges``;
        empty when valid."""
        out = []
        for name, v, lims in (("f_b", self.f_b, ranges.corrections[:3]), ("g_b", self.g_b, ranges.corrections[3:])):
            for i, (x, (lo, hi)) in enumerate(zip(v, lims, strict=True)):
                if not math.isfinite(x) or not lo <= x <= hi:
                    bound = f"±{hi:g}" if lo == -hi else f"[{lo:g}, {hi:g}]"
                    out.append(f"{name}[{'XYZ'[i]}] = {float(x)!r} exceeds {bound}")
        return out


# --- the TOML format ---------------------------------------------------------------------
_TRIAD_KEYS = (
    ("scale_pos", 3, "positive scale factors X, Y, Z"),
    ("scale_neg", 3, "negative scale factors X, Y, Z"),
    ("bias", 3, "biases X, Y, Z"),
    ("misalignment_pos", 6, "positive misalignments XY, XZ, YX, YZ, ZX, ZY"),
    ("misalignment_neg", 6, "negative misalignments XY, XZ, YX, YZ, ZX, ZY"),
)


def _fmt_list(values: ArrayLike) -> str:
    return "[" + ", ".join(repr(float(x)) for x in np.asarray(values).reshape(-1)) + "]"


def dumps_toml(cs: CoefficientSet) -> str:
    """Serialise a coefficient set; every float keeps its exact float64 value."""
    lines = [f'format = "{FORMAT}"']
    for section, triad, unit in (("accelerometer", cs.accel, "m/s²"), ("gyro", cs.gyro, "rad/s")):
        lines += ["", f"[{section}]  # biases in {unit}"]
        for (key, _, _), attr in zip(
            _TRIAD_KEYS, ("scale_pos", "scale_neg", "bias", "mis_pos", "mis_neg"), strict=True
        ):
            lines.append(f"{key} = {_fmt_list(getattr(triad, attr))}")
    lines.append("# gyro acceleration sensitivity F, rad/s per m/s², rows X, Y, Z")
    lines.append("accel_sensitivity = [" + ", ".join(_fmt_list(r) for r in cs.F) + "]")
    return "\n".join(lines) + "\n"


def _number_list(table: dict[str, Any], key: str, n: int, where: str) -> NDArray[np.float64]:
    if key not in table:
        raise ValueError(f"{where}: missing key '{key}'")
    value = table[key]
    if (
        not isinstance(value, list)
        or len(value) != n
        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
    ):
        raise ValueError(f"{where}: key '{key}' must be a list of {n} numbers, got {value!r}")
    return np.array(value, dtype=float)


def from_toml_dict(doc: dict[str, Any], source: str = "<string>", ranges: Ranges | None = None) -> CoefficientSet:
    """Build a set from a parsed TOML document; a missing or malformed key raises ValueError, and
    with ``ranges`` so does a value outside them."""
    if doc.get("format") != FORMAT:
        raise ValueError(f"{source}: key 'format' must be {FORMAT!r}, got {doc.get('format')!r}")
    triads = []
    for section in ("accelerometer", "gyro"):
        table = doc.get(section)
        if not isinstance(table, dict):
            raise ValueError(f"{source}: missing table [{section}]")
        vals = [_number_list(table, key, n, f"{source} [{section}]") for key, n, _ in _TRIAD_KEYS]
        triads.append(SensorTriad(*vals))
    gyro = doc["gyro"]
    if "accel_sensitivity" not in gyro:
        raise ValueError(f"{source} [gyro]: missing key 'accel_sensitivity'")
    F = gyro["accel_sensitivity"]
    if not isinstance(F, list) or len(F) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in F):
        raise ValueError(f"{source} [gyro]: key 'accel_sensitivity' must be a 3×3 list of numbers")
    F_arr = np.array([_number_list({"row": r}, "row", 3, f"{source} [gyro] accel_sensitivity") for r in F])
    cs = CoefficientSet(triads[0], triads[1], F_arr)
    problems = [] if ranges is None else cs.range_violations(ranges)
    if problems:
        raise ValueError(f"{source}: values outside the ICD ranges: " + "; ".join(problems))
    return cs
