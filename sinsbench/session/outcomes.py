"""How a session ends before its natural end: the outcomes the stream reader and the phases
raise, which :meth:`sinsbench.session.runner.Session.run` turns into a result's status."""

from __future__ import annotations

from sinsbench.errors import EXIT_ABORTED, EXIT_NOGO, SessionAborted, SinsbenchError  # noqa: F401 - SessionAborted re-exported


class Motion(SinsbenchError):  # noqa: N818 - caught inside the session, never reaches the CLI
    """The block moved during the alignment or a stage: the session restarts the stage or aborts (profile)."""

    exit_code = EXIT_ABORTED


class CertainNoGo(SinsbenchError):  # noqa: N818 - caught inside the session, never reaches the CLI
    """The review can only say NO-GO: the countdown ends early (its reasons, in plain words)."""

    exit_code = EXIT_NOGO

    def __init__(self, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.reasons = reasons
