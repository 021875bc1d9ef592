"""Memory benchmark: what a long 1000 Hz countdown holds per sample, and the paper estimator's
cost as its data grow.

    python -m bench.memory [--minutes 2 8] [--stages 3] [--paper-minutes 2 8] [--no-paper] [--live]
                           [--end-phase [MINUTES]]

The session: a whole session (align, three stages, review, write-back without confirmation)
against the virtual ``quiet-1khz`` block served by another process on a pseudo-terminal, as fast
as the host reads, one fresh host process per countdown length. Each reports its peak RSS
(``ru_maxrss``) and its CPU time; the figure is the growth of the peak between two lengths over
the samples between them, so what every process holds anyway (the interpreter, numpy) cancels.
The paper estimator: its peak traced memory (tracemalloc, numpy's allocations included) and its
CPU time per sample on the whole record, at each length. ``--live``: what a one-stage session
allocates and keeps alive per sample mid-stage (tracemalloc). ``--end-phase``: one session of a
60-minute (or MINUTES) countdown and the CPU time of the session's own thread after the last
sample of its last stage (from the stage's end to the session's: the final fit, the review, the
write-back and the record), what the operator waits for; every session reports it.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import threading
import time
import tracemalloc
from dataclasses import replace

import numpy as np

from .common import machine, table


def _session(minutes: float, stages: int = 3) -> dict[str, float]:
    """One session of a ``minutes``-long countdown of ``stages`` stages in this process, the virtual block
    in its own (``sinsbench sim --speed max`` on a pseudo-terminal: its own memory is not the
    host's): peak RSS (bytes), CPU (s) of this process, samples taken."""
    from sinsbench.drivers.uart import UartLink
    from sinsbench.files.device_profile import load_profile
    from sinsbench.files.write_journal import journal_dir
    from sinsbench.session.runner import Session, SessionConfig
    from sinsbench.sim.scenarios import load_scenario

    profile = load_profile()
    profile = replace(
        profile,
        review=replace(profile.review, motion_window_s=2.0),
        temperature=replace(profile.temperature, window_s=2.0),
    )
    stage = minutes * 60.0 / stages
    cfg = SessionConfig(
        align_seconds=10, stages=stages, stage_seconds=stage, mark_seconds=stage / 10, settle_seconds=2, yes=True
    )
    block = [sys.executable, "-m", "sinsbench.cli", "sim", "--link", "uart", "--pty", "--speed", "max"]
    proc = subprocess.Popen([*block, "--scenario", "quiet-1khz"], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    last_sample = _watch_stage_ends()
    try:
        proc.stdout.readline()
        port = proc.stdout.readline().strip()
        link = UartLink(port, reply_timeout=2.0)
        link.open()
        trace: list[tuple[int, int]] = []  # (samples the link read, current RSS in pages)
        done = threading.Event()

        def sample_rss() -> None:
            with open("/proc/self/statm", encoding="ascii") as f:
                while not done.wait(0.1):
                    f.seek(0)
                    trace.append((link.stats.samples, int(f.read().split()[1])))

        sampler = threading.Thread(target=sample_rss, daemon=True)
        sampler.start()
        c0 = time.process_time()
        result = Session(
            link, profile, load_scenario("quiet-1khz").spec.site, cfg, journal_dir=journal_dir(virtual=True)
        ).run()
        cpu = time.process_time() - c0
        end_cpu = time.thread_time() - last_sample[-1]  # the session runs in this thread
        done.set()
        sampler.join()
        link.close()
    finally:
        proc.terminate()
        proc.wait(10)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0  # Linux: kB
    # the current RSS's growth per sample from 20 % to 90 % of the session (least squares): what
    # the session holds, without the moments a preview's increments exist
    n, rss = (np.array(v, dtype=float) for v in zip(*trace, strict=True))
    mid = (n > n[0] + 0.2 * (n[-1] - n[0])) & (n < n[0] + 0.9 * (n[-1] - n[0]))
    slope = float(np.polyfit(n[mid], rss[mid] * resource.getpagesize(), 1)[0]) if mid.sum() > 2 else math.nan
    return {
        "status": result.status,
        "rss": peak,
        "slope": slope,
        "cpu": cpu,
        "end_cpu": end_cpu,
        "samples": float(result.link.samples),
    }


def _watch_stage_ends() -> list[float]:
    """The session thread's CPU time (``time.thread_time``, s) as each stage is closed, the last
    sample of the stage just taken: the batch estimator's ``end_stage`` (``run_stage`` where the
    estimator has no ``end_stage``: a tree from before it) is wrapped to note it."""
    from sinsbench.estimators.batch import BatchEstimator

    name = "end_stage" if hasattr(BatchEstimator, "end_stage") else "run_stage"
    real = getattr(BatchEstimator, name)
    seen: list[float] = [math.nan]

    def noted(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(time.thread_time())
        return real(self, *args, **kwargs)

    setattr(BatchEstimator, name, noted)
    return seen


def _live(stage_s: float = 240.0) -> dict[str, float]:
    """A one-stage session of ``stage_s`` seconds (the block in its own process) under tracemalloc:
    what was allocated and is still alive grows by how much per sample between 30 % and 85 % of
    the stage (everything the session holds of it over UART, where it keeps no stage buffer), B."""
    from sinsbench.drivers.uart import UartLink
    from sinsbench.files.device_profile import load_profile
    from sinsbench.files.write_journal import journal_dir
    from sinsbench.session.runner import Session, SessionConfig
    from sinsbench.sim.scenarios import load_scenario

    profile = load_profile()
    profile = replace(
        profile,
        review=replace(profile.review, motion_window_s=2.0),
        temperature=replace(profile.temperature, window_s=2.0),
    )
    cfg = SessionConfig(
        align_seconds=10, stages=1, stage_seconds=stage_s, mark_seconds=stage_s / 10, settle_seconds=2, yes=True
    )
    block = [sys.executable, "-m", "sinsbench.cli", "sim", "--link", "uart", "--pty", "--speed", "max"]
    proc = subprocess.Popen([*block, "--scenario", "quiet-1khz"], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    snaps: dict[float, tuple[int, tracemalloc.Snapshot]] = {}
    try:
        proc.stdout.readline()
        link = UartLink(proc.stdout.readline().strip(), reply_timeout=2.0)
        link.open()

        def watch() -> None:  # the stage starts after the settle and the 10 s alignment
            while link.stats.samples < 20_000:
                time.sleep(0.05)
            base = link.stats.samples
            for frac in (0.3, 0.85):
                while link.stats.samples < base + frac * stage_s * 1000.0:
                    time.sleep(0.02)
                snaps[frac] = (link.stats.samples, tracemalloc.take_snapshot())

        tracemalloc.start(1)
        threading.Thread(target=watch, daemon=True).start()
        result = Session(
            link, profile, load_scenario("quiet-1khz").spec.site, cfg, journal_dir=journal_dir(virtual=True)
        ).run()
        tracemalloc.stop()
        link.close()
    finally:
        proc.terminate()
        proc.wait(10)
    (n1, s1), (n2, s2) = snaps[0.3], snaps[0.85]
    grown = sum(st.size_diff for st in s2.compare_to(s1, "lineno"))
    return {"status": result.status, "per_sample": grown / (n2 - n1), "samples": float(n2 - n1)}


def _paper(minutes: float) -> dict[str, float]:
    """The paper estimator on a ``minutes``-long 1000 Hz still record (3 stages after a 60 s
    alignment): peak traced memory (bytes) and CPU (s) of the estimate, samples."""
    from sinsbench.core.countdown import Countdown
    from sinsbench.estimators.paper import estimate_paper
    from sinsbench.sim.physics import simulate
    from sinsbench.sim.scenarios import load_scenario

    sc = load_scenario("quiet-1khz")
    stage = minutes * 60.0 / 3.0
    rec = simulate(sc.spec, 60.0 + minutes * 60.0, 3)
    cd = Countdown(stages=3, stage_seconds=stage, mark_seconds=stage / 10)
    dv, dth = rec.dv_raw, rec.dth_raw  # the record's increments, made before the tracing
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    c0 = time.process_time()
    estimate_paper(dv, dth, rec.dt, sc.spec.lab, sc.spec.site, 60.0, cd)
    cpu = time.process_time() - c0
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    return {"peak": float(peak), "cpu": cpu, "samples": minutes * 60.0 / rec.dt}


def _in_child(kind: str, minutes: float, stages: int = 3) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, "-m", "bench.memory", f"--child-{kind}", str(minutes), "--stages", str(stages)],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    doc: dict[str, float] = json.loads(out.strip().splitlines()[-1])
    return doc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, nargs=2, default=[2.0, 8.0], help="the two countdown lengths, min")
    ap.add_argument("--paper-minutes", type=float, nargs=2, default=[2.0, 8.0], help="the paper's two lengths, min")
    ap.add_argument("--stages", type=int, default=3, help="the session's stages (default 3)")
    ap.add_argument("--no-paper", action="store_true", help="the session only")
    ap.add_argument("--live", action="store_true", help="the live memory of a one-stage session only")
    ap.add_argument(
        "--end-phase",
        type=float,
        nargs="?",
        const=60.0,
        metavar="MINUTES",
        help="the end phase's CPU after the last sample of one countdown this long (default 60 min)",
    )
    ap.add_argument("--child-session", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--child-paper", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_session is not None:
        print(json.dumps(_session(args.child_session, args.stages)))
        return
    if args.child_paper is not None:
        print(json.dumps(_paper(args.child_paper)))
        return
    print(machine())
    if args.end_phase is not None:
        r = _in_child("session", args.end_phase, args.stages)
        print(
            table(
                ["what", "measured"],
                [
                    [
                        f"end phase after the last sample, {args.end_phase:g}-minute 1000 Hz countdown, "
                        f"{args.stages} stage(s) (the session thread's CPU)",
                        f"{r['end_cpu']:.2f} s CPU; the whole session {r['cpu']:.1f} s CPU, peak RSS "
                        f"{r['rss'] / 2**20:.0f} MiB, current RSS growing {r['slope']:.1f} B a sample, "
                        f"{r['samples']:.0f} samples ({r['status']})",
                    ]
                ],
            )
        )
        return
    if args.live:
        live = _live()
        print(
            table(
                ["what", "measured"],
                [
                    [
                        "live memory, 240 s stage, 30 → 85 % (UART: no stage buffer)",
                        f"{live['per_sample']:.1f} B a sample over {live['samples']:.0f} samples ({live['status']})",
                    ]
                ],
            )
        )
        return
    a, b = (_in_child("session", m, args.stages) for m in args.minutes)
    per_sample = (b["rss"] - a["rss"]) / (b["samples"] - a["samples"])
    rows = [
        (
            f"session, {m:g}-minute 1000 Hz countdown, {args.stages} stage(s)",
            f"peak RSS {r['rss'] / 2**20:.0f} MiB, current RSS growing {r['slope']:.1f} B a sample, "
            f"{r['cpu']:.1f} s CPU ({r['end_cpu']:.2f} s after the last sample), {r['samples']:.0f} samples "
            f"({r['status']})",
        )
        for m, r in zip(args.minutes, (a, b), strict=True)
    ]
    rows.append(("session, peak RSS growth per sample", f"{per_sample:.1f} B"))
    if args.no_paper:
        print(table(["what", "measured"], [list(r) for r in rows]))
        return
    p1, p2 = (_in_child("paper", m) for m in args.paper_minutes)
    for m, r in zip(args.paper_minutes, (p1, p2), strict=True):
        rows.append(
            (
                f"paper estimator, {m:g} min of 1000 Hz stages",
                f"peak traced {r['peak'] / 2**20:.0f} MiB ({r['peak'] / r['samples']:.0f} B/sample), "
                f"{1e6 * r['cpu'] / r['samples']:.2f} µs CPU/sample",
            )
        )
    rows.append(
        (
            "paper estimator, CPU growth exponent",
            f"{_exponent(p1['cpu'], p2['cpu'], p1['samples'], p2['samples']):.2f} (1: linear)",
        )
    )
    print(table(["what", "measured"], [list(r) for r in rows]))


def _exponent(c1: float, c2: float, n1: float, n2: float) -> float:
    return math.log(c2 / c1) / math.log(n2 / n1)


if __name__ == "__main__":
    main()
