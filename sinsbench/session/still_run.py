"""The still data of a session's countdown: :class:`StillRun` takes the alignment window and each
stage from the stream, watches them for stillness (:class:`~sinsbench.core.motion.MotionMonitor`,
against the alignment or a later pose's still window), feeds the noise gate and hands the raw
increments to the estimator piece by piece as they come (the estimator keeps what it needs of
them, the session holds no stage); it keeps the temperatures the estimate used (where the record
needs them, :class:`StageKeys`), and a bump's restart."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import Alignment
from sinsbench.core.coefficients import Corrections
from sinsbench.core.motion import MotionMonitor, check_motion
from sinsbench.estimators.base import Estimate, Estimator, StageResult
from sinsbench.protocol.samples import SampleBatch
from sinsbench.session.context import SessionContext
from sinsbench.session.noise_gate import NoiseGate
from sinsbench.session.outcomes import Motion, SessionAborted
from sinsbench.session.stream import window

__all__ = ["StillRun"]


def _temperature_sum(temperature_c: NDArray[np.float64]) -> tuple[float, int]:
    """The sum (°C) and the count of the temperatures the link carried (NaN: none)."""
    ok = np.isfinite(temperature_c)
    return float(temperature_c[ok].sum()), int(ok.sum())


class StageKeys:
    """What the record keeps of a stage's samples where its capture does not carry the
    temperature (CAN): each sample's sequence and block time and the temperature the estimator
    was given (14 B a sample), written once the stage is taken whole (a stage a bump restarts
    leaves nothing). The samples themselves go to the estimator as they come; nothing here holds
    them.

    Args:
        n: the stage's samples.
    """

    def __init__(self, n: int) -> None:
        self.seq = np.empty(n, dtype=np.uint16)
        self.time_us = np.empty(n, dtype=np.uint32)
        self.temperature_c = np.empty(n)
        self.n = 0

    def add(self, b: SampleBatch) -> None:
        """Append a piece (no more than the stage holds)."""
        a, done = self.n, self.n + len(b)
        self.seq[a:done], self.time_us[a:done], self.temperature_c[a:done] = b.seq, b.time_us, b.temperature_c
        self.n = done


class StillRun:
    """The alignment and the stages of a countdown.

    Attributes:
        monitor: the stillness of the stages, from the alignment on (a later pose's after its turn).
        t_align, t_stages: temperature sum (°C) and count over the alignment and each stage used.
        t_end: the last temperature of the countdown's data, °C (None: none carried).
    """

    def __init__(self, ctx: SessionContext, noise: NoiseGate) -> None:
        self.ctx = ctx
        self.noise = noise
        self.monitor: MotionMonitor | None = None
        self.t_align = (0.0, 0)
        self.t_stages: list[tuple[float, int]] = []
        self.t_end: float | None = None

    def align(self, est: Estimator) -> Alignment:
        """The coarse alignment on ``align_seconds`` of still data (a bump: :class:`Motion`), its
        azimuth referred to the axis the settle took (the estimator chooses none of its own); the
        stages' stillness is judged against it from here."""
        ctx = self.ctx
        n = round(ctx.config.align_seconds * ctx.view.rate_hz)
        ctx.phase("align", f"coarse alignment on {ctx.config.align_seconds:g} s of still data", n)

        def check(piece: SampleBatch) -> None:
            ctx.stream.count_faults(piece)
            self.noise.feed(piece, 0, hold=True)  # counted once the motion check has passed it

        b, start = ctx.stream.take(n, check)
        dv, dth = ctx.stream.raw(b)
        DV, DTH = ctx.stream.compensated(b)
        lim = ctx.profile.review
        m = check_motion(DV, DTH, ctx.dt, lim.still)
        if m.moving:
            raise Motion(f"motion during the alignment (at {m.first_window} s: {m.reason})")
        self.noise.release()
        # the reference axis the settle's (named, or chosen from the settle's pose: check_pose gives it)
        al = est.align(dv, dth, b.temperature_c, ctx.site.reference_axis_b)
        self._keep_temperature(b)
        self.t_align, self.t_stages = _temperature_sum(b.temperature_c), []
        # the stages are judged against the alignment, whose attitude history the net-turn test continues
        self.monitor = MotionMonitor(ctx.dt, al.specific_force_b, al.angular_rate_b, lim.still)
        self.monitor.seed(DV, DTH)
        ctx.windows.align.append(window(b, start))
        ctx.event(
            "aligned",
            method=al.method,
            azimuth_deg=float(np.degrees(al.azimuth_rad)),
            azimuth_sigma_deg=float(np.degrees(al.azimuth_sigma_rad)),
            tilt_sigma_deg=float(np.degrees(al.tilt_sigma_rad)),
        )
        return al

    def stage(self, est: Estimator, k: int) -> StageResult:
        """Countdown stage ``k`` (1-based): its samples, watched for stillness (a bump:
        :class:`Motion`), previewed every mark, then the estimator's stage."""
        ctx = self.ctx
        n = est.stage_samples()
        ctx.view.stage = k
        ctx.phase(f"stage {k}", f"countdown stage {k} of {ctx.view.stages}", n)
        al = est.alignment
        assert al is not None
        # the samples go to the estimator as they come; the record's keys where it needs them
        keys = StageKeys(n) if self._record_keeps_temperature() else None
        taken = [0, 0]  # samples taken, at the last preview
        t_sum: list[tuple[float, int]] = []  # per piece
        t_last: list[float] = []
        monitor = self.monitor
        assert monitor is not None

        def check(b: SampleBatch) -> None:
            ctx.stream.count_faults(b)
            m = monitor.feed(*ctx.stream.compensated(b))
            ctx.view.still = not m.moving
            if m.moving:
                raise Motion(f"motion in stage {k}: {m.reason}")
            est.feed_stage(*ctx.stream.raw(b), b.temperature_c)
            if keys is not None:
                keys.add(b)
            t_sum.append(_temperature_sum(b.temperature_c))
            t_ok = b.temperature_c[np.isfinite(b.temperature_c)]
            if t_ok.size:
                t_last[:] = [float(t_ok[-1])]
            taken[0] += len(b)
            self.noise.feed(b, k)
            if taken[0] - taken[1] >= ctx.view.rate_hz * ctx.config.mark_seconds:
                taken[1] = taken[0]
                pv = est.preview_stage()
                if pv is not None:
                    self._show(pv.cumulative, pv.f_sigma_b, pv.g_sigma_b)

        ends, start = ctx.stream.take(n, check, keep=False)
        self.noise.release()
        result = est.end_stage()
        if keys is not None and ctx.record is not None:
            ctx.record.temperature(keys.seq, keys.time_us, keys.temperature_c)
        ctx.windows.stages.append(window(ends, start, align=len(ctx.windows.align) - 1, n=n))
        self.t_stages.append((sum(t for t, _ in t_sum), sum(c for _, c in t_sum)))
        self.t_end = t_last[0] if t_last else self.t_end
        t_stage = self.t_stages[-1]
        self._show(result.cumulative, result.f_sigma_b, result.g_sigma_b)
        ctx.event(
            "stage",
            index=k,
            f_b_m_s2=result.cumulative.f_b,
            g_b_rad_s=result.cumulative.g_b,
            f_sigma_m_s2=result.f_sigma_b,
            g_sigma_rad_s=result.g_sigma_b,
            coupling_g_t_rad_s=None if result.fit is None else result.fit.coupling_g_t,
            temperature_mean_c=t_stage[0] / t_stage[1] if t_stage[1] else None,
            temperature_end_c=self.t_end,
        )
        return result

    def _record_keeps_temperature(self) -> bool:
        """The record keeps the temperatures the estimator was given with a window, where the
        capture does not carry them (CANopen: 0x2011 polled and held by the link, not in the PDOs),
        so a replay gives the estimator the same (:func:`sinsbench.session.replay.replay`)."""
        rec = self.ctx.record
        return rec is not None and rec.capture_path is not None and rec.capture_path.suffix != ".bin"

    def _keep_temperature(self, b: SampleBatch) -> None:
        """Keep the window's temperatures in the record where it needs them
        (:meth:`_record_keeps_temperature`)."""
        rec = self.ctx.record
        if rec is not None and self._record_keeps_temperature():
            rec.temperature(b.seq, b.time_us, b.temperature_c)

    def _show(self, c: Corrections, fs: np.ndarray, gs: np.ndarray) -> None:
        v = self.ctx.view
        v.running, v.f_sigma, v.g_sigma = c, fs, gs

    def restart_after(self, m: Motion) -> None:
        """Motion in a still run: said, then a restart (settle and align again) or, when the
        profile says abort or its restarts are spent, :class:`SessionAborted`."""
        ctx = self.ctx
        lim = ctx.profile.review
        ctx.view.motion_events += 1
        ctx.event("motion", message=str(m), policy=lim.on_motion)
        if lim.on_motion == "abort" or ctx.view.restarts >= lim.max_restarts:
            why = (
                "the profile says abort on motion"
                if lim.on_motion == "abort"
                else f"{lim.max_restarts} restarts already"
            )
            raise SessionAborted(f"{m}; {why}") from None
        ctx.view.restarts += 1
        ctx.stream.drop_pending()
        self.noise.reset()  # a new still run: its noise and stages are measured afresh

    def finish(self, est: Estimator) -> Estimate:
        """The estimator's result, its observable directions shown."""
        ctx = self.ctx
        est_result = est.result()
        obs = est_result.observability
        ctx.view.f_observable, ctx.view.g_observable = obs.f_observable_b, obs.g_observable_b
        return est_result
