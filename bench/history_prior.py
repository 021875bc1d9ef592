"""The block's history as a prior: seeded blocks, each over a few sessions (power-ups) of one lab
set, their estimates kept in a history and the last session run with what the history knows.

    python -m bench.history_prior [--blocks 24] [--sessions 4] [--case wander gyrocompass]

* ``wander``: a block whose gyro bias wanders 3–5 × the profile's spec (Gauss–Markov 0.03–0.05 °/h,
  τ 300 s; the spec 0.01 °/h, τ 600 s), quiet's site and drift, ARW 0.005 °/√h, turn-on 0.02 °/h.
  Per session index: the share of blocks whose review warns of a wander beyond the spec (the
  history's test over the sessions before it and this one), and the gyro σ/RMS and worst |z| of that session's
  estimate, run with the profile's spec or, from the fourth, the history's widened one.
* ``gyrocompass``: a block of the same grade wandering at its spec, three surveyed sessions in
  its history, the fourth gyrocompassed at 45° latitude with the history's gyro prior: the
  azimuth σ and its error/σ, and the north, up and east gyro corrections' σ/RMS (the east is
  written too, with the 1σ the history knows it to).

The truth is the simulator's at the end of each record (``truth_end``). The history is the
real :class:`~sinsbench.history.entry.SessionEntry` values a store keeps, a day apart."""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import asdict, replace

import numpy as np

from sinsbench.core.alignment import GyroPrior
from sinsbench.core.allan import WanderSpec
from sinsbench.core.countdown import Countdown
from sinsbench.core.review_limits import HistoryLimits, ReviewLimits
from sinsbench.core.units import DEG, DEG_PER_H, DEG_PER_SQRT_H
from sinsbench.estimators.base import Estimate, run_on_record
from sinsbench.estimators.batch import BatchConfig, BatchEstimator
from sinsbench.history.check import check_block
from sinsbench.history.entry import Correction, SessionEntry
from sinsbench.history.hook import estimate_corrections
from sinsbench.history.wander import block_prior
from sinsbench.sim.physics import BlockSpec, SimRecord, simulate
from sinsbench.sim.scenarios import load_scenario

from .common import table

SPEC = WanderSpec(
    accel_bias_instability=5e-6 * 9.80665, accel_bias_tau_s=600.0, gyro_bias_instability=0.01 * DEG_PER_H,
    gyro_bias_tau_s=600.0,
)
"""The profile's specified wander (the shipped SINS-R1's)."""
LIMITS = HistoryLimits(accel_turn_on=10e-6 * 9.80665, gyro_turn_on=0.02 * DEG_PER_H)
"""The profile's ``[history]`` for this grade: turn-on repeatability 10 µg, 0.02 °/h."""
T_ALIGN, T_STILL = 60.0, 240.0
DAY = 86400.0
T0 = 1.8e9  # the first session, UNIX s


def block_spec(wander_deg_h: float, latitude_deg: float | None = None) -> BlockSpec:
    """quiet's block of the grade above with a gyro Gauss–Markov bias of ``wander_deg_h`` (τ 300 s)."""
    spec = load_scenario("quiet").spec
    noise = replace(
        spec.noise, gyro_arw=0.005 * DEG_PER_SQRT_H, gyro_bias_instability=wander_deg_h * DEG_PER_H,
        gyro_bias_tau=300.0, gyro_turn_on=LIMITS.gyro_turn_on, accel_turn_on=LIMITS.accel_turn_on,
        accel_bias_instability=SPEC.accel_bias_instability, accel_bias_tau=600.0,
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
) -> tuple[Estimate, SimRecord]:
    """One power-up's estimate over ``seconds`` of still data (the batch fit as a session builds it;
    ``surveyed`` False: the site without its azimuth, gyrocompassing) and its record (the truth at
    its end, its attitude)."""
    rec = simulate(spec, seconds, seed)
    cfg = BatchConfig(lsb=(spec.dv_lsb, spec.dth_lsb), **asdict(wander), gyro_prior=gyro_prior)
    site = spec.site if surveyed else spec.site.with_azimuth(None)
    countdown = None if seconds == T_STILL else Countdown(1, seconds - T_ALIGN)  # else 3 × 60 s
    est = run_on_record(
        BatchEstimator(spec.lab, site, rec.dt, countdown, config=cfg), rec.dv_raw, rec.dth_raw, T_ALIGN
    )
    return est, rec


