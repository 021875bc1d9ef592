"""The ``sinsbench`` command line. Exit codes are the ``EXIT_*`` of :mod:`sinsbench.errors`; an
error's code is its type's (its class attribute ``exit_code``, read by
:func:`~sinsbench.commands.common.error_exit`); Ctrl-C at any moment, the imports included, is
``interrupted`` and 130, never a traceback.

Start-up imports only what the command given uses: a subcommand's module is imported only when
that subcommand is on the command line, and its parser is built from argparse and the light
argument types of :mod:`sinsbench.commands.common` (python-can's ``can.cli`` where the options are
python-can's own), so ``--help`` of the tool or of any subcommand loads nothing of numpy, scipy,
rich, canopen, pyserial or sqlalchemy; what a command runs on is imported when it runs. The table
:data:`COMMANDS` names each subcommand's module and its one-line help (a test keeps the line the
same as the module's own).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from typing import Any

from sinsbench import __version__
from sinsbench.errors import EXIT_CONFIG, EXIT_INTERRUPTED, EXIT_USAGE, SinsbenchError

__all__ = ["COMMANDS", "main"]  # EXIT_* too, through __getattr__

COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("session", "the whole session on the built-in virtual SINS-R1 (scenario quiet)"),
    "countdown": ("session", "the pre-launch session against a real block"),
    "status": ("status", "what the block is and holds: identity, state, temperature, status bits, 0x2300, 0x2400"),
    "coeffs": ("coeffs", "read, back up or restore the block's coefficient set"),
    "monitor": ("monitor", "a live decoded view of the block: identity, state, samples, status, bus load"),
    "records": ("records_cmd", "past sessions at a glance, or one in detail"),
    "history": ("history", "the fleet history: blocks, a block's drift and trend, importing records"),
    "ports": ("ports", "serial ports and local CAN interfaces, and how to run the simulator on vcan0"),
    "sim": ("sim", "run the virtual SINS-R1 block on a UART (pty or loopback TCP) or a CAN bus"),
    "replay": ("replay", "re-run the estimate of a session record and compare with what it reported"),
    "accept": ("accept", "run named scenarios end to end against the virtual block and report"),
    "offline": ("offline", "simulate a scenario's block and run the pre-launch estimate on its record"),
    "allan": ("allan", "the Allan deviation and noise figures of a record or a scenario, against the spec"),
    "scenarios": ("", "list the shipped simulation scenarios"),
}
"""Subcommand → (module in :mod:`sinsbench.commands`, or "" for one defined here; help line)."""


def __getattr__(name: str) -> Any:
    """``EXIT_*`` from :mod:`sinsbench.errors`."""
    if name.startswith("EXIT_"):
        from sinsbench import errors

        return getattr(errors, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _add_logging_options(p: argparse.ArgumentParser, default: Any) -> None:
    from sinsbench.commands.common import FilePath

    g = p.add_argument_group("logging")
    g.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=default if default is argparse.SUPPRESS else 0,
        help="log to stderr (-v info, -vv debug), the CAN/serial stacks' own lines included",
    )
    g.add_argument(
        "--log-file",
        metavar="FILE",
        action=FilePath,
        default=default if default is argparse.SUPPRESS else None,
        help="append the log (the CAN/serial stacks' own lines included) to FILE",
    )


def _command_in(argv: Sequence[str]) -> str | None:
    """The subcommand named on the command line, or None (``--help``, ``--version``, none)."""
    it = iter(argv)
    for a in it:
        if a in ("-h", "--help", "--version"):
            return None
        if a == "--log-file":
            next(it, None)
            continue
        if a.startswith("-"):
            continue
        return a if a in COMMANDS else None
    return None


def _parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s module is imported, the other subcommands are help lines."""
    p = argparse.ArgumentParser(prog="sinsbench", description="Pre-launch compensation of strapdown INS blocks.")
    p.add_argument("--version", action="version", version=f"sinsbench {__version__}")
    _add_logging_options(p, None)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    module = COMMANDS[command][0] if command else None
    loaded = False
    for name, (mod, help_line) in COMMANDS.items():
        if module is not None and mod == module:
            if not loaded:
                if mod:
                    m = importlib.import_module(f"sinsbench.commands.{mod}")
                    (getattr(m, "add_parsers", None) or m.add_parser)(sub)
                else:
                    sub.add_parser(name, help=help_line).set_defaults(run=_scenarios)
                loaded = True
        else:
            sub.add_parser(name, help=help_line)  # a help line only: its options load with it
    if command:
        for name, sp in sub.choices.items():
            if COMMANDS[name][0] == module:
                _add_logging_options(sp, argparse.SUPPRESS)
    return p


