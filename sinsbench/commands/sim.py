"""``sinsbench sim``: the virtual SINS-R1 as its own process on a pty, loopback TCP or a CAN bus,
and the ``countdown`` options that fit the site and pose it simulates (``--json``: one object)."""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING, Any

from sinsbench.commands.common import (
    NODE_IDS,
    FilePath,
    LinkUnavailableError,
    UsageError,
    add_can_bus_options,
    can_options_given,
    create_can_bus,
    integer,
    number,
    resolve_can_bus,
)
from sinsbench.errors import EXIT_OK

if TYPE_CHECKING:
    from rich.console import Console


def add_parser(sub: argparse._SubParsersAction) -> None:
    sim = sub.add_parser("sim", help="run the virtual SINS-R1 block on a UART (pty or loopback TCP) or a CAN bus")
    sim.add_argument(
        "--scenario", default="quiet", action=FilePath, help="scenario the block's physics follows (default quiet)"
    )
    sim.add_argument("--seed", type=integer(0, 2**63 - 1), help="override the scenario's seed (0 or more)")
    sim.add_argument("--link", choices=("uart", "canopen"), default="uart", help="link to serve (default uart)")
    where = sim.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="UART on a new pseudo-terminal (the default)")
    where.add_argument(
        "--tcp", type=integer(0, 65535), metavar="PORT", help="UART on 127.0.0.1:PORT (0 picks a free port)"
    )
    add_can_bus_options(sim)  # as countdown's: python-can's options, else its configuration
    sim.add_argument(
        "--slcan",
        action="store_true",
        help="CANopen behind an emulated slcan USB adapter on a new pseudo-terminal, reachable from "
        "another process with python-can's slcan interface (the options to use are printed)",
    )
    sim.add_argument("--node-id", type=integer(*NODE_IDS), default=0x20, help="CANopen node-ID, 1–127 (0x20)")
    sim.add_argument(
        "--speed",
        default="1",
        help="device time per wall time: 1 = real time, 10, or 'max' (as fast as the host reads); "
        "a UART speed the line rate cannot carry is refused",
    )
    sim.add_argument(
        "--baudrate", type=integer(1200, 20_000_000), default=921600, help="UART line rate the speed must fit (921600)"
    )
    sim.add_argument(
        "--seconds", type=number(0.0, 1e7, "s"), help="stop after this many seconds (default: until Ctrl-C)"
    )
    sim.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object: where it listens and the site and pose it simulates (port, lat_deg, height_m, "
        "azimuth_deg, azimuth_axis, ...)",
    )
    sim.set_defaults(run=run)


LINE_SHARE_MAX = 0.95
"""Share of the UART line a paced stream may take; the rest is for the replies."""


def check_line_rate(rate_hz: float, speed: float | None, baudrate: int) -> None:
    """ValueError when a paced UART stream at ``rate_hz`` × ``speed`` does not fit the line."""
    from sinsbench.protocol.uart_framing import IMU_FRAME
    from sinsbench.sim.uart_server import UART_BITS_PER_BYTE, line_share

    if speed is None:
        return
    share = line_share(rate_hz, speed, baudrate)
    if share > LINE_SHARE_MAX:
        top = LINE_SHARE_MAX * baudrate / (rate_hz * IMU_FRAME * UART_BITS_PER_BYTE)
        raise ValueError(
            f"--speed {speed:g} at {rate_hz:g} Hz needs {rate_hz * speed:g} frames/s of {IMU_FRAME} bytes, "
            f"{share:.0%} of a {baudrate}-baud line (8N1), which leaves no room for replies: "
            f"at most --speed {int(top * 10) / 10:g} on this line, or --speed max (as fast as the host reads)"
        )


def parse_speed(text: str) -> float | None:
    """``max`` → None (unpaced), else a positive factor."""
    if text == "max":
        return None
    try:
        speed = float(text)
    except ValueError:
        raise ValueError(f"--speed must be a number or 'max', got {text!r}") from None
    if not math.isfinite(speed) or speed <= 0:
        raise ValueError(f"--speed must be a positive finite number or 'max', got {text!r}")
    return speed


def simulated_site(site: Any, up_b: Any) -> dict[str, Any]:
    """The site and pose a scenario simulates as a countdown needs them: ``lat_deg``, ``height_m``,
    ``azimuth_deg`` (of ``azimuth_axis``, the reference axis), ``gravity_m_s2`` (None: normal
    gravity at the height) and ``up_axis`` (the body axis that points up)."""
    from sinsbench.core.attitude import axis_name

    return {
        "lat_deg": round(math.degrees(site.latitude_rad), 9),
        "height_m": float(site.height_m),
        "azimuth_deg": round(math.degrees(site.azimuth_rad) % 360.0, 9),
        "azimuth_axis": axis_name(site.reference_axis_b),
        "gravity_m_s2": site.gravity_m_s2,
        "up_axis": axis_name(up_b),
    }


