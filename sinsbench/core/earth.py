"""Earth model: WGS-84 normal gravity and the Earth rate in the tangent frame (method.md §3)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

W_IE = 7.292115e-5
"""Earth rotation rate, rad/s (WGS-84)."""

WGS84_A = 6378137.0
"""Semi-major axis, m."""
WGS84_F = 1.0 / 298.257223563
"""Flattening."""
_GAMMA_E = 9.7803253359  # normal gravity at the equator, m/s²
_K = 0.00193185265241  # Somigliana's constant
_E2 = 0.00669437999013  # first eccentricity squared
_M = 0.00344978650684  # ω²a²b/GM


def normal_gravity(latitude_rad: float, height_m: float = 0.0) -> float:
    """WGS-84 normal gravity magnitude at geodetic latitude and ellipsoidal height, m/s².

    Somigliana's closed formula with the second-order free-air correction (NIMA TR8350.2 eq. 4-3).
    It includes the centrifugal part, which is what a block still on the Earth senses.
    """
    s2 = math.sin(latitude_rad) ** 2
    g0 = _GAMMA_E * (1.0 + _K * s2) / math.sqrt(1.0 - _E2 * s2)
    a = WGS84_A
    return g0 * (1.0 - 2.0 / a * (1.0 + WGS84_F + _M - 2.0 * WGS84_F * s2) * height_m + 3.0 * height_m**2 / a**2)


def earth_rate_t(latitude_rad: float, azimuth_rad: float) -> NDArray[np.float64]:
    """``w_ie_t``: Earth rate in the tangent frame (method.md eq. 5), rad/s.

    Axis 1 at azimuth ``az`` clockwise from true north, axis 2 horizontal 90° left of it, axis 3 up.
    """
    c = math.cos(latitude_rad)
    return W_IE * np.array([c * math.cos(azimuth_rad), c * math.sin(azimuth_rad), math.sin(latitude_rad)])


def north_east_t(azimuth_rad: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit vectors of true north and east expressed in the tangent frame."""
    north = np.array([math.cos(azimuth_rad), math.sin(azimuth_rad), 0.0])
    east = np.array([math.sin(azimuth_rad), -math.cos(azimuth_rad), 0.0])
    return north, east


def gravity_t(g: float) -> NDArray[np.float64]:
    """``g_t``: gravity in the tangent frame, ``[0, 0, -g]`` m/s²."""
    return np.array([0.0, 0.0, -g])
