"""``sinsbench monitor``: a live decoded view of the block, for the bench engineer who wants to look
before running a session, on either link.

Once: the identity (and whether it is the profile's device), the state, 0x2300. Then, every
``--interval`` seconds: the sample rate measured, the last sequence number and block time, the
mean specific force and angular rate of the interval in SI and in mg / °/h (and |f| against
gravity), the status bits by name, link health (lost samples, bad frames), and on CAN the NMT
state, the heartbeat, EMCY, the TPDO frames per second and the bus load measured (each frame's
exact stuffed length, :func:`~sinsbench.protocol.bus_budget.stuffed_frame_bits`) beside what the
stream needs at worst (the budget a countdown checks). A live table on a terminal; one plain
line per interval when stdout is not one (a pipe, a log file, a script with ``--seconds``).

The block is started streaming if it was not (NMT start / 0x2001 = 1) and put back as it was at
the end. Nothing else is written.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sinsbench.commands.common import add_link_options, number, open_link, profile_from_args, stream_budget
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.errors import EXIT_OK

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from sinsbench.session.bus_meter import FrameMeter


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("monitor", help="a live decoded view of the block: identity, state, samples, status, bus load")
    add_link_options(p)
    p.add_argument("--seconds", type=number(0.0, 1e7, "s"), help="stop after this many seconds (default: Ctrl-C)")
    p.add_argument(
        "--interval", type=number(0.05, 60.0, "s"), default=0.5, help="refresh interval, s (default 0.5)"
    )
    p.set_defaults(run=run)


@dataclass
class Interval:
    """What one refresh shows (SI; the view converts for people). ``t_s``, ``total_samples``,
    ``lost`` and ``bad_frames`` count since the monitor started; ``samples``, ``lost_new`` and the
    means are this interval's (``interval_s`` long)."""

    t_s: float
    samples: int
    rate_hz: float  # samples per second of the block's time
    seq: int | None
    block_time_s: float | None
    f_b: list[float] | None  # m/s², the interval's mean
    w_b: list[float] | None  # rad/s
    status: int | None
    status_names: list[str]
    lost: int
    bad_frames: int
    nmt: str | None = None
    heartbeat: str | None = None
    emcy: str | None = None
    frames_per_s: float | None = None
    load: float | None = None  # measured share of the bit rate
    interval_s: float = 0.0
    total_samples: int = 0
    lost_new: int = 0  # lost in this interval


def _interval(
    t_s: float, dt_s: float, batches: list[Any], ident: Any, link: Any, meter: FrameMeter | None, bitrate: int | None,
    lost_before: int = 0,
) -> Interval:  # fmt: skip
    import numpy as np

    from sinsbench.commands.status import status_bits
    from sinsbench.protocol.bus_budget import stuffed_frame_bits
    from sinsbench.protocol.samples import SampleBatch

    b = SampleBatch.concat(batches) if batches else SampleBatch.empty()
    n = len(b)
    tick = 1.0 / ident.rate_hz
    span_us = int(np.sum(np.mod(np.diff(b.time_us.astype(np.int64)), 1 << 32))) if n > 1 else 0
    iv = Interval(
        t_s,
        n,
        (n - 1) / (span_us * 1e-6) if span_us else 0.0,  # on the block's clock: what it sends, not when it came
        int(b.seq[-1]) if n else None,
        float(b.time_us[-1]) * 1e-6 if n else None,
        [float(x) for x in b.dv.mean(axis=0) * ident.dv_lsb / tick] if n else None,
        [float(x) for x in b.dth.mean(axis=0) * ident.dth_lsb / tick] if n else None,
        int(np.bitwise_or.reduce(b.status)) if n else None,
        status_bits(int(np.bitwise_or.reduce(b.status))) if n else [],
        int(link.stats.lost),
        int(link.stats.bad_frames),
        interval_s=dt_s,
        total_samples=int(link.stats.samples),
        lost_new=max(int(link.stats.lost) - lost_before, 0),
    )
    if meter is not None:
        iv.nmt = link.nmt_state()
        lost = int(link.stats.heartbeat_lost)
        iv.heartbeat = "ok" if lost == 0 else f"LOST {lost}×"
        emcy = list(link.stats.emcy)
        iv.emcy = "none" if not emcy else f"{len(emcy)}, last 0x{emcy[-1][0]:04X}"
        counts, last, _dt = meter.take()
        frames = sum(counts.values())
        iv.frames_per_s = frames / dt_s if dt_s > 0 else 0.0
        if bitrate and dt_s > 0:
            bits = sum(c * stuffed_frame_bits(i, last[i]) for i, c in counts.items() if i in last and i <= 0x7FF)
            iv.load = bits / dt_s / bitrate
    return iv


