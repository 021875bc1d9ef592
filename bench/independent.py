"""Issue 25's goal tables against the independent SINS-R1 (``tests/independent_block/``: a block
written from the ICD alone, its own gravity, Euler angles, quantisation with carry and noise),
seeded, where its physics allow: it models a still block with a constant drift of its lab set,
white noise (VRW, ARW) and a turn-on bias the bench may set at each power-up; no turn, no sway,
no bias wander, no temperature.

    python -m bench.independent [--seeds 12] [--case poses grades history]

* ``poses``: one still pose per case (north, south, tilted 12°, a rail at 40°, the block's own
  30°), its default noise (ARW 0.005 °/√h, VRW 3 µg/√Hz), a 60 s alignment and 3 × 60 s stages
  through the batch fit with the shipped profile's wander spec, as a session runs it: per
  observable correction (f_up, the three gyros) RMS z, σ/RMS, RMS/bound and the worst |z|; the
  bound is N/√T over the 240 s of still data (white noise only).
* ``grades``: the same on the corners of the issue's grades, ARW 0.002–0.05 °/√h by VRW
  20–150 µg/√Hz.
* ``history``: the block over five power-ups, each with a fresh turn-on (10 µg, 0.02 °/h per
  axis): the history's wander warnings (a block within its spec: the false-warning rate at the
  profile's α), and a sixth power-up met by 30 s on the history's prior against the paper
  estimator's 3 × 60 s on the same record.

The truth is ``-drift`` (less the turn-on), the correction the block's ICD reading says cancels it."""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.allan import WanderSpec
from sinsbench.core.coefficients import CoefficientSet
from sinsbench.core.countdown import Countdown
from sinsbench.core.review_limits import HistoryLimits, ReviewLimits
from sinsbench.core.site import Site
from sinsbench.core.units import DEG_PER_H, DEG_PER_SQRT_H, UG
from sinsbench.estimators import make_estimator
from sinsbench.estimators.base import Estimate, run_on_record
from sinsbench.estimators.paper import estimate_paper
from sinsbench.history.check import check_block
from sinsbench.history.entry import Correction, SessionEntry
from sinsbench.history.hook import estimate_corrections
from sinsbench.history.wander import block_prior
from tests.independent_block import BlockSpec
from tests.independent_block.physics import DTH_LSB, DV_LSB, StillBlockPhysics

from .common import machine, table

RATE_HZ = 200.0
T_ALIGN, T_STILL = 60.0, 240.0
SHORT_ALIGN, SHORT_STILL = 12.0, 30.0
UG_PER_SQRT_HZ = UG  # m/s/√s per µg/√Hz
SPEC = WanderSpec(
    accel_bias_instability=5 * UG,
    accel_bias_tau_s=600.0,
    gyro_bias_instability=0.01 * DEG_PER_H,
    gyro_bias_tau_s=600.0,
)
"""The shipped profile's wander spec, as a session against the block gets it."""
LIMITS = HistoryLimits(accel_turn_on=10 * UG, gyro_turn_on=0.02 * DEG_PER_H)
"""The history's limits for a block of this grade: turn-on 10 µg, 0.02 °/h (the bench draws that)."""
DAY, T0 = 86400.0, 1.8e9

POSES = {  # name: (roll, pitch, yaw) in degrees, NED 3-2-1 (the block's own convention)
    "north": (0.0, 0.0, 0.0),
    "south": (0.0, 0.0, 180.0),
    "tilted 12°": (12.0, 0.0, 30.0),
    "rail 40°": (0.0, 40.0, 75.0),
    "its own 30°": (0.0, 0.0, 30.0),
}
GRADES = {  # name: (ARW °/√h, VRW µg/√Hz)
    "ARW 0.002, VRW 20": (0.002, 20.0),
    "ARW 0.002, VRW 150": (0.002, 150.0),
    "ARW 0.05, VRW 20": (0.05, 20.0),
    "ARW 0.05, VRW 150": (0.05, 150.0),
}


@dataclass
class Record:
    """One power-up's raw increments (m/s, rad, (n, 3)) and the corrections that cancel its drift (SI)."""

    dv: NDArray[np.float64]
    dth: NDArray[np.float64]
    f_true: NDArray[np.float64]
    g_true: NDArray[np.float64]


def record(spec: BlockSpec, seconds: float, turn_f: NDArray[np.float64], turn_g: NDArray[np.float64]) -> Record:
    """``seconds`` of the block's still output at :data:`RATE_HZ` (its physics' counts × LSB)."""
    ph = StillBlockPhysics(
        spec.C_bn, math.radians(spec.lat_deg), spec.height_m, spec.drift_f_b, spec.drift_g_b, spec.b_lab,
        spec.bg_lab, spec.vrw, spec.arw, np.random.default_rng(spec.seed),
    )  # fmt: skip
    ph.turn_on_f, ph.turn_on_g = turn_f, turn_g
    c_dv, c_dth = ph.next(round(seconds * RATE_HZ), 1.0 / RATE_HZ)
    return Record(c_dv * DV_LSB, c_dth * DTH_LSB, -(spec.drift_f_b + turn_f), -(spec.drift_g_b + turn_g))


