"""The batch estimator (:class:`BatchEstimator`, method.md §4): all the still data of a session in
one fit, each stage fed piece by piece as it comes (or whole) with previews of the stage under
way; :func:`solve` and :func:`estimate_batch` for a whole record."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GyroPrior, align
from sinsbench.core.site import Site
from sinsbench.estimators.base import Estimate, Raw, StageFeedBase, StageResult, Temps
from sinsbench.estimators.batch.accumulator import _Accumulator
from sinsbench.estimators.batch.config import BatchConfig
from sinsbench.estimators.batch.solution import BatchSolution, estimate_from_solution


def solve(
    DV: NDArray[np.float64],
    DTH: NDArray[np.float64],
    dt: float,
    site: Site,
    config: BatchConfig | None = None,
    temperature_c: NDArray[np.float64] | None = None,
) -> BatchSolution:
    """The fit on compensated still (or swaying) increments ``DV`` (m/s), ``DTH`` (rad), aligned
    on the same data; ``temperature_c`` per sample, °C (None or NaN: none)."""
    cfg = config or BatchConfig()
    al = align(DV, DTH, dt, site, cfg.east_gyro_prior)
    acc = _Accumulator(al, site, dt, cfg)
    acc.add(DV, DTH, temperature_c)
    return acc.solution(final=True)


class BatchEstimator(StageFeedBase):
    """All the still data in one fit: an :class:`~sinsbench.estimators.base.Estimator` like
    :class:`~sinsbench.estimators.paper.PaperEstimator` (align, the stages, previews, result), so
    the runner, console, JSON and replay can use either. Its stages are running snapshots of the
    fit over everything so far (no per-stage fits: :attr:`StageResult.fit` is None).

    Running: each piece of a stage joins the fit's running sums as it comes (the accumulator
    navigates and sums it block by block) and is not kept, so a preview costs what its new
    samples cost and the stage's memory is the fit's few numbers a block, whatever the length of
    the countdown; the accumulator takes each block on its own, so the same samples in any pieces
    (a session's, a replay's whole windows) give the same numbers to the last bit."""

    name = "batch"
    config_type = BatchConfig
    config: BatchConfig

    def _start(self) -> None:
        self._acc: _Accumulator | None = None  # the fit after the stages closed
        self._live: _Accumulator | None = None  # and the stage under way

    @property
    def gyro_drift_prior(self) -> float | GyroPrior:
        return self.config.east_gyro_prior

    def _aligned(
        self, dv_raw: NDArray[np.float64], dth_raw: NDArray[np.float64], temperature_c: NDArray[np.float64] | None
    ) -> None:
        """The alignment window's data joins the fit. A new alignment (after a bump) starts the
        still data afresh: the block may have turned. ``temperature_c``: per sample, °C (NaN or
        None: not carried; the final fit then models a warm-up as a time ramp)."""
        assert self.alignment is not None
        self._acc = _Accumulator(self.alignment, self.site, self.dt, self.config, self._compensated)
        self._acc.add(dv_raw, dth_raw, temperature_c)
        self._live = None

    def _begin_stage(self) -> None:
        if self._acc is None:
            raise RuntimeError("align() must run before the stages")
        self._live = self._acc.copy()  # the stage's pieces join a copy: a dropped stage leaves the fit as it was

    def _feed(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps) -> None:
        assert self._live is not None
        self._live.add(dv_raw, dth_raw, temperature_c)

    def _dropped(self) -> None:
        self._live = None

    def _snapshot(self, acc: _Accumulator, index: int) -> StageResult:
        est = estimate_from_solution(acc.solution(final=False), self.config, [], min_dof=1)
        return StageResult(index, est.corrections, est.f_sigma_b, est.g_sigma_b)

    def _preview(self) -> StageResult | None:
        if self._live is None or self._stage_n < 2:
            return None
        return self._snapshot(self._live, len(self.stages) + 1)

    def _end(self) -> StageResult:
        assert self._live is not None
        self._acc, self._live = self._live, None
        return self._snapshot(self._acc, len(self.stages) + 1)

    def solution(self) -> BatchSolution:
        """The final fit over all the data so far (noise measured from its own innovations)."""
        if self._acc is None or self._acc.n == 0:
            raise RuntimeError("no data")
        return self._acc.solution(final=True)

    def result(self) -> Estimate:
        sol, check = self.solution(), None
        if self.config.prior_check and self._acc is not None:  # the history's prior against the data
            from sinsbench.estimators.batch.prior_check import checked_solution

            sol, check = checked_solution(self._acc, sol)
        est = estimate_from_solution(sol, self.config, list(self.stages))
        return est if check is None else replace(est, history_prior=check.to_dict())


estimate_batch = BatchEstimator.on_record
"""The batch estimate over a whole record (:meth:`EstimatorBase.on_record`: the alignment window,
``align_seconds`` s, then the stages of ``countdown``; ``temperature_c`` per sample, °C)."""
