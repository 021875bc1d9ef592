"""``sinsbench demo`` and ``sinsbench countdown``: the pre-launch session, on the built-in virtual
block or on a real one."""

from __future__ import annotations

import argparse
import itertools
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from ..attitude import axis_name
from ..console import ConsoleUI, summary_line
from ..device_profile import DeviceProfile
from ..records import RecordWriter, default_record_dir, jsonable
from ..scenarios import load_scenario
from ..session import Session, SessionConfig
from ..site import Site
from ..units import DEG, DEG_PER_H, MG
from .common import (
    EXIT_BLOCK,
    STATUS_EXIT,
    add_link_options,
    add_site_options,
    open_link,
    profile_from_args,
    site_from_args,
)

_channels = itertools.count()


def _add_session_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("session")
    g.add_argument("--align-seconds", type=float, default=60.0, help="alignment window, s (default 60)")
    g.add_argument("--stages", type=int, default=3, help="countdown stages (default 3)")
    g.add_argument("--stage-seconds", type=float, default=60.0, help="stage length, s (default 60)")
    g.add_argument("--mark-seconds", type=float, default=6.0, help="mark interval, s (default 6)")
    g.add_argument("--settle-seconds", type=float, default=5.0, help="still data needed before aligning, s (5)")
    g.add_argument(
        "--estimator",
        default="batch",
        choices=("batch", "paper"),
        help="batch: one fit over all still data (default, at the Cramér–Rao bound); paper: the paper's chained stages",
    )
    g.add_argument(
        "--write-unobservable",
        action="store_true",
        help="write what the fit gave for corrections the pose cannot observe (default: 0)",
    )
    g.add_argument("--fold", action="store_true", help="fold the corrections into the lab biases and store them")
    g.add_argument("--yes", action="store_true", help="write without asking for confirmation")
    g.add_argument("--json", action="store_true", help="no live view: JSON lines of events, then the result")
    g.add_argument("--record", help="record folder (default: records/<UTC time>-<serial>)")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    demo = sub.add_parser("demo", help="the whole session on the built-in virtual SINS-R1 (drifted scenario)")
    demo.add_argument(
        "--link",
        choices=("canopen", "uart"),
        default="canopen",
        help="canopen: a python-can virtual bus (default); uart: a pseudo-terminal",
    )
    demo.add_argument("--scenario", default="quiet", help="the block's scenario (default quiet: drifted, still)")
    demo.add_argument("--seed", type=int, help="override the scenario's seed")
    demo.add_argument("--realtime", action="store_true", help="stream in real time (default: as fast as the link goes)")
    _add_session_options(demo)
    demo.set_defaults(run=run_demo)
    cd = sub.add_parser("countdown", help="the pre-launch session against a real block")
    add_link_options(cd)
    add_site_options(cd)
    _add_session_options(cd)
    cd.set_defaults(run=run_countdown)


def _config(args: argparse.Namespace) -> SessionConfig:
    return SessionConfig(
        args.align_seconds,
        args.stages,
        args.stage_seconds,
        args.mark_seconds,
        args.settle_seconds,
        estimator=args.estimator,
        write_unobservable=args.write_unobservable,
        fold=args.fold,
        yes=args.yes,
    )


def _site_text(site: Site) -> str:
    az = "gyrocompass" if site.azimuth_rad is None else f"azimuth {site.azimuth_rad / DEG:.3f}°"
    return (
        f"site: latitude {site.latitude_rad / DEG:.4f}°, height {site.height_m:.0f} m, {az} of "
        f"{axis_name(site.reference_axis_b)}, g = {site.g:.5f} m/s²"
    )


def _run(
    args: argparse.Namespace,
    out: Console,
    link: Any,
    info: dict[str, Any],
    profile: DeviceProfile,
    site: Site,
    extra: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], Session]:
    config = _config(args)
    serial = "block"
    try:
        serial = str(link.read(0x1018, 4))
    except Exception:
        pass
    folder = Path(args.record) if args.record else default_record_dir(serial)
    record = RecordWriter(folder)
    if info["kind"] == "uart":
        link.start_capture(record.open_uart_capture())
    else:
        link.start_capture(record.open_can_capture())

    def emit(ev: dict[str, Any]) -> None:
        print(json.dumps(ev, default=jsonable), flush=True)

    session = Session(link, profile, site, config, record, on_event=emit if args.json else None, link_info=info)
    try:
        if args.json:
            result = session.run()
        else:
            result = ConsoleUI(out, _site_text(site)).run(session)
    finally:
        record.close()
    if extra:
        result = {**result, **extra}
    return result, session


