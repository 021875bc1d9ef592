"""The end of a session: :func:`build_result` makes the typed result (:class:`~.result.SessionResult`,
the schema of ``result.json``) from what the steps of a finished session hold, and
:func:`close_record` reads the block back into ``coefficients-after.toml`` and writes
``result.json``."""

from __future__ import annotations

from typing import TYPE_CHECKING

from sinsbench.core.coefficients import Corrections
from sinsbench.core.pose_check import gravity_dict
from sinsbench.estimators.base import Estimate
from sinsbench.session.context import SessionContext
from sinsbench.session.poses import TurnCheck
from sinsbench.session.result import LinkCounts, ReviewSummary, SessionResult, TemperatureResult, WrittenResult
from sinsbench.session.review import NoiseMonitor, Review, wander_beyond_dict
from sinsbench.session.scale_choice import scale_dict
from sinsbench.session.writeback import ScaleWrite, WriteOutcome
from sinsbench.turntable import Turntable

if TYPE_CHECKING:
    from sinsbench.core.plan import Plan

__all__ = ["build_result", "close_record"]


def build_result(
    ctx: SessionContext,
    status: str,
    message: str,
    *,
    wrong_device: bool,
    noise: NoiseMonitor | None,
    plan: Plan | None,
    turntable: Turntable | None,
    turns: list[TurnCheck],
    estimate: Estimate | None,
    verdict: Review | None,
    outcome: WriteOutcome | None,
    scale: ScaleWrite | None,
    temperatures: list[tuple[float, int]],
    temperature_end_c: float | None,
    warm_rate: float | None,
) -> SessionResult:
    """The result of a session that ended with ``status`` and ``message``. ``temperatures``: the
    temperature sum (°C) and count over the alignment and each stage used; ``temperature_end_c``:
    the last of the countdown's data (None: none); ``warm_rate``: °C/s when the warm-up was judged
    over (None: not judged)."""
    view, cfg = ctx.view, ctx.config
    out = SessionResult(
        signal=ctx.signal,
        status=status,
        message=message,
        estimator=cfg.estimator,
        block=view.identity,
        link=LinkCounts.from_stats(ctx.link.stats),
        wrong_device=wrong_device,
        motion_events=view.motion_events,
        restarts=view.restarts,
        fault_samples=view.fault_samples,
        windows=ctx.windows,
        record=str(ctx.record.folder) if ctx.record is not None else None,
    )
    if noise is not None and noise.samples:
        out.extra["noise"] = noise.to_dict(cfg.stage_seconds)
    out.extra["wander_spec"] = ctx.profile.noise.wander.described()  # what the estimator was given
    out.extra["gravity"] = gravity_dict(ctx.site)  # its error is in the vertical f_b, not a bias
    if plan is not None:
        out.extra["plan"] = {
            "name": plan.name,
            "dwells": [{"label": d.label, "stages": d.stages} for d in plan.dwells],
            "turntable": None if turntable is None else turntable.name,
            "turns": [t.to_dict() for t in turns],
        }
    if estimate is not None:
        out.set_estimate(estimate, verdict.to_write if verdict is not None else Corrections())
        if estimate.temperature_term is not None:  # the batch fit's thermal term, or its fallback
            out.extra["temperature_term"] = estimate.temperature_term
        beyond = wander_beyond_dict(estimate)  # the batch fit's weight on a wander beyond the spec
        if beyond is not None:
            out.extra["wander_beyond_spec"] = beyond
        if estimate.history_prior is not None:  # the history's prior against the data, kept or dropped
            out.extra["history_prior"] = estimate.history_prior
        if scale is not None:
            out.extra["scale_factors"] = scale_dict(scale, estimate, cfg.fold)
    n_t = sum(n for _, n in temperatures)
    if n_t or ctx.stream.temperature.last_c is not None:
        tl = ctx.profile.temperature
        out.temperature = TemperatureResult(
            sum(x for x, _ in temperatures) / n_t if n_t else None,
            temperature_end_c if temperature_end_c is not None else ctx.stream.temperature.last_c,
            tl.lab_c,
            None if warm_rate is None else warm_rate * 60.0,
        )
    if verdict is not None:
        out.review = ReviewSummary(verdict.go, verdict.reasons)
        if outcome is not None:
            o = outcome
            out.written = WrittenResult(
                verdict.to_write, o.ok, o.rolled_back, o.holds, o.holds_set, o.unverified, o.interrupted
            )
    return out


def close_record(ctx: SessionContext, result: SessionResult) -> None:
    """The record's end: the block read back (``coefficients-after.toml``; a block that cannot be
    read is said in the record), the CAN capture stopped, ``result.json`` written."""
    if ctx.record is None:
        return
    try:
        cs = ctx.link.read_coefficients()
        corr = ctx.link.read_corrections()
        ctx.record.coefficients("after", cs, *corr)
    except Exception as exc:
        ctx.record.event({"event": "warning", "message": f"could not read the block back: {exc}"})
    logger = ctx.record.can_logger
    if logger is not None:
        ctx.link.stop_capture(logger)
    ctx.record.result(result.to_dict())
