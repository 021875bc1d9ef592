"""Start-up benchmark: how long ``sinsbench --help`` and ``sinsbench --version`` take, and what
they import, as the median of N fresh interpreter runs (the target is 0.3 s on an idle machine).

    python -m bench.startup [--runs 15] [--command "--help"]

The machine's load average is printed beside the numbers: on a loaded machine the times are
longer (they are wall-clock times of whole processes), so compare medians taken idle.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time

HEAVY = ("numpy", "scipy", "rich", "can", "canopen", "serial")
TARGET_S = 0.3


def time_once(args: list[str]) -> tuple[float, float]:
    """(wall-clock s, CPU s: user + system) of one ``python -m sinsbench.cli ARGS`` process.
    The CPU time is what the process itself spent: on a loaded machine it grows far less than the
    wall-clock time, which also counts the time the process waited for a core."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "sinsbench.cli", *args], stdout=subprocess.DEVNULL, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def baseline_once() -> float:
    """Wall-clock seconds of a bare ``python -c pass`` (the interpreter's own start-up)."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return time.perf_counter() - t0


def imported(args: list[str]) -> list[str]:
    """Which of :data:`HEAVY` a ``--help``-like run imports (it should be none)."""
    code = (
        "import sys\nfrom sinsbench.cli import main\n"
        f"main({args!r})\n"
        f"print('HEAVY:' + ','.join(m for m in {HEAVY!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    last = [line for line in out.splitlines() if line.startswith("HEAVY:")][-1]
    return [m for m in last[len("HEAVY:") :].split(",") if m]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=15)
    args = p.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    base = statistics.median(baseline_once() for _ in range(args.runs))
    print(f"| command | wall, median of {args.runs} | CPU (user + sys), median | heavy modules imported | target |")
    print("|---|---|---|---|---|")
    for cmd in (["--help"], ["--version"]):
        runs = [time_once(cmd) for _ in range(args.runs)]
        wall = statistics.median(r[0] for r in runs)
        cpu = statistics.median(r[1] for r in runs)
        heavy = ", ".join(imported(cmd)) or "none"
        print(f"| sinsbench {' '.join(cmd)} | {wall:.3f} s | {cpu:.3f} s | {heavy} | < {TARGET_S} s |")
    print(f"| python -c pass (the interpreter alone) | {base:.3f} s |  |  |  |")


if __name__ == "__main__":
    main()
