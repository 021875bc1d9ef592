"""Coarse alignment of a still block (method.md §3): levelling from the mean specific force, heading
from the surveyed azimuth of the reference axis, or gyrocompassing where no azimuth is given."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import tangent_from_up_and_reference
from sinsbench.core.earth import W_IE
from sinsbench.core.pose_check import most_horizontal_axis
from sinsbench.core.site import Site
from sinsbench.core.units import DEG_PER_H

GYRO_DRIFT_PRIOR = 10.0 * DEG_PER_H
"""Prior 1σ of a gyro correction, rad/s: what a lab-calibrated SINS-R1 may have drifted by
(10 °/h, the shipped profile's ``[review] g_limit_deg_h``, a few times the paper's Table 1 and 2
drifts; the batch estimator's prior). Gyrocompassing, the east gyro is not observable, so its
drift is known only to this prior and turns the azimuth by ``eps_E / (W_ie cos L)``: the prior
enters the azimuth sigma. A block of a better grade states a smaller one (the profile's
``[review] gyro_prior_deg_h``); a block with a history states what its history knows
(:class:`GyroPrior`)."""


@dataclass(frozen=True)
class GyroPrior:
    """What is known of the gyro corrections before a session (the block's history): per body
    axis the expected correction and its 1σ, rad/s. Gyrocompassing, the east gyro is known only
    to it: the north is found from the mean rate with ``mean_b`` added (a correction is added to
    the lab bias, as compensation adds it), and the azimuth sigma carries ``sigma_b`` along the
    east (method.md, "The block's history as a prior")."""

    mean_b: tuple[float, float, float]
    sigma_b: tuple[float, float, float]

    def __post_init__(self) -> None:
        for name in ("mean_b", "sigma_b"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"GyroPrior.{name} must be three finite values (rad/s), got {v!r}")
        if not all(x > 0.0 for x in self.sigma_b):
            raise ValueError(f"GyroPrior.sigma_b must be > 0 on every axis, got {self.sigma_b!r}")

    def along(self, u_b: NDArray[np.float64]) -> float:
        """The prior 1σ of the gyro correction along the unit body vector ``u_b``, rad/s."""
        return float(np.sqrt(np.sum((np.asarray(self.sigma_b) * u_b) ** 2)))


@dataclass(frozen=True)
class Alignment:
    """Result of a coarse alignment.

    Attributes:
        C_bt: attitude body → tangent.
        azimuth_rad: azimuth of tangent axis 1 (the reference axis' horizontal projection), rad.
        method: ``"surveyed"`` (azimuth given) or ``"gyrocompass"``.
        azimuth_sigma_rad: expected 1σ azimuth error (rad); zero for a surveyed azimuth (its
            survey error is the site's, not ours). Gyrocompassing, the root sum of squares of the
            gyro-noise term (``azimuth_noise_sigma_rad``) and the east-gyro term
            ``gyro_drift_prior_rad_s / (W_ie cos L)``: an east gyro bias ``eps_E`` turns the found
            north by ``eps_E / (W_ie cos L)`` and no still data shows it.
        tilt_sigma_rad: expected 1σ levelling error from accelerometer noise, rad.
        specific_force_b: mean specific force in the window, m/s².
        angular_rate_b: mean angular rate in the window, rad/s.
        seconds: length of the window, s.
        azimuth_noise_sigma_rad: the gyro-noise part of ``azimuth_sigma_rad`` (from 10 sub-means
            of the window, 9 degrees of freedom), rad.
        gyro_drift_prior_rad_s: the prior 1σ of the east gyro drift used for the azimuth sigma
            (gyrocompassing; 0 for a surveyed azimuth), rad/s.
        horizontal_earth_rate_rad_s: ``W_ie cos L`` at the site, rad/s.
    """

    C_bt: NDArray[np.float64]
    azimuth_rad: float
    method: str
    azimuth_sigma_rad: float
    tilt_sigma_rad: float
    specific_force_b: NDArray[np.float64]
    angular_rate_b: NDArray[np.float64]
    seconds: float
    azimuth_noise_sigma_rad: float = 0.0
    gyro_drift_prior_rad_s: float = 0.0
    horizontal_earth_rate_rad_s: float = 0.0

    @property
    def up_b(self) -> NDArray[np.float64]:
        """The local vertical (up) in body axes."""
        return self.C_bt[2]


def _mean_and_sigma(
    x: NDArray[np.float64], dt: float, blocks: int = 10
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean rate of increments ``x`` (per s) and its 1σ from the scatter of ``blocks`` sub-means."""
    n = x.shape[0]
    mean = x.sum(axis=0) / (n * dt)
    m = n // blocks
    if m < 1:
        return mean, np.full(3, np.nan)
    sub = x[: m * blocks].reshape(blocks, m, 3).sum(axis=1) / (m * dt)
    return mean, sub.std(axis=0, ddof=1) / math.sqrt(blocks)


def align(
    DV: NDArray[np.float64],
    DTH: NDArray[np.float64],
    dt: float,
    site: Site,
    gyro_drift_sigma: float | GyroPrior = GYRO_DRIFT_PRIOR,
) -> Alignment:
    """Align on still compensated increments ``DV`` (m/s) and ``DTH`` (rad), shape (n, 3).

    ``gyro_drift_sigma`` (rad/s): prior 1σ of the east gyro drift, for the gyrocompass azimuth
    sigma (:data:`GYRO_DRIFT_PRIOR`); or a :class:`GyroPrior`, whose mean is added to the
    measured rate (as compensation adds a correction) before the north is found and whose 1σ
    along the east enters the azimuth sigma.

    With ``site.azimuth_rad`` set: up from the mean specific force, tangent axis 1 along the
    horizontal projection of ``site.reference_axis_b`` (none named: this window's most horizontal body
    axis; a session names the one its settle chose, so the rule is applied once).
    Without it: gyrocompassing, north from the horizontal part of the mean angular rate. Raises
    ValueError for data that cannot be aligned.
    """
    DV = np.atleast_2d(DV)
    DTH = np.atleast_2d(DTH)
    if DV.shape[0] < 10:
        raise ValueError(f"alignment needs at least 10 samples, got {DV.shape[0]}")
    f_b, f_sig = _mean_and_sigma(DV, dt)
    w_b, w_sig = _mean_and_sigma(DTH, dt)
    g_meas = float(np.linalg.norm(f_b))
    if not 0.5 * site.g < g_meas < 1.5 * site.g:
        raise ValueError(
            f"mean specific force {g_meas:.4f} m/s² is not gravity ({site.g:.4f} m/s²): is the block still?"
        )
    up_b = f_b / g_meas
    ref_b = site.reference_axis_b if site.reference_axis_given else most_horizontal_axis(up_b)
    tilt_sigma = float(np.sqrt(np.sum(f_sig**2 * (1 - up_b**2)))) / g_meas
    horiz = W_IE * math.cos(site.latitude_rad)
    if site.azimuth_rad is not None:
        C_bt = tangent_from_up_and_reference(up_b, ref_b)
        n_s = DV.shape[0] * dt
        return Alignment(C_bt, float(site.azimuth_rad), "surveyed", 0.0, tilt_sigma, f_b, w_b, n_s, 0.0, 0.0, horiz)
    if horiz < 0.2 * W_IE:
        raise ValueError(
            f"gyrocompassing is not possible at latitude {math.degrees(site.latitude_rad):.1f}°: give the azimuth"
        )
    prior_mean = np.asarray(gyro_drift_sigma.mean_b) if isinstance(gyro_drift_sigma, GyroPrior) else np.zeros(3)
    w_e = w_b + prior_mean  # the Earth's rate: the mean rate with the known correction added, as compensation adds it
    w_h = w_e - np.dot(w_e, up_b) * up_b
    north_b = w_h / np.linalg.norm(w_h)
    east_b = np.cross(north_b, up_b)
    C_bt = tangent_from_up_and_reference(up_b, ref_b)
    h = C_bt[0]
    az = math.atan2(float(np.dot(h, east_b)), float(np.dot(h, north_b))) % (2 * math.pi)
    az_noise = float(np.sqrt(np.sum((w_sig * east_b) ** 2))) / horiz
    eps_e = gyro_drift_sigma.along(east_b) if isinstance(gyro_drift_sigma, GyroPrior) else float(gyro_drift_sigma)
    az_sigma = math.hypot(az_noise, eps_e / horiz)
    return Alignment(C_bt, az, "gyrocompass", az_sigma, tilt_sigma, f_b, w_b, DV.shape[0] * dt, az_noise, eps_e, horiz)
