"""Unit conversions used only at the edges (files people write, tables people read).

Everything inside sinsbench is SI: m/s², m/s, rad/s, rad, s. These constants convert
*to* SI: ``value_si = value_human * UNIT``.
"""

from __future__ import annotations

import math

G0 = 9.80665
"""Standard gravity, m/s², used only to express accelerations in g / mg / µg."""

MG = G0 * 1e-3
"""One milli-g in m/s²."""

UG = G0 * 1e-6
"""One micro-g in m/s²."""

DEG = math.pi / 180.0
"""One degree in rad."""

DEG_PER_H = DEG / 3600.0
"""One degree per hour in rad/s."""

DEG_PER_SQRT_H = DEG / 60.0
"""Angle random walk: one °/√h in rad/√s."""

UG_PER_SQRT_HZ = UG
"""Velocity random walk: one µg/√Hz in m/s/√s (= m/s²/√Hz)."""

M_S_PER_SQRT_H = 1.0 / 60.0
"""Velocity random walk: one (m/s)/√h in m/s/√s."""

PPM = 1e-6
"""One part per million (dimensionless)."""
