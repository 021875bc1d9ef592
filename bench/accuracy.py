"""Accuracy benchmark: a seeded Monte Carlo of sessions per case (blocks, sites, attitudes, noise
grades), for each estimator and each observable correction: RMS error against the injected truth
divided by the Cramér–Rao bound N/√T_still, and the reported sigma over the observed RMS.

    python -m bench.accuracy [--sessions 200] [--plot] [--plans] [--grades NAME ...] [--pad NAME ...]
        [--jobs 2] [--still-spec block|none] [--best] [--batch-only] [--seed-offset N]

``--plans``: the pose plans instead (1, 2 and 6 poses, :mod:`bench.plans`). ``--grades``: the
still cases of these grades only (``--grades bound`` for the grid of :data:`BOUND_GRADES`, the
corners of the noise the bound is claimed over, on one pose and site). The still cases' batch fit
is told the block's own wander (a stated none: white noise, a constant bias) unless
``--still-spec none``; ``--best`` pairs each case with the best estimate of the same records;
``--seed-offset`` draws the still cases from other seeds (a second, independent draw).

T_still is all the still data a session has: the 60 s alignment plus the 3 × 60 s countdown.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from sinsbench.core.allan import WanderSpec
from sinsbench.core.attitude import parse_axis
from sinsbench.core.site import Site
from sinsbench.core.units import DEG_PER_H, DEG_PER_SQRT_H, UG, UG_PER_SQRT_HZ
from sinsbench.estimators.batch import BatchConfig, estimate_batch
from sinsbench.estimators.paper import estimate_paper
from sinsbench.files.coefficient_file import load_coefficients
from sinsbench.sim.physics import BlockSpec, NoiseModel, SimRecord, drifted, simulate

from .common import machine, pyplot, table

GRADES = {  # velocity random walk µg/√Hz, angle random walk °/√h, turn-on µg and °/h
    "tactical (the paper's)": (50.0, 0.02, 30.0, 0.2),
    "navigation (better)": (10.0, 0.003, 10.0, 0.02),
    "industrial (worse)": (150.0, 0.1, 100.0, 1.0),
}
BOUND_GRADES = {  # the corners of ARW 0.002–0.05 °/√h × VRW 20–150 µg/√Hz and the low-noise gyros
    "ARW 0.005, VRW 50 (low-noise gyros)": (50.0, 0.005, 30.0, 0.2),
    "ARW 0.002, VRW 20": (20.0, 0.002, 30.0, 0.2),
    "ARW 0.002, VRW 150": (150.0, 0.002, 30.0, 0.2),
    "ARW 0.05, VRW 20": (20.0, 0.05, 30.0, 0.2),
    "ARW 0.05, VRW 150": (150.0, 0.05, 30.0, 0.2),
}
GRADES.update(BOUND_GRADES)
SITES = {
    "35.7° N, az 47°": (35.69, 1190.0, 47.0),
    "33.9° S, az 200°": (-33.9, 20.0, 200.0),
    "62° N, az 300°": (62.0, 300.0, 300.0),
}
POSES = {"X up": ([1.0, 0, 0], "+Y"), "Z up": ([0, 0, 1.0], "+X"), "tilted 21°": ([0.3, -0.2, 0.93], "+X")}
T_STILL = 240.0


@dataclass(frozen=True)
class Case:
    grade: str
    site: str
    pose: str
    gyrocompass: bool = False

    @property
    def name(self) -> str:
        return f"{self.grade}, {self.site}, {self.pose}" + (", gyrocompass" if self.gyrocompass else "")


CASES = [
    Case("tactical (the paper's)", "35.7° N, az 47°", "X up"),
    Case("tactical (the paper's)", "33.9° S, az 200°", "Z up"),
    Case("tactical (the paper's)", "62° N, az 300°", "tilted 21°"),
    Case("navigation (better)", "35.7° N, az 47°", "X up"),
    Case("industrial (worse)", "35.7° N, az 47°", "Z up"),
    Case("tactical (the paper's)", "35.7° N, az 47°", "Z up", gyrocompass=True),
]
BOUND_CASES = [Case(g, "35.7° N, az 47°", "Z up") for g in BOUND_GRADES]
NAMES = ["f_b X", "f_b Y", "f_b Z", "g_b X", "g_b Y", "g_b Z"]


STILL_SPECS = ("block", "none")
"""What the still cases' batch fit is told of the block's wander: ``block`` its own, stated (these
blocks have white noise and a constant bias: a stated none, ``BatchConfig.wander_stated``, as the
pad cases state their scenario's by default), or ``none`` (nothing stated: the fit's
``STEADY_PRIOR``)."""


def _case_spec(case: Case) -> tuple[BlockSpec, Site, np.ndarray]:
    """The simulated block of a still case, the site the estimators are given (the azimuth left
    out when gyrocompassing) and the bound N/√T_still per correction (f_b, g_b; SI)."""
    vrw, arw, to_a, to_g = GRADES[case.grade]
    lat, h, az = SITES[case.site]
    up, ref = POSES[case.pose]
    lab = load_coefficients("sins-r1-lab")
    site = Site(math.radians(lat), h, math.radians(az), parse_axis(ref))
    noise = NoiseModel(
        accel_vrw=vrw * UG_PER_SQRT_HZ,
        gyro_arw=arw * DEG_PER_SQRT_H,
        accel_turn_on=to_a * UG,
        gyro_turn_on=to_g * DEG_PER_H,
    )
    true = drifted(lab, np.array([25.0, -18.0, 40.0]) * UG, np.array([1.2, -1.8, 0.9]) * DEG_PER_H)
    spec = BlockSpec(site, np.array(up) / np.linalg.norm(up), lab, true, noise, 100.0)
    bound = np.r_[np.full(3, noise.accel_vrw), np.full(3, noise.gyro_arw)] / math.sqrt(T_STILL)
    return spec, site.with_azimuth(None) if case.gyrocompass else site, bound


def _still_session(
    case: Case,
    seed: int,
    still_spec: str = "block",
    estimators: tuple[str, ...] = ("paper", "batch"),
    best: bool = False,
) -> dict[str, dict[str, np.ndarray]]:
    """One seeded record of a still case: per estimator its error on the observable part (against
    the observable part of the truth), its σ and its observability flags, body axes (f_b, g_b).
    ``still_spec``: what the batch fit is told of the block's wander (:data:`STILL_SPECS`);
    ``best``: the best estimate's error too (:func:`still_best`)."""
    if still_spec not in STILL_SPECS:
        raise ValueError(f"unknown still spec {still_spec!r} (one of {', '.join(STILL_SPECS)})")
    spec, est_site, _ = _case_spec(case)
    rec = simulate(spec, T_STILL, seed)
    C = spec.C_bt
    out = {}
    for name in estimators:
        if name == "batch":  # the block's temperature, as UART carries it
            cfg = BatchConfig(wander_stated=still_spec == "block")
            e = estimate_batch(
                rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, est_site, config=cfg, temperature_c=rec.temperature_c
            )
        else:
            e = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, est_site)
        obs = e.observable_corrections()
        # compare what the data supports: the observable part, against the observable part of the truth
        truth_f = C.T @ e.observability.project_observable(C @ rec.truth.f_b, "f")
        truth_g = C.T @ e.observability.project_observable(C @ rec.truth.g_b, "g")
        out[name] = {
            "err": np.r_[obs.f_b - truth_f, obs.g_b - truth_g],
            "sig": np.r_[e.f_sigma_b, e.g_sigma_b],
            "obs": np.r_[e.f_observable_b, e.g_observable_b],
        }
    if best:
        out["best"] = {"err": still_best(case, spec, rec)}
    return out


