"""The history in a live session (``demo``, ``countdown``): the review's check against the block's
earlier sessions, and the session stored when its record is closed; a virtual block's sessions
go to a history of their own, never the user's fleet (:func:`virtual_history_path`).

A history that cannot be reached never stops a session: the check is skipped, the session goes
on, one line says so and how to import the record later (``sinsbench history import``). The
session is stored from its finished record folder (:func:`sinsbench.history.entry.entry_from_record`),
the same code path as an import.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape

from sinsbench.estimators.base import Estimate
from sinsbench.files.device_profile import DeviceProfile
from sinsbench.history.check import apply_finding, baseline, check_block
from sinsbench.history.entry import Correction
from sinsbench.history.wander import BlockPrior, block_prior
from sinsbench.session.review import Review

OFF = ("off", "none", "no")
"""``--history off``: neither checked nor stored."""
VIRTUAL_HISTORY = "virtual-history.sqlite"
"""The file, beside the user's fleet history, that holds the sessions of virtual blocks."""


def virtual_history_path() -> Path:
    """Where the sessions of virtual blocks (``demo``) go by default: beside the fleet history,
    never in it (a virtual block's serial is no real block's, and its runs are no fleet's trend)."""
    from sinsbench.history.store import default_history_path

    return default_history_path().with_name(VIRTUAL_HISTORY)


def estimate_corrections(est: Estimate) -> list[Correction]:
    """The estimate's corrections as the history keeps them (value, 1σ, observable per axis)."""
    out = []
    c = est.corrections
    for kind, vals, sig, obs in (
        ("f_b", c.f_b, est.f_sigma_b, est.f_observable_b),
        ("g_b", c.g_b, est.g_sigma_b, est.g_observable_b),
    ):
        for i in range(3):
            out.append(Correction(kind, i, float(vals[i]), float(sig[i]), bool(obs[i])))
    return out


class SessionHistory:
    """One session's use of the history.

    Args:
        target: ``--history`` (None: the default SQLite file).
        profile: the device profile (``[history]`` and ``[review]``).
        console: where the lines for people go (None: nowhere, e.g. with ``--json``).
        on_event: the session's event sink (the record and ``--json``): gets the ``history`` event.
        record_folder: the session's record folder (named in the line an unreachable history prints).
        virtual: the block is a virtual one: with no ``target``, its own history
            (:func:`virtual_history_path`), not the user's fleet.
    """

    def __init__(
        self,
        target: str | None,
        profile: DeviceProfile,
        console: Console | None,
        on_event: Callable[[dict[str, Any]], None] | None = None,
        record_folder: Path | None = None,
        virtual: bool = False,
    ) -> None:
        self.target: str | Path | None = virtual_history_path() if target is None and virtual else target
        self.profile = profile
        self.console = console
        self.on_event = on_event
        self.record_folder = record_folder
        self.failure: str | None = None  # why the history could not be reached (said once)
        self.finding: dict[str, Any] | None = None
        self._store: Any = None

    def _open(self) -> Any:
        if self._store is None:
            from sinsbench.history.store import HistoryStore

            self._store = HistoryStore(self.target)
        return self._store

    def _unreachable(self, exc: BaseException) -> None:
        if self.failure is not None:
            return
        from sinsbench.history.store import shown

        self.failure = str(exc)
        where = f"sinsbench history import {self.record_folder}" if self.record_folder else "sinsbench history import"
        line = (
            f"history: not used, the session goes on without it — {exc} "
            f"(history {shown(self.target)}); this session is not stored: {where} stores it later"
        )
        if self.console is not None:
            self.console.print(f"[yellow]{escape(line)}[/]", soft_wrap=True)

    def predicted(self, serial: str | None, now_s: float | None = None) -> dict[str, tuple[float, float]]:
        """Per correction, this block's trend at ``now_s`` (value, 1σ; SI) for the live view, from
        trusted sessions with its newest session's lab set (the block's CRC is not read yet);
        {} when the history has too few of them or cannot be reached (said once)."""
        if serial is None or self.failure is not None:
            return {}
        try:
            past = self._open().sessions(str(serial))
        except Exception as exc:
            self._unreachable(exc)
            return {}
        crc = past[-1].coefficient_crc if past else None
        now = time.time() if now_s is None else now_s
        return check_block(past, [], now, crc, self.profile.history, self.profile.review).predictions

    def prior(self, serial: str | None, now_s: float | None = None) -> BlockPrior | None:
        """What this block's history hands a new session before it starts (its newest session's
        lab set, as :meth:`predicted`): the wander it measured and what it knows of each gyro
        (:func:`sinsbench.history.wander.block_prior`); None when it cannot be reached (said once)."""
        if serial is None or self.failure is not None:
            return None
        try:
            past = self._open().sessions(str(serial))
        except Exception as exc:
            self._unreachable(exc)
            return None
        crc = past[-1].coefficient_crc if past else None
        now = time.time() if now_s is None else now_s
        h = self.profile.history
        return block_prior(baseline(past, crc), now, self.profile.noise.wander, h)

    def check(self, identity: dict[str, Any], est: Estimate, verdict: Review) -> Review:
        """The Session's ``history_check``: the review with the history's finding applied."""
        serial = identity.get("serial")
        if serial is None or self.failure is not None:
            return verdict
        try:
            past = self._open().sessions(str(serial))
            finding = check_block(
                past,
                estimate_corrections(est),
                time.time(),
                identity.get("coefficient_crc"),
                self.profile.history,
                self.profile.review,
                self.profile.noise.wander,
            )
        except Exception as exc:  # the history is a help, never a launch's blocker
            self._unreachable(exc)
            return verdict
        self.finding = finding.to_dict()
        if self.on_event is not None:
            self.on_event({"event": "history", **self.finding})
        if self.console is not None:
            for m in finding.messages():
                style = "bold red" if finding.no_go and "σ from" in m else "yellow"
                self.console.print(f"[{style}]history:[/] {escape(m)}", soft_wrap=True)
        return apply_finding(verdict, finding)

    def store(self, folder: Path) -> dict[str, Any]:
        """Store the finished record; what happened, for the result (never raises)."""
        self.record_folder = folder
        out: dict[str, Any] = {"finding": self.finding}
        if self.failure is not None:
            self._unreachable(RuntimeError(self.failure))  # said already: not again
            return {**out, "stored": False, "error": self.failure}
        try:
            from sinsbench.history.entry import entry_from_record

            entry = entry_from_record(folder)
            new = self._open().add(entry)
        except Exception as exc:
            self._unreachable(exc)
            return {**out, "stored": False, "error": str(exc)}
        finally:
            if self._store is not None:
                self._store.close()
                self._store = None
        return {**out, "stored": True, "new": new, "digest": entry.digest}
