"""How a session ends before its natural end: the outcomes the stream reader and the phases
raise, which :meth:`sinsbench.session.runner.Session.run` turns into a result's status."""

from __future__ import annotations

from sinsbench.errors import SessionAborted  # noqa: F401 - re-exported: the session's own outcome, in the tree


class Motion(Exception):  # noqa: N818
    """The block moved during the alignment or a stage: the session restarts the stage or aborts (profile)."""


class CertainNoGo(Exception):  # noqa: N818
    """The review can only say NO-GO: the countdown ends early (its reasons, in plain words)."""

    def __init__(self, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.reasons = reasons