def still_best(case: Case, spec: BlockSpec, rec: SimRecord) -> np.ndarray:
    """The error of the best estimate of a still case's record (:func:`pad_bound`'s filter: the
    steady still model with the true white noise) on what one pose observes, body axes (f_b, g_b):
    the vertical accelerometer and every gyro, the east one left out when gyrocompassing. Paired
    with the batch estimate of the same record it tells the draw's luck from the estimator's
    cost (``spec``, ``rec``: the case's block and its simulated record)."""
    from sinsbench.estimators.batch import MOTION_COL

    rw = np.zeros(MOTION_COL + 1)
    rw[MOTION_COL] = 1.0  # still, steady
    _, best = pad_bound(spec, rec, rw)
    C = spec.C_bt
    up, east = C[2], C[0]
    P_g = np.eye(3) - np.outer(east, east) if case.gyrocompass else np.eye(3)
    return np.r_[up * (up @ (best[:3] - rec.truth.f_b)), P_g @ (best[3:] - rec.truth.g_b)]


def rms_interval(rms: np.ndarray, n: int, level: float = 0.68) -> tuple[np.ndarray, np.ndarray]:
    """The ``level`` interval of the true RMS given the RMS ``rms`` of ``n`` independent normal
    errors (``n·rms²/σ²`` is χ² with ``n`` degrees of freedom): ``(low, high)``, same shape."""
    from scipy.stats import chi2

    a = 0.5 * (1.0 - level)
    return rms * math.sqrt(n / chi2.ppf(1.0 - a, n)), rms * math.sqrt(n / chi2.ppf(a, n))


