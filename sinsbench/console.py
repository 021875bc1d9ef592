"""The operator console (rich): a live view of the session, refreshed a few times a second
(rich's own refresh thread reads :class:`~sinsbench.session.view.LiveView`; nothing is drawn per
sample), and an unmistakable GO / NO-GO at the end; without a terminal (a pipe, a log, a CI job)
a plain line per phase, stage and turn as it happens (:func:`event_line`), then the same final
screen. :func:`render` is pure, so every phase can be rendered into a ``Console(file=...)`` and
checked."""

from __future__ import annotations

import math
import os
import select
import sys
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from rich.cells import cell_len
from rich.console import Console, ConsoleOptions, Group, RenderableType, RenderResult
from rich.live import Live
from rich.measure import Measurement
from rich.panel import Panel
from rich.progress_bar import ProgressBar
from rich.segment import Segment
from rich.table import Table
from rich.text import Text

from sinsbench.core.attitude import axis_name
from sinsbench.core.site import Site
from sinsbench.core.units import DEG, DEG_PER_H, MG
from sinsbench.protocol.samples import STATUS_NAMES
from sinsbench.session.outcomes import SessionAborted
from sinsbench.session.result import SessionResult
from sinsbench.session.review import Review, direction_text, sigma_text
from sinsbench.session.runner import Session
from sinsbench.session.view import DEAD_LINK_S, ConfirmState, LiveView, stamp_text

_FINAL = {
    "written": ("WRITTEN", "bold white on green"),
    "no-go": ("NO-GO", "bold white on red"),
    "aborted": ("ABORTED", "bold black on yellow"),
    "link-error": ("LINK ERROR", "bold white on red"),
    "unverified": ("UNVERIFIED", "bold white on red"),
}


UNPACED_FACTOR = 1.5
"""Frames on a virtual bus this much faster than a paced block sends them: the virtual block is
unpaced, and the bus load measured is the host's speed, not a real bus's."""


def _status_text(word: int) -> str:
    names = [name for bit, name in STATUS_NAMES.items() if word & bit]
    return ", ".join(names) if names else "all clear"


def site_text(site: Site) -> str:
    """The header's site line: latitude, height, the gravity used and its source (the vertical
    accelerometer correction absorbs any error of it) and where the azimuth comes from."""
    ref = axis_name(site.reference_axis_b) if site.reference_axis_given else "the pose's most horizontal body axis"
    if site.azimuth_rad is None:
        az = f"azimuth: gyrocompass (of {ref}; the east gyro is not observable)"
    else:
        az = f"azimuth: surveyed {site.azimuth_rad / DEG:.3f}° (of {ref})"
    return (
        f"site: latitude {site.latitude_rad / DEG:.4f}°, height {site.height_m:.0f} m, "
        f"gravity used {site.g:.5f} m/s² ({site.gravity_source}; its error goes into the vertical f_b), {az}"
    )


def _human(name: str, x: float) -> str:
    """mg or °/h to 4 decimals; an exact 0 as ``0``, a value too small for 4 decimals in full."""
    unit, scale = ("mg", MG) if name.startswith("f") else ("°/h", DEG_PER_H)
    return f"{_num(x / scale)} {unit}"


def _si(name: str, x: float) -> str:
    unit = "m/s²" if name.startswith("f") else "rad/s"
    return f"0 {unit}" if x == 0.0 else f"{x:+.4e} {unit}"


def gravity_note(site: Site) -> str:
    """Where the confirmation says what the vertical accelerometer correction holds beside the bias."""
    return (
        f"gravity used {site.g:.5f} m/s² ({site.gravity_source}): the vertical accelerometer correction "
        "absorbs any error of it, as if it were a bias"
    )


