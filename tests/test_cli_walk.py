"""Every option of every subcommand, taken from the parser itself, given empty, huge, NaN, infinite,
unicode, 400-character, wrong-type and not-a-regular-file values, through the real ``main``: none
ends in a traceback, none hangs, each ends with a documented exit code.

The walk runs in a child interpreter (one ``main`` after another, in-process), so that a hang is
caught by the harness: each case has an alarm, and the child as a whole a generous timeout. The
base arguments of each command make it end soon after its checks: a link to a loopback port
nobody listens on, a CAN interface python-can does not have, a scenario's countdown that is not a
whole number of marks, so a value the checks let through still meets a quick, documented end.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import traceback
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOBODY = ["--link", "uart", "--port", "socket://127.0.0.1:1"]
CAN_NOWHERE = ["--link", "canopen", "-i", "virtual", "-c", "walk", "--bus-kwargs", "bitrate=5"]
SITE = ["--lat", "35.69", "--alt", "1190"]
CASE_ALARM_S = 60
"""A case still running after this long is a hang (a guard, not a measurement)."""


def _bases(name: str, tmp: Path) -> list[tuple[dict[str, str], list[str]]]:
    """(a valid value of each positional that needs one, options) that make ``name`` end soon after
    its checks; ``status`` also on CANopen, a virtual bus at a bit rate CiA 301 does not have, so
    python-can's options are resolved and refused before any bus opens."""
    if name == "status":
        return [({}, NOBODY), ({}, CAN_NOWHERE)]
    return [_base(name, tmp)]


def _base(name: str, tmp: Path) -> tuple[dict[str, str], list[str]]:
    """The one base of a command other than ``status``."""
    return {
        "countdown": ({}, [*NOBODY, *SITE]),
        "monitor": ({}, NOBODY),
        "coeffs": ({"action": "read"}, NOBODY),
        "demo": ({}, ["-i", "no-such-interface"]),
        "sim": ({}, ["--seconds", "0.05"]),
        "offline": ({"scenario": "quiet"}, ["--mark-seconds", "7"]),
        "allan": ({"source": "quiet"}, ["--seconds", "0.01"]),
        "accept": ({"scenarios": "no-such-scenario"}, ["--report", str(tmp / "acceptance")]),
        "records": ({"action": "show"}, ["--dir", str(tmp / "no-records")]),
        "history": ({}, ["--history", str(tmp / "history.sqlite")]),
        "replay": ({"record": str(tmp / "no-record")}, []),
    }.get(name, ({}, []))


def _values(tmp: Path) -> list[str]:
    fifo = tmp / "fifo"
    if not fifo.exists():
        os.mkfifo(fifo)
    return [
        "",
        "9" * 5000,
        "nan",
        "inf",
        "-1e309",
        "ü\u202e🚀",
        str(tmp / ("a" * 400)),
        "[1, 2]",
        "-5",
        "timing=1",
        str(fifo),
        str(tmp),
        "/dev/zero",
    ]


def _cases(tmp: Path) -> list[list[str]]:
    """One argv per (subcommand, option or positional, value), from the parser's own actions."""
    from sinsbench.cli import COMMANDS, _parser

    cases = []
    for name in COMMANDS:
        top = _parser(name)
        sub = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
        actions = sub.choices[name]._actions
        positionals = [a for a in actions if not a.option_strings]
        for (fill, options), action in ((b, a) for b in _bases(name, tmp) for a in actions):
            if action.nargs == 0 or isinstance(action, argparse._HelpAction):
                continue  # a flag takes no value
            for value in _values(tmp):
                if action.option_strings:
                    args = [fill[a.dest] for a in positionals if a.dest in fill]
                    cases.append([name, *args, *options, action.option_strings[-1], value])
                else:  # the value in its place, the positionals before it filled in
                    args = [
                        value if a is action else fill[a.dest] for a in positionals if a is action or a.dest in fill
                    ]
                    cases.append([name, *args, *options])
    return cases


class _HangError(Exception):
    pass


def _alarm(_signum: int, _frame: Any) -> None:
    raise _HangError


def walk(tmp: Path) -> dict[str, Any]:
    """Run every case; what went wrong, and how many cases there were."""
    from sinsbench import errors
    from sinsbench.cli import main

    documented = {getattr(errors, n) for n in dir(errors) if n.startswith("EXIT_")}
    os.chdir(tmp)  # a value taken for a new folder or file lands here
    signal.signal(signal.SIGALRM, _alarm)
    bad = []
    cases = _cases(tmp)
    for argv in cases:
        out, err = io.StringIO(), io.StringIO()
        signal.alarm(CASE_ALARM_S)
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                code = main(argv)
        except _HangError:
            bad.append({"argv": argv, "why": "hang"})
            continue
        except BaseException:  # a traceback: what the walk is for
            bad.append({"argv": argv, "why": traceback.format_exc(limit=-3)})
            continue
        finally:
            signal.alarm(0)
        if code not in documented or "Traceback" in err.getvalue():
            bad.append({"argv": argv, "why": f"exit {code}", "stderr": err.getvalue()[-400:]})
    return {"cases": len(cases), "bad": bad}


@pytest.mark.slow
def test_no_value_of_any_option_makes_a_traceback_or_a_hang(tmp_path: Path) -> None:
    """About 1,900 cases in one child, ~8 s of CPU."""
    code = (
        "import json, pathlib\nfrom tests.test_cli_walk import walk\n"
        f"print('WALK:' + json.dumps(walk(pathlib.Path({str(tmp_path)!r}))))"
    )
    # LANGUAGE=C: argparse looks every help string up in gettext's catalogues, a stat of each
    # candidate file of the locale per lookup (LANG=C.UTF-8 tries four); no catalogue exists for
    # either (Python ships none for argparse), so the messages are the same, and each case's parser
    # costs a third less CPU (1,900 parsers are built).
    env = {**os.environ, "LANGUAGE": "C"}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=900, env=env)
    lines = [x for x in p.stdout.splitlines() if x.startswith("WALK:")]
    assert p.returncode == 0 and lines, p.stderr[-2000:]
    report = json.loads(lines[-1][len("WALK:") :])
    assert report["cases"] > 1500  # every option of every subcommand, thirteen values each
    assert report["bad"] == []
