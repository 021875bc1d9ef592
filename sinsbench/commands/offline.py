"""``sinsbench offline``: simulate a scenario's block and estimate on its record, no link."""

from __future__ import annotations

import argparse
import json

import numpy as np
from rich.console import Console
from rich.table import Table

from ..batch_estimator import BatchConfig, estimate_batch
from ..countdown import check_countdown
from ..evaluation import stationary_navigation
from ..paper_estimator import PaperConfig, estimate_paper
from ..scenarios import load_scenario
from ..simulation import simulate
from ..units import DEG_PER_H, MG
from .common import EXIT_OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    off = sub.add_parser("offline", help="simulate a scenario's block and run the pre-launch estimate on its record")
    off.add_argument("scenario", help="shipped scenario name or path to a scenario TOML file")
    off.add_argument("--seed", type=int, help="override the scenario's seed")
    off.add_argument("--stages", type=int, default=3, help="chained stages (default 3)")
    off.add_argument("--stage-seconds", type=float, default=60.0, help="stage length, s (default 60)")
    off.add_argument("--mark-seconds", type=float, default=6.0, help="mark interval, s (default 6)")
    off.add_argument("--estimator", choices=("batch", "paper"), default="batch", help="estimator (default batch)")
    off.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    off.set_defaults(run=run)


def run(args: argparse.Namespace, out: Console) -> int:
    sc = load_scenario(args.scenario)
    check_countdown(sc.align_seconds, args.stages, args.stage_seconds, args.mark_seconds)  # bounded, whole marks
    config = PaperConfig(stages=args.stages, stage_seconds=args.stage_seconds, mark_seconds=args.mark_seconds)
    seed = sc.seed if args.seed is None else args.seed
    rec = simulate(sc.spec, sc.duration_s, seed)
    if args.estimator == "paper":
        est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, sc.spec.lab, sc.spec.site, sc.align_seconds, config)
    else:
        bcfg = BatchConfig(config.stages, config.stage_seconds, config.mark_seconds)
        est = estimate_batch(rec.dv_raw, rec.dth_raw, rec.dt, sc.spec.lab, sc.spec.site, sc.align_seconds, bcfg)
    end = sc.align_seconds + config.stages * config.stage_seconds
    nav_s = rec.n * rec.dt - end
    nav = {}
    if nav_s >= 1.0:
        for label, corr in (("lab set only", None), ("with corrections", est.observable_corrections())):
            sol = stationary_navigation(rec.dv_raw, rec.dth_raw, rec.dt, sc.spec.lab, sc.spec.site, corr, end, nav_s)
            nav[label] = float(sol.radial_error[-1])
    c, tr = est.corrections, rec.truth
    if args.json:
        doc = {
            "scenario": sc.name,
            "seed": seed,
            "estimator": est.estimator,
            "corrections": {
                "f_b": {
                    "value_m_s2": c.f_b.tolist(),
                    "sigma_m_s2": est.f_sigma_b.tolist(),
                    "observable": est.f_observable_b.tolist(),
                    "truth_m_s2": tr.f_b.tolist(),
                },
                "g_b": {
                    "value_rad_s": c.g_b.tolist(),
                    "sigma_rad_s": est.g_sigma_b.tolist(),
                    "observable": est.g_observable_b.tolist(),
                    "truth_rad_s": tr.g_b.tolist(),
                },
            },
            "alignment": {"method": est.alignment.method, "azimuth_rad": est.alignment.azimuth_rad},
            "navigation_radial_error_m": {"seconds": nav_s, **nav},
        }
        out.print_json(json.dumps(doc))
        return EXIT_OK
    out.print(f"[bold]{sc.name}[/]: {sc.description}")
    out.print(
        f"seed {seed}, {rec.n} samples at {1 / rec.dt:g} Hz, alignment {est.alignment.method} "
        f"(azimuth {np.degrees(est.alignment.azimuth_rad):.3f}°), {config.stages} × {config.stage_seconds:g} s"
    )
    title = "paper's estimator, stage-3 cumulative" if args.estimator == "paper" else "batch estimator, all still data"
    t = Table(title=f"pre-launch corrections ({title})")
    for col in ("term", "estimate", "1σ", "injected truth", "error / σ", "observable"):
        t.add_column(col, justify="right")
    for name, vals, sig, truth, obs, unit, scale in (
        ("f_b", c.f_b, est.f_sigma_b, tr.f_b, est.f_observable_b, "mg", MG),
        ("g_b", c.g_b, est.g_sigma_b, tr.g_b, est.g_observable_b, "°/h", DEG_PER_H),
    ):
        for i, ax in enumerate("XYZ"):
            z = (vals[i] - truth[i]) / sig[i] if sig[i] > 0 else float("inf")
            t.add_row(
                f"{name} {ax}",
                f"{vals[i] / scale:+.4f} {unit}",
                f"{sig[i] / scale:.4f} {unit}",
                f"{truth[i] / scale:+.4f} {unit}",
                f"{z:+.2f}",
                "yes" if obs[i] else "[yellow]no[/]",
            )
    out.print(t)
    if nav:
        out.print(
            f"radial position error after {nav_s:g} s of stationary navigation: "
            + ", ".join(f"{k}: {v:.2f} m" for k, v in nav.items())
        )
    return EXIT_OK
