"""Stationary navigation error of a block with and without its pre-launch corrections (eq. 10).

Used by tests, the offline command and the benchmarks: align on a still window just before the
navigation starts (compensated with the same set the navigation uses, as the flight computer
would), then navigate and report the radial position error.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import align
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.error_model import compensate
from sinsbench.core.navigation import NavSolution, navigate
from sinsbench.core.site import Site


def stationary_navigation(
    dv_raw: NDArray[np.float64],
    dth_raw: NDArray[np.float64],
    dt: float,
    lab: CoefficientSet,
    site: Site,
    corrections: Corrections | None,
    nav_start_s: float,
    nav_seconds: float,
    align_seconds: float = 60.0,
) -> NavSolution:
    """Navigate ``nav_seconds`` from ``nav_start_s`` after aligning on the ``align_seconds`` before it.

    Args:
        dv_raw, dth_raw: raw increments of the whole record, m/s and rad, shape (n, 3).
        dt: sample time, s.
        lab: stored coefficient set; ``corrections``: pre-launch terms, or None for none.
        site: the site (its azimuth is used when known, else the block gyrocompasses).
        nav_start_s, nav_seconds, align_seconds: windows, s from the record start.
    """
    a = round((nav_start_s - align_seconds) / dt)
    s = round(nav_start_s / dt)
    e = round((nav_start_s + nav_seconds) / dt)
    if a < 0 or e > dv_raw.shape[0]:
        raise ValueError(
            f"the record ({dv_raw.shape[0] * dt:.1f} s) does not hold {align_seconds:g} s of alignment "
            f"before {nav_start_s:g} s and {nav_seconds:g} s of navigation after it"
        )
    DV, DTH = compensate(dv_raw[a:e], dth_raw[a:e], dt, lab, corrections)
    n_al = s - a
    al = align(DV[:n_al], DTH[:n_al], dt, site)
    return navigate(DV[n_al:], DTH[n_al:], dt, al.C_bt, site.w_ie_t(al.azimuth_rad), site.g)


def radial_error_sigma(
    navigation: Callable[[Corrections], NavSolution], corrections: Corrections, covariance: NDArray[np.float64]
) -> float:
    """1σ of the final radial error that the corrections' own uncertainty gives, m.

    The final position error is linear in the corrections for errors this small: its Jacobian is
    taken by finite differences (one navigation per correction term with a non-zero variance, the
    step its 1σ), projected on the error's direction and combined with ``covariance``.

    Args:
        navigation: the navigation with given corrections (such as :func:`stationary_navigation`
            on one record and its windows, the corrections its only argument).
        corrections: the corrections navigated with (terms written as 0 carry no uncertainty).
        covariance: 6 × 6 covariance of ``[f_b (m/s²), g_b (rad/s)]``; zero rows for terms fixed at 0.
    """
    base = navigation(corrections).p_t[-1]
    norm = float(np.linalg.norm(base))
    if norm == 0.0:
        return 0.0
    u = base / norm
    x0 = np.r_[corrections.f_b, corrections.g_b]
    cov = np.asarray(covariance, dtype=float)
    sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    grad = np.zeros(6)  # d|p| / dx along each term, m per SI unit
    for i in np.flatnonzero(sig > 0):
        x = x0.copy()
        x[i] += sig[i]
        p = navigation(Corrections(x[:3], x[3:])).p_t[-1]
        grad[i] = float(u @ (p - base)) / sig[i]
    return float(np.sqrt(max(grad @ cov @ grad, 0.0)))
