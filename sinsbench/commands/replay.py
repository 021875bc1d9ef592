"""``sinsbench replay RECORD``: re-run the estimator on a session record and compare."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from sinsbench.commands.common import FolderPath
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.errors import EXIT_CONFIG, EXIT_OK, EXIT_REPLAY

if TYPE_CHECKING:
    from rich.console import Console


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="re-run the estimate of a session record and compare with what it reported")
    p.add_argument("record", action=FolderPath, help="the session's record folder, or its name under records/")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=run)


def run(args: argparse.Namespace, out: Console) -> int:
    import numpy as np
    from rich.table import Table

    from sinsbench.session.replay import RecordError, RecordMissingError, replay

    if not Path(args.record).is_dir() and (Path("records") / args.record).is_dir():
        args.record = str(Path("records") / args.record)  # a record's name, as `records` lists it
    if not Path(args.record).is_dir():  # a missing folder is a missing file (3), not a refused record (7)
        raise FileNotFoundError(f"no record folder {args.record} (nor records/{args.record})")
    try:
        r = replay(args.record)
    except RecordError as exc:
        missing = isinstance(exc, RecordMissingError)
        if args.json:
            print(json.dumps({"identical": False, "error": str(exc)}))
        else:
            out.print(f"[red]{'error' if missing else 'refused'}:[/] {exc}", soft_wrap=True)
        return EXIT_CONFIG if missing else EXIT_REPLAY
    c = r.estimate.corrections
    if args.json:
        print(
            json.dumps(
                {
                    "identical": r.identical,
                    "samples": r.samples,
                    "f_b_m_s2": c.f_b.tolist(),
                    "g_b_rad_s": c.g_b.tolist(),
                    "reported_f_b_m_s2": r.reported_f_b.tolist(),
                    "reported_g_b_rad_s": r.reported_g_b.tolist(),
                    "differences": list(r.differences),
                    "wander_spec": None if r.wander is None else r.wander.to_dict(),
                    "notes": list(r.notes),
                }
            )
        )
    else:
        t = Table(title=f"replay of {args.record} ({r.samples} samples decoded)")
        for col in ("term", "replayed", "reported", "difference"):
            t.add_column(col, justify="right")
        for kind, a, b, unit, scale in (
            ("f_b", c.f_b, r.reported_f_b, "mg", MG),
            ("g_b", c.g_b, r.reported_g_b, "°/h", DEG_PER_H),
        ):
            for i, ax in enumerate("XYZ"):
                t.add_row(
                    f"{kind} {ax}",
                    f"{a[i] / scale:+.6f} {unit}",
                    f"{b[i] / scale:+.6f} {unit}",
                    f"{(a[i] - b[i]) / scale:.1e}",
                )
        out.print(t)
        out.print(
            "[green]identical to the session's corrections, σ and stages[/]"
            if r.identical
            else f"[red]differs from the session's corrections (max {np.abs(c.g_b - r.reported_g_b).max():.3e})[/]"
        )
        for d in r.differences:
            out.print(f"[red]differs:[/] {d}", soft_wrap=True)
        if r.wander is not None:
            out.print(f"specified wander (the record's): {r.wander.text()}", soft_wrap=True)
        for note in r.notes:
            out.print(f"[yellow]note:[/] {note}", soft_wrap=True)
    return EXIT_OK if r.identical else EXIT_REPLAY
