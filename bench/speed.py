"""Speed benchmark: decoding, estimating, a live 1000 Hz session, a replay, the CAN path — each
from CPU time (``time.process_time``; ``getrusage`` of the children for a command run as a process)
and as a ratio to its baseline measured in the same run (a plain numpy decode, the UART path, the
fastest the SINS-R1 links carry), so a loaded machine gives the same answer.

    python -m bench.speed [--live-seconds 30] [--long-minutes 60]
    python -m bench.speed --can          # only the CAN figures
    python -m bench.speed --can-demo     # only the CAN demo by thread and python-can's floor
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sinsbench.estimators.batch import estimate_batch
from sinsbench.estimators.paper import estimate_paper
from sinsbench.protocol.pdo import PdoAssembler
from sinsbench.protocol.samples import SampleBatch
from sinsbench.protocol.uart_framing import IMU_FRAME, FrameParser, encode_imu
from sinsbench.sim.physics import simulate
from sinsbench.sim.scenarios import load_scenario

from .common import machine, table

UART_FRAMES_PER_S = 921600 / 10 / IMU_FRAME  # 8N1: 10 bits a byte
CAN_SAMPLES_PER_S = 1_000_000 / (4 * 111)  # four 8-byte standard frames a sample, no stuffing


def _batch(n: int) -> SampleBatch:
    rng = np.random.default_rng(0)
    i = np.arange(n)
    return SampleBatch(
        (i % 65536).astype(np.uint16),
        (i * 1000 % 2**32).astype(np.uint32),
        rng.integers(-50000, 50000, (n, 3)).astype(np.int32),
        rng.integers(-50000, 50000, (n, 3)).astype(np.int32),
        np.zeros(n, np.uint16),
        np.full(n, 25.0),
    )


def _cpu(fn: Callable[[], object], repeat: int = 3) -> float:
    """The least CPU time (this process, every thread: ``time.process_time``) of ``repeat`` calls, s."""
    best = math.inf
    for _ in range(repeat):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best


def uart_decode(n: int = 200_000) -> dict[str, float]:
    """The UART parser on ``n`` IMU frames fed in 4 kB reads, and a plain numpy decode of the same
    reads (whole frames as rows, CRC of every row, one record view; no resynchronisation) as its
    baseline: frames/s of CPU each."""
    from sinsbench.protocol.crc import crc16_rows
    from sinsbench.protocol.uart_framing import decode_imu_payloads

    data = encode_imu(_batch(n))

    def parse() -> None:
        p = FrameParser()
        for k in range(0, len(data), 4096):
            p.feed(data[k : k + 4096])
        assert p.stats.imu_frames == n

    def plain() -> None:  # the same 4 kB reads, whole frames decoded, the rest carried to the next
        carry, got = b"", 0
        for k in range(0, len(data), 4096):
            buf = carry + data[k : k + 4096]
            m = len(buf) // IMU_FRAME
            rows = np.frombuffer(buf, np.uint8, m * IMU_FRAME).reshape(m, IMU_FRAME)
            crc = crc16_rows(rows[:, 2:-2])
            assert np.all(crc == (rows[:, -2].astype(np.int64) | rows[:, -1].astype(np.int64) << 8))
            got += len(decode_imu_payloads(rows[:, 4:-2]))
            carry = buf[m * IMU_FRAME :]
        assert got == n

    parser, baseline = _cpu(parse), _cpu(plain)
    return {"rate": n / parser, "baseline": n / baseline, "ratio": baseline / parser}


def can_decode(n: int = 100_000, batch: int = 4000) -> dict[str, float]:
    """The CANopen link's assembly from its frame queue: ``n`` samples' frames as the link's
    Notifier queues them (CAN-ID, payload), taken in batches of ``batch`` frames (what a 1000 Hz
    link drains in a second) into arrays and through the TPDO assembler; its baseline, a plain
    numpy decode of the same batches (the same arrays, the link's ``frame_arrays``, then each four
    frames one record view: no order, sequence or length check). Samples/s of CPU each."""
    from bench.can_fuzz import LAYOUT, frames_of

    ids, data = frames_of(_batch(n))
    frames = [(int(i), bytes(d)) for i, d in zip(ids, data, strict=True)]
    rec_dtype = PdoAssembler(LAYOUT)._sample_dtype

    from sinsbench.drivers.canopen_link import frame_arrays as arrays  # the link's own, for both

    def assemble() -> None:
        a = PdoAssembler(LAYOUT)
        got = sum(len(a.feed_frames(*arrays(frames[k : k + batch]))) for k in range(0, len(frames), batch))
        assert got == n - 1  # the last waits for the next close

    def plain() -> None:
        got = 0
        for k in range(0, len(frames), batch):
            _, rows, _ = arrays(frames[k : k + batch])
            rec = rows.reshape(-1, 32).view(rec_dtype).ravel()
            got += len(
                SampleBatch(
                    rec["s7"].astype(np.uint16),
                    rec["s9"].astype(np.uint32),
                    np.stack([rec["s1"], rec["s2"], rec["s3"]], axis=1).astype(np.int32),
                    np.stack([rec["s4"], rec["s5"], rec["s6"]], axis=1).astype(np.int32),
                    rec["s8"].astype(np.uint16),
                    np.full(len(rec), np.nan),
                )
            )
        assert got == n

    assembler = baseline = math.inf
    for _ in range(7):  # interleaved, the least of each: a load that comes and goes hits both alike
        assembler, baseline = min(assembler, _cpu(assemble, 1)), min(baseline, _cpu(plain, 1))
    return {"rate": n / assembler, "baseline": n / baseline, "ratio": baseline / assembler}


def _children_cpu(cmd: list[str]) -> tuple[float, float]:
    """CPU time of a subprocess (user + system, its own children included) and its wall time, s."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.monotonic() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert done.returncode == 0, done.stderr[-2000:]
    return (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), wall


