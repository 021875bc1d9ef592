"""Accuracy of the multi-pose fit (method.md §8): a seeded Monte Carlo of sessions per pose plan
(1 pose, 2 poses 180° apart in azimuth, the six-position bench plan), each correction's RMS error
against the injected truth divided by its Cramér–Rao bound from the plan's own information matrix
(:func:`sinsbench.estimators.dwells.plan_information`), and the reported sigma over the RMS.

    python -m bench.plans [--sessions 200] [--plot]      (or python -m bench.accuracy --plans)
    python -m bench.plans --mounts [--sessions 24]         blocks off square, turned about the vertical or their bearing
    python -m bench.plans --external [--sessions 8]        six positions against imucal's Ferraris calibration
                                                           (the bench extra: pip install -e '.[bench]')

Offline, each dwell is simulated by :func:`sinsbench.sim.physics.simulate` on a spec whose attitude
is the plan's (no slew: the fit takes still data only); one power-up, so the turn-on biases are the
same in every dwell.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import parse_axis, rotation_matrix, rotation_vector
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.countdown import Countdown
from sinsbench.core.error_model import compensate
from sinsbench.core.plan import ARCSEC, Plan, builtin_plan
from sinsbench.core.site import Site
from sinsbench.core.units import DEG_PER_H, DEG_PER_SQRT_H, PPM, UG, UG_PER_SQRT_HZ
from sinsbench.estimators.dwells import (
    MeasuredTurn,
    PlanConfig,
    PlanEstimate,
    PlanEstimator,
    PoseNotReachedError,
    measure_turn,
    own_axis_turn,
    plan_information,
    run_on_dwells,
)
from sinsbench.estimators.dwells.ties import MOUNT_WOBBLE
from sinsbench.files.coefficient_file import load_coefficients
from sinsbench.sim.disturbances import Slew
from sinsbench.sim.physics import BlockSpec, NoiseModel, SimRecord, drifted, simulate

from .common import machine, pyplot, table

STAGE_S = 60.0
ALIGN_S = 60.0
MOUNT_RAD = 2.0 * ARCSEC
"""The bearing's stated mount in the plan cases (a table the block is surveyed square on)."""


def spec_at(spec: BlockSpec, C_bt: NDArray[np.float64]) -> BlockSpec:
    """``spec`` with the block at attitude ``C_bt`` (in the tangent frame of ``spec.site``): its up
    and, as the reference, its most horizontal body axis with that axis' azimuth."""
    up = C_bt[2]
    ref = np.eye(3)[int(np.argmin(np.abs(up)))]
    h = C_bt @ ref
    beta = math.atan2(h[1], h[0])  # counter-clockwise from tangent axis 1, seen from above
    s0 = spec.site
    assert s0.azimuth_rad is not None
    site = Site(s0.latitude_rad, s0.height_m, (s0.azimuth_rad - beta) % (2 * math.pi), ref, s0.gravity_m_s2)
    out = replace(spec, site=site, up_b=up)
    if not np.allclose(rotation_matrix(np.array([0.0, 0.0, beta])) @ out.C_bt, C_bt, atol=1e-9):
        raise AssertionError("spec_at: the attitude was not reproduced")
    return out


def simulate_plan(
    spec: BlockSpec,
    plan: Plan,
    seed: int,
    stage_seconds: float = STAGE_S,
    align_seconds: float = ALIGN_S,
    attitudes: list[NDArray[np.float64]] | None = None,
    turn_on: Corrections | None = None,
) -> list[SimRecord]:
    """One record per dwell of ``plan`` from the block's ``spec.C_bt`` (or at the given true
    ``attitudes``: a pose not reached): the first holds the alignment window too. One power-up:
    the turn-on biases are drawn once (or ``turn_on``) and shared."""
    rng = np.random.default_rng(seed)
    att = true_attitudes(plan, spec.C_bt, rng) if attitudes is None else attitudes
    if turn_on is None:
        n = spec.noise
        turn_on = Corrections(rng.standard_normal(3) * n.accel_turn_on, rng.standard_normal(3) * n.gyro_turn_on)
    out = []
    for k, (d, C) in enumerate(zip(plan.dwells, att, strict=True)):
        seconds = d.stages * stage_seconds + (align_seconds if k == 0 else 0.0)
        out.append(simulate(spec_at(spec, C), seconds, seed * 100 + k, turn_on=turn_on))
    return out


