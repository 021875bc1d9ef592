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

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.allan import (
    BIAS_INSTABILITY_FACTOR,
    MIN_SAMPLES,
    AllanAccumulator,
    NoiseFigures,
    NoiseSpec,
    WanderSpec,
    noise_figures,
)
from sinsbench.core.coefficients import Corrections
from sinsbench.core.fitting import MIN_NOISE_DOF
from sinsbench.core.review_limits import ReviewLimits
from sinsbench.core.units import DEG, DEG_PER_H, DEG_PER_SQRT_H, MG, UG, UG_PER_SQRT_HZ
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


# --- the noise gate and the stage-to-stage consistency ---------------------------------------

ARW_UNIT = "°/√h"
VRW_UNIT = "µg/√Hz"

FIT_CHI2_MAX = 5.0
"""Largest reduced χ² of an axis' Allan-variance fit (:func:`sinsbench.core.allan.noise_figures`)
for which its figure is gated. Sensor noise alone fits the noise model: white noise of 3–240 s
gives 0.4–1.8 (2.4 at most over 160 axes), a strong Gauss–Markov hump up to 3.6. A curve it does
not fit carries something else, the pad's motion: a 2′ sway at 0.45 Hz over 60 s gives 8.7–8.9,
the `pad-sway` scenario's gyros 227 and 251, the `gusty` scenario's vibrating accelerometers
3900–4600. Its figure is then no noise figure (a zero-mean sway or vibration is not the block's
noise, and its σ is not N/√T): the row reads
``"unmeasured"`` and the gate says so as a warning instead of a NO-GO."""


@dataclass(frozen=True)
class NoiseRow:
    """One figure of the noise table, in the people's unit of the spec.

    Attributes:
        name: ``VRW X`` … ``ARW Z``.
        unit: ``µg/√Hz`` or ``°/√h``.
        value, sigma: the measured figure and its 1σ, in ``unit``.
        lower, upper: its one-sided bounds at the spec's confidence, in ``unit``.
        spec: the profile's largest, in ``unit``.
        status: ``"pass"`` (below the spec at the confidence), ``"fail"`` (above it at the
            confidence: a NO-GO), ``"unsure"`` (neither yet) or ``"unmeasured"`` (the curve is not
            sensor noise: its fit's reduced χ² is above :data:`FIT_CHI2_MAX`).
        fit_chi2: the reduced χ² of the axis' Allan-variance fit.
    """

    name: str
    unit: str
    value: float
    sigma: float
    lower: float
    upper: float
    spec: float
    status: str
    fit_chi2: float = 0.0

    def text(self) -> str:
        """``ARW X 0.0201 ± 0.0003 °/√h (spec ≤ 0.0300 °/√h): pass``."""
        digits = 4 if self.unit == ARW_UNIT else 1
        return (
            f"{self.name} {self.value:.{digits}f} ± {self.sigma:.{digits}f} {self.unit} "
            f"(spec ≤ {self.spec:.{digits}f} {self.unit}): {self.status}"
        )


def noise_rows(f_fig: NoiseFigures, g_fig: NoiseFigures, spec: NoiseSpec) -> list[NoiseRow]:
    """The accelerometers' VRW and the gyros' ARW against the spec, per axis (VRW X … ARW Z)."""
    rows = []
    for kind, fig, limit, unit, scale in (
        ("VRW", f_fig, spec.accel_vrw_max, VRW_UNIT, UG_PER_SQRT_HZ),
        ("ARW", g_fig, spec.gyro_arw_max, ARW_UNIT, DEG_PER_SQRT_H),
    ):
        lower, upper = fig.n_bounds(spec.confidence)
        for i, ax in enumerate("XYZ"):
            status = "fail" if lower[i] > limit else "pass" if upper[i] <= limit else "unsure"
            if fig.fit_chi2[i] > FIT_CHI2_MAX:
                status = "unmeasured"
            rows.append(
                NoiseRow(
                    f"{kind} {ax}",
                    unit,
                    float(fig.n[i] / scale),
                    float(fig.n_sigma[i] / scale),
                    float(lower[i] / scale),
                    float(upper[i] / scale),
                    float(limit / scale),
                    status,
                    float(fig.fit_chi2[i]),
                )
            )
    return rows