def demo_cpu(repeat: int = 3) -> dict[str, float]:
    """``sinsbench demo --yes`` (CANopen, the default) against ``sinsbench demo --link uart --yes``,
    each a process of its own run through :mod:`bench.thread_cpu`, interleaved, the least of
    ``repeat`` runs each: the whole process's CPU (``getrusage`` of the children), and its split by
    thread into the virtual block's (``block``: the stand-in for hardware, whose CPU on a real bench
    is the block's own) and the host's (``host``: the session, the link's reader or Notifier, the
    capture, the console); the wall time of the same runs (the least each), which only an idle
    machine makes a figure, and the load average at the start (``os.getloadavg``, one minute)."""
    base = [sys.executable, "-m", "bench.thread_cpu"]
    demo = ["demo", "--yes", "--history", "off"]
    best: dict[str, float] = {}
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeat):
            for link in ("canopen", "uart"):
                out = Path(tmp) / f"{link}{k}.json"
                cpu, wall = _children_cpu([*base, str(out), *demo, "--link", link, "--record", f"{tmp}/{link}{k}"])
                split = json.loads(out.read_text())
                for key, value in (("", cpu), ("_wall", wall), ("_host", split["host"]), ("_block", split["block"])):
                    best[link + key] = min(best.get(link + key, math.inf), value)
    return {
        "can": best["canopen"],
        "uart": best["uart"],
        "ratio": best["canopen"] / best["uart"],
        "can_host": best["canopen_host"],
        "uart_host": best["uart_host"],
        "host_ratio": best["canopen_host"] / best["uart_host"],
        "can_block": best["canopen_block"],
        "uart_block": best["uart_block"],
        "can_wall": best["canopen_wall"],
        "uart_wall": best["uart_wall"],
        "load": load,
    }


def can_floor(frames: int = 211_000, repeat: int = 3) -> dict[str, float]:
    """:func:`can_floor_once` ``repeat`` times: the run of least total CPU (as the demos, the least
    of their runs)."""
    return min((can_floor_once(frames) for _ in range(repeat)), key=lambda r: r["total"])


