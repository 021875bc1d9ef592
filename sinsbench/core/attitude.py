"""Every rotation of sinsbench, in one set of names (frames and units: docs/method.md §3): direction
cosine matrices (``C_bt`` maps body vectors to the tangent frame, ``x_t = C_bt @ x_b``), rotation
vectors (rad) and unit quaternions (``[w, x, y, z]``, Hamilton), the conversions between them, the
Rodrigues coefficients, running products, and the body axes by name. A function takes one vector
or matrix or a stack (``(..., 3)``, ``(..., 3, 3)``, ``(..., 4)``); :func:`rotation_matrix` and
:func:`rotation_vector` take a single one by a scalar path of plain floats (4 µs, where a stacked
call costs 20: the plan fit builds hundreds a stage) that does the stacked path's operations. The
arithmetic is scipy ``Rotation``'s, so the numbers are its own (the stacked :func:`quat_to_rotvec`
to numpy's ``arctan2``, within an ulp of the C library's), without importing ``scipy.spatial``."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

AXES = {"X": 0, "Y": 1, "Z": 2}

_SMALL_ANGLE = 1e-3
"""Below this angle (rad) the half-angle ratios are their Taylor series (scipy's threshold)."""


def skew(v: ArrayLike) -> NDArray[np.float64]:
    """Cross-product matrix ``[v×]`` so that ``skew(a) @ b == cross(a, b)``; stacks allowed."""
    v = np.asarray(v, dtype=float)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


# --- quaternions [w, x, y, z] -------------------------------------------------------------------
def quat_from_rotvec(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternions of rotation vectors (rad), shape ``(..., 3)`` → ``(..., 4)``."""
    v = np.asarray(rotvec, dtype=float)
    angle = np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])[..., None]
    small = angle <= _SMALL_ANGLE
    a2 = angle * angle
    scale = np.where(small, 0.5 - a2 / 48 + a2 * a2 / 3840, np.sin(angle / 2) / (angle + small))
    return np.concatenate([np.cos(angle / 2), v * scale], axis=-1)


def quat_multiply(p: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """Hamilton products ``p ⊗ q`` (broadcast): the rotation of ``q`` first, then ``p``; not
    renormalised (:func:`quat_normalize`)."""
    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    cx, cy, cz = py * qz - pz * qy, pz * qx - px * qz, px * qy - py * qx
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + qw * px + cx,
            pw * qy + qw * py + cy,
            pw * qz + qw * pz + cz,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> NDArray[np.float64]:
    """The inverse rotation of unit quaternions ``q``."""
    return np.asarray(q, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: ArrayLike) -> NDArray[np.float64]:
    """Quaternions scaled to unit norm."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return q / np.sqrt(x * x + y * y + z * z + w * w)[..., None]


def quat_to_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """DCMs of unit quaternions, shape ``(..., 4)`` → ``(..., 3, 3)``."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    m = [
        x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw),
        2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw),
        2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2,
    ]  # fmt: skip
    return np.stack(m, axis=-1).reshape(*q.shape[:-1], 3, 3)


def quat_from_matrix(C: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternions of DCMs (orthonormal, as given: no re-orthogonalisation), shape
    ``(..., 3, 3)`` → ``(..., 4)``: from the largest of the diagonal and the trace (exact near 0
    and near π)."""
    M = np.asarray(C, dtype=float)
    tr = M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2]
    choice = np.argmax(np.stack([M[..., 0, 0], M[..., 1, 1], M[..., 2, 2], tr], axis=-1), axis=-1)[..., None]
    m00, m01, m02 = M[..., 0, 0], M[..., 0, 1], M[..., 0, 2]
    m10, m11, m12 = M[..., 1, 0], M[..., 1, 1], M[..., 1, 2]
    m20, m21, m22 = M[..., 2, 0], M[..., 2, 1], M[..., 2, 2]
    cases = [  # [x, y, z, w] of each choice
        [1 - tr + 2 * m00, m10 + m01, m20 + m02, m21 - m12],
        [m10 + m01, 1 - tr + 2 * m11, m21 + m12, m02 - m20],
        [m20 + m02, m21 + m12, 1 - tr + 2 * m22, m10 - m01],
        [m21 - m12, m02 - m20, m10 - m01, 1 + tr],
    ]
    xyzw = np.zeros((*M.shape[:-2], 4))
    for i, c in enumerate(cases):
        xyzw = np.where(choice == i, np.stack(c, axis=-1), xyzw)
    return quat_normalize(np.roll(xyzw, 1, axis=-1))


def quat_to_rotvec(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation vectors (rad, angle up to π) of unit quaternions, shape ``(..., 4)`` → ``(..., 3)``
    (the quaternion taken with ``w ≥ 0``)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    flip = (w < 0) | ((w == 0) & ((x < 0) | ((x == 0) & ((y < 0) | ((y == 0) & (z < 0))))))
    q = np.where(flip[..., None], -q, q)
    w, v = q[..., 0:1], q[..., 1:]
    s = np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])[..., None]
    angle = 2 * np.arctan2(s, w)
    small = angle <= _SMALL_ANGLE
    a2 = angle * angle
    scale = np.where(small, 2 + a2 / 12 + 7 * a2 * a2 / 2880, angle / (np.sin(angle / 2.0) + small))
    return np.asarray(scale * v, dtype=np.float64)


