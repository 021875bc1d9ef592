"""``sinsbench history``: the fleet history — every block, each block's sessions and the drift of
its corrections over its life with a trend, and the import of record folders.

* ``sinsbench history``: the blocks (serial, sessions, written, first and last, last status);
* ``sinsbench history SERIAL``: the block's sessions (date, temperature, status, each correction
  ± 1σ in mg and °/h) and per correction the linear trend (slope a month, between-session
  scatter, the value predicted now with its 95 % prediction interval, a lab calibration due);
  ``--plot FILE`` draws the drift (the paper's Figs. 2 and 3) with the trend and its band;
* ``sinsbench history import RECORD…``: store record folders (a folder of records too);
  idempotent: a record already stored (its digest) is not stored again.

``--json`` and ``--csv`` for scripts (SI units there); ``--history PATH|URL`` chooses the history.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sinsbench.commands.common import FilePath, add_profile_option
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.errors import EXIT_CONFIG, EXIT_OK, EXIT_USAGE

if TYPE_CHECKING:
    from rich.console import Console

PLOTS_MISSING = "--plot needs matplotlib, which is not installed: pip install 'sinsbench[plots]'"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("history", help="the fleet history: blocks, a block's drift and trend, importing records")
    p.add_argument(
        "what",
        nargs="*",
        metavar="SERIAL | import RECORD…",
        help="nothing: the blocks; a serial: that block's sessions and trends; import RECORD…: store records",
    )
    p.add_argument(
        "--history", metavar="PATH|URL", help="a SQLite file or postgresql://… (default: the user's data folder)"
    )
    p.add_argument(
        "--virtual",
        action="store_true",
        help="the virtual blocks' history (where demo sessions go), not the fleet's",
    )
    add_profile_option(p, "device profile: [history] due_days, [review] limits")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="JSON (SI units) instead of tables")
    out.add_argument("--csv", action="store_true", help="CSV (SI units) instead of tables")
    p.add_argument(
        "--plot",
        metavar="FILE",
        action=FilePath,
        help="with SERIAL: draw the block's drift and trend to FILE (PNG, SVG, PDF)",
    )
    p.set_defaults(run=run)


def _fmt(kind: str, x: float) -> str:
    return f"{x / MG:+.4f}" if kind == "f_b" else f"{x / DEG_PER_H:+.3f}"


def _sig(kind: str, x: float) -> str:
    return f"{x / MG:.4f}" if kind == "f_b" else f"{x / DEG_PER_H:.3f}"


def _unit(kind: str) -> str:
    return "mg" if kind == "f_b" else "°/h"


def _date(t_s: float) -> str:
    return time.strftime("%Y-%m-%d", time.gmtime(t_s))


def _target(args: argparse.Namespace) -> Any:
    """The history the options name: ``--history``, else the virtual blocks' with ``--virtual``, else the fleet's."""
    if args.history is None and getattr(args, "virtual", False):
        from sinsbench.history.hook import virtual_history_path

        return virtual_history_path()
    return args.history


def _open(args: argparse.Namespace) -> Any:
    from sinsbench.history.store import HistoryStore

    return HistoryStore(_target(args))


def run(args: argparse.Namespace, out: Console) -> int:
    from rich.console import Console
    from rich.markup import escape

    from sinsbench.history.store import HistoryUnavailableError

    err = Console(stderr=True)
    what = list(args.what)
    if getattr(args, "virtual", False) and args.history is not None:
        err.print("[red]error:[/] history: give --history PATH or --virtual, not both")
        return EXIT_USAGE
    try:
        if what and what[0] == "import":
            if len(what) < 2:
                err.print("[red]error:[/] history import: name at least one record folder")
                return EXIT_USAGE
            if args.plot or args.csv:
                err.print("[red]error:[/] history import: --plot and --csv are for a block's history")
                return EXIT_USAGE
            return _import(args, out, err, [Path(w) for w in what[1:]])
        if len(what) > 1:
            err.print(f"[red]error:[/] history: one serial at a time, got {' '.join(what)}")
            return EXIT_USAGE
        if not what:
            if args.plot:
                err.print("[red]error:[/] history --plot: name the block (sinsbench history SERIAL --plot FILE)")
                return EXIT_USAGE
            return _blocks(args, out)
        return _block(args, out, err, what[0])
    except HistoryUnavailableError as exc:
        err.print(f"[red]error:[/] {escape(str(exc))}", soft_wrap=True)
        return EXIT_CONFIG


# --- import --------------------------------------------------------------------------------
def _record_folders(paths: list[Path]) -> list[Path]:
    """The record folders named, a folder of records expanded to its records (by name)."""
    out = []
    for p in paths:
        if p.is_dir() and not (p / "result.json").exists() and not (p / "events.jsonl").exists():
            subs = sorted(q for q in p.iterdir() if q.is_dir() and (q / "result.json").exists())
            out.extend(subs or [p])
        else:
            out.append(p)
    return out


def _import(args: argparse.Namespace, out: Console, err: Console, paths: list[Path]) -> int:
    from rich.markup import escape

    from sinsbench.history.entry import RecordUnreadableError, entry_from_record
    from sinsbench.history.hook import virtual_history_path
    from sinsbench.history.store import HistoryStore, HistoryUnavailableError

    rows: list[dict[str, Any]] = []
    bad = 0
    fleet = _target(args) is None  # a virtual block's sessions are kept out of the fleet's default history
    with contextlib.ExitStack() as stores:
        store = stores.enter_context(_open(args))
        virtual: Any = None  # the virtual blocks' history, opened for the first such session
        for folder in _record_folders(paths):
            try:
                entry = entry_from_record(folder)
            except RecordUnreadableError as exc:
                bad += 1
                rows.append({"record": str(folder), "stored": False, "error": str(exc)})
                if not args.json:
                    err.print(f"[red]refused:[/] {escape(str(exc))}", soft_wrap=True)
                continue
            aside = fleet and entry.virtual
            try:
                if aside and virtual is None:
                    virtual = stores.enter_context(HistoryStore(virtual_history_path()))
                new = (virtual if aside else store).add(entry)
            except HistoryUnavailableError as exc:
                if not aside:
                    raise
                bad += 1  # the virtual blocks' history is broken: the fleet's records are stored all the same
                rows.append({"record": str(folder), "stored": False, "error": str(exc), "virtual": True})
                if not args.json:
                    err.print(f"[red]refused:[/] {escape(str(folder))}: {escape(str(exc))}", soft_wrap=True)
                continue
            rows.append({"record": str(folder), "stored": new, "digest": entry.digest, "serial": entry.serial,
                         **({"virtual": True} if aside else {})})  # fmt: skip
            if args.json:
                continue
            if aside:
                said = (
                    f"a virtual block's session, {'stored' if new else 'already'} in the virtual blocks' history "
                    "(sinsbench history --virtual), not the fleet's"
                )
            else:
                said = f"{'stored' if new else 'already in the history'} (block {entry.serial or '?'}, {entry.status})"
            out.print(f"{escape(str(folder))}: {said}", soft_wrap=True)
        total = store.count()
    if args.json:
        print(json.dumps({"records": rows, "history_sessions": total}))
    else:
        n = sum(1 for r in rows if r.get("stored"))
        out.print(f"{n} stored, {len(rows) - n - bad} already there, {bad} refused; the history holds {total} sessions")
    return EXIT_CONFIG if bad else EXIT_OK


# --- the blocks ----------------------------------------------------------------------------
def _blocks(args: argparse.Namespace, out: Console) -> int:
    from rich.markup import escape
    from rich.table import Table

    with _open(args) as store:
        blocks = store.blocks()
        where = store.target
    rows = [
        {
            "serial": b.serial,
            "name": b.name,
            "sessions": b.sessions,
            "written": b.written,
            "first_utc": b.first_utc,
            "last_utc": b.last_utc,
            "last_status": b.last_status,
        }
        for b in blocks
    ]
    if args.json:
        print(json.dumps({"history": where, "blocks": rows}))
        return EXIT_OK
    if args.csv:
        _write_csv(rows, list(rows[0]) if rows else ["serial"])
        return EXIT_OK
    if not rows:
        out.print(f"the history ({escape(where)}) holds no sessions yet")
        return EXIT_OK
    whose = "virtual blocks" if getattr(args, "virtual", False) else "blocks"
    t = Table(title=f"{whose} in the history ({where})", title_justify="left")
    for col in ("serial", "name", "sessions", "written", "first", "last", "last status"):
        t.add_column(col, justify="right" if col in ("sessions", "written") else "left")
    for r in rows:
        t.add_row(
            r["serial"] or "?", r["name"], str(r["sessions"]), str(r["written"]), r["first_utc"], r["last_utc"],
            r["last_status"],
        )
    out.print(t)
    return EXIT_OK


def _write_csv(rows: list[dict[str, Any]], fields: list[str]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    sys.stdout.write(buf.getvalue())
    sys.stdout.flush()


# --- one block -----------------------------------------------------------------------------
def block_trends(entries: list[Any], profile: Any, now_s: float) -> dict[str, dict[str, Any]]:
    """Per correction the trend over the block's trusted sessions with its newest lab set."""
    from sinsbench.history.check import MONTH_S, axis_trend, baseline
    from sinsbench.history.entry import AXES, KINDS
    crc = entries[-1].coefficient_crc if entries else None
    base = baseline(entries, crc)
    out: dict[str, dict[str, Any]] = {}
    for kind in KINDS:
        lim = profile.review.f_limit if kind == "f_b" else profile.review.g_limit
        for axis in range(3):
            trend, n = axis_trend(base, kind, axis)
            if trend is None:
                continue
            value, sigma = trend.predict(now_s)
            cross = trend.crossing(lim, now_s)
            out[f"{kind} {AXES[axis]}"] = {
                "kind": kind,
                "axis": axis,
                "sessions": n,
                "linear": trend.linear,
                "t0_s": trend.t0_s,
                "intercept_si": trend.intercept,
                "slope_si_per_s": trend.slope,
                "slope_sigma_si_per_s": trend.slope_sigma,
                "slope_si_per_month": trend.slope * MONTH_S,
                "tau_si": trend.tau,
                "predicted_now_si": float(value),
                "predicted_now_sigma_si": float(sigma),
                "prediction_95_si": [float(value) - trend.q95 * float(sigma), float(value) + trend.q95 * float(sigma)],
                "limit_si": lim,
                "reaches_limit_utc": None if cross is None else time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(cross)),
                "due": cross is not None and cross <= now_s + profile.history.due_days * 86400.0,
                "_trend": trend,
            }
    return out


