"""The block's history as a prior: seeded blocks, each over a few sessions (power-ups) of one lab
set, their estimates kept in a history and the last session run with what the history knows.

    python -m bench.history_prior [--blocks 24] [--sessions 4]
        [--case wander quiet gyrocompass short power] [--first-block 0] [--per-block]
        [--wander 0.03 0.05] [--widen posterior] [--at-spec 0.5]
        [--histories 2000]

* ``wander``: a block whose gyro bias wanders 3–5 × the profile's spec (Gauss–Markov 0.03–0.05 °/h,
  τ 300 s; the spec 0.01 °/h, τ 600 s), quiet's site and drift, ARW 0.005 °/√h, turn-on 0.02 °/h.
  Per session index: the share of blocks whose review warns of a wander beyond the spec (the
  history's test over the sessions before it and this one) at α = 0.01 and 0.05, and the gyro
  σ/RMS and worst |z| of that session's estimate, run with the profile's spec or, from the
  fourth, the history's widened one (``--widen``: the fleet mixture's mean, as the code does, its
  prior's share at the spec ``--at-spec``, or the point estimate); the review's test's mean
  χ²/dof, the power the χ² would have were its statistic that ratio times a χ²_ν (the
  Neyman–Pearson bound of ``power``'s Gaussian model, at that variance ratio), and the mixture's
  median probability beyond the spec.
* ``quiet``: the same on blocks wandering at the spec (0.01 °/h): the false-warning rate.
* ``gyrocompass``: a block of the same grade wandering at its spec, three surveyed sessions in
  its history, the fourth gyrocompassed at 45° latitude with the history's gyro prior: the
  azimuth σ and its error/σ, and the north, up and east gyro corrections' σ/RMS (the east is
  written too, with the 1σ the history knows it to).
* ``short``: a block of that grade (its gyros wandering ``--short-wander`` °/h, the spec's by
  default) with ``--sessions`` 3 × 60 s sessions in its history, its next power-up met by 3 × 60 s
  of data alone, by 30 s alone and by 30 s on the history's prior (``--prior history``), and by
  30 s on the prior when its biases jumped (:data:`JUMP_G`, :data:`JUMP_F`): per correction the
  RMS against the paper estimator's on the same 3 × 60 s records (the issue's yardstick) and the
  batch fit's, σ/RMS, and how often each group's prior was dropped; ``--per-block`` adds per block
  the accelerometer floor the fits were handed, the history's accelerometer test and mixture,
  and the f_up error and σ (``--first-block``: a subset by its seeds).
* ``power``: the review's χ² on ``--histories`` synthetic histories per cell (no fit: each
  session at its true σ) of 4–6 sessions at 1, 3 and 5 × the spec, against the fleet mixture's
  Bayes factor at the same false-warning rate and the Neyman–Pearson bound.

Every σ/RMS and share carries its 68 % interval.
The truth is the simulator's at the end of each record (``truth_end``). The history is the
real :class:`~sinsbench.history.entry.SessionEntry` values a store keeps, a day apart."""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import asdict, replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GyroPrior
from sinsbench.core.allan import WanderSpec
from sinsbench.core.countdown import Countdown
from sinsbench.core.review_limits import HistoryLimits, ReviewLimits
from sinsbench.core.units import DEG, DEG_PER_H, DEG_PER_SQRT_H
from sinsbench.estimators.base import Estimate, run_on_record
from sinsbench.estimators.batch import BatchConfig, BatchEstimator
from sinsbench.estimators.batch.config import AccelPrior
from sinsbench.estimators.paper import estimate_paper
from sinsbench.history.check import check_block
from sinsbench.history.entry import Correction, SessionEntry
from sinsbench.history.hook import estimate_corrections
from sinsbench.history.wander import (
    AxisSeries,
    BlockPrior,
    block_prior,
    group_scatter,
    pooled_chi2,
    wander_posterior,
    widened,
)
from sinsbench.sim.physics import BlockSpec, SimRecord, simulate
from sinsbench.sim.scenarios import load_scenario

from .common import table