def _scenarios(args: argparse.Namespace, out: Any) -> int:
    from sinsbench.errors import EXIT_OK
    from sinsbench.sim.scenarios import known_scenarios, load_scenario

    for name in known_scenarios():
        out.print(f"[bold]{name}[/]  {load_scenario(name).description}")
    return EXIT_OK


def _setup_logging(verbose: int, log_file: str | None) -> list[Any]:
    """Route python logging (canopen's and python-can's included): to ``log_file`` and, with
    ``-v``, to stderr; otherwise nowhere (never Python's last-resort lines on stderr). Returns the
    handlers added, for :func:`_teardown_logging`."""
    import logging

    root = logging.getLogger()
    level = logging.DEBUG if verbose >= 2 else logging.INFO if (verbose or log_file) else logging.WARNING
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
    handlers: list[logging.Handler] = []
    if log_file:
        try:
            fh: logging.Handler = logging.FileHandler(log_file, encoding="utf-8")
        except OSError as exc:
            raise FileNotFoundError(f"--log-file {log_file}: cannot open it: {exc.strerror or exc}") from None
        handlers.append(fh)
    if verbose:
        handlers.append(logging.StreamHandler(sys.stderr))
    if not handlers:
        handlers.append(logging.NullHandler())
    for h in handlers:
        h.setFormatter(fmt)
        h.setLevel(level)
        root.addHandler(h)
    handlers.append(root.level)  # type: ignore[arg-type]  # restored at the end
    root.setLevel(level)
    return handlers


def _teardown_logging(handlers: list[Any]) -> None:
    import logging

    root = logging.getLogger()
    level = handlers.pop()
    for h in handlers:
        root.removeHandler(h)
        h.close()
    root.setLevel(level)


def _dispatch(args: argparse.Namespace, out: Any, err: Any) -> int:
    """Run the parsed command; every expected failure becomes one message and the exit code of
    its type (:func:`~sinsbench.commands.common.error_exit`; an unexpected one, a bug, raises)."""
    from rich.markup import escape

    from sinsbench.commands.common import error_exit

    try:
        return int(args.run(args, out))
    except KeyboardInterrupt:
        err.print("[yellow]interrupted[/]")
        return EXIT_INTERRUPTED
    except Exception as exc:
        known = error_exit(exc)
        if known is None:
            raise
        code, words = known
        err.print(f"[red]error:[/] {words}{escape(str(exc))}", soft_wrap=True)
        return code


BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""The environment variables that size numpy's BLAS thread pool, read once when numpy loads."""


def single_threaded_blas() -> None:
    """One BLAS thread, unless the environment says otherwise (before numpy is imported; no effect
    after). Every matrix here is small (the batch filter's 19 × 19 and its 38 × 38 ``expm``): a
    pool of BLAS threads only spins. On two busy cores one ``expm`` took 8 ms of CPU with
    OpenBLAS's pool and 0.14 ms with one thread, and the live session paid it once per block."""
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit code. Ctrl-C before the command runs (while its
    modules are imported, say) ends as it does during one: ``interrupted``, exit 130."""
    try:
        return _main(list(sys.argv[1:] if argv is None else argv))
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return EXIT_INTERRUPTED


def _main(argv: list[str]) -> int:
    single_threaded_blas()
    try:
        args = _parser(_command_in(argv)).parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    except SinsbenchError as exc:  # a path argument refused as it was parsed (commands.common.FilePath)
        sys.stderr.write(f"error: {exc.lead}{exc}\n")
        return int(exc.exit_code or EXIT_USAGE)
    import logging

    from rich.console import Console
    from rich.markup import escape

    out = Console()
    err = Console(stderr=True)
    try:
        handlers = _setup_logging(args.verbose, args.log_file)
    except FileNotFoundError as exc:
        err.print(f"[red]error:[/] {escape(str(exc))}", soft_wrap=True)
        return EXIT_CONFIG
    log = logging.getLogger("sinsbench")
    log.info("sinsbench %s: %s", __version__, " ".join(argv))
    code = 1
    try:
        code = _dispatch(args, out, err)
        return code
    finally:
        log.info("exit code %d", code)
        _teardown_logging(handlers)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