def can_floor_once(frames: int = 211_000) -> dict[str, float]:
    """python-can's own work for ``frames`` frames over its in-process virtual bus (the CAN demo's
    count: 52 100 samples of four TPDOs and a heartbeat every 20), with no sinsbench code: one
    ``Message`` re-addressed and sent per frame by one bus (the least a sender can do: the bus
    deep-copies it for its receiver), received by another through a ``Notifier`` whose one
    listener only counts. CPU s of the sending thread (``send``), of the Notifier's
    (``receive``) and of both (``total``). No CAN demo through this bus can cost less than the
    UART demo plus ``total``, nor its host less than the UART demo's host plus ``receive``."""
    import can

    channel = f"floor-{os.getpid()}"
    tx, rx = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    got = [0]
    done = threading.Event()

    def count(msg: can.Message) -> None:
        got[0] += 1
        if got[0] == frames:
            done.set()

    notifier = can.Notifier(rx, [count], timeout=0.1)
    reader = notifier._readers[0]
    assert isinstance(reader, threading.Thread) and reader.ident is not None
    clock = time.pthread_getcpuclockid(reader.ident)
    payload = bytes(range(8))
    msg = can.Message(is_extended_id=False, dlc=8)
    r0, s0 = time.clock_gettime(clock), time.thread_time()
    try:
        for k in range(frames):
            msg.arbitration_id, msg.data = 0x1A0 + (k & 3) * 0x100, payload  # type: ignore[assignment]
            tx.send(msg)
        send = time.thread_time() - s0
        done.wait()
        receive = time.clock_gettime(clock) - r0
        return {"send": send, "receive": receive, "total": send + receive}
    finally:
        notifier.stop()
        tx.shutdown()
        rx.shutdown()


def can_replay() -> dict[str, float]:
    """The CPU of replaying the default demo's record (quiet: 200 Hz, 4 minutes of stages) over
    CANopen (its capture.log) against the same demo's record over UART (capture.bin), in this
    process (``time.process_time``), the least of three each."""
    from sinsbench.cli import main
    from sinsbench.session.replay import replay

    folder = Path(tempfile.mkdtemp())
    out: dict[str, float] = {}
    for link in ("canopen", "uart"):
        with open(os.devnull, "w") as devnull:
            stdout, sys.stdout = sys.stdout, devnull
            try:
                rc = main(["demo", "--link", link, "--yes", "--history", "off", "--record", str(folder / link)])
            finally:
                sys.stdout = stdout
        assert rc == 0
        r = replay(folder / link)
        assert r.identical
        out[link] = _cpu(functools.partial(replay, folder / link))
        out[f"{link}_samples"] = float(r.samples)
    out["ratio"] = out["canopen"] / out["uart"]
    return out


def can_fuzz_figures(frames: int = 2_000_000) -> dict[str, float]:
    """bench/can_fuzz.py's seeded fuzz: 1 % of the frames repeated, 1 % moved 1–3 frames later."""
    from bench.can_fuzz import run

    r = run(frames, 1)
    return {"frames": float(r.frames), "sent": float(r.sent), "delivered": float(r.delivered), "mixed": float(r.mixed)}


def estimators() -> dict[str, float]:
    """Samples/s of CPU of each estimator on 4 minutes of 1000 Hz data."""
    sc = load_scenario("quiet-1khz")
    rec = simulate(sc.spec, 240.0, 1)
    out = {}
    for name, fn in (("paper", estimate_paper), ("batch", estimate_batch)):
        out[name] = rec.n / _cpu(functools.partial(fn, rec.dv_raw, rec.dth_raw, rec.dt, sc.spec.lab, sc.spec.site), 1)
    return out