def _entry_dict(e: Any) -> dict[str, Any]:
    return {
        "digest": e.digest,
        "started_utc": e.started_utc,
        "started_s": e.started_s,
        "status": e.status,
        "estimator": e.estimator,
        "temperature_c": e.temperature_c,
        "site": e.site,
        "pose_up_b": e.pose_up_b,
        "review_go": e.review_go,
        "review_reasons": e.review_reasons,
        "verified": e.verified,
        "block_holds_set": e.block_holds_set,
        "record_path": e.record_path,
        "operator": e.operator,
        "virtual": e.virtual,
        "corrections": [
            {"name": c.name, "kind": c.kind, "axis": c.axis, "value_si": c.value, "sigma_si": c.sigma,
             "observable": c.observable, "to_write_si": c.to_write}
            for c in e.corrections
        ],
    }


def _block(args: argparse.Namespace, out: Console, err: Console, serial: str) -> int:
    from rich.markup import escape

    from sinsbench.files.device_profile import load_profile

    profile = load_profile(args.profile)
    with _open(args) as store:
        entries = store.sessions(serial)
        known = [b.serial for b in store.blocks()] if not entries else []
        where = store.target
    if not entries:  # a serial the history does not know is a bad argument: nothing is missing or malformed
        err.print(
            f"[red]error:[/] history {escape(serial)}: no block of serial {escape(serial)} in the history "
            f"({escape(where)}), "
            + (f"whose blocks are {', '.join(str(k) for k in known)}" if known else "which holds no sessions yet")
            + (" (sinsbench history lists them)" if known else "")
            + ("; a demo's virtual blocks: sinsbench history --virtual" if _target(args) is None else ""),
            soft_wrap=True,
        )
        return EXIT_USAGE
    now = time.time()
    trends = block_trends(entries, profile, now)
    if args.plot:
        try:
            plot_block(serial, entries, trends, Path(args.plot))
        except ModuleNotFoundError:
            err.print(f"[red]error:[/] {escape(PLOTS_MISSING)}", soft_wrap=True)
            return EXIT_CONFIG
        except OSError as exc:
            err.print(f"[red]error:[/] --plot {escape(args.plot)}: {escape(exc.strerror or str(exc))}")
            return EXIT_CONFIG
    public = {k: {kk: vv for kk, vv in v.items() if not kk.startswith("_")} for k, v in trends.items()}
    if args.json:
        print(json.dumps({"serial": serial, "sessions": [_entry_dict(e) for e in entries], "trends": public}))
        return EXIT_OK
    if args.csv:
        fields = ["started_utc", "started_s", "status", "temperature_c", "name", "kind", "axis", "value_si",
                  "sigma_si", "observable", "to_write_si", "digest", "record_path"]
        rows = [
            {"started_utc": e.started_utc, "started_s": e.started_s, "status": e.status,
             "temperature_c": "" if e.temperature_c is None else e.temperature_c, "name": c.name, "kind": c.kind,
             "axis": c.axis, "value_si": repr(c.value), "sigma_si": repr(c.sigma), "observable": int(c.observable),
             "to_write_si": "" if c.to_write is None else repr(c.to_write), "digest": e.digest,
             "record_path": e.record_path}
            for e in entries
            for c in e.corrections
        ]
        _write_csv(rows, fields)
        return EXIT_OK
    _print_block(out, serial, entries, public, profile)
    if args.plot:
        out.print(f"plot: {escape(args.plot)}", soft_wrap=True)  # a path is never wrapped
    return EXIT_OK