def lab_site(spec: BlockSpec) -> tuple[CoefficientSet, Site]:
    """The block's lab set as sinsbench holds it and its site (the azimuth of body X)."""
    lab = CoefficientSet().with_bias(spec.b_lab, spec.bg_lab)
    return lab, Site(math.radians(spec.lat_deg), spec.height_m, math.radians(spec.azimuth_deg))


def batch(
    spec: BlockSpec, rec: Record, seconds: float = T_STILL, wander: WanderSpec | None = SPEC, **prior: object
) -> Estimate:
    """The batch fit as a session runs it over ``seconds`` of still data (60 s + 3 × 60 s; 12 s +
    18 s short), with the profile's wander spec (None: none specified, the data alone)."""
    lab, site = lab_site(spec)
    short = seconds != T_STILL
    countdown = Countdown(1, seconds - SHORT_ALIGN, 6.0) if short else Countdown()
    est = make_estimator(
        "batch",
        lab,
        site,
        1.0 / RATE_HZ,
        countdown,
        (DV_LSB, DTH_LSB),
        wander=wander,
        **prior,  # type: ignore[arg-type]
    )
    n = round(seconds * RATE_HZ)
    return run_on_record(est, rec.dv[:n], rec.dth[:n], SHORT_ALIGN if short else T_ALIGN)


