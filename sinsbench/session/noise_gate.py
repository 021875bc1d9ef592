"""The noise gate of a session: :class:`NoiseGate` feeds the session's own still data to the live
noise figures (:class:`~sinsbench.session.review.NoiseMonitor`), ends the countdown at once on a
NO-GO that is certain at the profile's confidence, and at the review adds its reasons and its
warnings (a figure short of certain, the stages' χ² consistency, a bias that may wander beyond the
profile's spec). The method is in docs/method.md."""

from __future__ import annotations

from dataclasses import replace

from sinsbench.estimators.base import Estimate
from sinsbench.estimators.batch.prior_check import fallback_messages
from sinsbench.protocol.samples import SampleBatch
from sinsbench.session.context import SessionContext
from sinsbench.session.outcomes import CertainNoGo
from sinsbench.session.review import NoiseMonitor, Review, wander_warnings

__all__ = ["NOISE_HOLD_S", "NoiseGate"]

NOISE_HOLD_S = 5.0
"""Seconds of a stage's newest data the noise gate holds back until the motion check has seen
them (a bump restarts the stage; it must not read as a noisy block)."""


class NoiseGate:
    """The session's noise, measured as the still data come (``monitor`` is None until
    :meth:`start`), and what it makes of the review."""

    def __init__(self, ctx: SessionContext) -> None:
        self.ctx = ctx
        self.monitor: NoiseMonitor | None = None
        self.warnings: list[str] = []  # said at the review, and in its event

    def start(self) -> NoiseMonitor:
        """Start measuring (at the countdown's start, once the sample period is known)."""
        self.monitor = NoiseMonitor(self.ctx.dt, self.ctx.profile.noise)
        return self.monitor

    def feed(self, b: SampleBatch, stage: int, hold: bool = False) -> None:
        """Feed the live noise figures (the view's noise line) with a piece of stage ``stage``
        (0: the alignment); ``hold``: keep all of it until :meth:`release`. A NO-GO of the noise
        gate that is certain at the profile's confidence ends the countdown (unless ``run_to_end``)."""
        if self.monitor is None:
            return
        if self.monitor.feed(*self.ctx.stream.raw(b), stage=stage, hold_s=None if hold else NOISE_HOLD_S):
            self._show()

    def release(self) -> None:
        """The held data passed the motion check: count them, read the figures, gate."""
        if self.monitor is None:
            return
        self.monitor.release()
        if self.monitor.evaluate():
            self._show()

    def reset(self) -> None:
        """A new still run (after a bump): its noise and stages are measured afresh."""
        if self.monitor is not None:
            self.monitor.reset()

    def _show(self) -> None:
        assert self.monitor is not None
        self.ctx.view.noise = self.monitor.rows
        if self.monitor.reasons and not self.ctx.config.run_to_end:
            raise CertainNoGo(self.monitor.certain_no_go())

    def verdict(self, verdict: Review, estimate: Estimate | None) -> Review:
        """The review with the noise gate's reasons (a NO-GO) and its warnings (said, as events):
        a figure only above its spec by less than the confidence, the χ² consistency test of the
        stages (a bias that moved: a warning), and the batch fit's finding that a group's bias
        wanders beyond the profile's wander spec (a warning)."""
        ctx, noise = self.ctx, self.monitor
        warnings = []
        if noise is not None:
            noise.release()
            noise.evaluate()
            ctx.view.noise = noise.rows
            warnings += noise.warnings
            c = noise.consistency(ctx.config.stage_seconds)
            if c is not None and c.flagged:
                warnings.append(c.message())
        warnings += wander_warnings(estimate, ctx.profile.noise.wander)
        warnings += fallback_messages(estimate.history_prior if estimate is not None else None)
        for w in warnings:
            ctx.event("warning", message=w)
        self.warnings = warnings  # said again in the review event
        ctx.view.warnings = warnings  # and on the console, in the review and the outcome
        if noise is None or not noise.reasons:
            return verdict
        return replace(verdict, go=False, reasons=[*verdict.reasons, *noise.reasons])