def run_case(
    case: Case,
    sessions: int,
    seed0: int = 10_000,
    jobs: int = 1,
    still_spec: str = "block",
    estimators: tuple[str, ...] = ("paper", "batch"),
    best: bool = False,
) -> dict[str, dict[str, np.ndarray]]:
    """A still case over ``sessions`` seeded records (seeds from ``seed0``), in ``jobs`` processes:
    per estimator and correction the RMS error over the bound N/√T_still with its 68 % interval
    (``rms_lo``, ``rms_hi``: where the true RMS lies, :func:`rms_interval`), σ over RMS with its
    interval (σ, the RMS of the reported sigmas, known to a few %: the interval is the RMS's), σ
    over the bound, the observability flags; with ``best``, the best estimate's RMS over the bound
    and the batch RMS over it (:func:`still_best`)."""
    seeds = [seed0 + s for s in range(sessions)]
    args = ([case] * sessions, seeds, [still_spec] * sessions, [estimators] * sessions, [best] * sessions)
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(jobs) as pool:
            per = list(pool.map(_still_session, *args, chunksize=4))
    else:
        per = [_still_session(*a) for a in zip(*args, strict=True)]
    return still_summary(case, per, estimators)


def still_summary(
    case: Case, per: list[dict[str, dict[str, np.ndarray]]], estimators: tuple[str, ...] = ("paper", "batch")
) -> dict[str, dict[str, np.ndarray]]:
    """:func:`run_case`'s figures from its sessions' results (:func:`_still_session`, any number)."""
    _, _, bound = _case_spec(case)
    sessions = len(per)
    res = {}
    for name in estimators:
        err, sig, seen = (np.array([p[name][k] for p in per]) for k in ("err", "sig", "obs"))
        rms = np.sqrt(np.mean(err**2, axis=0))
        s = np.sqrt(np.mean(sig**2, axis=0))
        lo, hi = rms_interval(rms, sessions)
        with np.errstate(divide="ignore", invalid="ignore"):  # an unobservable axis: its error is 0
            res[name] = {
                "rms_over_bound": rms / bound,
                "rms_lo": lo / bound,
                "rms_hi": hi / bound,
                "sigma_over_rms": s / rms,
                "sigma_rms_lo": s / hi,
                "sigma_rms_hi": s / lo,
                "sigma_over_bound": s / bound,
                "observable": seen.all(axis=0),
                "sessions": np.full(6, float(sessions)),
            }
        if name == "batch" and all("best" in p for p in per):  # the best estimate of the same records
            rms_best = np.sqrt(np.mean(np.array([p["best"]["err"] for p in per]) ** 2, axis=0))
            with np.errstate(divide="ignore", invalid="ignore"):
                res[name]["best_over_bound"] = rms_best / bound
                res[name]["rms_over_best"] = rms / rms_best
    return res


