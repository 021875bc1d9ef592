"""What every step of a session shares: :class:`SessionContext` holds the open link, the profile,
the site, the config, the record and the stream reader (with the live view it keeps), and reports
events and phases; the block's sample period and lab set are filled in by the identify step, the
stream windows the estimate used by the align and stage steps."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sinsbench.core.coefficients import CoefficientSet
from sinsbench.core.site import Site
from sinsbench.files.device_profile import DeviceProfile
from sinsbench.link import BlockIdentity, BlockLink
from sinsbench.session.config import SessionConfig
from sinsbench.session.records import RecordWriter
from sinsbench.session.result import Windows
from sinsbench.session.stream import StreamReader
from sinsbench.session.view import LiveView

if TYPE_CHECKING:
    from sinsbench.session.write_repair import RamSet

__all__ = ["SessionContext"]


@dataclass
class SessionContext:
    """The parts of one session its steps share.

    Attributes:
        link, profile, site, config, record: as given to :class:`~sinsbench.session.runner.Session`.
        stream: the stream reader; ``stream.view`` is the live view a console draws.
        on_event: called with every event (a dict), after the record has it.
        abort: set from another thread to stop at the next sample batch.
        dt: the block's sample period, s (from its identity).
        lab: the lab coefficient set read from the block.
        windows: the stream windows the estimate used.
        link_info, identity: where the link reaches the block and who it is (the record's meta).
        signal: the name of the signal that ended the session (``SIGTERM``, ...), or None.
        journal_dir: the folder of the write journal the write-back keeps (None: the user's,
            :func:`~sinsbench.files.write_journal.journal_dir`; a demo's block: the virtual blocks').
        opened_ram: the block's RAM set as the command's opening read it (the write journal's
            check, :func:`~sinsbench.session.write_repair.check_block`); None: identify reads it.
    """

    link: BlockLink
    profile: DeviceProfile
    site: Site
    config: SessionConfig
    record: RecordWriter | None
    stream: StreamReader
    on_event: Callable[[dict[str, Any]], None] | None
    abort: threading.Event
    dt: float = 0.0
    lab: CoefficientSet | None = None
    windows: Windows = field(default_factory=Windows)
    t0: float = field(default_factory=time.monotonic)
    link_info: dict[str, Any] = field(default_factory=dict)
    identity: BlockIdentity | None = None
    signal: str | None = None
    journal_dir: Path | None = None
    opened_ram: RamSet | None = None

    @property
    def view(self) -> LiveView:
        """The live state a console shows."""
        return self.stream.view

    def event(self, kind: str, **data: Any) -> None:
        """Report an event: to the record, then to ``on_event``; ``t_s`` is seconds since the start."""
        ev = {"event": kind, "t_s": round(time.monotonic() - self.t0, 3), **data}
        if self.record is not None:
            self.record.event(ev)
        if self.on_event is not None:
            self.on_event(ev)

    def phase(self, name: str, message: str, total: int = 0) -> None:
        """Enter a phase: the view shows it (``total`` samples to take, 0: not counted), then said."""
        v = self.view
        v.phase, v.message, v.phase_total, v.phase_done = name, message, total, 0
        self.event("phase", phase=name, message=message, samples=total)