def countdown_options(where: dict[str, Any], pose: dict[str, Any], history: str | None = None) -> list[str]:
    """The ``sinsbench countdown`` options that fit the simulated block: its link (``where``: the
    address's ``kind`` and ``port``, or ``interface``, ``channel``, ``node_id`` and, where the bus
    needs it named (an slcan adapter), ``bitrate``), its site
    (:func:`simulated_site`) and, given, the ``history`` its sessions go to (the virtual blocks',
    not the fleet's)."""
    if where["kind"] == "uart":
        link = ["--link", "uart", "--port", str(where["port"])]
    else:
        link = ["--link", "canopen", "--interface", str(where["interface"]), "--channel", str(where["channel"])]
        link += ["--node-id", str(where["node_id"])]
        link += [] if where.get("bitrate") is None else ["--bitrate", str(where["bitrate"])]
        if where["interface"] == "slcan":  # a pty needs none of the 2 s python-can waits for a USB adapter's reset
            link += ["--bus-kwargs", "sleep_after_open=0"]
    site = ["--lat", f"{pose['lat_deg']:g}", "--alt", f"{pose['height_m']:g}"]
    if pose["gravity_m_s2"] is not None:
        site += ["--gravity", f"{pose['gravity_m_s2']:g}"]
    site += ["--azimuth", f"{pose['azimuth_deg']:g}", "--azimuth-axis", pose["azimuth_axis"]]
    return link + site + ([] if history is None else ["--history", history])


def run(args: argparse.Namespace, out: Console) -> int:
    import contextlib

    import can

    from sinsbench.sim.can_server import BUS_BITRATE
    from sinsbench.sim.harness import Transport, new_block, serve
    from sinsbench.sim.scenarios import load_scenario

    sc = load_scenario(args.scenario)
    seed = sc.seed if args.seed is None else args.seed
    speed = parse_speed(args.speed)
    if args.link == "uart" and can_options_given(args):
        raise UsageError(f"{', '.join(can_options_given(args))}: CAN bus options; this is --link uart")
    if args.slcan:
        if args.link != "canopen":
            raise UsageError("--slcan: an slcan adapter carries CAN; give --link canopen")
        if can_options_given(args):
            raise UsageError(f"{', '.join(can_options_given(args))}: with --slcan the adapter is the bus")
        return _run_slcan(args, out, sc, seed, speed)
    bus = resolve_can_bus(args, BUS_BITRATE) if args.link == "canopen" else None
    transport: Transport = "can" if args.link == "canopen" else "uart-tcp" if args.tcp is not None else "uart-pty"
    block = new_block(sc.spec, seed, transport)
    if args.link == "uart":
        check_line_rate(block.rate_hz, speed, args.baudrate)
    elif bus is not None and bus.interface == "virtual" and not args.json:
        out.print("[yellow]note:[/] a python-can 'virtual' bus is seen only inside this process")
    with contextlib.ExitStack() as stack:
        try:
            on_bus: dict[str, Any] = {}
            if bus is not None:  # the bus python-can's options and configuration name
                on_bus = {"interface": bus.interface, "channel": bus.channel, "bus": create_can_bus(args, bus)}
            served = stack.enter_context(
                serve(block, transport, speed, tcp_port=args.tcp or 0, node_id=args.node_id, **on_bus)
            )
        except OSError as exc:
            if bus is None:
                where = f"127.0.0.1:{args.tcp}" if args.tcp is not None else "a new pseudo-terminal"
                hint = " (another simulator? --tcp 0 picks a free port)" if args.tcp is not None else ""
                raise LinkUnavailableError(f"cannot listen on {where}: {exc.strerror or exc}{hint}") from None
            raise LinkUnavailableError(f"cannot open CAN bus {bus.describe()}: {exc}") from None
        except (can.CanError, ValueError, ImportError) as exc:
            what = bus.describe() if bus is not None else "the link"
            raise LinkUnavailableError(f"cannot open CAN bus {what}: {exc}") from None
        address = served.address
        if address.kind == "uart" or bus is None:
            where = f"UART {address.port}"
        else:
            where = f"CANopen node 0x{address.node_id or 0:02X} on {bus.interface} {bus.channel}"
        link_info: dict[str, Any] = {"kind": address.kind, "port": address.port}
        if bus is not None:
            link_info.update(interface=bus.interface, channel=bus.channel, node_id=address.node_id or args.node_id)
        block_text = f"SINS-R1 virtual block ({sc.name}, seed {seed}, {block.rate_hz} Hz, {_pace_text(speed)})"
        machine_line = str(address.port) if address.kind == "uart" else where
        _tell(out, args.json, _told(sc, seed, link_info), f"{block_text} listening on {where}", machine_line)
        _serve_until_stopped(args.seconds)
    return EXIT_OK