PAD_CASES = {  # scenario: (seconds since power-up the session starts, why)
    "pad-sway/white": (0.0, "pad-sway with white noise only (its Gauss–Markov wander off): the sway alone"),
    "pad-sway": (0.0, "0.5′ at 0.45 Hz and 0.3′ at 0.8 Hz, 8 m above the pivot, quiet's 5 µg / 0.01 °/h wander"),
    "gusty": (0.0, "sway modes plus gusts"),
    "wander": (0.0, "Gauss–Markov 20 µg / 0.2 °/h (120 s) and random walks 30 µg/√h, 0.8 °/h/√h"),
    "warm-up": (600.0, "powered cold: the countdown starts 600 s after power-up (T 30.9 → 33.2 °C)"),
    "pad-sway/2arcmin-20m": (0.0, "pad-sway's block on a 2′ sway at 0.3 Hz (peak), 20 m above the pivot"),
}


def scenario_wander(spec) -> WanderSpec:
    """A scenario block's true wander as a device profile's ``[noise]`` would state it
    (:class:`~sinsbench.core.allan.WanderSpec`): its Gauss–Markov bias instability and bias random walks."""
    n = spec.noise
    return WanderSpec(
        accel_bias_instability=n.accel_bias_instability,
        gyro_bias_instability=n.gyro_bias_instability,
        accel_bias_tau_s=n.accel_bias_tau or 600.0,
        gyro_bias_tau_s=n.gyro_bias_tau or 600.0,
        accel_rrw=n.accel_rrw,
        gyro_rrw=n.gyro_rrw,
    )


SPEC_SOURCES = ("scenario", "profile", "none")
"""Where the pad cases' batch fit takes its specified wander from: the scenario's truth (the
default: a block whose maker states its wander right), the shipped profile's ``[noise]`` (what a
session against this block is given: for pad-sway the same as its truth, for wander 4–20 × below
it), or none (the data alone)."""


def spec_config(spec, source: str = "scenario") -> BatchConfig:
    """The batch fit's configuration for a scenario's block: its LSBs and its specified wander
    (the floors of the fit's wander hypotheses, method.md §7) from ``source`` (:data:`SPEC_SOURCES`),
    as a session's ``make_estimator`` builds it."""
    if source not in SPEC_SOURCES:
        raise ValueError(f"unknown spec source {source!r} (one of {', '.join(SPEC_SOURCES)})")
    if source == "scenario":
        wander = scenario_wander(spec)
    elif source == "profile":
        from sinsbench.files.device_profile import load_profile

        wander = load_profile().noise.wander
    else:
        wander = WanderSpec()
    return BatchConfig(lsb=(spec.dv_lsb, spec.dth_lsb), **asdict(wander))


def true_hypothesis(spec, name: str) -> np.ndarray:
    """The batch filter's hypothesis row (:func:`~sinsbench.estimators.batch.walk_grid`) of the
    scenario's true wander: its random walks and Gauss–Markov biases; with a warm-up, both groups'
    thermal bias (the bias linear in the block's temperature with an unknown coefficient, the
    estimator's prior on it: the bound of an estimate that knows the shape but not the
    coefficient; it replaced Round 3's straight ramp of the accelerometer bias), their
    Gauss–Markov bias then counted as a walk of 2s²/τ; the last column the launcher's motion (1
    still: the gyro means; 0 swaying)."""
    from sinsbench.estimators.batch import (
        MODE_GAUSS_MARKOV,
        MODE_NONE,
        MODE_THERMAL,
        THERMAL_GYRO_SIGMA,
        THERMAL_VERTICAL_SIGMA,
    )

    n = spec.noise

    def gm(s: float, tau: float) -> list[float]:
        return [MODE_GAUSS_MARKOV, s * s, 1.0 / tau] if s else [MODE_NONE, 0.0, 0.0]

    f, g = gm(n.accel_bias_instability, n.accel_bias_tau), gm(n.gyro_bias_instability, n.gyro_bias_tau)
    qf, qg = n.accel_rrw**2, n.gyro_rrw**2
    if PAD_CASES[name][0] > 0.0:  # the warm-up
        f, g = [MODE_THERMAL, THERMAL_VERTICAL_SIGMA**2, 0.0], [MODE_THERMAL, THERMAL_GYRO_SIGMA**2, 0.0]
        qf += 2 * n.accel_bias_instability**2 / n.accel_bias_tau if n.accel_bias_instability else 0.0
        qg += 2 * n.gyro_bias_instability**2 / n.gyro_bias_tau if n.gyro_bias_instability else 0.0
    still = 0.0 if (spec.sway is not None and spec.sway.active) else 1.0  # the true launcher motion
    return np.array([qf, qg, *f, *g, still])