def _finish(args: argparse.Namespace, out: Console, result: dict[str, Any]) -> int:
    if args.json:
        print(json.dumps(result, default=jsonable), flush=True)
    else:
        out.print(summary_line(result), soft_wrap=True)
        if result.get("record"):
            out.print(f"record: {result['record']}")
    if result.get("wrong_device"):
        return EXIT_BLOCK
    return STATUS_EXIT[result["status"]]


def run_countdown(args: argparse.Namespace, out: Console) -> int:
    profile = profile_from_args(args)
    site = site_from_args(args)
    link, info = open_link(args, profile)
    try:
        result, _ = _run(args, out, link, info, profile, site)
    finally:
        link.close()
    return _finish(args, out, result)


def run_demo(args: argparse.Namespace, out: Console) -> int:
    from drivers.canopen_link import CanopenLink
    from drivers.uart import UartLink

    from ..device_profile import load_profile
    from ..virtual_block.block import VirtualBlock
    from ..virtual_block.can_server import CanBlockServer
    from ..virtual_block.uart_server import IN_PROCESS_REPLY_TIMEOUT_S, UartBlockServer

    sc = load_scenario(args.scenario)
    seed = sc.seed if args.seed is None else args.seed
    profile = load_profile()
    speed = 1.0 if args.realtime else None
    block = VirtualBlock(sc.spec, seed, link="can" if args.link == "canopen" else "uart")
    if args.link == "canopen":
        channel = f"sinsbench-demo-{os.getpid()}-{next(_channels)}"
        server = CanBlockServer(block, "virtual", channel, profile.can_node_id, speed)
        # the in-process block shares the CPU with the host: a generous timeout (not the profile's real-block one)
        link = CanopenLink("virtual", channel, profile.can_node_id, sdo_timeout=IN_PROCESS_REPLY_TIMEOUT_S)
        info = {"kind": "canopen", "interface": "virtual", "channel": channel, "node_id": profile.can_node_id}
    else:
        server = UartBlockServer.pty(block, speed)
        link = UartLink(server.url, reply_timeout=IN_PROCESS_REPLY_TIMEOUT_S, retries=profile.uart_retries)
        info = {"kind": "uart", "port": server.url}
    if not args.json:
        out.print(
            f"[bold]demo[/]: virtual SINS-R1 ({sc.name}: {sc.description}) on "
            f"{'a python-can virtual bus' if args.link == 'canopen' else 'pseudo-terminal ' + server.url}, "
            f"{'real time' if args.realtime else 'as fast as the link carries'}",
            soft_wrap=True,
        )
    server.start()
    try:
        link.open()
        try:
            truth = block.truth()
            result, _session = _run(
                args,
                out,
                link,
                info,
                profile,
                sc.spec.site,
                {"demo_truth": {"f_b_m_s2": truth.f_b, "g_b_rad_s": truth.g_b}},
            )
        finally:
            link.close()
    finally:
        server.stop()
    if not args.json and result.get("corrections"):
        out.print()
        f = np.asarray(result["corrections"]["f_b"]["value_m_s2"])
        g = np.asarray(result["corrections"]["g_b"]["value_rad_s"])
        out.print(
            "the simulator's truth for this power-up: f_b = ["
            + ", ".join(f"{x / MG:+.4f}" for x in truth.f_b)
            + "] mg, g_b = ["
            + ", ".join(f"{x / DEG_PER_H:+.4f}" for x in truth.g_b)
            + "] °/h; estimated g_b = ["
            + ", ".join(f"{x / DEG_PER_H:+.4f}" for x in g)
            + f"] °/h, f_b = [{', '.join(f'{x / MG:+.4f}' for x in f)}] mg",
            soft_wrap=True,
        )
    return _finish(args, out, result)