def true_attitudes(plan: Plan, C_bt0: NDArray[np.float64], rng: np.random.Generator) -> list[NDArray[np.float64]]:
    """The attitudes a launcher or table reaches: each commanded turn made about the axes that
    carry the block (``C_k = C_{k-1} Q_k``, ``Q_k`` the commanded turn in body axes). With a stated
    mount, the bearing is off the block's axis by a rotation drawn once from its σ per axis and
    each angle off by a draw of the dwell's σ; otherwise each turn is missed by a rotation drawn
    from the dwell's σ per axis (none where the turn is estimated)."""
    nominal = plan.attitudes(C_bt0)
    out = [np.asarray(C_bt0, dtype=float)]
    mount = None if plan.mount_sigma_rad is None else rotation_matrix(rng.standard_normal(3) * plan.mount_sigma_rad)
    for k in range(1, plan.poses):
        d = plan.dwells[k]
        Q = nominal[k - 1].T @ d.R_t @ nominal[k - 1]
        if mount is not None:
            phi = rotation_vector(Q)
            th = float(np.linalg.norm(phi))
            miss_angle = 0.0 if d.turn_sigma_rad is None else rng.standard_normal() * d.turn_sigma_rad
            axis = _wobbled(phi / th, plan, d.turn_sigma_rad, rng)
            out.append(out[-1] @ mount @ rotation_matrix(axis * (th + miss_angle)) @ mount.T)
            continue
        miss = np.zeros(3) if d.turn_sigma_rad is None else rng.standard_normal(3) * d.turn_sigma_rad
        out.append(out[-1] @ Q @ rotation_matrix(miss))
    return out


def _wobbled(
    axis_b: NDArray[np.float64], plan: Plan, turn_sigma_rad: float | None, rng: np.random.Generator
) -> NDArray[np.float64]:
    """A bearing's axis ``axis_b`` (unit) with its wobble about the stated mount drawn across it
    (:data:`~sinsbench.estimators.dwells.ties.MOUNT_WOBBLE` of the turn's σ, as the fit takes it)."""
    assert plan.mount_sigma_rad is not None
    w = rng.standard_normal(3) * MOUNT_WOBBLE * (plan.mount_sigma_rad if turn_sigma_rad is None else turn_sigma_rad)
    w -= (w @ axis_b) * axis_b
    v = axis_b + w
    return np.asarray(v / np.linalg.norm(v), dtype=np.float64)


def truth(lab: CoefficientSet, true: CoefficientSet, turn_on: Corrections) -> dict[str, NDArray[np.float64]]:
    """The corrections the fit should find: accelerometer bias, gyro bias (SI) and the relative
    ``S±`` corrections (``S±_true / S±_lab - 1``)."""
    return {
        "f": true.accel.bias + turn_on.f_b - lab.accel.bias,
        "g": true.gyro.bias + turn_on.g_b - lab.gyro.bias,
        "s+": true.accel.scale_pos / lab.accel.scale_pos - 1.0,
        "s-": true.accel.scale_neg / lab.accel.scale_neg - 1.0,
    }


@dataclass(frozen=True)
class PlanCase:
    name: str
    plan: str
    scale_drift_ppm: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None


PLAN_CASES = [
    PlanCase("1 pose (still, 3 stages)", "still"),
    PlanCase("2 poses (flip 180° in azimuth, 2 + 2 stages)", "flip"),
    PlanCase("6 poses (six-position, 1 stage each)", "six-position", ((120.0, -80.0, 60.0), (-50.0, 90.0, 70.0))),
]
NAMES = ["f_b X", "f_b Y", "f_b Z", "g_b X", "g_b Y", "g_b Z", "S+ X", "S+ Y", "S+ Z", "S- X", "S- Y", "S- Z"]
UNITS = [UG] * 3 + [DEG_PER_H] * 3 + [PPM] * 6
NOISE = NoiseModel(
    accel_vrw=50.0 * UG_PER_SQRT_HZ,
    gyro_arw=0.02 * DEG_PER_SQRT_H,
    accel_turn_on=30.0 * UG,
    gyro_turn_on=0.2 * DEG_PER_H,
)
SITE = Site(math.radians(35.69), 1190.0, math.radians(47.0), parse_axis("+Y"))


def case_spec(case: PlanCase, rate: float = 100.0) -> tuple[BlockSpec, Plan]:
    """The block (the quiet scenario's pose, +X up, tactical noise) and the plan of a case."""
    lab = load_coefficients("sins-r1-lab")
    sp, sn = (None, None) if case.scale_drift_ppm is None else (np.array(v) * PPM for v in case.scale_drift_ppm)
    true = drifted(lab, np.array([25.0, -18.0, 40.0]) * UG, np.array([1.2, -1.8, 0.9]) * DEG_PER_H, sp, sn)
    spec = BlockSpec(SITE, np.array([1.0, 0.0, 0.0]), lab, true, NOISE, rate)
    return spec, builtin_plan(case.plan, spec.C_bt, mount_sigma_rad=MOUNT_RAD)


