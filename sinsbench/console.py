"""The operator console (rich): a live view of the session, refreshed a few times a second
(rich's own refresh thread reads :class:`~sinsbench.session.LiveView`; nothing is drawn per
sample), and an unmistakable GO / NO-GO at the end. :func:`render` is pure, so every phase can
be rendered into a ``Console(file=...)`` and checked."""

from __future__ import annotations

from typing import Any

import numpy as np
from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.panel import Panel
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from .protocol.samples import STATUS_NAMES
from .review import Review, direction_text, sigma_text
from .session import LiveView, Session
from .units import DEG_PER_H, MG

_FINAL = {
    "written": ("WRITTEN", "bold white on green"),
    "no-go": ("NO-GO", "bold white on red"),
    "aborted": ("ABORTED", "bold black on yellow"),
    "link-error": ("LINK ERROR", "bold white on red"),
    "unverified": ("UNVERIFIED", "bold white on red"),
}


def _status_text(word: int) -> str:
    names = [name for bit, name in STATUS_NAMES.items() if word & bit]
    return ", ".join(names) if names else "all clear"


def _corrections_table(v: LiveView, verdict: Review | None) -> Table:
    """Each correction's running estimate, 1σ and observability; after the review, the written
    vector (``P_b · value``, method.md §6) and, below, the directions the pose observes."""
    title = "running estimate (cumulative)" if verdict is None else "estimate and what is written"
    est = Table(title=title, expand=False)
    cols = ("term", "estimate", "1σ", "observable") + (() if verdict is None else ("written",))
    for col in cols:
        est.add_column(col, justify="right")
    written = {it.name: it.written for it in verdict.items} if verdict is not None else {}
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
                seen: Text | str = (
                    "yes" if w > 0.97 else Text("no (writes 0)", style="yellow") if w < 1e-6 else f"{w:.0%} of it"
                )
            else:
                seen = "—" if obs is None else ("yes" if obs[i] else Text("no", style="yellow"))
            row = [
                name,
                "—" if vals is None else f"{vals[i] / scale:+.4f} {unit}",
                "—" if sig is None or not np.isfinite(sig[i]) else f"{sig[i] / scale:.4f} {unit}",
                seen,
            ]
            if verdict is not None:
                row.append(f"{written[name] / scale:+.4f} {unit}")
            est.add_row(*row)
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
        est.caption = "observed, body axes:\n" + "\n".join(lines)
    return est


def render(v: LiveView, site: str = "", verdict: Review | None = None) -> RenderableType:
    """The console screen for the current state (``verdict``: the review, once there is one)."""
    ident = v.identity
    head = Text.assemble(
        ("sinsbench pre-launch session  ", "bold"),
        (f"{ident.get('name', '?')} serial {ident.get('serial', '?')}", "cyan"),
        f"  coefficients rev {ident.get('coefficient_revision', '?')} "
        f"CRC 0x{ident.get('coefficient_crc', 0):08X}  {ident.get('rate_hz', '?')} Hz",
    )
    if site:
        head.append(f"\n{site}")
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
    phase.add_row("", Text(v.message, style="dim"), "")

    est = _corrections_table(v, verdict)
    health = Table.grid(padding=(0, 2))
    health.add_column(style="bold")
    health.add_column()
    rate = f"{v.measured_rate_hz:.1f} Hz" if v.measured_rate_hz else "—"
    health.add_row("link", f"{v.samples} samples, {rate}, lost {v.lost}, bad frames {v.bad_frames}")
    still = Text("still", style="green") if v.still else Text("MOTION", style="bold red")
    health.add_row("block", Text.assemble(still, f"  motion events {v.motion_events}, restarts {v.restarts}"))
    status = Text(_status_text(v.status_word), style="red" if v.status_word & 0x3B else "")
    health.add_row("status", Text.assemble(f"0x{v.status_word:04X} ", status, f"  (unfit samples {v.fault_samples})"))
    parts: list[RenderableType] = [Panel(head), phase, est, health]
    if v.verdict is not None and v.status is None:
        style = "bold white on green" if v.verdict == "GO" else "bold white on red"
        parts.append(Panel(Text(f" {v.verdict} ", style=style, justify="center"), title="review"))
    if v.status is not None:
        word, style = _FINAL.get(v.status, (v.status.upper(), "bold"))
        verdict = "" if v.verdict is None else f"review: {v.verdict}\n"
        reasons = "".join(f"\n • {r}" for r in v.reasons)
        parts.append(
            Panel(
                Group(Text(f"  {word}  ", style=style, justify="center"), Text(verdict + v.message + reasons)),
                title="outcome",
            )
        )
    return Group(*parts)


class ConsoleUI:
    """Runs a session under a live view; asks before writing; Ctrl-C aborts cleanly."""

    def __init__(self, console: Console | None = None, site: str = "") -> None:
        self.console = console or Console()
        self.site = site
        self._live: Live | None = None

    def confirm(self, verdict: Review) -> bool:
        """Ask the operator; anything but y/yes is a no. A console that is not a terminal says no."""
        if self._live is not None:
            self._live.stop()
        try:
            if not self.console.is_terminal:
                self.console.print("[yellow]not a terminal: nothing written (pass --yes to write without asking)[/]")
                return False
            lines = "\n".join(f"  {it.name}: {it.written:+.6e}" for it in verdict.items)
            self.console.print(f"[bold]GO.[/] About to write to 0x2300:\n{lines}")
            answer = self.console.input("Write these corrections to the block? [y/N] ")
            return answer.strip().lower() in ("y", "yes")
        except (EOFError, KeyboardInterrupt):
            return False
        finally:
            if self._live is not None:
                self._live.start()

    def run(self, session: Session) -> dict[str, Any]:
        session.confirm = self.confirm
        with Live(
            get_renderable=lambda: render(session.view, self.site, session.verdict),
            console=self.console,
            refresh_per_second=4,
            transient=False,
        ) as live:
            self._live = live
            result = session.run()
            live.update(render(session.view, self.site, session.verdict), refresh=True)
        self._live = None
        return result


def summary_line(result: dict[str, Any]) -> str:
    """One line for the end of a run."""
    c = result.get("corrections")
    if not c:
        return f"{result['status']}: {result['message']}"
    f = np.asarray(c["f_b"]["to_write_m_s2"]) / MG
    g = np.asarray(c["g_b"]["to_write_rad_s"]) / DEG_PER_H
    return (
        f"{result['status']}: f_b = [{', '.join(f'{x:+.4f}' for x in f)}] mg, "
        f"g_b = [{', '.join(f'{x:+.4f}' for x in g)}] °/h — {result['message']}"
    )
