"""The DBC of a SINS-R1 on CANopen, generated from its EDS with cantools' database objects, so that
any CAN tool (cantools, SavvyCAN, Vector CANdb++, PCAN-Explorer) decodes a capture into the samples
the driver reads.

The frames of one node-ID (the profile's ``[canopen] node_id`` unless another is asked for): the
sample TPDOs as the EDS maps them (COB-IDs from 0x1800–0x1803 sub 1, ``$NODEID`` the node-ID;
mappings 0x1A00–0x1A03; each signal's name and type from the mapped entry; the LSBs of 0x2000 subs 2
and 3 as the factors of the Δv and Δθ signals, m/s and rad per count, so a raw decode gives the
counts; the status word as one signal per ICD bit and its reserved byte), the SDO request and
response (0x600/0x580 + ID) and the heartbeat (0x700 + ID). Intel byte order, as CANopen.

``profiles/sins-r1.dbc`` is this module's output for the shipped profile::

    python -m sinsbench.files.dbc                    # write it again
    python -m sinsbench.files.dbc --check            # exit 1 when the shipped file is not what the EDS gives
    python -m sinsbench.files.dbc --node-id 0x21 --out node21.dbc   # another block's
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sinsbench.files.device_profile import load_profile
from sinsbench.files.eds import default_eds, load_od
from sinsbench.protocol.od import TPDO_COMMUNICATION, TPDO_MAPPING, ObjectMap
from sinsbench.protocol.samples import (
    STATUS_ACCEL_FAULT,
    STATUS_CORRECTIONS_APPLIED,
    STATUS_CRC_MISMATCH,
    STATUS_GYRO_FAULT,
    STATUS_NAMES,
    STATUS_OVER_RANGE,
    STATUS_SPIN_MOTOR,
    STATUS_TEMPERATURE,
    STATUS_WARM_UP,
)

DV_SUBS = (1, 2, 3)
DTH_SUBS = (4, 5, 6)
"""The sample object's subs that carry dv and dth counts (ICD §1: X, Y, Z each)."""
SIGNED_TYPES = {0x02: 8, 0x03: 16, 0x04: 32}
"""CiA 301 data types INTEGER8/16/32 → bits."""
UNSIGNED_TYPES = {0x05: 8, 0x06: 16, 0x07: 32}
"""UNSIGNED8/16/32 → bits."""
STATUS_SIGNALS = {
    STATUS_ACCEL_FAULT: "Status_accel_fault",
    STATUS_GYRO_FAULT: "Status_gyro_fault",
    STATUS_SPIN_MOTOR: "Status_spin_motor",
    STATUS_OVER_RANGE: "Status_over_range",
    STATUS_TEMPERATURE: "Status_temperature",
    STATUS_CRC_MISMATCH: "Status_crc_mismatch",
    STATUS_CORRECTIONS_APPLIED: "Status_corrections_applied",
    STATUS_WARM_UP: "Status_warm_up",
}
"""The status word's bits (ICD §1) as one-bit signals; bits 8–15 are ``Status_reserved``."""
STATUS_RESERVED_SIGNAL = "Status_reserved"
SDO_RX, SDO_TX, HEARTBEAT_COB = 0x600, 0x580, 0x700
"""CiA 301 function codes of the SDO request (host → block), its response and the heartbeat."""
NMT_STATES = {0: "boot-up", 4: "stopped", 5: "operational", 127: "pre-operational"}
NODE = "SINS_R1"
HOST = "Host"


def default_dbc() -> Path:
    """The shipped DBC (beside the EDS)."""
    return default_eds().with_name("sins-r1.dbc")


def _signal_name(name: str) -> str:
    """A DBC identifier from an EDS parameter name: ``dv counts X`` → ``dv_X``."""
    text = re.sub(r"\bcounts\b", "", name)
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_")


def _status_signals(cantools: Any, start: int) -> list[Any]:
    """The status word at bit ``start``: one signal per ICD bit, then the reserved byte."""
    Signal = cantools.database.can.Signal
    out = [
        Signal(name, start + bit.bit_length() - 1, 1, receivers=[HOST], comment=STATUS_NAMES[bit])
        for bit, name in STATUS_SIGNALS.items()
    ]
    out.append(
        Signal(STATUS_RESERVED_SIGNAL, start + 8, 8, receivers=[HOST], comment="bits 8-15: reserved, read 0 (ICD 1)")
    )
    return out


