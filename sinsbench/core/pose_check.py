"""The still pose checked against the site before anything is estimated: the gravity the block
measures against the site's (the vertical accelerometer correction absorbs any error of the
gravity used, so a disagreement beyond that correction's own limit is a wrong site, never a bias
to write), and the body axis the azimuth refers to (the one named, which must not be vertical, or
else the most horizontal body axis of the measured pose)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sinsbench.core.attitude import axis_name
from sinsbench.core.site import Site
from sinsbench.core.units import MG
from sinsbench.errors import UsageError

REFERENCE_MIN_FROM_VERTICAL_RAD = math.radians(5.0)
"""A reference axis closer than this to the vertical has no azimuth (its horizontal projection is
undefined)."""
AXIS_TIE_RAD = math.radians(1.0)
"""Body axes this close in how horizontal they are count as equally horizontal: the first of X, Y,
Z among them is taken, so noise does not pick the axis."""


class PoseError(UsageError):
    """A still pose the site cannot describe; the message says what disagrees and what to check,
    ``gravity_difference_m_s2`` the measured |f| less the site's gravity (m/s²) when that was it."""

    def __init__(self, message: str, gravity_difference_m_s2: float | None = None) -> None:
        super().__init__(message)
        self.gravity_difference_m_s2 = gravity_difference_m_s2


@dataclass(frozen=True)
class StillPose:
    """A still pose that fits the site.

    Attributes:
        up_b: the measured up direction, unit vector in body axes.
        gravity_measured_m_s2: |f| of the still window, m/s².
        site: the site with its reference axis resolved (the named one, or the most horizontal).
        reference_axis_from_vertical_deg: the reference axis' angle from the vertical, °.
        reference_axis_chosen: True when the reference axis was chosen from the pose.
        error: why the pose does not fit the site (None: it does).
    """

    up_b: NDArray[np.float64]
    gravity_measured_m_s2: float
    site: Site
    reference_axis_from_vertical_deg: float
    reference_axis_chosen: bool
    error: PoseError | None = None

    def event(self) -> dict[str, Any]:
        """The session's ``pose`` event (SI; the angle in degrees, as it says)."""
        return {
            "up_b": self.up_b,
            "gravity_measured_m_s2": self.gravity_measured_m_s2,
            "gravity_site_m_s2": self.site.g,
            "gravity_source": self.site.gravity_source,
            "reference_axis_b": np.asarray(self.site.reference_axis_b, dtype=float),
            "reference_axis_chosen": self.reference_axis_chosen,
            "reference_axis_from_vertical_deg": self.reference_axis_from_vertical_deg,
            "fits_site": self.error is None,
        }


def most_horizontal_axis(up_b: ArrayLike) -> NDArray[np.float64]:
    """The positive body axis (+X, +Y or +Z, unit vector) furthest from the vertical ``up_b``; of
    axes within :data:`AXIS_TIE_RAD` of each other, the first in X, Y, Z order."""
    up = np.asarray(up_b, dtype=float)
    up = up / np.linalg.norm(up)
    elevation = np.arcsin(np.clip(np.abs(up), 0.0, 1.0))  # each body axis' angle above the horizontal
    i = int(np.flatnonzero(elevation <= elevation.min() + AXIS_TIE_RAD)[0])
    return np.eye(3)[i]


def check_gravity(gravity_measured_m_s2: float, site: Site, f_limit_m_s2: float) -> None:
    """PoseError when the measured |f| (m/s²) differs from the site's gravity by more than the
    vertical accelerometer correction may be (``f_limit_m_s2``, the review's f_b limit): that
    correction would absorb the site's error, so more is a wrong latitude, height or gravity."""
    diff = gravity_measured_m_s2 - site.g
    if abs(diff) > f_limit_m_s2:
        raise PoseError(
            f"the block measures gravity {gravity_measured_m_s2:.5f} m/s², the site's is {site.g:.5f} m/s² "
            f"({site.gravity_source}): {diff / MG:+.3f} mg, beyond the ±{f_limit_m_s2 / MG:.3f} mg the vertical "
            "accelerometer correction may take (it would absorb the site's error as a bias): check the site's "
            "latitude, height and gravity (or the block's calibration)",
            diff,
        )


def check_still_pose(site: Site, f_b: ArrayLike, f_limit_m_s2: float) -> StillPose:
    """The still pose of mean specific force ``f_b`` (m/s², body axes) checked against ``site``
    with its reference axis resolved. Its ``error`` is :func:`check_gravity`'s (with the review's
    f_b limit ``f_limit_m_s2``, m/s²), or a reference axis within
    :data:`REFERENCE_MIN_FROM_VERTICAL_RAD` of the vertical, or None."""
    f = np.asarray(f_b, dtype=float)
    g_meas = float(np.linalg.norm(f))
    up_b = f / g_meas
    chosen = not site.reference_axis_given
    resolved = site.with_reference_axis(most_horizontal_axis(up_b)) if chosen else site
    ref = np.asarray(resolved.reference_axis_b, dtype=float)
    cos_up = abs(float(np.dot(ref / np.linalg.norm(ref), up_b)))
    from_vertical = math.acos(min(cos_up, 1.0))
    error = None
    try:
        check_gravity(g_meas, site, f_limit_m_s2)
    except PoseError as exc:
        error = exc
    if error is None and from_vertical < REFERENCE_MIN_FROM_VERTICAL_RAD:
        error = PoseError(
            f"the azimuth reference axis {axis_name(ref)} is {math.degrees(from_vertical):.1f}° from the vertical "
            f"in this pose (up is {axis_name(np.round(up_b, 3))} in body axes), so it has no azimuth: name a "
            "horizontal body axis (--azimuth-axis, or the site file's reference_axis), or name none to take the "
            "most horizontal one"
        )
    return StillPose(up_b, g_meas, resolved, math.degrees(from_vertical), chosen, error)


def gravity_dict(site: Site) -> dict[str, Any]:
    """For result.json: the gravity used (m/s²), its source, and that the vertical accelerometer
    correction absorbs any error of it."""
    return {
        "used_m_s2": site.g,
        "source": "surveyed" if site.gravity_m_s2 is not None else "model",
        "source_text": site.gravity_source,
        "absorbed_by": "the vertical accelerometer correction (f_b along the measured up)",
    }
