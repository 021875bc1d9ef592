"""A review that knows the block (pure: the block's past sessions and the new estimate in, a
finding out; no I/O).

* **A jump.** Each observable correction of the new session is compared with the block's trend
  (:mod:`.trend`) from its earlier sessions: more than ``jump_sigma`` σ from the predicted value
  is a warning or a NO-GO as the profile's ``[history] on_jump`` says — "g_b Y is 6.2 σ from this
  block's trend: damaged or swapped block?".
* **A wander beyond the spec.** Each sensor group's scatter between sessions (the earlier
  trusted ones and the new one) about its trend is tested against the sessions' σ, the turn-on
  repeatability and the specified wander (:mod:`.wander`): beyond them is a warning with the
  factor — "g_b wanders beyond its spec: …".
* **Due for the lab.** A trend whose line leaves the review's limits within ``due_days`` says
  so: "due for lab calibration by …". It never stops a session.

The trend of a correction uses the block's earlier sessions whose review said GO (a NO-GO's
estimate is not trusted: lost samples, motion, a jump), where the pose observed that axis, and
that were estimated against the same lab set (coefficient CRC) as the new one: a lab
recalibration or a ``--fold`` starts a new baseline. At least ``min_sessions`` of them are needed.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from sinsbench.core.allan import WanderSpec
from sinsbench.core.review_limits import HistoryLimits, ReviewLimits
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.history.entry import AXES, KINDS, Correction, SessionEntry
from sinsbench.history.trend import Trend, fit_trend
from sinsbench.history.wander import Scatter, scatters
from sinsbench.session.review import Review

MONTH_S = 365.25 / 12 * 86400.0
"""A month, s (slopes are shown per month)."""


def human(kind: str, x: float) -> str:
    """A correction in its people's unit: mg for f_b, °/h for g_b."""
    return f"{x / MG:+.4f} mg" if kind == "f_b" else f"{x / DEG_PER_H:+.3f} °/h"


def _mag(kind: str, x: float) -> str:
    return f"{abs(x) / MG:.4f} mg" if kind == "f_b" else f"{abs(x) / DEG_PER_H:.3f} °/h"


def _date(t_s: float) -> str:
    return time.strftime("%Y-%m-%d", time.gmtime(t_s))


@dataclass(frozen=True)
class Jump:
    """A new estimate far from the block's trend: ``z`` standard deviations (signed)."""

    name: str
    kind: str
    value: float
    predicted: float
    predicted_sigma: float
    sigma: float
    z: float
    sessions: int

    def message(self) -> str:
        return (
            f"{self.name} is {abs(self.z):.1f} σ from this block's trend: damaged or swapped block? "
            f"({human(self.kind, self.value)} now, {human(self.kind, self.predicted)} ± "
            f"{_mag(self.kind, self.predicted_sigma)} predicted from {self.sessions} earlier sessions)"
        )


@dataclass(frozen=True)
class Due:
    """A trend that reaches the review's limit on ``date_s`` (UNIX s)."""

    name: str
    kind: str
    date_s: float
    limit: float
    slope: float

    def message(self) -> str:
        return (
            f"due for lab calibration by {_date(self.date_s)}: the {self.name} trend "
            f"({human(self.kind, self.slope * MONTH_S)} a month) reaches the review's ±{_mag(self.kind, self.limit)} "
            "limit then"
        )


@dataclass(frozen=True)
class Finding:
    """What the history says about a new session.

    Attributes:
        sessions: earlier sessions the trends rest on (the most any axis had).
        predictions: per correction name, the trend's (value, 1σ) at the session's time, SI.
        jumps, due, wander: see the module doc (``wander``: the groups beyond their spec).
        no_go: a jump and the profile's ``on_jump = "no-go"``.
        note: why nothing was checked (too few sessions), or "".
    """

    sessions: int
    predictions: dict[str, tuple[float, float]] = field(default_factory=dict)
    jumps: list[Jump] = field(default_factory=list)
    due: list[Due] = field(default_factory=list)
    no_go: bool = False
    wander: list[Scatter] = field(default_factory=list)
    note: str = ""

    def messages(self) -> list[str]:
        return [j.message() for j in self.jumps] + [w.message() for w in self.wander] + [d.message() for d in self.due]

    def to_dict(self) -> dict[str, object]:
        return {
            "sessions": self.sessions,
            "predictions_si": {k: list(v) for k, v in self.predictions.items()},
            "jumps": [{"name": j.name, "z": j.z, "value_si": j.value, "predicted_si": j.predicted,
                       "predicted_sigma_si": j.predicted_sigma} for j in self.jumps],
            "due": [{"name": d.name, "date_utc": _date(d.date_s), "limit_si": d.limit} for d in self.due],
            "no_go": self.no_go,
            "wander": [w.to_dict() for w in self.wander],
            "messages": self.messages(),
            "note": self.note,
        }


