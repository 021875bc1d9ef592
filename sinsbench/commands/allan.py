"""``sinsbench allan RECORD|SCENARIO``: the noise of a block, measured.

The Allan deviation of each accelerometer and gyro (sinsbench/core/allan.py) and the noise table:
per axis the velocity / angle random walk N with its 1σ against the profile's ``[noise]`` spec
(pass / fail / unsure / unmeasured, as the session's noise gate decides, from the gate's own
fit), the bias instability as a Gauss–Markov bias (its σ and correlation time) and the rate random
walk K fitted apart from it, in the profile's units (µg/√h, °/h/√h). From a session record (its raw
capture decoded as the link did, the still data of its last alignment and the stages run on it:
the data the session's gate saw) or a scenario (its block simulated, the whole record).
``--out FILE.png`` draws the log-log Allan plot, titled with the record, with the spec line
N_max/√τ where the spec applies, the τ where white noise is the fitted curve's largest term (the
plots extra, matplotlib). Exit 0; 5 when a figure exceeds its spec at the profile's confidence
(the gate's NO-GO); 3 for a missing record folder, an unknown scenario or a bad profile; 7 for a
capture that cannot be read.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from sinsbench.commands.common import FileOrFolderPath, FilePath, add_profile_option, integer, number
from sinsbench.core.units import DEG_PER_H, DEG_PER_SQRT_H, UG, UG_PER_SQRT_HZ
from sinsbench.errors import EXIT_NOGO, EXIT_OK, RecordError, RecordMissingError, UsageError

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray
    from rich.console import Console

    from sinsbench.core.allan import AllanDeviation, NoiseFigures, NoiseSpec
    from sinsbench.session.result import Window
    from sinsbench.session.review import NoiseRow

PER_SQRT_H = 60.0
"""√(3600 s/h): a random walk per √s times this is per √h (the profile's µg/√h, °/h/√h)."""
PLOTS_SKIPPED = "plot skipped: matplotlib is not installed (pip install 'sinsbench[plots]' to draw it)"


def add_parser(sub: argparse._SubParsersAction) -> None:
    help_line = "the Allan deviation and noise figures of a record or a scenario, against the spec"
    p = sub.add_parser("allan", help=help_line)
    p.add_argument(
        "source",
        metavar="RECORD|SCENARIO",
        action=FileOrFolderPath,
        help="a session record folder, or a scenario name or file",
    )
    add_profile_option(p, "device profile whose [noise] is the spec (default sins-r1)")
    p.add_argument("--seed", type=integer(0, 2**63 - 1), help="a scenario's seed (default: the scenario's own)")
    p.add_argument(
        "--seconds",
        type=number(0.0, 1e7, "s", lo_open=True),
        help="a scenario: seconds to simulate (default: its duration_s)",
    )
    p.add_argument(
        "--out",
        metavar="FILE.png",
        action=FilePath,
        help="draw the log-log Allan plot with the spec lines (plots extra)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.set_defaults(run=run)


def _record_increments(folder: Path) -> tuple[NDArray[np.float64], NDArray[np.float64], float, str]:
    """The still run of a record (its last alignment window to its last stage on it, contiguous
    in the capture), as raw increments m/s and rad; the sample interval; what was taken."""
    import numpy as np

    from sinsbench.session.replay import decode_capture
    from sinsbench.session.result import SessionResult

    try:
        meta = json.loads((folder / "meta.json").read_text(encoding="utf-8"))
        result = SessionResult.from_dict(json.loads((folder / "result.json").read_text(encoding="utf-8")))
        ident = meta["identity"]
        dt = 1.0 / float(ident["rate_hz"])
    except FileNotFoundError as exc:
        raise RecordError(f"{folder}: {Path(exc.filename).name} is missing: not a finished session record") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise RecordError(f"{folder}: the record is malformed ({type(exc).__name__}: {exc})") from None
    cap = result.capture
    if cap is None or not (folder / cap.file).exists():
        raise RecordError(f"{folder}: the record has no raw capture (result.json capture)")
    stream = decode_capture(folder / cap.file, meta.get("pdo_layout"))
    dv = np.asarray(stream.dv * float(ident["dv_lsb"]), dtype=np.float64)
    dth = np.asarray(stream.dth * float(ident["dth_lsb"]), dtype=np.float64)
    win = result.windows
    if not win.align:
        return dv, dth, dt, f"the whole capture ({len(dv) * dt:.0f} s; the record lists no still windows)"
    key = stream.seq.astype(np.int64) << 32 | stream.time_us.astype(np.int64)

    def at(first: tuple[int, int]) -> int:
        hit = np.flatnonzero(key == (first[0] << 32 | first[1]))
        if hit.size == 0:
            raise RecordError(f"{folder}: the window at sequence {first[0]} is not in the capture")
        return int(hit[0])

    a = len(win.align) - 1
    last: Window = win.align[a]
    stages = [w for w in win.stages if w.align == a]
    end_w = stages[-1] if stages else last
    i0 = at(last.first)
    i1 = at(end_w.first) + (end_w.stop - end_w.start)
    what = f"the last alignment and {len(stages)} stage(s) on it ({(i1 - i0) * dt:.0f} s)"
    return dv[i0:i1], dth[i0:i1], dt, what


def _scenario_increments(
    name: str, seed: int | None, seconds: float | None
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, str]:
    import numpy as np

    from sinsbench.sim.physics import simulate
    from sinsbench.sim.scenarios import load_scenario

    sc = load_scenario(name)
    duration = sc.duration_s if seconds is None else seconds
    if not (np.isfinite(duration) and 1.0 <= duration <= 3600.0):
        raise UsageError(f"--seconds must be 1–3600 s, got {seconds!r}")
    rec = simulate(sc.spec, duration, sc.seed if seed is None else seed)
    dv = np.asarray(rec.dv_counts * rec.dv_lsb, dtype=np.float64)
    dth = np.asarray(rec.dth_counts * rec.dth_lsb, dtype=np.float64)
    return dv, dth, rec.dt, f"scenario {sc.name}, {duration:g} s simulated"


def white_noise_span(ad: AllanDeviation, fig: NoiseFigures) -> NDArray[np.bool_]:
    """Where the random-walk spec N_max/√τ applies: the τ of ``ad`` at which, on every axis, the
    fitted white term N²/τ is the largest of the noise model's terms (beyond, the bias instability
    or a rate random walk lifts a healthy curve over the line while its N passes; a Gauss–Markov
    bias where ``fig`` has one fitted)."""
    import numpy as np

    from sinsbench.core.allan import BIAS_INSTABILITY_FACTOR, gauss_markov_shape

    tau = ad.tau[:, None]
    white = fig.n**2 / tau
    terms = [
        3.0 * fig.q**2 / tau**2,
        np.broadcast_to((BIAS_INSTABILITY_FACTOR * fig.b) ** 2, white.shape),
        fig.k**2 * tau / 3.0,
        fig.r**2 * tau**2 / 2.0,
    ]
    if fig.gm is not None and fig.gm_tau is not None:
        gm = [
            fig.gm[i] ** 2 * gauss_markov_shape(ad.tau, fig.gm_tau[i, 0])
            if np.isfinite(fig.gm_tau[i, 0])
            else np.zeros(ad.tau.size)
            for i in range(3)
        ]
        terms.append(np.column_stack(gm))
    others = np.stack(terms)
    span: NDArray[np.bool_] = np.all(white >= others.max(axis=0), axis=1)
    return span


def _plot(
    path: Path,
    title: str,
    ads: tuple[AllanDeviation, AllanDeviation],
    figs: tuple[NoiseFigures, NoiseFigures],
    spec: NoiseSpec,
) -> None:
    """The log-log Allan deviation of both triads, titled ``title``, with the spec lines N_max/√τ
    over :func:`white_noise_span` (ModuleNotFoundError without matplotlib)."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    fig.suptitle(title)
    for ax, ad, nf, limit, scale, unit, triad in (
        (axes[0], ads[0], figs[0], spec.accel_vrw_max, UG, "µg", "accelerometers"),
        (axes[1], ads[1], figs[1], spec.gyro_arw_max, DEG_PER_H, "°/h", "gyros"),
    ):
        for i, axis in enumerate("XYZ"):
            lo = (ad.adev[:, i] - ad.ci_low[:, i]) / scale
            hi = (ad.ci_high[:, i] - ad.adev[:, i]) / scale
            ax.errorbar(ad.tau, ad.adev[:, i] / scale, yerr=[lo, hi], label=axis, marker=".", lw=1, capsize=2)
        span = white_noise_span(ad, nf)
        if np.any(span):
            tau = ad.tau[span]
            ax.loglog(tau, limit / np.sqrt(tau) / scale, "k--", label="spec N_max/√τ (white noise)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("τ, s")
        ax.set_ylabel(f"Allan deviation, {unit}")
        ax.set_title(triad)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace, out: Console) -> int:
    from rich.markup import escape

    from sinsbench.core.allan import allan_deviation, noise_figures
    from sinsbench.files.device_profile import load_profile
    from sinsbench.session.records import jsonable
    from sinsbench.session.review import noise_gate, noise_rows

    profile = load_profile(args.profile)
    spec = profile.noise
    src = Path(args.source)
    if src.is_dir():
        dv, dth, dt, what = _record_increments(src)
    elif src.suffix == "" and not src.exists() and ("/" in args.source or args.source.startswith(".")):
        raise RecordMissingError(f"no record folder {src}")
    else:
        dv, dth, dt, what = _scenario_increments(args.source, args.seed, args.seconds)
    if len(dv) < 64:
        raise RecordError(f"{args.source}: {len(dv)} samples, too few for an Allan deviation")
    ads = (allan_deviation(dv, dt), allan_deviation(dth, dt))
    gate = (noise_figures(ads[0]), noise_figures(ads[1]))  # N as the session's noise gate reads it
    figs = (noise_figures(ads[0], gauss_markov=True), noise_figures(ads[1], gauss_markov=True))
    rows = noise_rows(*gate, spec)
    reasons, warnings = noise_gate(rows, spec)
    plotted: str | None = None
    plot_note = ""
    if args.out:
        try:
            _plot(Path(args.out), f"noise of {args.source}: {what}", ads, figs, spec)
            plotted = str(args.out)
        except ModuleNotFoundError:
            plot_note = PLOTS_SKIPPED
    if args.json:
        doc = {
            "source": args.source,
            "data": what,
            "dt_s": dt,
            "samples": len(dv),
            "spec": {
                "gyro_arw_max_deg_per_sqrt_h": spec.gyro_arw_max / DEG_PER_SQRT_H,
                "accel_vrw_max_ug_per_sqrt_hz": spec.accel_vrw_max / UG_PER_SQRT_HZ,
                "confidence": spec.confidence,
                "wander": spec.wander.described(),  # what the batch fit carries
            },
            "table": [asdict(r) for r in rows],
            "accelerometers": gate[0].to_dict(),
            "gyros": gate[1].to_dict(),
            "gauss_markov": {"accelerometers": figs[0].to_dict(), "gyros": figs[1].to_dict()},
            "allan": {
                k: {"tau_s": ad.tau, "adev": ad.adev, "ci_low": ad.ci_low, "ci_high": ad.ci_high}
                for k, ad in (("accelerometers", ads[0]), ("gyros", ads[1]))
            },
            "no_go": reasons,
            "warnings": warnings,
            "plot": plotted,
            "plot_note": plot_note or None,
        }
        print(json.dumps(doc, default=jsonable))
    else:
        _table(out, args.source, what, rows, figs, spec)
        out.print(f"specified wander (the batch fit's floor): {spec.wander.text()}", soft_wrap=True)
        for w in warnings:
            out.print(f"[yellow]warning:[/yellow] {escape(w)}")
        for r in reasons:
            out.print(f"[bold red]NO-GO:[/bold red] {escape(r)}")
        if plotted:
            out.print(f"Allan plot: {escape(plotted)}", soft_wrap=True)
        elif plot_note:
            out.print(escape(plot_note))
    return EXIT_NOGO if reasons else EXIT_OK


def _table(
    out: Console, source: str, what: str, rows: list[NoiseRow], figs: tuple[NoiseFigures, NoiseFigures], spec: NoiseSpec
) -> None:
    from rich.table import Table

    t = Table(title=f"noise of {source}: {what}", title_justify="left")
    columns = ("axis", "N ± 1σ", "spec ≤", f"at {spec.confidence * 100:g} %", "bias instab. (GM σ, τ)", "K rate RW")
    for col in columns:
        t.add_column(col, justify="right" if col != "axis" else "left")
    for j, r in enumerate(rows):
        fig = figs[0] if j < 3 else figs[1]
        i = j % 3
        d = 1 if r.name.startswith("VRW") else 4
        scale, unit, bd = (UG, "µg", 2) if j < 3 else (DEG_PER_H, "°/h", 4)
        b = _gauss_markov_cell(fig, i, scale, unit, bd)
        k_scale = scale / PER_SQRT_H
        assert fig.k_low is not None and fig.k_high is not None
        if fig.k_low[i] > 0.0:
            k = f"{fig.k[i] / k_scale:.{bd}f} ± {fig.k_sigma[i] / k_scale:.{bd}f} {unit}/√h"
        else:  # within its σ of 0: the interval, from 0
            k = f"0–{fig.k_high[i] / k_scale:.{bd}f} {unit}/√h"
        style = {"fail": "bold red", "pass": "green", "unsure": "yellow", "unmeasured": "yellow"}[r.status]
        t.add_row(
            f"{r.name} {r.unit}",
            f"{r.value:.{d}f} ± {r.sigma:.{d}f}",
            f"{r.spec:.{d}f}",
            f"[{style}]{r.status}[/{style}]",
            b,
            k,
        )
    out.print(t)


def _gauss_markov_cell(fig: NoiseFigures, i: int, scale: float, unit: str, digits: int) -> str:
    """The table's bias instability of axis ``i``: the Gauss–Markov σ ± 1σ with its correlation
    time and the 68 % interval of it, or its upper bound (2σ) where it is not 2σ above 0."""
    assert fig.gm is not None and fig.gm_sigma is not None and fig.gm_tau is not None
    s, ss = fig.gm[i] / scale, fig.gm_sigma[i] / scale
    best, lo, hi = fig.gm_tau[i]
    if s > 2.0 * ss and math.isfinite(best):
        return f"{s:.{digits}f} ± {ss:.{digits}f} {unit} (τ {best:.3g} s, {lo:.3g}–{hi:.3g})"
    return f"≤ {s + 2.0 * ss:.{digits}f} {unit} (not resolved)"