def render_confirm(c: ConfirmState, now: float | None = None, gravity: str = "") -> RenderableType:
    """The confirmation: what will be written (mg or °/h beside SI; an exact 0 printed as 0),
    what 0x2300 holds now (its stamp in ISO UTC) and whether it is applied, the gravity the
    vertical correction absorbs the error of (``gravity``, :func:`gravity_note`), the prompt with
    a visible ``[y/N]`` and its time left, then the answer."""
    t = Table(title="about to write to 0x2300 (volatile pre-launch corrections)", expand=False)
    for col in ("term", "to write", "to write (SI)", "0x2300 now", "observable"):
        t.add_column(col, justify="right")
    prev = c.previous[0] if c.previous is not None else None
    for i, it in enumerate(c.items):
        now_v = "?" if prev is None else _human(it.name, float((prev.f_b if i < 3 else prev.g_b)[i % 3]))
        t.add_row(
            it.name,
            _human(it.name, it.written),
            _si(it.name, it.written),
            now_v,
            "yes"
            if it.observable
            else Text("no (writes 0)" if it.written == 0 else "no (≈ 0)", style="yellow"),
        )
    if c.previous is None:
        held = Text("0x2300 was not read: what the block applies now is unknown", style="yellow")
    else:
        _, stamp, apply = c.previous
        held = Text(
            f"0x2300 now: stamp {stamp_text(stamp)}, "
            + ("APPLIED (sub 8 = 1): an earlier session's corrections" if apply else "not applied (sub 8 = 0)")
            + "; after the write: applied (sub 8 = 1), verified by reading back"
        )
    parts: list[RenderableType] = [t]
    if gravity:
        parts.append(Text(gravity, style="dim"))
    if c.scale:
        st = Table(
            title="and to 0x2100 subs 1–6 (accelerometer S±, in RAM: not stored; a power-up brings back the lab's)",
            expand=False,
        )
        for col in ("term", "now", "to write", "change", "1σ", "observed"):
            st.add_column(col, justify="right")
        for r in c.scale:
            st.add_row(
                r["name"],
                f"{r['previous']:.9f}",
                f"{r['new']:.9f}",
                f"{r['change_ppm']:+.1f} ppm",
                f"{r['sigma_ppm']:.1f} ppm",
                "yes" if r["observable"] else Text("no (kept)", style="yellow"),
            )
        st.caption = "f_b above is the bias alone: the scale errors are corrected by the S±, not folded into f_b"
        parts.append(st)
    if c.answer is None:
        prompt = Text.assemble(
            ("Write these corrections to the block? ", "bold"),
            ("[y/N] ", "bold"),
            (c.typed + "_", "bold cyan"),
            (f"   ({c.seconds_left(now):.0f} s left; no answer in {c.timeout_s:g} s writes nothing)", "dim"),
        )
    else:
        said = {
            "yes": ("answer: yes — writing", "bold green"),
            "no": ("answer: no — nothing written", "bold yellow"),
            "timeout": (f"no answer within {c.timeout_s:g} s — nothing written", "bold yellow"),
            "interrupted": ("interrupted — nothing written", "bold yellow"),
            "no-terminal": ("no terminal — nothing written", "bold yellow"),
        }.get(c.answer, (c.answer, "bold"))
        prompt = Text.assemble(("Write these corrections to the block? [y/N] ", "bold"), said)
    return Panel(Group(*parts, held, prompt), title="confirm", border_style="cyan")


class _Drawn:
    """A renderable that rich lays out once and shows again, line for line, while its content
    (``key``) and width are the same. The corrections table changes at a preview (every 6 s of
    device time) while the screen is refreshed four times a second, and its layout is most of a
    refresh's cost (7 of 10 ms of CPU): drawn again only when it changed, the console costs a
    third of what it did. One table is kept (the last one drawn)."""

    _last: tuple[Any, list[list[Segment]]] | None = None

    def __init__(self, key: Any, make: Any) -> None:
        self.key, self.make = key, make

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        key = (self.key, options.max_width, options.min_width, options.legacy_windows, console.color_system)
        last = _Drawn._last
        if last is None or last[0] != key:
            last = (key, console.render_lines(self.make(console, options), options, pad=False, new_lines=False))
            _Drawn._last = last
        new_line = Segment.line()
        for line in last[1]:
            yield from line
            yield new_line

    def __rich_measure__(self, console: Console, options: ConsoleOptions) -> Measurement:
        return Measurement.get(console, options, self.make(console, options))


def _cell_key(cell: Text | str) -> tuple[str, str]:
    return (cell.plain, str(cell.style)) if isinstance(cell, Text) else (cell, "")


