"""Attitude helpers. sinsbench represents attitude as direction cosine matrices (DCMs) only.

``C_bt`` maps body-frame vectors to the tangent frame: ``x_t = C_bt @ x_b``; its rows are the
tangent axes expressed in body coordinates. Rotation vectors are in rad. All functions accept a
single vector (shape ``(3,)``) or a stack (shape ``(n, 3)``) where noted.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

AXES = {"X": 0, "Y": 1, "Z": 2}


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


def rotation_matrix(rotvec: ArrayLike) -> NDArray[np.float64]:
    """``exp([phi×])`` for rotation vector(s) ``phi`` (rad), by scipy's
    :class:`~scipy.spatial.transform.Rotation` (through the unit quaternion: exact for tiny angles,
    the common case: a still block turns by ~1e-7 rad per sample). Shape ``(3,)`` gives ``(3, 3)``;
    ``(..., 3)`` gives ``(..., 3, 3)``.
    """
    from scipy.spatial.transform import Rotation  # here, not at import: the CLI and the simulator start without scipy

    phi = np.asarray(rotvec, dtype=float)
    C = Rotation.from_rotvec(phi.reshape(-1, 3)).as_matrix()
    return np.asarray(C, dtype=np.float64).reshape(*phi.shape[:-1], 3, 3)


def rotation_vector(C: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`rotation_matrix` (angle below π), rad: a DCM ``(3, 3)`` gives ``(3,)``,
    a stack ``(..., 3, 3)`` gives ``(..., 3)``."""
    from scipy.spatial.transform import Rotation

    M = np.asarray(C, dtype=float)
    phi = Rotation.from_matrix(M.reshape(-1, 3, 3)).as_rotvec()
    return np.asarray(phi, dtype=np.float64).reshape(*M.shape[:-2], 3)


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