def entry(est: Estimate, k: int, serial: str) -> SessionEntry:
    """The session as the history keeps it (a GO, a day after the one before)."""
    corr: tuple[Correction, ...] = tuple(estimate_corrections(est))
    t = T0 + k * DAY
    return SessionEntry(
        f"{serial}-{k}", serial, time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t)), t, "written",
        identity={"coefficient_crc": 1}, review_go=True, corrections=corr,
    )


def wander_case(blocks: int, sessions: int) -> list[list[str]]:
    warned = np.zeros(sessions)
    z: list[list[np.ndarray]] = [[] for _ in range(sessions)]
    for b in range(blocks):
        wander = 0.03 + 0.02 * (b % 5) / 4  # 3–5 × the spec
        spec = block_spec(wander)
        past: list[SessionEntry] = []
        for k in range(sessions):
            prior = block_prior(past, T0 + k * DAY, SPEC, LIMITS)
            est, rec = run_session(spec, 70000 + 100 * b + k, prior.wander)
            found = check_block(past, estimate_corrections(est), T0 + k * DAY, 1, LIMITS, ReviewLimits(), SPEC)
            warned[k] += bool(found.wander)
            z[k].append((est.corrections.g_b - rec.truth_end.g_b) / est.g_sigma_b)
            past.append(entry(est, k, f"W{b}"))
    rows = []
    for k in range(sessions):
        zk = np.array(z[k])
        rows.append([
            str(k + 1), f"{warned[k] / blocks:.2f}", f"{1 / math.sqrt(float(np.mean(zk**2))):.2f}",
            f"{float(np.max(np.abs(zk))):.1f}",
        ])
    return rows


def gyrocompass_case(blocks: int) -> list[list[str]]:
    zs, az_s, az_z = [], [], []
    for b in range(blocks):
        surveyed = block_spec(0.01, 45.0)
        past = []
        for k in range(3):
            est, _ = run_session(surveyed, 80000 + 100 * b + k, SPEC)
            past.append(entry(est, k, f"G{b}"))
        prior = block_prior(past, T0 + 3 * DAY, SPEC, LIMITS)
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
    return [[
        f"{np.max(az_s) / DEG:.3f}", f"{1 / math.sqrt(float(np.mean(np.square(az_z)))):.2f}",
        *(f"{1 / math.sqrt(float(np.mean(z[:, j] ** 2))):.2f}" for j in range(3)),
        f"{float(np.max(np.abs(z[:, :2]))):.1f}",
    ]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=24)
    ap.add_argument("--sessions", type=int, default=4)
    ap.add_argument("--case", nargs="+", default=["wander", "gyrocompass"], choices=("wander", "gyrocompass"))
    a = ap.parse_args()
    t = time.process_time()
    if "wander" in a.case:
        print(f"wander 3–5 × the spec, {a.blocks} blocks × {a.sessions} sessions")
        print(table(["session", "warned", "g σ/RMS", "worst |z|"], wander_case(a.blocks, a.sessions)))
    if "gyrocompass" in a.case:
        print(f"gyrocompassing at 45° on three surveyed sessions' history, {a.blocks} blocks")
        head = ["az σ max (°)", "az σ/RMS", "north σ/RMS", "up σ/RMS", "east σ/RMS", "worst |z| N, U"]
        print(table(head, gyrocompass_case(a.blocks)))
    print(f"CPU {time.process_time() - t:.0f} s")


if __name__ == "__main__":
    main()
