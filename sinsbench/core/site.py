"""The launch site: where the block stands and which way its reference axis points."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.earth import earth_rate_t, normal_gravity


@dataclass(frozen=True)
class Site:
    """A surveyed site.

    Attributes:
        latitude_rad: geodetic latitude, rad.
        height_m: ellipsoidal height, m.
        azimuth_rad: surveyed azimuth (clockwise from true north) of the horizontal projection of
            the block's reference axis, rad; ``None`` when unknown (the block gyrocompasses).
        reference_axis_b: the body axis the azimuth refers to, unit vector (default +X).
        gravity_m_s2: local gravity override, m/s²; ``None`` uses WGS-84 normal gravity.
        reference_axis_given: False when nobody named the reference axis: the session takes the
            most horizontal body axis of the pose it measures (``reference_axis_b`` until then).
    """

    latitude_rad: float
    height_m: float = 0.0
    azimuth_rad: float | None = None
    reference_axis_b: NDArray[np.float64] = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    gravity_m_s2: float | None = None
    reference_axis_given: bool = True

    def __post_init__(self) -> None:
        if not -math.pi / 2 <= self.latitude_rad <= math.pi / 2:
            raise ValueError(f"latitude {math.degrees(self.latitude_rad):.3f}° is outside [-90°, 90°]")
        if self.gravity_m_s2 is not None and not 9.7 <= self.gravity_m_s2 <= 9.9:
            raise ValueError(f"gravity {self.gravity_m_s2} m/s² is outside [9.7, 9.9] m/s²")

    @property
    def g(self) -> float:
        """Local gravity magnitude, m/s²."""
        if self.gravity_m_s2 is not None:
            return float(self.gravity_m_s2)
        return normal_gravity(self.latitude_rad, self.height_m)

    @property
    def gravity_source(self) -> str:
        """Where :attr:`g` comes from, in words: surveyed, or the model at the site's height."""
        if self.gravity_m_s2 is not None:
            return "surveyed"
        return f"WGS-84 normal gravity at {math.degrees(self.latitude_rad):.4f}° and {self.height_m:g} m"

    def w_ie_t(self, azimuth_rad: float | None = None) -> NDArray[np.float64]:
        """Earth rate in the tangent frame, rad/s, for this site's (or the given) azimuth."""
        az = self.azimuth_rad if azimuth_rad is None else azimuth_rad
        if az is None:
            raise ValueError("the azimuth is unknown: align by gyrocompassing first")
        return earth_rate_t(self.latitude_rad, az)

    def with_azimuth(self, azimuth_rad: float | None) -> Site:
        """A copy with another azimuth (``None`` for unknown)."""
        return replace(self, azimuth_rad=azimuth_rad)

    def with_reference_axis(self, reference_axis_b: NDArray[np.float64]) -> Site:
        """A copy whose azimuth refers to ``reference_axis_b`` (a unit body axis), now given."""
        return replace(self, reference_axis_b=np.asarray(reference_axis_b, dtype=float), reference_axis_given=True)