def long_countdown(
    minutes: float = 60.0, stages: int = 1, estimator: type | None = None, runner_work: bool = False
) -> dict[str, float]:
    """The estimator's share of one core during a ``minutes``-long 1000 Hz countdown (``stages``
    stages), fed as the session feeds it: 50 ms batches into the stage's buffer, a preview every
    6 s, each stage at its end; with ``runner_work`` also what the runner does per batch besides
    (the compensation, the motion monitor's check and the live noise monitor's feed, as
    ``Session._stage``). CPU time (process, user + system) of that work over the data's seconds,
    in the first and in the last minute: a cost that grows with the countdown shows as the last
    minute's above the first's. The data are simulated a minute at a time (not timed)."""
    from sinsbench.core.countdown import Countdown
    from sinsbench.core.motion import MotionMonitor
    from sinsbench.estimators.batch import BatchEstimator
    from sinsbench.files.device_profile import load_profile
    from sinsbench.session.review import NoiseMonitor

    sc = load_scenario("quiet-1khz")
    spec, dt = sc.spec, sc.spec.dt
    stage_s = minutes * 60.0 / stages
    cd = Countdown(stages=stages, stage_seconds=stage_s, mark_seconds=stage_s / 10)
    est = (estimator or BatchEstimator)(spec.lab, spec.site, dt, cd)
    turn_on = simulate(spec, 0.01, 7).turn_on
    rec = simulate(spec, 60.0, 7, turn_on=turn_on)
    al = est.align(rec.dv_raw, rec.dth_raw)
    n_stage, batch, every = est.stage_samples(), round(0.05 / dt), round(6.0 / dt)
    profile = load_profile()
    still = MotionMonitor(dt, al.specific_force_b, al.angular_rate_b, profile.review.still)
    still.seed(*est._compensated(rec.dv_raw, rec.dth_raw))
    noise = NoiseMonitor(dt, profile.noise)
    noise.feed(rec.dv_raw, rec.dth_raw)
    noise.release()
    cpu = {}
    minute = 1
    for _ in range(stages):
        buf_dv, buf_dth = np.empty((n_stage, 3)), np.empty((n_stage, 3))
        got = last = 0
        while got < n_stage:
            rec = simulate(spec, 60.0, 7 + minute, turn_on=turn_on, start_s=60.0 * minute)
            dv, dth = rec.dv_raw, rec.dth_raw
            t0 = time.process_time()
            for a in range(0, dv.shape[0], batch):
                k = min(batch, n_stage - got, dv.shape[0] - a)
                if k <= 0:
                    break
                if runner_work:
                    m = still.feed(*est._compensated(dv[a : a + k], dth[a : a + k]))
                    assert not m.moving, m.reason
                    noise.feed(dv[a : a + k], dth[a : a + k], stage=1, hold_s=5.0)
                buf_dv[got : got + k], buf_dth[got : got + k] = dv[a : a + k], dth[a : a + k]
                got += k
                if got - last >= every:
                    last = got
                    est.preview(buf_dv[:got], buf_dth[:got])
            if got >= n_stage:
                est.run_stage(buf_dv, buf_dth)
            cpu[minute] = (time.process_time() - t0) / 60.0
            minute += 1
    est.result()
    return {"first": cpu[1], "last": cpu[max(cpu)], "minutes": float(max(cpu))}


def live_session(seconds: float) -> tuple[float, dict]:
    """CPU share of one core the host uses for a real-time 1000 Hz session over UART/TCP (the
    virtual block runs in its own process, so only the host is measured)."""
    from sinsbench.drivers.uart import UartLink
    from sinsbench.files.device_profile import load_profile
    from sinsbench.files.write_journal import journal_dir
    from sinsbench.session.runner import Session, SessionConfig

    virtual_writes = journal_dir(virtual=True)  # a simulated block (serial 1) never writes into a real one's journal

    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sinsbench.cli",
            "sim",
            "--link",
            "uart",
            "--tcp",
            "0",
            "--scenario",
            "quiet-1khz",
            "--speed",
            "1",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    try:
        proc.stdout.readline()
        url = proc.stdout.readline().strip()
        stage = max((seconds - 12.0) / 3.0, 2.0)
        cfg = SessionConfig(
            align_seconds=10, stages=3, stage_seconds=stage, mark_seconds=stage / 10, settle_seconds=2, yes=True
        )
        link = UartLink(url)
        link.open()
        r0, w0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        result = Session(
            link, load_profile(), load_scenario("quiet-1khz").spec.site, cfg, journal_dir=virtual_writes
        ).run()
        r1, w1 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        link.close()
    finally:
        proc.terminate()
        proc.wait(10)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return cpu / (w1 - w0), {"status": result.status, "wall_s": w1 - w0, "samples": result.link.samples}