def _vec(x: list[float] | None, scale: float, fmt: str) -> str:
    return "—" if x is None else "[" + ", ".join(format(v / scale, fmt) for v in x) + "]"


def plain_line(iv: Interval) -> str:
    """One line per interval (no terminal)."""
    import math

    parts = [
        f"t={iv.t_s:7.2f}s since start, {iv.total_samples} samples",
        f"this {iv.interval_s:.2f} s: {iv.samples} samples",
        f"{iv.rate_hz:7.1f} Hz",
        f"seq {iv.seq if iv.seq is not None else '—'}",
    ]
    if iv.f_b is not None and iv.w_b is not None:
        parts.append(f"f_b {_vec(iv.f_b, 1.0, '+.5f')} m/s² = {_vec(iv.f_b, MG, '+.2f')} mg")
        parts.append(f"|f| {math.sqrt(sum(v * v for v in iv.f_b)):.5f} m/s²")
        parts.append(f"w_b {_vec(iv.w_b, 1.0, '+.3e')} rad/s = {_vec(iv.w_b, DEG_PER_H, '+.3f')} °/h")
    parts.append("status " + (", ".join(iv.status_names) or "all clear" if iv.status is not None else "—"))
    lost = f"LOST {iv.lost} (+{iv.lost_new} this interval)" if iv.lost else "lost 0"
    parts.append(f"{lost} bad {iv.bad_frames} (since start)")
    if iv.nmt is not None or iv.heartbeat is not None:
        parts.append(f"NMT {iv.nmt} heartbeat {iv.heartbeat} EMCY {iv.emcy}")
    if iv.frames_per_s is not None:
        load = f", load {iv.load:.1%}" if iv.load is not None else ""
        parts.append(f"{iv.frames_per_s:.0f} frames/s{load}")
    return " | ".join(parts)


def table(iv: Interval, title: str) -> Table:
    """The live table (terminal)."""
    import math

    from rich.markup import escape
    from rich.table import Table

    t = Table(title=title, show_header=False)
    t.add_column(justify="right")
    t.add_column()
    t.add_row("since start", f"{iv.t_s:.1f} s, {iv.total_samples} samples")
    t.add_row("this interval", f"{iv.interval_s:.2f} s: {iv.samples} samples, {iv.rate_hz:.1f} Hz (block clock)")
    bt = f"{iv.block_time_s:.3f} s" if iv.block_time_s is not None else "—"
    t.add_row("last sample", f"sequence {iv.seq if iv.seq is not None else '—'}, block time {bt}")
    if iv.f_b is not None and iv.w_b is not None:
        t.add_row("specific force", f"{_vec(iv.f_b, 1.0, '+.5f')} m/s²   {_vec(iv.f_b, MG, '+.2f')} mg")
        t.add_row("|f|", f"{math.sqrt(sum(v * v for v in iv.f_b)):.5f} m/s²")
        t.add_row("angular rate", f"{_vec(iv.w_b, 1.0, '+.3e')} rad/s   {_vec(iv.w_b, DEG_PER_H, '+.3f')} °/h")
    if iv.status is not None:
        bad = [n for n in iv.status_names if not n.startswith("pre-launch")]
        names = ", ".join(iv.status_names) or "all clear"
        t.add_row("status", f"0x{iv.status:04X}: " + (f"[red]{escape(names)}[/]" if bad else escape(names)))
    lost = f"[bold white on red]lost {iv.lost}[/] (+{iv.lost_new} this interval)" if iv.lost else "lost 0"
    frames = f"[bold red]bad frames {iv.bad_frames}[/]" if iv.bad_frames else "bad frames 0"
    t.add_row("link (since start)", f"{lost}, {frames}")
    if iv.nmt is not None or iv.heartbeat is not None:
        hb = iv.heartbeat if iv.heartbeat == "ok" else f"[red]{iv.heartbeat}[/]"
        t.add_row("CANopen", f"NMT {iv.nmt}, heartbeat {hb}, EMCY {iv.emcy}")
    if iv.frames_per_s is not None:
        load = f", bus load {iv.load:.1%} measured" if iv.load is not None else ""
        t.add_row("bus", f"{iv.frames_per_s:.0f} frames/s{load}")
    return t


