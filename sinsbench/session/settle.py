"""The settle step of a session: wait for the spin motor, the warm-up (the temperature's rate
against the profile's) and a still block, then check the pose against the site on that first still
window (gravity's magnitude, an azimuth reference axis off the vertical), before any alignment.
:class:`Settle` keeps what the later steps take from the still window."""

from __future__ import annotations

import numpy as np

from sinsbench.core.earth import W_IE
from sinsbench.core.motion import check_motion
from sinsbench.core.pose_check import check_still_pose
from sinsbench.protocol.samples import STATUS_SPIN_MOTOR, STATUS_WARM_UP, SampleBatch
from sinsbench.session.context import SessionContext
from sinsbench.session.identify import write_meta
from sinsbench.session.outcomes import SessionAborted

__all__ = ["Settle"]


class Settle:
    """The settle step; after each :meth:`run` it holds the still window's mean specific force
    ``still_f_b`` (m/s², body axes) and increment scatter per sample ``still_noise`` (m/s, rad), and
    ``warm_rate``, the temperature's rate (°C/s) when the warm-up was judged over (None: not judged)."""

    def __init__(self, ctx: SessionContext) -> None:
        self.ctx = ctx
        self.still_f_b: np.ndarray | None = None
        self.still_noise = (0.0, 0.0)
        self.warm_rate: float | None = None
        self._no_temperature_said = False

    def run(self) -> None:
        """Wait for the spin motor, warm-up and a still block, then check the pose against the
        site on that first still window (:meth:`check_pose`), before any alignment. The timer
        counts the still, ready samples gathered so far: it only goes back to 0 when the block
        moves or is not ready, and says so."""
        ctx = self.ctx
        cfg = ctx.config
        ctx.view.align_samples = round(cfg.align_seconds * ctx.view.rate_hz)  # for the T-minus
        ctx.view.stage_samples = cfg.countdown.stage_samples(ctx.dt)
        # "still" only after a real check: two of the detector's windows, long against sway periods
        settle_s = max(ctx.config.settle_seconds, 2 * ctx.profile.review.motion_window_s)
        need = max(round(settle_s * ctx.view.rate_hz), 1)
        ctx.phase("settle", "waiting for the gyros to spin up and the block to be still", need)
        limits = ctx.profile.review
        waited = 0
        warming = 0  # still, ready samples spent waiting for the warm-up
        window: list[SampleBatch] = []
        live = {"base": 0, "got": 0, "ready": True}
        busy = STATUS_SPIN_MOTOR | STATUS_WARM_UP

        def progress(piece: SampleBatch) -> None:
            live["got"] += len(piece)
            if np.any(piece.status & busy):
                live["ready"] = False
            ctx.view.phase_done = min(live["base"] + live["got"], need) if live["ready"] else 0

        while True:
            b, _ = ctx.stream.take(max(round(ctx.view.rate_hz), 1), progress, progress=False)
            waited += len(b)
            ready = not np.any(b.status & busy)
            if not ready:
                ctx.view.message = "waiting for the gyros to spin up and the block to warm up"
            window = [*window, b] if ready else []
            data = SampleBatch.concat(window)
            if len(data) >= need:
                DV, DTH = ctx.stream.compensated(data[-need:])
                f_ref = DV.mean(0) / ctx.dt
                m = check_motion(DV, DTH, ctx.dt, limits.still, w_earth=W_IE)  # |Earth rate|: any azimuth
                ctx.view.still = not m.moving
                if not m.moving:
                    if self._warm(warming):
                        self.check_pose(f_ref)
                        self.still_f_b = f_ref
                        self.still_noise = (float(np.std(DV, 0).mean()), float(np.std(DTH, 0).mean()))
                        return
                    window = [data[-need:]]  # still: the wait is the warm-up's, not the settle's
                    warming += len(b)
                    waited -= len(b)
                else:
                    window = []
                    ctx.view.message = f"the block is moving ({m.reason}): waiting for it to be still"
            live["base"], live["got"], live["ready"] = min(sum(len(w) for w in window), need), 0, True
            ctx.view.phase_done = live["base"]
            if waited * ctx.dt > ctx.config.settle_timeout_s:
                raise SessionAborted(f"the block was not still and ready within {ctx.config.settle_timeout_s:g} s")

    def _warm(self, warming: int) -> bool:
        """Whether the block's temperature has settled: |dT/dt| over the profile's window at most its
        ``temperature.max_rate_c_per_min`` (True, said once, when the link carries no temperature).
        ``warming``: still samples spent waiting for it so far; past the profile's
        ``warm_up_timeout_s`` the session aborts naming the rate. On the way: the view's message and
        a ``warm-up`` event every 10 s of waiting; at the end a ``temperature`` event with |T − T_lab|."""
        ctx = self.ctx
        tl = ctx.profile.temperature
        track = ctx.stream.temperature
        if track.last_c is None:
            if not self._no_temperature_said:
                self._no_temperature_said = True
                ctx.event("warning", message="the link carries no temperature: the warm-up is not checked")
            return True
        rate = track.rate(tl.window_s)
        v = ctx.view
        v.temperature_rate_c_per_min = None if rate is None else rate * 60.0
        waited_s = warming * ctx.dt
        if rate is not None and abs(rate) <= tl.max_rate:
            t = track.last_c
            ctx.event(
                "temperature",
                temperature_c=t,
                rate_c_per_min=rate * 60.0,
                lab_c=tl.lab_c,
                from_lab_c=abs(t - tl.lab_c),
                waited_s=waited_s,
            )
            self.warm_rate = rate
            return True
        shown = "measuring" if rate is None else f"{rate * 60.0:+.3f} °C/min"
        v.message = (
            f"waiting for the block to warm up: dT/dt {shown} (at most ±{tl.max_rate * 60.0:g} °C/min), "
            f"T {track.last_c:.2f} °C, {waited_s:.0f} of {tl.timeout_s:g} s"
        )
        if rate is not None and int(waited_s // 10) != int((waited_s - ctx.dt * ctx.view.rate_hz) // 10):
            ctx.event("warm-up", temperature_c=track.last_c, rate_c_per_min=rate * 60.0, waited_s=waited_s)
        if waited_s > tl.timeout_s:
            raise SessionAborted(
                f"the block did not warm up within {tl.timeout_s:g} s: its temperature still changes by "
                f"{shown} over {tl.window_s:g} s (at most ±{tl.max_rate * 60.0:g} °C/min, the profile's "
                "temperature.max_rate_c_per_min)"
            )
        return False

    def check_pose(self, f_b: np.ndarray) -> None:
        """Refuse a pose the site cannot describe, from the mean specific force ``f_b`` (m/s², body
        axes) of the first still window, and take its reference axis (``core/pose_check.py``); when
        the pose chose the axis, the site changes and the record's meta is written again."""
        ctx = self.ctx
        pose = check_still_pose(ctx.site, f_b, ctx.profile.review.f_limit)
        ctx.event("pose", **pose.event())
        if pose.error is not None:
            raise SessionAborted(str(pose.error))
        if pose.reference_axis_chosen:  # the record says the axis the estimate refers to
            ctx.site = pose.site
            write_meta(ctx)