SPEC = WanderSpec(
    accel_bias_instability=5e-6 * 9.80665,
    accel_bias_tau_s=600.0,
    gyro_bias_instability=0.01 * DEG_PER_H,
    gyro_bias_tau_s=600.0,
)
"""The profile's specified wander (the shipped SINS-R1's)."""
LIMITS = HistoryLimits(accel_turn_on=10e-6 * 9.80665, gyro_turn_on=0.02 * DEG_PER_H)
"""The profile's ``[history]`` for this grade: turn-on repeatability 10 µg, 0.02 °/h."""
T_ALIGN, T_STILL = 60.0, 240.0
SHORT_ALIGN, SHORT_STILL, SHORT_MARK_S = 12.0, 30.0, 6.0
"""The short countdown: 12 s of alignment and one 18 s stage (marks every 6 s), 30 s of still data."""
JUMP_G, JUMP_F = 0.3 * DEG_PER_H, 100e-6 * 9.80665
"""The bias jump of the ``short`` case's disagreeing block, per gyro axis and on every accelerometer."""
DAY = 86400.0
T0 = 1.8e9  # the first session, UNIX s


def ratio_cell(ratio: float, n: int) -> str:
    """σ/RMS from ``n`` samples with its 68 % interval: the mean square of ``n`` normal errors
    scatters as χ²_n / n, so the true ratio lies in ratio · √(χ²_n(0.16, 0.84) / n)."""
    from scipy.stats import chi2

    lo, hi = (ratio * math.sqrt(float(chi2.ppf(q, n)) / n) for q in (0.16, 0.84))
    return f"{ratio:.2f} ({lo:.2f}–{hi:.2f})"


def share_cell(k: float, n: int) -> str:
    """``k`` of ``n`` as a share with its 68 % Clopper–Pearson interval."""
    from scipy.stats import beta

    lo = float(beta.ppf(0.16, k, n - k + 1)) if k > 0 else 0.0
    hi = float(beta.ppf(0.84, k + 1, n - k)) if k < n else 1.0
    return f"{k / n:.2f} ({lo:.2f}–{hi:.2f})"


def block_spec(wander_deg_h: float, latitude_deg: float | None = None) -> BlockSpec:
    """quiet's block of the grade above with a gyro Gauss–Markov bias of ``wander_deg_h`` (τ 300 s)."""
    spec = load_scenario("quiet").spec
    noise = replace(
        spec.noise,
        gyro_arw=0.005 * DEG_PER_SQRT_H,
        gyro_bias_instability=wander_deg_h * DEG_PER_H,
        gyro_bias_tau=300.0,
        gyro_turn_on=LIMITS.gyro_turn_on,
        accel_turn_on=LIMITS.accel_turn_on,
        accel_bias_instability=SPEC.accel_bias_instability,
        accel_bias_tau=600.0,
    )
    site = spec.site
    if latitude_deg is not None:
        site = replace(site, latitude_rad=math.radians(latitude_deg))
    return replace(spec, noise=noise, site=site)


def run_session(
    spec: BlockSpec,
    seed: int,
    wander: WanderSpec,
    gyro_prior: GyroPrior | None = None,
    surveyed: bool = True,
    seconds: float = T_STILL,
    accel_prior: AccelPrior | None = None,
    prior_check: bool = False,
    align_s: float = T_ALIGN,
) -> tuple[Estimate, SimRecord]:
    """One power-up's estimate over ``seconds`` of still data (the batch fit as a session builds it;
    ``surveyed`` False: the site without its azimuth, gyrocompassing) and its record (the truth at
    its end, its attitude)."""
    rec = simulate(spec, seconds, seed)
    cfg = BatchConfig(
        lsb=(spec.dv_lsb, spec.dth_lsb),
        **asdict(wander),
        gyro_prior=gyro_prior,
        accel_prior=accel_prior,
        prior_check=prior_check,
    )
    site = spec.site if surveyed else spec.site.with_azimuth(None)
    countdown = None if seconds == T_STILL else Countdown(1, seconds - align_s, SHORT_MARK_S)  # else 3 × 60 s
    est = run_on_record(BatchEstimator(spec.lab, site, rec.dt, countdown, config=cfg), rec.dv_raw, rec.dth_raw, align_s)
    return est, rec


