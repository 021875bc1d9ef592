"""The estimators a session can use, by name (``--estimator``); each is an
:class:`~sinsbench.estimators.base.Estimator` (the interface, its :class:`~.base.Estimate` and
:class:`~.base.StageResult`, and :func:`~.base.run_on_record` are in :mod:`.base`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, replace

from sinsbench.core.alignment import GyroPrior
from sinsbench.core.allan import WanderSpec
from sinsbench.core.coefficients import CoefficientSet
from sinsbench.core.countdown import Countdown
from sinsbench.core.fitting import MIN_NOISE_DOF
from sinsbench.core.plan import Plan
from sinsbench.core.site import Site
from sinsbench.estimators.base import Estimator
from sinsbench.estimators.batch import BatchConfig, BatchEstimator
from sinsbench.estimators.dwells import PlanConfig, PlanEstimator
from sinsbench.estimators.paper import PaperEstimator

ESTIMATORS: dict[str, Callable[[CoefficientSet, Site, float, Countdown], Estimator]] = {
    "paper": PaperEstimator,
    "batch": BatchEstimator,
}
"""``batch`` (the default): one fit over all the still data, at the Cramér–Rao bound.
``paper``: the paper's three chained stages (method.md §4), about 2.1 × the bound. The batch
estimator is the default because docs/benchmarks.md shows it better on every observable
correction in every case tried (0.9–1.1 × the bound against 2.0–2.3 ×, with calibrated sigmas),
and as good in the paper's own tests 2 and 3."""


def make_estimator(
    name: str,
    lab: CoefficientSet,
    site: Site,
    dt: float,
    countdown: Countdown,
    lsb: tuple[float, float] | None = None,
    plan: Plan | None = None,
    wander: WanderSpec | None = None,
    gyro_prior: float | GyroPrior | None = None,
) -> Estimator:
    """A fresh estimator by name, with its default parameters, for sample time ``dt`` (s), the
    countdown's shape and the block's dv and dth LSBs (m/s, rad: the batch estimator's noise
    floor); ValueError for an unknown one.

    ``wander``: the block's specified bias wander (the device profile's ``[noise]``,
    :class:`~sinsbench.core.allan.WanderSpec`), the floor of the batch fit's wander hypotheses
    (:class:`~.batch.BatchConfig`'s fields of the same names); None: none specified. The paper's
    estimator has no wander model and ignores it.

    ``gyro_prior``: the batch fit's gyro prior: a 1σ (rad/s, the profile's ``[review]
    gyro_prior_deg_h``) or what the block's history knows (:class:`~sinsbench.core.alignment.GyroPrior`);
    None: :data:`~sinsbench.core.alignment.GYRO_DRIFT_PRIOR`.

    With a pose ``plan`` of more than one dwell (:mod:`sinsbench.core.plan`), ``batch`` is the
    fit over all the dwells (:class:`~.dwells.PlanEstimator`; the countdown's stages must be the
    plan's ``total_stages``) and ``paper`` is refused: it is single-pose only."""
    batch = BatchConfig(lsb=lsb, **asdict(wander or WanderSpec()))
    if isinstance(gyro_prior, GyroPrior):
        batch = replace(batch, gyro_prior=gyro_prior)
    elif gyro_prior is not None:
        batch = replace(batch, prior_g_sigma=float(gyro_prior))
    if plan is not None and plan.poses > 1:
        if name == "batch":
            return PlanEstimator(lab, site, dt, countdown, plan, PlanConfig(batch=batch))
        if name in ESTIMATORS:
            raise ValueError(
                f"the {name} estimator is single-pose only: plan {plan.name!r} has {plan.poses} poses "
                "(use --estimator batch, whose fit takes every dwell)"
            )
    if name == "batch":
        return BatchEstimator(lab, site, dt, countdown, batch)
    try:
        cls = ESTIMATORS[name]
    except KeyError:
        raise ValueError(f"unknown estimator {name!r} (available: {', '.join(ESTIMATORS)})") from None
    return cls(lab, site, dt, countdown)


def minimum_session_seconds(estimator: str, mark_seconds: float = 6.0) -> float:
    """The shortest still data (s) ``estimator`` can measure its own noise in.

    Every sigma comes from the scatter of the data, and a scatter needs
    :data:`~sinsbench.core.fitting.MIN_NOISE_DOF` (9) degrees of freedom to be trusted:

    * ``batch`` measures the noise from the sub-means of ``BatchConfig.block_seconds`` (1 s) over all
      the still data (alignment and stages): 10 of them, so 10 s of alignment and stages together;
    * ``paper`` measures it in its last stage alone, from the increments between marks of each
      one-parameter fit: 10 marks, so a stage of at least ``10 × mark_seconds``.
    """
    if estimator == "batch":
        return (MIN_NOISE_DOF + 1) * BatchConfig().block_seconds
    return (MIN_NOISE_DOF + 1) * mark_seconds


def check_session_length(
    estimator: str, align_seconds: float, stages: int, stage_seconds: float, mark_seconds: float
) -> None:
    """Refuse, before anything starts, a session too short for ``estimator`` to measure its own
    noise: ValueError naming the options and the shortest session allowed
    (:func:`minimum_session_seconds`). Values that are not numbers at all are left to the option
    checks."""
    try:
        ok = all(math.isfinite(float(v)) for v in (align_seconds, stage_seconds, mark_seconds))
    except (TypeError, ValueError):
        return
    if not ok or stages < 1 or mark_seconds <= 0:
        return
    dof = f"{MIN_NOISE_DOF} degrees of freedom"
    if estimator == "batch":
        total = align_seconds + stages * stage_seconds
        shortest = minimum_session_seconds("batch")
        if total < shortest - 1e-9:
            raise ValueError(
                f"a session of {total:g} s of still data (--align-seconds {align_seconds:g} + --stages {stages} × "
                f"--stage-seconds {stage_seconds:g}) is too short for the batch estimator to measure its own noise "
                f"(its sigmas come from the scatter of {MIN_NOISE_DOF + 1} one-second sub-means at least, {dof}): "
                f"the shortest session is {shortest:g} s of alignment and stages together"
            )
        return
    marks = stage_seconds / mark_seconds
    if round(marks) < MIN_NOISE_DOF + 1:
        shortest = minimum_session_seconds("paper", mark_seconds)
        raise ValueError(
            f"a stage of {stage_seconds:g} s with marks every {mark_seconds:g} s ({marks:g} marks) is too short for "
            f"the paper estimator to measure its own noise (it needs {MIN_NOISE_DOF + 1} marks per stage, {dof}): "
            f"the shortest stage is --stage-seconds {shortest:g} at --mark-seconds {mark_seconds:g}"
        )
