"""The estimators a session can use, by name (``--estimator``)."""

from __future__ import annotations

from .batch_estimator import BatchEstimator
from .coefficients import CoefficientSet
from .paper_estimator import PaperConfig, PaperEstimator
from .site import Site

ESTIMATORS = {"paper": PaperEstimator, "batch": BatchEstimator}
"""``paper``: the paper's three chained stages (the default, method.md §4). ``batch``: one fit
over all the still data, at the Cramér–Rao bound (see docs/benchmarks.md)."""

DEFAULT = "paper"


def make_estimator(
    name: str, lab: CoefficientSet, site: Site, dt: float, config: PaperConfig
) -> PaperEstimator | BatchEstimator:
    """A fresh estimator by name; ValueError for an unknown one."""
    try:
        cls = ESTIMATORS[name]
    except KeyError:
        raise ValueError(f"unknown estimator {name!r} (available: {', '.join(ESTIMATORS)})") from None
    return cls(lab, site, dt, config)
