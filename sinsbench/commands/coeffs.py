"""``sinsbench coeffs``: read the block's coefficient set, back it up to a file, restore one."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from ..coefficients import OFFDIAG_NAMES, CoefficientSet
from ..identity import check_identity, read_identity
from ..writeback import restore_coefficients
from .common import EXIT_LINK, EXIT_OK, add_link_options, open_link, profile_from_args


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("coeffs", help="read, back up or restore the block's coefficient set")
    p.add_argument("action", choices=("read", "backup", "restore"))
    p.add_argument("file", nargs="?", help="backup: the file to write; restore: the file to store in the block")
    add_link_options(p)
    p.set_defaults(run=run)


def _table(cs: CoefficientSet) -> Table:
    t = Table(title="coefficient set (0x2100 accelerometer, 0x2200 gyro)")
    for col in ("index", "sub", "name", "value"):
        t.add_column(col, justify="right")
    names = (
        [f"S+ {a}" for a in "XYZ"]
        + [f"S- {a}" for a in "XYZ"]
        + [f"b {a} (m/s²)" for a in "XYZ"]
        + [f"M+ {p}" for p in OFFDIAG_NAMES]
        + [f"M- {p}" for p in OFFDIAG_NAMES]
    )
    for sub, (n, v) in enumerate(zip(names, cs.accel_od(), strict=True), start=1):
        t.add_row("0x2100", str(sub), n, f"{v:.9g}")
    gnames = [n.replace("S", "K").replace("M", "N").replace("m/s²", "rad/s").replace("b ", "bg ") for n in names]
    gnames += [f"F {r}{c}" for r in "XYZ" for c in "XYZ"]
    for sub, (n, v) in enumerate(zip(gnames, cs.gyro_od(), strict=True), start=1):
        t.add_row("0x2200", str(sub), n, f"{v:.9g}")
    return t


def run(args: argparse.Namespace, out: Console) -> int:
    if args.action in ("backup", "restore") and not args.file:
        raise ValueError(f"coeffs {args.action} needs a FILE")
    profile = profile_from_args(args)
    link, _ = open_link(args, profile)
    try:
        ident = read_identity(link.identity)
        check_identity(ident, profile)  # WrongDeviceError: exit 8
        cs = link.read_coefficients()
        if args.action == "read":
            out.print(_table(cs))
            out.print(
                f"revision {ident.coefficient_revision}, stored CRC 0x{ident.coefficient_crc:08X} "
                f"(of what was read: 0x{cs.crc32():08X})"
            )
            return EXIT_OK
        if args.action == "backup":
            path = Path(args.file)
            path.write_text(
                f"# backup of {ident.name} serial {ident.serial}, revision {ident.coefficient_revision}, "
                f"CRC 0x{ident.coefficient_crc:08X}, {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}\n"
                + cs.to_toml(),
                encoding="utf-8",
            )
            out.print(f"backed up to {path} (CRC 0x{cs.crc32():08X})")
            return EXIT_OK
        new = CoefficientSet.from_toml(Path(args.file).read_text(encoding="utf-8"), args.file)
        link.stop_stream()
        outcome = restore_coefficients(link, new, cs)
        out.print(("[green]" if outcome.ok else "[red]") + outcome.message + "[/]")
        return EXIT_OK if outcome.ok else EXIT_LINK
    finally:
        link.close()