def estimate_plan(spec: BlockSpec, plan: Plan, records: list[SimRecord]) -> PlanEstimate:
    """The plan fit on one simulated session (the block's nominal attitude known: its spec's)."""
    est = PlanEstimator(
        spec.lab, spec.site, spec.dt, Countdown(plan.total_stages, STAGE_S), plan, C_bt_nominal=spec.C_bt
    )
    return run_on_dwells(est, [(r.dv_raw, r.dth_raw) for r in records], ALIGN_S)


def run_plan_case(case: PlanCase, sessions: int, seed0: int = 50_000) -> dict[str, NDArray[np.float64]]:
    """RMS/bound, σ/RMS and the observable flags of the 12 corrections (NaN where not modelled)."""
    spec, plan = case_spec(case)
    info = plan_information(plan, spec.site, spec.C_bt, NOISE, STAGE_S, ALIGN_S, gyro_turns=False)  # none measured
    obs, b = info
    bound = np.r_[b.f, b.g, b.s_pos, b.s_neg]
    observable = np.r_[obs.f_axes, obs.g_axes, obs.s_pos_axes, obs.s_neg_axes]
    errs, sigs = [], []
    refused = 0
    for s in range(sessions):
        recs = simulate_plan(spec, plan, seed0 + s)
        try:
            e = estimate_plan(spec, plan, recs)
        except PoseNotReachedError:  # a false alarm of the pose check: counted, not averaged
            refused += 1
            continue
        t = truth(spec.lab, spec.true, recs[0].turn_on)
        scaled = e.information is not None and e.information.observable.s_pos.shape[0] > 0
        f = e.bias_f_b if scaled else e.corrections.f_b
        if not scaled:  # a still pose's f_b holds the scale error at its g; none injected in these cases
            t["s+"] = t["s-"] = np.full(3, np.nan)
        errs.append(np.r_[f - t["f"], e.corrections.g_b - t["g"], e.scale_pos - t["s+"], e.scale_neg - t["s-"]])
        f_sig = np.sqrt(np.diag(np.asarray(e.covariance)[:3, :3])) if not scaled else _bias_sigma(e)
        sigs.append(np.r_[f_sig, e.g_sigma_b, e.scale_pos_sigma, e.scale_neg_sigma])
    err, sig = np.array(errs), np.array(sigs)
    rms = np.sqrt(np.mean(err**2, axis=0))
    return {
        "rms_over_bound": rms / bound,
        "sigma_over_rms": np.sqrt(np.mean(sig**2, axis=0)) / rms,
        "observable": observable,
        "bound": bound,
        "refused": np.array(refused),
    }


def _bias_sigma(e: PlanEstimate) -> NDArray[np.float64]:
    """1σ of the bias alone (the written f_b holds the folded scale errors too)."""
    info = e.information
    assert info is not None
    # the fit's own covariance of [f_b, g_b, s+, s-] is info.bounds.covariance (the same system)
    return np.sqrt(np.diag(info.bounds.covariance)[:3])


def plan_main(sessions: int, plot: bool, only: list[str] | None = None) -> int:
    t0, c0 = time.time(), time.process_time()
    ci = 1.96 / math.sqrt(2 * sessions)
    print(f"{sessions} seeded sessions per plan; stages of {STAGE_S:g} s, {ALIGN_S:g} s alignment; tactical noise")
    print(f"(50 µg/√Hz, 0.02 °/√h), turns known to 2″ (1σ per axis). An RMS from {sessions} sessions is known to")
    print(f"±{100 * ci:.0f} % (95 %).\n")
    results = {}
    for k, case in enumerate(PLAN_CASES):
        if only and case.plan not in only:
            continue
        res = run_plan_case(case, sessions, seed0=50_000 * (k + 1))
        results[case.name] = res
        rows = []
        for i, n in enumerate(NAMES):
            if not np.isfinite(res["bound"][i]):
                continue
            if not res["observable"][i]:
                rows.append([n, f"{res['bound'][i] / UNITS[i]:.3g}", "not observable", ""])
                continue
            rows.append(
                [
                    n,
                    f"{res['bound'][i] / UNITS[i]:.3g}",
                    f"{res['rms_over_bound'][i]:.2f}",
                    f"{res['sigma_over_rms'][i]:.2f}",
                ]
            )
        print(f"### {case.name}\n")
        print(table(["correction", "bound 1σ (µg, °/h, ppm)", "RMS/bound", "σ/RMS"], rows))
        print(f"\n{int(res['refused'])} of {sessions} sessions stopped by the pose check (every pose was reached:")
        print(f"a false alarm of a check at {PlanConfig().pose_sigmas:g} σ).\n")
    print(f"({time.time() - t0:.0f} s, {time.process_time() - c0:.0f} s of CPU)")
    plt = pyplot() if plot else None
    if plt is not None:
        from .common import DOCS_IMG

        fig, ax = plt.subplots(figsize=(10, 4))
        width = 0.27
        x = np.arange(len(NAMES))
        for j, (cname, res) in enumerate(results.items()):
            v = np.where(res["observable"] & np.isfinite(res["bound"]), res["rms_over_bound"], np.nan)
            ax.bar(x + (j - 1) * width, v, width, label=cname)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.axhline(1.2, color="k", lw=0.8, ls="--")
        ax.set_xticks(x, NAMES, fontsize=8)
        ax.set_ylabel("RMS error / Cramér–Rao bound of the plan")
        ax.set_title("multi-pose fit: observable corrections (missing bar: not observable or not modelled)", fontsize=9)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(DOCS_IMG / "plans.png", dpi=110)
        print("wrote docs/img/plans.png")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=200)
    ap.add_argument("--plot", action="store_true", help="write docs/img/plans.png (needs the plots extra)")
    ap.add_argument("--mounts", action="store_true", help="the off-square blocks and their turns' axes instead")
    ap.add_argument("--external", action="store_true", help="six positions against imucal's Ferraris calibration")
    ap.add_argument("--plan", action="append", choices=[c.plan for c in PLAN_CASES], help="only this plan (repeat)")
    args = ap.parse_args(argv)
    print(f"machine: {machine()}")
    if args.mounts:
        return mount_main(args.sessions)
    if args.external:
        return external_main(args.sessions)
    return plan_main(args.sessions, args.plot, args.plan)


