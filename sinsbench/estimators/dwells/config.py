"""The plan fit's parameters beyond the batch estimator's (:class:`PlanConfig`; docs/method.md §8)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sinsbench.estimators.batch import BatchConfig


@dataclass(frozen=True)
class PlanConfig:
    """Parameters of the plan fit beyond the batch estimator's (:class:`~.batch.BatchConfig`).

    Attributes:
        batch: the batch estimator's parameters (sub-means, priors, heading σ, ratio, LSBs).
        prior_scale_sigma: prior 1σ of each relative scale-factor correction ``s±`` (1e-3: ten
            times the storage drift the paper measured).
        scale: model the ``s±``: True, False, or None (when the plan puts every body axis both up
            and down, :func:`models_scale`).
        turn_free_sigma_rad: prior 1σ of a later dwell's attitude error (rad): free.
        pose_sigmas: a measured turn further than this many σ from the commanded one is a pose
            not reached (Mahalanobis distance over the three axes: 1.5e-4 false alarms a check).
            The heading of a pose comes from the Earth rate: a tactical gyro (0.02 °/√h) measures
            it to about 0.65° in two minutes, so a 5° miss is 7 σ.
        estimated_turn_tolerance_rad: the σ a turn to be estimated is checked with (rad): 0.25°,
            a pose within about 1° of the commanded one is reached.
        iterations: Gauss–Newton passes (the later dwells' references re-centred).
        slew_rate_rad_s: the rate a turn not yet made is taken at before the session (the plan's
            preview: how long the gyros integrate through it), rad/s.
    """

    batch: BatchConfig = field(default_factory=BatchConfig)
    prior_scale_sigma: float = 1e-3
    scale: bool | None = None
    turn_free_sigma_rad: float = 1.0
    pose_sigmas: float = 4.5
    estimated_turn_tolerance_rad: float = math.radians(0.25)
    iterations: int = 3
    slew_rate_rad_s: float = math.radians(3.0)
