"""The paper's own cases, simulated: test 3 (the stored Y gyro bias raised by 70 %) and test 2
(random vibration along X), next to the paper's Tables 2 and 3.

    python -m bench.paper_cases [--seeds 20] [--plot]
"""

from __future__ import annotations

import argparse

import numpy as np

from sinsbench.core.evaluation import stationary_navigation
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.estimators.batch import estimate_batch
from sinsbench.estimators.paper import estimate_paper
from sinsbench.files.coefficient_file import load_coefficients
from sinsbench.sim.physics import simulate
from sinsbench.sim.scenarios import load_scenario

from .common import DOCS_IMG, machine, pyplot, table

ESTIMATORS = {"paper": estimate_paper, "batch": estimate_batch}
COUNTDOWN_END = 240.0  # 60 s alignment + 3 × 60 s


def _fmt(c) -> list[str]:
    return [f"{x / MG:+.4f}" for x in c.f_b] + [f"{x / DEG_PER_H:+.4f}" for x in c.g_b]


def case3(seed: int | None = None) -> str:
    sc = load_scenario("paper-test-3")
    edited = sc.spec.lab
    original = load_coefficients("sins-r1-lab")
    rec = simulate(sc.spec, sc.duration_s, sc.seed if seed is None else seed)
    nav_s = sc.duration_s - COUNTDOWN_END
    lines = []
    rows = [
        [
            "paper Table 3, original set",
            "0.147",
            "-0.009",
            "-0.019",
            "-0.005",
            "-0.440",
            "0.002",
            "-1.157, 8.158, 0.802",
            "-0.103, 0.464, 0.029",
        ],
        [
            "paper Table 3, Y gyro bias +70 %",
            "0.142",
            "-0.009",
            "-0.019",
            "-0.005",
            "1.500",
            "0.002",
            "-1.157, 8.158, 0.802",
            "-0.103, 0.464, 0.029",
        ],
        ["paper Table 3, no correction", "", "", "", "", "", "", "-3.960, 8.221, 3.347", "-0.236, 0.502, 0.119"],
    ]
    for name, fn in ESTIMATORS.items():
        for label, lab in (("original set", original), ("Y gyro bias +70 %", edited)):
            est = fn(rec.dv_raw, rec.dth_raw, rec.dt, lab, sc.spec.site)
            corr = est.observable_corrections()
            sol = stationary_navigation(rec.dv_raw, rec.dth_raw, rec.dt, lab, sc.spec.site, corr, COUNTDOWN_END, nav_s)
            p, v = sol.p_t[-1], sol.v_t[-1]
            rows.append(
                [
                    f"sinsbench {name}, {label}",
                    *_fmt(corr),
                    ", ".join(f"{x:.3f}" for x in p),
                    ", ".join(f"{x:.3f}" for x in v),
                ]
            )
    for label, lab in (("original set", original), ("Y gyro bias +70 %", edited)):
        sol = stationary_navigation(rec.dv_raw, rec.dth_raw, rec.dt, lab, sc.spec.site, None, COUNTDOWN_END, nav_s)
        p, v = sol.p_t[-1], sol.v_t[-1]
        rows.append(
            [
                f"no correction, {label}",
                "",
                "",
                "",
                "",
                "",
                "",
                ", ".join(f"{x:.3f}" for x in p),
                ", ".join(f"{x:.3f}" for x in v),
            ]
        )
    lines.append(
        table(
            [
                "",
                "f_b X mg",
                "f_b Y mg",
                "f_b Z mg",
                "g_b X °/h",
                "g_b Y °/h",
                "g_b Z °/h",
                f"P after {nav_s:g} s (m)",
                f"V after {nav_s:g} s (m/s)",
            ],
            rows,
        )
    )
    bias_y = original.gyro.bias[1] / DEG_PER_H
    lines.append(
        f"\nInjected change of the stored Y gyro bias: {0.7 * abs(bias_y):.4f} °/h (70 % of {bias_y:.2f} °/h)."
    )
    return "\n".join(lines)


def case2(seeds: int, plot: bool) -> str:
    sc = load_scenario("paper-test-2")
    lab = sc.spec.lab
    nav_s = sc.duration_s - COUNTDOWN_END
    finals: dict[str, list[float]] = {"none": [], "paper": [], "batch": []}
    curves = {}
    corr_rows = [["paper Table 2", "0.1095", "-0.0068", "0.0377", "-0.0897", "-0.1693", "6.2973"]]
    for k in range(seeds):
        rec = simulate(sc.spec, sc.duration_s, sc.seed + k)
        sol = stationary_navigation(rec.dv_raw, rec.dth_raw, rec.dt, lab, sc.spec.site, None, COUNTDOWN_END, nav_s)
        finals["none"].append(float(sol.radial_error[-1]))
        curves.setdefault("without correction", []).append((sol.t[::100], sol.radial_error[::100]))
        for name, fn in ESTIMATORS.items():
            est = fn(rec.dv_raw, rec.dth_raw, rec.dt, lab, sc.spec.site)
            corr = est.observable_corrections()
            sol = stationary_navigation(rec.dv_raw, rec.dth_raw, rec.dt, lab, sc.spec.site, corr, COUNTDOWN_END, nav_s)
            finals[name].append(float(sol.radial_error[-1]))
            curves.setdefault(f"with the {name} estimator's corrections", []).append(
                (sol.t[::100], sol.radial_error[::100])
            )
            if k == 0:
                corr_rows.append([f"sinsbench {name} (seed {sc.seed})", *_fmt(est.corrections)])
                corr_rows.append(["  truth (still pose)", *_fmt(rec.truth)])
    out = [table(["", "f_b X mg", "f_b Y mg", "f_b Z mg", "g_b X °/h", "g_b Y °/h", "g_b Z °/h"], corr_rows), ""]
    rows = [[k, f"{np.median(v):.2f}", f"{np.mean(v):.2f}", f"{np.max(v):.2f}"] for k, v in finals.items()]
    out.append(f"Radial error (eq. 10) after {nav_s:g} s of navigation under the vibration, {seeds} seeds (m):\n")
    out.append(table(["corrections", "median", "mean", "max"], rows))
    plt = pyplot() if plot else None
    if plt is not None:
        fig, ax = plt.subplots(figsize=(7, 4))
        for label, runs in curves.items():
            t = runs[0][0]
            e = np.array([r[1] for r in runs])
            line = ax.plot(t, np.median(e, axis=0), label=f"{label} (median)")[0]
            ax.fill_between(
                t, np.percentile(e, 25, axis=0), np.percentile(e, 75, axis=0), alpha=0.2, color=line.get_color()
            )
        ax.set_xlabel("time after the countdown (s)")
        ax.set_ylabel("radial error E (m)")
        ax.set_title(f"paper test 2 (random vibration along X), simulated: {seeds} seeds, quartiles shaded")
        ax.legend()
        fig.tight_layout()
        fig.savefig(DOCS_IMG / "paper-test-2.png", dpi=110)
        out.append("\nwrote docs/img/paper-test-2.png")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds for test 2's radial-error statistics")
    ap.add_argument("--plot", action="store_true")
    args = ap.parse_args(argv)
    print(f"machine: {machine()}\n")
    print("## Test 3: stored Y gyro bias raised by 70 %, vibration along Y, 60 s navigation\n")
    print(case3())
    print("\n## Test 2: random vibration along X, 180 s navigation\n")
    print(case2(args.seeds, args.plot))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