def serve_block(scenario: str) -> int:
    """The block's own process for :func:`live_countdown`: the virtual block of ``scenario`` on
    loopback TCP, its URL on stdout; then one command a line on stdin, ``speed X`` (device time per
    wall time; ``max``: as fast as the host reads), answered ``ok``; end of input ends it."""
    from sinsbench.sim.harness import new_block, serve

    sc = load_scenario(scenario)
    block = new_block(sc.spec, sc.seed, "uart-tcp")
    with serve(block, "uart-tcp", 1.0) as served:
        print(served.address.port, flush=True)
        for line in sys.stdin:
            word = line.split()
            if len(word) == 2 and word[0] == "speed":
                served.server.speed = None if word[1] == "max" else float(word[1])
                print("ok", flush=True)
    return 0


def live_countdown(minutes: float = 60.0, stages: int = 3, lead_s: float = 120.0) -> dict[str, float]:
    """A whole live session of a ``minutes``-long 1000 Hz countdown (``stages`` stages, 60 s
    alignment, a preview every 6 s) measured end to end: the real :class:`Session` over the real
    UART driver to the virtual block on loopback TCP, under the operator's console (rich's
    :class:`ConsoleUI`, refreshing 4 times a second, drawn to a terminal console on ``/dev/null``),
    with ``--yes``.

    The block runs in its own process (:func:`serve_block`), so this process's CPU time
    (``time.process_time``: every thread of it — the session, the driver's reader, rich's refresh)
    is the host's alone. The block streams in real time (1×) through the settle, the alignment and
    the first minute of stage 1, then as fast as the host reads (unpaced: the hour's middle costs
    minutes, not an hour), and in real time again from ``lead_s`` before the end of the last stage
    (the host's queue, at most the driver's 2 s, is read by then), so the first and the last minute
    are measured as an operator's run has them: batches of 50 ms as they come, the console's four
    frames a second. Returns the CPU seconds per second of block data (the share of one core at
    real time) in the first minute of stage 1 and in the last minute of the last stage, the wall
    seconds per device second of those minutes (1 when paced), the unpaced part's speed-up, and
    the CPU and wall time of the end (final fit, review, write, verify)."""

    from rich.console import Console

    from sinsbench.console import ConsoleUI, site_text
    from sinsbench.drivers.uart import UartLink
    from sinsbench.files.device_profile import load_profile
    from sinsbench.files.write_journal import journal_dir
    from sinsbench.session.runner import Session, SessionConfig

    virtual_writes = journal_dir(virtual=True)  # a simulated block (serial 1) never writes into a real one's journal
    from sinsbench.sim.uart_server import IN_PROCESS_REPLY_TIMEOUT_S

    scenario = "quiet-1khz"
    site = load_scenario(scenario).spec.site
    root = Path(__file__).resolve().parent.parent
    proc = subprocess.Popen(
        [sys.executable, "-m", "bench.speed", "--serve-block", scenario],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=root,
    )
    assert proc.stdin is not None and proc.stdout is not None
    pipe_in, pipe_out = proc.stdin, proc.stdout

    def pace(speed: str) -> None:
        pipe_in.write(f"speed {speed}\n")
        pipe_in.flush()
        assert pipe_out.readline().strip() == "ok"

    marks: dict[str, tuple[int, float, float]] = {}  # name → (device samples, CPU s, wall s)
    threads: dict[str, dict[str, float]] = {}  # name → CPU s of each thread of this process
    try:
        url = pipe_out.readline().strip()
        stage_s = minutes * 60.0 / stages
        cfg = SessionConfig(
            align_seconds=60, stages=stages, stage_seconds=stage_s, mark_seconds=6.0, yes=True, run_to_end=True
        )
        link = UartLink(url, reply_timeout=IN_PROCESS_REPLY_TIMEOUT_S)  # the measure is the CPU, not the reply times
        link.open()
        session = Session(link, load_profile(), site, cfg, journal_dir=virtual_writes)
        term = Console(file=open(os.devnull, "w"), force_terminal=True, width=120, height=50, color_system="truecolor")
        ui = ConsoleUI(term, site_text(site))
        n_stage = cfg.countdown.stage_samples(0.001)
        done = threading.Event()

        def watch() -> None:
            # the countdown's position as the view has it, 20 times a second (wall)
            state = "first"
            while not done.wait(0.05):
                v = session.view
                pos = v.phase_done
                now = (pos, time.process_time(), time.perf_counter())
                per_thread = _thread_cpu()
                if v.phase == "stage 1" and state == "first" and "first0" not in marks:
                    marks["first0"], threads["first0"] = now, per_thread
                if v.phase == "stage 1" and state == "first" and pos >= 60_000:
                    marks["first1"], threads["first1"], state = now, per_thread, "fast"
                    pace("max")
                    marks["fast0"] = now
                if v.phase == f"stage {stages}" and state == "fast" and pos >= n_stage - lead_s * 1000:
                    marks["fast1"] = now
                    pace("1")
                    state = "last"
                last_stage = v.phase == f"stage {stages}"
                if last_stage and state == "last" and pos >= n_stage - 60_000 and "last0" not in marks:
                    marks["last0"], threads["last0"] = now, per_thread
                if state == "last" and (v.phase != f"stage {stages}" or pos >= n_stage) and "last1" not in marks:
                    marks["last1"], threads["last1"] = now, per_thread
                    state = "end"

        w = threading.Thread(target=watch, daemon=True)
        w.start()
        result = ui.run(session)
        end = (0, time.process_time(), time.perf_counter())
        done.set()
        w.join()
        link.close()
    finally:
        pipe_in.close()
        proc.wait(30)
    missing = [k for k in ("first0", "first1", "fast0", "fast1", "last0", "last1") if k not in marks]
    assert not missing, (missing, result.status, result.message)

    def per(a: str, b: str) -> tuple[float, float]:
        (n0, c0, w0), (n1, c1, w1) = marks[a], marks[b]
        if a == "fast0":  # from the first minute of stage 1 to the fast part's end in the last stage
            n1 += (stages - 1) * n_stage
        dev = (n1 - n0) / 1000.0
        return (c1 - c0) / dev, (w1 - w0) / dev

    def by_thread(a: str, b: str) -> dict[str, float]:
        dev = (marks[b][0] - marks[a][0]) / 1000.0
        return {k: (threads[b][k] - threads[a].get(k, 0.0)) / dev for k in threads[b]}

    first, first_wall = per("first0", "first1")
    last, last_wall = per("last0", "last1")
    _, fast_wall = per("fast0", "fast1")
    return {
        "first": first,
        "first_wall": first_wall,
        "last": last,
        "last_wall": last_wall,
        "fast_speedup": 1.0 / fast_wall,
        "end_cpu_s": end[1] - marks["last1"][1],
        "end_wall_s": end[2] - marks["last1"][2],
        "minutes": minutes,
        "status": result.status,  # type: ignore[dict-item]
        "lost": float(result.link.lost),
        **{f"first {k}": v for k, v in by_thread("first0", "first1").items()},
        **{f"last {k}": v for k, v in by_thread("last0", "last1").items()},
    }