def baseline(past: Sequence[SessionEntry], coefficient_crc: int | None) -> list[SessionEntry]:
    """The earlier sessions a trend may rest on (see the module doc)."""
    return [
        e
        for e in past
        if e.review_go and e.corrections and (coefficient_crc is None or e.coefficient_crc == coefficient_crc)
    ]


def axis_trend(sessions: Sequence[SessionEntry], kind: str, axis: int) -> tuple[Trend | None, int]:
    """The trend of one correction over the sessions that observed it, and how many did."""
    pts = [c for e in sessions if (c := e.correction(kind, axis)) is not None and c.observable]
    ts = [e.started_s for e in sessions if (c := e.correction(kind, axis)) is not None and c.observable]
    if not pts:
        return None, 0
    return fit_trend(ts, [c.value for c in pts], [c.sigma for c in pts]), len(pts)


def check_block(
    past: Sequence[SessionEntry],
    new: Sequence[Correction],
    now_s: float,
    coefficient_crc: int | None,
    limits: HistoryLimits,
    review_limits: ReviewLimits,
    spec: WanderSpec | None = None,
) -> Finding:
    """The history's finding on a new session's corrections at ``now_s`` (UNIX s); see the module
    doc. ``spec``: the profile's specified wander (None: none specified)."""
    base = baseline(past, coefficient_crc)
    predictions: dict[str, tuple[float, float]] = {}
    jumps: list[Jump] = []
    due: list[Due] = []
    most = 0
    for kind in KINDS:
        lim = review_limits.f_limit if kind == "f_b" else review_limits.g_limit
        for axis in range(3):
            name = f"{kind} {AXES[axis]}"
            trend, n = axis_trend(base, kind, axis)
            most = max(most, n)
            if trend is None or n < limits.min_sessions:
                continue
            value, sig = trend.predict(now_s)
            predictions[name] = (float(value), float(sig))
            c = next((c for c in new if c.kind == kind and c.axis == axis), None)
            if c is not None and c.observable and np.isfinite(c.value) and np.isfinite(c.sigma):
                z = trend.z(now_s, c.value, c.sigma)
                if abs(z) > limits.jump_sigma:
                    jumps.append(Jump(name, kind, c.value, float(value), float(sig), c.sigma, z, n))
            when = trend.crossing(lim, now_s)
            if when is not None and when <= now_s + limits.due_days * 86400.0:
                due.append(Due(name, kind, when, lim, trend.slope))
    note = ""
    if not predictions:
        note = (
            f"the block has {most} earlier trusted session(s) with this lab set: the history checks from "
            f"{limits.min_sessions} on"
        )
    wander = []
    if len(base) >= limits.min_sessions:  # the new session is one more power-up of the scatter
        now = SessionEntry("", None, "", now_s, "", review_go=True, corrections=tuple(new))
        wander = [s for s in scatters([*base, now], spec or WanderSpec(), limits) if s.beyond]
    return Finding(
        most, predictions, jumps, due, no_go=bool(jumps) and limits.on_jump == "no-go", wander=wander, note=note
    )


def apply_finding(verdict: Review, finding: Finding) -> Review:
    """The review with the history's NO-GO in it (a warning leaves it as it is)."""
    if not finding.no_go:
        return verdict
    return replace(verdict, go=False, reasons=[*verdict.reasons, *(j.message() for j in finding.jumps)])
