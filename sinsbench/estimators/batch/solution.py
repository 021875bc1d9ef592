"""What the batch fit answers: the solution (:class:`BatchSolution`, with the noise it measured,
:class:`NoiseFigures`) and the common :class:`~sinsbench.estimators.base.Estimate` made from it,
with the observable directions read from its covariance (:func:`estimate_from_solution`,
method.md §6)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import Alignment
from sinsbench.core.coefficients import Corrections
from sinsbench.core.fitting import MIN_NOISE_DOF
from sinsbench.core.observability import from_directions, shrunk_directions
from sinsbench.estimators.base import Estimate, StageResult
from sinsbench.estimators.batch.config import BatchConfig


@dataclass(frozen=True)
class NoiseFigures:
    """The white noise the fit measured in the session's data, SI.

    Attributes:
        accel_vrw_t: velocity random walk per tangent axis, m/s/√s (from the filter's innovations).
        gyro_arw_b: angle random walk per gyro, rad/√s (from the second differences of the increments).
        accel_hf_b: velocity random walk per accelerometer from second differences, m/s/√s (what
            a still, vibration-free block shows; pad vibration raises it, so it only starts the fit).
        blocks: blocks whose innovations measured the velocity random walk.
        accel_rrw, gyro_rrw: the bias random walks of the fit, m/s²/√s and rad/s/√s (the root of
            the posterior mean of the walk variances over :data:`RANDOM_WALK_GRID`).
        accel_modes, gyro_modes: posterior weights of the wander states' modes per sensor group
            (none, Gauss–Markov, ramp, thermal; sum 1): what the data say the bias does.
        temperature_term: what the final fit's wander grid did with the temperature
            (:meth:`_Accumulator.temperature_term`: ``"thermal"``, or ``"ramp: …"`` and why); None
            for a fit without a wander grid (a running snapshot, a record under a minute).
        wander_beyond: per sensor group (accelerometers, gyros) the posterior weight of its bias
            wandering beyond what the configuration states (:func:`wander_weights`: the profile's
            specified wander, or a steady bias where it states none) and the Bayes factor of that
            against it (:func:`wander_evidence`), ``((w_f, w_g), (B_f, B_g))``; None for a fit of
            one hypothesis (a running snapshot, a record under a minute).
        still_weight: posterior weight of a still launcher against a swaying one (method.md §6):
            near 1 the fit is the still model's (the gyro means), near 0 the sway's (the gyro-carried
            tilt against the accelerometers'); 0 for the running snapshot (a swaying model alone).
    """

    accel_vrw_t: NDArray[np.float64]
    gyro_arw_b: NDArray[np.float64]
    accel_hf_b: NDArray[np.float64]
    blocks: int
    accel_rrw: float = 0.0
    gyro_rrw: float = 0.0
    accel_modes: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)
    gyro_modes: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)
    temperature_term: str | None = None
    wander_beyond: tuple[tuple[float, float], tuple[float, float]] | None = None
    still_weight: float = 0.0


@dataclass(frozen=True)
class BatchSolution:
    """The fit: ``x = [φ (rad, tangent, the tilt error at the end), f_b (m/s²), g_b (rad/s)]`` and
    its covariance; the corrections are those at the end of the data.

    ``noise_dof``: degrees of freedom of the measured noise (blocks − 1); below
    :data:`~sinsbench.core.fitting.MIN_NOISE_DOF` the covariance is not a measurement.
    ``noise``: the noise figures measured; ``lever_b``: the fitted lever arm (m, body axes)."""

    x: NDArray[np.float64]
    P: NDArray[np.float64]
    prior: NDArray[np.float64]
    alignment: Alignment
    seconds: float
    noise_dof: int = 0
    noise: NoiseFigures | None = None
    lever_b: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))


UP_SNAP_COS = math.cos(1e-4)
"""One observed accelerometer direction within 1e-4 rad of the measured up is the up itself. The
eigenvector of the posterior is the up only to the ratio of its cross terms to the prior variance
of the unobserved horizontal plane (1e-6 m²/s⁴): averaging over the bias walks (:func:`walk_weights`)
adds the spread of the hypotheses' estimates, which tilts it by ~1e-6 rad; a block whose pose
observes another direction is off the up by far more (one pose observes the vertical alone)."""


def estimate_from_solution(
    sol: BatchSolution, cfg: BatchConfig, stages: list[StageResult], min_dof: int = MIN_NOISE_DOF
) -> Estimate:
    """The common :class:`~sinsbench.estimators.base.Estimate` from a fit; its sigmas are NaN when
    the noise rests on fewer than ``min_dof`` degrees of freedom (a running snapshot during the
    countdown shows them from 1; the result needs :data:`~sinsbench.core.fitting.MIN_NOISE_DOF`)."""
    C = sol.alignment.C_bt
    f_b, g_b = sol.x[3:6], sol.x[6:9]
    P = sol.P.copy()
    pf, pg = sol.prior[3], sol.prior[6]
    f_dirs = shrunk_directions(P[3:6, 3:6], pf**2, cfg.unobservable_ratio)
    f_dirs = f_dirs * np.where(f_dirs @ C[2] < 0, -1.0, 1.0)[:, None]  # the vertical one along up, not down
    if f_dirs.shape[0] == 1 and float(f_dirs[0] @ C[2]) > UP_SNAP_COS:
        f_dirs = C[2:3].copy()  # the measured up itself (one pose observes the vertical alone, method.md §6)
    obs = from_directions(C, f_dirs, shrunk_directions(P[6:9, 6:9], pg**2, cfg.unobservable_ratio))
    if sol.noise_dof < max(min_dof, 1):
        P[:] = np.nan  # the noise was not measured: no sigma at all rather than a made-up one
    sig = np.sqrt(np.maximum(np.diag(P), 0.0))  # a noise-free record's variance rounds about 0 (NaN stays NaN)
    term = sol.noise.temperature_term if sol.noise is not None else None
    beyond = sol.noise.wander_beyond if sol.noise is not None else None
    return Estimate(
        Corrections(f_b, g_b),
        sig[3:6],
        sig[6:9],
        obs,
        sol.alignment,
        stages,
        "batch",
        P[3:, 3:],
        sol.noise_dof,
        term,
        beyond,
    )