def _thread_cpu() -> dict[str, float]:
    """CPU seconds of each live thread of this process by role: ``session`` (the main thread),
    ``link`` (the UART driver's reader), ``console`` (rich's refresh), ``bench`` (the rest: the
    benchmark's own watcher)."""
    from rich.live import _RefreshThread

    out = {"session": 0.0, "link": 0.0, "console": 0.0, "bench": 0.0}
    for t in threading.enumerate():
        if t.ident is None:
            continue
        try:
            cpu = time.clock_gettime(time.pthread_getcpuclockid(t.ident))
        except OSError:  # the thread ended meanwhile
            continue
        if t is threading.main_thread():
            role = "session"
        elif t.name.startswith("sins-r1-uart"):
            role = "link"
        elif isinstance(t, _RefreshThread):
            role = "console"
        else:
            role = "bench"
        out[role] += cpu
    return out


def replay_time() -> tuple[float, int]:
    from sinsbench.cli import main
    from sinsbench.session.replay import replay

    folder = Path(tempfile.mkdtemp()) / "rec"
    with open(os.devnull, "w") as devnull:
        stdout, sys.stdout = sys.stdout, devnull
        try:
            rc = main(
                ["demo", "--link", "uart", "--scenario", "quiet-1khz", "--yes", "--json", "--record", str(folder)]
            )
        finally:
            sys.stdout = stdout
    assert rc == 0
    t = time.process_time()
    r = replay(folder)
    dt = time.process_time() - t
    assert r.identical
    return dt, r.samples