def noise_gate(rows: list[NoiseRow], spec: NoiseSpec) -> tuple[list[str], list[str]]:
    """The noise gate: (NO-GO reasons, warnings). A figure above its spec at the spec's confidence
    is a NO-GO naming the figure and the spec; one whose estimate is above the spec but not yet at
    that confidence is a warning, and so is one whose curve is not sensor noise (``unmeasured``)."""
    conf = f"{spec.confidence * 100:g} %"
    reasons, warnings = [], []
    digits = {ARW_UNIT: 4, VRW_UNIT: 1}
    for r in rows:
        d = digits[r.unit]
        if r.status == "fail":
            reasons.append(
                f"{r.name} is {r.value:.{d}f} {r.unit} (at least {r.lower:.{d}f} at {conf} confidence), "
                f"above the block's specification of {r.spec:.{d}f} {r.unit} (the profile's [noise])"
            )
        elif r.status == "unmeasured":
            warnings.append(
                f"{r.name} could not be measured: the Allan deviation is not sensor noise alone (its fit's "
                f"χ² is {r.fit_chi2:.0f} per degree of freedom; sway or vibration?), so it is not gated"
            )
        elif r.value > r.spec:
            warnings.append(
                f"{r.name} is {r.value:.{d}f} ± {r.sigma:.{d}f} {r.unit}, above the specification of "
                f"{r.spec:.{d}f} {r.unit} but not at {conf} confidence"
            )
    return reasons, warnings


@dataclass(frozen=True)
class Consistency:
    """The χ² test of stage-to-stage consistency (:func:`stage_consistency`).

    Attributes:
        chi2: per sensor and axis, (2, 3): accelerometers, gyros.
        dof: degrees of freedom of each (stages − 1).
        p_value: of the whole (all six axes, 6 × dof degrees of freedom).
        axis_p: each axis' own p-value, (2, 3).
        moved: names of the axes whose own p-value is below ``alpha`` / 6 (``f_b X`` …).
        alpha: the false-alarm probability of the flag.
        flagged: the whole test or an axis is below ``alpha``.
    """

    chi2: NDArray[np.float64]
    dof: int
    p_value: float
    axis_p: NDArray[np.float64]
    moved: list[str]
    alpha: float
    flagged: bool

    def message(self) -> str:
        """The warning, in plain words (empty when nothing moved)."""
        if not self.flagged:
            return ""
        which = ", ".join(self.moved) if self.moved else "no single axis; all six together"
        return (
            f"a bias moved between the countdown stages: their mean rates and forces disagree beyond "
            f"their measured noise (χ² p = {self.p_value:.2g}, below {self.alpha:g}; {which}); the "
            "block may still be warming up or its bias wanders more than its noise model says"
        )


WANDER_WARN_BAYES = 10.0
"""Bayes factor (:attr:`~sinsbench.estimators.base.Estimate.wander_beyond`) of a wander beyond the
profile's spec against it above which the session warns, per sensor group: strong evidence,
whatever the prior. Blocks within their spec stay below it (at most 1 of 768 pad-sway and
warm-up sessions: docs/benchmarks.md, Round 5); a block wandering 4–20 × beyond it crosses it only when its
record shows the wander (240 s of data seldom tell a 0.2 °/h bias instability from 0.01)."""


def wander_beyond_dict(estimate: Estimate | None) -> dict[str, Any] | None:
    """``wander_beyond_spec`` of result.json (and ``offline --json``): per sensor group the fit's
    posterior weight and Bayes factor of a wander beyond the profile's spec (JSON null where a fit's
    likelihoods failed and gave NaN), and the warning's threshold; None where no wander was weighed."""
    if estimate is None or estimate.wander_beyond is None:
        return None
    (wa, wg), (ba, bg) = (tuple(v if math.isfinite(v) else None for v in pair) for pair in estimate.wander_beyond)
    return {
        "accelerometers": {"posterior": wa, "bayes_factor": ba},
        "gyros": {"posterior": wg, "bayes_factor": bg},
        "warn_above_bayes_factor": WANDER_WARN_BAYES,
    }


def wander_warnings(estimate: Estimate | None, spec: WanderSpec, above: float = WANDER_WARN_BAYES) -> list[str]:
    """The warnings for sensor groups whose bias the batch fit finds wandering beyond the
    profile's ``[noise]`` wander ``spec``, in plain words; empty when the fit weighed no wander
    (another estimator, a record under a minute)."""
    if estimate is None or estimate.wander_beyond is None:
        return []
    out = []
    weights, factors = estimate.wander_beyond
    stated = f"the profile's wander spec ({spec.text()})" if spec.given else "a steady bias"
    for name, w, b in zip(("accelerometers", "gyros"), weights, factors, strict=True):
        if b > above:  # NaN (a fit whose likelihoods failed) says nothing
            odds = f"{b:.0f}" if b < 1e6 else "more than a million"
            out.append(
                f"the {name}' bias may wander beyond {stated}: the data favour a larger wander {odds} to 1 "
                f"(posterior {w:.2f}), and their sigmas are only as honest as the spec: state the block's "
                "own wander in the profile's [noise]"
            )
    return out