# --- rotation vectors and DCMs ------------------------------------------------------------------
def _rotation_matrix_1(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`rotation_matrix` of one vector, in plain floats (the stacked path's operations)."""
    vx, vy, vz = float(v[0]), float(v[1]), float(v[2])
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    a2 = angle * angle
    if angle <= _SMALL_ANGLE:
        scale = 0.5 - a2 / 48 + a2 * a2 / 3840
    else:
        scale = math.sin(angle / 2) / angle
    w, x, y, z = math.cos(angle / 2), vx * scale, vy * scale, vz * scale
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return np.array(
        [
            [x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)],
            [2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)],
            [2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2],
        ]
    )


def rotation_matrix(rotvec: ArrayLike) -> NDArray[np.float64]:
    """``exp([phi×])`` for rotation vector(s) ``phi`` (rad), through the unit quaternion (exact for
    tiny angles, the common case: a still block turns by ~1e-7 rad per sample). Shape ``(3,)``
    gives ``(3, 3)``; ``(..., 3)`` gives ``(..., 3, 3)``."""
    phi = np.asarray(rotvec, dtype=float)
    if phi.shape == (3,):
        return _rotation_matrix_1(phi)
    return quat_to_matrix(quat_from_rotvec(phi))


def _rotation_vector_1(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`rotation_vector` of one DCM, in plain floats (the stacked path's operations)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = M.tolist()
    tr = m00 + m11 + m22
    decision = [m00, m11, m22, tr]
    i = decision.index(max(decision))
    if i == 0:
        x, y, z, w = 1 - tr + 2 * m00, m10 + m01, m20 + m02, m21 - m12
    elif i == 1:
        x, y, z, w = m10 + m01, 1 - tr + 2 * m11, m21 + m12, m02 - m20
    elif i == 2:
        x, y, z, w = m20 + m02, m21 + m12, 1 - tr + 2 * m22, m10 - m01
    else:
        x, y, z, w = m21 - m12, m02 - m20, m10 - m01, 1 + tr
    n = math.sqrt(x * x + y * y + z * z + w * w)
    w, x, y, z = w / n, x / n, y / n, z / n
    if w < 0 or (w == 0 and (x < 0 or (x == 0 and (y < 0 or (y == 0 and z < 0))))):
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    angle = 2 * math.atan2(s, w)
    a2 = angle * angle
    scale = 2 + a2 / 12 + 7 * a2 * a2 / 2880 if angle <= _SMALL_ANGLE else angle / math.sin(angle / 2.0)
    return np.array([scale * x, scale * y, scale * z])


def rotation_vector(C: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`rotation_matrix` (angle up to π), rad: a DCM ``(3, 3)`` gives ``(3,)``,
    a stack ``(..., 3, 3)`` gives ``(..., 3)``. ``C`` is taken as the rotation it is (orthonormal
    to rounding; a matrix off it by ε gives the rotation of its quaternion, off by about ε)."""
    M = np.asarray(C, dtype=float)
    if M.shape == (3, 3):
        return _rotation_vector_1(M)
    return quat_to_rotvec(quat_from_matrix(M))


def rodrigues_coefficients(
    rotvec: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``sin φ/φ``, ``(1 − cos φ)/φ²``, ``(φ − sin φ)/φ³`` of ``φ = |rotvec|`` per row (series
    below 1e-3 rad): ``R = I + a[φ×] + b[φ×]²`` with the first two, the left Jacobian of SO(3)
    ``J = I + b[φ×] + c[φ×]²`` with the last two."""
    phi = np.linalg.norm(np.asarray(rotvec, dtype=float), axis=-1)
    p2 = phi * phi
    small = phi < 1e-3
    ps = np.where(small, 1.0, phi)
    s = np.where(small, 1 - p2 / 6 + p2 * p2 / 120, np.sin(ps) / ps)
    a = np.where(small, 0.5 - p2 / 24 + p2 * p2 / 720, (1 - np.cos(ps)) / ps**2)
    b = np.where(small, 1.0 / 6 - p2 / 120 + p2 * p2 / 5040, (ps - np.sin(ps)) / ps**3)
    return s, a, b


def prefix_products(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Running products ``P_k = R_0 @ R_1 @ ... @ R_k`` of a stack of 3×3 matrices, shape (n,3,3).

    A Hillis–Steele scan: ⌈log2 n⌉ batched matmuls instead of a Python loop over samples, so
    strapdown attitude over 240 000 samples takes a few tens of milliseconds.
    """
    P = np.array(R, dtype=float, copy=True)
    shift = 1
    n = P.shape[0]
    while shift < n:
        P[shift:] = P[:-shift] @ P[shift:]
        shift *= 2
    return P


def parse_axis(text: str) -> NDArray[np.float64]:
    """Parse a signed body axis name (``"+X"``, ``"-Y"``, ``"Z"``) into a unit vector."""
    s = text.strip().upper()
    sign = -1.0 if s.startswith("-") else 1.0
    name = s.lstrip("+-")
    if name not in AXES or len(s) - len(name) > 1:
        raise ValueError(f"not a body axis: {text!r} (expected one of +X, -X, +Y, -Y, +Z, -Z)")
    v = np.zeros(3)
    v[AXES[name]] = sign
    return v


def axis_name(v: ArrayLike) -> str:
    """Name of a signed unit body axis, e.g. ``[0, -1, 0]`` gives ``"-Y"``; else the vector."""
    v = np.asarray(v, dtype=float)
    i = int(np.argmax(np.abs(v)))
    if np.allclose(np.abs(v), np.eye(3)[i]):
        return ("+" if v[i] > 0 else "-") + "XYZ"[i]
    return np.array2string(v, precision=4)


def tangent_from_up_and_reference(
    up_b: ArrayLike, reference_b: ArrayLike, min_angle_rad: float = np.radians(5.0)
) -> NDArray[np.float64]:
    """``C_bt`` whose axis 3 is ``up_b`` and whose axis 1 lies along the horizontal projection of
    the body reference axis ``reference_b`` (method.md §3). Axis 2 = axis 3 × axis 1 (90° to the
    left of axis 1). Raises ValueError when the reference axis is within ``min_angle_rad`` of the
    vertical: its horizontal projection, and so the heading, is then undefined.
    """
    up = np.asarray(up_b, dtype=float)
    up = up / np.linalg.norm(up)
    r = np.asarray(reference_b, dtype=float)
    r = r / np.linalg.norm(r)
    h = r - np.dot(r, up) * up
    if np.linalg.norm(h) < np.sin(min_angle_rad):
        raise ValueError(
            f"reference axis {axis_name(r)} is within {np.degrees(min_angle_rad):.0f}° of the vertical; "
            "name a horizontal body axis as the azimuth reference"
        )
    h = h / np.linalg.norm(h)
    return np.vstack([h, np.cross(up, h), up])
