"""The ``sinsbench`` command line. Exit codes are in :mod:`sinsbench.commands.common`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from rich.console import Console

from . import __version__
from .commands import accept, coeffs, offline, replay, session, sim
from .commands.common import (
    EXIT_BLOCK,
    EXIT_CONFIG,
    EXIT_LINK,
    EXIT_OK,
    EXIT_USAGE,
    LinkUnavailableError,
)
from .identity import WrongDeviceError
from .protocol.abort import ParameterError
from .scenarios import known_scenarios, load_scenario
from .tomlcheck import ConfigError

__all__ = ["EXIT_CONFIG", "EXIT_LINK", "EXIT_OK", "EXIT_USAGE", "main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sinsbench", description="Pre-launch compensation of strapdown INS blocks.")
    p.add_argument("--version", action="version", version=f"sinsbench {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    session.add_parsers(sub)
    sim.add_parser(sub)
    replay.add_parser(sub)
    coeffs.add_parser(sub)
    accept.add_parser(sub)
    offline.add_parser(sub)
    sc = sub.add_parser("scenarios", help="list the shipped simulation scenarios")
    sc.set_defaults(run=_scenarios)
    return p


def _scenarios(args: argparse.Namespace, out: Console) -> int:
    for name in known_scenarios():
        out.print(f"[bold]{name}[/]  {load_scenario(name).description}")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    out = Console()
    err = Console(stderr=True)
    try:
        return int(args.run(args, out))
    except (ConfigError, FileNotFoundError, FileExistsError) as exc:
        err.print(f"[red]error:[/] {exc}", soft_wrap=True)
        return EXIT_CONFIG
    except LinkUnavailableError as exc:
        err.print(f"[red]error:[/] {exc}", soft_wrap=True)
        return EXIT_LINK
    except WrongDeviceError as exc:  # exit 8 is for identity only, never for an abort code
        err.print(f"[red]error:[/] wrong device: {exc}", soft_wrap=True)
        return EXIT_BLOCK
    except ParameterError as exc:
        err.print(f"[red]error:[/] the block refused or did not answer: {exc}", soft_wrap=True)
        return EXIT_LINK
    except ValueError as exc:
        err.print(f"[red]error:[/] {exc}", soft_wrap=True)
        return EXIT_USAGE
    except KeyboardInterrupt:
        err.print("[yellow]interrupted[/]")
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
