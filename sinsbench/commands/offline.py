"""``sinsbench offline``: simulate a scenario's block and estimate on its record, no link."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from typing import TYPE_CHECKING

from sinsbench.commands.common import FilePath, add_profile_option, integer
from sinsbench.core.countdown import Countdown, check_countdown
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.errors import EXIT_OK

if TYPE_CHECKING:
    from rich.console import Console


def add_parser(sub: argparse._SubParsersAction) -> None:
    off = sub.add_parser("offline", help="simulate a scenario's block and run the pre-launch estimate on its record")
    off.add_argument("scenario", action=FilePath, help="shipped scenario name or path to a scenario TOML file")
    off.add_argument("--seed", type=integer(0, 2**63 - 1), help="override the scenario's seed")
    off.add_argument("--stages", type=int, default=3, help="chained stages (default 3)")
    off.add_argument("--stage-seconds", type=float, default=60.0, help="stage length, s (default 60)")
    off.add_argument("--mark-seconds", type=float, default=6.0, help="mark interval, s (default 6)")
    off.add_argument("--estimator", choices=("batch", "paper"), default="batch", help="estimator (default batch)")
    off.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    add_profile_option(off, "device profile whose [noise] wander spec the batch fit carries (default sins-r1)")
    off.set_defaults(run=run)


TERMS = ("f_b X", "f_b Y", "f_b Z", "g_b X", "g_b Y", "g_b Z")


def worse_reasons(
    lab_m: float,
    corrected_m: float,
    truth_m: float,
    sigma_m: float,
    vibrating: bool,
    unobservable: list[str],
    off: list[str],
) -> list[str]:
    """Why the corrections made the navigation worse (``corrected_m > lab_m``), for people.

    Args:
        lab_m, corrected_m: final radial error with the lab set alone and with the corrections, m.
        truth_m: the same with the injected truth (its observable terms, as a session writes), m.
        sigma_m: 1σ of ``corrected_m`` from the corrections' own uncertainty, m.
        vibrating: the block vibrates during the navigation.
        unobservable: terms the pose cannot observe (written as 0).
        off: observable terms more than 3σ from the truth, with their error/σ.
    """
    why = []
    if abs(corrected_m - truth_m) <= 2.0 * sigma_m:
        why.append(
            f"within the noise of one run: the corrections' own 1σ moves this error by ±{sigma_m:.2f} m, "
            f"and with the injected truth it would be {truth_m:.2f} m"
        )
    else:
        why.append(
            f"more than 2σ (±{sigma_m:.2f} m) from what the injected truth gives ({truth_m:.2f} m): "
            "the estimate itself is off"
            + (f" ({', '.join(off)} from the truth)" if off else "")
        )
    if truth_m >= 0.5 * lab_m:
        why.append(
            f"most of this error is not a bias the corrections remove: with the injected truth it is still "
            f"{truth_m / lab_m:.0%} of the lab-only error"
        )
    if vibrating:
        why.append(
            "the block vibrates during the navigation: asymmetric scale factors rectify the vibration into a "
            "bias that comes and goes with it, which no still-pose correction holds"
        )
    if unobservable:
        why.append(f"{', '.join(unobservable)} cannot be observed in this pose and were not corrected (written as 0)")
    return why


def run(args: argparse.Namespace, out: Console) -> int:
    import numpy as np
    from rich.table import Table

    from sinsbench.core.coefficients import Corrections
    from sinsbench.core.evaluation import radial_error_sigma, stationary_navigation
    from sinsbench.estimators.batch import BatchConfig, estimate_batch
    from sinsbench.estimators.paper import estimate_paper
    from sinsbench.files.device_profile import load_profile
    from sinsbench.session.records import jsonable
    from sinsbench.session.result import AlignmentResult, CorrectionsResult
    from sinsbench.session.review import wander_beyond_dict, wander_warnings
    from sinsbench.sim.physics import simulate
    from sinsbench.sim.scenarios import load_scenario

    sc = load_scenario(args.scenario)
    wander = load_profile(args.profile).noise.wander  # the block's specified wander, as a session's estimator has it
    check_countdown(sc.align_seconds, args.stages, args.stage_seconds, args.mark_seconds)  # bounded, whole marks
    config = Countdown(stages=args.stages, stage_seconds=args.stage_seconds, mark_seconds=args.mark_seconds)
    seed = sc.seed if args.seed is None else args.seed
    rec = simulate(sc.spec, sc.duration_s, seed)
    spec = sc.spec
    if args.estimator == "paper":
        est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, sc.align_seconds, config)
    else:  # the block's LSBs (the batch estimator's noise floor) and the profile's specified wander
        bc = BatchConfig(lsb=(spec.dv_lsb, spec.dth_lsb), **asdict(wander))
        est = estimate_batch(  # with the temperature per sample, as the UART frames carry it
            rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, sc.align_seconds, config, bc, rec.temperature_c
        )
    end = sc.align_seconds + config.stages * config.stage_seconds
    nav_s = rec.n * rec.dt - end
    nav: dict[str, float] = {}
    why: list[str] = []
    c, tr = est.corrections, rec.truth
    if nav_s >= 1.0:
        written = est.observable_corrections()
        for label, corr in (("lab set only", None), ("with corrections", written)):
            sol = stationary_navigation(rec.dv_raw, rec.dth_raw, rec.dt, sc.spec.lab, sc.spec.site, corr, end, nav_s)
            nav[label] = float(sol.radial_error[-1])
        if nav["with corrections"] > nav["lab set only"]:
            obs = np.r_[est.f_observable_b, est.g_observable_b].astype(bool)
            x_true = np.where(obs, np.r_[tr.f_b, tr.g_b], 0.0)
            sol = stationary_navigation(
                rec.dv_raw, rec.dth_raw, rec.dt, sc.spec.lab, sc.spec.site,
                Corrections(x_true[:3], x_true[3:]), end, nav_s,
            )
            nav["with the injected truth"] = float(sol.radial_error[-1])
            sig6 = np.r_[est.f_sigma_b, est.g_sigma_b]
            cov = est.covariance if est.covariance is not None else np.diag(sig6**2)
            cov = np.where(np.outer(obs, obs), cov, 0.0)  # terms written as 0 carry no uncertainty
            nav["corrections 1σ"] = radial_error_sigma(
                lambda c: stationary_navigation(rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, c, end, nav_s),
                written,
                cov,
            )
            z = (np.r_[c.f_b, c.g_b] - np.r_[tr.f_b, tr.g_b]) / np.where(sig6 > 0, sig6, np.inf)
            vib = any(v.start_s < end + nav_s and v.start_s + v.duration_s > end for v in sc.spec.vibrations)
            why = worse_reasons(
                nav["lab set only"],
                nav["with corrections"],
                nav["with the injected truth"],
                nav["corrections 1σ"],
                vib,
                [t for t, o in zip(TERMS, obs, strict=True) if not o],
                [f"{t} {zi:+.1f}σ" for t, zi, o in zip(TERMS, z, obs, strict=True) if o and abs(zi) > 3.0],
            )
    if args.json:
        # the session result's own parts (sinsbench.session.result), with what a session writes by
        # default (the observable projection) and the injected truth beside each triad
        corrections = CorrectionsResult.from_estimate(est, est.observable_corrections()).to_dict()
        corrections["f_b"]["truth_m_s2"] = tr.f_b
        corrections["g_b"]["truth_rad_s"] = tr.g_b
        doc = {
            "scenario": sc.name,
            "seed": seed,
            "estimator": est.estimator,
            "temperature_term": est.temperature_term,
            "corrections": corrections,
            "alignment": AlignmentResult.from_alignment(est.alignment).to_dict(),
            "navigation_radial_error_m": {"seconds": nav_s, **nav},
            "navigation_worse_with_corrections": bool(why),
            "navigation_why_worse": why,
            "wander_spec": wander.described() if args.estimator == "batch" else None,
            "wander_beyond_spec": wander_beyond_dict(est),
            "warnings": wander_warnings(est, wander),
        }
        out.print_json(json.dumps(doc, default=jsonable))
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
    if args.estimator == "batch":
        out.print(f"specified wander ({args.profile}): {wander.text()}")
        for w in wander_warnings(est, wander):
            out.print(f"[yellow]warning:[/] {w}", markup=True, highlight=False)
    if nav:
        out.print(
            f"radial position error after {nav_s:g} s of stationary navigation: "
            f"lab set only: {nav['lab set only']:.2f} m, with corrections: {nav['with corrections']:.2f} m"
        )
    if why:
        worse = nav["with corrections"] - nav["lab set only"]
        out.print(f"[yellow]the corrections made this navigation worse by {worse:.2f} m.[/] Why:")
        for line in why:
            out.print(f"  - {line}")
    return EXIT_OK