# --- turns about an axis the plan does not know: the block off square, slewed about the true vertical or its bearing

Z3_RATE = math.erfc(3.0 / math.sqrt(2.0))
"""P(|z| > 3) of a Gaussian: 0.27 %."""
SLEW_RATE = math.radians(3.0)
"""A launcher's slew rate, rad/s (and its acceleration, rad/s²: up to rate in 1 s)."""


def slewed_session(
    spec: BlockSpec,
    plan: Plan,
    seed: int,
    about: str,
    stage_seconds: float = STAGE_S,
    align_seconds: float = ALIGN_S,
) -> tuple[list[SimRecord], list[MeasuredTurn | None], list[NDArray[np.float64]]]:
    """One session of ``plan`` from the block's ``spec.C_bt``, each turn slewed ``about``
    ``"vertical"`` (the commanded tangent-frame axis: the operator turns as the console says, or the
    bearing is the true vertical) or ``"bearing"`` (the block's own axis nearest it: the block square
    on a bearing tilted with it), the slew simulated through the block's gyros and measured as the
    session measures it. Each angle is off by a draw of the dwell's resolver σ; the bearing, when the
    plan states its mount, is off the block's axis by a draw of that σ per axis (one mount a session).
    Returns the dwells' records, the measured turns and the true attitudes."""
    rng = np.random.default_rng(seed)
    n = spec.noise
    turn_on = Corrections(rng.standard_normal(3) * n.accel_turn_on, rng.standard_normal(3) * n.gyro_turn_on)
    mount = rotation_matrix(rng.standard_normal(3) * (plan.mount_sigma_rad or 0.0))
    att = [np.asarray(spec.C_bt, dtype=float)]
    turns: list[MeasuredTurn | None] = [None]
    for k in range(1, plan.poses):
        turn_t = plan.turn_for(k)
        C = att[-1]
        if about == "vertical":
            phi_b = C.T @ turn_t
        elif about == "bearing":
            phi_b = rotation_vector(own_axis_turn(turn_t, C))
            if plan.mount_sigma_rad is not None:
                th = float(np.linalg.norm(phi_b))
                phi_b = mount @ (th * _wobbled(phi_b / th, plan, plan.dwells[k].turn_sigma_rad, rng))
        else:
            raise ValueError(f"about {about!r}: 'vertical' or 'bearing'")
        sigma = plan.dwells[k].turn_sigma_rad
        phi_b = phi_b * (1.0 + (0.0 if sigma is None else rng.standard_normal() * sigma / float(np.linalg.norm(phi_b))))
        angle = float(np.linalg.norm(phi_b))
        slew = Slew(1.0, phi_b / angle, angle, SLEW_RATE, SLEW_RATE)
        rec = simulate(replace(spec_at(spec, C), slews=(slew,)), slew.end_s + 3.0, seed * 100 + 50 + k, turn_on=turn_on)
        _, DTH = compensate(rec.dv_raw, rec.dth_raw, spec.dt, spec.lab)
        turns.append(measure_turn(DTH, spec.dt, n.gyro_arw))
        att.append(C @ rotation_matrix(phi_b))
    recs = simulate_plan(spec, plan, seed, stage_seconds, align_seconds, attitudes=att, turn_on=turn_on)
    return recs, turns, att


