"""The ``sinsbench`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np
from rich.console import Console
from rich.table import Table

from . import __version__
from .evaluation import stationary_navigation
from .paper_estimator import PaperConfig, estimate_paper
from .scenarios import known_scenarios, load_scenario
from .simulation import simulate
from .tomlcheck import ConfigError
from .units import DEG_PER_H, MG

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_CONFIG = 3
EXIT_LINK = 4


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sinsbench", description="Pre-launch compensation of strapdown INS blocks.")
    p.add_argument("--version", action="version", version=f"sinsbench {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("scenarios", help="list the shipped simulation scenarios")
    off = sub.add_parser(
        "offline",
        help="simulate a scenario's block and run the pre-launch estimate on its record (no link)",
    )
    off.add_argument("scenario", help="shipped scenario name or path to a scenario TOML file")
    off.add_argument("--seed", type=int, help="override the scenario's seed")
    off.add_argument("--stages", type=int, default=3, help="chained stages (default 3)")
    off.add_argument("--stage-seconds", type=float, default=60.0, help="stage length, s (default 60)")
    off.add_argument("--mark-seconds", type=float, default=6.0, help="mark interval, s (default 6)")
    off.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    sim = sub.add_parser("sim", help="run the virtual SINS-R1 block on a UART (pty or loopback TCP) or a CAN bus")
    sim.add_argument("--scenario", default="quiet", help="scenario the block's physics follows (default quiet)")
    sim.add_argument("--seed", type=int, help="override the scenario's seed")
    sim.add_argument("--link", choices=("uart", "canopen"), default="uart", help="link to serve (default uart)")
    where = sim.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="UART on a new pseudo-terminal (the default)")
    where.add_argument("--tcp", type=int, metavar="PORT", help="UART on 127.0.0.1:PORT (0 picks a free port)")
    sim.add_argument("--interface", default="socketcan", help="python-can interface for --link canopen (socketcan)")
    sim.add_argument("--channel", default="vcan0", help="python-can channel for --link canopen (vcan0)")
    sim.add_argument("--node-id", type=lambda x: int(x, 0), default=0x20, help="CANopen node-ID (0x20)")
    sim.add_argument("--speed", default="1", help="device time per wall time: 1 = real time, 10, or 'max'")
    sim.add_argument("--seconds", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    return p


def _offline(args: argparse.Namespace, out: Console) -> int:
    sc = load_scenario(args.scenario)
    config = PaperConfig(stages=args.stages, stage_seconds=args.stage_seconds, mark_seconds=args.mark_seconds)
    seed = sc.seed if args.seed is None else args.seed
    rec = simulate(sc.spec, sc.duration_s, seed)
    est = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, sc.spec.lab, sc.spec.site, sc.align_seconds, config)
    end = sc.align_seconds + config.stages * config.stage_seconds
    nav_s = rec.n * rec.dt - end
    nav = {}
    if nav_s >= 1.0:
        for label, corr in (("lab set only", None), ("with corrections", est.observable_corrections())):
            sol = stationary_navigation(rec.dv_raw, rec.dth_raw, rec.dt, sc.spec.lab, sc.spec.site, corr, end, nav_s)
            nav[label] = float(sol.radial_error[-1])
    c, tr = est.corrections, rec.truth
    if args.json:
        doc = {
            "scenario": sc.name,
            "seed": seed,
            "estimator": est.estimator,
            "corrections": {
                "f_b": {
                    "value_m_s2": c.f_b.tolist(),
                    "sigma_m_s2": est.f_sigma_b.tolist(),
                    "observable": est.f_observable_b.tolist(),
                    "truth_m_s2": tr.f_b.tolist(),
                },
                "g_b": {
                    "value_rad_s": c.g_b.tolist(),
                    "sigma_rad_s": est.g_sigma_b.tolist(),
                    "observable": est.g_observable_b.tolist(),
                    "truth_rad_s": tr.g_b.tolist(),
                },
            },
            "alignment": {"method": est.alignment.method, "azimuth_rad": est.alignment.azimuth_rad},
            "navigation_radial_error_m": {"seconds": nav_s, **nav},
        }
        out.print_json(json.dumps(doc))
        return EXIT_OK
    out.print(f"[bold]{sc.name}[/]: {sc.description}")
    out.print(
        f"seed {seed}, {rec.n} samples at {1 / rec.dt:g} Hz, alignment {est.alignment.method} "
        f"(azimuth {np.degrees(est.alignment.azimuth_rad):.3f}°), {config.stages} × {config.stage_seconds:g} s"
    )
    t = Table(title="pre-launch corrections (paper's estimator, stage-3 cumulative)")
    for col in ("term", "estimate", "1σ", "injected truth", "error / σ", "observable"):
        t.add_column(col, justify="right")
    for name, vals, sig, truth, obs, unit, scale in (
        ("f_b", c.f_b, est.f_sigma_b, tr.f_b, est.f_observable_b, "mg", MG),
        ("g_b", c.g_b, est.g_sigma_b, tr.g_b, est.g_observable_b, "°/h", DEG_PER_H),
    ):
        for i, ax in enumerate("XYZ"):
            z = (vals[i] - truth[i]) / sig[i] if sig[i] > 0 else float("inf")
            t.add_row(
                f"{name} {ax}",
                f"{vals[i] / scale:+.4f} {unit}",
                f"{sig[i] / scale:.4f} {unit}",
                f"{truth[i] / scale:+.4f} {unit}",
                f"{z:+.2f}",
                "yes" if obs[i] else "[yellow]no[/]",
            )
    out.print(t)
    if nav:
        out.print(
            f"radial position error after {nav_s:g} s of stationary navigation: "
            + ", ".join(f"{k}: {v:.2f} m" for k, v in nav.items())
        )
    return EXIT_OK


def _sim(args: argparse.Namespace, out: Console) -> int:
    import signal
    import threading

    from .virtual_block.block import VirtualBlock

    sc = load_scenario(args.scenario)
    seed = sc.seed if args.seed is None else args.seed
    if args.speed == "max":
        speed = None
    else:
        try:
            speed = float(args.speed)
        except ValueError:
            raise ValueError(f"--speed must be a number or 'max', got {args.speed!r}") from None
        if speed <= 0:
            raise ValueError(f"--speed must be positive, got {speed}")
    block = VirtualBlock(sc.spec, seed, link="uart" if args.link == "uart" else "can")
    if args.link == "uart":
        from .virtual_block.uart_server import UartBlockServer

        server = (
            UartBlockServer.tcp(block, args.tcp, speed) if args.tcp is not None else UartBlockServer.pty(block, speed)
        )
        where = f"UART {server.url}"
    else:
        import can

        from .virtual_block.can_server import CanBlockServer

        if args.interface == "virtual":
            out.print("[yellow]note:[/] a python-can 'virtual' bus is seen only inside this process")
        server = CanBlockServer(block, args.interface, args.channel, args.node_id, speed)
        where = f"CANopen node 0x{args.node_id:02X} on {args.interface} {args.channel}"
        try:
            server.start()
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise LinkUnavailableError(f"cannot open {args.interface} channel {args.channel!r}: {exc}") from None
    if args.link == "uart":
        server.start()
    pace = "as fast as read" if speed is None else f"{speed:g}× real time"
    out.print(
        f"SINS-R1 virtual block ({sc.name}, seed {seed}, {block.rate_hz} Hz, {pace}) listening on {where}",
        soft_wrap=True,
    )
    print(server.url if args.link == "uart" else where, flush=True)  # machine-readable last line
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stop.wait(args.seconds)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return EXIT_OK


class LinkUnavailableError(Exception):
    """A link the command was asked to use cannot be opened."""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    args = _parser().parse_args(argv)
    out = Console()
    err = Console(stderr=True)
    try:
        if args.command == "scenarios":
            for name in known_scenarios():
                sc = load_scenario(name)
                out.print(f"[bold]{name}[/]  {sc.description}")
            return EXIT_OK
        if args.command == "offline":
            return _offline(args, out)
        if args.command == "sim":
            return _sim(args, out)
    except (ConfigError, FileNotFoundError) as exc:
        err.print(f"[red]error:[/] {exc}")
        return EXIT_CONFIG
    except LinkUnavailableError as exc:
        err.print(f"[red]error:[/] {exc}")
        return EXIT_LINK
    except ValueError as exc:
        err.print(f"[red]error:[/] {exc}")
        return EXIT_USAGE
    return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
