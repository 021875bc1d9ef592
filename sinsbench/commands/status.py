"""``sinsbench status``: what the block on the link is and what it holds, read only (nothing is
written, the stream is left as it is): identity, NMT or streaming state, temperature (0x2011),
the last status word by bit name, the pre-launch corrections 0x2300 and whether they are
applied, and the stored coefficient set's revision and CRC (0x2400) against the set in RAM."""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

from sinsbench.commands.common import add_link_options, open_link, profile_from_args
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.errors import EXIT_BLOCK, EXIT_OK

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from sinsbench.link import BlockLink

STREAM_LOOK_S = 0.5
"""How long status listens to a streaming block for its latest status word, s."""


def revision_text(revision: int) -> str:
    """The 0x1018 sub 3 revision number as CiA 301 lays it out: major (upper 16 bits) . minor
    (lower 16 bits), ``1.0`` for 0x00010000."""
    return f"{(revision >> 16) & 0xFFFF}.{revision & 0xFFFF}"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "status", help="what the block is and holds: identity, state, temperature, status bits, 0x2300, 0x2400"
    )
    add_link_options(p)
    p.add_argument("--json", action="store_true", help="one JSON object instead of the tables")
    p.set_defaults(run=run)


def status_bits(word: int) -> list[str]:
    """The names of the bits set in a SINS-R1 status word (ICD §1); reserved bits by number."""
    from sinsbench.protocol.samples import STATUS_NAMES

    names = [name for bit, name in STATUS_NAMES.items() if word & bit]
    known = 0
    for bit in STATUS_NAMES:
        known |= bit
    names += [f"reserved bit {b}" for b in range(16) if word & ~known & (1 << b)]
    return names


def corrections_2300(link: Any) -> dict[str, Any]:
    """0x2300 read from the block: values in SI and in mg / °/h, the stamp and the apply flag."""
    from sinsbench.session.view import utc

    corr, stamp, apply = link.read_corrections()
    f = [float(x) for x in corr.f_b]
    g = [float(x) for x in corr.g_b]
    return {
        "f_b_m_s2": f,
        "g_b_rad_s": g,
        "f_b_mg": [x / MG for x in f],
        "g_b_deg_h": [x / DEG_PER_H for x in g],
        "stamp": stamp,
        "stamp_utc": utc(stamp),
        "apply": apply,
        "applied": apply == 1,
    }


def corrections_table(c: dict[str, Any]) -> Table:
    """0x2300 as a table: mg and °/h beside SI, and a title that says whether it is applied."""
    from rich.table import Table

    applied = (
        "[bold green]applied[/] (sub 8 = 1)" if c["applied"] else f"[yellow]not applied[/] (sub 8 = {c['apply']})"
    )
    when = f", session stamp {c['stamp_utc']}" if c["stamp_utc"] else ", no session stamp"
    t = Table(title=f"pre-launch corrections 0x2300: {applied}{when}")
    for col in ("sub", "correction", "value", "SI"):
        t.add_column(col, justify="right")
    for i, a in enumerate("XYZ"):
        t.add_row(str(1 + i), f"f_b {a}", f"{c['f_b_mg'][i]:+.4f} mg", f"{c['f_b_m_s2'][i]:+.6e} m/s²")
    for i, a in enumerate("XYZ"):
        t.add_row(str(4 + i), f"g_b {a}", f"{c['g_b_deg_h'][i]:+.4f} °/h", f"{c['g_b_rad_s'][i]:+.6e} rad/s")
    return t


def _state(link: BlockLink) -> dict[str, Any]:
    """NMT state from the heartbeat (CAN) or 0x2001 (UART), without changing it."""
    from sinsbench.protocol.od import HEARTBEAT

    if link.has_heartbeat:  # CANopen
        period_ms = int(link.read(HEARTBEAT, 0))
        wait_s = 2.0 + 3 * period_ms / 1000.0
        try:
            nmt = link.wait_for_heartbeat(wait_s)
        except Exception:
            nmt = None
        return {
            "nmt": nmt,
            "heartbeat_ms": period_ms,
            "streaming": nmt == "OPERATIONAL",
            "note": None if nmt else f"no heartbeat within {wait_s:g} s (0x1017 = {period_ms} ms)",
        }
    streaming = int(link.read(*link.od.objects.stream_state)) == 1
    return {"nmt": "OPERATIONAL" if streaming else "PRE-OPERATIONAL", "streaming": streaming, "note": None}


def _last_status_word(link: BlockLink, streaming: bool) -> tuple[int, str]:
    """The status word of the latest sample: from the stream when the block streams (and a
    sample arrives within :data:`STREAM_LOOK_S`), else 0x2010 sub 8."""
    if streaming:
        try:
            if not link.layout:  # CANopen: the TPDO layout, read once (UART: none)
                link.read_layout()
            end = time.monotonic() + STREAM_LOOK_S
            last = None
            while time.monotonic() < end:
                b = link.read_samples(0.1)
                if len(b):
                    last = int(b.status[-1])
            if last is not None:
                return last, "stream"
        except Exception:
            pass
    index, sub = link.od.objects.status_word
    return int(link.read(index, sub)), f"0x{index:04X} sub {sub} (the last sample the block made)"


