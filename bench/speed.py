"""Speed benchmark: decoding, estimating, a live 1000 Hz session, a replay — each against the
fastest the SINS-R1 links carry (UART 921600 baud at 1000 Hz; CANopen 1 Mbit/s).

    python -m bench.speed [--live-seconds 30] [--long-minutes 60]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sinsbench.estimators.batch import estimate_batch
from sinsbench.estimators.paper import estimate_paper
from sinsbench.protocol.pdo import PdoAssembler, PdoLayout
from sinsbench.protocol.samples import SampleBatch
from sinsbench.protocol.uart_framing import IMU_FRAME, FrameParser, encode_imu
from sinsbench.sim.physics import simulate
from sinsbench.sim.scenarios import load_scenario

from .common import machine, table

UART_FRAMES_PER_S = 921600 / 10 / IMU_FRAME  # 8N1: 10 bits a byte
CAN_SAMPLES_PER_S = 1_000_000 / (4 * 111)  # four 8-byte standard frames a sample, no stuffing
LAYOUT = [
    PdoLayout.from_mapping(0x1A0, [0x20100120, 0x20100220], 0x2010),
    PdoLayout.from_mapping(0x2A0, [0x20100320, 0x20100420], 0x2010),
    PdoLayout.from_mapping(0x3A0, [0x20100520, 0x20100620], 0x2010),
    PdoLayout.from_mapping(0x4A0, [0x20100710, 0x20100810, 0x20100920], 0x2010),
]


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


def uart_decode(n: int = 200_000) -> float:
    data = encode_imu(_batch(n))
    p = FrameParser()
    t = time.perf_counter()
    for k in range(0, len(data), 4096):
        p.feed(data[k : k + 4096])
    dt = time.perf_counter() - t
    assert p.stats.imu_frames == n
    return n / dt


def can_decode(n: int = 100_000) -> float:
    import struct

    b = _batch(n)
    frames = []
    for k in range(n):
        frames += [
            (0x1A0, struct.pack("<ii", *b.dv[k, :2])),
            (0x2A0, struct.pack("<ii", b.dv[k, 2], b.dth[k, 0])),
            (0x3A0, struct.pack("<ii", *b.dth[k, 1:])),
            (0x4A0, struct.pack("<HHI", b.seq[k], 0, b.time_us[k])),
        ]
    asm = PdoAssembler(LAYOUT)
    t = time.perf_counter()
    got = sum(1 for cid, d in frames if asm.feed(cid, d) is not None)
    dt = time.perf_counter() - t
    assert got == n
    return n / dt


def estimators() -> dict[str, float]:
    sc = load_scenario("quiet-1khz")
    rec = simulate(sc.spec, 240.0, 1)
    out = {}
    for name, fn in (("paper", estimate_paper), ("batch", estimate_batch)):
        t = time.perf_counter()
        fn(rec.dv_raw, rec.dth_raw, rec.dt, sc.spec.lab, sc.spec.site)
        out[name] = rec.n / (time.perf_counter() - t)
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
    from drivers.uart import UartLink
    from sinsbench.files.device_profile import load_profile
    from sinsbench.session.runner import Session, SessionConfig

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
        result = Session(link, load_profile(), load_scenario("quiet-1khz").spec.site, cfg).run()
        r1, w1 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        link.close()
    finally:
        proc.terminate()
        proc.wait(10)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return cpu / (w1 - w0), {"status": result.status, "wall_s": w1 - w0, "samples": result.link.samples}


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
    t = time.perf_counter()
    r = replay(folder)
    dt = time.perf_counter() - t
    assert r.identical
    return dt, r.samples


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--live-seconds", type=float, default=30.0)
    ap.add_argument("--long-minutes", type=float, default=60.0, help="the long countdown's length, min")
    args = ap.parse_args(argv)
    print(f"machine: {machine()}\n")
    u = uart_decode()
    c = can_decode()
    est = estimators()
    long = long_countdown(args.long_minutes)
    long_all = long_countdown(args.long_minutes, runner_work=True)
    cpu, live = live_session(args.live_seconds)
    rt, rn = replay_time()
    rows = [
        [
            "UART decoding",
            f"{u:,.0f} frames/s",
            f"{UART_FRAMES_PER_S:,.0f} frames/s (921600 baud)",
            f"{u / UART_FRAMES_PER_S:.0f}×",
            "≥ 20×",
        ],
        [
            "CANopen sample assembly",
            f"{c:,.0f} samples/s",
            f"{CAN_SAMPLES_PER_S:,.0f} samples/s (1 Mbit/s)",
            f"{c / CAN_SAMPLES_PER_S:.0f}×",
            "≥ 20×",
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
        ["replay of a 4-minute 1000 Hz record", f"{rt:.2f} s", f"{rn} samples", "", "< 1 s"],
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
    print(table(["what", "measured", "against", "margin", "target"], rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
