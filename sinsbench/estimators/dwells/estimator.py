"""The batch fit over the dwells of a pose plan as an estimator (:class:`PlanEstimator`, docs/method.md
§8), fed one window at a time, each later dwell's stages checked against the plan, and
:func:`run_on_dwells` for one record per dwell."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import Alignment
from sinsbench.core.attitude import rotation_matrix
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.countdown import Countdown
from sinsbench.core.plan import Dwell, Plan, level_turn
from sinsbench.core.site import Site
from sinsbench.estimators.base import Axis, Estimate, EstimatorBase, Raw, StageResult, Temps
from sinsbench.estimators.batch import BatchEstimator
from sinsbench.estimators.dwells.config import PlanConfig
from sinsbench.estimators.dwells.data import Chunk, DwellData, chunk, combine
from sinsbench.estimators.dwells.fit import PlanEstimate, PlanSolution, estimate_from_plan_solution, solve_dwells
from sinsbench.estimators.dwells.ties import MeasuredTurn, Tie, models_scale, plan_ties, square_mount
from sinsbench.estimators.dwells.turn_check import PoseCheck, PoseNotReachedError, check_turn


class PlanEstimator(EstimatorBase):
    """The batch fit over the dwells of a plan: an :class:`~sinsbench.estimators.base.Estimator`.

    The runner calls :meth:`align` on the first dwell's alignment window, :meth:`run_stage` for
    each stage, and :meth:`next_dwell` before each later dwell's stages (optionally followed by
    :meth:`align` on a levelling window in the new pose: it replaces that dwell's data so far and
    joins its fit). The first stage of a new dwell checks the pose (:class:`PoseNotReachedError`).
    Stages are running snapshots of the fit over everything so far."""

    name = "batch"
    config_type = PlanConfig
    config: PlanConfig

    def __init__(
        self,
        lab: CoefficientSet,
        site: Site,
        dt: float,
        countdown: Countdown | None,
        plan: Plan,
        config: PlanConfig | None = None,
        initial: Corrections | None = None,
        C_bt_nominal: NDArray[np.float64] | None = None,
    ) -> None:
        countdown = countdown or Countdown(stages=plan.total_stages)
        if countdown.stages != plan.total_stages:
            raise ValueError(
                f"the countdown has {countdown.stages} stages but plan {plan.name!r} takes {plan.total_stages} "
                f"({' + '.join(str(d.stages) for d in plan.dwells)} over its {plan.poses} poses)"
            )
        self.plan = plan
        super().__init__(lab, site, dt, countdown, config, initial)
        self.dwell = 0
        self._stages_in_dwell = 0
        self.pose_checks: list[PoseCheck] = []
        self._chunks: list[list[Chunk]] = [[] for _ in plan.dwells]
        self._scale = bool(self.config.scale)  # None: decided on the alignment (models_scale)
        self.C_bt_nominal = None if C_bt_nominal is None else np.asarray(C_bt_nominal, dtype=float)
        self._ties: list[tuple[Tie, ...]] = []
        self._free_ties: list[tuple[Tie, ...]] = []
        self._nominal: NDArray[np.float64] | None = None
        self._measured: list[MeasuredTurn | None] = [None] * plan.poses
        # one pose: the batch estimator's own fit (the sway-carrying filter), not the means' fit
        self._single = (
            BatchEstimator(lab, site, dt, self.countdown, self.config.batch, initial) if plan.poses == 1 else None
        )

    @property
    def gyro_drift_prior(self) -> float:
        return self.config.batch.prior_g_sigma

    def align(
        self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None, reference_axis_b: Axis | None = None
    ) -> Alignment:
        """On the first dwell: the coarse alignment, its data joins the fit, everything before
        starts afresh. On a later dwell (after :meth:`begin_dwell`): a levelling window in the new
        pose, which replaces that dwell's data so far; the first alignment is kept.
        ``temperature_c``: taken, not used (no temperature term in this fit); ``reference_axis_b``:
        the settle's reference axis (:meth:`Estimator.align`)."""
        self._take_reference_axis(reference_axis_b)
        if self._single is not None:
            self.alignment = self._single.align(dv_raw, dth_raw, reference_axis_b=reference_axis_b)
            self.stages = self._single.stages
            return self.alignment
        DV, DTH = self._compensated(dv_raw, dth_raw)
        if self.dwell == 0:
            self._coarse_align(DV, DTH)
            assert self.alignment is not None
            nominal = square_mount(self.alignment.C_bt) if self.C_bt_nominal is None else self.C_bt_nominal
            self._nominal = nominal
            self._tie_up()
            self._free_ties = plan_ties(self.plan, nominal, free=True)
            if self.config.scale is None:
                self._scale = models_scale(self.plan.attitudes(nominal))
            self._chunks[0] = [self._chunk(DV, DTH)]
            self.stages = []
            self._stages_in_dwell = 0
            return self.alignment
        self._chunks[self.dwell] = [self._chunk(DV, DTH)]
        return self._level_only(DV, DTH)

    def _tie_up(self) -> None:
        assert self._nominal is not None and self.alignment is not None
        w_t = self.site.w_ie_t(self.alignment.azimuth_rad)
        self._ties = plan_ties(self.plan, self._nominal, self._measured, w_ie_t=w_t)

    def take_turn(self, turn: MeasuredTurn) -> None:
        """The turn the block's gyros measured through the slew into the next dwell (call before
        :meth:`begin_dwell`): the fit ties the dwells by it (:func:`~.ties.plan_ties`)."""
        nxt = self.dwell + 1
        if nxt >= self.plan.poses:
            raise ValueError(f"plan {self.plan.name!r} has {self.plan.poses} poses: no turn after pose {nxt}")
        self._measured[nxt] = turn
        if self._nominal is not None:
            self._tie_up()

    def next_dwell(self, dwell: Dwell, turn: MeasuredTurn | None = None) -> None:
        """The plan's next pose: the turn the gyros measured into it (:meth:`take_turn`; None: not
        measured, the fit ties the poses by the plan's turn alone), then :meth:`begin_dwell`."""
        if turn is not None:
            self.take_turn(turn)
        self.begin_dwell(dwell)

    def _level_only(self, DV: NDArray[np.float64], DTH: NDArray[np.float64]) -> Alignment:
        assert self.alignment is not None
        C_pred = self._ties[self.dwell][0].predict(self._attitude(self.dwell - 1))
        f = DV.sum(0) / (DV.shape[0] * self.dt)
        C = rotation_matrix(level_turn(C_pred, f)) @ C_pred
        return replace(
            self.alignment,
            C_bt=C,
            specific_force_b=f,
            angular_rate_b=DTH.sum(0) / (DV.shape[0] * self.dt),
            seconds=DV.shape[0] * self.dt,
        )

    def _attitude(self, k: int) -> NDArray[np.float64]:
        """The commanded-and-levelled attitude of dwell ``k`` from the data so far."""
        assert self.alignment is not None
        C = self.alignment.C_bt
        for j in range(1, k + 1):
            C = self._ties[j][0].predict(C)
            if self._chunks[j]:
                C = rotation_matrix(level_turn(C, np.sum([c.dv for c in self._chunks[j]], axis=0))) @ C
        return C

    def begin_dwell(self, dwell: Dwell) -> None:
        """The next pose of the plan (``dwell`` is the plan's next one; the first dwell: no-op)."""
        if dwell.turn_t is None:
            if self.dwell != 0 or self._stages_in_dwell:
                raise ValueError(f"dwell {dwell.label!r} has no turn: only the plan's first dwell may")
            return
        nxt = self.dwell + 1
        if nxt >= self.plan.poses:
            raise ValueError(f"plan {self.plan.name!r} has {self.plan.poses} poses: no pose after {self.dwell + 1}")
        expected = self.plan.dwells[nxt]
        if expected.turn_t is None or not np.allclose(expected.turn_t, dwell.turn_t, atol=1e-12):
            raise ValueError(
                f"dwell {dwell.label!r} is not pose {nxt + 1} of plan {self.plan.name!r} ({expected.label!r})"
            )
        if self._stages_in_dwell != self.plan.dwells[self.dwell].stages:
            raise ValueError(
                f"pose {self.dwell + 1} ({self.plan.dwells[self.dwell].label!r}) takes "
                f"{self.plan.dwells[self.dwell].stages} stage(s); {self._stages_in_dwell} were run before the next pose"
            )
        self.dwell = nxt
        self._stages_in_dwell = 0

    def _chunk(self, DV: NDArray[np.float64], DTH: NDArray[np.float64]) -> Chunk:
        return chunk(DV, DTH, self.dt, self.config.batch.block_seconds)

    def _data(self, extra: Chunk | None = None) -> list[DwellData]:
        out = []
        for k in range(self.dwell + 1):
            chunks = self._chunks[k] + ([extra] if extra is not None and k == self.dwell else [])
            if not chunks:
                break
            out.append(combine(chunks, self.dt, self.config.batch.block_seconds))
        return out

    def _solve(self, data: list[DwellData], free: bool = False) -> PlanSolution:
        assert self.alignment is not None
        K = len(data)
        ties = (self._free_ties if free else self._ties)[:K]
        # the running fit carries the s± once every pose is in; the pose check always (a scale error
        # read as a bias would move the levelled tilts of the poses before)
        scale = self._scale and (free or K == self.plan.poses)
        return solve_dwells(data, ties, self.alignment, self.site, self.config, scale, self.plan.mount_sigma_rad)

    def check_pose(self, k: int | None = None) -> PoseCheck:
        """The measured turn into dwell ``k`` (default: the current one) against the plan's,
        every turn left free in the fit (:func:`check_turn`)."""
        k = self.dwell if k is None else k
        if k < 1:
            raise ValueError("the first pose has no turn to check")
        data = self._data()[: k + 1]
        if len(data) <= k:
            raise ValueError(f"pose {k + 1} has no data yet")
        return check_turn(self._solve(data, free=True), k, self.plan, self.config)

    def _snapshot(self, data: list[DwellData], index: int) -> StageResult:
        est = estimate_from_plan_solution(self._solve(data), self.config, self.lab, self.site.g, [], min_dof=1)
        return StageResult(index, est.corrections, est.f_sigma_b, est.g_sigma_b)

    def run_stage(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult:
        """Add a stage's data to the current dwell; the fit over everything so far. In a later
        dwell every stage first checks the pose on the dwell's data so far (a 5° miss in azimuth
        shows in the Earth rate the more clearly the longer the dwell):
        :class:`PoseNotReachedError` (the stage's data is not kept) when the block is not where
        the plan put it."""
        if self.alignment is None:
            raise RuntimeError("align first")
        if self._single is not None:
            self.stages = self._single.stages
            return self._single.run_stage(dv_raw, dth_raw)
        if self._stages_in_dwell >= self.plan.dwells[self.dwell].stages:
            raise ValueError(
                f"pose {self.dwell + 1} ({self.plan.dwells[self.dwell].label!r}) takes "
                f"{self.plan.dwells[self.dwell].stages} stage(s): call begin_dwell for the next pose"
            )
        n = self.stage_samples()
        DV, DTH = self._compensated(dv_raw[:n], dth_raw[:n])
        self._chunks[self.dwell].append(self._chunk(DV, DTH))
        if self.dwell > 0:
            check = self.check_pose()
            self.pose_checks.append(check)
            if not check.reached:
                self._chunks[self.dwell].pop()
                raise PoseNotReachedError(self.dwell, self.plan.dwells[self.dwell].label, check)
        self._stages_in_dwell += 1
        snap = self._snapshot(self._data(), len(self.stages) + 1)
        self.stages.append(snap)
        return snap

    def preview(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult | None:
        if dv_raw.shape[0] < 2 or self.alignment is None:
            return None
        if self._single is not None:
            return self._single.preview(dv_raw, dth_raw)
        DV, DTH = self._compensated(dv_raw, dth_raw)
        return self._snapshot(self._data(self._chunk(DV, DTH)), len(self.stages) + 1)

    def result(self) -> PlanEstimate:
        if self._single is not None:
            e = self._single.result()
            base = {f.name: getattr(e, f.name) for f in fields(Estimate)}
            return PlanEstimate(**base, bias_f_b=e.corrections.f_b, dwell_attitudes=(e.alignment.C_bt,))
        if self.alignment is None or not self._chunks[0]:
            raise RuntimeError("no data")
        sol = self._solve(self._data())
        return estimate_from_plan_solution(sol, self.config, self.lab, self.site.g, list(self.stages))


def run_on_dwells(
    est: PlanEstimator,
    records: list[tuple[NDArray[np.float64], NDArray[np.float64]]],
    align_seconds: float,
    turns: list[MeasuredTurn | None] | None = None,
) -> PlanEstimate:
    """Feed one still record per dwell of ``est.plan`` (raw increments, m/s and rad): the first
    starts with the alignment window (``align_seconds``, s), each then holds its dwell's stages;
    ``turns[k]``: the turn the gyros measured into dwell ``k`` (None, or no list: not measured);
    the result."""
    plan = est.plan
    if len(records) != plan.poses:
        raise ValueError(f"plan {plan.name!r} has {plan.poses} poses; {len(records)} records given")
    n_stage = est.stage_samples()
    n_align = round(align_seconds / est.dt)
    for k, ((dv, dth), d) in enumerate(zip(records, plan.dwells, strict=True)):
        start = n_align if k == 0 else 0
        need = start + d.stages * n_stage
        if dv.shape[0] < need:
            raise ValueError(f"the record of pose {k + 1} holds {dv.shape[0]} samples; it needs {need}")
        if k == 0:
            est.align(dv[:n_align], dth[:n_align])
        est.next_dwell(d, None if turns is None or k == 0 else turns[k])
        for j in range(d.stages):
            s = slice(start + j * n_stage, start + (j + 1) * n_stage)
            est.run_stage(dv[s], dth[s])
    return est.result()
