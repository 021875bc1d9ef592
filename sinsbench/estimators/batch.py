"""An estimator beyond the paper's: one weighted least-squares fit over all the still data of
the session (the alignment window and every stage), at the Cramér–Rao bound for white noise.

Model. For a still block, the host-compensated mean specific force and angular rate over the
data are (body axes, SI)::

    f̄ = C_bt' g_t - f_b + n_f          ω̄ = C_bt' w_ie_t - g_b + n_w

with ``C_bt = (I - [φ×]) C0`` a small attitude error ``φ`` (tangent frame) of the levelled
attitude ``C0``, ``f_b`` and ``g_b`` the corrections to add. Linearised, ``y = H x + n`` with
``x = [φ, f_b, g_b]`` (9 unknowns) and 6 equations: the tilt and the horizontal accelerometer
corrections share the same equations (levelling absorbs one into the other), and the gyro
equations depend on the tilt through the Earth rate: the tilt–gyro coupling is in ``H``, not
absorbed. Weak priors close the system: heading from the surveyed azimuth (or free when
gyrocompassing), every correction zero-mean within what a calibrated block drifts by. The posterior
covariance then says what the data saw: a direction whose variance the data did not shrink
below sin²(10°) of its prior is not observable — exactly method.md §6 (the horizontal plane for the
accelerometers; east for the gyros without an azimuth), derived, not hard-coded.

Noise. ``R`` comes from the scatter of one-second sub-means of the data itself (white noise
gives ``N²/T``); a 240 s session has 240 of them, so the sigma is itself well determined. There
is no fixed fallback: with fewer than ``MIN_NOISE_DOF + 1`` sub-means the noise is not measured
and every sigma is NaN (the review refuses it); a session that short is refused before it starts
(:func:`sinsbench.estimators.check_session_length`). The only floor is the quantization of the
sums (one LSB over ``T``, a model of the block, not a number picked).

What is written. The observable directions come from the posterior covariance of each block
(``f_b``, ``g_b``, body axes): an eigen-direction the data shrank below ``unobservable_ratio`` of
its prior variance is observed. For a still block that is exactly the measured up for the
accelerometers (the levelling tilt absorbs the horizontal plane, whatever the attitude) and every
direction for the gyros, or north and up when gyrocompassing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GYRO_DRIFT_PRIOR, Alignment, align
from sinsbench.core.attitude import skew
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.countdown import Countdown
from sinsbench.core.error_model import compensate
from sinsbench.core.fitting import MIN_NOISE_DOF
from sinsbench.core.observability import from_directions
from sinsbench.core.plan import Dwell, single_pose_only
from sinsbench.core.site import Site
from sinsbench.estimators.base import Estimate, StageResult, run_on_record


@dataclass(frozen=True)
class BatchConfig:
    """Parameters of the batch estimator beyond the countdown's shape (:class:`~sinsbench.core.countdown.Countdown`).

    Attributes:
        block_seconds: length of the sub-means that estimate the noise, s.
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
            the rounding of the whole sum is the floor of the noise variance; None: no floor.
    """

    block_seconds: float = 1.0
    prior_f_sigma: float = 1e-3
    prior_g_sigma: float = GYRO_DRIFT_PRIOR
    heading_sigma_rad: float = 1e-4
    unobservable_ratio: float = math.sin(math.radians(10.0)) ** 2
    lsb: tuple[float, float] | None = None


@dataclass(frozen=True)
class BatchSolution:
    """The fit: ``x = [φ (rad, tangent), f_b (m/s²), g_b (rad/s)]`` and its covariance.

    ``noise_dof``: degrees of freedom of the measured noise variance (sub-means − 1); below
    :data:`~sinsbench.core.fitting.MIN_NOISE_DOF` the covariance is not a measurement."""

    x: NDArray[np.float64]
    P: NDArray[np.float64]
    prior: NDArray[np.float64]
    alignment: Alignment
    seconds: float
    noise_dof: int = 0


def solve(
    DV: NDArray[np.float64], DTH: NDArray[np.float64], dt: float, site: Site, config: BatchConfig | None = None
) -> BatchSolution:
    """The weighted least-squares fit on compensated still increments ``DV`` (m/s), ``DTH`` (rad)."""
    cfg = config or BatchConfig()
    n = DV.shape[0]
    T = n * dt
    al = align(DV, DTH, dt, site, cfg.prior_g_sigma)
    C0 = al.C_bt
    g_t = np.array([0.0, 0.0, site.g])  # specific force of a still block, tangent frame
    w_t = site.w_ie_t(al.azimuth_rad)
    f_mean, w_mean = DV.sum(0) / T, DTH.sum(0) / T
    y = np.r_[f_mean - C0.T @ g_t, w_mean - C0.T @ w_t]
    H = np.zeros((6, 9))
    H[:3, :3] = -C0.T @ skew(g_t)
    H[:3, 3:6] = -np.eye(3)
    H[3:, :3] = -C0.T @ skew(w_t)
    H[3:, 6:] = -np.eye(3)
    # Noise of the means from the scatter of sub-means (white noise: var(mean) = var(sub) / K).
    m = max(1, round(cfg.block_seconds / dt))
    k = n // m
    # the block's LSBs over T: the uniform rounding of the whole sum
    dv_lsb, dth_lsb = cfg.lsb if cfg.lsb is not None else (0.0, 0.0)
    quantization = np.r_[np.full(3, (dv_lsb / T) ** 2 / 12), np.full(3, (dth_lsb / T) ** 2 / 12)]
    if k >= 2:
        sub_f = DV[: k * m].reshape(k, m, 3).sum(1) / (m * dt)
        sub_w = DTH[: k * m].reshape(k, m, 3).sum(1) / (m * dt)
        var = np.maximum(np.r_[sub_f.var(0, ddof=1), sub_w.var(0, ddof=1)] / k, quantization)
    else:  # weights only: with no noise measured, the sigmas are NaN (below)
        var = quantization if cfg.lsb is not None else np.ones(6)
    heading = cfg.heading_sigma_rad if al.method == "surveyed" else 1.0
    prior = np.r_[1.0, 1.0, heading, np.full(3, cfg.prior_f_sigma), np.full(3, cfg.prior_g_sigma)]
    A = H.T @ (H / var[:, None]) + np.diag(1.0 / prior**2)
    P = np.linalg.inv(A)
    x = P @ (H.T @ (y / var))
    return BatchSolution(x, P, prior, al, T, max(k - 1, 0))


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
    obs = from_directions(C, f_dirs, _observable_directions(P[6:9, 6:9], pg**2, cfg.unobservable_ratio))
    if sol.noise_dof < max(min_dof, 1):
        P[:] = np.nan  # the noise was not measured: no sigma at all rather than a made-up one
    sig = np.sqrt(np.diag(P))
    return Estimate(
        Corrections(f_b, g_b), sig[3:6], sig[6:9], obs, sol.alignment, stages, "batch", P[3:, 3:], sol.noise_dof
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


class BatchEstimator:
    """All the still data in one fit: an :class:`~sinsbench.estimators.base.Estimator` like
    :class:`~sinsbench.estimators.paper.PaperEstimator` (align, run_stage, preview, result), so the
    runner, console, JSON and replay can use either. Its stages are running snapshots of the fit
    over everything so far (no per-stage fits: :attr:`StageResult.fit` is None)."""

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
        self.countdown = countdown or Countdown()
        self.config = config or BatchConfig()
        self.lab = lab
        self.site = site
        self.dt = float(dt)
        self.initial = initial or Corrections()
        self.alignment: Alignment | None = None
        self.stages: list[StageResult] = []
        self._dv: list[NDArray[np.float64]] = []
        self._dth: list[NDArray[np.float64]] = []

    def stage_samples(self) -> int:
        return self.countdown.stage_samples(self.dt)

    def _compensated(
        self, dv: NDArray[np.float64], dth: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return compensate(dv, dth, self.dt, self.lab, self.initial)

    def align(self, dv_raw: NDArray[np.float64], dth_raw: NDArray[np.float64]) -> Alignment:
        """Coarse alignment on the window; its data joins the fit. A new alignment (after a bump)
        starts the still data afresh: the block may have turned."""
        DV, DTH = self._compensated(dv_raw, dth_raw)
        self.alignment = align(DV, DTH, self.dt, self.site, self.config.prior_g_sigma)
        self._dv, self._dth = [DV], [DTH]
        return self.alignment

    def begin_dwell(self, dwell: Dwell) -> None:
        """Single-pose: the first dwell only (a plan's fit is :class:`~sinsbench.estimators.dwells.PlanEstimator`)."""
        single_pose_only(self.name, dwell)

    def _snapshot(self, DV: NDArray[np.float64], DTH: NDArray[np.float64], index: int) -> StageResult:
        sol = solve(DV, DTH, self.dt, self.site, self.config)
        est = estimate_from_solution(sol, self.config, [], min_dof=1)
        return StageResult(index, est.corrections, est.f_sigma_b, est.g_sigma_b)

    def run_stage(self, dv_raw: NDArray[np.float64], dth_raw: NDArray[np.float64]) -> StageResult:
        """Add a stage's data; returns the fit over everything so far."""
        n = self.stage_samples()
        DV, DTH = self._compensated(dv_raw[:n], dth_raw[:n])
        self._dv.append(DV)
        self._dth.append(DTH)
        snap = self._snapshot(np.concatenate(self._dv), np.concatenate(self._dth), len(self.stages) + 1)
        self.stages.append(snap)
        return snap

    def preview(self, dv_raw: NDArray[np.float64], dth_raw: NDArray[np.float64]) -> StageResult | None:
        if dv_raw.shape[0] < 2:
            return None
        DV, DTH = self._compensated(dv_raw, dth_raw)
        return self._snapshot(np.concatenate([*self._dv, DV]), np.concatenate([*self._dth, DTH]), len(self.stages) + 1)

    def result(self) -> Estimate:
        if not self._dv:
            raise RuntimeError("no data")
        sol = solve(np.concatenate(self._dv), np.concatenate(self._dth), self.dt, self.site, self.config)
        return estimate_from_solution(sol, self.config, list(self.stages))


def estimate_batch(
    dv_raw: NDArray[np.float64],
    dth_raw: NDArray[np.float64],
    dt: float,
    lab: CoefficientSet,
    site: Site,
    align_seconds: float = 60.0,
    countdown: Countdown | None = None,
    config: BatchConfig | None = None,
) -> Estimate:
    """The batch estimate over a whole still record (alignment window, ``align_seconds`` s, plus
    the stages of ``countdown``)."""
    return run_on_record(BatchEstimator(lab, site, dt, countdown, config), dv_raw, dth_raw, align_seconds)
