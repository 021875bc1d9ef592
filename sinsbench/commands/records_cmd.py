"""``sinsbench records [list|show RECORD] [--dir records]``: past sessions at a glance (when, block
serial, site, status, what was written), or one in detail; ``--json`` for either.

A record that is being written, or was cut short (no ``result.json``), is listed as
``incomplete``; a file that cannot be read is named in the row, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sinsbench.commands.common import FolderPath
from sinsbench.core.units import DEG, DEG_PER_H, MG
from sinsbench.errors import EXIT_OK, UsageError

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("records", help="past sessions at a glance, or one in detail")
    p.add_argument("action", nargs="?", choices=("list", "show"), default="list", help="list (default) or show")
    p.add_argument("record", nargs="?", action=FolderPath, help="show: the record folder, or its name under --dir")
    p.add_argument("--dir", default="records", action=FolderPath, help="where the records are (default records/)")
    p.add_argument("--json", action="store_true", help="JSON instead of tables")
    p.set_defaults(run=run)


def _read_json(path: Path, problems: list[str]) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        problems.append(f"{path.name} unreadable ({exc.__class__.__name__}: {exc})")
        return None
    if not isinstance(obj, dict):
        problems.append(f"{path.name} is not a JSON object")
        return None
    return obj


def _when(folder: Path, meta: dict[str, Any] | None) -> str | None:
    """When the session started: meta.json's ``started_utc``, else the folder's name
    (``YYYYmmddTHHMMSSZ-…``), else meta.json's modification time (UTC)."""
    if meta and isinstance(meta.get("started_utc"), str):
        return meta["started_utc"]
    m = re.match(r"(\d{8}T\d{6}Z)", folder.name)
    if m:
        t = time.strptime(m.group(1), "%Y%m%dT%H%M%SZ")
        return time.strftime("%Y-%m-%dT%H:%M:%SZ", t)
    for name in ("meta.json", "events.jsonl"):
        p = folder / name
        if p.exists():
            return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(p.stat().st_mtime))
    return None


def _site_text(site: Any) -> str | None:
    if not isinstance(site, dict):
        return None
    try:
        lat = float(site["latitude_rad"]) / DEG
        h = float(site["height_m"])
        az = site.get("azimuth_rad")
        where = f"{lat:.4f}°, {h:.0f} m, " + ("gyrocompass" if az is None else f"azimuth {float(az) / DEG:.2f}°")
        if site.get("gravity_m_s2") is not None:
            where += f", g {float(site['gravity_m_s2']):.5f} m/s²"
        return where
    except (KeyError, TypeError, ValueError):
        return None


def _written_parts(w: Any, sep: str, f_digits: int, g_digits: int) -> tuple[str, str, str, str] | str:
    """A result's ``written``, for people: (f_b in mg, g_b in °/h, each joined by ``sep``,
    "verified" or "NOT verified", the set the block holds); or, when there is nothing to show,
    the words for it."""
    if not isinstance(w, dict):
        return "nothing"
    try:
        c = w["corrections"]
        f = sep.join(f"{x / MG:+.{f_digits}f}" for x in c["f_b_m_s2"])
        g = sep.join(f"{x / DEG_PER_H:+.{g_digits}f}" for x in c["g_b_rad_s"])
    except (KeyError, TypeError, ValueError):
        return "written (unreadable details)"
    return f, g, "verified" if w.get("verified") else "NOT verified", str(w.get("block_holds_set", "?"))


def _written_text(result: dict[str, Any] | None) -> str:
    """What the session wrote, for people: the corrections in mg and °/h and what the block holds."""
    if result is None:
        return "?"
    parts = _written_parts(result.get("written"), ", ", 4, 3)
    if isinstance(parts, str):
        return parts
    f, g, verified, holds = parts
    return f"f_b [{f}] mg, g_b [{g}] °/h; {verified}, block holds {holds} set"