def run(args: argparse.Namespace, out: Console) -> int:
    from rich.markup import escape

    from sinsbench.commands.status import link_text, read_status, revision_text

    profile = profile_from_args(args)
    link, info = open_link(args, profile)
    meter: FrameMeter | None = None
    started = False
    try:
        s = read_status(link, profile)
        ident = link.identity()
        i = s["identity"]
        match = "matches" if s["profile_matches"] else f"does NOT match the profile: {s['profile_mismatch']}"
        head = (
            f"{i['name']} serial {i['serial']} ({match}) on {link_text(info)}: vendor 0x{i['vendor_id']:08X}, "
            f"product 0x{i['product_code']:08X}, revision {revision_text(i['revision'])}; {i['rate_hz']} Hz; "
            f"state {s['state']['nmt'] or 'unknown'}; "
            f"0x2300 {'applied' if s['corrections']['applied'] else 'not applied'}"
        )
        if info["kind"] == "canopen":
            need = stream_budget(link, info["bitrate"])
            head += f"; the stream needs {need.describe()}"
            from sinsbench.session.bus_meter import FrameMeter  # numpy: only once a link is open

            meter = FrameMeter()
            link.watch_frames(meter)
        out.print(escape(head), soft_wrap=True)
        if not s["state"]["streaming"]:
            link.start_stream()
            started = True
        elif link.has_pdo_mapping and not link.layout:
            link.read_layout()
        _loop(args, out, link, ident, meter, info.get("bitrate"), f"SINS-R1 serial {i['serial']}")
    except KeyboardInterrupt:
        pass
    finally:
        try:
            if started:
                link.stop_stream()
        finally:
            if meter is not None:
                link.unwatch_frames(meter)
            link.close()
    return EXIT_OK


def _loop(
    args: argparse.Namespace, out: Console, link: Any, ident: Any, meter: FrameMeter | None, bitrate: int | None,
    title: str,
) -> None:  # fmt: skip
    t0 = time.monotonic()
    end = None if args.seconds is None else t0 + args.seconds
    live = None
    if out.is_terminal:
        from rich.live import Live

        live = Live(console=out, auto_refresh=False)
        live.start()
    try:
        mark, lost_before = t0, int(link.stats.lost)
        while end is None or time.monotonic() < end:
            batches = []
            stop = mark + args.interval if end is None else min(mark + args.interval, end)
            while (now := time.monotonic()) < stop:
                b = link.read_samples(min(0.1, max(stop - now, 0.001)))
                if len(b):
                    batches.append(b)
            now = time.monotonic()
            if meter is not None and not batches:
                link.heartbeat_ok()  # no stream: the host clock decides
            iv = _interval(now - t0, now - mark, batches, ident, link, meter, bitrate, lost_before)
            mark, lost_before = now, iv.lost
            if live is not None:
                live.update(table(iv, title), refresh=True)
            else:
                print(plain_line(iv), flush=True)
    finally:
        if live is not None:
            live.stop()
