"""What a pose plan will make observable and its Cramér–Rao bounds before the session, from the
fit's own equations at the plan's commanded attitudes (:func:`plan_information`), and the lines
that tell people (:func:`describe_plan`); docs/method.md §8."""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.plan import Plan
from sinsbench.core.site import Site
from sinsbench.core.units import DEG_PER_H, PPM, UG
from sinsbench.estimators.dwells.config import PlanConfig
from sinsbench.estimators.dwells.equations import PlanInformation, _prior, _summarise, _system
from sinsbench.estimators.dwells.ties import Layout, MeasuredTurn, models_scale, plan_ties, slew_turn


class NoiseDensities(Protocol):
    """White-noise densities of a sensor (what :func:`plan_information` needs; the simulator's
    ``NoiseModel`` is one). ``accel_vrw`` in m/s/√s, ``gyro_arw`` in rad/√s."""

    @property
    def accel_vrw(self) -> float: ...

    @property
    def gyro_arw(self) -> float: ...


def plan_information(
    plan: Plan,
    site: Site,
    C_bt0: NDArray[np.float64],
    noise: NoiseDensities,
    stage_seconds: float,
    align_seconds: float = 0.0,
    config: PlanConfig | None = None,
    gyro_turns: bool = True,
) -> PlanInformation:
    """What ``plan`` will make observable and the Cramér–Rao bounds of every correction, before
    the session: the fit's own equations at the plan's commanded attitudes from ``C_bt0``, with
    white noise of densities ``noise`` over each dwell's still time (its stages of
    ``stage_seconds`` s, the first dwell also ``align_seconds`` s). The azimuth is the site's
    (0 where it has none: then the first heading is free, as when gyrocompassing). ``gyro_turns``:
    the turns are measured by the gyros through each slew (at :attr:`PlanConfig.slew_rate_rad_s`),
    as a session measures them; False: only what the plan states ties the poses."""
    cfg = config or PlanConfig()
    att = plan.attitudes(C_bt0)
    lay = Layout(plan.poses, models_scale(att) if cfg.scale is None else cfg.scale, plan.mount_sigma_rad is not None)
    g = site.g
    az = site.azimuth_rad if site.azimuth_rad is not None else 0.0
    w_t = site.w_ie_t(az)
    T = [d.stages * stage_seconds + (align_seconds if i == 0 else 0.0) for i, d in enumerate(plan.dwells)]
    f = [C.T @ np.array([0.0, 0.0, g]) for C in att]
    var = [np.r_[np.full(3, noise.accel_vrw**2 / t), np.full(3, noise.gyro_arw**2 / t)] for t in T]
    if not all(np.all(v > 0) and np.all(np.isfinite(v)) for v in var):
        raise ValueError("the noise densities must be positive numbers (accel_vrw m/s/√s, gyro_arw rad/√s)")
    prior = _prior(lay, site.azimuth_rad is not None, cfg, plan.mount_sigma_rad)
    measured: list[MeasuredTurn | None] = [None]
    for k in range(1, plan.poses):
        phi_b = att[k - 1].T @ plan.turn_for(k)
        seconds = float(np.linalg.norm(phi_b)) / cfg.slew_rate_rad_s
        measured.append(slew_turn(phi_b, seconds, noise.gyro_arw) if gyro_turns else None)
    ties = plan_ties(plan, C_bt0, measured, w_ie_t=w_t)
    pos, neg = [np.maximum(x, 0.0) for x in f], [np.minimum(x, 0.0) for x in f]
    A, _ = _system(att, ties, f, [C.T @ w_t for C in att], pos, neg, var, g, w_t, prior, lay)
    P = np.asarray(np.linalg.inv(A), dtype=np.float64)
    return _summarise(P, prior, lay, cfg, float(sum(T)))


def describe_plan(plan: Plan, info: PlanInformation, stage_seconds: float, align_seconds: float = 0.0) -> list[str]:
    """Lines for people, printed before the session: the dwells, the total still time, what the
    plan makes observable and the bounds (µg, °/h, ppm)."""
    obs, b = info
    lines = [
        f"plan {plan.name}: {plan.poses} pose{'s' if plan.poses > 1 else ''}, {plan.total_stages} stage"
        f"{'s' if plan.total_stages > 1 else ''} × {stage_seconds:g} s + {align_seconds:g} s alignment = "
        f"{plan.seconds(stage_seconds, align_seconds):g} s still (slews and settling not counted)"
    ]
    for i, d in enumerate(plan.dwells):
        if d.turn_t is None:
            lines.append(f"  pose 1 {d.label!r}: {d.stages} stage(s) where the block stands")
            continue
        turn = ", ".join(f"{math.degrees(float(v)):.1f}" for v in d.turn_t)
        sig = "estimated" if d.turn_sigma_rad is None else f"±{d.turn_sigma_rad * 206264.806:.1f}″"
        lines.append(f"  pose {i + 1} {d.label!r}: turn [{turn}]° (tangent, {sig}), {d.stages} stage(s)")

    def axes(flags: NDArray[np.bool_]) -> str:
        names = [a for a, ok in zip("XYZ", flags, strict=True) if ok]
        return ", ".join(names) if names else "none"

    def row(name: str, flags: NDArray[np.bool_], sig: NDArray[np.float64], unit: float, uname: str, dirs: int) -> str:
        vals = ", ".join(f"{v / unit:.3g}" for v in sig)
        return f"  {name}: observable along {dirs} direction(s), axes {axes(flags)}; bound 1σ X, Y, Z [{vals}] {uname}"

    lines.append(row("accelerometer f_b", obs.f_axes, b.f, UG, "µg", obs.f.shape[0]))
    lines.append(row("gyro g_b", obs.g_axes, b.g, DEG_PER_H, "°/h", obs.g.shape[0]))
    if obs.s_pos.shape[0] or np.all(np.isfinite(b.s_pos)):
        lines.append(row("scale S+", obs.s_pos_axes, b.s_pos, PPM, "ppm", obs.s_pos.shape[0]))
        lines.append(row("scale S-", obs.s_neg_axes, b.s_neg, PPM, "ppm", obs.s_neg.shape[0]))
    else:
        lines.append("  scale factors: not modelled (the plan does not put every axis up and down)")
    return lines