def summarise(folder: Path) -> dict[str, Any] | None:
    """One record's row: None when ``folder`` is not a session record at all."""
    if not any((folder / n).exists() for n in ("meta.json", "result.json", "events.jsonl")):
        return None
    problems: list[str] = []
    meta = _read_json(folder / "meta.json", problems)
    result = _read_json(folder / "result.json", problems)
    ident = (meta or {}).get("identity") or (result or {}).get("block") or {}
    serial = ident.get("serial") if isinstance(ident, dict) else None
    status = (result or {}).get("status") if result is not None else None
    if result is None and not (folder / "result.json").exists():
        status = "incomplete"
        problems.append("no result.json (running, or cut short)")
    return {
        "record": folder.name,
        "path": str(folder),
        "when_utc": _when(folder, meta),
        "serial": serial,
        "site": _site_text((meta or {}).get("site")),
        "status": status or "?",
        "message": (result or {}).get("message"),
        "written": (result or {}).get("written"),
        "written_text": _written_text(result) if result is not None else "?",
        "operator": (meta or {}).get("operator"),
        "notes": (meta or {}).get("notes"),
        "virtual": (meta or {}).get("virtual_block") is not None,
        "problems": problems,
    }


def list_records(root: Path) -> list[dict[str, Any]]:
    """Every record under ``root``, oldest first."""
    if not root.is_dir():
        raise FileNotFoundError(f"--dir {root}: no such folder (sessions write to records/ by default)")
    rows = [r for d in sorted(root.iterdir()) if d.is_dir() and (r := summarise(d)) is not None]
    return sorted(rows, key=lambda r: (r["when_utc"] or "", r["record"]))


_STYLE = {"written": "green", "no-go": "red", "aborted": "yellow", "link-error": "red", "unverified": "bold red"}


def _short_written(w: Any) -> str:
    parts = _written_parts(w, " ", 3, 2)
    if isinstance(parts, str):
        return parts
    f, g, verified, holds = parts
    return f"f_b {f} mg\ng_b {g} °/h\n{verified}; holds {holds}"


def _short_site(site: str | None) -> str:
    return (site or "?").replace(", azimuth", "\nazimuth").replace(", gyrocompass", "\ngyrocompass")


def _list_table(rows: list[dict[str, Any]], root: Path) -> Table:
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=f"session records in {root}")
    for col in ("when (UTC)", "record", "serial", "site", "status", "written (to 0x2300)", "operator"):
        t.add_column(col)
    for r in rows:
        style = _STYLE.get(r["status"], "dim")
        status = f"[{style}]{escape(r['status'])}[/]"
        if r.get("virtual"):
            status += "\n[dim]virtual block[/]"
        if r["problems"]:
            status += "\n[dim]" + escape("; ".join(p.split(" (")[0] for p in r["problems"])) + "[/]"
        when = (r["when_utc"] or "?").replace("T", " ")[:16]
        t.add_row(
            when,
            escape(r["record"]),
            str(r["serial"] if r["serial"] is not None else "?"),
            escape(_short_site(r["site"])),
            status,
            escape(_short_written(r["written"]) if r["status"] != "incomplete" else "?"),
            escape(r["operator"] or ""),
        )
    return t


def find_record(arg: str, root: Path) -> Path:
    """``arg`` as a folder, or as the name of one under ``root``."""
    for p in (Path(arg), root / arg):
        if p.is_dir():
            return p
    raise FileNotFoundError(f"no record {arg!r} (neither a folder nor one in {root})")


def detail(folder: Path) -> dict[str, Any]:
    """One record in full: its row, meta.json, result.json (without the per-stage matrices), files."""
    row = summarise(folder)
    if row is None:
        raise FileNotFoundError(f"{folder} is not a session record (no meta.json, result.json or events.jsonl)")
    problems: list[str] = []
    meta = _read_json(folder / "meta.json", problems) or {}
    result = _read_json(folder / "result.json", problems) or {}
    files = {p.name: p.stat().st_size for p in sorted(folder.iterdir()) if p.is_file()}
    last_t = None
    try:
        with (folder / "events.jsonl").open(encoding="utf-8") as fh:
            for line in fh:
                try:
                    last_t = json.loads(line).get("t_s", last_t)
                except ValueError:
                    pass
    except OSError:
        pass
    return {
        **row,
        "duration_s": last_t,
        "link": meta.get("link"),
        "virtual_block": meta.get("virtual_block"),
        "profile": meta.get("profile"),
        "config": meta.get("config"),
        "identity": meta.get("identity") or result.get("block"),
        "review": result.get("review"),
        "corrections": result.get("corrections"),
        "link_counters": result.get("link"),
        "files": files,
    }