def tilted(C_bt: NDArray[np.float64], tilt_deg: float) -> NDArray[np.float64]:
    """``C_bt`` tilted by ``tilt_deg`` about the horizontal tangent axis at 30° from axis 1."""
    a = math.radians(30.0)
    return rotation_matrix(math.radians(tilt_deg) * np.array([math.cos(a), math.sin(a), 0.0])) @ C_bt


@dataclass(frozen=True)
class MountCase:
    name: str
    plan: str
    tilt_deg: float
    about: str
    mount_arcsec: float | None = None


MOUNT_CASES = [
    *(MountCase(f"flip, {t:g}° off square, about the {a}", "flip", t, a) for t in (0.0, 0.3, 1.0, 5.0)
      for a in ("vertical", "bearing")),
    MountCase("flip, rail at 40°, about the vertical", "flip", 40.0, "vertical"),
    MountCase("flip, rail at 40°, about the bearing", "flip", 40.0, "bearing"),
    *(MountCase(f"flip, {t:g}° off square, about the bearing, mount stated 2″", "flip", t, "bearing", 2.0)
      for t in (0.0, 1.0, 5.0)),
    MountCase("flip, rail at 40°, about the bearing, mount stated 2″", "flip", 40.0, "bearing", 2.0),
    *(MountCase(f"six-position, {t:g}° off square, about the {a}", "six-position", t, a, None)
      for t in (0.0, 0.5, 2.0) for a in ("vertical", "bearing")),
    *(MountCase(f"elevation, {t:g}° off square, about the {a}", "elevation", t, a) for t in (0.5, 2.0)
      for a in ("vertical", "bearing")),
]  # fmt: skip


def mount_spec(case: MountCase) -> tuple[BlockSpec, Plan]:
    """The block of :func:`case_spec` (the six-position cases with S± drift), tilted by the case's angle."""
    base, _ = case_spec(PLAN_CASES[2] if case.plan == "six-position" else PLAN_CASES[1])
    true = drifted(
        base.lab,
        np.array([-122.0, 85.0, 40.0]) * UG,
        np.array([1.2, -1.8, 0.9]) * DEG_PER_H,
        *(() if case.plan != "six-position" else (base.true.accel.scale_pos / base.lab.accel.scale_pos - 1,
                                                  base.true.accel.scale_neg / base.lab.accel.scale_neg - 1)),
    )  # fmt: skip
    C = tilted(base.C_bt, case.tilt_deg)
    spec = replace(spec_at(replace(base, true=true), C))
    mount = None if case.mount_arcsec is None else case.mount_arcsec * ARCSEC
    return spec, builtin_plan(case.plan, C, mount_sigma_rad=mount)


def run_mount_case(case: MountCase, sessions: int, seed0: int) -> dict[str, object]:
    """Over the sessions of a case: the z of every written correction (along each observable
    direction of f_b and g_b, per axis of the S±), σ/RMS per group, the horizontal f_b's RMS and
    its plan bound where it is observable, the largest horizontal part of a written f_b where it
    is not (tangent frame), and the sessions a pose check refused."""
    spec, plan = mount_spec(case)
    info = plan_information(plan, spec.site, spec.C_bt, spec.noise, STAGE_S, ALIGN_S)
    z: dict[str, list[float]] = {"f": [], "g": [], "s": []}
    e2: dict[str, list[float]] = {"f": [], "g": [], "s": []}
    s2: dict[str, list[float]] = {"f": [], "g": [], "s": []}
    horizontal: list[NDArray[np.float64]] = []
    refused, f_dirs, written_h = 0, 3, 0.0
    for s in range(sessions):
        recs, turns, att = slewed_session(spec, plan, seed0 + s, case.about)
        est = PlanEstimator(spec.lab, spec.site, spec.dt, Countdown(plan.total_stages, STAGE_S), plan)
        try:
            e = run_on_dwells(est, [(r.dv_raw, r.dth_raw) for r in recs], ALIGN_S, turns)
        except PoseNotReachedError:
            refused += 1
            continue
        if e.scale_observable.any():
            e = e.with_scale_written()
        t = truth(spec.lab, spec.true, recs[0].turn_on)
        for which in ("f", "g"):
            D, v, sig = e.along_observable(which)
            err = v - D @ t[which]
            z[which] += list(err / sig)
            e2[which] += list(err**2)
            s2[which] += list(sig**2)
        so = e.scale_observable
        if so.any():
            err = np.r_[e.scale_pos - t["s+"], e.scale_neg - t["s-"]][so]
            sig = np.r_[e.scale_pos_sigma, e.scale_neg_sigma][so]
            z["s"] += list(err / sig)
            e2["s"] += list(err**2)
            s2["s"] += list(sig**2)
        D = e.observability.directions_b("f")
        f_dirs = min(f_dirs, D.shape[0])
        written = e.observable_corrections().f_b
        h_t = att[0] @ written  # in the tangent frame of the first pose
        if D.shape[0] < 3:
            written_h = max(written_h, float(np.hypot(h_t[0], h_t[1])))
        else:
            horizontal.append((att[0] @ (written - t["f"]))[:2])
    up = att[0][2]
    horiz_bound = float(np.sqrt(np.mean((np.eye(3) - np.outer(up, up)) @ info.bounds.f**2) * 1.5))
    return {
        "z": {k: np.array(v) for k, v in z.items()},
        "sigma_over_rms": {k: math.sqrt(np.mean(s2[k]) / np.mean(e2[k])) if e2[k] else math.nan for k in e2},
        "f_dirs": f_dirs,
        "refused": refused,
        "horizontal_rms": float(np.sqrt(np.mean(np.square(horizontal)))) if horizontal else math.nan,
        "horizontal_bound": horiz_bound,
        "written_h": written_h,
    }


