"""The compensation model of method.md §2 (eqs. 1, 2, 8, 9) and its exact inverse.

Forward (what the host does to the block's raw stream)::

    DV  = A+ dv+  + A- dv-  + (b  + f_b) dt
    DTH = B+ dth+ + B- dth- + (bg + g_b) dt + F DV

with ``x+ = max(x, 0)``, ``x- = min(x, 0)``, ``A±`` the accelerometer matrices (``S±`` on the
diagonal, ``M±`` off it) and ``B±`` the gyro ones (``K±``, ``N±``). Inputs are raw increments in
SI (counts × LSB: m/s and rad), arrays of shape ``(n, 3)``; ``dt`` is the sample time, s.

Inverse (what the simulated block does to produce raw readings from true increments): the map
``x -> A+ x+ + A- x-`` is piecewise linear with one linear piece per sign pattern (orthant). For
every sample all eight pieces are solved at once and the piece whose solution has the signs it
assumed is kept, so the inverse is exact, not iterated.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.coefficients import CoefficientSet, Corrections

# The eight sign patterns, one row each: True where the component is taken as positive.
_PATTERNS = np.array(list(itertools.product([True, False], repeat=3)))


def _apply_split(A_pos: NDArray[np.float64], A_neg: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.maximum(x, 0.0) @ A_pos.T + np.minimum(x, 0.0) @ A_neg.T


def _invert_split(
    A_pos: NDArray[np.float64], A_neg: NDArray[np.float64], y: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Solve ``A+ x+ + A- x- = y`` for x, sample by sample.

    All eight orthant pieces are inverted once. Each sample is first solved with the piece of its
    own sign pattern of ``y`` (right for nearly every sample, since the matrices are near identity);
    the few whose solution contradicts that pattern are re-solved against all eight pieces and keep
    the one whose solution has the signs it assumed.
    """
    pieces = np.where(_PATTERNS[:, None, :], A_pos[None], A_neg[None])  # (8, 3, 3)
    inv = np.linalg.inv(pieces)
    sign = np.where(_PATTERNS, 1.0, -1.0)  # (8, 3)
    weights = np.array([4, 2, 1])
    guess = ((y < 0) * weights).sum(axis=1)  # index into _PATTERNS (True first)
    x = np.einsum("nij,nj->ni", inv[guess], y)
    bad = np.flatnonzero((np.maximum(-x * sign[guess], 0.0) > 0).any(axis=1))
    if bad.size:
        cand = np.einsum("pij,nj->npi", inv, y[bad])  # (m, 8, 3)
        violation = np.maximum(-cand * sign[None], 0.0).sum(axis=2)
        x[bad] = cand[np.arange(bad.size), np.argmin(violation, axis=1)]
    return x


def _biases(coeffs: CoefficientSet, corr: Corrections | None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The accelerometer and gyro biases the compensation removes (m/s², rad/s): the lab set's,
    plus the pre-launch corrections ``corr`` where given."""
    f_b, g_b = (0.0, 0.0) if corr is None else (corr.f_b, corr.g_b)
    return coeffs.accel.bias + f_b, coeffs.gyro.bias + g_b


def compensate_accel(
    dv_raw: NDArray[np.float64], dt: float, coeffs: CoefficientSet, corr: Corrections | None = None
) -> NDArray[np.float64]:
    """Compensated velocity increments ``DV`` (m/s), shape (n, 3), from raw ``dv`` (m/s)."""
    dv_raw = np.atleast_2d(np.asarray(dv_raw, dtype=float))
    return _apply_split(coeffs.accel.A_pos, coeffs.accel.A_neg, dv_raw) + _biases(coeffs, corr)[0] * dt


def compensate_gyro(
    dth_raw: NDArray[np.float64],
    DV: NDArray[np.float64],
    dt: float,
    coeffs: CoefficientSet,
    corr: Corrections | None = None,
) -> NDArray[np.float64]:
    """Compensated angle increments ``DTH`` (rad), shape (n, 3), from raw ``dth`` (rad) and the
    compensated ``DV`` (m/s) of the same samples."""
    dth_raw = np.atleast_2d(np.asarray(dth_raw, dtype=float))
    bias = _biases(coeffs, corr)[1]
    return _apply_split(coeffs.gyro.A_pos, coeffs.gyro.A_neg, dth_raw) + bias * dt + DV @ coeffs.F.T


def compensate(
    dv_raw: NDArray[np.float64],
    dth_raw: NDArray[np.float64],
    dt: float,
    coeffs: CoefficientSet,
    corr: Corrections | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(DV, DTH)`` from raw increments: the whole of method.md §2 with the pre-launch terms."""
    DV = compensate_accel(dv_raw, dt, coeffs, corr)
    return DV, compensate_gyro(dth_raw, DV, dt, coeffs, corr)


def raw_from_true(
    DV: NDArray[np.float64],
    DTH: NDArray[np.float64],
    dt: float,
    coeffs: CoefficientSet,
    corr: Corrections | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact inverse of :func:`compensate`: the raw ``(dv, dth)`` (m/s, rad, not yet quantized)
    that a block whose true coefficients are ``coeffs`` (+ ``corr``) reads for the true
    increments ``DV``, ``DTH``."""
    DV = np.atleast_2d(np.asarray(DV, dtype=float))
    DTH = np.atleast_2d(np.asarray(DTH, dtype=float))
    f, w = _biases(coeffs, corr)
    dv = _invert_split(coeffs.accel.A_pos, coeffs.accel.A_neg, DV - f * dt)
    dth = _invert_split(coeffs.gyro.A_pos, coeffs.gyro.A_neg, DTH - w * dt - DV @ coeffs.F.T)
    return dv, dth
