"""One turn between a plan's poses, as a session step: :class:`Turn` tells the operator the next
pose, drives the turntable (if any), reads the stream through the slew (motion expected, not a
fault) until it has ended and the block is still after it, then measures the turn the block's own
gyros made and checks it against the plan (:mod:`sinsbench.session.poses`), and the pose's gravity
against the site's. The slew's progress is :class:`SlewWatch`, its state a :class:`SlewState`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from sinsbench.core.alignment import Alignment
from sinsbench.core.attitude import rotation_vector
from sinsbench.core.motion import MotionMonitor, check_motion
from sinsbench.core.pose_check import PoseError, check_gravity
from sinsbench.estimators.dwells import (
    MeasuredTurn,
    PlanConfig,
    PoseNotReachedError,
    Tie,
    commanded_ties,
    measure_turn,
)
from sinsbench.protocol.samples import SampleBatch
from sinsbench.session.context import SessionContext
from sinsbench.session.poses import TurnCheck, check_turn, integrate_turn, measurement_sigma_t, turn_text
from sinsbench.session.stops import NothingWritten
from sinsbench.turntable import Turntable

if TYPE_CHECKING:
    from sinsbench.core.plan import Dwell, Plan

__all__ = ["TURN_SHOWN_SHARE", "SlewState", "SlewWatch", "Turn"]

TURN_SHOWN_SHARE = 0.5
"""Share of a plan's commanded turn the stream must show turning (rad swept in the pieces read as
turning) before the slew counts as seen."""
PIECE_S = 0.25
"""Seconds of samples read at a time through a slew."""


class SlewState(Enum):
    """Where a slew is, as the stream shows it."""

    SLEWING = "slewing"  # not yet ended (or the block still turns): waiting for the slew to end
    SETTLING = "settling"  # ended: waiting for settle_seconds of stillness after it


_SHOWN = {SlewState.SLEWING: "waiting for the slew to end", SlewState.SETTLING: "the slew has ended: settling"}


@dataclass
class SlewWatch:
    """The stream through a slew, counted in samples read since the turn was told.

    The slew has ended when the stream has shown it and is still after it (a table's word alone is
    not enough: the samples read may lag the table by what the link holds queued); a stream that
    shows no turn for ``timeout_s`` after the table's "done" (or, with no table, after the operator
    was told) is measured as it is: a pose not reached. The stream has shown the slew once it
    turned through :data:`TURN_SHOWN_SHARE` of the commanded ``angle`` (rad): a nudge or a noisy
    gyro's few "turning" pieces read before the slew (queued behind them) are not it.

    Attributes:
        got: samples read; last_turning: the end of the last turning piece (-1: none);
        table_done: samples read when the table said done (with no table: at once; -1: not yet);
        swept: rad turned through in the turning pieces.
    """

    angle: float
    dt: float
    timeout_s: float
    got: int = 0
    last_turning: int = -1
    table_done: int = -1
    swept: float = 0.0

    def feed(self, n: int, turned_rad: float | None, table_done: bool) -> None:
        """A piece of ``n`` samples, through which the block turned ``turned_rad`` (None: read as
        still); ``table_done``: the turntable (if any) has just said its move is done."""
        self.got += n
        if turned_rad is not None:
            self.last_turning = self.got
            self.swept += turned_rad
        if self.table_done < 0 and table_done:
            self.table_done = self.got

    @property
    def ended(self) -> bool:
        """Whether the slew has ended (the stream showed it, or the table's wait timed out)."""
        shown = self.last_turning >= 0 and self.swept >= TURN_SHOWN_SHARE * self.angle
        return self.table_done >= 0 and (shown or (self.got - self.table_done) * self.dt > self.timeout_s)

    @property
    def still_from(self) -> int:
        """The sample from which the block should be still (-1: the slew has not ended)."""
        return max(self.last_turning, self.table_done) if self.ended else -1

    def state(self, turning: bool) -> SlewState:
        """The slew's state after a piece read as ``turning`` or not."""
        return SlewState.SLEWING if not self.ended or turning else SlewState.SETTLING

    def late(self, slew_s: float) -> bool:
        """Whether the wait is over: never still ``timeout_s`` after the slew ended, or (before the
        table said done) ``timeout_s`` past the slew's own ``slew_s`` seconds."""
        still_from = self.still_from
        if still_from >= 0:
            return (self.got - still_from) * self.dt > self.timeout_s
        return self.table_done < 0 and self.got * self.dt > self.timeout_s + slew_s


class Turn:
    """Into dwell ``i`` (0-based) of ``plan``; after :meth:`run`, ``check`` is the measured turn
    against the plan's, and ``monitor`` the stillness the new pose's stages are judged against
    (its own still window, the net-turn test's history)."""

    def __init__(self, ctx: SessionContext, plan: Plan, i: int, dwell: Dwell, turntable: Turntable | None) -> None:
        self.ctx, self.plan, self.i, self.dwell, self.turntable = ctx, plan, i, dwell, turntable
        self.check: TurnCheck | None = None
        self.monitor: MotionMonitor | None = None
        self.measured: MeasuredTurn | None = None

    def run(self, C_prev: np.ndarray, al: Alignment, turns: list[TurnCheck]) -> np.ndarray:
        """Tell the next pose, drive the turntable (if any), read the stream through the slew, wait
        for it to end and for ``settle_seconds`` of stillness after it, then measure the turn the
        block made from every sample since the last stage
        (:func:`~sinsbench.session.poses.integrate_turn`), append its check to ``turns`` and check
        it against the turns the plan commands (:func:`~sinsbench.estimators.dwells.commanded_ties`:
        as the console says it or about the block's own axis, the nearer; :class:`PoseNotReachedError`
        beyond its σ); ``measured`` is the turn for the plan fit. ``C_prev``: the attitude of the
        pose before; returns the measured attitude of the new pose."""
        ctx, dwell, tt, i = self.ctx, self.dwell, self.turntable, self.i
        assert dwell.turn_t is not None
        cfg, lim = ctx.config, ctx.profile.review
        turn = np.asarray(dwell.turn_t, dtype=float)
        self._tell(turn, C_prev)
        if tt is not None:  # told the block time of the last sample read: the session's present (Turntable.move)
            stages = ctx.windows.stages
            tt.move(turn, cfg.slew_rate_rad_s, at_s=stages[-1].last[1] * 1e-6 if stages else None)
        parts, DVw, DTHw = self._through_slew(turn)
        f_ref, w_ref = DVw.mean(0) / ctx.dt, DTHw.mean(0) / ctx.dt
        data = SampleBatch.concat(parts)
        seconds = len(data) * ctx.dt
        _, DTH = ctx.stream.compensated(data)
        arw = float(np.max(np.std(DTHw, axis=0))) / math.sqrt(ctx.dt)
        self.measured = measure_turn(DTH, ctx.dt, arw)
        measured, C_new = integrate_turn(DTH, ctx.dt, C_prev, ctx.site.w_ie_t(), self.measured.R_b)
        sig = measurement_sigma_t(measured, seconds, arw, al.tilt_sigma_rad, al.azimuth_sigma_rad)
        check = self.check = self._check(measured, sig, seconds, C_prev)
        turns.append(check)
        reported = None if tt is None else tt.angles.tolist()
        ctx.event("turned", label=dwell.label, turntable_reported_t_rad=reported, gyro_turn=self.measured.to_dict(),
                  **check.to_dict())  # fmt: skip
        if not check.reached:  # the plan fit's error, with what the block's gyros measured through the slew
            raise PoseNotReachedError(i, dwell.label, check)
        try:
            check_gravity(float(np.linalg.norm(f_ref)), ctx.site, lim.f_limit)
        except PoseError as exc:
            raise NothingWritten(f"pose {i + 1}: {exc}; nothing was written") from None
        self.monitor = MotionMonitor(ctx.dt, f_ref, w_ref, lim.still)
        self.monitor.seed(DVw, DTHw)
        return C_new

    def _check(self, measured: np.ndarray, sig: np.ndarray, seconds: float, C_prev: np.ndarray) -> TurnCheck:
        """The measured turn against each turn the plan commands from ``C_prev``; the nearer in σ."""
        dwell, i = self.dwell, self.i

        def check(tie: Tie, cov: np.ndarray) -> TurnCheck:
            planned = rotation_vector(tie.predict(C_prev) @ C_prev.T)
            across = sig if self.plan.mount_sigma_rad is None else np.hypot(sig, np.sqrt(np.diag(cov)))
            return check_turn(i, planned, dwell.turn_sigma_rad, measured, across, seconds)

        ties = commanded_ties(self.plan, i, C_prev, PlanConfig().estimated_turn_tolerance_rad)
        return min((check(tie, cov) for tie, cov in ties), key=lambda c: c.distance)

    def _tell(self, turn: np.ndarray, C_prev: np.ndarray) -> None:
        """The next pose, on the view and as a ``turn`` phase and a ``next-pose`` event."""
        ctx, dwell, tt = self.ctx, self.dwell, self.turntable
        words = turn_text(turn, C_prev)
        who = f"the {tt.name} turntable turns the block" if tt is not None else "turn the launcher"
        ctx.view.dwell = self.i + 1
        ctx.view.pose = f"next pose: {self.i + 1} of {self.plan.poses} ({dwell.label}): {who} {words}"
        ctx.phase("turn", ctx.view.pose)
        ctx.event("next-pose", dwell=self.i + 1, label=dwell.label, turn_t_rad=turn, message=ctx.view.pose,
                  turntable=None if tt is None else tt.name)

    def _through_slew(self, turn: np.ndarray) -> tuple[list[SampleBatch], np.ndarray, np.ndarray]:
        """Read the stream until the slew has ended and ``settle_seconds`` after it are still (at
        most Earth rate plus the profile's motion rate); returns every piece read and the still
        window's compensated increments (m/s, rad). A wait past the settle timeout aborts."""
        ctx, tt = self.ctx, self.turntable
        cfg, lim = ctx.config, ctx.profile.review
        rate = ctx.view.rate_hz
        piece = max(round(rate * PIECE_S), 1)
        need = max(round(cfg.settle_seconds * rate), 1)
        w_earth = float(np.linalg.norm(ctx.site.w_ie_t()))
        slew_s = float(np.linalg.norm(turn)) / cfg.slew_rate_rad_s
        parts: list[SampleBatch] = []
        watch = SlewWatch(float(np.linalg.norm(turn)), ctx.dt, cfg.settle_timeout_s)
        while True:
            b, _ = ctx.stream.take(piece, ctx.stream.count_faults, progress=False)
            parts.append(b)
            DTH = ctx.stream.compensated(b)[1]
            turning = float(np.linalg.norm(DTH.sum(0))) / (len(b) * ctx.dt) > w_earth + lim.motion_rate
            ctx.view.still = not turning
            table_done = watch.table_done < 0 and (tt is None or tt.wait_done(0.0))  # asked until it says done
            watch.feed(len(b), float(np.linalg.norm(DTH.sum(0))) if turning else None, table_done)
            ctx.view.message = f"{ctx.view.pose} — " + _SHOWN[watch.state(turning)]
            still_from = watch.still_from
            if still_from >= 0 and watch.got - still_from >= need:
                DVw, DTHw = ctx.stream.compensated(SampleBatch.concat(parts[-(need // piece + 2) :])[-need:])
                w_ref = DTHw.mean(0) / ctx.dt
                m = check_motion(DVw, DTHw, ctx.dt, lim.still, w_earth=w_earth)
                ctx.view.still = not m.moving
                if not m.moving and float(np.linalg.norm(w_ref)) <= w_earth + lim.motion_rate:
                    return parts, DVw, DTHw
            if watch.late(slew_s):
                why = "the turntable never said its move was done" if still_from < 0 else "it was never still after it"
                raise NothingWritten(
                    f"pose {self.i + 1} of plan {self.plan.name}: {why} (within {cfg.settle_timeout_s:g} s, "
                    "the session's settle timeout); nothing was written"
                )