def _corrections_table(v: LiveView, verdict: Review | None) -> _Drawn:
    """Each correction's running estimate, 1σ and observability; after the review, the final
    estimate and 1σ (the review's, as the result reports them), the written
    vector (``P_b · value``, method.md §6) and, below, the directions the pose observes. Laid out
    again only when a cell changed (:class:`_Drawn`)."""
    title = "running estimate (cumulative)" if verdict is None else "estimate and what is to be written"
    predicted = v.history_predicted  # the block's own trend from the fleet history (sinsbench/history)
    cols = ("term", "estimate", "1σ", "observable") + (() if verdict is None else ("to write",))
    cols += ("this block's trend",) if predicted else ()
    rows: list[list[Text | str]] = []
    caption: str | None = None
    written = {it.name: it.written for it in verdict.items} if verdict is not None else {}
    final = {it.name: it for it in verdict.items} if verdict is not None else {}  # the final fit, not a preview
    share: dict[str, np.ndarray] = {}
    if verdict is not None:
        for kind in ("f_b", "g_b"):
            D = np.array([d.direction_b for d in verdict.directions if d.kind == kind]).reshape(-1, 3)
            share[kind] = np.sum(D**2, axis=0)  # diag(P_b): how much of each body axis is observed
    for kind, unit, scale in (("f_b", "mg", MG), ("g_b", "°/h", DEG_PER_H)):
        vals = None if v.running is None else (v.running.f_b if kind == "f_b" else v.running.g_b)
        sig = v.f_sigma if kind == "f_b" else v.g_sigma
        obs = v.f_observable if kind == "f_b" else v.g_observable
        for i, ax in enumerate("XYZ"):
            name = f"{kind} {ax}"
            if kind in share:
                w = float(share[kind][i])
                nothing = "no (writes 0)" if written[f"{kind} {ax}"] == 0.0 else "no (≈ 0)"
                seen: Text | str = (
                    "yes" if w > 0.97 else Text(nothing, style="yellow") if w < 1e-6 else f"{w:.0%} of it"
                )
            else:
                seen = "—" if obs is None else ("yes" if obs[i] else Text("no", style="yellow"))
            # the data say nothing of it: what is shown is the prior (after the review: no share of it observed)
            prior = float(share[kind][i]) < 1e-6 if kind in share else obs is not None and not obs[i]
            value_cell: Text | str = "—" if vals is None else f"{vals[i] / scale:+.4f} {unit}"
            sigma_cell: Text | str = "—" if sig is None or not np.isfinite(sig[i]) else f"{sig[i] / scale:.4f} {unit}"
            if name in final:  # after the review: the estimate that is reported, replayed and written
                it = final[name]
                value_cell = f"{it.value / scale:+.4f} {unit}"
                sigma_cell = f"{it.sigma / scale:.4f} {unit}" if np.isfinite(it.sigma) else "—"
            if prior and value_cell != "—":
                value_cell = Text(f"{value_cell} (prior)", style="dim")
            if prior and isinstance(sigma_cell, str) and sigma_cell != "—":
                sigma_cell = Text(f"{sigma_cell} (prior)", style="dim")
            row = [name, value_cell, sigma_cell, seen]
            if verdict is not None:
                row.append(_human(kind, float(written[name])))
            if predicted:
                p = predicted.get(name)
                row.append("—" if p is None else f"{p[0] / scale:+.4f} ± {p[1] / scale:.4f} {unit}")
            rows.append(row)
    if verdict is not None:
        lines = []
        for kind, scale, unit in (("f_b", MG, "mg"), ("g_b", DEG_PER_H, "°/h")):
            ds = [d for d in verdict.directions if d.kind == kind]
            if not ds:
                lines.append(f"{kind}: no direction observed (all written 0)")
            for d in ds:
                lines.append(
                    f"{kind} along {direction_text(d.direction_b)}: {d.value / scale:+.4f} {unit} "
                    f"± {sigma_text(kind, d.sigma)}"
                )
        caption = "observed, body axes:\n" + "\n".join(lines)

    # a cell's text on one line, and its longest word (header or cell): the widest and narrowest
    # a column can be without cutting a value
    texts = [[_cell_key(r[j])[0] for r in [*rows, cols]] for j in range(len(cols))]
    natural = [max(cell_len(t) for t in col) for col in texts]
    words = [max(cell_len(w) for t in col for w in t.split()) for col in texts]

    def table(keep: list[int], widths: list[int] | None) -> Table:
        est = Table(title=title, expand=False, caption=caption)
        for n, j in enumerate(keep):  # nothing is ever cut to an ellipsis: a word too wide folds
            est.add_column(cols[j], justify="right", overflow="fold", width=None if widths is None else widths[n])
        for row in rows:
            est.add_row(*(row[j] for j in keep))
        return est

    def make(console: Console, options: ConsoleOptions) -> Table:
        """Every column as wide as its cells where that fits; narrower, each column between its
        longest word and its longest cell (a cell wraps at its spaces, never inside a number),
        without the block's trend (an aside to the estimate) where even that does not fit; on a
        screen narrower than every word, rich's own layout with the words folded."""
        every = list(range(len(cols)))
        trimmed = [j for j in every if cols[j] != "this block's trend"]
        for keep in (every, trimmed) if trimmed != every else (every,):
            borders = 3 * len(keep) + 1  # a cell's padding (1 each side) and the rules between and beside
            if sum(natural[j] for j in keep) + borders <= options.max_width:
                return table(keep, None)
            room = options.max_width - borders - sum(words[j] for j in keep)
            if room >= 0:  # the room left, shared out: the columns that need least first, whole
                width = {j: words[j] for j in keep}
                by_need = sorted(keep, key=lambda j: natural[j] - words[j])
                for left, j in zip(range(len(by_need), 0, -1), by_need, strict=True):
                    more = min(natural[j] - words[j], room // left)
                    width[j] += more
                    room -= more
                return table(keep, [width[j] for j in keep])
        return table(every, None)

    return _Drawn((title, cols, tuple(tuple(_cell_key(c) for c in r) for r in rows), caption), make)


def render(
    v: LiveView,
    site: str = "",
    verdict: Review | None = None,
    now: float | None = None,
    wall: float | None = None,
    bus: Text | str | None = None,
    gravity: str = "",
) -> RenderableType:
    """The console screen for the current state (``verdict``: the review, once there is one;
    ``now``: ``time.monotonic()``, ``wall``: ``time.time()``, both for tests; default the clocks;
    ``bus``: the CAN bus load measured, in words (:func:`bus_text`); ``gravity``: what the
    confirmation says of the gravity used, :func:`gravity_note`)."""
    ident = v.identity
    wall = time.time() if wall is None else wall
    head = Text.assemble(
        ("sinsbench pre-launch session  ", "bold"),
        (f"{ident.get('name', '?')} serial {ident.get('serial', '?')}", "cyan"),
        f"  coefficients rev {ident.get('coefficient_revision', '?')} "
        f"CRC 0x{ident.get('coefficient_crc', 0):08X}  {ident.get('rate_hz', '?')} Hz",
    )
    tm = v.t_minus_s
    clock = time.strftime("%H:%M:%S UTC", time.gmtime(wall))
    head.append("\n")
    head.append(f"T-{tm:6.1f} s" if tm is not None else "T- —", style="bold")
    head.append(" to the end of the countdown (device time)" if tm else "" if tm is None else " countdown done")
    head.append(f"   {clock}")
    if site:
        head.append(f"\n{site}")
    trouble = v.trouble(now)
    phase = Table.grid(padding=(0, 2))
    phase.add_column()
    phase.add_column(min_width=30)
    phase.add_column()
    total = max(v.phase_total, 1)
    label = f"{v.phase}" + (f" (of {v.stages})" if v.phase.startswith("stage") else "")
    phase.add_row(
        Text(label, style="bold"),
        ProgressBar(total=total, completed=min(v.phase_done, total)),
        f"{v.seconds_left:5.1f} s left" if v.phase_total else "",
    )
    phase.add_row("", Text(v.message if v.status is None else "", style="dim"), "")  # the outcome says it once
    if v.dwells:  # a pose plan: which pose, and while turning what to turn (sinsbench.session.runner._turn)
        where = f"plan {v.plan}: pose {max(v.dwell, 1)} of {v.dwells}"
        phase.add_row(Text("plan", style="bold"), Text(where, style="bold cyan" if v.phase == "turn" else ""), "")
        shown = [ln for ln in v.plan_preview[1:] if "observable" in ln] if v.phase in ("align", "stage 1") else []
        for line in shown:  # what the plan will observe, while its first pose is measured
            phase.add_row("", Text(line.strip(), style="dim"), "")

    est = _corrections_table(v, verdict if verdict is not None and verdict.items else None)  # an early NO-GO has none
    health = Table.grid(padding=(0, 2))
    health.add_column(style="bold", overflow="fold")
    health.add_column(overflow="fold")
    dead = v.no_data_s(now)
    if dead > DEAD_LINK_S:
        rate = Text(f"NO DATA for {dead:.1f} s", style="bold white on red")
    else:
        rate = Text(f"{v.measured_rate_hz:.1f} Hz" if v.measured_rate_hz else "—")
    lost = Text(f"lost {v.session_lost}", style="bold white on red" if v.session_lost else "")
    link = Text.assemble(f"{v.samples} samples, ", rate, ", ", lost, f", bad frames {v.bad_frames}")
    if v.heartbeat_missing:
        link.append("  HEARTBEAT MISSING", style="bold white on red")
    elif v.heartbeat_lost:
        link.append(f"  heartbeat lost {v.heartbeat_lost}×", style="bold red")
    health.add_row("link", link)
    if bus:
        health.add_row("bus", bus)
    if v.still is None:
        still = Text("stillness not checked yet", style="yellow")
    elif v.still:
        still = Text("still", style="green")
    elif v.phase == "turn":
        still = Text("turning (the plan's slew: expected)", style="bold cyan")
    else:
        still = Text("MOTION", style="bold white on red")
    health.add_row("block", Text.assemble(still, f"  motion events {v.motion_events}, restarts {v.restarts}"))
    status = Text(_status_text(v.status_word), style="bold white on red" if v.status_word & 0x3B else "")
    faults = Text(f"unfit samples {v.fault_samples}", style="bold white on red" if v.fault_samples else "")
    health.add_row("status", Text.assemble(f"0x{v.status_word:04X} ", status, "  (", faults, ")"))
    if v.noise:  # the session's own noise against the block's spec (the noise gate)
        health.add_row("noise", Text(v.noise_text(), style="bold white on red" if "fail" in v.noise_text() else ""))
    if v.wander_spec:  # the specified wander the estimator's sigmas carry (the profile's [noise])
        health.add_row("wander", f"spec: {v.wander_spec}")
    # once the outcome is known the phase row is history (the outcome panel says what was done)
    shown_phase: list[RenderableType] = [phase] if v.status is None else []
    parts: list[RenderableType] = [Panel(head, border_style="red" if trouble else "green"), *shown_phase, est, health]
    if trouble and v.status is None:
        parts.append(
            Panel(Text("  " + "; ".join(trouble), style="bold white on red"), title="TROUBLE", border_style="red")
        )
    warned = Text("".join(f"\n ! {w}" for w in v.warnings), style="bold yellow")
    if v.verdict is not None and v.status is None:  # the review's verdict above the question it leads to
        style = "bold white on green" if v.verdict == "GO" else "bold white on red"
        parts.append(Panel(Group(Text(f" {v.verdict} ", style=style, justify="center"), warned), title="review"))
    if v.confirm is not None:
        parts.append(render_confirm(v.confirm, now, gravity))
    if v.status is not None:
        word, style = _FINAL.get(v.status, (v.status.upper(), "bold"))
        said = "" if v.verdict is None else f"review: {v.verdict}\n"
        reasons = "".join(f"\n • {r}" for r in v.reasons)
        parts.append(
            Panel(
                Group(Text(f"  {word}  ", style=style, justify="center"), Text(said + v.message + reasons), warned),
                title="outcome",
            )
        )
    return Group(*parts)


class ConsoleUI:
    """Runs a session under a live view; asks before writing; Ctrl-C aborts cleanly.

    The confirmation is drawn inside the live view (it stays on screen after the answer) and
    read from the terminal a key at a time without echo (``input_fd``, default stdin), so the view
    goes on refreshing while the session reads the stream. A console or input that is not a
    terminal cannot ask: the session then writes nothing and says that ``--yes`` is the way. A
    console that cannot be redrawn (``live`` False; default rich's ``Console.is_terminal``, the
    command line gives :func:`redraws`) gets no live view: a line per event as it happens,
    flushed, then the final screen below them."""

    def __init__(
        self, console: Console | None = None, site: str = "", input_fd: int | None = None, live: bool | None = None
    ) -> None:
        self.console = console or Console()
        self.site = site
        self.input_fd = input_fd
        self.live = self.console.is_terminal if live is None else live  # False: the plain lines
        self._live: Live | None = None
        self._session: Session | None = None

    def _fd(self) -> int | None:
        if self.input_fd is not None:
            return self.input_fd
        try:
            return sys.stdin.fileno()
        except (AttributeError, OSError, ValueError):
            return None

    def confirm(self, verdict: Review) -> bool:
        """Read y/yes + Enter from the terminal (anything else is a no); runs in the session's
        confirmation thread and stops when the session stops waiting (timeout, Ctrl-C)."""
        fd = self._fd()
        if not self.live or fd is None or not os.isatty(fd):  # no live view: no prompt to show
            if self._session is not None and self._session.view.confirm is not None:
                self._session.view.confirm.answer = "no-terminal"
            raise SessionAborted(
                "there is no terminal to ask the operator for confirmation; --yes writes without asking"
            )
        session = self._session
        cancel = session.confirm_cancel if session is not None else threading.Event()
        state = session.view.confirm if session is not None else None
        import termios
        import tty

        old = termios.tcgetattr(fd)
        typed = ""
        try:
            tty.setcbreak(fd)  # a key at a time, no echo; Ctrl-C still sends SIGINT
            while not cancel.is_set():
                ready, _, _ = select.select([fd], [], [], 0.1)
                if not ready:
                    continue
                data = os.read(fd, 64)
                if not data:
                    return False  # end of input: no
                for ch in data.decode("utf-8", "replace"):
                    if ch in "\r\n":
                        return typed.strip().lower() in ("y", "yes")
                    if ch in "\x7f\b":
                        typed = typed[:-1]
                    elif ch == "\x04":  # Ctrl-D
                        return False
                    elif ch.isprintable() and len(typed) < 16:
                        typed += ch
                if state is not None:
                    state.typed = typed
            return False
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, old)

    def run(self, session: Session) -> SessionResult:
        session.confirm = self.confirm
        self._session = session
        meter, bitrate = _bus_meter(session)
        virtual = session.link_info.get("interface") == "virtual"

        def paced_fps() -> float:  # the TPDO frames a block paced by its own clock sends
            return session.view.rate_hz * max(len(session.link.layout), 1)

        def bus() -> Text | None:
            return bus_text(meter, bitrate, virtual, paced_fps()) if meter is not None and bitrate else None

        forward = session.on_event
        first_site = session.site

        def site() -> str:  # the header says the reference axis the pose gave, once it has
            return self.site if session.site is first_site else site_text(session.site)

        pose: dict[str, Any] = {}

        def on_event(ev: dict[str, Any]) -> None:  # the pose tells what it observes, before any estimate
            try:  # what the view shows; never a reason for the session to stop
                if ev.get("event") == "pose" and ev.get("fits_site", True):
                    pose.update(up_b=ev["up_b"], reference_axis_b=ev["reference_axis_b"])
                    session.view.observe_pose(pose["up_b"], pose["reference_axis_b"], session.site.azimuth_rad)
                elif ev.get("event") == "aligned" and ev.get("method") == "gyrocompass" and pose:
                    found = math.radians(float(ev["azimuth_deg"]))  # north is known now: the gyros it observes
                    session.view.observe_pose(pose["up_b"], pose["reference_axis_b"], found, gyrocompassed=True)
            except (KeyError, TypeError, ValueError):
                pass
            if forward is not None:
                forward(ev)

        session.on_event = on_event

        def screen() -> RenderableType:
            return render(session.view, site(), session.verdict, bus=bus(), gravity=gravity_note(session.site))

        if not self.live:  # a pipe, a log, a CI job: a line per step as it happens
            return self._run_plain(session, on_event, forward, meter, screen)
        try:
            with Live(
                get_renderable=screen,
                console=self.console,
                refresh_per_second=4,
                transient=False,
            ) as live:
                self._live = live
                result = session.run()
                live.update(screen(), refresh=True)
        finally:
            session.on_event = forward
            if meter is not None:
                session.link.unwatch_frames(meter)
        self._live = None
        return result

    def _run_plain(
        self,
        session: Session,
        on_event: Callable[[dict[str, Any]], None],
        forward: Callable[[dict[str, Any]], None] | None,
        meter: Any,
        final: Callable[[], RenderableType],
    ) -> SessionResult:
        """The session without a terminal: each event worth a line (:func:`event_line`) printed
        and flushed as it happens, then the final screen (``final()``) below the last of them."""

        def logged(ev: dict[str, Any]) -> None:
            on_event(ev)
            try:
                line = event_line(ev, session.view)
            except (KeyError, TypeError, ValueError, IndexError):
                line = None  # a line is for the reader; never a reason for the session to stop
            if line is not None:
                self.console.print(line, markup=False, highlight=False, soft_wrap=True)
                self.console.file.flush()

        session.on_event = logged
        try:
            result = session.run()
            self.console.print(final())
        finally:
            session.on_event = forward
            if meter is not None:
                session.link.unwatch_frames(meter)
        return result


