"""The countdown of a pose plan: :class:`PlanCountdown` resolves the plan on the first still pose
(what it will make observable, from the settle window's own noise), runs the first dwell as a
one-pose countdown (settle, align, its stages), then for each later dwell the turn
(:class:`~sinsbench.session.turn.Turn`), the estimator's new dwell and its stages. The plans are
:mod:`sinsbench.core.plan` (the bearing's mount the profile states joins a plan that states none:
:func:`with_profile_mount`); the turns' maths is :mod:`sinsbench.session.poses`."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sinsbench.core.attitude import tangent_from_up_and_reference
from sinsbench.core.countdown import Countdown
from sinsbench.core.plan import Plan
from sinsbench.estimators import make_estimator
from sinsbench.estimators.base import Estimate
from sinsbench.estimators.dwells import describe_plan, plan_information
from sinsbench.session.context import SessionContext
from sinsbench.session.noise_gate import NoiseGate
from sinsbench.session.outcomes import Motion
from sinsbench.session.poses import TurnCheck, resolve_plan
from sinsbench.session.settle import Settle
from sinsbench.session.still_run import StillRun
from sinsbench.session.stops import NothingWritten
from sinsbench.session.turn import Turn
from sinsbench.turntable import Turntable

__all__ = ["PlanCountdown", "SettleNoise", "with_profile_mount"]


@dataclass(frozen=True)
class SettleNoise:
    """White-noise densities measured on a settle window (what the plan preview needs): velocity
    random walk ``accel_vrw`` m/s/√s and angle random walk ``gyro_arw`` rad/√s."""

    accel_vrw: float
    gyro_arw: float


def with_profile_mount(plan: Plan, mount_sigma_rad: float | None) -> tuple[Plan, str | None]:
    """``plan`` with the profile's stated bearing mount (``[plan] mount_sigma_arcsec``, rad) where
    it states none itself (a plan file's own key wins), and where the mount came from: ``"plan"``,
    ``"profile"`` or None (not stated)."""
    if plan.mount_sigma_rad is not None:
        return plan, "plan"
    if mount_sigma_rad is None:
        return plan, None
    return replace(plan, mount_sigma_rad=mount_sigma_rad), "profile"


class PlanCountdown:
    """The countdown of ``config.plan``; ``plan`` once resolved, ``turns`` each later pose's
    measured turn against the plan's."""

    def __init__(
        self, ctx: SessionContext, settle: Settle, still: StillRun, noise: NoiseGate, turntable: Turntable | None
    ) -> None:
        self.ctx, self.settle, self.still, self.noise = ctx, settle, still, noise
        self.turntable = turntable
        self.plan: Plan | None = None
        self.turns: list[TurnCheck] = []

    def resolve(self, C_bt0: np.ndarray) -> Plan:
        """The plan of ``config.plan`` from the first still pose's attitude ``C_bt0``; the bearing's
        mount is the plan's own (``mount_sigma_arcsec`` of a plan file) or, where it states none, the
        profile's (``[plan] mount_sigma_arcsec``)."""
        ctx = self.ctx
        cfg = ctx.config
        assert cfg.plan is not None
        plan, mount_from = with_profile_mount(resolve_plan(cfg.plan, C_bt0, cfg.plan_stages),
                                              ctx.profile.plan_mount_sigma_rad)  # fmt: skip
        self.plan = plan
        ctx.view.dwells, ctx.view.stages = plan.poses, plan.total_stages
        ctx.view.plan = plan.name
        try:  # what the plan will make observable, from the settle window's own noise (per √s)
            noise = SettleNoise(*(x / math.sqrt(ctx.dt) for x in self.settle.still_noise))
            info = plan_information(plan, ctx.site, C_bt0, noise, cfg.stage_seconds, cfg.align_seconds)
            preview = describe_plan(plan, info, cfg.stage_seconds, cfg.align_seconds)
        except (ValueError, np.linalg.LinAlgError) as exc:
            preview = [f"plan {plan.name}: {plan.poses} poses (what it makes observable could not be computed: {exc})"]
        ctx.view.plan_preview = preview
        ctx.event(
            "plan",
            name=plan.name,
            description=plan.description,
            dwells=[
                {"label": d.label, "turn_t_rad": d.turn_t, "turn_sigma_rad": d.turn_sigma_rad, "stages": d.stages}
                for d in plan.dwells
            ],
            mount_sigma_rad=plan.mount_sigma_rad,
            mount_from=mount_from,
            still_seconds=plan.seconds(cfg.stage_seconds, cfg.align_seconds),
            turntable=None if self.turntable is None else self.turntable.name,
            preview=preview,
        )
        return plan

    def run(self) -> Estimate:
        """The first dwell as a one-pose countdown, then each later dwell: the turn (told, driven,
        measured and checked), :meth:`Estimator.next_dwell`, and its stages. A bump in the first
        dwell restarts it as the profile says; in a later one it ends the session (the pose is no
        longer the plan's, and the turns measured so far no longer hold)."""
        ctx, still = self.ctx, self.still
        assert ctx.lab is not None
        cfg = ctx.config
        ident = ctx.view.identity
        noise = self.noise.start()  # the noise gate, as in a one-pose countdown
        ctx.stream.watch()
        while True:
            try:
                self.settle.run()
                f_b = self.settle.still_f_b
                assert f_b is not None
                C_bt0 = tangent_from_up_and_reference(
                    f_b / np.linalg.norm(f_b), np.asarray(ctx.site.reference_axis_b, float)
                )
                plan = self.plan or self.resolve(C_bt0)
                countdown = Countdown(plan.total_stages, cfg.stage_seconds, cfg.mark_seconds)
                try:
                    est = make_estimator(
                        cfg.estimator, ctx.lab, ctx.site, ctx.dt, countdown, (ident["dv_lsb"], ident["dth_lsb"]),
                        plan=plan, wander=ctx.profile.noise.wander, gyro_prior=cfg.gyro_prior,
                    )
                except ValueError as exc:  # a multi-pose plan for a single-pose estimator
                    raise NothingWritten(f"{exc}; nothing was written") from None
                al = still.align(est)
                for k in range(1, plan.dwells[0].stages + 1):
                    still.stage(est, k)
                break
            except Motion as m:
                still.restart_after(m)
        k = plan.dwells[0].stages + 1
        C_prev = al.C_bt
        for i, dwell in enumerate(plan.dwells[1:], start=1):
            turn = Turn(ctx, plan, i, dwell, self.turntable)
            C_prev = turn.run(C_prev, al, self.turns)
            still.monitor = turn.monitor  # this pose's stages are judged against its own still window
            noise.new_pose()  # the slew is not fed: the new pose's data are a new segment
            est.next_dwell(dwell, turn.measured)  # the fit ties the poses by the measured turn
            for _ in range(dwell.stages):
                try:
                    still.stage(est, k)
                except Motion as m:
                    ctx.view.motion_events += 1
                    ctx.event("motion", message=str(m), policy="abort")
                    raise NothingWritten(
                        f"{m} (pose {i + 1} of plan {plan.name}: a bump after a turn leaves the block off the plan's "
                        "pose); nothing was written"
                    ) from None
                k += 1
        return still.finish(est)
