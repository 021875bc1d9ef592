"""The batch estimator (:class:`BatchEstimator`, method.md §4): all the still data of a session in
one fit, fed one window at a time with previews of the stage under way; :func:`solve` and
:func:`estimate_batch` for a whole record."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GyroPrior, align
from sinsbench.core.site import Site
from sinsbench.estimators.base import Estimate, EstimatorBase, Raw, StageResult, Temps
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


class BatchEstimator(EstimatorBase):
    """All the still data in one fit: an :class:`~sinsbench.estimators.base.Estimator` like
    :class:`~sinsbench.estimators.paper.PaperEstimator` (align, run_stage, preview, result), so the
    runner, console, JSON and replay can use either. Its stages are running snapshots of the fit
    over everything so far (no per-stage fits: :attr:`StageResult.fit` is None).

    Running: a preview of the stage under way continues from where the last preview of the same
    stage stopped (nothing of it is kept for the result), so each costs what its new samples cost,
    whatever the length of the countdown; a stage is taken whole once, at its end."""

    name = "batch"
    config_type = BatchConfig
    config: BatchConfig

    def _start(self) -> None:
        self._acc: _Accumulator | None = None
        self._pending: tuple[int, NDArray[np.float64], _Accumulator] | None = None  # (samples, last row, state)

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
        self._pending = None

    def _stage_state(
        self, dv_raw: NDArray[np.float64], dth_raw: NDArray[np.float64], temperature_c: NDArray[np.float64] | None
    ) -> _Accumulator:
        """The accumulator after the stage's data so far: the last preview's, continued when these
        data extend the ones it saw (same length prefix, same last sample), else afresh from the
        stages before."""
        if self._acc is None:
            raise RuntimeError("align() must run before the stages")
        n = dv_raw.shape[0]
        p = self._pending
        if p is not None and p[0] <= n and np.array_equal(np.r_[dv_raw[p[0] - 1], dth_raw[p[0] - 1]], p[1]):
            acc, start = p[2].copy(), p[0]
        else:
            acc, start = self._acc.copy(), 0
        if n > start:
            acc.add(dv_raw[start:n], dth_raw[start:n], None if temperature_c is None else temperature_c[start:n])
        if n:
            self._pending = (n, np.r_[dv_raw[n - 1], dth_raw[n - 1]], acc)
        return acc

    def _snapshot(self, acc: _Accumulator, index: int) -> StageResult:
        est = estimate_from_solution(acc.solution(final=False), self.config, [], min_dof=1)
        return StageResult(index, est.corrections, est.f_sigma_b, est.g_sigma_b)

    def run_stage(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult:
        """Add a stage's data; returns the fit over everything so far. The stage continues from
        its last preview (only the samples after it are navigated: the end of a long stage costs
        what its last seconds cost); the accumulator takes each block on its own, so a replay of
        the record, which has no previews, computes the same numbers to the last bit."""
        n = self.stage_samples()
        acc = self._stage_state(dv_raw[:n], dth_raw[:n], None if temperature_c is None else temperature_c[:n])
        self._acc, self._pending = acc, None
        snap = self._snapshot(acc, len(self.stages) + 1)
        self.stages.append(snap)
        return snap

    def preview(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult | None:
        if dv_raw.shape[0] < 2:
            return None
        acc = self._stage_state(dv_raw, dth_raw, temperature_c)
        return self._snapshot(acc, len(self.stages) + 1)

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