def redraws(console: Console, environ: Mapping[str, str] | None = None) -> bool:
    """Whether a live view can redraw itself on ``console``: rich takes it for a terminal
    (``Console.is_terminal``) and it is one, a tty, or ``TTY_COMPATIBLE=1`` says it behaves as
    one. ``FORCE_COLOR`` alone (a CI job's log that keeps colours) makes rich call a pipe a
    terminal; a live view would fill that log with cursor moves, so it gets the plain lines."""
    env = os.environ if environ is None else environ
    if not console.is_terminal:
        return False
    if env.get("TTY_COMPATIBLE") == "1":
        return True
    try:
        return console.file.isatty()
    except (AttributeError, ValueError, OSError):
        return False


def _t_minus(v: LiveView) -> str:
    """The block's clock as the header shows it: ``T- 180.0 s`` to the end of the countdown
    (device time), ``T-     —`` before it is known."""
    tm = v.t_minus_s
    return f"T-{tm:6.1f} s" if tm is not None else "T-     —  "


def _triads(v: LiveView, f_b: Any, g_b: Any, f_sigma: Any, g_sigma: Any) -> str:
    """``f_b X +0.0312 ± 0.0040 mg  g_b X +1.0100 ± 0.0775, Y … °/h``: the axes the pose observes
    (all three while it is not known), mg and °/h."""
    out = []
    for kind, x, sig, obs, scale, unit in (
        ("f_b", f_b, f_sigma, v.f_observable, MG, "mg"),
        ("g_b", g_b, g_sigma, v.g_observable, DEG_PER_H, "°/h"),
    ):
        axes = [i for i in range(3) if obs is None or obs[i]]
        if not axes:
            continue
        terms = ", ".join(f"{'XYZ'[i]} {x[i] / scale:+.4f} ± {sig[i] / scale:.4f}" for i in axes)
        out.append(f"{kind} {terms} {unit}")
    return "  ".join(out)