def entry(est: Estimate, k: int, serial: str) -> SessionEntry:
    """The session as the history keeps it (a GO, a day after the one before)."""
    corr: tuple[Correction, ...] = tuple(estimate_corrections(est))
    t = T0 + k * DAY
    return SessionEntry(
        f"{serial}-{k}",
        serial,
        time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t)),
        t,
        "written",
        identity={"coefficient_crc": 1},
        review_go=True,
        corrections=corr,
    )


def wander_case(
    blocks: int,
    sessions: int,
    lo: float = 0.03,
    hi: float = 0.05,
    seed0: int = 70000,
    widen: str = "posterior",
    limits: HistoryLimits = LIMITS,
) -> list[list[str]]:
    """Per session index over ``blocks`` blocks wandering ``lo``–``hi`` °/h (τ 300 s): the share
    warned at α = 0.01 and at α = 0.05, the gyro σ/RMS and worst |z|, and the median wander the
    next session was fitted with (°/h). ``widen``: ``posterior`` (the fleet mixture's mean the code
    uses) or ``point`` (the Paule–Mandel point estimate it replaced)."""
    from scipy.stats import chi2

    alphas = (0.01, 0.05)
    warned = np.zeros((sessions, len(alphas)))
    z: list[list[np.ndarray]] = [[] for _ in range(sessions)]
    fitted: list[list[float]] = [[] for _ in range(sessions)]
    birge2: list[list[float]] = [[] for _ in range(sessions)]  # χ²/dof of the review's test
    beyond: list[list[float]] = [[] for _ in range(sessions)]  # the mixture's P(beyond the spec)
    dofs = [0] * sessions
    for b in range(blocks):
        wander = lo + (hi - lo) * (b % 5) / 4
        spec = block_spec(wander)
        past: list[SessionEntry] = []
        for k in range(sessions):
            now = T0 + k * DAY
            prior = block_prior(past, now, SPEC, limits)
            w = prior.wander
            if widen == "point":
                w = widened(
                    SPEC,
                    [
                        replace(sc, expected=sc.measured, expected_beyond=sc.measured, p_beyond=1.0)
                        for sc in prior.scatter
                    ],
                )
            fitted[k].append(w.gyro_bias_instability / DEG_PER_H)
            est, rec = run_session(spec, seed0 + 100 * b + k, w)
            new = estimate_corrections(est)
            for j, a in enumerate(alphas):
                lim = replace(limits, wander_alpha=a)
                found = check_block(past, new, now, 1, lim, ReviewLimits(), SPEC)
                warned[k, j] += any(sc.kind == "g_b" for sc in found.wander)
            z[k].append((est.corrections.g_b - rec.truth_end.g_b) / est.g_sigma_b)
            past.append(entry(est, k, f"W{b}"))
            if k >= limits.min_sessions:
                sc = group_scatter(past, "g_b", SPEC.gyro_bias_instability, limits.gyro_turn_on, 0.05, limits.at_spec)
                assert sc is not None
                birge2[k].append(sc.chi2 / sc.dof)
                beyond[k].append(sc.p_beyond)
                dofs[k] = sc.dof
    rows = []
    for k in range(sessions):
        zk = np.array(z[k])
        lam = float(np.mean(birge2[k])) if birge2[k] else math.nan
        bound = float(chi2.sf(chi2.ppf(0.95, dofs[k]) / lam, dofs[k])) if dofs[k] else math.nan
        rows.append([
            str(k + 1), *(share_cell(warned[k, j], blocks) for j in range(len(alphas))),
            ratio_cell(1 / math.sqrt(float(np.mean(zk**2))), zk.size), f"{float(np.max(np.abs(zk))):.1f}",
            f"{float(np.median(fitted[k])):.3f}", f"{lam:.2f}", f"{bound:.2f}",
            f"{float(np.median(beyond[k])):.2f}" if beyond[k] else "—",
        ])  # fmt: skip
    return rows


