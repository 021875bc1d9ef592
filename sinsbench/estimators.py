"""The estimators a session can use, by name (``--estimator``)."""

from __future__ import annotations

from .batch_estimator import BatchEstimator
from .coefficients import CoefficientSet
from .paper_estimator import PaperConfig, PaperEstimator
from .site import Site

ESTIMATORS = {"paper": PaperEstimator, "batch": BatchEstimator}
"""``batch`` (the default): one fit over all the still data, at the Cramér–Rao bound.
``paper``: the paper's three chained stages (method.md §4), about 2.1 × the bound. The batch
estimator is the default because docs/benchmarks.md shows it better on every observable
correction in every case tried (0.9–1.1 × the bound against 2.0–2.3 ×, with calibrated sigmas),
and as good in the paper's own tests 2 and 3."""

DEFAULT = "batch"


def make_estimator(
    name: str, lab: CoefficientSet, site: Site, dt: float, config: PaperConfig
) -> PaperEstimator | BatchEstimator:
    """A fresh estimator by name; ValueError for an unknown one."""
    try:
        cls = ESTIMATORS[name]
    except KeyError:
        raise ValueError(f"unknown estimator {name!r} (available: {', '.join(ESTIMATORS)})") from None
    return cls(lab, site, dt, config)