def can_rows(demo_only: bool = False) -> list[list[str]]:
    """The CAN goals, each as a ratio to its baseline measured in the same run (``demo_only``: the
    demo's CPU and python-can's floor alone)."""
    d = demo_cpu()
    floor = can_floor()
    rows = [
        [
            "sinsbench demo --yes, CANopen: the whole process (host and virtual block; CPU)",
            f"{d['can']:.2f} s",
            f"--link uart: {d['uart']:.2f} s",
            f"{d['ratio']:.2f} ×",
            "≤ 1.3 ×",
        ],
        [
            "the same demo, the host's threads alone (session, link reader and Notifier, capture, console)",
            f"{d['can_host']:.2f} s",
            f"--link uart, the host's: {d['uart_host']:.2f} s",
            f"{d['host_ratio']:.2f} ×",
            "",
        ],
        [
            "the same demo, the virtual block's threads (a real bench's block does this work)",
            f"{d['can_block']:.2f} s",
            f"--link uart, the block's: {d['uart_block']:.2f} s",
            f"{d['can_block'] / d['uart_block']:.2f} ×",
            "",
        ],
        [
            "python-can alone: the demo's 211 k frames sent (one Message re-addressed) and received "
            "through a Notifier over a virtual bus (CPU: send + receive)",
            f"{floor['total']:.2f} s ({floor['send']:.2f} + {floor['receive']:.2f})",
            f"the UART demo: {d['uart']:.2f} s; its host: {d['uart_host']:.2f} s",
            f"{(d['uart'] + floor['total']) / d['uart']:.2f} × the process, "
            f"{(d['uart_host'] + floor['receive']) / d['uart_host']:.2f} × the host "
            "(the UART demo plus this: the least a CAN demo can cost)",
            "",
        ],
        [
            "what the CAN demo costs above that: CANopen less UART less python-can alone (the UART "
            "path's own work, its pty and CRC, is not in the CAN demo: this may be below 0)",
            f"{d['can'] - d['uart'] - floor['total']:+.2f} s the process, "
            f"{d['can_host'] - d['uart_host'] - floor['receive']:+.2f} s the host",
            "",
            "",
            "",
        ],
        [
            "sinsbench demo --yes, CANopen (wall; a figure only on an idle machine)",
            f"{d['can_wall']:.1f} s",
            f"--link uart: {d['uart_wall']:.1f} s; load average {d['load']:.1f} on {os.cpu_count()} cores",
            f"{d['can_wall'] / d['uart_wall']:.2f} ×",
            "≤ 15 s idle",
        ],
    ]
    if demo_only:
        return rows
    c = can_decode()
    r = can_replay()
    f = can_fuzz_figures()
    return [
        *rows,
        [
            "replay of the demo's CAN record (quiet, 200 Hz, capture.log; CPU)",
            f"{r['canopen']:.2f} s ({r['canopen_samples']:.0f} samples)",
            f"UART record: {r['uart']:.2f} s",
            f"{r['ratio']:.2f} ×",
            "≤ 1.5 s",
        ],
        [
            "TPDO assembly (CPU, batches of 4000 frames)",
            f"{c['rate']:,.0f} samples/s",
            f"plain numpy decode: {c['baseline']:,.0f} samples/s",
            f"{c['ratio']:.2f} ×",
            "≥ 0.8 ×",
        ],
        [
            "TPDO fuzz: 1 % of frames repeated, 1 % moved 1–3 frames",
            f"{f['mixed']:.0f} mixed of {f['delivered']:,.0f} delivered",
            f"{f['frames']:,.0f} frames, {f['sent']:,.0f} samples sent",
            "",
            "0 mixed in ≥ 2 M frames",
        ],
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--live-seconds", type=float, default=30.0)
    ap.add_argument("--long-minutes", type=float, default=60.0, help="the long countdown's length, min")
    ap.add_argument(
        "--live-minutes", type=float, default=60.0, help="the live session's countdown, min (3 stages; 0: not run)"
    )
    ap.add_argument("--only-live", action="store_true", help="only the live session's countdown")
    ap.add_argument("--can", action="store_true", help="only the CAN figures (demo, replay, assembly, fuzz)")
    ap.add_argument("--can-demo", action="store_true", help="only the CAN demo's CPU by thread and python-can's floor")
    ap.add_argument("--serve-block", metavar="SCENARIO", help=argparse.SUPPRESS)  # live_countdown's block process
    args = ap.parse_args(argv)
    if args.serve_block:
        return serve_block(args.serve_block)
    if args.only_live:
        print(f"machine: {machine()}\n")
        lc = live_countdown(args.live_minutes)
        print(table(["what", "measured"], [[k, f"{v:.4g}" if isinstance(v, float) else str(v)] for k, v in lc.items()]))
        return 0
    print(f"machine: {machine()}\n")
    if args.can or args.can_demo:
        print(table(["what", "measured", "against", "ratio", "goal"], can_rows(demo_only=args.can_demo)))
        return 0
    u = uart_decode()
    c = can_decode()
    est = estimators()
    long = long_countdown(args.long_minutes)
    long_all = long_countdown(args.long_minutes, runner_work=True)
    cpu, live = live_session(args.live_seconds)
    rt, rn = replay_time()
    rows = [
        [
            "UART decoding (CPU)",
            f"{u['rate']:,.0f} frames/s",
            f"plain numpy decode {u['baseline']:,.0f} frames/s; line {UART_FRAMES_PER_S:,.0f} frames/s",
            f"{u['ratio']:.2f} × numpy, {u['rate'] / UART_FRAMES_PER_S:.0f} × line",
            "",
        ],
        [
            "CANopen sample assembly (CPU, batches of 4000 frames)",
            f"{c['rate']:,.0f} samples/s",
            f"plain numpy decode {c['baseline']:,.0f} samples/s; bus {CAN_SAMPLES_PER_S:,.0f} samples/s",
            f"{c['ratio']:.2f} × numpy, {c['rate'] / CAN_SAMPLES_PER_S:.0f} × bus",
            "≥ 0.8 × numpy",
        ],
        ["paper estimator", f"{est['paper']:,.0f} samples/s", "1,000 samples/s", f"{est['paper'] / 1000:.0f}×", ""],
        ["batch estimator", f"{est['batch']:,.0f} samples/s", "1,000 samples/s", f"{est['batch'] / 1000:.0f}×", ""],
        [
            "live 1000 Hz session (host, UART)",
            f"{100 * cpu:.1f} % of one core",
            f"{live['wall_s']:.0f} s, {live['samples']} samples, {live['status']}",
            "",
            "< 15 %",
        ],
        ["replay of a 4-minute 1000 Hz record (CPU)", f"{rt:.2f} s", f"{rn} samples", "", "< 1 s"],
        [
            f"batch estimator in a {long['minutes']:.0f}-minute 1000 Hz countdown (one stage, previews every 6 s)",
            f"{100 * long['last']:.1f} % of one core in its last minute",
            f"{100 * long['first']:.1f} % in its first",
            "",
            "< 10 % with the session",
        ],
        [
            "the same with the runner's per-batch work (motion and noise monitors, compensation)",
            f"{100 * long_all['last']:.1f} % of one core in its last minute",
            f"{100 * long_all['first']:.1f} % in its first",
            "",
            "< 10 % with the session",
        ],
    ]
    if args.live_minutes > 0:
        lc = live_countdown(args.live_minutes)
        rows.append(
            [
                f"live session of a {lc['minutes']:.0f}-minute 1000 Hz countdown, end to end (host: session, "
                "UART driver, console)",
                f"{100 * lc['last']:.1f} % of one core in its last minute",
                f"{100 * lc['first']:.1f} % in its first; session {100 * lc['last session']:.1f} %, driver "
                f"{100 * lc['last link']:.1f} %, console {100 * lc['last console']:.1f} %; {lc['status']}",
                "",
                "< 10 % at the end",
            ]
        )
    print(table(["what", "measured", "against", "margin", "target"], rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