def synthetic_axes(
    rng: np.random.Generator, n: int, factor: float, sigma: float = 0.02 * DEG_PER_H
) -> list[AxisSeries]:
    """Three gyro axes over ``n`` power-ups a day apart, as the history keeps them: per power-up
    the turn-on and a wander of ``factor`` × the spec drawn afresh, and each session's error at
    its stated 1σ ``sigma`` (rad/s)."""
    scatter = math.hypot(LIMITS.gyro_turn_on, factor * SPEC.gyro_bias_instability, sigma)
    t = T0 + DAY * np.arange(n)
    return [AxisSeries(t, rng.normal(0.0, scatter, n), np.full(n, sigma)) for _ in range(3)]


def power_case(histories: int, alpha: float = 0.05, limits: HistoryLimits = LIMITS) -> list[list[str]]:
    """The review's χ² test against the information in synthetic histories (:func:`synthetic_axes`,
    each session at its true σ): per number of sessions and wander factor, the share warned by
    the χ² at ``alpha``, by the fleet mixture's Bayes factor with its threshold set on the
    blocks at their spec to the same false-warning rate, and the Neyman–Pearson bound (the
    likelihood-ratio test of the spec against that factor, the most powerful at ``alpha``: with
    every σ equal it is the χ² itself, so its power is P(χ²_ν > χ²_ν(1 − α) · V₀ / V₁))."""
    from scipy.stats import chi2

    spec, on, sig = SPEC.gyro_bias_instability, limits.gyro_turn_on, 0.02 * DEG_PER_H
    rows = []
    for n in (4, 5, 6):
        stats: dict[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        for factor in (1.0, 3.0, 5.0):
            rng = np.random.default_rng(int(1000 * n + factor))
            q, bf = [], []
            for _ in range(histories):
                axes = synthetic_axes(rng, n, factor, sig)
                q.append(pooled_chi2(axes, on**2 + spec**2)[0])
                bf.append(wander_posterior(axes, on**2, spec, limits.at_spec).bayes)
            stats[factor] = (np.array(q), np.array(bf))
        dof = 3 * (n - 1)
        thr_q = float(chi2.ppf(1.0 - alpha, dof))
        thr_bf = float(np.quantile(stats[1.0][1], 1.0 - alpha))
        v0 = sig**2 + on**2 + spec**2
        for factor, (q, bf) in stats.items():
            lam = (sig**2 + on**2 + (factor * spec) ** 2) / v0
            rows.append([
                str(n), f"{factor:g} ×", str(dof), share_cell(float(np.sum(q > thr_q)), histories),
                share_cell(float(np.sum(bf > thr_bf)), histories), f"{float(chi2.sf(thr_q / lam, dof)):.2f}",
                f"{lam:.2f}",
            ])  # fmt: skip
    return rows


def gyrocompass_case(blocks: int, limits: HistoryLimits = LIMITS) -> list[list[str]]:
    zs, az_s, az_z = [], [], []
    for b in range(blocks):
        surveyed = block_spec(0.01, 45.0)
        past = []
        for k in range(3):
            est, _ = run_session(surveyed, 80000 + 100 * b + k, SPEC)
            past.append(entry(est, k, f"G{b}"))
        prior = block_prior(past, T0 + 3 * DAY, SPEC, limits)
        est, rec = run_session(surveyed, 80000 + 100 * b + 3, prior.wander, prior.gyro, surveyed=False)
        al = est.alignment
        true_az = surveyed.site.azimuth_rad
        assert true_az is not None
        err = (al.azimuth_rad - true_az + math.pi) % (2 * math.pi) - math.pi
        az_s.append(al.azimuth_sigma_rad)
        az_z.append(err / al.azimuth_sigma_rad)
        north_b, up_b = rec.C_rest[1], rec.C_rest[2]  # the true north and up in body axes (C_rest: body → ENU)
        e = est.corrections.g_b - rec.truth_end.g_b
        P = np.diag(est.g_sigma_b**2) if est.covariance is None else np.asarray(est.covariance)[3:, 3:]
        east_b = rec.C_rest[0]
        zs.append([float(u @ e) / math.sqrt(float(u @ P @ u)) for u in (north_b, up_b, east_b)])
    z = np.array(zs)
    return [
        [
            f"{np.max(az_s) / DEG:.3f}",
            ratio_cell(1 / math.sqrt(float(np.mean(np.square(az_z)))), blocks),
            *(ratio_cell(1 / math.sqrt(float(np.mean(z[:, j] ** 2))), blocks) for j in range(3)),
            f"{float(np.max(np.abs(z[:, :2]))):.1f}",
        ]
    ]


def _z_rows(est: Estimate, rec: SimRecord) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The errors and 1σ of f_up (along the true up) and the three gyros, SI: shapes (4,), (4,)
    (an estimate without a covariance, the paper's, gives its per-axis σ of the up)."""
    up = rec.C_rest[2]
    e = np.r_[up @ (est.corrections.f_b - rec.truth_end.f_b), est.corrections.g_b - rec.truth_end.g_b]
    if est.covariance is None:
        s_up = math.sqrt(float((up**2) @ est.f_sigma_b**2))
    else:
        s_up = math.sqrt(float(up @ np.asarray(est.covariance)[:3, :3] @ up))
    s = np.r_[s_up, est.g_sigma_b]
    return e, s


def jumped(spec: BlockSpec) -> BlockSpec:
    """The block with its biases jumped by :data:`JUMP_G` per gyro and :data:`JUMP_F` per accelerometer."""
    t = spec.true
    acc = replace(t.accel, bias=t.accel.bias + JUMP_F)
    gyr = replace(t.gyro, bias=t.gyro.bias + JUMP_G)
    return replace(spec, true=replace(t, accel=acc, gyro=gyr))


def block_row(b: int, prior: BlockPrior, runs: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]) -> list[str]:
    """One block of ``short`` as ``--per-block`` prints it: the accelerometer floor its fits were
    handed (µg, τ s), the history's accelerometer test (verdict, χ²/dof, the fleet mixture's Bayes
    factor and P(beyond), the wander it expects, µg), the prior's f_up 1σ (µg), and the f_up error
    and 1σ (µg) of the batch fit's 3 × 60 s and of 30 s on the prior (``runs``: errors, sigmas)."""
    sc = next((s for s in prior.scatter if s.kind == "f_b"), None)
    w = prior.wander
    ug = 9.80665e-6
    test = ["—"] * 5
    if sc is not None:
        at = LIMITS.at_spec
        bayes = sc.p_beyond / (1.0 - sc.p_beyond) * at / (1.0 - at) if sc.p_beyond < 1.0 else math.inf
        test = [
            "beyond" if sc.beyond else "within", f"{sc.chi2:.2f}/{sc.dof}", f"{bayes:.2f}",
            f"{sc.p_beyond:.2f}", f"{sc.expected / ug:.1f}",
        ]  # fmt: skip
    prior_up = f"{prior.accel.sigma_b[0] / ug:.1f}" if prior.accel is not None else "—"
    cells = [f"{runs[k][i][0] / ug:.2f}" for k in ("long", "short") for i in (0, 1)]
    return [str(b), f"{w.accel_bias_instability / ug:.1f} @ {w.accel_bias_tau_s:.0f}", *test, prior_up, *cells]


def short_case(
    blocks: int,
    sessions: int,
    wander_deg_h: float = 0.01,
    limits: HistoryLimits = LIMITS,
    first: int = 0,
    per_block: list[list[str]] | None = None,
) -> tuple[list[list[str]], list[list[str]]]:
    """Per block ``sessions`` 3 × 60 s sessions in the history (its gyros wandering
    ``wander_deg_h``, τ 300 s; the spec's 0.01 °/h by default); then the same
    power-up's truth met by a 3 × 60 s data-alone session, a 30 s one alone, a 30 s one on the
    history's prior, and 30 s on the prior of the block whose biases jumped. Returns the table
    per correction (the prior's RMS and σ/RMS over the sessions that kept it) and the fallback's.
    Blocks ``first`` to ``first + blocks − 1`` (their seeds); ``per_block``: a list to append
    :func:`block_row` to (f_up, with the up along body X)."""
    unit = np.array([9.80665e-6, DEG_PER_H, DEG_PER_H, DEG_PER_H])
    err: dict[str, list[NDArray[np.float64]]] = {"long": [], "paper": [], "short": [], "alone": [], "jump": []}
    sig: dict[str, list[NDArray[np.float64]]] = {k: [] for k in err}
    kept: list[NDArray[np.bool_]] = []
    drops = {"short": np.zeros(2), "jump": np.zeros(2)}
    for b in range(first, first + blocks):
        spec = block_spec(wander_deg_h)
        past = [entry(run_session(spec, 90000 + 100 * b + k, SPEC)[0], k, f"S{b}") for k in range(sessions)]
        prior = block_prior(past, T0 + sessions * DAY, SPEC, limits)
        seed = 90000 + 100 * b + sessions
        w, g, f = prior.wander, prior.gyro, prior.accel
        runs = {
            "long": run_session(spec, seed, w),
            "alone": run_session(spec, seed, w, seconds=SHORT_STILL, align_s=SHORT_ALIGN),
            "short": run_session(spec, seed, w, g, True, SHORT_STILL, f, True, SHORT_ALIGN),
            "jump": run_session(jumped(spec), seed, w, g, True, SHORT_STILL, f, True, SHORT_ALIGN),
        }
        rec = runs["long"][1]  # the paper's estimator on the same 3 × 60 s record: the yardstick
        runs["paper"] = (estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, T_ALIGN), rec)
        for k, (est, rec) in runs.items():
            e, s = _z_rows(est, rec)
            err[k].append(e)
            sig[k].append(s)
            if k in drops:
                dropped = list(est.history_prior["dropped"]) if est.history_prior is not None else ["f_b", "g_b"]
                d = np.array(["f_b" in dropped, "g_b" in dropped])
                drops[k] += d
                if k == "short":
                    kept.append(~d[[0, 1, 1, 1]])
        if per_block is not None:
            per_block.append(block_row(b, prior, {k: (err[k][-1], sig[k][-1]) for k in ("long", "short")}))
    K = np.array(kept)
    E = {k: np.array(v) for k, v in err.items()}
    S = {k: np.array(v) for k, v in sig.items()}
    rows = []
    for j, c in enumerate(["f_up (µg)", "g_x up (°/h)", "g_y (°/h)", "g_z (°/h)"]):
        m = K[:, j]
        r = {k: math.sqrt(float(np.mean(E[k][:, j] ** 2))) for k in E}
        r_kept = math.sqrt(float(np.mean(E["short"][m, j] ** 2)))
        h_kept = math.sqrt(float(np.mean(S["short"][m, j] ** 2))) / r_kept
        h_long, h_paper, h_jump = (math.sqrt(float(np.mean(S[k][:, j] ** 2))) / r[k] for k in ("long", "paper", "jump"))
        rows.append([
            c, f"{r['paper'] / unit[j]:.4g}", f"{r['long'] / unit[j]:.4g}", f"{r['alone'] / unit[j]:.4g}",
            f"{r_kept / unit[j]:.4g}", f"{r_kept / r['paper']:.2f}", f"{r_kept / r['long']:.2f}",
            ratio_cell(h_kept, int(m.sum())), ratio_cell(h_paper, blocks), ratio_cell(h_long, blocks),
            f"{r['short'] / unit[j]:.4g}", ratio_cell(h_jump, blocks),
        ])  # fmt: skip
    fall = [[g, *(f"{drops[k][i] / blocks:.2f}" for k in ("short", "jump"))] for i, g in enumerate(("f_b", "g_b"))]
    return rows, fall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=24)
    ap.add_argument("--sessions", type=int, default=4)
    ap.add_argument(
        "--case",
        nargs="+",
        default=["wander", "quiet", "gyrocompass", "short"],
        choices=("wander", "quiet", "gyrocompass", "short", "power"),
    )
    ap.add_argument(
        "--widen",
        default="posterior",
        choices=("posterior", "point"),
        help="the wander a session is fitted with: the fleet mixture's mean (the code's) or the point estimate",
    )
    ap.add_argument(
        "--wander",
        type=float,
        nargs=2,
        default=(0.03, 0.05),
        metavar=("LO", "HI"),
        help="the wander case's gyro wander range, °/h (τ 300 s), spread over the blocks",
    )
    ap.add_argument("--short-wander", type=float, default=0.01, help="the short case's gyro wander, °/h (τ 300 s)")
    ap.add_argument(
        "--at-spec", type=float, default=LIMITS.at_spec, help="the fleet prior's share of blocks at their wander spec"
    )
    ap.add_argument("--first-block", type=int, default=0, help="the short case's first block (its seeds)")
    ap.add_argument("--per-block", action="store_true", help="the short case's f_up per block")
    ap.add_argument("--histories", type=int, default=2000, help="synthetic histories per cell of --case power")
    a = ap.parse_args()
    lim = replace(LIMITS, at_spec=a.at_spec)
    t = time.process_time()
    head = ["session", "warned α 0.01", "warned α 0.05", "g σ/RMS", "worst |z|", "wander fitted (°/h)",
            "mean χ²/dof", "Gaussian power at it", "P(beyond) median"]  # fmt: skip
    if "wander" in a.case:
        lo, hi = a.wander
        print(f"gyro wander {lo:g}–{hi:g} °/h, {a.blocks} blocks × {a.sessions} sessions, widened by its {a.widen}")
        print(table(head, wander_case(a.blocks, a.sessions, lo, hi, widen=a.widen, limits=lim)))
    if "quiet" in a.case:
        print(f"gyro wander at the spec, {a.blocks} blocks × {a.sessions} sessions, widened by its {a.widen}")
        print(table(head, wander_case(a.blocks, a.sessions, 0.01, 0.01, 75000, a.widen, lim)))
    if "power" in a.case:
        print(f"the χ² test against the information: {a.histories} synthetic histories per cell, α 0.05")
        head = ["sessions", "wander", "dof", "warned χ²", "warned Bayes factor", "Neyman–Pearson bound", "V₁/V₀"]
        print(table(head, power_case(a.histories, limits=lim)))
    if "gyrocompass" in a.case:
        print(f"gyrocompassing at 45° on three surveyed sessions' history, {a.blocks} blocks")
        head = ["az σ max (°)", "az σ/RMS", "north σ/RMS", "up σ/RMS", "east σ/RMS", "worst |z| N, U"]
        print(table(head, gyrocompass_case(a.blocks, lim)))
    if "short" in a.case:
        print(
            f"a 30 s countdown on {a.sessions} sessions' history against 3 × 60 s of data alone, {a.blocks} blocks, "
            f"gyro wander {a.short_wander:g} °/h"
        )
        head = ["correction", "RMS paper 3×60 s", "RMS batch 3×60 s", "RMS 30 s alone", "RMS 30 s prior kept",
                "ratio to paper", "ratio to batch", "σ/RMS", "σ/RMS paper", "σ/RMS batch 3×60 s", "RMS 30 s all",
                "σ/RMS jumped"]  # fmt: skip
        each: list[list[str]] | None = [] if a.per_block else None
        rows, fall = short_case(a.blocks, a.sessions, a.short_wander, lim, a.first_block, each)
        if each is not None:
            head_b = ["block", "f floor (µg @ τ s)", "f test", "χ²/dof", "Bayes factor", "P(beyond)",
                      "wander expected (µg)", "prior f_up σ (µg)", "3×60 s err", "3×60 s σ", "30 s prior err",
                      "30 s prior σ"]  # fmt: skip
            print(table(head_b, each))
        print(table(head, rows))
        print(table(["group", "prior dropped (at its spec)", "prior dropped (jumped)"], fall))
    print(f"CPU {time.process_time() - t:.0f} s")


if __name__ == "__main__":
    main()
