"""The go/no-go review of a pre-launch estimate (pure: numbers in, a verdict out).

What is written is the estimate projected onto the directions the pose observes (method.md §6,
:mod:`.observability`): ``written = P_b · value`` per triad, in body axes, whatever the block's
attitude — the vertical accelerometer correction along the measured up, nothing along the
horizontal plane; every gyro direction, or north and up when gyrocompassing. With
``write_unobservable`` the whole estimate is written instead. The written vector is checked
against its limit (the ICD's range and the profile's tighter one) per body axis, and each
observable direction's 1σ against the profile's trust limit. A gyrocompassed azimuth is checked
against what the unobservable east gyro may do to it. Samples lost and status faults are checked
too (motion is the session's: it restarts the stage or aborts). Any failed check is a no-go, in
plain words, each limit in its own unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.coefficients import Corrections
from sinsbench.core.fitting import MIN_NOISE_DOF
from sinsbench.core.review_limits import ReviewLimits
from sinsbench.core.units import DEG, DEG_PER_H, MG, UG
from sinsbench.estimators.base import Estimate


@dataclass(frozen=True)
class Item:
    """One correction in the review (a body axis).

    Attributes:
        name: ``f_b X`` … ``g_b Z``.
        value, sigma: as estimated, SI (m/s² or rad/s).
        observable: whether the body axis lies within 10° of what the pose observes (for people;
            what is written is the projection, :class:`Direction`).
        written: this axis' component of the written vector ``P_b · value``.
        ok: whether it passed its checks; ``why`` says what failed.
    """

    name: str
    value: float
    sigma: float
    observable: bool
    written: float
    ok: bool
    why: str = ""


@dataclass(frozen=True)
class Direction:
    """One direction the pose observes.

    Attributes:
        kind: ``f_b`` or ``g_b``.
        direction_b: unit vector, body axes.
        value, sigma: the estimate's component along it and its 1σ, SI.
        ok: whether its 1σ is trusted; ``why`` says otherwise.
    """

    kind: str
    direction_b: NDArray[np.float64]
    value: float
    sigma: float
    ok: bool
    why: str = ""


@dataclass(frozen=True)
class Review:
    """The verdict: ``go`` and the corrections to write, or the reasons it is a no-go."""

    go: bool
    items: list[Item]
    reasons: list[str] = field(default_factory=list)
    to_write: Corrections = field(default_factory=Corrections)
    directions: list[Direction] = field(default_factory=list)


def _fmt(name: str, x: float) -> str:
    return f"{x / MG:+.4f} mg" if name.startswith("f") else f"{x / DEG_PER_H:+.4f} °/h"


def sigma_text(kind: str, x: float) -> str:
    """A 1σ (or a limit on one) in its own unit: µg for an accelerometer, °/h for a gyro."""
    return f"{x / UG:.1f} µg" if kind.startswith("f") else f"{x / DEG_PER_H:.3f} °/h"


def direction_text(d: NDArray[np.float64]) -> str:
    """A body direction for people: ``+X`` for an axis, else its components."""
    d = np.asarray(d, dtype=float)
    i = int(np.argmax(np.abs(d)))
    if abs(abs(d[i]) - 1.0) < 1e-6:
        return ("+" if d[i] > 0 else "-") + "XYZ"[i]
    return "[" + ", ".join(f"{x:+.3f}" for x in d) + "]"


def gyrocompass_check(est: Estimate, limits: ReviewLimits) -> str | None:
    """Why a gyrocompassed azimuth makes the session useless, or None.

    The east gyro is not observable when gyrocompassing: its drift ``eps_E`` (known only to its
    prior 1σ, :data:`sinsbench.core.alignment.GYRO_DRIFT_PRIOR`) turns the found north by
    ``eps_E / (W_ie cos L)``, and what the fit then calls the north gyro correction is off by
    ``eps_E² / (2 W_ie cos L)`` (the measured horizontal rate is longer than the Earth's). When
    that, at the prior's 1σ, is above the trusted gyro 1σ, the azimuth must be surveyed."""
    al = est.alignment
    if al.method != "gyrocompass" or al.horizontal_earth_rate_rad_s <= 0:
        return None
    eps = al.gyro_drift_prior_rad_s
    leak = eps**2 / (2.0 * al.horizontal_earth_rate_rad_s)
    if leak <= limits.g_sigma_max:
        return None
    return (
        f"survey the azimuth: gyrocompassing cannot find it on this block — an east gyro drift of "
        f"{eps / DEG_PER_H:.2f} °/h (1σ prior; no still data shows it) leaves the found azimuth "
        f"uncertain by {al.azimuth_sigma_rad / DEG:.1f}° (1σ; {al.azimuth_noise_sigma_rad / DEG:.3f}° from the "
        f"gyro noise) and biases the north gyro correction by {leak / DEG_PER_H:.3f} °/h, above the "
        f"{sigma_text('g', limits.g_sigma_max)} trusted; give the surveyed azimuth (--azimuth, or azimuth_deg "
        "in the site file)"
    )


def review(
    est: Estimate,
    limits: ReviewLimits,
    lost_samples: int = 0,
    fault_samples: int = 0,
    write_unobservable: bool = False,
) -> Review:
    """Review an estimate; see the module doc for the checks. (Motion is not reviewed here: the
    session restarts the stage or aborts on it, :attr:`ReviewLimits.on_motion`.)"""
    items: list[Item] = []
    directions: list[Direction] = []
    reasons: list[str] = []
    obs = est.observability
    if est.noise_dof is not None and est.noise_dof < MIN_NOISE_DOF:
        reasons.append(
            f"the session was too short to measure its own noise: its sigmas rest on {est.noise_dof} "
            f"degrees of freedom, at least {MIN_NOISE_DOF} are needed"
        )
    written_all: dict[str, NDArray[np.float64]] = {}
    c = est.corrections
    # the limits are within the block's write-check ranges: the profile loader checks them against its EDS
    for kind, which, vals, sig, flags, lim, smax in (
        ("f_b", "f", c.f_b, est.f_sigma_b, est.f_observable_b, limits.f_limit, limits.f_sigma_max),
        ("g_b", "g", c.g_b, est.g_sigma_b, est.g_observable_b, limits.g_limit, limits.g_sigma_max),
    ):
        vals = np.asarray(vals, dtype=float)
        written = vals.copy() if write_unobservable else obs.projector_b(which) @ vals
        written_all[kind] = written
        D, d_vals, d_sigs = est.along_observable(which)
        for d, value, sigma in zip(D, d_vals, d_sigs, strict=True):
            untrusted = ""
            if np.isfinite(sigma) and sigma > smax:
                untrusted = f"its 1σ of {sigma_text(kind, sigma)} is above the {sigma_text(kind, smax)} trusted"
                reasons.append(f"{kind} along {direction_text(d)}: {untrusted}")
            directions.append(Direction(kind, d.copy(), float(value), float(sigma), not untrusted, untrusted))
        for i, ax in enumerate("XYZ"):
            name = f"{kind} {ax}"
            value, sigma, seen = float(vals[i]), float(sig[i]), bool(flags[i])
            whys: list[str] = []
            if not np.isfinite(value) or not np.isfinite(sigma) or not np.isfinite(written[i]):
                whys.append("not a finite number")
            elif abs(written[i]) > lim:
                whys.append(f"{_fmt(name, written[i])} exceeds the limit of ±{_fmt(name, lim)[1:]}")
            items.append(Item(name, value, sigma, seen, float(written[i]), not whys, "; ".join(whys)))
            reasons += [f"{name}: {w}" for w in whys]
    gc = gyrocompass_check(est, limits)
    if gc is not None:
        reasons.append(gc)
    if lost_samples > limits.max_lost_samples:
        reasons.append(f"{lost_samples} samples were lost (at most {limits.max_lost_samples} accepted)")
    if fault_samples:
        reasons.append(
            f"{fault_samples} samples carried a fault status bit (sensor fault, over-range, temperature "
            "out of range or a coefficient CRC mismatch)"
        )
    to_write = Corrections(written_all["f_b"], written_all["g_b"])
    return Review(not reasons, items, reasons, to_write, directions)