def read_status(link: Any, profile: Any) -> dict[str, Any]:
    """Everything ``sinsbench status`` shows, read from the block (JSON-ready, SI with mg, °/h)."""
    from sinsbench.protocol.od import ERROR_REGISTER
    from sinsbench.session.identity import WrongDeviceError, check_identity
    from sinsbench.session.view import utc

    ident = link.identity()
    try:  # the same identity rule as a session: what the ICD fixes, the maker only where pinned
        check_identity(ident, profile)
        matches, mismatch = True, ""
    except WrongDeviceError as exc:
        matches, mismatch = False, str(exc)
    state = _state(link)
    word, source = _last_status_word(link, state["streaming"])
    ram = link.read_coefficients()
    ram_crc = ram.crc32()
    return {
        "identity": asdict(ident),
        "profile": profile.name,
        "profile_matches": matches,
        "profile_mismatch": mismatch,
        "state": state,
        "temperature_c": int(link.read(*link.od.objects.temperature_value)) / 100.0,
        # the ICD lists 0x1001 for CANopen only (its EMCY's register): not asked of a UART block
        "error_register": int(link.read(ERROR_REGISTER, 0)) if link.has_heartbeat else None,
        "status_word": {"value": word, "source": source, "bits": status_bits(word)},
        "corrections": corrections_2300(link),
        "stored_set": {
            "revision": ident.coefficient_revision,
            "crc": ident.coefficient_crc,
            "lab_date": ident.lab_date,
            "lab_date_utc": utc(ident.lab_date),
            "power_on_count": ident.power_on_count,
            "ram_crc": ram_crc,
            "ram_matches_stored": ram_crc == ident.coefficient_crc,
        },
    }


def render(s: dict[str, Any], link_text: str, out: Console) -> None:
    """The tables for people."""
    from rich.markup import escape
    from rich.table import Table

    i = s["identity"]
    who = Table(title=f"block on {link_text}", show_header=False)
    who.add_column(justify="right")
    who.add_column()
    match = "[green]matches[/]" if s["profile_matches"] else "[bold red]does NOT match[/]"
    who.add_row("device", f"{i['name']} serial {i['serial']} ({match} profile {s['profile']})")
    if s["profile_mismatch"]:
        who.add_row("mismatch", f"[red]{escape(s['profile_mismatch'])}[/]")

    rev = revision_text(i["revision"])
    who.add_row("identity", f"vendor 0x{i['vendor_id']:08X}, product 0x{i['product_code']:08X}, revision {rev}")
    who.add_row("sampling", f"{i['rate_hz']} Hz, dv LSB {i['dv_lsb']:g} m/s, dθ LSB {i['dth_lsb']:g} rad")
    st = s["state"]
    state = st["nmt"] or "[red]unknown[/]"
    state += ", streaming" if st["streaming"] else ", not streaming"
    if st.get("heartbeat_ms") is not None:
        state += f", heartbeat {st['heartbeat_ms']} ms"
    if st["note"]:
        state += f" ([red]{st['note']}[/])"
    who.add_row("state", state)
    temp = s["temperature_c"]
    who.add_row("temperature", f"{temp:.2f} °C" if math.isfinite(temp) else "?")
    sw = s["status_word"]
    bits = ", ".join(sw["bits"]) if sw["bits"] else "all clear"
    bad = any(not b.startswith("pre-launch") for b in sw["bits"])
    shown = f"[red]{bits}[/]" if bad else bits
    who.add_row("status word", f"0x{sw['value']:04X}: {shown} (from {sw['source']})")
    if s["error_register"] is not None:
        who.add_row("error register", f"0x{s['error_register']:02X}")
    ss = s["stored_set"]
    ram = (
        "[green]RAM holds the stored set[/]"
        if ss["ram_matches_stored"]
        else f"[bold red]RAM differs from the stored set[/] (RAM CRC 0x{ss['ram_crc']:08X})"
    )
    who.add_row("stored set", f"revision {ss['revision']}, CRC 0x{ss['crc']:08X}: {ram}")
    who.add_row("lab date", f"{ss['lab_date_utc'] or 'not set'}; power-on count {ss['power_on_count']}")
    out.print(who)
    out.print(corrections_table(s["corrections"]))


def link_text(info: dict[str, Any]) -> str:
    if info["kind"] == "uart":
        return f"UART {info['port']}"
    return f"CAN {info['interface'] or 'default'} {info['channel'] or 'default'} node 0x{info['node_id']:02X}"


def run(args: argparse.Namespace, out: Console) -> int:
    profile = profile_from_args(args)
    link, info = open_link(args, profile)
    try:
        s = read_status(link, profile)
    finally:
        link.close()
    if args.json:
        print(json.dumps({"link": info, **s}), flush=True)
    else:
        render(s, link_text(info), out)
    return EXIT_OK if s["profile_matches"] else EXIT_BLOCK