def event_line(ev: dict[str, Any], v: LiveView) -> str | None:
    """One plain line for a session event, for a log or a pipe (None: the event is not worth
    one): the block's clock (:func:`_t_minus`), what the step is and what it found, with units,
    such as ``T- 180.0 s  stage 1 of 3  60 s`` or ``T- 120.0 s  stage 1 of 3 done  f_b X
    +0.0345 ± 0.0048 mg  g_b X +1.1453 ± 0.1077, … °/h``."""
    kind, t = ev.get("event"), _t_minus(v)
    pose = f" (pose {max(v.dwell, 1)} of {v.dwells})" if v.dwells else ""  # a plan: the stage's pose
    if kind == "phase":
        name, n = str(ev["phase"]), int(ev.get("samples") or 0)
        if name.startswith("stage"):
            return f"{t}  {name} of {v.stages}{pose}" + (f"  {n / v.rate_hz:g} s" if n and v.rate_hz else "")
        if name == "align" and n and v.rate_hz:
            return f"{t}  align  {n / v.rate_hz:g} s  {ev.get('message', '')}"
        return f"{t}  {name}  {ev.get('message', '')}"
    if kind == "stage":
        data = (np.asarray(ev[k], float) for k in ("f_b_m_s2", "g_b_rad_s", "f_sigma_m_s2", "g_sigma_rad_s"))
        return f"{t}  stage {ev['index']} of {v.stages}{pose} done  {_triads(v, *data)}"
    if kind == "identity":
        return (
            f"{t}  identity  {ev.get('name', '?')} serial {ev.get('serial', '?')}, {ev.get('rate_hz', '?')} Hz, "
            f"coefficients rev {ev.get('coefficient_revision', '?')}"
        )
    if kind in ("temperature", "warm-up"):
        return f"{t}  {kind}  {float(ev['temperature_c']):.1f} °C, {float(ev['rate_c_per_min']):+.2f} °C/min"
    if kind == "pose":
        fits = "" if ev.get("fits_site", True) else "  does not fit the site"
        return (
            f"{t}  pose  up {direction_text(np.asarray(ev['up_b'], float))}, gravity measured "
            f"{float(ev['gravity_measured_m_s2']):.5f} m/s² (site {float(ev['gravity_site_m_s2']):.5f} m/s²){fits}"
        )
    if kind == "aligned":
        return (
            f"{t}  aligned  {ev['method']} azimuth {float(ev['azimuth_deg']):.3f}° "
            f"± {float(ev['azimuth_sigma_deg']):.3f}°, tilt 1σ {float(ev['tilt_sigma_deg']):.4f}°"
        )
    if kind == "plan":
        return f"{t}  plan {ev['name']}  {len(ev['dwells'])} poses, {float(ev['still_seconds']):g} s still"
    if kind == "turned":
        return f"{t}  turned  to {ev['label']}: " + ("reached" if ev.get("reached", True) else "NOT reached")
    if kind == "review":
        go = "GO" if ev.get("go") else "NO-GO"
        return f"{t}  verdict  {go}" + "".join(f"; {r}" for r in ev.get("reasons") or [])
    if kind == "written":
        return f"{t}  verified  0x2300 holds the {ev.get('holds_set', '?')} set"
    if kind == "result":
        return f"{t}  outcome  {ev['status']}"
    if kind == "status-fault":
        meaning = ev.get("meaning")
        said = ", ".join(map(str, meaning)) if isinstance(meaning, list) else str(meaning)
        return f"{t}  status-fault  {ev['samples']} samples unfit: {said}"
    if kind in ("motion", "warning", "heartbeat-lost") and ev.get("message"):
        return f"{t}  {kind}  {ev['message']}"
    return None


