"""The coefficient set: OD layout, TOML file, CRC, range checks."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings

from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.files.coefficient_file import coefficients_from_toml
from sinsbench.files.device_profile import load_profile

from .conftest import coefficient_sets


def test_od_layout_follows_the_icd() -> None:
    """Each OD sub lands in the named coefficient (ICD §2 layout tables)."""
    accel = np.arange(1, 22) * 1e-3  # value = sub × 1e-3
    gyro = np.arange(1, 31) * 1e-6
    cs = CoefficientSet.from_od(accel, gyro)
    assert list(cs.accel.scale_pos) == [1e-3, 2e-3, 3e-3]  # subs 1–3 S+
    assert list(cs.accel.scale_neg) == pytest.approx([4e-3, 5e-3, 6e-3])  # 4–6 S-
    assert list(cs.accel.bias) == pytest.approx([7e-3, 8e-3, 9e-3])  # 7–9 b
    A = cs.accel.A_pos
    # 10–15 M+ in order XY, XZ, YX, YZ, ZX, ZY: M_xy multiplies dv_y in accelerometer X's equation.
    assert (A[0, 1], A[0, 2], A[1, 0], A[1, 2], A[2, 0], A[2, 1]) == pytest.approx(tuple(np.arange(10, 16) * 1e-3))
    An = cs.accel.A_neg
    assert (An[0, 1], An[2, 1]) == pytest.approx((16e-3, 21e-3))
    # 0x2200 22–30: F row-major XX, XY, ..., ZZ
    assert (
        cs.F[0, 1] == pytest.approx(23e-6) and cs.F[2, 0] == pytest.approx(28e-6) and cs.F[2, 2] == pytest.approx(30e-6)
    )
    assert cs.accel_od() == pytest.approx(list(accel)) and cs.gyro_od() == pytest.approx(list(gyro))


@settings(max_examples=50, deadline=None)
@given(cs=coefficient_sets)
def test_toml_round_trip_is_exact(cs: CoefficientSet) -> None:
    back = coefficients_from_toml(cs.to_toml())
    assert back.accel_od() == cs.accel_od()
    assert back.gyro_od() == cs.gyro_od()


def test_crc_is_ieee_crc32_over_real32_in_sub_order(lab: CoefficientSet) -> None:
    data = b"".join(struct.pack("<f", v) for v in lab.accel_od() + lab.gyro_od())
    assert lab.crc32() == zlib.crc32(data)
    assert lab.as_float32().crc32() == lab.crc32()


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda s: s.replace("scale_pos = [1.00012", "scale_pos = [1.5"), "accel.scale_pos[0]"),
        (lambda s: s.replace("bias = [0.0012", "bias = [0.9"), "accel.bias[0]"),
        (lambda s: s.replace("\nscale_neg", "\n#scale_neg", 1), "'scale_neg'"),
        (lambda s: s.replace('"sinsbench-coefficients/1"', '"other/9"'), "'format'"),
        (lambda s: s.replace("bias = [0.0012, -0.0008, 0.0005]", "bias = [0.0012, -0.0008]"), "'bias'"),
        (lambda s: s.replace("bias = [0.0012", 'bias = ["x"'), "'bias'"),
    ],
)
def test_malformed_file_names_the_key(lab: CoefficientSet, edit, key: str) -> None:
    text = edit(lab.to_toml())
    assert text != lab.to_toml()
    with pytest.raises(ValueError, match=key.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        coefficients_from_toml(text, "lab.toml", load_profile().ranges)  # the ranges: the EDS's


def test_correction_range_checks() -> None:
    ranges = load_profile().ranges
    assert Corrections([0.01, 0, 0], [1e-5, 0, 0]).range_violations(ranges) == []
    problems = Corrections([0.06, 0, float("nan")], [0, 2e-4, 0]).range_violations(ranges)
    assert len(problems) == 3 and "f_b[X]" in problems[0]