def pad_bound(spec, rec, rw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Cramér–Rao bound of an end-referred estimate under the scenario's own noise: the
    posterior sigma of the batch fit's model given the true white noise and the true wander
    (:func:`true_hypothesis`), body axes, accelerometers then gyros. With no wander it is N/√T_still.
    Also that filter's estimate at the end (the same order): the best estimate of these very
    records, what the batch estimator would find if it knew the noise (its error is the records'
    own draw of the noise)."""
    from sinsbench.estimators.batch import BatchEstimator, _Filter

    n = spec.noise
    est = BatchEstimator(spec.lab, spec.site, rec.dt, config=BatchConfig(lsb=(spec.dv_lsb, spec.dth_lsb)))
    est.align(rec.dv_raw, rec.dth_raw, rec.temperature_c)
    acc = est._acc
    assert acc is not None
    flt = _Filter(acc.C0, acc.w_t, acc.g, acc.cfg, acc.heading, np.array([rw]))
    blocks = acc.blocks + ([acc.tail] if acc.tail is not None else [])
    acc._run(flt, blocks, np.full(3, n.accel_vrw**2), np.full(3, n.gyro_arw**2))
    x_end, P_end = flt.end_estimates()
    return np.sqrt(np.diag(P_end[0])[3:9]), x_end[0, 3:9].copy()


def _pad_spec(name: str):
    from sinsbench.sim.scenarios import load_scenario

    spec = load_scenario(name.split("/")[0]).spec
    if name.endswith("/2arcmin-20m"):
        from sinsbench.sim.disturbances import SwayMode

        mode = SwayMode(np.array([0.6, 0.8, 0.0]), math.radians(2.0 / 60.0), 0.3, 0.7)
        spec = replace(spec, sway=replace(spec.sway, modes=(mode,), lever_arm_m=20.0))
    if name.endswith("/white"):
        spec = replace(spec, noise=replace(spec.noise, accel_bias_instability=0.0, gyro_bias_instability=0.0))
    return spec


def _pad_session(name: str, seed: int, spec_from: str = "scenario") -> dict[str, dict[str, np.ndarray]]:
    """One seeded record of a pad scenario: each estimator's error against the truth at the end,
    its sigma and observability, the bound, and the error of the best estimate of the same record
    (:func:`pad_bound`'s filter), all on the estimator's observable part. ``spec_from``: where the
    batch fit's specified wander comes from (:func:`spec_config`; ``none``: the data alone)."""
    spec = _pad_spec(name)
    rw = true_hypothesis(spec, name)
    cfg = spec_config(spec, spec_from)
    rec = simulate(spec, T_STILL, seed, start_s=PAD_CASES[name][0])
    C = rec.C_rest
    bound, best = pad_bound(spec, rec, rw)
    out: dict[str, dict[str, np.ndarray]] = {}
    for est_name in ("paper", "batch"):
        if est_name == "batch":
            e = estimate_batch(
                rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, config=cfg, temperature_c=rec.temperature_c
            )
        else:
            e = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site)
        obs = e.observable_corrections()
        ob = e.observability

        def part(f_b: np.ndarray, g_b: np.ndarray, ob=ob) -> np.ndarray:
            return np.r_[C.T @ ob.project_observable(C @ f_b, "f"), C.T @ ob.project_observable(C @ g_b, "g")]

        truth = part(rec.truth_end.f_b, rec.truth_end.g_b)
        out[est_name] = {
            "err": np.r_[obs.f_b, obs.g_b] - truth,
            "sig": np.r_[e.f_sigma_b, e.g_sigma_b],
            "obs": np.r_[e.f_observable_b, e.g_observable_b],
            "bound": bound,
            "best": part(best[:3], best[3:]) - truth,
        }
    return out


def run_pad_case(
    name: str, sessions: int, seed0: int, jobs: int = 1, spec_from: str = "scenario"
) -> dict[str, dict[str, np.ndarray]]:
    """A pad scenario (sway, wander, warm-up): RMS error of each estimator against the
    truth at the END of the still data (``SimRecord.truth_end``) over the bound of an estimate of
    that end value (:func:`pad_bound`), and σ over RMS. Beside them, paired on the same records:
    the RMS of the best estimate (the filter that knows the true noise) over the bound — how lucky
    the draw of these sessions was — and each estimator's RMS over the best one's, what the
    estimator itself adds, free of that luck (in 24 sessions an RMS is known to ±28 %, this ratio
    to a few %). ``jobs``: sessions simulated and fitted in that many processes; ``spec_from``: as
    :func:`_pad_session`."""
    seeds = [seed0 + s for s in range(sessions)]
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(jobs) as pool:
            per = list(pool.map(_pad_session, [name] * sessions, seeds, [spec_from] * sessions))
    else:
        per = [_pad_session(name, s, spec_from) for s in seeds]
    res = {}
    for est_name in ("paper", "batch"):
        keys = ("err", "sig", "obs", "bound", "best")
        err, sig, flags, bnd, best = (np.array([p[est_name][k] for p in per]) for k in keys)
        rms = np.sqrt(np.mean(err**2, axis=0))
        rms_best = np.sqrt(np.mean(best**2, axis=0))
        b = np.sqrt(np.mean(bnd**2, axis=0))
        res[est_name] = {
            "rms_over_bound": rms / b,
            "sigma_over_rms": np.sqrt(np.mean(sig**2, axis=0)) / rms,
            "sigma_over_bound": np.sqrt(np.mean(sig**2, axis=0)) / b,
            "best_over_bound": rms_best / b,
            "rms_over_best": np.divide(rms, rms_best, out=np.full(rms.shape, np.nan), where=rms_best > 0),
            "observable": flags.all(axis=0),
        }
    return res


PAD_HEAD = [
    "correction",
    "paper RMS/bound",
    "batch RMS/bound",
    "paper σ/RMS",
    "batch σ/RMS",
    "best RMS/bound",
    "batch RMS/best",
    "batch σ/bound",
]
"""The pad tables' columns: beside the four of the still cases, the best estimate's RMS over the
bound on the same records (the draw's luck), the batch RMS over the best one's (what the
estimator adds) and the batch σ over the bound (what σ/RMS tends to with many sessions)."""


STILL_HEAD = ["correction", "batch RMS/bound [68 %]", "batch σ/RMS [68 %]", "batch σ/bound", "goals met"]
"""The still tables' columns: the batch RMS/bound and σ/RMS each with the 68 % interval the draw
leaves it (:func:`rms_interval`), the σ over the bound (what RMS/bound tends to when σ is honest,
known to a few % from a few sessions), and whether each goal (RMS/bound ≤ 1.1, σ/RMS 0.9–1.1)
is met: ``yes`` (the value within), ``within the draw`` (the value outside but its interval
reaching the goal), ``no``; then, where computed, the best estimate's RMS over the bound (the
draw's luck) and the batch RMS over it (what the estimator adds), and the paper estimator's
RMS/bound and σ/RMS where it ran."""

RMS_GOAL, SIGMA_GOAL = 1.1, (0.9, 1.1)
"""The still cases' goals: RMS/bound at most 1.1, σ/RMS within 0.9–1.1."""


def _met(value: float, lo: float, hi: float, goal_lo: float, goal_hi: float) -> str:
    if goal_lo <= value <= goal_hi:
        return "yes"
    return "within the draw" if hi >= goal_lo and lo <= goal_hi else "no"


def _still_rows(res: dict[str, dict[str, np.ndarray]]) -> list[list[str]]:
    """The rows of a still case's table (:data:`STILL_HEAD`, the paper's two columns after it
    where it ran)."""
    b, paper = res["batch"], res.get("paper")
    n = int(b["sessions"][0])
    rows = []
    for i, name in enumerate(NAMES):
        if not b["observable"][i] or (paper is not None and not paper["observable"][i]):
            extra = (2 if paper is not None else 0) + (2 if "best_over_bound" in b else 0)
            rows.append([name, "not observable", "", "", "", *[""] * extra])
            continue
        r, q = b["rms_over_bound"][i], b["sigma_over_rms"][i]
        rl, rh, ql, qh = b["rms_lo"][i], b["rms_hi"][i], b["sigma_rms_lo"][i], b["sigma_rms_hi"][i]
        met = (_met(r, rl, rh, 0.0, RMS_GOAL), _met(q, ql, qh, *SIGMA_GOAL))
        rows.append(
            [
                name,
                f"{r:.2f} [{rl:.2f}–{rh:.2f}]",
                f"{q:.2f} [{ql:.2f}–{qh:.2f}]",
                f"{b['sigma_over_bound'][i]:.3f}",
                "both" if met == ("yes", "yes") else f"RMS {met[0]}, σ {met[1]}",
            ]
            + ([f"{b['best_over_bound'][i]:.2f}", f"{b['rms_over_best'][i]:.3f}"] if "best_over_bound" in b else [])
            + ([f"{paper['rms_over_bound'][i]:.2f}", f"{paper['sigma_over_rms'][i]:.2f}"] if paper is not None else [])
        )
    del n
    return rows


def _rows(res: dict[str, dict[str, np.ndarray]]) -> list[list[str]]:
    pad = "best_over_bound" in res["batch"]
    rows = []
    for i, n in enumerate(NAMES):
        if not (res["paper"]["observable"][i] and res["batch"]["observable"][i]):
            rows.append([n, "not observable", "", "", ""] + (["", "", ""] if pad else [""]))
            continue
        rows.append(
            [
                n,
                f"{res['paper']['rms_over_bound'][i]:.2f}",
                f"{res['batch']['rms_over_bound'][i]:.2f}",
                f"{res['paper']['sigma_over_rms'][i]:.2f}",
                f"{res['batch']['sigma_over_rms'][i]:.2f}",
            ]
            + (
                [
                    f"{res['batch']['best_over_bound'][i]:.2f}",
                    f"{res['batch']['rms_over_best'][i]:.3f}",
                    f"{res['batch']['sigma_over_bound'][i]:.2f}",
                ]
                if pad
                else [f"{res['batch']['sigma_over_bound'][i]:.2f}"]
            )
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=200)
    ap.add_argument("--plot", action="store_true", help="write docs/img/accuracy.png (needs the plots extra)")
    ap.add_argument("--pad-sessions", type=int, default=100, help="sessions per pad scenario (0: none)")
    ap.add_argument("--pad", nargs="*", help="only these pad scenarios")
    ap.add_argument("--no-still", action="store_true", help="skip the still cases")
    ap.add_argument("--jobs", type=int, default=1, help="sessions run in this many processes")
    ap.add_argument(
        "--still-spec",
        choices=STILL_SPECS,
        default="block",
        help="still cases: the batch fit told the block's own wander (default: none, stated) or nothing of it",
    )
    ap.add_argument("--batch-only", action="store_true", help="still cases: the batch estimator alone")
    ap.add_argument(
        "--best", action="store_true", help="still cases: the best estimate of the same records too (the draw's luck)"
    )
    ap.add_argument(
        "--no-spec", action="store_true", help="pad cases: the batch fit without the block's specified wander"
    )
    ap.add_argument(
        "--spec-from",
        choices=SPEC_SOURCES,
        default="scenario",
        help="pad cases: the batch fit's specified wander from the scenario's truth (default), the shipped "
        "profile's [noise] (a session's), or none (as --no-spec)",
    )
    ap.add_argument(
        "--pad-seed-offset",
        type=int,
        default=0,
        help="pad cases: seeds from 90000 + 1000·k + this (k the scenario's index); 100000 gives seeds no round before "
        "the final one used",
    )
    ap.add_argument(
        "--seed-offset",
        type=int,
        default=0,
        help="still cases: seeds from 10000·(k + 1) + this (k the case's index); 1000000 gives a second draw of "
        "every case that shares no seed with any table's",
    )
    ap.add_argument("--plans", action="store_true", help="the multi-pose plans instead (bench/plans.py)")
    ap.add_argument(
        "--grades", nargs="*", help="still cases of these grades only (names of GRADES; 'bound': the BOUND_GRADES grid)"
    )
    args = ap.parse_args(argv)
    if args.plans:  # pose plans: 1, 2 and 6 poses against the plan's own bound (bench/plans.py)
        from .plans import plan_main

        print(f"machine: {machine()}")
        return plan_main(args.sessions, args.plot)
    t0 = time.time()
    print(f"machine: {machine()}")
    print(f"{args.sessions} seeded sessions per case; T_still = {T_STILL:g} s (60 s alignment + 3 × 60 s)\n")
    all_res = {}
    ci = 1.96 / math.sqrt(2 * args.sessions)  # relative 95 % half-width of an RMS from n normal errors
    if not args.no_still:
        print(f"An RMS from {args.sessions} sessions is known to ±{100 * ci:.0f} % (95 %).\n")
    cases = every = CASES + BOUND_CASES  # each case's seeds by its place in the whole list
    if args.grades:
        bad = [g for g in args.grades if g != "bound" and g not in GRADES]
        if bad:
            ap.error(f"unknown grade {bad[0]!r}: one of {', '.join(['bound', *GRADES])}")
        cases = [c for c in cases if c.grade in args.grades or ("bound" in args.grades and c.grade in BOUND_GRADES)]
    estimators = ("batch",) if args.batch_only else ("paper", "batch")
    if not args.no_still:
        told = "the block's own, stated" if args.still_spec == "block" else "none"
        print(f"The batch fit's wander spec: {told}.\n")
    head = STILL_HEAD + (["best RMS/bound", "batch RMS/best"] if args.best else [])
    head += [] if args.batch_only else ["paper RMS/bound", "paper σ/RMS"]
    for case in [] if args.no_still else cases:
        seed0 = 10_000 * (every.index(case) + 1) + args.seed_offset
        res = run_case(case, args.sessions, seed0, args.jobs, args.still_spec, estimators, args.best)
        all_res[case.name] = res
        print(f"### {case.name} (seeds {seed0}–{seed0 + args.sessions - 1})\n")
        print(table(head, _still_rows(res)))
        print(flush=True)
    pad = {}
    if args.pad_sessions:
        print(f"## Real pads: {args.pad_sessions} seeded sessions per scenario, against the truth at the end\n")
        ci_pad = 1.96 / math.sqrt(2 * args.pad_sessions)
        spec_from = "none" if args.no_spec else args.spec_from
        print(f"An RMS from {args.pad_sessions} sessions is known to ±{100 * ci_pad:.0f} % (95 %).")
        said = f"the {spec_from}'s" if spec_from != "none" else "none (the data alone)"
        print(f"The batch fit's specified wander: {said}.\n")
        for k, name in enumerate(PAD_CASES):
            if args.pad and name not in args.pad:
                continue
            seed0 = 90_000 + 1000 * k + args.pad_seed_offset
            res = run_pad_case(name, args.pad_sessions, seed0, args.jobs, spec_from)
            pad[name] = res
            print(f"### {name}: {PAD_CASES[name][1]} (seeds {seed0}–{seed0 + args.pad_sessions - 1})\n")
            print(table(PAD_HEAD, _rows(res)))
            print()
    print(f"({time.time() - t0:.0f} s)")
    plt = pyplot() if args.plot else None
    if plt is not None:
        fig, ax = plt.subplots(figsize=(10, 4.5))
        labels, paper, batch = [], [], []
        for cname, res in all_res.items():
            for i, n in enumerate(NAMES):
                if "paper" in res and res["batch"]["observable"][i] and res["paper"]["observable"][i]:
                    parts = cname.split(", ")
                    labels.append(
                        f"{n}\n{parts[0].split(' ')[0]}\n{parts[1]} {parts[3]}"
                        + ("\ngyrocompass" if "gyrocompass" in cname else "")
                    )
                    paper.append(res["paper"]["rms_over_bound"][i])
                    batch.append(res["batch"]["rms_over_bound"][i])
        x = np.arange(len(labels))
        ax.bar(x - 0.2, paper, 0.4, label="paper (chained stages)")
        ax.bar(x + 0.2, batch, 0.4, label="batch (all still data)")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.axhline(1.1, color="k", lw=0.8, ls="--")
        ax.set_ylabel("RMS error / Cramér–Rao bound")
        ax.set_xticks(x, labels, fontsize=6, rotation=90)
        ax.legend()
        fig.tight_layout()
        fig.savefig(pyplot.__globals__["DOCS_IMG"] / "accuracy.png", dpi=110)
        print("wrote docs/img/accuracy.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