def _print_block(out: Console, serial: str, entries: list[Any], trends: dict[str, Any], profile: Any) -> None:
    from rich.markup import escape
    from rich.table import Table

    from sinsbench.history.entry import AXES, KINDS

    name = entries[-1].identity.get("name", "?")
    seen = [  # only the corrections some session observed (an X-up block never sees f_b Y, Z)
        (kind, axis) for kind in KINDS for axis in range(3)
        if any((c := e.correction(kind, axis)) is not None and c.observable for e in entries)
    ]
    hidden = 6 - len(seen)
    t = Table(
        title=f"{name} serial {serial}: {len(entries)} sessions (each correction ± 1σ"
        + (f"; {hidden} never observed, not shown" if hidden else "") + ")",
        title_justify="left",
    )
    t.add_column("date (UTC)")
    t.add_column("status", no_wrap=True)
    temps = any(e.temperature_c is not None for e in entries)
    if temps:
        t.add_column("°C", justify="right")
    for kind, axis in seen:
        t.add_column(f"{kind} {AXES[axis]} {_unit(kind)}", justify="right")
    for e in entries:
        cells = [e.started_utc.replace("T", " ")[:16], e.status + (" (virtual)" if e.virtual else "")]
        if temps:
            cells.append("" if e.temperature_c is None else f"{e.temperature_c:.1f}")
        for kind, axis in seen:
            c = e.correction(kind, axis)
            cells.append("—" if c is None or not c.observable else f"{_fmt(kind, c.value)}±{_sig(kind, c.sigma)}")
        t.add_row(*cells)
    out.print(t)
    if not trends:
        out.print("no trend: the block has no trusted session (review GO) with its newest lab set")
        return
    tt = Table(
        title="trend per correction (sessions with review GO and the newest lab set; 95 % prediction interval)",
        title_justify="left",
    )
    for col in ("correction", "sessions", "slope / month", "scatter τ", "predicted now", "95 % interval", "limit"):
        tt.add_column(col, justify="left" if col == "correction" else "right")
    notes = []
    for key, tr in trends.items():
        kind = tr["kind"]
        u = _unit(kind)
        slope = (
            f"{_fmt(kind, tr['slope_si_per_month'])} ± {_sig(kind, tr['slope_sigma_si_per_s'] * 2629800.0)} {u}"
            if tr["linear"]
            else "— (fewer than 3)"
            if tr["sessions"] < 3
            else "— (within a day: scatter)"
        )
        lo, hi = tr["prediction_95_si"]
        reach = tr["reaches_limit_utc"]
        tt.add_row(
            key, str(tr["sessions"]), slope, f"{_sig(kind, tr['tau_si'])} {u}",
            f"{_fmt(kind, tr['predicted_now_si'])} ± {_sig(kind, tr['predicted_now_sigma_si'])} {u}",
            f"[{_fmt(kind, lo)}, {_fmt(kind, hi)}]", f"±{_sig(kind, tr['limit_si'])} {u}"
            + (f", reaches it {reach[:10]}" if reach else ""),
        )
        if tr["due"]:
            notes.append(f"{key}: due for lab calibration by {reach[:10]} (the trend reaches the review's limit)")
    out.print(tt)
    for n in notes:
        out.print(f"[yellow]{escape(n)}[/]")


