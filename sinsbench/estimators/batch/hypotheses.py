"""The hypotheses of the batch fit's final pass (method.md §6): the grid of bias random walks,
Gauss–Markov biases, ramps and thermal biases per sensor group (:func:`walk_grid`), each for a
swaying or a still launcher (:func:`with_motion`), their prior weights (:func:`walk_prior`, the
steady and still priors), posterior weights (:func:`walk_weights`), the weight and Bayes factor of
a wander beyond the spec (:func:`wander_weights`, :func:`wander_evidence`), the weight of the
still launcher (:func:`still_weight`) and the mixture of their estimates (:func:`mixture`)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.units import DEG_PER_H
from sinsbench.estimators.batch.config import MODE_GAUSS_MARKOV, MODE_RAMP, MODE_THERMAL, BatchConfig

RANDOM_WALK_GRID = (
    np.array([0.0, 3e-12, 1e-11, 3e-11, 1e-10, 3e-10, 1e-9, 3e-9]),
    np.array([0.0, 1e-16, 3e-16, 1e-15, 3e-15, 1e-14, 3e-14, 1e-13]),
)
"""The bias random walks the final fit tries (variances per second: accelerometers m²/s⁵, gyros
rad²/s³), each row at once in one pass (the gyros', then the accelerometers'); it keeps the most
likely. Zero is a steady bias; the largest are 55 µg/√h
and 1.1 °/h/√h, beyond a tactical block's wander. Over 240 s a walk of ``q`` moves the bias by
``√(q·240 s)``: 0.03 µg to 85 µg, 0.03 °/h to 1 °/h."""


WALK_MIN_BLOCKS = 60
"""Blocks (1 s each) the final fit needs before it weighs bias walks at all: in a shorter record the
likelihood cannot tell a walk of the grid from none, so the average would return the prior's
spread (a 10 s session's horizontal gyro sigma doubled to 1.3 °/h, past the trust limit). Below
it the fit is the steady-bias one and its sigma is that of a steady bias: a session under a
minute does not account for wander."""


STEADY_PRIOR = 0.9
"""Prior probability that a sensor group's bias is steady (no random walk), per group, where
nothing is stated of its wander (:func:`steady_prior`; :data:`SPEC_STEADY_PRIOR` where it is);
the rest is spread evenly over the grid's walks (log-uniform in the walk). No walk of the grid is
favoured before the data: the posterior weights of :func:`walk_weights` then rest on the
likelihoods alone. The walks and wander states a record cannot tell from a steady bias keep
their share of it, so on a steady block with nothing stated the σ is 1.06–1.09 × the bound
(ARW 0.002 °/√h, VRW 150 µg/√Hz), against 1.01–1.02 with its none stated (method.md §6).

Why not keep the most likely walk when it gains enough (the test this replaced, a gain of 1 in
log-likelihood): on white noise the most likely walk of the grid gains more than 1 in about one
record in ten per group (30 seeded 240 s quiet records with their Gauss–Markov wander off: 3 of 30
gyro grids above 1, the largest 2.1), and a kept walk refers the estimate to the end with all its
sigma, 2–3 × N/√T; a higher threshold instead drops walks that move the end value by a sigma or
two. Averaging over the walks by their posterior weights has neither step."""


SPEC_STEADY_PRIOR = 0.99
"""Prior probability that a sensor group wanders no more than the profile states (its specified
Gauss–Markov bias instability and bias random walk), when it states any, a none included
(:func:`steady_prior`, ``BatchConfig.wander_stated``): one block in a hundred beyond its maker's
figure. The spec is then the steady hypothesis and the grid's larger wanders share 0.01. At
:data:`STEADY_PRIOR`'s 0.9 the average over those larger wanders widened the sigma of a block
within its spec by 4–11 % (one session in ten by 15–60 %: the noise of that record hints at a
wander); at 0.99 its sigma is the bound's to 1 % (``python -m bench.prior_sweep``,
docs/benchmarks.md). A block that wanders beyond its spec wins the larger wanders' weight from
the likelihood alone, and the session says so (:func:`wander_weights`,
``sinsbench.session.review.wander_warnings``)."""


_UG = 9.80665e-6  # m/s² per µg, as written (units.UG, G0 × 1e-6, differs from it in the last bit)


GAUSS_MARKOV_TAUS = (60.0, 300.0)
"""Correlation times (s) of the Gauss–Markov bias hypotheses of the final fit (method.md §7): a
bias instability wanders on 10²–10³ s; shorter than the 1 s blocks it is white noise, much longer
than the record a random walk (the walks above)."""


GAUSS_MARKOV_SIGMAS = (np.array([5.0, 15.0, 45.0]) * _UG, np.array([0.05, 0.15, 0.45]) * DEG_PER_H)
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


RAMP_HORIZONTAL_SIGMA_STILL = 1.0 * _UG
"""Prior 1σ of the horizontal accelerometer bias rate in a still hypothesis, m/s³ (1 µg/s: 15 µg/°C
of bias coefficient at the 0.06 °C/s of a warm-up's first minutes). A still launcher's tilt is
the gyros' (method.md §6), so a horizontal ramp is no longer a tilt the gyros cannot tell from
their bias: the data see it, and its prior can be the physical one. The swaying hypotheses keep
:data:`RAMP_HORIZONTAL_SIGMA`, which there is what an unseen ramp may leak into the gyros."""


RAMP_RATE_WALKS = (0.0, 1e-12)
"""Random walks of the ramp's rate along the up, m²/s⁷, of the ramp hypotheses: 0 a straight
ramp, 1e-12 one whose rate changes by ~1.5 µg/s over 240 s (a warm-up's exponential halves its
rate in 200 s at a 300 s time constant; a straight ramp leaves ~40 µg of curvature)."""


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


THERMAL_GYRO_SIGMA = 0.03 * DEG_PER_H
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


MOTION_COL = 8
"""The column of a hypothesis row that says how the launcher moves: 0 it may sway (the tilt the
gyros carry is the sway's, the position the lever arm's), 1 it stands still (:func:`with_motion`)."""


SWAY_SIGMA = 1e-3
"""1σ of the sway angle about each horizontal axis in a swaying hypothesis, rad (3.4′, white from
block to block): what a swaying launcher's tilt track may do beyond the attitude error's own
drift. It makes the swaying hypotheses' likelihood of the tilt track proper, so the data weigh
them against the still ones: a still block's track follows the gyro noise (1.5e-6 rad per 1 s
block at 0.005 °/√h) and the still launcher wins by ~log(SWAY_SIGMA/1.5e-6) ≈ 6.5 per axis and
block; a sway of more than a few times the gyro noise per block (a few arcseconds) loses it as
decisively. Its value moves neither model's estimate (against the position's, the tilt row of
the swaying hypotheses carries 1e-6 of the information)."""


STILL_PRIOR = 0.5
"""Prior probability that the launcher stands still (no sway): the data decide (:data:`SWAY_SIGMA`)."""


MOTION_DECISIVE = 30.0
"""Log-likelihood margin (nats) between the still and the swaying launcher, on the steady
hypotheses of the fit's first pass, beyond which the final grid holds the winner's hypotheses
alone: the loser's posterior weight is below e⁻³⁰ ≈ 1e-13 there and a wander hypothesis moves a
log-likelihood by a few nats, not tens. Within it both motions run the whole grid (twice the cost)."""


def _hypotheses(rw: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows of ``[q_accel, q_gyro]`` (walks alone) or of :func:`walk_grid` widened to its 8 columns
    and the motion column (:data:`MOTION_COL`; 0, a swaying launcher, where not given)."""
    rw = np.atleast_2d(np.asarray(rw, dtype=float))
    if rw.shape[1] == MOTION_COL + 1:
        return rw
    if rw.shape[1] == MOTION_COL:
        return np.c_[rw, np.zeros(rw.shape[0])]
    return np.c_[rw[:, :2], np.zeros((rw.shape[0], 7))]


