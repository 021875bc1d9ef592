"""The batch estimator (``--estimator batch``, the default): one fit over all the still data of a
session, a still launcher's (the gyro means) or a swaying one's (its motion carried), as the data
weigh them, at the Cramér–Rao bound for white noise, its corrections referred to the end of the
countdown (docs/method.md §4, §6, §7). Its parts, one job a module: the parameters
(:mod:`.config`), the hypotheses (bias wander, launcher motion) and their weights
(:mod:`.hypotheses`), the Kalman filter over blocks (:mod:`.filter`), the running sufficient
statistics and the final fit's passes (:mod:`.accumulator`), the fit's answer and its
:class:`~sinsbench.estimators.base.Estimate` (:mod:`.solution`), and the estimator
(:mod:`.estimator`); the names the rest of sinsbench uses are here."""

from __future__ import annotations

from sinsbench.estimators.batch.accumulator import _Accumulator, _Block
from sinsbench.estimators.batch.config import (
    MODE_GAUSS_MARKOV,
    MODE_NONE,
    MODE_RAMP,
    MODE_THERMAL,
    BatchConfig,
)
from sinsbench.estimators.batch.estimator import BatchEstimator, estimate_batch, solve
from sinsbench.estimators.batch.filter import INNOVATION_BURN_IN, _Filter, _ldl_solve

from sinsbench.estimators.batch.hypotheses import (  # isort: skip  (a list of names, packed as __all__ below)
    GAUSS_MARKOV_SIGMAS, GAUSS_MARKOV_TAUS, MOTION_COL, MOTION_DECISIVE, RAMP_HORIZONTAL_SIGMA, RAMP_RATE_WALKS,
    RAMP_VERTICAL_SIGMA, RANDOM_WALK_GRID, SPEC_STEADY_PRIOR, STEADY_PRIOR, STILL_PRIOR, SWAY_SIGMA,
    THERMAL_GYRO_SIGMA, THERMAL_HORIZONTAL_SIGMA, THERMAL_MIN_CHANGE_C, THERMAL_VERTICAL_SIGMA, WALK_MIN_BLOCKS,
    mixture, steady_prior, still_weight, walk_grid, walk_prior, walk_weights, wander_evidence, wander_weights,
    with_motion,
)  # fmt: skip
from sinsbench.estimators.batch.solution import UP_SNAP_COS, BatchSolution, NoiseFigures, estimate_from_solution

__all__ = [
    "GAUSS_MARKOV_SIGMAS", "GAUSS_MARKOV_TAUS", "INNOVATION_BURN_IN", "MODE_GAUSS_MARKOV", "MODE_NONE", "MODE_RAMP",
    "MODE_THERMAL", "MOTION_COL", "MOTION_DECISIVE", "RAMP_HORIZONTAL_SIGMA", "RAMP_RATE_WALKS", "RAMP_VERTICAL_SIGMA",
    "RANDOM_WALK_GRID", "SPEC_STEADY_PRIOR", "STEADY_PRIOR", "STILL_PRIOR", "SWAY_SIGMA", "THERMAL_GYRO_SIGMA",
    "THERMAL_HORIZONTAL_SIGMA", "THERMAL_MIN_CHANGE_C", "THERMAL_VERTICAL_SIGMA", "UP_SNAP_COS", "WALK_MIN_BLOCKS",
    "BatchConfig", "BatchEstimator", "BatchSolution", "NoiseFigures", "_Accumulator", "_Block", "_Filter",
    "_ldl_solve", "estimate_batch", "estimate_from_solution", "mixture", "solve", "steady_prior", "still_weight",
    "walk_grid", "walk_prior", "walk_weights", "wander_evidence", "wander_weights", "with_motion",
]  # fmt: skip
