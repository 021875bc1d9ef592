"""The DBC of the block's sample TPDOs, generated from its EDS, so that any CAN tool (cantools,
SavvyCAN, Vector CANdb++, PCAN-Explorer) decodes a capture into the samples the driver reads.

Everything comes from the EDS: the COB-IDs of TPDO1–4 (0x1800–0x1803 sub 1, ``$NODEID`` taken as
the node-ID asked for), their mappings (0x1A00–0x1A03: entries of 0x2010), each mapped entry's
name and data type, and the LSBs of 0x2000 subs 2 and 3 as the factors of the Δv and Δθ
signals (m/s and rad per count; a raw decode gives the counts). Intel byte order, as CANopen.

``profiles/sins-r1.dbc`` is this module's output for the shipped EDS and node-ID 0x20:

    python -m sinsbench.files.dbc            # write it again
    python -m sinsbench.files.dbc --check    # exit 1 when the shipped file is not what the EDS gives
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sinsbench.files.eds import default_eds, load_od
from sinsbench.protocol.od import TPDO_COMMUNICATION, TPDO_MAPPING

DV_SUBS = (1, 2, 3)
DTH_SUBS = (4, 5, 6)
"""The sample object's subs that carry dv and dth counts (ICD §1: X, Y, Z each)."""
SIGNED_TYPES = {0x02: 8, 0x03: 16, 0x04: 32}
"""CiA 301 data types INTEGER8/16/32 → bits."""
UNSIGNED_TYPES = {0x05: 8, 0x06: 16, 0x07: 32}
"""UNSIGNED8/16/32 → bits."""
NODE = "SINS_R1"
HOST = "Host"


def default_dbc() -> Path:
    """The shipped DBC (beside the EDS)."""
    return default_eds().with_name("sins-r1.dbc")


def _signal_name(name: str) -> str:
    """A DBC identifier from an EDS parameter name: ``dv counts X`` → ``dv_X``."""
    text = re.sub(r"\bcounts\b", "", name)
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_")


def _g(x: float) -> str:
    return f"{x:.10g}"


def dbc_text(eds: Path | None = None, node_id: int = 0x20) -> str:
    """The DBC of TPDO1–4 as the EDS maps them, for a block at ``node_id``; ValueError when the EDS
    maps something that is not a sample field."""
    import canopen

    path = eds or default_eds()
    o = load_od(path, node_id).objects  # the EDS checked, and where the sample and the LSBs are
    od: Any = canopen.import_od(str(path), node_id)  # canopen is untyped here
    sample = o.sample
    dv_lsb = float(od[o.dv_lsb[0]][o.dv_lsb[1]].default)
    dth_lsb = float(od[o.dth_lsb[0]][o.dth_lsb[1]].default)
    n_tpdo = load_od(path, node_id).tpdo_count
    tpdo_comm = [TPDO_COMMUNICATION + k for k in range(n_tpdo)]
    tpdo_map = [TPDO_MAPPING + k for k in range(n_tpdo)]
    lines = [
        'VERSION ""',
        "",
        "NS_ :",
        "",
        "BS_:",
        "",
        f"BU_: {NODE} {HOST}",
        "",
    ]
    comments = [
        f'CM_ "SINS-R1 sample TPDOs at node-ID 0x{node_id:02X}, generated from {path.name} by '
        'sinsbench.files.dbc; TPDO4 closes a sample: a sample missing TPDO1-3 since the last TPDO4 is lost.";'
    ]
    for n, (comm, mapping) in enumerate(zip(tpdo_comm, tpdo_map, strict=True), start=1):
        cob_id = int(od[comm][1].default) & 0x7FF
        count = int(od[mapping][0].default)
        signals, bit = [], 0
        for k in range(1, count + 1):
            entry = int(od[mapping][k].default)
            index, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
            if index != sample:
                raise ValueError(
                    f"{path}: 0x{mapping:04X} sub {k} maps 0x{index:04X}, not a sample field (0x{sample:04X})"
                )
            var = od[sample][sub]
            signed = var.data_type in SIGNED_TYPES
            width = SIGNED_TYPES.get(var.data_type) or UNSIGNED_TYPES.get(var.data_type)
            if width != bits:
                raise ValueError(
                    f"{path}: 0x{mapping:04X} sub {k} maps 0x{sample:04X} sub {sub} as {bits} bits, not {width}"
                )
            factor, unit = 1.0, ""
            if sub in DV_SUBS:
                factor, unit = dv_lsb, "m/s"
            elif sub in DTH_SUBS:
                factor, unit = dth_lsb, "rad"
            elif var.name.replace(" ", "").endswith(",us"):  # "Block time, us"
                unit = "us"
            lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
            name = _signal_name(var.name)
            signals.append(
                f' SG_ {name} : {bit}|{bits}@1{"-" if signed else "+"} ({_g(factor)},0) '
                f'[{_g(lo * factor)}|{_g(hi * factor)}] "{unit}" {HOST}'
            )
            comments.append(f'CM_ SG_ {cob_id} {name} "0x{sample:04X} sub {sub}: {var.name}";')
            bit += bits
        lines.append(f"BO_ {cob_id} TPDO{n}: {bit // 8} {NODE}")
        lines.extend(signals)
        lines.append("")
    return "\n".join([*lines, *comments, ""])


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sinsbench.files.dbc", description=__doc__.split("\n\n")[0])
    p.add_argument("--eds", type=Path, help="the EDS (default: the shipped SINS-R1 one)")
    p.add_argument("--node-id", type=lambda t: int(t, 0), default=0x20, help="the block's node-ID (0x20)")
    p.add_argument("--out", type=Path, help="the DBC to write or check (default: the shipped one)")
    p.add_argument("--check", action="store_true", help="only check that the file is what the EDS gives")
    args = p.parse_args(argv)
    out = args.out or default_dbc()
    text = dbc_text(args.eds, args.node_id)
    if args.check:
        have = out.read_text(encoding="utf-8") if out.exists() else None
        if have != text:
            eds = args.eds or default_eds()
            print(f"{out} is not what {eds} gives: run python -m sinsbench.files.dbc", file=sys.stderr)
            return 1
        return 0
    out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