def _fmt3(values: Any, scale: float, fmt: str) -> str:
    try:
        return "[" + ", ".join(format(float(x) / scale, fmt) for x in values) + "]"
    except (TypeError, ValueError):
        return "?"


def _observable_text(flags: Any) -> str:
    """The axes the pose observes, in words: ``X``, ``X Y Z``, or ``none``."""
    try:
        axes = [a for a, f in zip("XYZ", flags, strict=True) if bool(f)]
    except (TypeError, ValueError):
        return "?"
    return " ".join(axes) or "none"


def _show(d: dict[str, Any], out: Console) -> None:
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=f"session record {escape(d['path'])}", show_header=False)
    t.add_column(justify="right")
    t.add_column()
    style = _STYLE.get(d["status"], "dim")
    t.add_row("status", f"[{style}]{escape(d['status'])}[/]: {escape(d['message'] or '')}")
    dur = d.get("duration_s")
    dur_text = f" ({dur:.0f} s)" if isinstance(dur, (int, float)) and math.isfinite(dur) else ""
    t.add_row("when (UTC)", f"{d['when_utc'] or '?'}{dur_text}")
    ident = d.get("identity") or {}
    block = f"{ident.get('name', '?')} serial {ident.get('serial', '?')}"
    vb = d.get("virtual_block")
    if isinstance(vb, dict):
        block += f", a virtual block (scenario {vb.get('scenario', '?')}, seed {vb.get('seed', '?')})"
    t.add_row("block", escape(f"{block}, coefficients revision {ident.get('coefficient_revision', '?')}"))
    t.add_row("site", escape(d["site"] or "?"))
    if d.get("link"):
        t.add_row("link", escape(", ".join(f"{k} {v}" for k, v in d["link"].items())))
    if d.get("operator") or d.get("notes"):
        t.add_row("operator", escape(d.get("operator") or "?"))
        t.add_row("notes", escape(d.get("notes") or ""))
    if d.get("review"):
        r = d["review"]
        reasons = "".join(f"\n{escape(str(x))}" for x in r.get("reasons", []))
        t.add_row("review", ("GO" if r.get("go") else "NO-GO") + reasons)
    t.add_row("written", escape(d["written_text"]))
    if d.get("link_counters"):
        lc = d["link_counters"]
        t.add_row("link counters", escape(", ".join(f"{k} {v}" for k, v in lc.items() if not isinstance(v, list))))
    for p in d["problems"]:
        t.add_row("[red]problem[/]", escape(p))
    t.add_row("files", escape(", ".join(f"{n} ({s} B)" for n, s in d["files"].items())))
    out.print(t)
    c = d.get("corrections")
    if isinstance(c, dict) and "f_b" in c and "g_b" in c:
        ct = Table(title="corrections (estimate ± 1σ; what was to be written)")
        for col in ("", "estimate", "1σ", "to write", "observed axes"):
            ct.add_column(col, justify="right")
        for label, part, si, scale, digits in (
            ("f_b (mg)", c["f_b"], "m_s2", MG, 4),
            ("g_b (°/h)", c["g_b"], "rad_s", DEG_PER_H, 3),
        ):
            ct.add_row(
                label,
                _fmt3(part.get(f"value_{si}"), scale, f"+.{digits}f"),
                _fmt3(part.get(f"sigma_{si}"), scale, f".{digits}f"),
                _fmt3(part.get(f"to_write_{si}"), scale, f"+.{digits}f"),
                _observable_text(part.get("observable")),
            )
        out.print(ct)


def run(args: argparse.Namespace, out: Console) -> int:
    from rich.markup import escape

    root = Path(args.dir)
    if args.action == "list":
        if args.record:
            raise UsageError("records list takes no RECORD (records show RECORD shows one)")
        rows = list_records(root)
        if args.json:
            print(json.dumps(rows), flush=True)
        elif not rows:
            out.print(f"no session records in {escape(str(root))}")
        else:
            out.print(_list_table(rows, root))
        return EXIT_OK
    if not args.record:
        raise UsageError("records show needs a RECORD (a folder, or its name under --dir)")
    d = detail(find_record(args.record, root))
    if args.json:
        print(json.dumps(d), flush=True)
    else:
        _show(d, out)
    return EXIT_OK


