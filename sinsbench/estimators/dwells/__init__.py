"""One fit over all the dwells of a pose plan (docs/method.md §8): the batch estimator's model, one
still pose after another, the poses tied by the commanded turns, the scale factors modelled when
the plan puts every axis up and down, each later dwell's pose checked against the plan. Its parts,
one job a module: the parameters (:mod:`.config`), the dwells' statistics (:mod:`.data`), the
layout of the unknowns and the turns' ties (:mod:`.ties`), the equations and what a covariance
observes (:mod:`.equations`), the plan's information before the session (:mod:`.information`),
the fit and its answer (:mod:`.fit`), the pose check (:mod:`.turn_check`) and the estimator
(:mod:`.estimator`); the names the rest of sinsbench uses are here."""

from __future__ import annotations

from sinsbench.estimators.dwells.config import PlanConfig
from sinsbench.estimators.dwells.data import Chunk, DwellData, chunk, combine
from sinsbench.estimators.dwells.equations import Bounds, Observable, PlanInformation
from sinsbench.estimators.dwells.estimator import PlanEstimator, run_on_dwells
from sinsbench.estimators.dwells.fit import PlanEstimate, PlanSolution, estimate_from_plan_solution, solve_dwells
from sinsbench.estimators.dwells.information import NoiseDensities, describe_plan, plan_information
from sinsbench.estimators.dwells.ties import (
    Layout,
    MeasuredTurn,
    Tie,
    commanded_ties,
    measure_turn,
    models_scale,
    own_axis_turn,
    plan_ties,
    slew_turn,
    square_mount,
)
from sinsbench.estimators.dwells.turn_check import PoseCheck, PoseNotReachedError, check_turn

__all__ = [
    "Bounds", "Chunk", "DwellData", "Layout", "MeasuredTurn", "NoiseDensities", "Observable", "PlanConfig",
    "PlanEstimate", "PlanEstimator", "PlanInformation", "PlanSolution", "PoseCheck", "PoseNotReachedError", "Tie",
    "check_turn", "chunk", "combine", "commanded_ties", "describe_plan", "estimate_from_plan_solution", "measure_turn",
    "models_scale", "own_axis_turn", "plan_information", "plan_ties", "run_on_dwells", "slew_turn", "solve_dwells",
    "square_mount",
]  # fmt: skip
