"""How a session's own steps stop it having said what the block was left with: a
:class:`NothingWritten` is a :class:`~sinsbench.errors.SessionAborted` whose message already says
that nothing was written, so the runner adds nothing to it (by its type, never by its text)."""

from __future__ import annotations

from sinsbench.errors import SessionAborted

__all__ = ["NothingWritten"]


class NothingWritten(SessionAborted):
    """A step stopped the session before any write, and its message says so (exit 6)."""