def with_motion(rw: NDArray[np.float64], motions: tuple[int, ...] = (0, 1)) -> NDArray[np.float64]:
    """The hypotheses ``rw`` (rows of :func:`walk_grid`) for each launcher motion of ``motions``
    (0 swaying, 1 still), one copy of the grid per motion, in that order."""
    rw = _hypotheses(rw)[:, :MOTION_COL]
    return np.concatenate([np.c_[rw, np.full(rw.shape[0], float(m))] for m in motions])


def still_weight(w: NDArray[np.float64], rw: NDArray[np.float64]) -> float:
    """The posterior weight ``w`` puts on the still launcher (the hypotheses ``rw`` with motion 1)."""
    return float(w[_hypotheses(rw)[:, MOTION_COL] == 1.0].sum())


def _group_cols(j: int) -> list[int]:
    return [j, 2, 3, 4] if j == 0 else [j, 5, 6, 7]


def steady_prior(cfg: BatchConfig, j: int) -> float:
    """Prior probability that sensor group ``j`` (0 accelerometers, 1 gyros) wanders no more than
    its steady hypothesis says: :data:`SPEC_STEADY_PRIOR` when its wander is stated (a Gauss–Markov
    bias instability or a bias random walk, or a stated none: ``cfg.wander_stated``), else
    :data:`STEADY_PRIOR`."""
    s, q = (cfg.accel_bias_instability, cfg.accel_rrw) if j == 0 else (cfg.gyro_bias_instability, cfg.gyro_rrw)
    return SPEC_STEADY_PRIOR if (cfg.wander_stated or s > 0.0 or q > 0.0) else STEADY_PRIOR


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
    :func:`wander_evidence` true); a grid without copies is weighed as it always was, to the bit.
    A grid of both launcher motions (:func:`with_motion`) weighs them by :data:`STILL_PRIOR`."""
    rw = _hypotheses(rw)
    if rw.shape[0] == 1:
        return np.ones(1)
    still = rw[:, MOTION_COL] == 1.0
    if still.any() and not still.all():
        out = np.empty(rw.shape[0])
        out[~still] = (1.0 - STILL_PRIOR) * walk_prior(rw[~still], cfg, steady)
        out[still] = STILL_PRIOR * walk_prior(rw[still], cfg, steady)
        return out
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