def stage_consistency(
    f_means: NDArray[np.float64],
    g_means: NDArray[np.float64],
    stage_seconds: float,
    f_fig: NoiseFigures,
    g_fig: NoiseFigures,
    alpha: float,
    groups: NDArray[np.int64] | None = None,
) -> Consistency | None:
    """Do the stages' mean specific forces and rates agree, given the measured noise?

    Each stage's mean (m/s², rad/s, body axes, shape (stages, 3)) is compared with the mean of all
    stages: ``χ² = Σ_k (ȳ_k − ȳ)² / σ²``, ``stages − 1`` degrees of freedom per axis, where σ² is
    the variance of a mean over one stage that the stationary part of the measured noise gives,
    the Allan variance at τ = one stage of the white and flicker terms: ``N²/T + (0.664 B)²``
    (for white noise exactly the variance of a mean; rate random walk and a ramp are left out: a
    bias moving is what the test is for). An axis whose noise could not be measured (its fit's
    reduced χ² above :data:`FIT_CHI2_MAX`: the pad's motion) is left out. None with fewer than two
    stages or no axis measured. ``groups`` (per stage, e.g. a plan's pose): each stage is compared
    with the mean of its own group (a turned block reads gravity on other axes), ``stages −
    groups`` degrees of freedom; None is one group."""
    f_means, g_means = np.atleast_2d(f_means), np.atleast_2d(g_means)
    s = f_means.shape[0]
    grp = np.zeros(s, dtype=np.int64) if groups is None else np.asarray(groups, dtype=np.int64)
    labels = np.unique(grp)
    if s - labels.size < 1 or stage_seconds <= 0:
        return None
    chi2 = np.zeros((2, 3))
    measured = np.ones((2, 3), dtype=bool)
    for j, (means, fig) in enumerate(((f_means, f_fig), (g_means, g_fig))):
        var = fig.n**2 / stage_seconds + (BIAS_INSTABILITY_FACTOR * fig.b) ** 2
        centre = np.zeros_like(means)
        for g in labels:
            centre[grp == g] = means[grp == g].mean(axis=0)
        dev = means - centre
        chi2[j] = np.sum(dev**2, axis=0) / np.maximum(var, np.finfo(float).tiny)
        measured[j] = fig.fit_chi2 <= FIT_CHI2_MAX
    chi2 = np.where(measured, chi2, 0.0)  # an axis whose noise is not measured is not tested
    dof = s - labels.size
    if not np.any(measured):
        return None
    from scipy.special import chdtrc  # the χ² survival function; here, not at import (commands start without scipy)

    total = float(np.sum(chi2))
    p = float(chdtrc(int(np.count_nonzero(measured)) * dof, total))
    axis_p = np.where(measured, chdtrc(dof, chi2), 1.0)
    # each axis at alpha / 6 (Bonferroni) beside the joint test at alpha: false alarms at most 2 alpha
    names = [f"{k} {ax}" for k in ("f_b", "g_b") for ax in "XYZ"]
    moved = [name for name, p_axis in zip(names, axis_p.ravel(), strict=True) if p_axis < alpha / 6]
    return Consistency(chi2, dof, p, axis_p, moved, alpha, bool(p < alpha or moved))


