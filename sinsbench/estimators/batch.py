"""An estimator beyond the paper's: one fit over all the still data of the session (the alignment
window and every stage) that carries the motion of a swaying launcher, at the Cramér–Rao bound
for white noise, its corrections referred to the end of the countdown (the moment of launch).

Model (method.md §7). A launcher is quasi-static, not still: wind tilts it by ``a(t)`` about the
horizontal axes and the block, ``r_b`` (body axes) from the pivot, moves by
``(C_bt(t) - C_bt(0)) r_b``. The gyros see the sway exactly, so the strapdown navigation of
:mod:`sinsbench.core.navigation` (attitude from the gyros, velocity and position in the tangent
frame from the accelerometers) carries it: the navigated position is the lever-arm motion plus
the navigation error. Per block of ``block_seconds`` the estimator observes

* the navigated position ``P(t_k) = (C(t_k) - C(0)) r_b + δp(t_k)`` (the lever arm as a
  regressor built from the gyro attitude; bounded, zero-mean in velocity), and
* the heading change ``z_k = rotvec(C(t_k) C(0)')_up = ψ_up(0) - ψ_up(t_k)`` (sway turns the block
  about horizontal axes only: the true heading does not change),

and the error state ``[δp, δv, ψ, f_b, g_b, r_b, ψ_up(0)]`` follows the linear error equations of a
still navigator (``δv' = [g×]ψ - 2[w×]δv - C f_b``, ``ψ' = C g_b - [w×]ψ``: the tilt–gyro
coupling and the Earth-rate coupling are in the model). A Kalman filter over the blocks is the
least-squares fit of that model, computed recursively: its state and covariance are the fit's
sufficient statistics, so adding a block, or looking at the estimate (a preview), costs the same
at any length of the countdown. Its estimate is that of the *last* block: with a bias that wanders
(``accel_rrw``/``gyro_rrw``: the biases as random walks) it is the bias at the end; with constant
biases (the default) it is the fit over all the data.

Wander (method.md §7). Six more states ``m_f``, ``m_g`` (body axes) carry, by hypothesis, a
first-order Gauss–Markov bias added to ``f_b``/``g_b`` (``m' = -m/τ + w``, stationary at the
start) or the rate of the accelerometer bias (a ramp: a block still warming up), or nothing. The
final fit averages over a grid of such hypotheses and of bias random walks by their posterior
weights (:func:`walk_grid`, :func:`walk_weights`); a specified bias instability
(``accel_bias_instability``/``gyro_bias_instability``) is the floor every hypothesis but the ramps
carries, as ``accel_rrw``/``gyro_rrw`` are of the walks. The running filter (previews, the stages'
snapshots) steps the floor hypothesis alone: a block costs the same at any length.

Noise. Every sigma comes from noise measured in the session's own data, never from the scatter of
sub-means (which counts sway as noise): the angle random walk per gyro from the second
differences of the increments (the sway, below a few hertz, cancels in them), the velocity random
walk per tangent axis from the filter's own position innovations (the residuals of the model:
lever arm, sway and pad vibration do not enter them). With too few blocks to measure it
(``MIN_NOISE_DOF``) every sigma is NaN (the review refuses it); a session that short is refused
before it starts (:func:`sinsbench.estimators.check_session_length`).

Priors close the system: heading from the surveyed azimuth (or free when gyrocompassing), the
initial tilt free (levelling absorbs the horizontal accelerometer corrections), every correction
zero-mean within what a calibrated block drifts by, the lever arm within ``lever_sigma_m``. The
posterior covariance then says what the data saw: a direction whose variance the data did not
shrink below sin²(10°) of its prior is not observable — exactly method.md §6 (the horizontal
plane for the accelerometers; east for the gyros without an azimuth), derived, not hard-coded.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GYRO_DRIFT_PRIOR, Alignment, align
from sinsbench.core.attitude import skew
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.countdown import Countdown
from sinsbench.core.fitting import MIN_NOISE_DOF
from sinsbench.core.navigation import navigate
from sinsbench.core.observability import from_directions
from sinsbench.core.site import Site
from sinsbench.estimators.base import Estimate, EstimatorBase, StageResult, run_on_record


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
        position_sigma_m: 1σ of the model error of the observed position per block, m (the lever
            arm turned by the tilt error, ``|r| · |ψ|``; well below the noise).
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
    accel_rrw: float = 0.0
    gyro_rrw: float = 0.0
    fit_random_walk: bool = True
    fit_wander: bool = True
    accel_bias_instability: float = 0.0
    gyro_bias_instability: float = 0.0
    accel_bias_tau_s: float = 600.0
    gyro_bias_tau_s: float = 600.0

    def __post_init__(self) -> None:
        for k in ("accel_bias_instability", "gyro_bias_instability", "accel_rrw", "gyro_rrw"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"BatchConfig.{k} must be a finite value ≥ 0, got {v!r}")
        for k in ("accel_bias_tau_s", "gyro_bias_tau_s"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"BatchConfig.{k} must be a finite time > 0 s, got {v!r}")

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


RANDOM_WALK_GRID = (
    np.array([0.0, 3e-12, 1e-11, 3e-11, 1e-10, 3e-10, 1e-9, 3e-9]),
    np.array([0.0, 1e-16, 3e-16, 1e-15, 3e-15, 1e-14, 3e-14, 1e-13]),
)
"""The bias random walks the final fit tries (variances per second: accelerometers m²/s⁵, gyros
rad²/s³), each row at once in one pass (the gyros', then the accelerometers'); it keeps the most
likely. Zero is a steady bias; the largest are 55 µg/√h
and 1.1 °/h/√h, beyond a tactical block's wander. Over 240 s a walk of ``q`` moves the bias by
``√(q·240 s)``: 0.03 µg to 85 µg, 0.03 °/h to 1 °/h."""

UP_SNAP_COS = math.cos(1e-4)
"""One observed accelerometer direction within 1e-4 rad of the measured up is the up itself. The
eigenvector of the posterior is the up only to the ratio of its cross terms to the prior variance
of the unobserved horizontal plane (1e-6 m²/s⁴): averaging over the bias walks (:func:`walk_weights`)
adds the spread of the hypotheses' estimates, which tilts it by ~1e-6 rad; a block whose pose
observes another direction is off the up by far more (one pose observes the vertical alone)."""

WALK_MIN_BLOCKS = 60
"""Blocks (1 s each) the final fit needs before it weighs bias walks at all: in a shorter record the
likelihood cannot tell a walk of the grid from none, so the average would return the prior's
spread (a 10 s session's horizontal gyro sigma doubled to 1.3 °/h, past the trust limit). Below
it the fit is the steady-bias one and its sigma is that of a steady bias: a session under a
minute does not account for wander."""

STEADY_PRIOR = 0.9
"""Prior probability that a sensor group's bias is steady (no random walk), per group, where the
profile states no wander for it (:func:`steady_prior`; :data:`SPEC_STEADY_PRIOR` where it does);
the rest is spread evenly over the grid's walks (log-uniform in the walk). No walk of the grid is
favoured before the data: the posterior weights of :func:`walk_weights` then rest on the
likelihoods alone.

Why not keep the most likely walk when it gains enough (the test this replaced, a gain of 1 in
log-likelihood): on white noise the most likely walk of the grid gains more than 1 in about one
record in ten per group (30 seeded 240 s quiet records with their Gauss–Markov wander off: 3 of 30
gyro grids above 1, the largest 2.1), and a kept walk refers the estimate to the end with all its
sigma, 2–3 × N/√T; a higher threshold instead drops walks that move the end value by a sigma or
two. Averaging over the walks by their posterior weights has neither step."""

SPEC_STEADY_PRIOR = 0.99
"""Prior probability that a sensor group wanders no more than the profile states (its specified
Gauss–Markov bias instability and bias random walk), when it states any (:func:`steady_prior`):
one block in a hundred beyond its maker's figure. The spec is then the steady hypothesis and the
grid's larger wanders share 0.01. At :data:`STEADY_PRIOR`'s 0.9 the average over those larger
wanders widened the sigma of a block within its spec by 4–11 % (one session in ten by 15–60 %:
the noise of that record hints at a wander); at 0.99 its sigma is the bound's to 1 %
(``python -m bench.prior_sweep``, docs/benchmarks.md). A block that wanders beyond its spec wins
the larger wanders' weight from the likelihood alone, and the session says so
(:func:`wander_weights`, ``sinsbench.session.review.wander_warnings``)."""



_UG = 9.80665e-6  # m/s² per µg
_DEG_H = math.radians(1.0) / 3600.0  # rad/s per °/h

GAUSS_MARKOV_TAUS = (60.0, 300.0)
"""Correlation times (s) of the Gauss–Markov bias hypotheses of the final fit (method.md §7): a
bias instability wanders on 10²–10³ s; shorter than the 1 s blocks it is white noise, much longer
than the record a random walk (the walks above)."""

GAUSS_MARKOV_SIGMAS = (np.array([5.0, 15.0, 45.0]) * _UG, np.array([0.05, 0.15, 0.45]) * _DEG_H)
"""Stationary 1σ of the Gauss–Markov bias hypotheses, accelerometers (m/s²: 5, 15, 45 µg) and
gyros (rad/s: 0.05, 0.15, 0.45 °/h), each with every :data:`GAUSS_MARKOV_TAUS`: a factor of 3
apart, from below the white floor of a 240 s record (3 µg, 0.077 °/h for a tactical block) to
beyond a tactical block's instability. The final fit averages over them by posterior weight, as
over the walks."""

RAMP_VERTICAL_SIGMA = 3.0 * _UG
"""Prior 1σ of the rate of change of the accelerometer bias along the up, m/s³ (3 µg/s): a block
still warming up (method.md §7) — its scale factors drift with temperature, and along gravity a
scale change is a bias of ``sc·g·ΔT`` (20 ppm/°C × 0.01 °C/s is 2 µg/s)."""

RAMP_HORIZONTAL_SIGMA = 0.05 * _UG
"""Prior 1σ of the rate of the accelerometer bias across the up, m/s³ (0.05 µg/s: 15 µg/°C of
bias coefficient at 0.003 °C/s). Across gravity only the bias coefficient acts, and a horizontal
bias ramp is seen only as a gyro bias (the tilt follows it: r/g), so this prior is what a warming
block's horizontal accelerometers may leak into the horizontal gyro estimate: 0.01 °/h."""

RAMP_RATE_WALKS = (0.0, 1e-12)
"""Random walks of the ramp's rate along the up, m²/s⁷, of the ramp hypotheses: 0 a straight
ramp, 1e-12 one whose rate changes by ~1.5 µg/s over 240 s (a warm-up's exponential halves its
rate in 200 s at a 300 s time constant; a straight ramp leaves ~40 µg of curvature)."""

MODE_NONE, MODE_GAUSS_MARKOV, MODE_RAMP, MODE_THERMAL = 0, 1, 2, 3
"""What the wander states ``m`` of a sensor group are in a hypothesis (:func:`walk_grid`): absent,
a Gauss–Markov bias added to the (constant or walking) bias, the rate of the bias (a ramp), or
the bias' temperature coefficient ``k`` (the bias ``b_end + k·(T(t) − T_end)``, ``k`` constant)."""

THERMAL_VERTICAL_SIGMA = 30.0 * _UG
"""Prior 1σ of the accelerometer bias' temperature coefficient along the up, m/s²/°C (30 µg/°C):
the bias coefficient of a tactical block after its lab compensation (8–15 µg/°C) plus its scale
coefficient read along gravity (10–20 ppm/°C × 1 g), which along the up is a bias ∝ T too."""

THERMAL_HORIZONTAL_SIGMA = 15.0 * _UG
"""Prior 1σ of the accelerometer bias' temperature coefficient across the up, m/s²/°C (15 µg/°C:
the bias coefficient alone; across gravity a scale change reads nothing)."""

THERMAL_MIN_CHANGE_C = 0.1
"""The temperature change over the record (range of the block means, °C) from which the final fit
models the bias as thermal: below it a coefficient within the prior moves the bias by less than
3 µg / 0.003 °/h, under the white floor of a 240 s record, and the grid is the one without
temperature (the specified Gauss–Markov floor kept as it is: the thermal grid makes it a walk, a
worse model of a steady block's wander)."""

THERMAL_GYRO_SIGMA = 0.03 * _DEG_H
"""Prior 1σ of each gyro bias' temperature coefficient, rad/s/°C (0.03 °/h/°C: 0.01–0.02 °/h/°C
of bias coefficient; the scale coefficient × Earth rate adds 1e-4 °/h/°C)."""


def _group_hypotheses(
    q: NDArray[np.float64],
    j: int,
    floor: tuple[float, float, float] = (0.0, 0.0, 0.0),
    wander: bool = True,
    thermal: bool = False,
) -> NDArray[np.float64]:
    """The hypotheses of one sensor group (``j`` 0 accelerometers, 1 gyros), rows
    ``[q_walk, mode, a, b]``: every walk of ``q`` with the group's ``floor`` mode (the specified
    Gauss–Markov bias, or none); with ``wander``, every Gauss–Markov bias of the grid larger than
    the floor's (``a`` its variance, ``b`` = 1/τ) and for the accelerometers the ramps (``a`` the
    variance of the vertical rate, ``b`` its random walk), each on the lowest walk. With
    ``thermal`` (every block has its temperature) every walk carries the thermal bias instead of
    the floor (``a`` the prior variance of the temperature coefficient, vertical for the
    accelerometers; the floor's Gauss–Markov bias, which needs the one wander state too, as a walk
    of ``2s²/τ``) and the ramps are left out: a block's bias follows its temperature whatever else
    it does, and at a steady temperature the thermal state does nothing (the walk alone)."""
    if thermal:
        q_th = q + (2.0 * floor[1] * floor[2] if floor[0] == MODE_GAUSS_MARKOV else 0.0)
        s_th = THERMAL_VERTICAL_SIGMA if j == 0 else THERMAL_GYRO_SIGMA
        rows = [[qi, MODE_THERMAL, s_th**2, 0.0] for qi in q_th]
    else:
        rows = [[qi, *floor] for qi in q]
    if wander:
        s0 = math.sqrt(floor[1]) if floor[0] == MODE_GAUSS_MARKOV else 0.0
        rows += [
            [q[0], MODE_GAUSS_MARKOV, s**2, 1.0 / tau]
            for s in GAUSS_MARKOV_SIGMAS[j]
            if s > s0
            for tau in GAUSS_MARKOV_TAUS
        ]
        if j == 0 and not thermal:
            rows += [[q[0], MODE_RAMP, RAMP_VERTICAL_SIGMA**2, qr] for qr in RAMP_RATE_WALKS]
    return np.array(rows, dtype=float)


def walk_grid(cfg: BatchConfig | None = None, thermal: bool = False) -> NDArray[np.float64]:
    """Every pair of the groups' hypotheses (:func:`_group_hypotheses`): rows ``[q_accel, q_gyro,
    mode_f, a_f, b_f, mode_g, a_g, b_g]`` (the walks m²/s⁵ and rad²/s³, each at least the
    configured walk; the gyro's fastest), the wander states as ``cfg`` says (``fit_wander``, the
    specified Gauss–Markov biases); ``thermal``: the walks carry the thermal bias, no ramps."""
    cfg = cfg or BatchConfig()
    hf = _group_hypotheses(
        np.maximum(RANDOM_WALK_GRID[0], cfg.accel_rrw**2), 0, cfg.floor_mode(0), cfg.fit_wander, thermal
    )
    hg = _group_hypotheses(
        np.maximum(RANDOM_WALK_GRID[1], cfg.gyro_rrw**2), 1, cfg.floor_mode(1), cfg.fit_wander, thermal
    )
    i, k = np.meshgrid(np.arange(hf.shape[0]), np.arange(hg.shape[0]), indexing="ij")
    a, b = hf[i.ravel()], hg[k.ravel()]
    return np.c_[a[:, 0], b[:, 0], a[:, 1:], b[:, 1:]]


def _hypotheses(rw: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows of ``[q_accel, q_gyro]`` (walks alone) widened to the 8 columns of :func:`walk_grid`."""
    rw = np.atleast_2d(np.asarray(rw, dtype=float))
    if rw.shape[1] == 8:
        return rw
    return np.c_[rw[:, :2], np.zeros((rw.shape[0], 6))]


def _group_cols(j: int) -> list[int]:
    return [j, 2, 3, 4] if j == 0 else [j, 5, 6, 7]


def steady_prior(cfg: BatchConfig, j: int) -> float:
    """Prior probability that sensor group ``j`` (0 accelerometers, 1 gyros) wanders no more than
    its steady hypothesis says: :data:`SPEC_STEADY_PRIOR` when the profile states its wander (a
    Gauss–Markov bias instability or a bias random walk), else :data:`STEADY_PRIOR`."""
    s, q = (cfg.accel_bias_instability, cfg.accel_rrw) if j == 0 else (cfg.gyro_bias_instability, cfg.gyro_rrw)
    return SPEC_STEADY_PRIOR if (s > 0.0 or q > 0.0) else STEADY_PRIOR


def _steady_pair(cfg: BatchConfig, steady: tuple[float, float] | None) -> tuple[float, float]:
    """The steady prior of each group: ``steady`` where given, else :func:`steady_prior`'s."""
    return (steady_prior(cfg, 0), steady_prior(cfg, 1)) if steady is None else steady


def _steady_rows(rw: NDArray[np.float64], cfg: BatchConfig, j: int) -> NDArray[np.bool_]:
    """Which hypotheses ``rw`` (rows of :func:`walk_grid`) hold group ``j`` steady: the configured
    walk (0 by default) and no wander state beyond the specified one; in a thermal grid the same
    walk with the thermal bias (the floor's Gauss–Markov bias as its walk, :func:`_group_hypotheses`)."""
    cols = _group_cols(j)
    fm = cfg.floor_mode(j)
    floor = cfg.accel_rrw**2 if j == 0 else cfg.gyro_rrw**2
    th = rw[:, cols[1]] == MODE_THERMAL
    if th.any():
        floor = floor + (2.0 * fm[1] * fm[2] if fm[0] == MODE_GAUSS_MARKOV else 0.0)
    return np.asarray((rw[:, j] <= floor) & (np.all(rw[:, cols[1:]] == np.array(fm), axis=1) | th))


def walk_prior(
    rw: NDArray[np.float64], cfg: BatchConfig, steady: tuple[float, float] | None = None
) -> NDArray[np.float64]:
    """Prior weights of the hypotheses ``rw`` (rows of :func:`walk_grid`): per group its steady
    prior (:func:`steady_prior`, or ``steady`` given per group) on the steady hypothesis
    (:func:`_steady_rows`) and the rest evenly over the group's other hypotheses (walks,
    Gauss–Markov biases, ramps), the groups independent. A single hypothesis has weight 1.

    A group hypothesis the grid holds more than once (a specified walk at or above the grid's
    second walk: the walks below it are raised to it, so the steady row repeats) shares its
    weight among its copies, so the steady prior stays ``p`` (and the Bayes factor of
    :func:`wander_evidence` true); a grid without copies is weighed as it always was, to the bit."""
    rw = _hypotheses(rw)
    if rw.shape[0] == 1:
        return np.ones(1)
    out = np.ones(rw.shape[0])
    for j, p in enumerate(_steady_pair(cfg, steady)):
        st = _steady_rows(rw, cfg, j)
        n_walk = int(np.unique(rw[~st][:, _group_cols(j)], axis=0).shape[0]) if np.any(~st) else 0
        out *= np.where(st, p, (1.0 - p) / max(n_walk, 1)) if n_walk else 1.0
        _, at, count = np.unique(rw[:, _group_cols(j)], axis=0, return_inverse=True, return_counts=True)
        if count.min() != count.max():  # copies of a group hypothesis (each row of the other group has them)
            out /= count[np.ravel(at)]
    return out / out.sum()


def walk_weights(
    loglik: NDArray[np.float64],
    rw: NDArray[np.float64],
    cfg: BatchConfig,
    steady: tuple[float, float] | None = None,
) -> NDArray[np.float64]:
    """Posterior weights of the walk hypotheses given their log-likelihoods (sum 1); ``steady``
    as :func:`walk_prior`."""
    lp = np.asarray(loglik, dtype=float) + np.log(walk_prior(rw, cfg, steady))
    w = np.exp(lp - lp.max())
    return np.asarray(w / w.sum(), dtype=np.float64)


def wander_weights(w: NDArray[np.float64], rw: NDArray[np.float64], cfg: BatchConfig) -> NDArray[np.float64]:
    """Per group (accelerometers, gyros) the posterior weight ``w`` puts on the hypotheses that are
    not its steady one (:func:`_steady_rows`): the probability, given the data, that the group's
    bias wanders beyond what the configuration (the profile's spec) states."""
    rw = _hypotheses(rw)
    if rw.shape[0] == 1:
        return np.zeros(2)
    return np.array([float(w[~_steady_rows(rw, cfg, j)].sum()) for j in range(2)])


def wander_evidence(
    beyond: NDArray[np.float64], cfg: BatchConfig, steady: tuple[float, float] | None = None
) -> NDArray[np.float64]:
    """Per group the Bayes factor of a wander beyond the steady hypothesis against it: the
    posterior odds of ``beyond`` (:func:`wander_weights`) over the prior odds (:func:`steady_prior`,
    or ``steady`` as the weights had it), what the data alone say, whatever the prior (1: they
    cannot tell; above 10: strong evidence). At most 1e12 × the prior odds (a posterior that
    rounds to 1)."""
    b = np.minimum(beyond, 1.0 - 1e-12)
    p = np.array(_steady_pair(cfg, steady))
    return np.asarray(b / (1.0 - b) * p / (1.0 - p), dtype=np.float64)


def mixture(
    w: NDArray[np.float64], xs: NDArray[np.float64], Ps: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The hypotheses' end estimates ``xs`` (G, n) and covariances ``Ps`` (G, n, n) averaged by
    their weights ``w`` (G,): the mean and the covariance of the mixture (within the hypotheses
    plus the spread between them)."""
    x = w @ xs
    d = xs - x
    return x, np.einsum("g,gij->ij", w, Ps) + np.einsum("g,gi,gj->ij", w, d, d)


INNOVATION_BURN_IN = 10
"""Blocks the filter takes before its position innovations count towards the velocity random walk
(the first ones are set by the priors of the initial velocity and lever arm, not by the noise)."""

# --- the error-state filter -------------------------------------------------------------------
_P, _V, _PSI, _F, _G, _R, _C = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15), slice(15, 18), 18
_MF, _MG = slice(19, 22), slice(22, 25)  # the wander states of the accelerometers and gyros (body axes)
_N = 25


def _vec(x: NDArray[np.float64]) -> tuple[float, ...]:
    return tuple(float(f"{v:.4g}") for v in np.ravel(x))


def _ldl_solve4(
    S: NDArray[np.float64], B: NDArray[np.float64], nu: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The factorisation ``S = L D L'`` (``L`` unit lower triangular, ``D`` diagonal) of each 4×4
    ``S`` (G, 4, 4), written out over the leading axis (one vectorised pass, no LAPACK call per
    matrix), and with it ``U = B L'⁻¹`` (G, n, 4) and ``e = L⁻¹ ν`` (G, 4). Returns ``(diag D, U,
    e)``: then ``B S⁻¹ ν = U D⁻¹ e``, ``B S⁻¹ B' = U D⁻¹ U'``, ``log |det S| = Σ log |d|``,
    ``ν' S⁻¹ ν = Σ e²/d``. No square root: a pivot that rounding leaves a hair below zero (a heading
    innovation free within 1 rad, its variance the difference of two equal ones) is taken as it is,
    as an LU solve takes it; a zero pivot (a diverging hypothesis) gives inf or NaN in its rows,
    never an exception: call under ``np.errstate(all="ignore")``."""
    Lo = np.zeros_like(S)  # Lo[:, i, j] = L_ij, i > j
    d = np.empty(S.shape[:2])
    for j in range(4):
        ld = Lo[:, j, :j] * d[:, :j]
        d[:, j] = S[:, j, j] - np.einsum("gk,gk->g", ld, Lo[:, j, :j]) if j else S[:, 0, 0]
        for i in range(j + 1, 4):
            t = S[:, i, j] - np.einsum("gk,gk->g", Lo[:, i, :j], ld) if j else S[:, i, 0]
            Lo[:, i, j] = t / d[:, j]
    U = np.empty_like(B)
    e = np.empty_like(nu)
    U[:, :, 0], e[:, 0] = B[:, :, 0], nu[:, 0]
    for i in range(1, 4):  # forward substitution L u = b, for the rows of B and for ν at once
        U[:, :, i] = B[:, :, i] - np.einsum("gnk,gk->gn", U[:, :, :i], Lo[:, i, :i])
        e[:, i] = nu[:, i] - np.einsum("gk,gk->g", e[:, :i], Lo[:, i, :i])
    return d, U, e


class _Filter:
    """The Kalman filter over blocks: state ``[δp, δv, ψ, f_b, g_b, r_b, ψ_up(0), m_f, m_g]`` (SI,
    tangent frame but the corrections, the lever arm and the wander states, body axes) and its
    covariance, for ``G`` hypotheses of the bias wander at once (``rw``: rows of :func:`walk_grid`,
    or ``[q_accel, q_gyro]`` for walks alone), each with its log-likelihood. Per group the wander
    state ``m`` is, by the hypothesis' mode, absent (zero, no variance), a first-order Gauss–Markov
    bias ``m' = -m/τ + w`` added to the bias (stationary at the start), the rate of the bias
    (``f_b' = m_f``, a ramp; its rate a random walk), or the bias' temperature coefficient
    (``f_b' = m_f·dT/dt``, thermal: the ramp's model with its column of ``Φ`` scaled by each
    block's temperature rate, :func:`_thermal_phi`). Copyable: a preview steps a copy."""

    def __init__(
        self,
        C0: NDArray[np.float64],
        w_t: NDArray[np.float64],
        g: float,
        cfg: BatchConfig,
        heading: float,
        rw: NDArray[np.float64] | None = None,
    ):
        self.C0, self.w_t, self.g, self.cfg = C0, w_t, g, cfg
        self.surveyed = heading < 0.01
        self.rw = cfg.floor_hypothesis() if rw is None else _hypotheses(rw)
        G = self.rw.shape[0]
        P = np.zeros((_N, _N))
        P[_V, _V] = np.eye(3) * cfg.velocity_sigma_m_s**2
        P[_PSI, _PSI] = np.diag([cfg.tilt_sigma_rad**2, cfg.tilt_sigma_rad**2, heading**2])
        P[_F, _F] = np.eye(3) * cfg.prior_f_sigma**2
        P[_G, _G] = np.eye(3) * cfg.prior_g_sigma**2
        P[_R, _R] = np.eye(3) * cfg.lever_sigma_m**2
        P[_C, _C] = P[8, 8] = P[8, _C] = P[_C, 8] = heading**2  # ψ_up(0) is the initial heading error
        self.x = np.zeros((G, _N))
        self.P = np.broadcast_to(P, (G, _N, _N)).copy()
        self.up_b = C0[2].copy()  # the up in body axes
        for i, h in enumerate(self.rw):
            self.P[i, _MF, _MF], self.P[i, _MG, _MG] = self._wander_prior(h)
        self.thermal = (np.flatnonzero(self.rw[:, 2] == MODE_THERMAL), np.flatnonzero(self.rw[:, 5] == MODE_THERMAL))
        self.temp_change = 0.0  # Σ of the blocks' temperature changes, °C (the thermal prior at the end)
        self.t = 0.0
        self.innov = np.zeros((G, 3))  # Σ ν²/S per tangent axis (position innovations)
        self.loglik = np.zeros(G)
        self.count = 0
        self.innov_n = 0
        self._cache: dict[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}  # by step length
        self._last_q: tuple[tuple, NDArray[np.float64], NDArray[np.float64]] | None = None  # the last noise, its (Φ, Q)
        self._phi: NDArray[np.float64] | None = None  # the last Φ stepped with, and Φ' contiguous
        self._phi_t = np.zeros((0, _N, _N))
        F = np.zeros((_N, _N))
        F[_P, _V] = np.eye(3)
        F[_V, _PSI] = skew([0.0, 0.0, g])
        F[_V, _V] = -2.0 * skew(w_t)
        F[_V, _F] = -C0
        F[_PSI, _PSI] = -skew(w_t)
        F[_PSI, _G] = C0
        self.F = F

    def _wander_prior(self, h: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Initial covariance of ``m_f`` and ``m_g`` under hypothesis ``h`` (a row of :func:`walk_grid`)."""
        uu = np.outer(self.up_b, self.up_b)
        across = {MODE_RAMP: RAMP_HORIZONTAL_SIGMA, MODE_THERMAL: THERMAL_HORIZONTAL_SIGMA}
        out = []
        for j, (mode, a) in enumerate(((h[2], h[3]), (h[5], h[6]))):
            if mode == MODE_GAUSS_MARKOV or (mode == MODE_THERMAL and j == 1):  # each axis alike
                out.append(np.eye(3) * a)
            elif mode in across:  # the accelerometers' rate or coefficient: ``a`` along the up, its own across
                out.append(across[mode] ** 2 * (np.eye(3) - uu) + a * uu)
            else:
                out.append(np.zeros((3, 3)))
        return out[0], out[1]

    def _model(self, h: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(F, Qc) of the continuous model under hypothesis ``h``, ``Qc`` its own wander noise (the
        bias walks and the wander state's; the white noise is :meth:`_basis`'s units)."""
        F = self.F.copy()
        Qc = np.zeros((_N, _N))
        Qc[_F, _F] = np.eye(3) * h[0]
        Qc[_G, _G] = np.eye(3) * h[1]
        groups = ((h[2], h[3], h[4], _MF, _F, _V, -1.0), (h[5], h[6], h[7], _MG, _G, _PSI, 1.0))
        for mode, a, b, M, B, row, sign in groups:
            if mode == MODE_GAUSS_MARKOV:  # the bias is B + m: m enters where B does
                F[row, M] = sign * self.C0
                F[M, M] = -b * np.eye(3)
                Qc[M, M] = 2.0 * a * b * np.eye(3)
            elif mode == MODE_RAMP:  # B' = m, the rate's random walk along the up
                F[B, M] = np.eye(3)
                Qc[M, M] = b * np.outer(self.up_b, self.up_b)
            elif mode == MODE_THERMAL:  # B' = m·dT/dt: the ramp's, its column scaled per block (_thermal_phi)
                F[B, M] = np.eye(3)
        return F, Qc

    def end_estimates(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per hypothesis, ``[ψ, f_b, g_b, r_b]`` at the end of the data (the bias at the end:
        ``f_b + m_f`` under a Gauss–Markov hypothesis, ``f_b`` otherwise) and its covariance,
        shapes (G, 12) and (G, 12, 12)."""
        G = self.rw.shape[0]
        A = np.zeros((G, 12, _N))
        A[:, np.arange(12), np.r_[6:18]] = 1.0
        for j, (col, M) in enumerate(((2, _MF), (5, _MG))):
            gm = self.rw[:, col] == MODE_GAUSS_MARKOV
            A[np.ix_(gm, np.arange(3 + 3 * j, 6 + 3 * j), np.r_[M])] = np.eye(3)
        x = np.einsum("gij,gj->gi", A, self.x)
        P = A @ self.P @ np.swapaxes(A, 1, 2)
        return x, 0.5 * (P + np.swapaxes(P, 1, 2))

    def prior_variances(self, T: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per hypothesis, the prior variance of each accelerometer and gyro bias at ``T`` s (the
        isotropic part: a ramp's vertical prior is left out, the horizontal plane is what the
        observability test must judge), SI²."""
        h = self.rw
        vf = self.cfg.prior_f_sigma**2 + h[:, 0] * T
        vf = vf + np.where(h[:, 2] == MODE_GAUSS_MARKOV, h[:, 3], 0.0)
        vf = vf + np.where(h[:, 2] == MODE_RAMP, (RAMP_HORIZONTAL_SIGMA * T) ** 2, 0.0)
        vf = vf + np.where(h[:, 2] == MODE_THERMAL, (THERMAL_HORIZONTAL_SIGMA * self.temp_change) ** 2, 0.0)
        vg = self.cfg.prior_g_sigma**2 + h[:, 1] * T + np.where(h[:, 5] == MODE_GAUSS_MARKOV, h[:, 6], 0.0)
        vg = vg + np.where(h[:, 5] == MODE_THERMAL, h[:, 6] * self.temp_change**2, 0.0)
        return vf, vg

    def copy(self) -> _Filter:
        c = object.__new__(_Filter)
        c.__dict__.update(self.__dict__)
        c.x, c.P, c.innov, c.loglik = self.x.copy(), self.P.copy(), self.innov.copy(), self.loglik.copy()
        return c

    def _basis(self, h: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The transition over ``h`` seconds and the discrete process noise of each unit intensity,
        per hypothesis (Van Loan's exact discretisation): ``Φ`` (G, N, N) and ``Qk`` (G, 7, N, N),
        the noise of a unit velocity random walk per tangent axis, of a unit angle random walk per
        gyro, and the hypothesis' own wander noise (its bias walks and wander state). ``Q = ∫ Φ(s)
        Qc Φ(s)' ds`` is linear in ``Qc``, so the noise of any measured white noise is a weighted
        sum of these: the ``expm`` run once per step length (the six white units once per distinct
        wander model ``F``), not per block (the running filter's noise changes at every block)."""
        key = round(h, 12)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        from scipy.linalg import expm  # here, not at import: the CLI starts without scipy

        def van_loan(F: NDArray[np.float64], Qc: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
            M = np.zeros((2 * _N, 2 * _N))
            M[:_N, :_N] = -F * h
            M[:_N, _N:] = Qc * h
            M[_N:, _N:] = F.T * h
            E = expm(M)
            Phi = E[_N:, _N:].T
            Qi = Phi @ E[:_N, _N:]
            return Phi, 0.5 * (Qi + Qi.T)

        units = []
        for i in range(3):
            U = np.zeros((_N, _N))
            U[3 + i, 3 + i] = 1.0
            units.append(U)
        for i in range(3):
            U = np.zeros((_N, _N))
            U[_PSI, _PSI] = np.outer(self.C0[:, i], self.C0[:, i])
            units.append(U)
        G = self.rw.shape[0]
        Phi = np.empty((G, _N, _N))
        Qk = np.empty((G, 7, _N, _N))
        white: dict[bytes, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        unit: dict[tuple[bytes, int, bytes], NDArray[np.float64]] = {}
        blocks = (_F, _G, _MF, _MG)

        def own(F: NDArray[np.float64], fk: bytes, Qc: NDArray[np.float64]) -> NDArray[np.float64]:
            """The hypothesis' own noise, a sum over the diagonal blocks of its ``Qc`` (the bias
            walks, the wander states' noise) of each block's scale times the noise of that block
            made unit (largest entry 1), the unit's ``expm`` once per model ``F``: the grid's
            hypotheses differ in scale far more than in shape (224 hypotheses, 12 models)."""
            rest = Qc.copy()
            for B in blocks:
                rest[B, B] = 0.0
            if np.any(rest):  # not block-diagonal over them: at once
                return van_loan(F, Qc)[1]
            Q = np.zeros((_N, _N))
            for i, B in enumerate(blocks):
                c = float(np.max(np.abs(Qc[B, B])))
                if c == 0.0:
                    continue
                U = np.zeros((_N, _N))
                U[B, B] = Qc[B, B] / c
                k = (fk, i, U[B, B].tobytes())
                if k not in unit:
                    unit[k] = van_loan(F, U)[1]
                Q += c * unit[k]
            return Q

        for g, hyp in enumerate(self.rw):
            F, Qc = self._model(hyp)
            fk = F.tobytes()
            if fk not in white:
                per = [van_loan(F, U) for U in units]
                white[fk] = (per[0][0], np.array([q for _, q in per]))
            Phi[g], Qk[g, :6] = white[fk]
            Qk[g, 6] = own(F, fk, Qc)
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = (Phi, Qk)
        return Phi, Qk

    def _transition(
        self, h: float, qv_t: NDArray[np.float64], qth_b: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``Φ`` and the process noise of every hypothesis (G, N, N each) over ``h`` seconds with the
        white noise ``qv_t`` (m²/s³ per tangent axis) and ``qth_b`` (rad²/s per gyro): the
        intensities to 4 digits (a finer change changes nothing), so the noise is a function of
        the rounded values whatever the path to them."""
        white = (*_vec(qv_t), *_vec(qth_b))
        key = (round(h, 12), white)
        last = self._last_q
        if last is not None and last[0] == key:  # a fit's passes keep one noise over every block
            return last[1], last[2]
        Phi, Qk = self._basis(h)
        Q = np.einsum("k,gkij->gij", np.array(white), Qk[:, :6]) + Qk[:, 6]
        self._last_q = (key, Phi, Q)
        return Phi, Q

    def step(
        self,
        h: float,
        y: NDArray[np.float64],
        z: float,
        L: NDArray[np.float64],
        qv_t: NDArray[np.float64],
        qth_b: NDArray[np.float64],
        heading_noise: float,
        dT: float = 0.0,
    ) -> None:
        """Advance by ``h`` seconds and take the block's observations: navigated position ``y``
        (m, tangent), heading change ``z`` (rad), lever regressor ``L = C(t) - C(0)``; ``dT`` the
        block's temperature change, °C (the thermal hypotheses' bias moves by ``k·dT``)."""
        Phi, Q = self._transition(h, qv_t, qth_b)
        Phi = _thermal_phi(Phi, self.thermal, dT / h)  # a thermal hypothesis' Φ is this block's own
        self.temp_change += dT if math.isfinite(dT) else 0.0
        if Phi is not self._phi:  # Φ' contiguous, once per transition: a strided operand is 5 × slower
            self._phi, self._phi_t = Phi, np.ascontiguousarray(np.swapaxes(Phi, 1, 2))
        x = (Phi @ self.x[:, :, None])[:, :, 0]
        # second order: a computed frame turned by ψ sees gravity as R(-ψ) g = g + [g×]ψ + ½ g (ψ ψ_up
        # - up |ψ|²): short by g|ψ_h|²/2 along up (a gyro drift of 2 °/h tilts it by 2e-3 rad in 4
        # minutes: 2 µg), ½ g ψ_up ψ_h across; the known input of an extended filter
        # (the across term only with a surveyed heading: gyrocompassing, ψ_up is free within 1 rad)
        a, b = self.x[:, _PSI], x[:, _PSI]
        dv2 = (a * a[:, 2:3] + b * b[:, 2:3]) if self.surveyed else np.zeros_like(a)
        dv2[:, 2] = -(a[:, 0] ** 2 + a[:, 1] ** 2 + b[:, 0] ** 2 + b[:, 1] ** 2)
        dv2 *= 0.25 * self.g * h
        x[:, _V] += dv2
        x[:, _P] += 0.5 * h * dv2
        P = Phi @ self.P @ self._phi_t
        P += Q
        # H = [[I at δp, L at r_b], [-1 at ψ_up, +1 at ψ_up(0)]], used through its structure
        PHt = np.empty((P.shape[0], _N, 4))
        PHt[:, :, :3] = P[:, :, _P] + P[:, :, _R] @ L.T
        PHt[:, :, 3] = P[:, :, _C] - P[:, :, 8]
        S = np.empty((P.shape[0], 4, 4))
        S[:, :3] = PHt[:, _P] + L @ PHt[:, _R]
        S[:, 3] = PHt[:, _C] - PHt[:, 8]
        S = 0.5 * (S + np.swapaxes(S, 1, 2))
        S[:, np.arange(3), np.arange(3)] += self.cfg.position_sigma_m**2
        S[:, 3, 3] += heading_noise**2
        nu = np.empty((P.shape[0], 4))
        nu[:, :3] = y - x[:, _P] - x[:, _R] @ L.T
        nu[:, 3] = z + x[:, 8] - x[:, _C]
        with np.errstate(all="ignore"):  # a diverging hypothesis is dropped below, not warned about
            # one factorisation S = L D L' per hypothesis serves the gain, the likelihood's
            # determinant and its quadratic form (:func:`_ldl_solve4`): K ν = U D⁻¹ e and
            # K H P = K S K' = U D⁻¹ U' (the Joseph form with the optimal gain is P - U D⁻¹ U')
            dS, U, e = _ldl_solve4(S, PHt, nu)
            Ud = U / dS[:, None, :]
            x_new = x + (Ud @ e[:, :, None])[:, :, 0]
            P -= Ud @ np.swapaxes(U, 1, 2)  # P is this step's own array: in place
            P = P + np.swapaxes(P, 1, 2)
            P *= 0.5
            d = np.diagonal(S, axis1=1, axis2=2)
            ll = 0.5 * (np.log(np.abs(dS)).sum(axis=1) + np.einsum("gi,gi->g", e * e, 1.0 / dS))
            # a hypothesis whose fit leaves the small-angle model (a horizontal tilt beyond 0.1 rad)
            # or the numbers is impossible: its likelihood is 0 and its state stays where it was
            ok = np.isfinite(ll) & np.all(np.isfinite(x_new), axis=1) & np.all(np.isfinite(P), axis=(1, 2))
            ok &= np.all(np.abs(x_new[:, 6:8]) < 0.1, axis=1)
            # a position innovation's variance is at least position_sigma_m² in exact arithmetic: one
            # at or below zero is a covariance that rounding has left (a free heading's 1 rad² beside
            # a noise-free record's 1e-9 m²): its ν²/S would make the measured noise negative
            ok &= np.all(d[:, :3] > 0.0, axis=1)
            ok &= self.loglik > -np.inf
            if self.count >= INNOVATION_BURN_IN:  # while the priors dominate S, ν²/S says nothing of the noise
                self.innov += np.where(ok[:, None], nu[:, :3] ** 2 / d[:, :3], 0.0)
                self.innov_n += 1
        if ok.all():
            self.x, self.P = x_new, P
        else:
            self.x = np.where(ok[:, None], x_new, self.x)
            self.P = np.where(ok[:, None, None], P, self.P)
        self.loglik = np.where(ok, self.loglik - np.where(ok, ll, 0.0), -np.inf)
        self.count += 1
        self.t += h


def _thermal_phi(
    Phi: NDArray[np.float64], thermal: tuple[NDArray[np.intp], NDArray[np.intp]], rate: float
) -> NDArray[np.float64]:
    """``Φ`` with the wander state's column scaled by the block's temperature rate ``rate`` (°C/s)
    for the thermal hypotheses (``thermal``: their indices, accelerometers and gyros): their model
    is the ramp's with the rate ``k·dT/dt``, and ``Φ`` is linear in that column (``k`` is constant
    and drives only the bias); the noise is the ramp's without the rate's walk, unchanged."""
    if not (thermal[0].size or thermal[1].size):
        return Phi
    Phi = Phi.copy()
    for idx, M in zip(thermal, (_MF, _MG), strict=True):
        if idx.size:
            Phi[np.ix_(idx, np.arange(19), np.r_[M])] *= rate
    return Phi


@dataclass
class _Block:
    samples: int
    y: NDArray[np.float64]
    z: float
    L: NDArray[np.float64]
    dT: float = math.nan  # the temperature change over the block, °C (block means; NaN: not carried)


class _Accumulator:
    """The running sufficient statistics of the fit: the navigation state at the last whole block,
    the blocks observed so far (a few numbers each), the sums of the noise measurement, and the
    raw samples after the last whole block. Adding data costs what the data costs; an estimate
    costs the same at any length.

    Whatever the pieces the data come in, each block is compensated, navigated and summed on its
    own, so the state after the same samples is the same to the last bit (a session's previews
    and a replay without them agree, and a stage continues from its last preview)."""

    def __init__(
        self,
        alignment: Alignment,
        site: Site,
        dt: float,
        cfg: BatchConfig,
        comp: Callable[[NDArray[np.float64], NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]]
        | None = None,
    ):
        self.al, self.site, self.dt, self.cfg = alignment, site, float(dt), cfg
        self.comp = comp
        self.C0 = alignment.C_bt
        self.w_t = site.w_ie_t(alignment.azimuth_rad)
        self.g = site.g
        self.m = max(1, round(cfg.block_seconds / dt))
        self.heading = cfg.heading_sigma_rad if alignment.method == "surveyed" else 1.0
        self.C = self.C0.copy()
        self.v = np.zeros(3)
        self.p = np.zeros(3)
        self.n = 0
        self.blocks: list[_Block] = []
        self.filter = _Filter(self.C0, self.w_t, self.g, cfg, self.heading)
        self._run_noise: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None  # its last (qv, qth)
        self._raw = np.zeros((0, 7))  # the samples after the last whole block, as given (dv, dth, T °C)
        self._T_last: float | None = None  # the last whole block's mean temperature, °C (None: no block yet)
        # second differences of the compensated increments: sums of squares per axis and their count
        self._d2 = np.zeros(6)
        self._d2n = 0
        self._last = np.zeros((0, 6))

    def copy(self) -> _Accumulator:
        c = object.__new__(_Accumulator)
        c.__dict__.update(self.__dict__)
        c.blocks = list(self.blocks)
        c.filter = self.filter.copy()
        return c

    # --- data ---
    def _compensate(self, X: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return (X[:, :3], X[:, 3:6]) if self.comp is None else self.comp(X[:, :3], X[:, 3:6])

    def add(
        self, DV: NDArray[np.float64], DTH: NDArray[np.float64], temperature_c: NDArray[np.float64] | None = None
    ) -> None:
        """Append increments, shape (n, 3): raw (m/s, rad) when the accumulator compensates
        (``comp``), else compensated; ``temperature_c`` the block's temperature per sample, °C,
        shape (n,) (NaN where the link carried none; None: none at all)."""
        k = DV.shape[0]
        if k == 0:
            return
        T = np.full(k, np.nan) if temperature_c is None else np.asarray(temperature_c, dtype=float).reshape(k)
        X = np.concatenate([self._raw, np.c_[DV, DTH, T]])
        m = self.m
        whole = X.shape[0] // m
        for i in range(whole):
            B = X[i * m : (i + 1) * m]
            self._take_block(*self._compensate(B), self._block_dT(B[:, 6]))
        self._raw = X[whole * m :].copy()
        self.n += k

    def _block_dT(self, T: NDArray[np.float64]) -> float:
        """The temperature change (°C) a whole block stands for: its mean temperature less the
        last block's (0 for the first block; NaN where either carried none). The thermal model's
        bias is then ``b_end + k·(T̄ − T̄_end)`` at the blocks' means: the changes sum to the
        temperature's whole change (the 0.01 °C steps of the readings and CANopen's values held
        between 1 Hz polls average out, they do not add up)."""
        ok = np.isfinite(T)
        Tm = float(T[ok].mean()) if ok.any() else math.nan
        last, self._T_last = self._T_last, Tm
        return 0.0 if last is None and ok.any() else Tm - (math.nan if last is None else last)

    def _take_block(self, DV: NDArray[np.float64], DTH: NDArray[np.float64], dT: float = math.nan) -> None:
        Y = np.concatenate([self._last, np.c_[DV, DTH]])
        if Y.shape[0] >= 3:
            d2 = Y[2:] - 2.0 * Y[1:-1] + Y[:-2]
            self._d2 = self._d2 + np.einsum("ij,ij->j", d2, d2)
            self._d2n += d2.shape[0]
        self._last = Y[-2:].copy()
        nav = navigate(DV, DTH, self.dt, self.C, self.w_t, self.g, self.v)
        C = nav.C_bt[-1]
        self.p = self.p + nav.p_t[-1]
        self.blocks.append(_Block(DV.shape[0], self.p.copy(), _heading(C, self.C0), C - self.C0, dT))
        self.C, self.v = C, nav.v_t[-1]
        self._step_running()

    @property
    def tail(self) -> _Block | None:
        """The samples after the last whole block, navigated from its end (a preview's last,
        short block; never kept)."""
        if not self._raw.shape[0]:
            return None
        DV, DTH = self._compensate(self._raw)
        nav = navigate(DV, DTH, self.dt, self.C, self.w_t, self.g, self.v)
        C = nav.C_bt[-1]
        dT = self.blocks[-1].dT * DV.shape[0] / self.m if self.blocks else 0.0  # the last block's rate, held
        return _Block(DV.shape[0], self.p + nav.p_t[-1], _heading(C, self.C0), C - self.C0, dT)

    def fit_blocks(self) -> list[_Block]:
        """The blocks the final fit steps through: every whole block and the :attr:`tail`."""
        tail = self.tail
        return self.blocks + ([tail] if tail is not None else [])

    # --- noise ---
    def hf_noise(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(VRW per accelerometer m²/s³, ARW per gyro rad²/s) from the second differences of the
        increments, every sample so far: white increments of variance σ² give var = 6σ², σ² = N²·dt.
        The block's LSBs are the floor (the rounding of the increments)."""
        d2s, d2n = self._d2, self._d2n
        if self._raw.shape[0]:  # the samples after the last whole block count too
            DV, DTH = self._compensate(self._raw)
            Y = np.concatenate([self._last, np.c_[DV, DTH]])
            if Y.shape[0] >= 3:
                d2 = Y[2:] - 2.0 * Y[1:-1] + Y[:-2]
                d2s, d2n = d2s + np.einsum("ij,ij->j", d2, d2), d2n + d2.shape[0]
        return self._noise(d2s, d2n)

    def _noise(self, d2s: NDArray[np.float64], d2n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if d2n == 0:
            return np.full(3, np.nan), np.full(3, np.nan)
        q = d2s / (6.0 * d2n * self.dt)
        if self.cfg.lsb is not None:
            dv_lsb, dth_lsb = self.cfg.lsb
            q = np.maximum(q, np.r_[np.full(3, dv_lsb**2), np.full(3, dth_lsb**2)] / (12.0 * self.dt))
        return q[:3], q[3:]

    def _heading_noise(self) -> float:
        lsb = self.cfg.lsb[1] if self.cfg.lsb is not None else 0.0
        return max(lsb, 1e-9)

    def _qv_start(self, qf_b: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray((self.C0**2) @ qf_b, dtype=float)

    # --- fits ---
    def _run(self, flt: _Filter, blocks: list[_Block], qv_t: NDArray[np.float64], qth_b: NDArray[np.float64]) -> None:
        hn = self._heading_noise()
        for b in blocks:
            flt.step(b.samples * self.dt, b.y, b.z, b.L, qv_t, qth_b, hn, b.dT)

    def running(self) -> tuple[_Filter, NDArray[np.float64], NDArray[np.float64]]:
        """The running filter, which took every whole block as it came (with the noise measured up
        to it, :meth:`_step_running`), then a copy of it over the samples after them: what a
        preview shows."""
        flt = self.filter.copy()
        tail = self.tail
        if tail is not None and self._run_noise is not None:
            self._run(flt, [tail], *self._run_noise)
        qv, qth = self._run_noise if self._run_noise is not None else (np.full(3, np.nan), np.full(3, np.nan))
        return flt, qv, qth

    def _step_running(self) -> None:
        """Step the running filter by the block just taken, with the noise measured from the
        blocks so far (second differences; the velocity random walk scaled by the filter's own
        innovations once they count): a function of the data alone, however they came."""
        qf_b, qth_b = self._noise(self._d2, self._d2n)
        if not np.all(np.isfinite(qth_b)):
            return
        qv = self._qv_start(qf_b)
        if self.filter.innov_n >= MIN_NOISE_DOF:
            qv = qv * self.filter.innov[0] / self.filter.innov_n
        self._run_noise = (qv, qth_b)
        self._run(self.filter, self.blocks[-1:], qv, qth_b)

    def final(self) -> tuple[_Filter, NDArray[np.float64], NDArray[np.float64]]:
        """The fit over all the data with the noise measured from its own residuals: pass 1 assumes
        steady biases, starts from the second-difference noise and measures the velocity random walk
        from its innovations; pass 2 runs every pair of bias random walks of
        :data:`RANDOM_WALK_GRID` (gyros' × accelerometers', one batched pass of the filter) and
        re-measures the velocity random walk under the most likely pair; pass 3 runs the whole grid
        (:func:`walk_grid`: the walks and the wander states' hypotheses) with that noise. The
        returned filter holds every hypothesis with its log-likelihood; the solution averages them
        by their posterior weights (:func:`walk_weights`), so a walk the data hint at but cannot
        establish widens the sigma by as much as it is likely, instead of being kept or dropped
        whole."""
        qf_b, qth_b = self.hf_noise()
        qv = self._qv_start(qf_b)
        blocks = self.fit_blocks()
        cfg = self.cfg

        def fresh(rw: NDArray[np.float64] | None = None) -> _Filter:
            return _Filter(self.C0, self.w_t, self.g, cfg, self.heading, rw)

        flt = fresh()
        if not np.all(np.isfinite(qth_b)):
            return flt, qv, qth_b
        self._run(flt, blocks, qv, qth_b)
        if flt.innov_n >= MIN_NOISE_DOF:
            qv = qv * flt.innov[0] / flt.innov_n
        if not (cfg.fit_random_walk and flt.count >= max(MIN_NOISE_DOF + 1, WALK_MIN_BLOCKS)):
            return flt, qv, qth_b
        thermal = self.temperature_term(blocks) == "thermal"
        walks = walk_grid(replace(cfg, fit_wander=False), thermal)  # pass 2: the walks alone (64), re-measure the noise
        many = fresh(walks)
        self._run(many, blocks, qv, qth_b)
        # the noise is re-measured under the most likely walk pair by the walks' own prior (0.9 on
        # steady), as before a stated spec was trusted 0.99: that prior weighs the final grid only
        best = int(np.argmax(many.loglik + np.log(walk_prior(walks, cfg, (STEADY_PRIOR, STEADY_PRIOR)))))
        if many.innov_n >= MIN_NOISE_DOF:
            qv = qv * many.innov[best] / many.innov_n
        grid = walk_grid(cfg, thermal)
        many = fresh(grid)
        self._run(many, blocks, qv, qth_b)
        return many, qv, qth_b

    def temperature_term(self, blocks: list[_Block] | None = None) -> str:
        """What the final fit's wander grid does with the temperature: ``"thermal"`` (every block
        carried it and it changed by :data:`THERMAL_MIN_CHANGE_C` or more: the thermal hypotheses,
        :data:`MODE_THERMAL`) or ``"ramp: …"`` (the grid without them, the time ramps, and why: no
        temperature, missing in some blocks, e.g. CANopen before its first poll of 0x2011, or a
        steady one), over ``blocks`` (default: the final fit's, :meth:`fit_blocks`, so what the
        estimate reports is what its grid did)."""
        blocks = self.fit_blocks() if blocks is None else blocks
        missing = sum(1 for b in blocks if not math.isfinite(b.dT))
        if blocks and not missing:
            T = np.cumsum([0.0] + [b.dT for b in blocks])  # the blocks' mean temperatures less the first's
            change = float(T.max() - T.min())
            if change >= THERMAL_MIN_CHANGE_C:
                return "thermal"
            return f"ramp: the temperature changed by {change:.2f} °C (< {THERMAL_MIN_CHANGE_C:g} °C)"
        if missing == len(blocks):
            return "ramp: no temperature"
        return f"ramp: no temperature in {missing} of {len(blocks)} blocks"

    def solution(self, final: bool) -> BatchSolution:
        flt, qv, qth = self.final() if final else self.running()
        cfg = self.cfg
        T = self.n * self.dt
        w = walk_weights(flt.loglik, flt.rw, cfg)
        x_all, P_all = mixture(w, *flt.end_estimates())
        x, P, lever = x_all[:9], P_all[:9, :9], x_all[9:]
        qf_rw, qg_rw = (float(v) for v in w @ flt.rw[:, :2])
        vf, vg = flt.prior_variances(T)
        pf, pg = math.sqrt(float(w @ vf)), math.sqrt(float(w @ vg))
        prior = np.r_[cfg.tilt_sigma_rad, cfg.tilt_sigma_rad, self.heading, np.full(3, pf), np.full(3, pg)]
        qf_b, _ = self.hf_noise()
        modes = [tuple(float(w[h == k].sum()) for k in range(4)) for h in (flt.rw[:, 2], flt.rw[:, 5])]
        term = self.temperature_term() if final and cfg.fit_wander and flt.rw.shape[0] > 1 else None
        wb = None
        if flt.rw.shape[0] > 1:
            wp = wander_weights(w, flt.rw, cfg)
            bf = wander_evidence(wp, cfg)
            wb = ((float(wp[0]), float(wp[1])), (float(bf[0]), float(bf[1])))
        noise = NoiseFigures(
            np.sqrt(qv), np.sqrt(qth), np.sqrt(qf_b), flt.count, math.sqrt(qf_rw), math.sqrt(qg_rw), modes[0], modes[1],
            term, wb,
        )
        return BatchSolution(x, P, prior, self.al, T, max(flt.count - 1, 0), noise, lever)


def _heading(C: NDArray[np.float64], C0: NDArray[np.float64]) -> float:
    """The up component (rad) of the rotation from ``C0`` to ``C`` (tangent frame), small angles."""
    D = C @ C0.T
    return 0.5 * float(D[1, 0] - D[0, 1])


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
    al = align(DV, DTH, dt, site, cfg.prior_g_sigma)
    acc = _Accumulator(al, site, dt, cfg)
    acc.add(DV, DTH, temperature_c)
    return acc.solution(final=True)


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
    f_dirs = _observable_directions(P[3:6, 3:6], pf**2, cfg.unobservable_ratio)
    f_dirs = f_dirs * np.where(f_dirs @ C[2] < 0, -1.0, 1.0)[:, None]  # the vertical one along up, not down
    if f_dirs.shape[0] == 1 and float(f_dirs[0] @ C[2]) > UP_SNAP_COS:
        f_dirs = C[2:3].copy()  # the measured up itself (one pose observes the vertical alone, method.md §6)
    obs = from_directions(C, f_dirs, _observable_directions(P[6:9, 6:9], pg**2, cfg.unobservable_ratio))
    if sol.noise_dof < max(min_dof, 1):
        P[:] = np.nan  # the noise was not measured: no sigma at all rather than a made-up one
    sig = np.sqrt(np.maximum(np.diag(P), 0.0))  # a noise-free record's variance rounds about 0 (NaN stays NaN)
    term = sol.noise.temperature_term if sol.noise is not None else None
    beyond = sol.noise.wander_beyond if sol.noise is not None else None
    return Estimate(
        Corrections(f_b, g_b), sig[3:6], sig[6:9], obs, sol.alignment, stages, "batch", P[3:, 3:], sol.noise_dof,
        term, beyond,
    )


def _observable_directions(P_b: NDArray[np.float64], prior_var: float, ratio: float) -> NDArray[np.float64]:
    """Eigen-directions (body axes, rows) along which the data shrank the variance below
    ``ratio`` of the prior's (the principal axes: the largest 1σ of the subspace is among them).
    All three: the body axes themselves. Each is signed so its largest component is positive."""
    w, V = np.linalg.eigh(P_b)
    D = V[:, w / prior_var <= ratio].T.reshape(-1, 3)
    if D.shape[0] == 3:
        return np.eye(3)
    i = np.argmax(np.abs(D), axis=1)
    return D * np.sign(D[np.arange(D.shape[0]), i])[:, None]


class BatchEstimator(EstimatorBase):
    """All the still data in one fit: an :class:`~sinsbench.estimators.base.Estimator` like
    :class:`~sinsbench.estimators.paper.PaperEstimator` (align, run_stage, preview, result), so the
    runner, console, JSON and replay can use either. Its stages are running snapshots of the fit
    over everything so far (no per-stage fits: :attr:`StageResult.fit` is None).

    Running: a preview of the stage under way continues from where the last preview of the same
    stage stopped (nothing of it is kept for the result), so each costs what its new samples cost,
    whatever the length of the countdown; a stage is taken whole once, at its end."""

    name = "batch"

    def __init__(
        self,
        lab: CoefficientSet,
        site: Site,
        dt: float,
        countdown: Countdown | None = None,
        config: BatchConfig | None = None,
        initial: Corrections | None = None,
    ) -> None:
        super().__init__(lab, site, dt, countdown, initial)
        self.config = config or BatchConfig()
        self._acc: _Accumulator | None = None
        self._pending: tuple[int, NDArray[np.float64], _Accumulator] | None = None  # (samples, last row, state)

    @property
    def gyro_drift_prior(self) -> float:
        return self.config.prior_g_sigma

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

    def run_stage(
        self,
        dv_raw: NDArray[np.float64],
        dth_raw: NDArray[np.float64],
        temperature_c: NDArray[np.float64] | None = None,
    ) -> StageResult:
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

    def preview(
        self,
        dv_raw: NDArray[np.float64],
        dth_raw: NDArray[np.float64],
        temperature_c: NDArray[np.float64] | None = None,
    ) -> StageResult | None:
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
        return estimate_from_solution(self.solution(), self.config, list(self.stages))


def estimate_batch(
    dv_raw: NDArray[np.float64],
    dth_raw: NDArray[np.float64],
    dt: float,
    lab: CoefficientSet,
    site: Site,
    align_seconds: float = 60.0,
    countdown: Countdown | None = None,
    config: BatchConfig | None = None,
    temperature_c: NDArray[np.float64] | None = None,
) -> Estimate:
    """The batch estimate over a whole record (alignment window, ``align_seconds`` s, plus the
    stages of ``countdown``); ``temperature_c`` per sample, °C (None: not carried)."""
    return run_on_record(
        BatchEstimator(lab, site, dt, countdown, config), dv_raw, dth_raw, align_seconds, temperature_c
    )