def errors(spec: BlockSpec, est: Estimate, rec: Record) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Error and 1σ of f_up and the three gyros (SI), shapes (4,), (4,)."""
    up = spec.up_b
    e = np.r_[up @ (est.corrections.f_b - rec.f_true), est.corrections.g_b - rec.g_true]
    if est.covariance is None:
        s_up = math.sqrt(float((up**2) @ est.f_sigma_b**2))
    else:
        s_up = math.sqrt(float(up @ np.asarray(est.covariance)[:3, :3] @ up))
    return e, np.r_[s_up, est.g_sigma_b]


def _row(name: str, e_a: NDArray[np.float64], s_a: NDArray[np.float64], bound: NDArray[np.float64]) -> list[str]:
    z = e_a / s_a
    rms = np.sqrt(np.mean(e_a**2, axis=0))
    sig = np.sqrt(np.mean(s_a**2, axis=0))
    return [
        name, *(f"{math.sqrt(float(np.mean(z[:, j] ** 2))):.2f}" for j in range(4)),
        *(f"{sig[j] / rms[j]:.2f}" for j in range(4)), *(f"{rms[j] / bound[j]:.2f}" for j in range(4)),
        " ".join(f"{float(np.mean(z[:, j])):+.2f}" for j in range(4)), f"{float(np.max(np.abs(z))):.1f}",
    ]  # fmt: skip


def still_case(
    spec_of: dict[str, BlockSpec], seeds: int, seed0: int, wander: WanderSpec | None = SPEC
) -> list[list[str]]:
    """Per case and observable correction: RMS z, σ/RMS, RMS/bound, the mean z (a systematic
    error the noise does not average away) and the worst |z|; a last row pools the cases (the
    errors and σ over the bound)."""
    rows = []
    zero = np.zeros(3)
    pooled_e, pooled_s = [], []
    for c, (name, base) in enumerate(spec_of.items()):
        E, S = [], []
        for s in range(seeds):
            spec = BlockSpec(**{**base.__dict__, "seed": seed0 + 1000 * c + s})
            rec = record(spec, T_STILL, zero, zero)
            e, sg = errors(spec, batch(spec, rec, wander=wander), rec)
            E.append(e)
            S.append(sg)
        e_a, s_a = np.array(E), np.array(S)
        bound = np.r_[base.vrw, np.full(3, base.arw)] / math.sqrt(T_STILL)
        rows.append(_row(name, e_a, s_a, bound))
        pooled_e.append(e_a / bound)
        pooled_s.append(s_a / bound)
    rows.append(_row(f"all {len(spec_of)}", np.vstack(pooled_e), np.vstack(pooled_s), np.ones(4)))
    return rows


def entry(est: Estimate, k: int) -> SessionEntry:
    """The session as the history keeps it: a GO, a day after the one before."""
    corr: tuple[Correction, ...] = tuple(estimate_corrections(est))
    t = T0 + k * DAY
    stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))
    return SessionEntry(
        f"I-{k}", "I", stamp, t, "written", identity={"coefficient_crc": 1}, review_go=True, corrections=corr
    )


def history_case(seeds: int, sessions: int = 5) -> tuple[list[list[str]], list[list[str]]]:
    """Per seed a block of five earlier power-ups (fresh turn-on each) and a sixth: the share of
    reviews warned of a wander (sessions 4–6, the profile's α), and the sixth's 30 s on the prior
    against the paper's 3 × 60 s on the same record."""
    warned = np.zeros(sessions + 1)
    E: dict[str, list[NDArray[np.float64]]] = {"paper": [], "batch": [], "prior": []}
    S: dict[str, list[NDArray[np.float64]]] = {k: [] for k in E}
    for s in range(seeds):
        rng = np.random.default_rng(41000 + s)
        past: list[SessionEntry] = []
        for k in range(sessions + 1):
            spec = BlockSpec(seed=42000 + 100 * s + k)
            turn_f = rng.normal(0.0, LIMITS.accel_turn_on, 3)
            turn_g = rng.normal(0.0, LIMITS.gyro_turn_on, 3)
            rec = record(spec, T_STILL, turn_f, turn_g)
            now = T0 + k * DAY
            if k < sessions:
                est = batch(spec, rec)
            else:
                lab, site = lab_site(spec)
                p = block_prior(past, now, SPEC, LIMITS)
                runs = {
                    "paper": estimate_paper(rec.dv, rec.dth, 1.0 / RATE_HZ, lab, site, T_ALIGN),
                    "batch": batch(spec, rec),
                    "prior": batch(spec, rec, SHORT_STILL, gyro_prior=p.gyro, accel_prior=p.accel, prior_check=True),
                }
                for key, e_k in runs.items():
                    e, sg = errors(spec, e_k, rec)
                    E[key].append(e)
                    S[key].append(sg)
                est = runs["batch"]
            found = check_block(past, estimate_corrections(est), now, 1, LIMITS, ReviewLimits(), SPEC)
            warned[k] += bool(found.wander)
            past.append(entry(est, k))
    warn_rows = [[str(k + 1), f"{warned[k] / seeds:.2f}"] for k in range(LIMITS.min_sessions, sessions + 1)]
    rms = {k: np.sqrt(np.mean(np.array(v) ** 2, axis=0)) for k, v in E.items()}
    sig = {k: np.sqrt(np.mean(np.array(v) ** 2, axis=0)) for k, v in S.items()}
    unit = np.array([UG, DEG_PER_H, DEG_PER_H, DEG_PER_H])
    short_rows = []
    for j, c in enumerate(("f_up (µg)", "g_x (°/h)", "g_y (°/h)", "g_z (°/h)")):
        short_rows.append([
            c, f"{rms['paper'][j] / unit[j]:.4g}", f"{rms['batch'][j] / unit[j]:.4g}",
            f"{rms['prior'][j] / unit[j]:.4g}", f"{rms['prior'][j] / rms['paper'][j]:.2f}",
            f"{sig['prior'][j] / rms['prior'][j]:.2f}", f"{sig['paper'][j] / rms['paper'][j]:.2f}",
        ])  # fmt: skip
    return warn_rows, short_rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--case", nargs="+", default=["poses", "grades", "history"], choices=("poses", "grades", "history"))
    ap.add_argument(
        "--spec", default="profile", choices=("profile", "none"),
        help="the batch fit's wander spec in the still cases: the shipped profile's (a session's) or none",
    )  # fmt: skip
    a = ap.parse_args(argv)
    print(f"machine: {machine()}")
    t = time.process_time()
    wander = SPEC if a.spec == "profile" else None
    names = ["RMS z " + c for c in ("f_up", "g_x", "g_y", "g_z")]
    head = ["case", *names, *(f"σ/RMS {c}" for c in ("f_up", "g_x", "g_y", "g_z")),
            *(f"RMS/bound {c}" for c in ("f_up", "g_x", "g_y", "g_z")), "mean z", "worst |z|"]  # fmt: skip
    if "poses" in a.case:
        print(f"\none still pose each, the block's noise, {a.seeds} seeds, wander spec: {a.spec}")
        specs = {n: BlockSpec(roll_deg=r, pitch_deg=p, yaw_deg=y) for n, (r, p, y) in POSES.items()}
        print(table(head, still_case(specs, a.seeds, 31000, wander)))
    if "grades" in a.case:
        print(f"\nthe grades' corners, yaw 30°, {a.seeds} seeds, wander spec: {a.spec}")
        specs = {n: BlockSpec(arw=arw * DEG_PER_SQRT_H, vrw=vrw * UG_PER_SQRT_HZ) for n, (arw, vrw) in GRADES.items()}
        print(table(head, still_case(specs, a.seeds, 36000, wander)))
    if "history" in a.case:
        print(f"\nfive power-ups (turn-on 10 µg, 0.02 °/h) and a sixth, {a.seeds} blocks")
        warn, short = history_case(a.seeds)
        print(table(["session", f"warned of a wander (α {LIMITS.wander_alpha:g})"], warn))
        print()
        print(table(["correction", "RMS paper 3×60 s", "RMS batch 3×60 s", "RMS 30 s on the prior", "ratio to paper",
                     "σ/RMS 30 s", "σ/RMS paper"], short))  # fmt: skip
    print(f"\nCPU {time.process_time() - t:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
