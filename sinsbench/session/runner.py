"""The pre-launch session: connect, identify, settle, align, count down, review, write back, verify.

This module is the phase sequence (:class:`Session`); each step lives beside it in a module of its
own: :mod:`.identify`, :mod:`.settle` (spin-up, warm-up, stillness and the pose check),
:mod:`.still_run` (the alignment and the stages), :mod:`.plan_run` and :mod:`.turn` (a pose plan
and its turns), :mod:`.noise_gate`, :mod:`.scale_choice`, :mod:`.confirm`, :mod:`.write_step` (the
write-back with its verification) and :mod:`.finish` (the result and the record's end); the steps
share a :class:`~.context.SessionContext`. Timing is in device samples, never wall-clock time.
Every step is reported as an event, the record is written as it goes, and a session always ends
with a result whose ``status`` is ``written``, ``no-go``, ``aborted``, ``link-error`` or
``unverified``. Nothing is written to the block before a GO and a confirmation; a write that
cannot be verified is rolled back; a NO-GO that is already certain ends the countdown early.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import asdict, replace
from typing import TYPE_CHECKING, Any

from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.site import Site
from sinsbench.estimators import make_estimator
from sinsbench.estimators.base import Estimate
from sinsbench.files.device_profile import DeviceProfile
from sinsbench.link import BlockLink, LinkError
from sinsbench.protocol.abort import ParameterError
from sinsbench.session.config import SessionConfig
from sinsbench.session.confirm import confirm_write
from sinsbench.session.context import SessionContext
from sinsbench.session.finish import build_result, close_record
from sinsbench.session.identify import identify
from sinsbench.session.identity import WrongDeviceError
from sinsbench.session.noise_gate import NoiseGate
from sinsbench.session.outcomes import CertainNoGo, Motion, SessionAborted
from sinsbench.session.plan_run import PlanCountdown
from sinsbench.session.poses import TurnCheck
from sinsbench.session.records import RecordWriter
from sinsbench.session.result import (
    STATUS_ABORTED,
    STATUS_LINK_ERROR,
    STATUS_NO_GO,
    STATUS_UNVERIFIED,
    SessionResult,
    Windows,
    write_status,
)
from sinsbench.session.review import NoiseMonitor, Review, review
from sinsbench.session.scale_choice import choose_scale, scale_dict
from sinsbench.session.settle import Settle
from sinsbench.session.still_run import StillRun
from sinsbench.session.stops import NothingWritten
from sinsbench.session.stream import StreamReader
from sinsbench.session.view import DEAD_LINK_S, ConfirmState, LiveView
from sinsbench.session.write_step import WriteBack, previous_note
from sinsbench.session.writeback import ScaleWrite, WriteOutcome
from sinsbench.turntable import Turntable

if TYPE_CHECKING:
    from pathlib import Path

    from sinsbench.core.plan import Plan
    from sinsbench.session.write_repair import RamSet

__all__ = ["DEAD_LINK_S", "ConfirmState", "LiveView", "Session", "SessionAborted", "SessionConfig"]


class Session:
    """One pre-launch session on an open link.

    Args:
        link: an open :class:`sinsbench.link.BlockLink`.
        profile: the device profile (identity to expect, review limits).
        site: the launch site.
        config: how to run.
        record: where the record goes (None: no record).
        on_event: called with every event (a dict); for JSON lines or a console log.
        confirm: asked before writing unless ``config.yes``, in a thread while the session goes on
            reading the stream; returns True to write; may raise SessionAborted with the reason
            it cannot ask. No answer within the profile's ``confirm_timeout_s`` is a no.
        link_info: how the link was opened, for the record (kind, port or interface/channel).
        history_check: given the block's identity, the estimate and the review, returns the
            review as the block's history sees it (sinsbench/history: a jump may make it NO-GO);
            called after the review, before the confirmation.
        turntable: what turns the block between the poses of ``config.plan``
            (:class:`sinsbench.turntable.Turntable`); None: the operator turns it, told by the
            console, and the session waits for the turn and the stillness after it.
        journal_dir: the folder of the block's write journal (None: the user's; a demo: the
            virtual blocks', :func:`sinsbench.files.write_journal.journal_dir`).
        opened_ram: the block's RAM set as the command's opening read it (the write journal's
            check), taken by identify in the same power-up instead of reading it again.
    """

    def __init__(
        self,
        link: BlockLink,
        profile: DeviceProfile,
        site: Site,
        config: SessionConfig | None = None,
        record: RecordWriter | None = None,
        on_event: Callable[[dict[str, Any]], None] | None = None,
        confirm: Callable[[Review], bool] | None = None,
        link_info: dict[str, Any] | None = None,
        history_check: Callable[[dict[str, Any], Estimate, Review], Review] | None = None,
        turntable: Turntable | None = None,
        journal_dir: Path | None = None,
        opened_ram: RamSet | None = None,
    ) -> None:
        self.link = link
        self.profile = profile
        self.config = config or SessionConfig()
        self.record = record
        self.confirm = confirm
        self.link_info = link_info or {}
        self.history_check = history_check
        self.turntable = turntable
        self._abort = threading.Event()
        self.stream = StreamReader(
            link, LiveView(stages=self.config.stages), profile.review, self._event, self._abort, record,
            self.config.run_to_end,
        )
        self.ctx = SessionContext(link, profile, site, self.config, record, self.stream, on_event, self._abort)
        self.ctx.journal_dir, self.ctx.opened_ram = journal_dir, opened_ram
        # the steps, each a class of its own with one job
        self.noise_gate = NoiseGate(self.ctx)
        self.settle = Settle(self.ctx)
        self.still = StillRun(self.ctx, self.noise_gate)
        self.plan_countdown = PlanCountdown(self.ctx, self.settle, self.still, self.noise_gate, turntable)
        self.writer = WriteBack(self.ctx)
        self.previous: tuple[Corrections, int, int] | None = None  # 0x2300 as read at identify
        self.estimate: Estimate | None = None
        self.scale: ScaleWrite | None = None  # the S± a plan session writes into 0x2100 (subs 1–6)
        self.verdict: Review | None = None
        self.wrong_device = False
        self.confirm_cancel = threading.Event()  # set when the confirmation stops waiting (a console's cue)

    # --- what the steps hold, as the session's -----------------------------------------------
    @property
    def site(self) -> Site:
        """The launch site; after the settle, with the reference axis the pose gave when none was named."""
        return self.ctx.site

    @property
    def view(self) -> LiveView:
        """The live state a console shows (the stream reader keeps its link health current)."""
        return self.stream.view

    @view.setter
    def view(self, v: LiveView) -> None:
        self.stream.view = v

    @property
    def on_event(self) -> Callable[[dict[str, Any]], None] | None:
        """Called with every event (a dict), after the record has it."""
        return self.ctx.on_event

    @on_event.setter
    def on_event(self, hook: Callable[[dict[str, Any]], None] | None) -> None:
        self.ctx.on_event = hook

    @property
    def dt(self) -> float:
        """The block's sample period, s (0 before the identify step)."""
        return self.ctx.dt

    @property
    def lab(self) -> CoefficientSet | None:
        """The lab coefficient set read at identify."""
        return self.ctx.lab

    @property
    def windows(self) -> Windows:
        """The stream windows the estimate used."""
        return self.ctx.windows

    @property
    def outcome(self) -> WriteOutcome | None:
        """The write-back's outcome (None: nothing was attempted)."""
        return self.writer.outcome

    @property
    def noise(self) -> NoiseMonitor | None:
        """The session's own noise, measured (the noise gate; None before the countdown)."""
        return self.noise_gate.monitor

    @property
    def noise_warnings(self) -> list[str]:
        """The noise gate's warnings, said at the review."""
        return self.noise_gate.warnings

    @property
    def plan(self) -> Plan | None:
        """The pose plan, once resolved on the first still window."""
        return self.plan_countdown.plan

    @property
    def turns(self) -> list[TurnCheck]:
        """Each later pose's measured turn against the plan's."""
        return self.plan_countdown.turns

    def abort(self) -> None:
        """Ask the session to stop at the next sample batch (from another thread); writes nothing."""
        self._abort.set()

    def _event(self, kind: str, **data: Any) -> None:
        self.ctx.event(kind, **data)

    # --- the phases ----------------------------------------------------------------------------
    def _identify(self) -> None:
        try:
            self.previous = identify(self.ctx, self.link_info).previous
        except WrongDeviceError:
            self.wrong_device = True
            raise

    def _countdown(self) -> Estimate:
        """Settle, align and the stages; a bump restarts the still run (settle and align again,
        then redo the stage) as the profile says. A pose plan has its own (:mod:`.plan_run`)."""
        ctx, cfg = self.ctx, self.config
        assert ctx.lab is not None
        if cfg.plan is not None:
            return self.plan_countdown.run()
        ident = self.view.identity
        est = make_estimator(
            cfg.estimator, ctx.lab, self.site, ctx.dt, cfg.countdown, (ident["dv_lsb"], ident["dth_lsb"]),
            wander=self.profile.noise.wander, gyro_prior=cfg.gyro_prior, accel_prior=cfg.accel_prior,
            prior_check=cfg.prior == "history",
        )
        k = 1
        need_align = True
        self.noise_gate.start()
        self.stream.watch()  # a restart from here on ends the session
        while k <= cfg.stages:
            try:
                if need_align:
                    self.settle.run()
                    self.still.align(est)
                    need_align = False
                self.still.stage(est, k)
                k += 1
            except Motion as m:
                self.still.restart_after(m)
                need_align = True  # the block may have turned: settle and align again, then redo the stage
        return self.still.finish(est)

    def _review(self, lost_before: int) -> Review:
        """The go/no-go: the estimate against the profile's limits, then what the link supervision
        saw, the noise gate and the block's history; shown and said."""
        assert self.estimate is not None
        self.ctx.phase("review", "go/no-go")
        verdict = review(
            self.estimate,
            self.profile.review,
            self.link.stats.lost - lost_before,  # lost during this session's stream
            self.view.fault_samples,
            write_unobservable=self.config.write_unobservable,
        )
        verdict = self._supervision_verdict(verdict)
        verdict = self.noise_gate.verdict(verdict, self.estimate)
        if self.history_check is not None:
            verdict = self.history_check(self.view.identity, self.estimate, verdict)
        self.verdict = verdict
        self.view.verdict = "GO" if verdict.go else "NO-GO"
        self.view.reasons = verdict.reasons
        self._event(
            "review",
            go=verdict.go,
            reasons=verdict.reasons,
            items=[asdict(it) for it in verdict.items],
            warnings=self.noise_warnings,  # the noise gate's: a figure short of certain, a bias that moved
        )
        return verdict

    def _supervision_verdict(self, verdict: Review) -> Review:
        """The review, made a NO-GO by what the link supervision saw during the session
        (:meth:`StreamReader.supervision_reasons`)."""
        reasons = self.stream.supervision_reasons()
        if not reasons:
            return verdict
        return replace(verdict, go=False, reasons=[*verdict.reasons, *reasons])

    def _confirm_write(self, verdict: Review) -> None:
        """The operator's yes, asked while the stream is read (:func:`.confirm.confirm_write`)."""
        terms = None if self.scale is None else scale_dict(self.scale, self.estimate, self.config.fold)["terms"]
        monitor = self.still.monitor if self.lab is not None else None  # the stages' monitor goes on
        confirm_write(self.ctx, verdict, self.confirm, self.previous, terms, monitor, self.confirm_cancel)

    # --- the whole session -----------------------------------------------------------------
    def run(self) -> SessionResult:
        """Run to the end; never raises for the outcomes of :mod:`sinsbench.session.result`'s
        statuses (Ctrl-C included)."""
        status, message = STATUS_ABORTED, ""
        try:
            self._identify()
            self.ctx.phase("stream", "starting the stream")
            self.link.start_stream()
            self.stream.started()
            lost_before = self.stream.lost_before or 0
            self.estimate, self.scale = choose_scale(self.ctx, self._countdown())
            verdict = self._review(lost_before)
            if not verdict.go:
                status, message = STATUS_NO_GO, "NO-GO: nothing was written. " + "; ".join(verdict.reasons)
            else:
                if not self.config.yes:
                    self._confirm_write(verdict)
                outcome = self.writer.run(verdict, self.estimate, self.previous, self.scale)
                status = write_status(outcome)
                message = outcome.message
        except CertainNoGo as exc:
            # what the link supervision saw (reserved status bits, late samples, a lost heartbeat)
            # is said too: it is often why the samples were unfit or lost
            self.verdict = self._supervision_verdict(Review(False, [], exc.reasons))
            reasons = self.verdict.reasons
            self.view.verdict, self.view.reasons = "NO-GO", reasons
            self._event("review", go=False, reasons=reasons, items=[], early=True)
            status = STATUS_NO_GO
            message = "NO-GO, the countdown ended early: nothing was written. " + "; ".join(reasons)
            message += previous_note(self.previous)
        except (SessionAborted, KeyboardInterrupt) as exc:
            status, message = STATUS_ABORTED, str(exc) or "aborted by the operator (Ctrl-C)"
            if self.outcome is None and not isinstance(exc, NothingWritten):  # a step that said so
                message += "; nothing was written" + previous_note(self.previous)
        except WrongDeviceError as exc:
            status, message = STATUS_LINK_ERROR, f"{exc}; nothing was written"
        except ParameterError as exc:
            status, message = STATUS_LINK_ERROR, f"{exc}; nothing was written" if self.outcome is None else str(exc)
        except (LinkError, OSError) as exc:
            status, message = STATUS_LINK_ERROR, f"{exc}; nothing was written" if self.outcome is None else str(exc)
        if self.outcome is not None and self.outcome.unverified:
            status = STATUS_UNVERIFIED  # the block applies nothing, or its state is unknown: never "rolled back"
        self.view.status = status
        self.view.message = message
        self.view.expect_data = False
        result = self._result(status, message)
        self._event("result", status=status, message=message)
        close_record(self.ctx, result)
        return result

    def _result(self, status: str, message: str) -> SessionResult:
        still = self.still
        return build_result(
            self.ctx, status, message,
            wrong_device=self.wrong_device,
            noise=self.noise,
            plan=self.plan,
            turntable=self.turntable,
            turns=self.turns,
            estimate=self.estimate,
            verdict=self.verdict,
            outcome=self.outcome,
            scale=self.scale,
            temperatures=[still.t_align, *still.t_stages],
            temperature_end_c=still.t_end,
            warm_rate=self.settle.warm_rate,
        )