def _bus_meter(session: Session) -> tuple[Any, int | None]:
    """A :class:`~sinsbench.session.bus_meter.FrameMeter` on a CAN link's Notifier (None on UART)."""
    from sinsbench.session.bus_meter import FrameMeter

    info = session.link_info
    meter = FrameMeter()
    try:
        if not session.link.watch_frames(meter):
            return None, None
    except Exception:
        return None, None
    return meter, info.get("bitrate") or 1_000_000


def bus_text(meter: Any, bitrate: int, virtual: bool = False, paced_fps: float = 0.0) -> Text:
    """``bus load 10.1 % of 1000 kbit/s measured (820 frames/s)``, or that it is being measured;
    red above the stream's budget (:data:`~sinsbench.protocol.bus_budget.BUS_LOAD_LIMIT`). On a
    python-can virtual bus (``virtual``) carrying more than :data:`UNPACED_FACTOR` × the frames a
    paced block sends (``paced_fps``, frames/s: its rate × its TPDOs) the block is unpaced, frames
    as fast as the host makes them, and it says the figure is no real bus's load. A meter that
    counted per second of the block's time (``clock`` ``block``: a CAN link's drained frames)
    says so: that is the load the stream puts on a real bus, at any pace."""
    from sinsbench.protocol.bus_budget import BUS_LOAD_LIMIT

    share, fps = meter.share(bitrate)
    unpaced_virtual = virtual and paced_fps > 0 and fps is not None and fps > UNPACED_FACTOR * paced_fps
    if share is None:
        return Text(f"bus load at {bitrate / 1e3:g} kbit/s: measuring")
    clock = " of the block's time" if getattr(meter, "clock", "host") == "block" else ""  # the link's counts
    out = Text(
        f"bus load {share:.1%} of {bitrate / 1e3:g} kbit/s measured ({fps:.0f} frames/s{clock})",
        style="bold red" if share > BUS_LOAD_LIMIT else "",
    )
    if unpaced_virtual:
        out.append(" on an unpaced virtual bus: as fast as the host runs, not a real bus's load", style="dim")
    elif share > BUS_LOAD_LIMIT:
        out.append(f" — over the {BUS_LOAD_LIMIT:.0%} budget", style="bold red")
    return out


def summary_line(result: SessionResult) -> str:
    """One line for the end of a run, after the live view's outcome (which said why): what was
    written and verified, or that nothing was."""
    w = result.written
    if result.status != "written" or w is None:
        return f"{result.status}: nothing written by this session (the outcome above says why)"
    f = np.asarray(w.corrections.f_b) / MG
    g = np.asarray(w.corrections.g_b) / DEG_PER_H
    return (
        f"written and verified: f_b = [{', '.join(_num(x) for x in f)}] mg, "
        f"g_b = [{', '.join(_num(x) for x in g)}] °/h in 0x2300, applied"
    )


def _num(x: float) -> str:
    """4 decimals; an exact 0 as ``0``, a value too small for 4 decimals in full."""
    return "0" if x == 0.0 else f"{x:+.4f}" if abs(x) >= 5e-5 else f"{x:+.1e}"
