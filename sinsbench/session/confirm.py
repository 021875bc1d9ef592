"""The operator's confirmation of a write, as a session step: :func:`confirm_write` asks in a
thread while the session's own thread goes on reading the stream (the view's link health and
stillness stay live), and ends in an :class:`Answer`; no answer within the profile's
``session.confirm_timeout_s`` is a no."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import asdict
from enum import StrEnum
from typing import Any

from sinsbench.core.coefficients import Corrections
from sinsbench.core.motion import MotionMonitor
from sinsbench.session.context import SessionContext
from sinsbench.session.outcomes import SessionAborted
from sinsbench.session.review import Review
from sinsbench.session.view import ConfirmState

__all__ = ["Answer", "confirm_write"]


class Answer(StrEnum):
    """How a confirmation ended (:attr:`ConfirmState.answer <sinsbench.session.view.ConfirmState>`)."""

    YES = "yes"
    NO = "no"
    TIMEOUT = "timeout"
    INTERRUPTED = "interrupted"


def confirm_write(
    ctx: SessionContext,
    verdict: Review,
    confirm: Callable[[Review], bool] | None,
    previous: tuple[Corrections, int, int] | None,
    scale_terms: list[dict[str, Any]] | None,
    monitor: MotionMonitor | None,
    cancel: threading.Event,
) -> None:
    """Ask ``confirm`` (in a thread) whether to write what ``verdict`` says, showing ``previous``
    (0x2300 as read at identify) and ``scale_terms`` (the ``S±`` for 0x2100, None: none), while
    this thread reads the stream, ``monitor`` (None: none) keeping the view's stillness; ``cancel``
    is set when the confirmation stops waiting (a console's cue). Raises SessionAborted unless the
    answer is yes."""
    timeout = ctx.profile.confirm_timeout_s
    ctx.phase("confirm", "waiting for the operator to confirm the write")
    v = ctx.view
    v.confirm = ConfirmState(verdict.items, previous, timeout, time.monotonic() + timeout, scale=scale_terms)
    ctx.event("confirm", items=[asdict(it) for it in verdict.items], timeout_s=timeout)
    if confirm is None:
        v.confirm.answer = Answer.NO
        raise SessionAborted("there is no prompt to ask the operator in this mode; --yes writes without asking")
    box: dict[str, Any] = {}
    answered = threading.Event()

    def ask() -> None:
        try:
            box["yes"] = bool(confirm(verdict))
        except BaseException as exc:  # handed to the session's thread
            box["error"] = exc
        finally:
            answered.set()

    state = v.confirm
    cancel.clear()
    threading.Thread(target=ask, name="sinsbench-confirm", daemon=True).start()
    v.expect_data = True
    try:
        while not answered.is_set():
            if ctx.abort.is_set():
                raise SessionAborted("aborted by the operator")
            left = state.seconds_left()
            if left <= 0:
                state.answer = Answer.TIMEOUT
                raise SessionAborted(f"no answer within {timeout:g} s (the profile's session.confirm_timeout_s)")
            b = ctx.stream.read(timeout=min(0.1, left))
            if len(b) and monitor is not None:
                m = monitor.feed(*ctx.stream.compensated(b))
                if m.first_window >= 0 or m.accel_dev:
                    v.still = not m.moving
    except BaseException:
        if state.answer is None:
            state.answer = Answer.INTERRUPTED
        raise
    finally:
        v.expect_data = False
        cancel.set()
    if "error" in box:
        state.answer = state.answer or Answer.NO
        raise box["error"]
    state.answer = Answer.YES if box.get("yes") else Answer.NO
    if not box.get("yes"):
        raise SessionAborted("the operator did not confirm the write (answered no)")
    ctx.event("confirmed")
