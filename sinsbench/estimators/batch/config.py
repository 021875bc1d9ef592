"""The batch estimator's parameters (:class:`BatchConfig`) and the modes a sensor group's wander
states take in a hypothesis (``MODE_*``); the model is in docs/method.md §4 and §6."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GYRO_DRIFT_PRIOR, GyroPrior


@dataclass(frozen=True)
class AccelPrior(GyroPrior):
    """What is known of the accelerometer corrections before a session (the block's history): per
    body axis the expected correction and its 1σ, m/s² (an axis the history never observed carries
    the fit's own ``prior_f_sigma``)."""


@dataclass(frozen=True)
class BatchConfig:
    """Parameters of the batch estimator beyond the countdown's shape (:class:`~sinsbench.core.countdown.Countdown`).

    Attributes:
        block_seconds: length of the blocks the filter steps by, s (the position and heading are
            observed at their ends).
        prior_f_sigma: prior 1σ of each accelerometer correction, m/s² (1e-3 ≈ 0.1 mg, ten times the
            storage drift the paper measured); it bounds what a horizontal bias, unseen, can
            leak through the tilt into the gyro estimate: W_ie · σ / g ≈ 7e-9 rad/s (0.0015 °/h).
        prior_g_sigma: prior 1σ of each gyro correction, rad/s (10 °/h,
            :data:`sinsbench.core.alignment.GYRO_DRIFT_PRIOR`); gyrocompassing, it is also what the
            unobservable east gyro may be off by, and so enters the azimuth sigma.
        heading_sigma_rad: prior 1σ of the surveyed heading (rad).
        unobservable_ratio: posterior/prior variance above which a direction is not observable:
            sin²(10°) (the data must have shrunk its variance by 97 %). A test on eigen-directions
            of the covariance, never on body axes.
        lsb: the block's dv and dth LSBs, m/s and rad (its EDS, read from the block at identify):
            the floor of the measured noise (the rounding of the increments); None: no floor.
        tilt_sigma_rad: prior 1σ of the initial horizontal tilt error, rad (large: the data, not
            the prior, level the block; the horizontal accelerometer corrections stay unobservable).
        velocity_sigma_m_s: prior 1σ of the block's velocity at the start, m/s (a swaying block
            moves: 2′ at 1 Hz, 20 m above the pivot is 0.07 m/s).
        lever_sigma_m: prior 1σ of each body component of the lever arm ``r_b`` from the sway
            pivot to the block, m.
        position_sigma_m: 1σ of the model error of the observed position per block in a swaying
            hypothesis, m (the lever arm turned by the tilt error, ``|r| · |ψ|``).
        still_position_sigma_m: the same in a still hypothesis, m: a still launcher has no lever
            arm, so only a floor for the numbers (a variance of 1e-14 m², where a 1 s block's
            position innovation at 10 µg/√Hz has ~3e-9 m²). The swaying model's 1e-5 m there
            (1e-10 m²) is a few % of that innovation: the velocity random walk measured from the
            innovations came out 3–15 % low at 10 µg/√Hz (method.md §6).
        accel_rrw: accelerometer bias random walk assumed, m/s²/√s (0: constant biases; > 0: the
            estimate is the bias at the end and its sigma includes the walk).
        gyro_rrw: gyro bias random walk assumed, rad/s/√s (as ``accel_rrw``).
        fit_random_walk: the final fit weighs the bias random walks too (every pair of
            :data:`RANDOM_WALK_GRID`, never below ``accel_rrw``/``gyro_rrw``, averaged by their
            posterior weights, :func:`walk_weights`): a bias that wanders is then estimated at the
            end of the data, with the sigma of that end value.
        fit_wander: the final fit's hypotheses include Gauss–Markov biases
            (:data:`GAUSS_MARKOV_SIGMAS` × :data:`GAUSS_MARKOV_TAUS`) and, for the accelerometers,
            bias ramps (a block still warming up, :data:`RAMP_VERTICAL_SIGMA`), beside the walks.
        accel_bias_instability, gyro_bias_instability: the block's specified Gauss–Markov bias,
            stationary 1σ, m/s² and rad/s (0: none specified). Every hypothesis but the ramps then
            carries it (the floor of the wander, as ``accel_rrw`` is of the walks): 240 s of data
            cannot tell a gyro bias instability of a few tenths of °/h from none (it gains ~1.5 in
            log-likelihood, where the prior favours steady by 4.8), so its sigma must come from the spec.
        accel_bias_tau_s, gyro_bias_tau_s: its correlation times, s.
        wander_stated: the block's wander is stated, a zero included (a maker's "no bias
            instability, no bias random walk": a steady block's spec). With it, or with any
            wander figure above 0, a sensor group's steady hypothesis is the spec's and its prior
            :data:`~sinsbench.estimators.batch.hypotheses.SPEC_STEADY_PRIOR`; without (nothing
            known of the wander) :data:`~sinsbench.estimators.batch.hypotheses.STEADY_PRIOR`.
        fit_still: the final fit weighs a still launcher (the gyro means, no lever arm) against
            a swaying one by the data (method.md §6); False: the swaying model alone, whose gyro
            sigma on a still block is the gyro-carried tilt's against the accelerometers'.
        gyro_prior: what the block's history knows of the gyro corrections (per axis mean and
            1σ, rad/s), or None: zero ± ``prior_g_sigma``. It is the fit's initial gyro state and
            covariance and the gyrocompass' east-gyro prior; the observability test still judges
            against ``prior_g_sigma`` (what the data shrank, not what the history knew).
        accel_prior: the same for the accelerometer corrections (m/s²), or None: zero ±
            ``prior_f_sigma``; the observability test judges against ``prior_f_sigma``.
        prior_check: test the data's own estimate against ``gyro_prior`` and ``accel_prior`` per
            sensor group at the end (χ² at ``prior_alpha``), and drop a group's prior that the data
            disagree with (:mod:`sinsbench.estimators.batch.prior_check`); False: the prior is kept.
        prior_alpha: that test's false-alarm rate.
    """

    block_seconds: float = 1.0
    prior_f_sigma: float = 1e-3
    prior_g_sigma: float = GYRO_DRIFT_PRIOR
    heading_sigma_rad: float = 1e-4
    unobservable_ratio: float = math.sin(math.radians(10.0)) ** 2
    lsb: tuple[float, float] | None = None
    tilt_sigma_rad: float = 1e-2
    velocity_sigma_m_s: float = 0.3
    lever_sigma_m: float = 30.0
    position_sigma_m: float = 1e-5
    still_position_sigma_m: float = 1e-7
    accel_rrw: float = 0.0
    gyro_rrw: float = 0.0
    fit_random_walk: bool = True
    fit_wander: bool = True
    accel_bias_instability: float = 0.0
    gyro_bias_instability: float = 0.0
    accel_bias_tau_s: float = 600.0
    gyro_bias_tau_s: float = 600.0
    wander_stated: bool = False
    fit_still: bool = True
    gyro_prior: GyroPrior | None = None
    accel_prior: AccelPrior | None = None
    prior_check: bool = False
    prior_alpha: float = 0.01

    def __post_init__(self) -> None:
        if not 0.0 < self.prior_alpha < 0.5:
            raise ValueError(f"BatchConfig.prior_alpha must be in (0, 0.5), got {self.prior_alpha!r}")
        for k in ("accel_bias_instability", "gyro_bias_instability", "accel_rrw", "gyro_rrw"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"BatchConfig.{k} must be a finite value ≥ 0, got {v!r}")
        for k in ("accel_bias_tau_s", "gyro_bias_tau_s"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"BatchConfig.{k} must be a finite time > 0 s, got {v!r}")

    @property
    def east_gyro_prior(self) -> float | GyroPrior:
        """The gyrocompass' east-gyro prior (:func:`sinsbench.core.alignment.align`): the history's,
        else the isotropic ``prior_g_sigma``."""
        return self.prior_g_sigma if self.gyro_prior is None else self.gyro_prior

    def gyro_prior_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The fit's initial gyro correction and its covariance, rad/s and (rad/s)² (a history's
        prior less the specified Gauss–Markov variance, which the wander state carries)."""
        return _prior_state(self.gyro_prior, self.prior_g_sigma, self.gyro_bias_instability)

    def accel_prior_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The fit's initial accelerometer correction and its covariance, m/s² and (m/s²)², as
        :meth:`gyro_prior_state` for the gyros."""
        return _prior_state(self.accel_prior, self.prior_f_sigma, self.accel_bias_instability)

    def floor_mode(self, j: int) -> tuple[float, float, float]:
        """``(mode, a, b)`` of sensor group ``j`` (0 accelerometers, 1 gyros) in every hypothesis
        but the ramps: the specified Gauss–Markov bias, or none."""
        s, tau = (
            (self.accel_bias_instability, self.accel_bias_tau_s)
            if j == 0
            else (self.gyro_bias_instability, self.gyro_bias_tau_s)
        )
        return (float(MODE_GAUSS_MARKOV), s * s, 1.0 / tau) if s > 0.0 else (float(MODE_NONE), 0.0, 0.0)

    def floor_hypothesis(self) -> NDArray[np.float64]:
        """The one hypothesis of the running filter: the configured walks and specified Gauss–Markov biases."""
        return np.array([[self.accel_rrw**2, self.gyro_rrw**2, *self.floor_mode(0), *self.floor_mode(1)]])


MODE_NONE, MODE_GAUSS_MARKOV, MODE_RAMP, MODE_THERMAL = 0, 1, 2, 3
"""What the wander states ``m`` of a sensor group are in a hypothesis (:func:`walk_grid`): absent,
a Gauss–Markov bias added to the (constant or walking) bias, the rate of the bias (a ramp), or
the bias' temperature coefficient ``k`` (the bias ``b_end + k·(T(t) − T_end)``, ``k`` constant)."""


def _prior_state(
    prior: GyroPrior | None, prior_sigma: float, bias_instability: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A sensor group's initial correction and covariance (SI): the prior's mean and its variance
    less the specified Gauss–Markov variance (the wander state carries that part of a new
    power-up's bias; at least a tenth of it is kept), else zero at ``prior_sigma``."""
    if prior is None:
        return np.zeros(3), np.eye(3) * prior_sigma**2
    var = np.asarray(prior.sigma_b) ** 2
    var = np.maximum(var - bias_instability**2, 0.1 * var)
    return np.asarray(prior.mean_b, dtype=float), np.diag(var)
