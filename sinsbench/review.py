"""The go/no-go review of a pre-launch estimate (pure: numbers in, a verdict out).

Every correction is checked against its limit (the ICD's range and the profile's tighter one)
and, where the pose observes it, against its standard deviation; a correction the pose cannot
observe (method.md §6) is written as zero unless the operator asks otherwise. Samples lost,
status faults and motion are checked too. Any failed check is a no-go, in plain words.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .coefficients import F_B_MAX, G_B_MAX, Corrections
from .device_profile import ReviewLimits
from .paper_estimator import Estimate
from .units import DEG_PER_H, MG, UG


@dataclass(frozen=True)
class Item:
    """One correction in the review.

    Attributes:
        name: ``f_b X`` … ``g_b Z``.
        value, sigma: as estimated, SI (m/s² or rad/s).
        observable: whether the pose can see it.
        written: what will be written (zero for an unobservable one, unless asked otherwise).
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
class Review:
    """The verdict: ``go`` and the corrections to write, or the reasons it is a no-go."""

    go: bool
    items: list[Item]
    reasons: list[str] = field(default_factory=list)
    to_write: Corrections = field(default_factory=Corrections)


def _fmt(name: str, x: float) -> str:
    return f"{x / MG:+.4f} mg" if name.startswith("f") else f"{x / DEG_PER_H:+.4f} °/h"


def review(
    est: Estimate,
    limits: ReviewLimits,
    lost_samples: int = 0,
    fault_samples: int = 0,
    motion_events: int = 0,
    aborted_by_motion: bool = False,
    write_unobservable: bool = False,
) -> Review:
    """Review an estimate; see the module doc for the checks."""
    items: list[Item] = []
    reasons: list[str] = []
    obs = est.observable_corrections()
    for kind, vals, sig, flags, proj, lim, icd, smax in (
        (
            "f_b",
            est.corrections.f_b,
            est.f_sigma_b,
            est.f_observable_b,
            obs.f_b,
            limits.f_limit,
            F_B_MAX,
            limits.f_sigma_max,
        ),
        (
            "g_b",
            est.corrections.g_b,
            est.g_sigma_b,
            est.g_observable_b,
            obs.g_b,
            limits.g_limit,
            G_B_MAX,
            limits.g_sigma_max,
        ),
    ):
        for i, ax in enumerate("XYZ"):
            name = f"{kind} {ax}"
            value, sigma, seen = float(vals[i]), float(sig[i]), bool(flags[i])
            written = value if write_unobservable else (float(proj[i]) if seen else 0.0)
            why = []
            if not np.isfinite(value) or not np.isfinite(sigma):
                why.append("not a finite number")
            elif abs(written) > min(lim, icd):
                why.append(f"{_fmt(name, written)} exceeds the limit of ±{_fmt(name, min(lim, icd))[1:]}")
            if seen and np.isfinite(sigma) and sigma > smax:
                unit = f"{sigma / UG:.1f} µg" if kind == "f_b" else f"{sigma / DEG_PER_H:.3f} °/h"
                why.append(f"its 1σ of {unit} is above the {smax / UG:.0f} µg / {smax / DEG_PER_H:.2f} °/h trusted")
            items.append(Item(name, value, sigma, seen, written, not why, "; ".join(why)))
            reasons += [f"{name}: {w}" for w in why]
    if lost_samples > limits.max_lost_samples:
        reasons.append(f"{lost_samples} samples were lost (at most {limits.max_lost_samples} accepted)")
    if fault_samples:
        reasons.append(
            f"{fault_samples} samples carried a fault status bit (sensor fault, over-range, temperature "
            "out of range or a coefficient CRC mismatch)"
        )
    if aborted_by_motion:
        reasons.append(f"the block moved during the countdown ({motion_events} times)")
    to_write = Corrections([it.written for it in items[:3]], [it.written for it in items[3:]])
    return Review(not reasons, items, reasons, to_write)
