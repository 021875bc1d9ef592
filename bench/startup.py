"""Start-up benchmark: the CPU time of ``sinsbench --help``, ``--version`` and every
``sinsbench CMD --help``, as a ratio to a bare ``python -c pass`` measured in the same run, and
what each imports.

    python -m bench.startup [--runs 9]

Each figure is the median CPU time (user + system) of N fresh interpreters: on a loaded machine
the CPU a process spends grows far less than its wall-clock time, and the ratio to the baseline
taken beside it cancels most of what is left. The goal: every ``--help`` at most 6 × the
baseline; a command whose options are python-can's own (``can.cli``) at most what importing
``can.cli`` costs plus 4 × the baseline.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys

HEAVY = ("numpy", "scipy", "rich", "can", "canopen", "serial", "sqlalchemy")
HELP_RATIO = 6.0
CAN_EXTRA_RATIO = 4.0


def cpu_once(args: list[str]) -> float:
    """CPU seconds (user + system) of one child ``python ARGS``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def cpu(args: list[str], runs: int) -> float:
    return statistics.median(cpu_once(args) for _ in range(runs))


def imported(argv: list[str]) -> list[str]:
    """Which of :data:`HEAVY` a run of ``main(argv)`` imports."""
    code = (
        "import sys, contextlib, io\nfrom sinsbench.cli import main\n"
        f"with contextlib.redirect_stdout(io.StringIO()): main({argv!r})\n"
        f"print('HEAVY:' + ','.join(m for m in {HEAVY!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    last = [line for line in out.splitlines() if line.startswith("HEAVY:")][-1]
    return [m for m in last[len("HEAVY:") :].split(",") if m]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=9)
    args = p.parse_args()
    from sinsbench.cli import COMMANDS

    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    base = cpu(["-c", "pass"], args.runs)
    can_cli = cpu(["-c", "import can.cli"], args.runs) - base
    print(f"python -c pass: {base * 1e3:.1f} ms CPU; importing can.cli adds {can_cli * 1e3:.1f} ms")
    print(f"| command | CPU, median of {args.runs} | × python -c pass | goal | heavy modules imported |")
    print("|---|---|---|---|---|")
    for argv in (["--help"], ["--version"], *([name, "--help"] for name in COMMANDS)):
        t = cpu(["-m", "sinsbench.cli", *argv], args.runs)
        heavy = imported(argv)
        if "can" in heavy:
            goal = f"≤ can.cli + {CAN_EXTRA_RATIO:g} × = {(can_cli + CAN_EXTRA_RATIO * base) / base:.1f} ×"
            ok = t <= can_cli + CAN_EXTRA_RATIO * base
        else:
            goal = f"≤ {HELP_RATIO:g} ×"
            ok = t <= HELP_RATIO * base
        shown = ", ".join(heavy) or "none"
        mark = "" if ok else " (over)"
        print(f"| sinsbench {' '.join(argv)} | {t * 1e3:.1f} ms | {t / base:.2f}{mark} | {goal} | {shown} |")


if __name__ == "__main__":
    main()