def _told(sc: Any, seed: int, link_info: dict[str, Any]) -> dict[str, Any]:
    """What the simulator tells of the block it serves (``--json``'s object): where it is
    (``link_info``: ``kind``, ``port``; on CAN ``interface``, ``channel``, ``node_id``, behind an
    slcan adapter ``bitrate``), the site and pose it simulates (:func:`simulated_site`), the history
    its sessions go to, the scenario and seed, and the ``countdown`` options that fit it."""
    from sinsbench.history.hook import virtual_history_path

    pose = simulated_site(sc.spec.site, sc.spec.up_b)
    history = str(virtual_history_path())  # a virtual block's sessions stay out of the fleet history
    options = countdown_options(link_info, pose, history)
    return {**link_info, **pose, "history": history, "scenario": sc.name, "seed": seed, "countdown": options}


def _tell(out: Console, as_json: bool, told: dict[str, Any], headline: str, machine_line: str) -> None:
    """Tell where the block is: with ``as_json`` (``--json``) ``told`` (:func:`_told`) as one object
    on stdout and nothing else; else the ``headline``, then its own line ``machine_line`` (what a
    script reads: the port, the bus, python-can's options), the site and pose in words and the
    countdown command line that fits the block."""
    import json
    import shlex

    if as_json:
        print(json.dumps(told), flush=True)
        return
    out.print(headline, soft_wrap=True)
    print(machine_line, flush=True)
    out.print(
        f"it stands at latitude {told['lat_deg']:g}°, height {told['height_m']:g} m, {told['up_axis']} up, "
        f"its {told['azimuth_axis']} axis at azimuth {told['azimuth_deg']:g}°; count down against it with:",
        soft_wrap=True,
    )
    line = f"  {_program()} countdown " + shlex.join(told["countdown"])
    out.print(line, soft_wrap=True, markup=False, highlight=False)


def _run_slcan(args: argparse.Namespace, out: Console, sc: Any, seed: int, speed: float | None) -> int:
    """``--link canopen --slcan``: the block behind an slcan adapter on a pty; prints the
    python-can options that reach it (their own line) and the countdown that fits it, or with
    ``--json`` one object as the other modes do (:func:`_tell`); serves until stopped."""
    from sinsbench.sim.harness import new_block
    from sinsbench.sim.slcan_adapter import serve_behind_slcan

    block = new_block(sc.spec, seed, "can")
    with serve_behind_slcan(block, speed, args.node_id) as adapter:
        link_info = {"kind": "canopen", "port": None, "interface": "slcan", "channel": adapter.device,
                     "node_id": args.node_id, "bitrate": adapter.bitrate}  # fmt: skip
        headline = (
            f"SINS-R1 virtual block ({sc.name}, seed {seed}, {block.rate_hz} Hz, {_pace_text(speed)}), CANopen "
            f"node 0x{args.node_id:02X} behind an slcan adapter: connect with {adapter.options()}"
        )
        _tell(out, args.json, _told(sc, seed, link_info), headline, adapter.options())
        _serve_until_stopped(args.seconds)
    return EXIT_OK


def _pace_text(speed: float | None) -> str:
    """The block's pace in words: ``as fast as read`` (unpaced) or ``2× real time``."""
    return "as fast as read" if speed is None else f"{speed:g}× real time"


def _serve_until_stopped(seconds: float | None) -> None:
    """Serve (the block's threads run) until ``seconds`` s have passed (None: for ever), Ctrl-C or
    SIGTERM."""
    import contextlib
    import signal
    import threading

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with contextlib.suppress(KeyboardInterrupt):
        stop.wait(seconds)


def _program() -> str:
    """The ``sinsbench`` this simulator was started as (``.venv/bin/sinsbench`` when started so, a
    venv that is not activated), else ``sinsbench``: the line it prints pastes as it is."""
    import sys
    from pathlib import Path

    started = sys.argv[0] if sys.argv else ""
    return started if Path(started).name == "sinsbench" else "sinsbench"