class NoiseMonitor:
    """The session's own noise, measured live (pure: increments in, figures and a verdict out).

    It keeps the Allan variance of the accelerometers and the gyros as running sums
    (:class:`~sinsbench.core.allan.AllanAccumulator`: the cost per sample does not grow with the
    countdown) over the still data of one contiguous run (the alignment and the stages after it;
    :meth:`reset` after a bump), and each stage's sum of increments for the χ² consistency test.
    Every ``every_s`` of data (and at the end) it reads the noise figures and the table against
    the spec; :meth:`certain_no_go` says the gate's reasons once they are certain.

    Args:
        dt: sample interval, s.
        spec: the profile's ``[noise]``.
        every_s: seconds of data between two live readings of the figures.
        first_s: the first reading, s of data (the figures need a few seconds).
    """

    def __init__(self, dt: float, spec: NoiseSpec, every_s: float = 10.0, first_s: float = 3.0) -> None:
        self.dt, self.spec = dt, spec
        self._acc_f, self._acc_g = AllanAccumulator(dt), AllanAccumulator(dt)
        self._every = max(round(every_s / dt), 1)
        self._first = max(round(first_s / dt), MIN_SAMPLES * 4)
        self.reset()

    def reset(self) -> None:
        """A new contiguous run (after a bump): the noise and the stages so far are forgotten."""
        self._acc_f.reset()
        self._acc_g.reset()
        self._next = self._first
        self.figures: tuple[NoiseFigures, NoiseFigures] | None = None
        self.rows: list[NoiseRow] = []
        self.reasons: list[str] = []
        self.warnings: list[str] = []
        self._stages: dict[int, list[Any]] = {}  # stage → [Σ dv (3,), Σ dth (3,), samples]
        self._pose = 0  # a plan's pose the data now fed are taken in (:meth:`new_pose`)
        self._pose_of: dict[int, int] = {}  # stage → its pose
        self._held: list[tuple[NDArray[np.float64], NDArray[np.float64], int]] = []
        self._held_n = 0

    @property
    def samples(self) -> int:
        """Samples of the current run fed so far."""
        return self._acc_f.n

    def feed(
        self, dv: NDArray[np.float64], dth: NDArray[np.float64], stage: int = 0, hold_s: float | None = None
    ) -> bool:
        """Add a piece of increments (m/s, rad; (k, 3) each) of the alignment (``stage`` 0) or of
        stage ``stage``. With ``hold_s`` the last ``hold_s`` seconds are held back (None: all of
        them) until :meth:`release`: data count only once the motion check has passed them, so a
        bump is a restart, never a noisy block. Returns True when the figures were read again."""
        self._held.append((np.asarray(dv, dtype=float), np.asarray(dth, dtype=float), stage))
        self._held_n += len(dv)
        if hold_s is None:
            return False
        return self.release(keep=round(hold_s / self.dt))

    def release(self, keep: int = 0) -> bool:
        """Count the held pieces but the last ``keep`` samples' worth (True: the figures were read again)."""
        fresh = False
        while self._held and self._held_n - len(self._held[0][0]) >= keep:
            dv, dth, stage = self._held.pop(0)
            self._held_n -= len(dv)
            fresh = self._count(dv, dth, stage) or fresh
        return fresh

    def _count(self, dv: NDArray[np.float64], dth: NDArray[np.float64], stage: int) -> bool:
        self._acc_f.feed(dv)
        self._acc_g.feed(dth)
        if stage > 0:
            acc = self._stages.setdefault(stage, [np.zeros(3), np.zeros(3), 0])
            self._pose_of[stage] = self._pose
            acc[0] = acc[0] + np.sum(dv, axis=0)
            acc[1] = acc[1] + np.sum(dth, axis=0)
            acc[2] += len(dv)
        if self.samples >= self._next:
            self._next = self.samples + self._every
            return self.evaluate()
        return False

    def new_pose(self) -> None:
        """A plan's next pose: what is fed from now on is not contiguous with what came before (the
        slew is not fed), and its stages are compared with each other only (the block reads gravity
        on other axes). The figures so far are kept: one sensor, measured over all the poses."""
        self.release()
        self._acc_f.gap()
        self._acc_g.gap()
        self._pose += 1

    def evaluate(self) -> bool:
        """Read the figures and the table now (False: too few samples yet)."""
        ad_f, ad_g = self._acc_f.deviation(), self._acc_g.deviation()
        if ad_f is None or ad_g is None:
            return False
        self.figures = (noise_figures(ad_f), noise_figures(ad_g))
        self.rows = noise_rows(*self.figures, self.spec)
        self.reasons, self.warnings = noise_gate(self.rows, self.spec)
        return True

    def certain_no_go(self) -> list[str]:
        """The gate's NO-GO reasons, certain at the spec's confidence on the data so far (empty: none)."""
        return list(self.reasons)

    def consistency(self, stage_seconds: float) -> Consistency | None:
        """The χ² test over the stages completed in this run (None: fewer than two, or no figures)."""
        done = [(k, v) for k, v in sorted(self._stages.items()) if v[2] > 0]
        if len(done) < 2 or self.figures is None:
            return None
        f_means = np.array([v[0] / (v[2] * self.dt) for _, v in done])
        g_means = np.array([v[1] / (v[2] * self.dt) for _, v in done])
        groups = np.array([self._pose_of.get(k, 0) for k, _ in done], dtype=np.int64)
        return stage_consistency(
            f_means, g_means, stage_seconds, *self.figures, self.spec.consistency_alpha, groups=groups
        )

    def to_dict(self, stage_seconds: float) -> dict[str, Any]:
        """The result's ``noise``: the figures (SI), the table against the spec, the gate, the χ² test."""
        out: dict[str, Any] = {"samples": self.samples, "spec": asdict(self.spec)}
        if self.figures is not None:
            for key, fig in zip(("accelerometers", "gyros"), self.figures, strict=True):
                out[key] = fig.to_dict()
        out["table"] = [asdict(r) for r in self.rows]
        out["no_go"] = list(self.reasons)
        out["warnings"] = list(self.warnings)
        c = self.consistency(stage_seconds)
        out["consistency"] = (
            None
            if c is None
            else {
                "chi2": c.chi2,
                "dof": c.dof,
                "p_value": c.p_value,
                "moved": c.moved,
                "alpha": c.alpha,
                "flagged": c.flagged,
                "message": c.message(),
            }
        )
        return out