def _tpdo_signals(cantools: Any, od: Any, o: ObjectMap, mapping: int, where: Path) -> tuple[list[Any], int]:
    """The signals of one TPDO mapping object and the TPDO's length in bytes; ValueError when it
    maps something that is not a sample field, or a field at another width than its type's."""
    can_db = cantools.database.can
    dv_lsb = float(od[o.dv_lsb[0]][o.dv_lsb[1]].default)
    dth_lsb = float(od[o.dth_lsb[0]][o.dth_lsb[1]].default)
    signals: list[Any] = []
    bit = 0
    for k in range(1, int(od[mapping][0].default) + 1):
        entry = int(od[mapping][k].default)
        index, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        if index != o.sample:
            raise ValueError(
                f"{where}: 0x{mapping:04X} sub {k} maps 0x{index:04X}, not a sample field (0x{o.sample:04X})"
            )
        var = od[o.sample][sub]
        width = SIGNED_TYPES.get(var.data_type) or UNSIGNED_TYPES.get(var.data_type)
        if width != bits:
            raise ValueError(
                f"{where}: 0x{mapping:04X} sub {k} maps 0x{o.sample:04X} sub {sub} as {bits} bits, not {width}"
            )
        if sub == ObjectMap.STATUS_SUB and bits == 16:
            signals += _status_signals(cantools, bit)
        else:
            factor, unit = 1.0, None
            if sub in DV_SUBS:
                factor, unit = dv_lsb, "m/s"
            elif sub in DTH_SUBS:
                factor, unit = dth_lsb, "rad"
            elif var.name.replace(" ", "").endswith(",us"):  # "Block time, us"
                unit = "us"
            signed = var.data_type in SIGNED_TYPES
            lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
            signals.append(
                can_db.Signal(
                    _signal_name(var.name),
                    bit,
                    bits,
                    is_signed=signed,
                    conversion=cantools.database.conversion.BaseConversion.factory(scale=factor),
                    minimum=lo * factor,
                    maximum=hi * factor,
                    unit=unit,
                    receivers=[HOST],
                    comment=f"0x{o.sample:04X} sub {sub}: {var.name}",
                )
            )
        bit += bits
    return signals, bit // 8


def _sdo_signals(cantools: Any, receiver: str) -> list[Any]:
    """An SDO frame as an expedited transfer lays it out (a segmented one carries data in bytes 1-7)."""
    Signal = cantools.database.can.Signal
    to = [receiver]
    return [
        Signal("SDO_command", 0, 8, receivers=to, comment="command specifier (CiA 301)"),
        Signal("SDO_index", 8, 16, receivers=to, comment="object index"),
        Signal("SDO_subindex", 24, 8, receivers=to, comment="object sub-index"),
        Signal("SDO_data", 32, 32, receivers=to, comment="expedited data, or the abort code of an abort"),
    ]


def dbc_database(eds: Path | None = None, node_id: int | None = None) -> Any:
    """The cantools ``Database`` of a block at ``node_id`` (default: the shipped profile's) with the
    EDS ``eds`` (default: the shipped profile's); ValueError when the EDS maps something that is not
    a sample field."""
    import canopen
    import cantools

    profile = load_profile()
    path = eds or profile.eds
    node = profile.can_node_id if node_id is None else node_id
    checked = load_od(path, node, objects=profile.objects)  # the EDS checked: the sample and the LSBs are there
    o, n_tpdo = checked.objects, checked.tpdo_count
    od: Any = canopen.import_od(str(path), node)  # canopen is untyped here
    can_db = cantools.database.can
    conversion: Any = cantools.database.conversion.BaseConversion  # its choices want an OrderedDict of a union
    messages = []
    for n in range(n_tpdo):
        cob_id = int(od[TPDO_COMMUNICATION + n][1].default) & 0x7FF
        signals, length = _tpdo_signals(cantools, od, o, TPDO_MAPPING + n, path)
        closes = "closes a sample: a sample missing an earlier TPDO since the last one is lost"
        messages.append(
            can_db.Message(
                cob_id, f"TPDO{n + 1}", length, signals, senders=[NODE], comment=closes if n == n_tpdo - 1 else None
            )
        )
    messages.append(can_db.Message(SDO_RX + node, "SDO_request", 8, _sdo_signals(cantools, NODE), senders=[HOST]))
    messages.append(can_db.Message(SDO_TX + node, "SDO_response", 8, _sdo_signals(cantools, HOST), senders=[NODE]))
    state = can_db.Signal(
        "NMT_state",
        0,
        8,
        conversion=conversion.factory(choices=dict(NMT_STATES)),
        receivers=[HOST],
        comment="NMT state; 0 is the boot-up message",
    )
    messages.append(can_db.Message(HEARTBEAT_COB + node, "Heartbeat", 1, [state], senders=[NODE]))
    nodes = [
        can_db.Node(NODE, comment=f"SINS-R1 at node-ID 0x{node:02X}, from {path.name} by sinsbench.files.dbc"),
        can_db.Node(HOST),
    ]
    return can_db.Database(messages=messages, nodes=nodes, version="")


def dbc_text(eds: Path | None = None, node_id: int | None = None) -> str:
    """The DBC text of :func:`dbc_database` (cantools writes CRLF; the shipped file has LF)."""
    return str(dbc_database(eds, node_id).as_dbc_string()).replace("\r\n", "\n")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sinsbench.files.dbc", description=__doc__.split("\n\n")[0])
    p.add_argument("--eds", type=Path, help="the EDS (default: the shipped SINS-R1 one)")
    p.add_argument(
        "--node-id", type=lambda t: int(t, 0), default=None, help="the block's node-ID (default: the profile's)"
    )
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