def mount_main(sessions: int) -> int:
    t0, c0 = time.time(), time.process_time()
    print(f"{sessions} seeded sessions per case; flip 2 + 2 stages, six-position and elevation 1 stage a pose,")
    print(f"of {STAGE_S:g} s, {ALIGN_S:g} s alignment; tactical noise; resolver 2″ on the angle; each slew at 3 °/s")
    print("simulated through the block's gyros and measured as the session measures it. 'about the vertical':")
    print("the commanded tangent axis (as the console says); 'about the bearing': the block's own nearest axis.")
    print(f"A z-score RMS from {sessions} sessions is known to ±{100 / math.sqrt(2 * sessions):.0f} % (1σ).\n")
    rows = []
    z3 = n_all = 0
    for k, case in enumerate(MOUNT_CASES):
        r = run_mount_case(case, sessions, 70_000 + 1000 * k)
        z = r["z"]
        ratio = r["sigma_over_rms"]
        assert isinstance(z, dict) and isinstance(ratio, dict)
        every = np.concatenate(list(z.values()))
        z3 += int(np.sum(np.abs(every) > 3.0))
        n_all += every.size
        fh = (
            f"{r['horizontal_rms'] / UG:.1f} / {r['horizontal_bound'] / UG:.1f}"
            if r["f_dirs"] == 3
            else f"not separable (≤ {r['written_h'] / UG:.2g})"
        )
        rows.append([
            case.name,
            f"{r['refused']}/{sessions}",
            str(r["f_dirs"]),
            f"{math.sqrt(np.mean(every**2)):.2f}" if every.size else "-",
            f"{np.max(np.abs(every)):.2f}" if every.size else "-",
            f"{int(np.sum(np.abs(every) > 3.0))} / {every.size * Z3_RATE:.1f} of {every.size}",
            " / ".join("-" if math.isnan(ratio[g]) else f"{ratio[g]:.2f}" for g in ("f", "g", "s")),
            fh,
        ])  # fmt: skip
    heads = ["case", "refused", "f_b dirs", "RMS z", "max |z|", "|z| > 3: seen / expected", "σ/RMS f, g, S±",
             "horizontal f_b µg: RMS / bound"]  # fmt: skip
    print(table(heads, rows))
    print(
        f"\nOver every case: |z| > 3 in {z3} of {n_all} draws, {n_all * Z3_RATE:.1f} expected of a Gaussian "
        f"(P(|z| > 3) = {100 * Z3_RATE:.2f} %; Poisson 1σ {math.sqrt(n_all * Z3_RATE):.1f})."
    )
    print(f"\n({time.time() - t0:.0f} s, {time.process_time() - c0:.0f} s of CPU)")
    return 0


# --- an external six-position calibration of the same dwells: imucal's Ferraris calibration


@dataclass(frozen=True)
class SixPositionCompared:
    """One session's six-position dwells calibrated twice, per body axis (relative, and m/s²):
    ours, the mean scale correction ``(s+ + s-)/2`` and the up/down bias ``f_b + g (s+ - s-)/2``
    with their 1σ from the fit's covariance, the same two from the external Ferraris calibration
    (``1 - K_a``, ``-b_a``), and the truth."""

    s_pos: NDArray[np.float64]
    s_neg: NDArray[np.float64]
    mean_scale: NDArray[np.float64]
    mean_scale_sigma: NDArray[np.float64]
    updown_bias: NDArray[np.float64]
    updown_bias_sigma: NDArray[np.float64]
    ext_mean_scale: NDArray[np.float64]
    ext_updown_bias: NDArray[np.float64]
    true_mean_scale: NDArray[np.float64]
    true_updown_bias: NDArray[np.float64]
    tilt_rad: NDArray[np.float64]