def plot_block(serial: str, entries: list[Any], trends: dict[str, Any], path: Path) -> None:
    """The block's drift, one panel per correction (accelerometers mg above, gyros °/h below)
    against date: each session ± 1σ, the trend and its 95 % prediction band (the paper's
    Figs. 2 and 3). Raises ModuleNotFoundError without matplotlib."""
    import matplotlib

    matplotlib.use("Agg")
    import datetime as dt

    import matplotlib.pyplot as plt
    import numpy as np

    from sinsbench.history.entry import AXES, KINDS

    def date(t: float) -> dt.datetime:
        return dt.datetime.fromtimestamp(t, tz=dt.UTC)

    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), sharex=True)
    t_all = [e.started_s for e in entries]
    span = max(t_all) - min(t_all)
    pad = max(span * 0.15, 86400.0)
    grid = np.linspace(min(t_all) - pad, max(t_all) + pad, 200)
    for r, kind in enumerate(KINDS):
        scale = MG if kind == "f_b" else DEG_PER_H
        for axis in range(3):
            ax = axes[r, axis]
            key = f"{kind} {AXES[axis]}"
            pts = [(e.started_s, c, e.review_go) for e in entries if (c := e.correction(kind, axis)) and c.observable]
            for go, style in ((True, "o"), (False, "x")):
                sel = [(t, c) for t, c, g in pts if bool(g) == go]
                if sel:
                    ax.errorbar(
                        [date(t) for t, _ in sel], [c.value / scale for _, c in sel],
                        yerr=[c.sigma / scale for _, c in sel], fmt=style, capsize=3,
                        color="C0" if go else "C3", label="session ± 1σ" if go else "review NO-GO",
                    )
            tr = trends.get(key)
            if tr is not None:
                v, s = tr["_trend"].predict(grid)
                q = tr["_trend"].q95
                ds = [date(t) for t in grid]
                ax.plot(ds, v / scale, "C1-", label="trend")
                ax.fill_between(ds, (v - q * s) / scale, (v + q * s) / scale, color="C1", alpha=0.2,
                                label="95 % prediction")
            if not pts:
                ax.text(0.5, 0.5, "not observed at these poses", ha="center", va="center", transform=ax.transAxes)
            ax.set_title(key)
            ax.set_ylabel(_unit(kind))
            ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(f"block {serial}: drift of the calibration over its sessions")
    import matplotlib.dates as mdates

    for ax in axes[-1]:
        ax.xaxis.set_major_formatter(mdates.DateFormatter("%Y-%m-%d %H:%M", tz=dt.UTC))
        ax.set_xlabel("date (UTC)")
    fig.autofmt_xdate()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
