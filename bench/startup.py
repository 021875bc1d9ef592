"""Start-up benchmark: how long ``sinsbench --help`` and ``sinsbench --version`` take, and what
they import, as the median of N fresh interpreter runs (the target is 0.3 s on an idle machine).

    python -m bench.startup [--runs 15] [--command "--help"]

The machine's load average is printed beside the numbers: on a loaded machine the times are
longer (they are wall-clock times of whole processes), so compare medians taken idle.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

HEAVY = ("numpy", "scipy", "rich", "can", "canopen", "serial")
TARGET_S = 0.3


def time_once(args: list[str]) -> float:
    """Wall-clock seconds of one ``python -m sinsbench.cli ARGS`` process, start to exit."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "sinsbench.cli", *args], stdout=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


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
    rows = []
    base = statistics.median(baseline_once() for _ in range(args.runs))
    for cmd in (["--help"], ["--version"]):
        times = sorted(time_once(cmd) for _ in range(args.runs))
        med = statistics.median(times)
        heavy = imported(cmd)
        rows.append((" ".join(cmd), med, times[0], times[-1], heavy))
    print(f"| command | median of {args.runs} | min | max | heavy modules imported | target |")
    print("|---|---|---|---|---|---|")
    for cmd, med, lo, hi, heavy in rows:
        print(
            f"| sinsbench {cmd} | {med:.3f} s | {lo:.3f} s | {hi:.3f} s | "
            f"{', '.join(heavy) or 'none'} | < {TARGET_S} s |"
        )
    print(f"| python -c pass (the interpreter alone) | {base:.3f} s |  |  |  |  |")


if __name__ == "__main__":
    main()
