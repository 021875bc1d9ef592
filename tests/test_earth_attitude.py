"""Earth model and attitude helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sinsbench.core import attitude as att
from sinsbench.core.attitude import (
    parse_axis,
    prefix_products,
    rotation_matrix,
    rotation_vector,
    tangent_from_up_and_reference,
)
from sinsbench.core.earth import W_IE, earth_rate_t, normal_gravity, north_east_t


def test_normal_gravity_reference_values() -> None:
    """WGS-84 (NIMA TR8350.2): 9.7803253359 at the equator, 9.8321849378 at the poles, m/s²."""
    assert normal_gravity(0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert normal_gravity(math.pi / 2) == pytest.approx(9.8321849378, abs=1e-9)
    # free-air gradient near the surface ≈ -3.086e-6 s⁻² at 45°
    grad = (normal_gravity(math.radians(45), 1000.0) - normal_gravity(math.radians(45), 0.0)) / 1000.0
    assert grad == pytest.approx(-3.086e-6, rel=2e-3)


@pytest.mark.parametrize("az_deg", [0.0, 47.0, 90.0, 200.0])
def test_earth_rate_points_north_and_up(az_deg: float) -> None:
    lat, az = math.radians(35.0), math.radians(az_deg)
    w = earth_rate_t(lat, az)
    north, east = north_east_t(az)
    assert np.linalg.norm(w) == pytest.approx(W_IE)
    assert np.dot(w, north) == pytest.approx(W_IE * math.cos(lat))
    assert np.dot(w, east) == pytest.approx(0.0, abs=1e-20)
    assert np.cross(east, north) == pytest.approx([0, 0, 1])  # east × north = up: right-handed


def test_rotation_matrix_matches_scipy_and_inverts() -> None:
    rng = np.random.default_rng(1)
    phi = np.vstack([rng.normal(size=(20, 3)), rng.normal(size=(20, 3)) * 1e-7])
    R = rotation_matrix(phi)
    assert np.allclose(R, Rotation.from_rotvec(phi).as_matrix(), atol=1e-15)
    for p, r in zip(phi[:5], R[:5], strict=True):
        assert np.allclose(rotation_vector(r), p, atol=1e-12)


@pytest.mark.parametrize("scale", [1e-9, 1e-5, 1e-3, 3e-3, 0.3, 3.1])
def test_the_rotations_are_scipys_numbers(scale: float) -> None:
    """The core's rotations are scipy Rotation's arithmetic: the same bits for a vector or a stack
    (from_rotvec, as_matrix, from_matrix, composition; as_rotvec of one matrix), on both sides of
    the 1e-3 rad series threshold."""
    rng = np.random.default_rng(7)
    phi, other = rng.normal(size=(2, 500, 3)) * scale
    r, r2 = Rotation.from_rotvec(phi), Rotation.from_rotvec(other)
    xyzw = r.as_quat()
    assert np.array_equal(att.quat_from_rotvec(phi), np.roll(xyzw, 1, axis=-1))
    assert np.array_equal(rotation_matrix(phi), r.as_matrix())
    assert all(np.array_equal(rotation_matrix(p), m) for p, m in zip(phi[:50], r.as_matrix()[:50], strict=True))
    M = r.as_matrix()
    assert np.array_equal(att.quat_from_matrix(M), np.roll(Rotation.from_matrix(M).as_quat(), 1, axis=-1))
    assert all(
        np.array_equal(rotation_vector(m), v)
        for m, v in zip(M[:50], Rotation.from_matrix(M[:50]).as_rotvec(), strict=True)
    )
    composed = att.quat_normalize(att.quat_multiply(att.quat_from_rotvec(phi), att.quat_from_rotvec(other)))
    assert np.array_equal(composed, np.roll((r * r2).as_quat(), 1, axis=-1))
    assert np.array_equal(att.quat_to_matrix(composed), (r * r2).as_matrix())
    assert np.allclose(rotation_vector(M), Rotation.from_matrix(M).as_rotvec(), rtol=0, atol=4 * np.spacing(scale))
    back = att.quat_to_rotvec(att.quat_multiply(att.quat_conjugate(composed), composed))  # q* q is the identity
    assert np.allclose(back, 0.0, atol=1e-15)


@pytest.mark.parametrize("shape", [(3,), (7, 3), (2, 4, 3), (0, 3)])
def test_rotation_matrix_and_vector_keep_their_vectorised_shapes(shape: tuple[int, ...]) -> None:
    """A vector gives a matrix, a stack a stack of any leading shape, and back; tiny angles (a still
    block's 1e-9 rad per sample) are exact to the last bits, not rounded to the identity."""
    phi = np.random.default_rng(3).normal(size=shape) * 0.3
    R = rotation_matrix(phi)
    assert R.shape == (*shape[:-1], 3, 3) and R.dtype == np.float64
    assert rotation_vector(R).shape == shape
    assert np.allclose(rotation_vector(R), phi, atol=1e-14)
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-15)
    tiny = np.array([1e-9, -2e-9, 3e-9])
    assert rotation_vector(rotation_matrix(tiny)) == pytest.approx(tiny, rel=1e-9, abs=0)
    assert rotation_matrix(tiny)[1, 0] == pytest.approx(tiny[2], rel=1e-12)  # [phi×] to first order


def test_prefix_products_equal_a_loop() -> None:
    rng = np.random.default_rng(2)
    R = rotation_matrix(rng.normal(size=(1000, 3)) * 0.1)
    P = prefix_products(R)
    ref = np.eye(3)
    for k in range(1000):
        ref = ref @ R[k]
        if k in (0, 1, 2, 511, 512, 999):
            assert np.allclose(P[k], ref, atol=1e-12)


def test_tangent_frame_from_up_and_reference() -> None:
    C = tangent_from_up_and_reference([0.1, 0.2, 0.97], parse_axis("+X"))
    assert np.allclose(C @ C.T, np.eye(3), atol=1e-15) and np.linalg.det(C) == pytest.approx(1.0)
    up = np.array([0.1, 0.2, 0.97]) / np.linalg.norm([0.1, 0.2, 0.97])
    assert np.allclose(C[2], up)
    assert (C @ [1.0, 0, 0])[1] == pytest.approx(0.0, abs=1e-15)  # +X projects onto axis 1...
    assert (C @ [1.0, 0, 0])[0] > 0  # ...positively
    with pytest.raises(ValueError, match="vertical"):
        tangent_from_up_and_reference([1.0, 0, 0], parse_axis("-X"))


def test_parse_axis() -> None:
    assert list(parse_axis("-y")) == [0, -1, 0]
    assert list(parse_axis("Z")) == [0, 0, 1]
    with pytest.raises(ValueError, match="not a body axis"):
        parse_axis("+W")
