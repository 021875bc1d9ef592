"""``sinsbench coeffs``: read the block's coefficient set (and its 0x2300), back it up to a file,
restore one.

* ``backup FILE`` never overwrites a file (exit 3); the file records the block it was read from
  (a ``[backup]`` table: device, serial, revision, CRC, time).
* ``restore FILE`` refuses a file from another serial, or one that names no block, unless
  ``--force``; shows what would change, coefficient by coefficient with units, and asks
  ``[y/N]`` (``--yes`` to skip; with no terminal and no ``--yes`` it refuses and writes nothing). The
  confirmation shows 0x2300 beside the diff: a restore clears its apply flag before the first
  coefficient and zeroes it after the store (docs/reliability.md, "Every write whole or repaired").
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sinsbench.commands.common import STATUS_EXIT, FilePath, add_link_options, open_link, profile_from_args
from sinsbench.core.units import DEG_PER_H, G0, MG
from sinsbench.errors import EXIT_ABORTED, EXIT_OK, UsageError

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from sinsbench.core.coefficients import CoefficientSet
    from sinsbench.protocol.od import ObjectMap


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("coeffs", help="read, back up or restore the block's coefficient set")
    p.add_argument("action", choices=("read", "backup", "restore"))
    p.add_argument(
        "file",
        nargs="?",
        action=FilePath,
        help="backup: a new file to write (never overwritten); restore: the file to store",
    )
    p.add_argument("--yes", action="store_true", help="restore: store without asking")
    p.add_argument(
        "--force", action="store_true", help="restore: store a file backed up from another block (or from none)"
    )
    add_link_options(p)
    p.set_defaults(run=run)


# --- names and units of every sub-index ----------------------------------------------------
_DIMLESS = ("", 1e-6, "ppm")
_MIS = ("", 1e-6, "µrad")


def coefficient_names(objects: ObjectMap | None = None) -> list[tuple[int, int, str, str, float, str]]:
    """(index, sub, name, SI unit, human unit in SI, human unit name) of the accelerometer object's
    subs 1–21 and the gyro object's 1–30 (``objects``: a profile's; default the shipped one's), in
    OD order."""
    from sinsbench.core.coefficients import OFFDIAG_NAMES
    from sinsbench.files.eds import load_od

    o = objects or load_od().objects
    rows: list[tuple[int, int, str, str, float, str]] = []
    for index, s, b, m, bias_unit in (
        (o.accelerometer, "S", "b", "M", ("m/s²", MG, "mg")),
        (o.gyro, "K", "bg", "N", ("rad/s", DEG_PER_H, "°/h")),
    ):
        names = (
            [(f"{s}+ {a}", _DIMLESS) for a in "XYZ"]
            + [(f"{s}- {a}", _DIMLESS) for a in "XYZ"]
            + [(f"{b} {a}", bias_unit) for a in "XYZ"]
            + [(f"{m}+ {p}", _MIS) for p in OFFDIAG_NAMES]
            + [(f"{m}- {p}", _MIS) for p in OFFDIAG_NAMES]
        )
        if index == o.gyro:
            names += [(f"F {r}{c}", ("rad/s per m/s²", DEG_PER_H / G0, "°/h per g")) for r in "XYZ" for c in "XYZ"]
        rows += [(index, sub, n, u[0], u[1], u[2]) for sub, (n, u) in enumerate(names, start=1)]
    return rows


def _values(cs: CoefficientSet) -> list[float]:
    return cs.accel_od() + cs.gyro_od()


def float32_text(v: float) -> str:
    """A REAL32 value as the block holds it: the shortest decimal that is that float32
    (``-0.0008``, not the double's ``-0.00079999998``)."""
    import numpy as np

    return str(np.float32(v))


def people_text(name: str, v: float, scale: float, unit: str) -> str:
    """A coefficient in people's units: a scale factor's ppm from 1, a bias in mg or °/h, a
    misalignment in µrad, a g-sensitivity in °/h per g."""
    if name[0] in "SK":
        return f"{(v - 1.0) / scale:+.1f} {unit} from 1"
    return f"{v / scale:+.4f} {unit}" if unit in ("mg", "°/h") else f"{v / scale:+.2f} {unit}"


def _table(cs: CoefficientSet, objects: ObjectMap | None = None) -> Table:
    from rich.table import Table

    from sinsbench.files.eds import load_od

    o = objects or load_od().objects
    t = Table(title=f"coefficient set (0x{o.accelerometer:04X} accelerometer, 0x{o.gyro:04X} gyro)")
    for col in ("index", "sub", "name", "value (REAL32)", "SI unit", "for people"):
        t.add_column(col, justify="right")
    for (index, sub, name, unit, scale, human), v in zip(coefficient_names(o), _values(cs), strict=True):
        t.add_row(f"0x{index:04X}", str(sub), name, float32_text(v), unit or "—", people_text(name, v, scale, human))
    return t


def diff_sets(block: CoefficientSet, new: CoefficientSet, objects: ObjectMap | None = None) -> list[dict[str, Any]]:
    """The coefficients that storing ``new`` would change (as REAL32, as the block holds them):
    index, sub, name, the block's and the new value in SI, the change in a unit for people."""
    old_v = _values(block.as_float32())
    new_v = _values(new.as_float32())
    out = []
    for (index, sub, name, unit, scale, human), a, b in zip(coefficient_names(objects), old_v, new_v, strict=True):
        if a != b:
            out.append(
                {
                    "index": index,
                    "sub": sub,
                    "name": name,
                    "unit": unit,
                    "block": a,
                    "file": b,
                    "change": (b - a) / scale,
                    "change_unit": human,
                }
            )
    return out


def _diff_table(rows: list[dict[str, Any]], title: str) -> Table:
    from rich.table import Table

    t = Table(title=title)
    for col in ("index", "sub", "name", "block now", "file", "SI unit", "change"):
        t.add_column(col, justify="right")
    for r in rows:
        t.add_row(
            f"0x{r['index']:04X}",
            str(r["sub"]),
            r["name"],
            f"{r['block']:.9g}",
            f"{r['file']:.9g}",
            r["unit"] or "-",
            f"{r['change']:+.4f} {r['change_unit']}",
        )
    return t


# --- the backup file -------------------------------------------------------------------------
def backup_text(cs: CoefficientSet, ident: Any, ram_crc: int) -> str:
    """The backup file: the set in the sinsbench format, then a ``[backup]`` table naming the
    block it was read from."""
    taken = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    return (
        f"# backup of {ident.name} serial {ident.serial}, revision {ident.coefficient_revision}, "
        f"CRC 0x{ident.coefficient_crc:08X}, {taken}\n"
        + cs.to_toml()
        + "\n[backup]  # the block this set was read from (sinsbench coeffs backup)\n"
        + f"device = {json.dumps(ident.name)}\n"
        + f"serial = {int(ident.serial)}\n"
        + f"revision = {int(ident.coefficient_revision)}\n"
        + f"stored_crc = 0x{int(ident.coefficient_crc):08X}\n"
        + f"ram_crc = 0x{ram_crc:08X}\n"
        + f'taken_utc = "{taken}"\n'
    )


def file_serial(path: Path, text: str) -> tuple[int | None, str]:
    """The serial of the block ``path`` was backed up from, and where that was read: the file's
    ``[backup]`` table, else the ``meta.json`` of the session record it lies in; (None, why) when
    neither names one."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        doc = {}
    b = doc.get("backup")
    if isinstance(b, dict) and isinstance(b.get("serial"), int) and not isinstance(b.get("serial"), bool):
        return int(b["serial"]), f"{path} [backup] serial"
    meta = path.parent / "meta.json"
    if meta.is_file():
        try:
            serial = json.loads(meta.read_text(encoding="utf-8"))["identity"]["serial"]
            return int(serial), f"the session record {meta}"
        except (ValueError, KeyError, TypeError):
            pass
    return None, f"{path} names no block (no [backup] serial, not in a session record)"


def _what_2300_holds(apply: int) -> str:
    """What a restore does to 0x2300, in words for the confirmation."""
    if apply:
        return (
            "0x2300 is applied (sub 8 = 1): its corrections were estimated against the set now in the block, "
            "so the restore sets apply = 0 (read back) before the first coefficient and zeroes 0x2300 after "
            "the store; run a countdown on the new set for new corrections"
        )
    return "0x2300 is not applied (sub 8 = 0): it stays unapplied, and is zeroed after the store"


def _ask(out: Console, question: str) -> bool:
    """y/N on the terminal; anything but y/yes is a no."""
    out.print(question, end="", markup=False, highlight=False)  # "[y/N]" exactly as written
    try:
        return input().strip().lower() in ("y", "yes")
    except (EOFError, KeyboardInterrupt):
        out.print()
        return False


# --- the command -----------------------------------------------------------------------------
def run(args: argparse.Namespace, out: Console) -> int:
    from rich.markup import escape

    from sinsbench.commands.status import corrections_2300, corrections_table
    from sinsbench.files.coefficient_file import coefficients_from_toml
    from sinsbench.session.identity import check_identity, read_identity

    if args.action in ("backup", "restore") and not args.file:
        raise UsageError(f"coeffs {args.action} needs a FILE")
    if args.action != "restore" and (args.yes or args.force):
        raise UsageError(
            "--yes/--force are for coeffs restore"
            + ("; a backup never overwrites a file: give a new FILE" if args.action == "backup" else "")
        )
    new: CoefficientSet | None = None
    if args.action == "backup":
        path = Path(args.file)
        if path.exists():
            raise FileExistsError(f"{path} exists: a backup never overwrites a file, give a new FILE")
    elif args.action == "restore":
        path = Path(args.file)
        text = path.read_text(encoding="utf-8")  # a missing file: exit 3 before the link is opened
        new = coefficients_from_toml(text, args.file)
    profile = profile_from_args(args)
    if new is not None:
        refused = new.as_float32().range_violations(profile.ranges)
        if refused:
            raise ValueError(f"{path}: the block would refuse: " + "; ".join(refused))
    link, _ = open_link(args, profile)
    try:
        ident = read_identity(link.identity)
        check_identity(ident, profile)  # WrongDeviceError: exit 8
        cs = link.read_coefficients()
        if args.action == "read":
            out.print(_table(cs, link.od.objects))
            ram = cs.crc32()
            same = "RAM holds the stored set"
            if ram != ident.coefficient_crc:
                same = "[red]RAM differs from the stored set[/]"
            out.print(
                f"revision {ident.coefficient_revision}, stored CRC 0x{ident.coefficient_crc:08X} "
                f"(of what was read: 0x{ram:08X}): {same}",
                soft_wrap=True,
            )
            out.print(corrections_table(corrections_2300(link)))
            return EXIT_OK
        if args.action == "backup":
            try:
                with path.open("x", encoding="utf-8") as fh:  # never overwrite, even a file made meanwhile
                    fh.write(backup_text(cs, ident, cs.crc32()))
            except FileExistsError:
                raise FileExistsError(f"{path} exists: a backup never overwrites a file, give a new FILE") from None
            out.print(f"backed up {ident.name} serial {ident.serial} to {path} (CRC 0x{cs.crc32():08X})")
            return EXIT_OK
        assert new is not None
        serial, source = file_serial(path, text)
        if serial != ident.serial:
            why = source if serial is None else f"{source} is {serial}; this block is serial {ident.serial}"
            if not args.force:
                raise UsageError(f"refused: {why}; nothing was written (--force to store it anyway)")
            out.print(f"[yellow]--force:[/] {escape(why)}")
        rows = diff_sets(cs, new, link.od.objects)
        target_crc = new.as_float32().crc32()
        if not rows and target_crc == ident.coefficient_crc:
            out.print(
                f"the block already holds this set, in RAM and stored (revision {ident.coefficient_revision}, "
                f"CRC 0x{target_crc:08X}): nothing to store"
            )
            return EXIT_OK
        if cs.crc32() != ident.coefficient_crc:
            out.print(
                f"[yellow]note:[/] the block's RAM (CRC 0x{cs.crc32():08X}) is not its stored set "
                f"(CRC 0x{ident.coefficient_crc:08X}); what changes is shown against RAM",
                soft_wrap=True,
            )
        if rows:
            out.print(_diff_table(rows, f"storing {path} changes {len(rows)} of 51 coefficients"))
        else:
            out.print(f"RAM already holds {path}, but the stored set differs (CRC 0x{ident.coefficient_crc:08X})")
        out.print(
            f"stored now: revision {ident.coefficient_revision}, CRC 0x{ident.coefficient_crc:08X}; "
            f"after: revision {ident.coefficient_revision + 1}, CRC 0x{target_crc:08X}"
        )
        held = corrections_2300(link)
        out.print(corrections_table(held))
        out.print(_what_2300_holds(held["apply"]), soft_wrap=True)
        if not args.yes:
            if not sys.stdin.isatty():
                out.print("[yellow]not a terminal: nothing was written (--yes stores without asking)[/]")
                return EXIT_ABORTED
            if not _ask(out, f"Store this set in block serial {ident.serial}? [y/N] "):
                out.print("nothing was written")
                return EXIT_ABORTED
        from sinsbench.session.result import write_status
        from sinsbench.session.writeback import restore_coefficients

        link.stop_stream()
        # what the restore falls back to, read again after the prompt; it begins only in the power-up
        # the diff was read in (a block restarted meanwhile is refused, nothing written)
        cs, previous = link.read_coefficients(), link.read_corrections()
        outcome = restore_coefficients(link, new, cs, power_on=int(ident.power_on_count), previous=previous)
        out.print(("[green]" if outcome.ok else "[red]") + escape(outcome.message) + "[/]", soft_wrap=True)
        if outcome.interrupted and not outcome.unverified:
            return EXIT_ABORTED
        return STATUS_EXIT[write_status(outcome)]
    finally:
        link.close()
