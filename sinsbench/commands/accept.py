"""``sinsbench accept SCENARIO... [--report DIR]``: named scenarios end to end against the virtual
block — a whole session each, then a check against the simulator's truth — with a report.

A scenario passes when the session wrote its corrections, every observable correction lies
within 4σ of the truth, and the block, applying what it now holds, navigates (60 s, still)
with a smaller radial error than with its lab set alone.

A pose plan: the scenarios ``launcher-flip`` (the quiet block on a launcher that slews
180° in azimuth between two dwells, ``profiles/plans/launcher-flip.toml``) and ``bench-plan`` (on a
two-axis bench table, each body axis up and down, ``profiles/plans/bench-six.toml``) run their plan
with the virtual turntable at a launcher's 3 °/s; ``--plan`` runs every named scenario with one.
With a plan the truth is the block's in its launch pose (the last dwell, where the corrections are
written for), and the navigation check runs there, its azimuth the true one of a horizontal body
axis in that pose.

Deterministic per seed: the block waits with its stream off until the session starts it, so the
session takes the same samples whatever the machine's load, and the 60 s navigation check uses
the samples that follow the session's last stage (by sample number), not whatever the block had
streamed by the time the session ended.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sinsbench.commands.common import FilePath, FolderPath, integer
from sinsbench.core.units import DEG_PER_H, MG, PPM
from sinsbench.errors import EXIT_NOGO, EXIT_OK

if TYPE_CHECKING:
    import numpy as np
    from rich.console import Console

    from sinsbench.core.coefficients import Corrections
    from sinsbench.core.site import Site
    from sinsbench.sim.block import VirtualBlock

Z_LIMIT = 4.0

PLAN_SCENARIOS = {
    "launcher-flip": ("quiet", "launcher-flip"),
    "bench-plan": ("scale-drift", "bench-six"),  # S± drifted: the plan writes them into 0x2100
}
"""Acceptance scenarios that run a pose plan: name → (the block's scenario, the plan)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("accept", help="run named scenarios end to end against the virtual block and report")
    p.add_argument(
        "scenarios", nargs="+", action=FilePath, help="scenario names or files (quiet, paper-test-2, paper-test-3, ...)"
    )
    p.add_argument("--report", default="acceptance", action=FolderPath, help="report folder (default ./acceptance)")
    p.add_argument("--estimator", choices=("batch", "paper"), default="batch")
    p.add_argument(
        "--seed", type=integer(0, 2**63 - 1), help="override each scenario's seed (the same seed gives the same report)"
    )
    p.add_argument(
        "--plan",
        metavar="NAME|FILE",
        action=FilePath,
        help="run every scenario with this pose plan on the virtual turntable (launcher-flip, bench-plan: their own)",
    )
    p.add_argument(
        "--turntable", choices=("virtual",), default="virtual", help="what turns the block between a plan's poses"
    )
    p.set_defaults(run=run)


PLOTS_SKIPPED = "plots skipped: matplotlib is not installed (pip install 'sinsbench[plots]' to get them)"


def _launch_site(site: Site, C_bt: np.ndarray) -> Site:
    """The site as the block stands at ``C_bt`` after a plan: the body
    axis nearest the horizontal as the reference axis, with its true azimuth (the tangent frame of
    ``site`` is the one the block's physics runs in)."""
    import numpy as np

    k = int(np.argmin(np.abs(C_bt[2])))
    ref = np.zeros(3)
    ref[k] = 1.0
    p = C_bt @ ref  # its direction in the first pose's tangent frame (axis 1 at the site's azimuth)
    assert site.azimuth_rad is not None
    az = (site.azimuth_rad - math.atan2(p[1], p[0])) % (2 * math.pi)  # azimuth clockwise, axis 2 to the left
    return replace(site, azimuth_rad=az, reference_axis_b=ref)


def _one(
    name: str,
    folder: Path,
    estimator: str,
    seed: int | None = None,
    plan: str | None = None,
    config: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One scenario end to end; ``plan`` runs it as a pose plan on the virtual turntable, and
    ``config`` overrides the session's :class:`SessionConfig` fields (tests: a short session)."""
    from functools import partial

    import numpy as np

    from sinsbench.commands.common import make_link
    from sinsbench.core.coefficients import Corrections
    from sinsbench.core.evaluation import stationary_navigation
    from sinsbench.files.device_profile import load_profile
    from sinsbench.files.write_journal import journal_dir
    from sinsbench.session.records import RecordWriter, write_json_atomic
    from sinsbench.session.result import STATUS_WRITTEN
    from sinsbench.session.runner import Session, SessionConfig
    from sinsbench.sim.harness import connect, new_block
    from sinsbench.sim.scenarios import load_scenario
    from sinsbench.sim.turntable import UNPACED_LEAD_S, VirtualTurntable
    from sinsbench.sim.uart_server import IN_PROCESS_REPLY_TIMEOUT_S

    scenario, plan = PLAN_SCENARIOS.get(name, (name, plan))
    sc = load_scenario(scenario)
    if name in PLAN_SCENARIOS:
        sc = replace(sc, name=name, description=f"{sc.description}; plan {plan}")
    seed = sc.seed if seed is None else seed
    profile = load_profile()
    if sc.motion:
        motion: dict[str, Any] = dict(sc.motion)  # SI motion limits (floats) by ReviewLimits field
        profile = replace(profile, review=replace(profile.review, **motion))
    block = new_block(sc.spec, seed, "uart-pty", profile)
    # stream off until the session starts it: the same samples on every run
    block.write(*block.od.objects.stream_state, 0)
    cfg = SessionConfig(align_seconds=sc.align_seconds, estimator=estimator, yes=True, plan=plan)
    if config:
        cfg = replace(cfg, **config)
    make = partial(make_link, profile=profile, reply_timeout_s=IN_PROCESS_REPLY_TIMEOUT_S)
    with connect(block, "uart-pty", make) as h:
        record = RecordWriter(folder / "record", {"virtual_block": {"scenario": sc.name, "seed": seed}})
        h.link.start_capture(record.open_uart_capture())
        # each move from the block time the session has read, not from wherever the unpaced block has got to
        table = VirtualTurntable(block, start_lead_s=UNPACED_LEAD_S) if plan is not None else None
        result = Session(  # the virtual block has a real one's identity: its own journal folder
            h.link, profile, sc.spec.site, cfg, record, link_info={"kind": "uart"}, turntable=table,
            journal_dir=journal_dir(virtual=True),
        ).run()
        record.close()
        held = Corrections(np.asarray(block.prelaunch[:3]), np.asarray(block.prelaunch[3:]))
    site = sc.spec.site
    if plan is not None:  # the launch pose: its azimuth for the navigation
        site = _launch_site(site, block.attitude())
    stages = result.windows.stages
    if stages:  # the samples right after the session's last stage, by block time (no wrap in a session)
        block.skip_to(round(stages[-1].last[1] * 1e-6 * block.rate_hz))
    # the truth at the moment the corrections refer to: the end of the last stage (bias wander and
    # warm-up included, as `demo` compares), in the pose the block is in (a plan's launch pose),
    # for the coefficient set in the block's RAM (a plan session's S± written into 0x2100)
    ram = block.coefficients()
    truth = acceptance_truth(block, result.status == STATUS_WRITTEN and result.extra.get("scale_factors") is not None)
    after, _ = block.next_samples(round(120 * block.rate_hz))
    checks: list[str] = []
    ok = result.status == STATUS_WRITTEN
    if not ok:
        checks.append(f"session {result.status}: {result.message}")
    nav: dict[str, Any] = {}
    c = result.corrections
    if c is not None:
        val = np.r_[c.f_b.value, c.g_b.value]
        sig = np.r_[c.f_b.sigma, c.g_b.sigma]
        obs = np.r_[c.f_b.observable, c.g_b.observable].astype(bool)
        z = (val - np.r_[truth.f_b, truth.g_b]) / sig
        bad = [
            n
            for n, zi, o in zip(("f_b X", "f_b Y", "f_b Z", "g_b X", "g_b Y", "g_b Z"), z, obs, strict=True)
            if o and abs(zi) > Z_LIMIT
        ]
        if bad:
            ok = False
            checks.append(f"{', '.join(bad)} beyond {Z_LIMIT:g}σ of the truth")
        spec = block.spec
        dv, dth = (after.dv * spec.dv_lsb).astype(np.float64), (after.dth * spec.dth_lsb).astype(np.float64)
        for label, cs, corr in (("lab set only", spec.lab, None), ("with what the block holds", ram, held)):
            sol = stationary_navigation(dv, dth, block.dt, cs, site, corr, 60.0, 60.0)
            nav[label] = {
                "t_s": sol.t[::50],
                "radial_m": sol.radial_error[::50],
                "final_m": float(sol.radial_error[-1]),
            }
        if (
            result.status == STATUS_WRITTEN
            and nav["with what the block holds"]["final_m"] >= nav["lab set only"]["final_m"]
        ):
            ok = False
            checks.append("the corrected block does not navigate better")
        result.extra["acceptance_z"] = z  # each correction's error against the truth, in its σ
        sf = result.extra.get("scale_factors")
        if sf is not None and result.status == STATUS_WRITTEN:  # the S± the block now holds (0x2100), against the truth
            true_s = np.r_[spec.true.accel.scale_pos, spec.true.accel.scale_neg]
            held_s = np.r_[ram.accel.scale_pos, ram.accel.scale_neg]
            z_s = [
                (h - t) / (term["previous"] * term["sigma_ppm"] * PPM)
                for h, t, term in zip(held_s, true_s, sf["terms"], strict=True)
            ]
            bad_s = [t["name"] for t, zi in zip(sf["terms"], z_s, strict=True) if t["observable"] and abs(zi) > Z_LIMIT]
            if bad_s:
                ok = False
                checks.append(f"0x2100 {', '.join(bad_s)} beyond {Z_LIMIT:g}σ of the truth")
            result.extra["acceptance_z_scale"] = z_s
    if table is not None:
        result.extra["turn_starts_s"] = [s.time_s for s in table.slews]  # block time each move started at
        # (intended, actual) of a move the block had run more than the lead ahead of: not the same samples every run
        result.extra["late_turn_starts_s"] = list(table.late_starts)
    verdict = {
        "scenario": sc.name,
        "description": sc.description,
        "seed": seed,
        "plan": plan,
        "pass": ok,
        "checks": checks,
        "truth": {"f_b_m_s2": truth.f_b, "g_b_rad_s": truth.g_b},
        "navigation_60s": {k: v["final_m"] for k, v in nav.items()},
    }
    plot = _plot(folder, sc.name, nav)
    verdict["plot"] = plot
    write_json_atomic(folder / "verdict.json", verdict)
    write_json_atomic(folder / "session.json", result.to_dict())
    return {**verdict, "result": result}


def acceptance_truth(block: VirtualBlock, scale_written: bool) -> Corrections:
    """The corrections the session should have found, at the block's present (the end of the last
    stage once accept has skipped there): the RAM set's truth (:meth:`VirtualBlock.truth_now`).
    When the session wrote ``S±`` into 0x2100 (``scale_written``), the ``f_b`` it wrote is the bias
    alone, with the bias' own σ (:meth:`~sinsbench.estimators.dwells.PlanEstimate.with_scale_written`),
    and its truth is the RAM set's with the true ``S±`` — not the RAM set's own, which folds the
    written ``S±``' error in at the launch pose (−Z up: ``δS−Z · g``, 2–4σ of ``f_b Z`` on its own);
    the ``S±`` are checked against their truth by themselves."""
    from sinsbench.core.coefficients import CoefficientSet

    if not scale_written:
        return block.truth_now()
    ram, true = block.coefficients(), block.spec.true
    exact = replace(ram.accel, scale_pos=true.accel.scale_pos, scale_neg=true.accel.scale_neg)
    return block.truth_now(coefficients=CoefficientSet(exact, ram.gyro, ram.F))


def _plot(folder: Path, name: str, nav: dict[str, Any]) -> str | None:
    """Write ``navigation.png``; its name, or None when there is nothing to plot or no matplotlib."""
    if not nav:
        return None
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for label, d in nav.items():
        ax.plot(d["t_s"], d["radial_m"], label=label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("radial error E (m)")
    ax.set_title(f"{name}: 60 s still navigation after the session")
    ax.legend()
    fig.tight_layout()
    fig.savefig(folder / "navigation.png", dpi=100)
    plt.close(fig)
    return "navigation.png"


def _have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def run(args: argparse.Namespace, out: Console) -> int:
    import numpy as np
    from rich.markup import escape
    from rich.table import Table

    from sinsbench.session.records import write_json_atomic

    report = Path(args.report)
    report.mkdir(parents=True, exist_ok=True)
    rows = []
    verdicts = []
    for name in args.scenarios:
        out.print(f"[bold]{name}[/]: running the session on the virtual block ...")
        v = _one(name, report / Path(name).stem, args.estimator, getattr(args, "seed", None), args.plan)
        verdicts.append(v)
        c = v["result"].corrections
        g = np.asarray(c.g_b.value) / DEG_PER_H if c is not None else np.full(3, np.nan)
        f = np.asarray(c.f_b.value) / MG if c is not None else np.full(3, np.nan)
        nav = v["navigation_60s"]
        rows.append(
            [
                v["scenario"],
                "PASS" if v["pass"] else "FAIL",
                v["result"].status,
                ", ".join(f"{x:+.4f}" for x in f),
                ", ".join(f"{x:+.3f}" for x in g),
                " → ".join(f"{x:.2f}" for x in nav.values()) if nav else "—",
                "; ".join(v["checks"]),
            ]
        )
    t = Table(title="acceptance")
    for col in (
        "scenario",
        "verdict",
        "session",
        "f_b (mg)",
        "g_b (°/h)",
        "60 s radial error (m): lab → held",
        "notes",
    ):
        t.add_column(col)
    for r in rows:
        t.add_row(*r)
    out.print(t)
    lines = [
        "# Acceptance report",
        "",
        "| scenario | verdict | session | f_b (mg) | g_b (°/h) | 60 s radial error lab → held (m) | notes |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    have_plots = _have_matplotlib()
    lines += ["", "## Navigation after the session (60 s, still)", ""]
    for name, v in zip(args.scenarios, verdicts, strict=True):
        if v["plot"]:
            rel = f"{Path(name).stem}/{v['plot']}"
            lines += [f"[{v['scenario']}: {rel}]({rel})", "", f"![{v['scenario']}]({rel})", ""]
        elif have_plots:
            lines += [f"{v['scenario']}: no plot (the session produced no corrections)", ""]
    if not have_plots:
        lines += [PLOTS_SKIPPED, ""]
    (report / "summary.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    write_json_atomic(
        report / "summary.json", [{k: v[k] for k in ("scenario", "seed", "pass", "checks", "plot")} for v in verdicts]
    )
    if not have_plots:
        out.print(f"[yellow]{escape(PLOTS_SKIPPED)}[/]")
    out.print(f"report: {report}")
    return EXIT_OK if all(v["pass"] for v in verdicts) else EXIT_NOGO