def dwell_axes(attitudes: list[NDArray[np.float64]]) -> dict[str, int]:
    """Which dwell puts each body axis up (``x_p``) and down (``x_a``), imucal's names, from the
    dwells' attitudes (the body axis nearest up; a first dwell of the block's own pose is left out
    when another dwell puts the same axis up)."""
    out: dict[str, int] = {}
    for k, C in enumerate(attitudes):  # a later dwell with the same axis up is the levelled one
        i = int(np.argmax(np.abs(C[2])))
        out["xyz"[i] + ("_p" if C[2][i] > 0 else "_a")] = k
    if len(out) != 6:
        raise ValueError(f"the dwells put {sorted(out)} up: six positions need each axis up and down")
    return out


def ferraris(
    f_dwells: list[NDArray[np.float64]], attitudes: list[NDArray[np.float64]], g: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """imucal's Ferraris calibration (``FerrarisCalibration.compute``) of the specific force of
    each dwell (``f_dwells[k]``: samples × 3, m/s², lab-compensated) at gravity ``g``: its scale
    ``K_a`` (diagonal) and bias ``b_a`` (m/s²). Its gyro part needs 360° turns about each axis the
    plan does not make: it is given the still dwells for them and its gyro answer is not used."""
    from imucal import FerrarisCalibration, FerrarisSignalRegions

    where = dwell_axes(attitudes)
    regions = {}
    for name, k in where.items():
        regions[f"acc_{name}"] = f_dwells[k]
        regions[f"gyr_{name}"] = np.zeros_like(f_dwells[k])
    for a in "xyz":
        regions[f"acc_{a}_rot"] = f_dwells[where[f"{a}_p"]]
        regions[f"gyr_{a}_rot"] = np.full_like(f_dwells[where[f"{a}_p"]], -1.0)
    cal = FerrarisCalibration(grav=g).compute(
        FerrarisSignalRegions(**regions), sampling_rate_hz=100.0, from_acc_unit="m/s^2", from_gyr_unit="deg/s"
    )
    return np.diag(cal.K_a).copy(), np.asarray(cal.b_a, dtype=float).copy()


Calibration = Callable[
    [list[NDArray[np.float64]], list[NDArray[np.float64]], float], tuple[NDArray[np.float64], NDArray[np.float64]]
]
"""A six-position calibration as :func:`ferraris` is: ``(f_dwells, attitudes, g) -> (K_a diagonal, b_a)``."""


def compare_six_position(
    spec: BlockSpec, plan: Plan, seed: int, about: str | None, external: Calibration | None = None
) -> SixPositionCompared:
    """One session of the six-position ``plan`` (still dwells at the commanded poses when ``about``
    is None, else slewed :func:`slewed_session`), fitted by the plan fit and calibrated by
    ``external`` (default: imucal's, :func:`ferraris`)."""
    if about is None:
        recs = simulate_plan(spec, plan, seed)
        att = true_attitudes(plan, spec.C_bt, np.random.default_rng(seed))
        est = PlanEstimator(spec.lab, spec.site, spec.dt, Countdown(plan.total_stages, STAGE_S), plan,
                            C_bt_nominal=spec.C_bt)  # fmt: skip
        e = run_on_dwells(est, [(r.dv_raw, r.dth_raw) for r in recs], ALIGN_S)
    else:
        recs, turns, att = slewed_session(spec, plan, seed, about)
        est = PlanEstimator(spec.lab, spec.site, spec.dt, Countdown(plan.total_stages, STAGE_S), plan)
        e = run_on_dwells(est, [(r.dv_raw, r.dth_raw) for r in recs], ALIGN_S, turns)
    g = spec.site.g
    info = e.information
    assert info is not None and e.scale_observable.all()
    P = info.bounds.covariance  # [f_b, g_b, s+, s-], the fit's own
    f, sp, sn = e.bias_f_b, e.scale_pos, e.scale_neg
    J_s = np.zeros((3, 12))
    J_b = np.zeros((3, 12))
    J_s[:, 6:9] = J_s[:, 9:12] = 0.5 * np.eye(3)
    J_b[:, 0:3] = np.eye(3)
    J_b[:, 6:9], J_b[:, 9:12] = 0.5 * g * np.eye(3), -0.5 * g * np.eye(3)
    f_dwells = [compensate(r.dv_raw, r.dth_raw, spec.dt, spec.lab)[0] / spec.dt for r in recs]
    K, b = (external or ferraris)(f_dwells, att, g)
    t = truth(spec.lab, spec.true, recs[0].turn_on)
    return SixPositionCompared(
        sp, sn,
        (sp + sn) / 2, np.sqrt(np.diag(J_s @ P @ J_s.T)),
        f + g * (sp - sn) / 2, np.sqrt(np.diag(J_b @ P @ J_b.T)),
        1.0 - K, -b,
        (t["s+"] + t["s-"]) / 2, t["f"] + g * (t["s+"] - t["s-"]) / 2,
        _pose_tilts(att),
    )  # fmt: skip


def _pose_tilts(att: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    """Per body axis, the largest angle between it and the vertical in the dwells Ferraris takes
    as that axis up or down (rad): what its model assumes is 0."""
    where = dwell_axes(att)
    out = np.zeros(3)
    for name, k in where.items():
        i = "xyz".index(name[0])
        out[i] = max(out[i], math.acos(min(1.0, abs(float(att[k][2][i])))))
    return out


EXTERNAL_CASES: list[tuple[str, MountCase | None]] = [
    ("six-position, square, mount stated 2″ (still dwells)", None),
    *((c.name, c) for c in MOUNT_CASES if c.plan == "six-position"),
]


def external_main(sessions: int) -> int:
    try:
        import imucal
    except ImportError:
        print("--external needs imucal (the bench extra): pip install -e '.[bench]'", file=sys.stderr)
        return 2
    t0, c0 = time.time(), time.process_time()
    print("The six-position dwells of each session calibrated twice: by the plan fit and by imucal")
    print(f"{imucal.__version__}'s FerrarisCalibration.compute on the same dwells' lab-compensated specific force.")
    print("Ferraris takes one scale per axis: the comparable figures are the mean scale correction (S+ + S-)/2")
    print("(its 1 - K_a) and the up/down bias f_b + g (S+ - S-)/2 (its -b_a); Δ is ours minus its, in ppm or µg and")
    print(f"in our σ of the figure. {sessions} seeded sessions a case.\n")
    summary = []
    for j, (name, mc) in enumerate(EXTERNAL_CASES):
        if mc is None:
            spec, plan = case_spec(PLAN_CASES[2])
        else:
            spec, plan = mount_spec(mc)
        rows = []
        dz_s, dz_b, ez_s, ext_err, tilts = [], [], [], [], []
        for s in range(sessions):
            seed = 90_000 + 1000 * j + s
            r = compare_six_position(spec, plan, seed, None if mc is None else mc.about)
            d_s = (r.mean_scale - r.ext_mean_scale) / r.mean_scale_sigma
            d_b = (r.updown_bias - r.ext_updown_bias) / r.updown_bias_sigma
            dz_s += list(d_s)
            dz_b += list(d_b)
            ez_s += list((r.mean_scale - r.true_mean_scale) / r.mean_scale_sigma)
            ext_err += list(r.ext_mean_scale - r.true_mean_scale)
            tilts += list(r.tilt_rad)
            for i in range(3):
                rows.append([
                    str(seed), "XYZ"[i],
                    f"{r.s_pos[i] / PPM:+.1f} / {r.s_neg[i] / PPM:+.1f}",
                    f"{r.mean_scale[i] / PPM:+.1f} ± {r.mean_scale_sigma[i] / PPM:.1f}",
                    f"{r.ext_mean_scale[i] / PPM:+.1f}",
                    f"{(r.mean_scale[i] - r.ext_mean_scale[i]) / PPM:+.2f} ({d_s[i]:+.2f} σ)",
                    f"{(r.updown_bias[i] - r.ext_updown_bias[i]) / UG:+.2f} ({d_b[i]:+.2f} σ)",
                ])  # fmt: skip
        print(f"### {name}\n")
        print(table(["seed", "axis", "our S+ / S- ppm", "our (S+ + S-)/2 ppm", "Ferraris 1 - K_a ppm",
                     "Δ scale ppm (in σ)", "Δ up/down bias µg (in σ)"], rows))  # fmt: skip
        print()
        summary.append([
            name,
            f"{math.sqrt(np.mean(np.square(dz_s))):.2f}", f"{np.max(np.abs(dz_s)):.2f}",
            f"{math.sqrt(np.mean(np.square(dz_b))):.2f}", f"{np.max(np.abs(dz_b)):.2f}",
            f"{math.sqrt(np.mean(np.square(ez_s))):.2f}",
            f"{math.sqrt(np.mean(np.square(ext_err))) / PPM:.1f}",
            f"{math.degrees(max(tilts)):.3f}",
        ])  # fmt: skip
    print("### Summary\n")
    print(table(["case", "Δ scale RMS σ", "max |Δ| σ", "Δ bias RMS σ", "max |Δ| σ", "ours − truth: scale RMS z",
                 "Ferraris − truth: scale RMS ppm", "largest axis tilt in a ±g dwell °"], summary))  # fmt: skip
    print(f"\n({time.time() - t0:.0f} s, {time.process_time() - c0:.0f} s of CPU)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
