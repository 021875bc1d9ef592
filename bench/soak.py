"""Soak: the README's test command N times in a row under CPU load, stopping at the first failure.

    python -m bench.soak [--runs 10] [--load N] [--command CMD] [--logs DIR]

A load generator runs for the whole soak: ``stress --cpu N`` when ``stress`` is installed, else N
plain Python busy-loop processes (default: one per core), so every test shares its cores with as
many busy processes as there are cores — the project's "deterministic on a loaded two-core
machine", tested. Each run prints PASS or FAIL with its wall time; the first failure stops the
soak and prints the failing tests (pytest's ``FAILED`` / ``ERROR`` lines) and where the whole
output is. Exit status 0 when every run passed, 1 otherwise.

The command is the README's (the ```sh block after ``<!-- test-command -->``, as ``.ci/run``
takes it), run from the repository's root with ``bash -c``.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MARKER = "<!-- test-command -->"


def readme_command(readme: Path = ROOT / "README.md") -> str:
    """The first line of the first ```sh block after :data:`MARKER` (what ``.ci/run`` runs)."""
    lines = readme.read_text().splitlines()
    try:
        at = lines.index(MARKER)
    except ValueError:
        raise SystemExit(f"soak: {readme} has no {MARKER} line") from None
    in_block = False
    for line in lines[at + 1 :]:
        if line.startswith("```sh"):
            in_block = True
        elif in_block:
            return line
    raise SystemExit(f"soak: {readme} has no ```sh block after {MARKER}")


def start_load(n: int) -> list[subprocess.Popen]:
    """``n`` CPU hogs: ``stress --cpu n`` if installed, else ``n`` Python busy loops."""
    if n <= 0:
        return []
    stress = shutil.which("stress")
    if stress:
        # its own process group: stopping it stops the workers it forks
        return [subprocess.Popen([stress, "--cpu", str(n)], stdout=subprocess.DEVNULL, start_new_session=True)]
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def stop_load(procs: list[subprocess.Popen]) -> None:
    """Stop exactly the processes :func:`start_load` started (and stress's workers)."""
    for p in procs:
        if p.poll() is None:
            try:
                if p.args[0] != sys.executable:  # stress: its process group, by its own id
                    os.killpg(p.pid, signal.SIGTERM)
                else:
                    p.terminate()
            except ProcessLookupError:
                pass
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def failures(output: str) -> list[str]:
    """The failing tests named by pytest's short summary (``-ra``): ``FAILED x`` / ``ERROR x``."""
    return [m.group(0) for m in re.finditer(r"^(?:FAILED|ERROR) \S+.*$", output, re.MULTILINE)]


def fmt(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    return f"{m}m{s:02d}s"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=10, help="runs in a row (default 10)")
    p.add_argument(
        "--load", type=int, default=os.cpu_count() or 2, help="CPU hogs beside the tests (default: one per core)"
    )
    p.add_argument("--command", help="the test command (default: the README's)")
    p.add_argument("--logs", type=Path, help="folder for each run's output (default: a new temporary folder)")
    args = p.parse_args(argv)
    if args.runs < 1 or args.load < 0:
        p.error("--runs must be 1 or more and --load 0 or more")
    cmd = args.command or readme_command()
    logs = args.logs or Path(tempfile.mkdtemp(prefix="sinsbench-soak-"))
    logs.mkdir(parents=True, exist_ok=True)
    how = "stress" if shutil.which("stress") else "Python busy loops"
    print(f"soak: {args.runs} runs of: {cmd}")
    load_now = os.getloadavg()[0]
    print(f"soak: load {args.load} CPU hogs ({how}) on {os.cpu_count()} cores; load average now {load_now:.1f}")
    print(f"soak: output of each run in {logs}", flush=True)
    load = start_load(args.load)
    passed, walls = 0, []
    try:
        for i in range(1, args.runs + 1):
            log = logs / f"run-{i:02d}.txt"
            t0 = time.monotonic()
            with log.open("w") as out:
                rc = subprocess.run(["bash", "-c", cmd], cwd=ROOT, stdout=out, stderr=subprocess.STDOUT).returncode
            wall = time.monotonic() - t0
            walls.append(wall)
            text = log.read_text(errors="replace")
            tail = text.strip().splitlines()[-1] if text.strip() else ""
            if rc == 0:
                passed += 1
                load_now = os.getloadavg()[0]
                print(f"run {i}/{args.runs}: PASS {fmt(wall)}  ({tail}; load average {load_now:.1f})", flush=True)
                continue
            print(f"run {i}/{args.runs}: FAIL {fmt(wall)} exit {rc}  ({tail})", flush=True)
            for line in failures(text) or ["(no FAILED/ERROR line: see the output; ruff, say)"]:
                print(f"    {line}")
            print(f"    whole output: {log}")
            break
    except KeyboardInterrupt:
        print("soak: interrupted", flush=True)
    finally:
        stop_load(load)
    slowest = f", slowest {fmt(max(walls))}" if walls else ""
    print(f"soak: {passed} of {args.runs} runs passed in a row{slowest}")
    return 0 if passed == args.runs else 1


if __name__ == "__main__":
    sys.exit(main())
