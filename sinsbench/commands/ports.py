"""``sinsbench ports``: the serial ports (pyserial's ``list_ports``) and the local CAN interfaces
python-can detects, each with the sinsbench session that holds it, if any; where the kernel has
SocketCAN, how to run the CANopen simulator as its own process on ``vcan0``.

Only local interfaces are probed: python-can's detection is asked for ``socketcan`` alone (it
lists the kernel's CAN network devices), never for every interface it knows (some of which,
``udp_multicast`` and ``socketcand``, are network transports). A vcan device is a loopback inside
this machine's kernel: nothing leaves the host.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sinsbench.commands.common import NETWORK_CAN_INTERFACES
from sinsbench.errors import EXIT_OK

if TYPE_CHECKING:
    from rich.console import Console

LOCAL_CAN_INTERFACES = ("socketcan",)
"""python-can interfaces whose detection is local (the kernel's CAN devices)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ports", help="serial ports and local CAN interfaces, and how to run the simulator on vcan0")
    p.add_argument("--json", action="store_true", help="one JSON object instead of the tables")
    p.set_defaults(run=run)


def _holder(key: str) -> str | None:
    """Who holds the sinsbench lock of ``key`` (None: free)."""
    from sinsbench.drivers.lock import lock_holder

    return lock_holder(key)


def serial_ports() -> list[dict[str, Any]]:
    """pyserial's list of serial ports, each with the session that holds it."""
    from serial.tools import list_ports

    from sinsbench.drivers.lock import uart_lock_key

    out = []
    for p in sorted(list_ports.comports(), key=lambda p: p.device):
        out.append(
            {
                "device": p.device,
                "description": p.description,
                "hwid": p.hwid,
                "held_by": _holder(uart_lock_key(p.device)),
            }
        )
    return out


def socketcan_available() -> bool:
    """Whether this kernel has SocketCAN (a raw CAN socket can be made; nothing is sent)."""
    if not sys.platform.startswith("linux") or not hasattr(socket, "PF_CAN"):
        return False
    try:
        s = socket.socket(socket.PF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    s.close()
    return True


def kernel_can_devices() -> list[dict[str, Any]]:
    """CAN network devices in /sys/class/net (type 280), up or down, vcan or real."""
    root = Path("/sys/class/net")
    out: list[dict[str, Any]] = []
    if not root.is_dir():
        return out
    for dev in sorted(root.iterdir()):
        try:
            if (dev / "type").read_text().strip() != "280":
                continue
            state = (dev / "operstate").read_text().strip()
        except OSError:
            continue
        kind = "vcan" if dev.name.startswith("vcan") or not (dev / "device").exists() else "hardware"
        out.append({"channel": dev.name, "state": state, "kind": kind})
    return out


def detected_can() -> list[dict[str, Any]]:
    """python-can's detected configurations, local interfaces only."""
    import can

    assert not NETWORK_CAN_INTERFACES & set(LOCAL_CAN_INTERFACES)
    try:
        found = can.detect_available_configs(interfaces=list(LOCAL_CAN_INTERFACES))
    except Exception:  # detection is best effort: an interface that cannot say is not listed
        found = []
    return [{k: v for k, v in dict(c).items() if isinstance(v, (str, int, float, bool))} for c in found]


SIM_HOWTO = [
    "sudo modprobe vcan",
    "sudo ip link add dev vcan0 type vcan",
    "sudo ip link set up vcan0",
    "sinsbench sim --link canopen --interface socketcan --channel vcan0   # in its own window",
    "sinsbench status --link canopen --interface socketcan --channel vcan0",
]


def survey() -> dict[str, Any]:
    """What ``sinsbench ports`` shows, as data."""
    has_socketcan = socketcan_available()
    devices = kernel_can_devices()
    detected = detected_can() if has_socketcan else []
    from sinsbench.drivers.lock import can_lock_key, lock_dir

    for d in devices:
        d["node_0x20_held_by"] = _holder(can_lock_key("socketcan", d["channel"], 0x20))
    return {
        "serial": serial_ports(),
        "can": {
            "socketcan": has_socketcan,
            "devices": devices,
            "detected": detected,
            "probed_interfaces": list(LOCAL_CAN_INTERFACES),
        },
        "simulator": {
            "uart": "sinsbench sim --pty   (or --tcp 0: listens on 127.0.0.1 only)",
            "canopen_vcan0": SIM_HOWTO if has_socketcan else None,
        },
        "lock_dir": str(lock_dir()),
    }


def run(args: argparse.Namespace, out: Console) -> int:
    from rich.markup import escape
    from rich.table import Table

    s = survey()
    if args.json:
        print(json.dumps(s), flush=True)
        return EXIT_OK
    t = Table(title="serial ports (pyserial)")
    for col in ("device", "description", "hardware id", "sinsbench session"):
        t.add_column(col)
    for p in s["serial"]:
        t.add_row(escape(p["device"]), escape(p["description"]), escape(p["hwid"]), escape(p["held_by"] or "free"))
    if s["serial"]:
        out.print(t)
    else:
        out.print("no serial ports found")
    c = s["can"]
    if not c["socketcan"]:
        out.print(
            "CAN: this kernel has no SocketCAN (no CAN devices, no vcan). The tests and `sinsbench demo` use "
            "python-can's in-process 'virtual' bus, which needs no kernel support."
        )
    else:
        ct = Table(title="CAN devices (kernel SocketCAN; python-can probed: " + ", ".join(c["probed_interfaces"]) + ")")
        for col in ("channel", "kind", "state", "python-can sees it", "node 0x20 held by"):
            ct.add_column(col)
        seen = {d.get("channel") for d in c["detected"]}
        for d in c["devices"]:
            ct.add_row(
                d["channel"],
                d["kind"],
                d["state"],
                "yes" if d["channel"] in seen else "no (down?)",
                escape(d["node_0x20_held_by"] or "free"),
            )
        if c["devices"]:
            out.print(ct)
        else:
            out.print("CAN: SocketCAN is here, but no CAN device exists yet")
        out.print("The CANopen simulator as its own process on vcan0 (a loopback in this kernel; nothing leaves it):")
        for line in s["simulator"]["canopen_vcan0"]:
            out.print(f"  {escape(line)}", soft_wrap=True)
    out.print(f"UART simulator: {escape(s['simulator']['uart'])}")
    out.print(f"session locks: {escape(s['lock_dir'])}", style="dim")
    return EXIT_OK
