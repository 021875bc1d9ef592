"""One fit over all the dwells of a pose plan (method.md §8): the batch estimator's model, one
still pose after another, with the poses tied by the commanded turns.

Model. Dwell ``k`` (attitude ``C_k``) gives the host-compensated mean specific force and
angular rate (body axes, SI)::

    f̄_k = C_k' g_t - f_b - s+ ∘ p_k - s- ∘ m_k + n_f      ω̄_k = C_k' w_ie_t - g_b + n_w

with ``p_k``, ``m_k`` the means of the positive and negative parts of the compensated increments
(per axis; ``≈ max(f, 0)``, ``min(f, 0)``) and ``s±`` the relative corrections of the
accelerometers' ``S±`` (method.md §2: ``S±_true = S±_lab (1 + s±)``), modelled only when the plan
puts every body axis both up and down (:func:`models_scale`). Each dwell has its own small
attitude error ``ψ_k`` (tangent frame) about a reference ``Ĉ_k``: the first dwell's is its
coarse alignment, a later one's the commanded pose levelled on its own data. The turn is made
about axes that carry the block (a launcher's bearing, a table's axes; :class:`Tie`,
``PlanConfig.turn_frame``): ``C_k = R(δ_k) C_{k-1} Q_k`` with ``Q_k`` the commanded turn in body
axes at the block's nominal (square-mounted) attitude, so ``δ_k = ε_k - ψ_k + ψ_{k-1}`` is the
miss of the turn (``ε_k`` the levelling's own change): the attitude error rides through the turn
(two-position alignment). A pseudo-measurement ``δ_k = 0 ± σ_k`` per axis when the dwell states
its resolver's σ, nothing when the turn is estimated.

Unknowns ``x = [ψ_0 … ψ_{K-1}, f_b, g_b, (s+, s-)]``; weak priors close the system (the batch
estimator's: tilts free, heading from the survey or free, corrections within what a calibrated
block drifts by, ``s±`` within :attr:`PlanConfig.prior_scale_sigma`). Weighted least squares,
relinearised about the later dwells' references (Gauss–Newton: a pose a few degrees off is still
fitted exactly). The noise of each mean is measured as the batch estimator measures it: the
scatter of one-second sub-means, pooled over the dwells (one sensor).

What a plan makes observable is read from the posterior covariance, as in the batch estimator:
an eigen-direction (of ``f_b``, ``g_b``; of ``s±`` per axis) whose variance the data shrank below
``unobservable_ratio`` of its prior is observed. :func:`plan_information` runs the same equations
on the plan's commanded attitudes and the sensor's noise densities: the Cramér–Rao bounds and the
observable directions before the session, the same covariance the fit has after it.

What is written (0x2300 carries ``f_b``, ``g_b`` only, ICD §2): ``g_b`` and ``f_b`` projected onto
their observable directions, with the scale-factor errors folded into ``f_b`` at the launch pose
(the last dwell: ``f_b + s+ ∘ max(f_L, 0) + s- ∘ min(f_L, 0)``, exact there, as a still fit's
``f_b`` is). The ``s±`` themselves, with their σ, are in :class:`PlanEstimate` and as a lab set
(:attr:`PlanEstimate.lab_update`, ``S± × (1 + s±)`` where observed) for 0x2100 subs 1–6. When
the session writes them there with 0x2300 (:meth:`PlanEstimate.with_scale_written`), ``f_b`` is
the bias alone: the scale errors are corrected once, by the ``S±``.

Pose check. Before each stage of a later dwell joins the fit, :meth:`PlanEstimator.run_stage`
compares the measured change (the dwells' levelled attitudes and their Earth-rate headings, every turn left
free) with the commanded one; beyond :attr:`PlanConfig.pose_sigmas` σ (the resolver's σ and the
measurement's, or :attr:`PlanConfig.estimated_turn_tolerance_rad` where the turn is estimated) it
raises :class:`PoseNotReachedError` with what was measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import Alignment
from sinsbench.core.attitude import rotation_matrix, rotation_vector, skew
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.countdown import Countdown
from sinsbench.core.fitting import MIN_NOISE_DOF
from sinsbench.core.observability import from_directions
from sinsbench.core.plan import Dwell, Plan, level_turn
from sinsbench.core.site import Site
from sinsbench.core.units import DEG_PER_H, PPM, UG
from sinsbench.errors import SessionAborted
from sinsbench.estimators.base import Estimate, EstimatorBase, StageResult
from sinsbench.estimators.batch import BatchConfig, BatchEstimator


class NoiseDensities(Protocol):
    """White-noise densities of a sensor (what :func:`plan_information` needs; the simulator's
    ``NoiseModel`` is one). ``accel_vrw`` in m/s/√s, ``gyro_arw`` in rad/√s."""

    @property
    def accel_vrw(self) -> float: ...

    @property
    def gyro_arw(self) -> float: ...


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
        turn_frame: ``"body"``: a turn is about axes fixed to the block (a launcher's or table's
            axes carry it; the resolver reads the angle about them), so the attitude error the
            levelling left is carried through the turn and a flip separates the horizontal
            accelerometer biases from the tilt (two-position alignment); ``"tangent"``: about
            axes fixed to the Earth (a block turned about the true vertical reads the same
            gravity before and after: no accelerometer bias is separated by it). :class:`Tie`.
    """

    batch: BatchConfig = field(default_factory=BatchConfig)
    prior_scale_sigma: float = 1e-3
    scale: bool | None = None
    turn_free_sigma_rad: float = 1.0
    pose_sigmas: float = 4.5
    estimated_turn_tolerance_rad: float = math.radians(0.25)
    iterations: int = 3
    turn_frame: str = "body"


class PoseNotReachedError(SessionAborted, ValueError):
    """A dwell's measured pose differs from the plan's beyond its σ (:meth:`PlanEstimator.run_stage`,
    and the session's own check of the turn it measured through the slew): the session stops,
    nothing is written (in the tree of :mod:`sinsbench.errors`, exit 6).

    Attributes:
        index: the dwell (0-based).
        label: its label.
        planned_t, measured_t: the commanded and measured turns from the previous dwell, rotation
            vectors, tangent frame, rad.
        miss_t: the rotation from where the plan put the block to where it is (tangent frame, rad).
        sigma_t: 1σ per axis of the comparison (resolver and measurement together), rad.
        distance: the miss in σ (Mahalanobis).
    """

    def __init__(self, index: int, label: str, check: PoseCheck) -> None:
        self.index, self.label = index, label
        self.planned_t, self.measured_t, self.miss_t = check.planned_t, check.measured_t, check.miss_t
        self.sigma_t, self.distance = check.sigma_t, check.distance
        measured_t, planned_t, miss, sigma_t, distance = (
            self.measured_t, self.planned_t, self.miss_t, self.sigma_t, self.distance
        )
        deg = ", ".join(f"{math.degrees(float(v)):.3f}" for v in measured_t)
        plan = ", ".join(f"{math.degrees(float(v)):.3f}" for v in planned_t)
        off = ", ".join(f"{math.degrees(float(v)):+.3f}" for v in miss)
        sig = ", ".join(f"{math.degrees(float(v)):.3f}" for v in sigma_t)
        super().__init__(
            f"pose {index + 1} ({label!r}) not reached: the block turned [{deg}]° (tangent axes 1, 2, 3, rotation "
            f"vector) where the plan commands [{plan}]°: off by [{off}]° "
            f"({math.degrees(float(np.linalg.norm(miss))):.2f}° in all), {distance:.1f} σ (1σ [{sig}]°)"
        )


@dataclass(frozen=True)
class PoseCheck:
    """The measured turn into a dwell against the plan's (:func:`check_turn`). Rotation vectors,
    tangent frame, rad; ``sigma_t`` 1σ per axis of the comparison; ``distance`` in σ."""

    index: int
    planned_t: NDArray[np.float64]
    measured_t: NDArray[np.float64]
    miss_t: NDArray[np.float64]
    sigma_t: NDArray[np.float64]
    distance: float
    reached: bool


@dataclass(frozen=True)
class DwellData:
    """What the fit takes from one dwell's compensated still increments (body axes, SI).

    Attributes:
        f_mean, w_mean: mean specific force (m/s²) and angular rate (rad/s).
        f_pos, f_neg: means of the positive and negative parts of the force, m/s².
        sub_var: variance of the one-second sub-means, per channel (f then ω), SI².
        sub_dof: its degrees of freedom (sub-means − 1; 0: not measured).
        seconds: length of the data, s.
    """

    f_mean: NDArray[np.float64]
    w_mean: NDArray[np.float64]
    f_pos: NDArray[np.float64]
    f_neg: NDArray[np.float64]
    sub_var: NDArray[np.float64]
    sub_dof: int
    seconds: float
    sub_seconds: float


class Chunk(NamedTuple):
    """Sums of one window of compensated increments (a stage, an alignment window): samples,
    the sums of ``DV`` (m/s), ``DTH`` (rad) and of ``DV``'s positive and negative parts, and the
    one-second sub-means of force and rate (rows; a window's last partial second is left out)."""

    n: int
    dv: NDArray[np.float64]
    dth: NDArray[np.float64]
    pos: NDArray[np.float64]
    neg: NDArray[np.float64]
    sub_f: NDArray[np.float64]
    sub_w: NDArray[np.float64]


def chunk(DV: NDArray[np.float64], DTH: NDArray[np.float64], dt: float, block_seconds: float) -> Chunk:
    """The :class:`Chunk` of one window."""
    n = DV.shape[0]
    m = max(1, round(block_seconds / dt))
    k = n // m
    sub_f = DV[: k * m].reshape(k, m, 3).sum(1) / (m * dt)
    sub_w = DTH[: k * m].reshape(k, m, 3).sum(1) / (m * dt)
    return Chunk(n, DV.sum(0), DTH.sum(0), np.maximum(DV, 0.0).sum(0), np.minimum(DV, 0.0).sum(0), sub_f, sub_w)


def combine(chunks: list[Chunk], dt: float, block_seconds: float) -> DwellData:
    """One dwell's :class:`DwellData` from its windows."""
    n = sum(c.n for c in chunks)
    T = n * dt
    sub_f = np.concatenate([c.sub_f for c in chunks])
    sub_w = np.concatenate([c.sub_w for c in chunks])
    k = sub_f.shape[0]
    var = np.r_[sub_f.var(0, ddof=1), sub_w.var(0, ddof=1)] if k >= 2 else np.full(6, np.nan)
    m = max(1, round(block_seconds / dt))
    def total(name: str) -> NDArray[np.float64]:
        return np.sum([getattr(c, name) for c in chunks], axis=0) / T

    return DwellData(
        total("dv"),
        total("dth"),
        total("pos"),
        total("neg"),
        var,
        max(k - 1, 0),
        T,
        m * dt,
    )


def models_scale(attitudes: list[NDArray[np.float64]], cos_limit: float = math.cos(math.radians(30.0))) -> bool:
    """Whether the poses put every body axis both up and down (within 30°): the plans whose fit
    carries the ``s±`` (with fewer poses a scale error is part of the still pose's bias)."""
    up = np.array([C[2] for C in attitudes])
    return bool(np.all(up.max(0) > cos_limit) and np.all(up.min(0) < -cos_limit))


@dataclass(frozen=True)
class Layout:
    """Where each unknown sits in ``x``."""

    dwells: int
    scale: bool

    @property
    def f(self) -> slice:
        return slice(3 * self.dwells, 3 * self.dwells + 3)

    @property
    def g(self) -> slice:
        return slice(3 * self.dwells + 3, 3 * self.dwells + 6)

    @property
    def s_pos(self) -> slice:
        return slice(3 * self.dwells + 6, 3 * self.dwells + 9)

    @property
    def s_neg(self) -> slice:
        return slice(3 * self.dwells + 9, 3 * self.dwells + 12)

    @property
    def size(self) -> int:
        return 3 * self.dwells + (12 if self.scale else 6)

    def psi(self, k: int) -> slice:
        return slice(3 * k, 3 * k + 3)


@dataclass(frozen=True)
class Tie:
    """How dwell k's attitude follows from dwell k-1's: ``C_k = L @ C_{k-1} @ Q`` with the miss
    ``δ`` (rotation vector, 1σ ``sigma_rad`` per axis; None: free). A turn about axes fixed to
    the block (``frame="body"``): ``L = I``, ``Q = C_nom' R(turn_t) C_nom`` at the commanded
    attitude of the dwell before; about axes fixed to the Earth (``"tangent"``): ``L = R(turn_t)``,
    ``Q = I``."""

    L: NDArray[np.float64]
    Q: NDArray[np.float64]
    sigma_rad: float | None

    def predict(self, C_prev: NDArray[np.float64]) -> NDArray[np.float64]:
        """The commanded attitude after the turn from ``C_prev``."""
        return self.L @ C_prev @ self.Q


def square_mount(C_bt: NDArray[np.float64], within_rad: float = math.radians(1.0)) -> NDArray[np.float64]:
    """``C_bt`` with its up put exactly on the nearest body axis when within ``within_rad``: the
    nominal attitude of a block mounted square on its launcher or table (a levelled attitude
    carries the horizontal accelerometer bias as a tilt of ``b / g``; a turn about a body axis is
    about that axis exactly). Otherwise ``C_bt`` itself."""
    up = C_bt[2]
    i = int(np.argmax(np.abs(up)))
    if abs(up[i]) < math.cos(within_rad):
        return np.asarray(C_bt, dtype=float)
    e = np.zeros(3)
    e[i] = math.copysign(1.0, up[i])
    return rotation_matrix(level_turn(C_bt, e)) @ C_bt


def plan_ties(
    plan: Plan, C_nominal0: NDArray[np.float64], frame: str = "body", free: bool = False
) -> list[Tie | None]:
    """The :class:`Tie` into each dwell (None for the first) from the plan's commanded attitudes
    from ``C_nominal0``; ``free``: every turn estimated (the pose check)."""
    if frame not in ("body", "tangent"):
        raise ValueError(f"turn frame {frame!r}: 'body' or 'tangent'")
    att = plan.attitudes(C_nominal0)
    out: list[Tie | None] = [None]
    for k in range(1, plan.poses):
        d = plan.dwells[k]
        R = d.R_t
        sig = None if free else d.turn_sigma_rad
        if frame == "body":
            out.append(Tie(np.eye(3), att[k - 1].T @ R @ att[k - 1], sig))
        else:
            out.append(Tie(R, np.eye(3), sig))
    return out


def _system(
    refs: list[NDArray[np.float64]],
    ties: list[Tie | None],
    f_mean: list[NDArray[np.float64]],
    w_mean: list[NDArray[np.float64]],
    f_pos: list[NDArray[np.float64]],
    f_neg: list[NDArray[np.float64]],
    var: list[NDArray[np.float64]],
    g: float,
    w_t: NDArray[np.float64],
    prior: NDArray[np.float64],
    lay: Layout,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Normal matrix ``A`` (with the priors) and right side ``b`` of the multi-dwell fit about
    the references ``refs`` (``x = A⁻¹ b``, ``P = A⁻¹``)."""
    g_t = np.array([0.0, 0.0, g])
    n = lay.size
    A = np.diag(1.0 / prior**2)
    b = np.zeros(n)
    for k, C in enumerate(refs):
        H = np.zeros((6, n))
        H[:3, lay.psi(k)] = -C.T @ skew(g_t)
        H[:3, lay.f] = -np.eye(3)
        H[3:, lay.psi(k)] = -C.T @ skew(w_t)
        H[3:, lay.g] = -np.eye(3)
        if lay.scale:
            H[:3, lay.s_pos] = -np.diag(f_pos[k])
            H[:3, lay.s_neg] = -np.diag(f_neg[k])
        y = np.r_[f_mean[k] - C.T @ g_t, w_mean[k] - C.T @ w_t]
        A += H.T @ (H / var[k][:, None])
        b += H.T @ (y / var[k])
    for k in range(1, len(refs)):
        tie = ties[k]
        if tie is None or tie.sigma_rad is None:
            continue
        eps, J = _miss(refs, ties, np.zeros(n), k, lay)
        s = tie.sigma_rad
        A += J.T @ J / s**2
        b += J.T @ (-eps) / s**2
    return A, b


def _miss(
    refs: list[NDArray[np.float64]], ties: list[Tie | None], x: NDArray[np.float64], k: int, lay: Layout
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(δ_k, J)``: the turn's miss into dwell ``k`` (tangent frame, rad) at the solution ``x``
    and its Jacobian in ``x``: ``C_k = R(δ_k) L C_{k-1} Q`` with ``C_j = (I - [ψ_j×]) Ĉ_j``, so
    ``δ_k = ε_k - ψ_k + L ψ_{k-1}``, ``ε_k`` the turn from the commanded to the reference."""
    tie = ties[k]
    assert tie is not None
    eps = rotation_vector(refs[k] @ tie.predict(refs[k - 1]).T)
    J = np.zeros((3, lay.size))
    J[:, lay.psi(k - 1)] = tie.L
    J[:, lay.psi(k)] = -np.eye(3)
    return eps + J @ x, J


def _observed(
    P: NDArray[np.float64], prior_sigma: NDArray[np.float64], ratio: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Observed eigen-directions (rows, in the block's own coordinates) of a posterior block
    ``P`` in prior-whitened coordinates (``P_w = D⁻¹ P D⁻¹``, ``D`` the prior σ): those the data
    shrank below ``ratio``; and per coordinate axis whether it lies within 10° of their span. All
    three: the axes themselves. Each direction signed so its largest component is positive."""
    Dinv = 1.0 / prior_sigma
    w, V = np.linalg.eigh(P * Dinv[:, None] * Dinv[None, :])
    W = V[:, w <= ratio].T.reshape(-1, 3)
    if W.shape[0] == 3:
        return np.eye(3), np.ones(3, bool)
    inside = np.sum(W**2, axis=0)
    flags = np.clip(1.0 - inside, 0.0, 1.0) < math.sin(math.radians(10.0)) ** 2
    i = np.argmax(np.abs(W), axis=1)
    return W * np.sign(W[np.arange(W.shape[0]), i])[:, None], flags


def _prior(lay: Layout, surveyed: bool, cfg: PlanConfig) -> NDArray[np.float64]:
    b = cfg.batch
    psi = np.full(3 * lay.dwells, cfg.turn_free_sigma_rad)
    psi[:3] = [1.0, 1.0, b.heading_sigma_rad if surveyed else 1.0]
    parts = [psi, np.full(3, b.prior_f_sigma), np.full(3, b.prior_g_sigma)]
    if lay.scale:
        parts.append(np.full(6, cfg.prior_scale_sigma))
    return np.concatenate(parts)


class Observable(NamedTuple):
    """Observable directions (body axes, rows) of each correction, and per axis flags.

    ``f``, ``g``: of ``f_b`` and ``g_b``; ``s_pos``, ``s_neg``: of the relative ``S+``, ``S-``
    corrections (empty (0, 3) when the plan does not model them); ``*_axes``: per body axis X, Y, Z
    within 10° of the observed subspace."""

    f: NDArray[np.float64]
    g: NDArray[np.float64]
    s_pos: NDArray[np.float64]
    s_neg: NDArray[np.float64]
    f_axes: NDArray[np.bool_]
    g_axes: NDArray[np.bool_]
    s_pos_axes: NDArray[np.bool_]
    s_neg_axes: NDArray[np.bool_]


class Bounds(NamedTuple):
    """Cramér–Rao 1σ per body axis (``f`` m/s², ``g`` rad/s, ``s_pos``/``s_neg`` relative; NaN
    where not modelled), the covariance of ``[f_b, g_b, (s+, s-)]`` (SI) and the still time, s."""

    f: NDArray[np.float64]
    g: NDArray[np.float64]
    s_pos: NDArray[np.float64]
    s_neg: NDArray[np.float64]
    covariance: NDArray[np.float64]
    seconds: float


class PlanInformation(NamedTuple):
    """What :func:`plan_information` returns: ``(observable directions, Cramér–Rao bounds)``."""

    observable: Observable
    bounds: Bounds


def _summarise(
    P: NDArray[np.float64], prior: NDArray[np.float64], lay: Layout, cfg: PlanConfig, T: float
) -> PlanInformation:
    r = cfg.batch.unobservable_ratio
    fd, fa = _observed(P[lay.f, lay.f], prior[lay.f], r)
    gd, ga = _observed(P[lay.g, lay.g], prior[lay.g], r)
    nan3 = np.full(3, np.nan)
    if lay.scale:
        sp, spa = _observed(P[lay.s_pos, lay.s_pos], prior[lay.s_pos], r)
        sn, sna = _observed(P[lay.s_neg, lay.s_neg], prior[lay.s_neg], r)
        bp, bn = np.sqrt(np.diag(P)[lay.s_pos]), np.sqrt(np.diag(P)[lay.s_neg])
    else:
        sp = sn = np.zeros((0, 3))
        spa = sna = np.zeros(3, bool)
        bp = bn = nan3
    k = 3 * lay.dwells
    cov = P[k:, k:]
    sig = np.sqrt(np.diag(P))
    return PlanInformation(
        Observable(fd, gd, sp, sn, fa, ga, spa, sna), Bounds(sig[lay.f], sig[lay.g], bp, bn, cov, T)
    )


def plan_information(
    plan: Plan,
    site: Site,
    C_bt0: NDArray[np.float64],
    noise: NoiseDensities,
    stage_seconds: float,
    align_seconds: float = 0.0,
    config: PlanConfig | None = None,
) -> PlanInformation:
    """What ``plan`` will make observable and the Cramér–Rao bounds of every correction, before
    the session: the fit's own equations at the plan's commanded attitudes from ``C_bt0``, with
    white noise of densities ``noise`` over each dwell's still time (its stages of
    ``stage_seconds`` s, the first dwell also ``align_seconds`` s). The azimuth is the site's
    (0 where it has none: then the first heading is free, as when gyrocompassing)."""
    cfg = config or PlanConfig()
    att = plan.attitudes(C_bt0)
    lay = Layout(plan.poses, models_scale(att) if cfg.scale is None else cfg.scale)
    g = site.g
    az = site.azimuth_rad if site.azimuth_rad is not None else 0.0
    w_t = site.w_ie_t(az)
    T = [d.stages * stage_seconds + (align_seconds if i == 0 else 0.0) for i, d in enumerate(plan.dwells)]
    f = [C.T @ np.array([0.0, 0.0, g]) for C in att]
    var = [np.r_[np.full(3, noise.accel_vrw**2 / t), np.full(3, noise.gyro_arw**2 / t)] for t in T]
    if not all(np.all(v > 0) and np.all(np.isfinite(v)) for v in var):
        raise ValueError("the noise densities must be positive numbers (accel_vrw m/s/√s, gyro_arw rad/√s)")
    prior = _prior(lay, site.azimuth_rad is not None, cfg)
    ties = plan_ties(plan, C_bt0, cfg.turn_frame)
    pos, neg = [np.maximum(x, 0.0) for x in f], [np.minimum(x, 0.0) for x in f]
    A, _ = _system(att, ties, f, [C.T @ w_t for C in att], pos, neg, var, g, w_t, prior, lay)
    P = np.asarray(np.linalg.inv(A), dtype=np.float64)
    return _summarise(P, prior, lay, cfg, float(sum(T)))


def describe_plan(plan: Plan, info: PlanInformation, stage_seconds: float, align_seconds: float = 0.0) -> list[str]:
    """Lines for people, printed before the session: the dwells, the total still time, what the
    plan makes observable and the bounds (µg, °/h, ppm)."""
    obs, b = info
    lines = [
        f"plan {plan.name}: {plan.poses} pose{'s' if plan.poses > 1 else ''}, {plan.total_stages} stage"
        f"{'s' if plan.total_stages > 1 else ''} × {stage_seconds:g} s + {align_seconds:g} s alignment = "
        f"{plan.seconds(stage_seconds, align_seconds):g} s still (slews and settling not counted)"
    ]
    for i, d in enumerate(plan.dwells):
        if d.turn_t is None:
            lines.append(f"  pose 1 {d.label!r}: {d.stages} stage(s) where the block stands")
            continue
        turn = ", ".join(f"{math.degrees(float(v)):.1f}" for v in d.turn_t)
        sig = "estimated" if d.turn_sigma_rad is None else f"±{d.turn_sigma_rad * 206264.806:.1f}″"
        lines.append(f"  pose {i + 1} {d.label!r}: turn [{turn}]° (tangent, {sig}), {d.stages} stage(s)")

    def axes(flags: NDArray[np.bool_]) -> str:
        names = [a for a, ok in zip("XYZ", flags, strict=True) if ok]
        return ", ".join(names) if names else "none"

    def row(name: str, flags: NDArray[np.bool_], sig: NDArray[np.float64], unit: float, uname: str, dirs: int) -> str:
        vals = ", ".join(f"{v / unit:.3g}" for v in sig)
        return f"  {name}: observable along {dirs} direction(s), axes {axes(flags)}; bound 1σ X, Y, Z [{vals}] {uname}"

    lines.append(row("accelerometer f_b", obs.f_axes, b.f, UG, "µg", obs.f.shape[0]))
    lines.append(row("gyro g_b", obs.g_axes, b.g, DEG_PER_H, "°/h", obs.g.shape[0]))
    if obs.s_pos.shape[0] or np.all(np.isfinite(b.s_pos)):
        lines.append(row("scale S+", obs.s_pos_axes, b.s_pos, PPM, "ppm", obs.s_pos.shape[0]))
        lines.append(row("scale S-", obs.s_neg_axes, b.s_neg, PPM, "ppm", obs.s_neg.shape[0]))
    else:
        lines.append("  scale factors: not modelled (the plan does not put every axis up and down)")
    return lines


@dataclass(frozen=True)
class PlanEstimate(Estimate):
    """The plan fit's answer: an :class:`~.base.Estimate` (``corrections`` what 0x2300 takes,
    see the module doc) plus what 0x2300 cannot carry.

    Attributes:
        bias_f_b: the accelerometer bias correction alone, m/s² (``corrections.f_b`` less the
            scale errors folded in at the launch pose).
        scale_pos, scale_neg: relative ``S+``/``S-`` corrections per axis (0 where not modelled).
        scale_pos_sigma, scale_neg_sigma: their 1σ (NaN where not modelled).
        scale_observable: per axis, ``S+`` then ``S-`` (6 flags).
        lab_update: the lab set with ``S± × (1 + s±)`` where observed (None: nothing observed).
        bias_covariance: the covariance of [``bias_f_b``, ``g_b``] (6 × 6, SI): that of what is
            written when the ``S±`` go to 0x2100 with it (:meth:`with_scale_written`).
        scale_written: True when ``corrections.f_b`` is the bias alone (:meth:`with_scale_written`).
        turns_t: the measured turn into each later dwell, rotation vectors, tangent frame, rad.
        dwell_attitudes: each dwell's fitted ``C_bt``.
    """

    bias_f_b: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    scale_pos: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    scale_neg: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    scale_pos_sigma: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))
    scale_neg_sigma: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))
    scale_observable: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(6, bool))
    lab_update: CoefficientSet | None = None
    bias_covariance: NDArray[np.float64] | None = None
    scale_written: bool = False
    turns_t: tuple[NDArray[np.float64], ...] = ()
    dwell_attitudes: tuple[NDArray[np.float64], ...] = ()
    information: PlanInformation | None = None

    def with_scale_written(self) -> PlanEstimate:
        """The estimate as written when the new ``S±`` (:attr:`lab_update`) go to 0x2100 with
        0x2300: ``f_b`` is the bias alone, with its own σ (the scale errors are in the ``S±``, not
        folded into ``f_b`` a second time). Unchanged when there is no ``lab_update``."""
        if self.lab_update is None or self.scale_written:
            return self
        cov = self.bias_covariance
        f_sig = self.f_sigma_b if cov is None else np.sqrt(np.diag(cov))[:3]
        return replace(
            self,
            corrections=Corrections(np.array(self.bias_f_b), np.array(self.corrections.g_b)),
            f_sigma_b=f_sig,
            covariance=cov,
            scale_written=True,
        )


@dataclass(frozen=True)
class PlanSolution:
    """The multi-dwell fit: ``x`` (see :class:`Layout`), ``P``, the priors, the references the
    ψ are about, the per-dwell alignment of the first dwell and the pooled noise's dof."""

    x: NDArray[np.float64]
    P: NDArray[np.float64]
    prior: NDArray[np.float64]
    refs: list[NDArray[np.float64]]
    layout: Layout
    alignment: Alignment
    noise_dof: int
    seconds: float
    ties: list[Tie | None]


def solve_dwells(
    data: list[DwellData],
    ties: list[Tie | None],
    alignment: Alignment,
    site: Site,
    config: PlanConfig | None = None,
    scale: bool = False,
) -> PlanSolution:
    """The fit over the dwells' statistics ``data`` (the first dwell aligned as ``alignment``),
    tied by ``ties`` (:func:`plan_ties`)."""
    cfg = config or PlanConfig()
    K = len(data)
    lay = Layout(K, scale)
    g = site.g
    w_t = site.w_ie_t(alignment.azimuth_rad)
    # the noise: sub-mean variance pooled over the dwells, floored by the LSBs over each dwell
    dof = np.array([d.sub_dof for d in data], dtype=float)
    total_dof = int(dof.sum())
    if total_dof >= 1:
        pooled = sum(np.where(np.isfinite(d.sub_var), d.sub_var, 0.0) * d.sub_dof for d in data) / total_dof
    else:
        pooled = np.ones(6)
    dv_lsb, dth_lsb = cfg.batch.lsb if cfg.batch.lsb is not None else (0.0, 0.0)
    var = []
    for d in data:
        q = np.r_[np.full(3, (dv_lsb / d.seconds) ** 2 / 12), np.full(3, (dth_lsb / d.seconds) ** 2 / 12)]
        var.append(np.maximum(pooled * d.sub_seconds / d.seconds, q) if total_dof >= 1 else np.maximum(q, 1e-30))
    refs = [alignment.C_bt]
    for k in range(1, K):
        tie = ties[k]
        assert tie is not None
        C_pred = tie.predict(refs[k - 1])
        refs.append(rotation_matrix(level_turn(C_pred, data[k].f_mean)) @ C_pred)
    prior = _prior(lay, alignment.method == "surveyed", cfg)
    args = ([d.f_mean for d in data], [d.w_mean for d in data], [d.f_pos for d in data], [d.f_neg for d in data])
    x: NDArray[np.float64] = np.zeros(lay.size)
    P: NDArray[np.float64] = np.eye(lay.size)
    for it in range(max(1, cfg.iterations)):
        A, b = _system(refs, ties, *args, var, g, w_t, prior, lay)
        P = np.asarray(np.linalg.inv(A), dtype=np.float64)
        x = P @ b
        if it == cfg.iterations - 1 or K == 1:
            break
        # re-centre the later dwells' references on their fitted attitudes: C = (I - [ψ×]) Ĉ
        refs = [refs[0]] + [rotation_matrix(-x[lay.psi(k)]) @ refs[k] for k in range(1, K)]
    return PlanSolution(x, P, prior, refs, lay, alignment, total_dof, float(sum(d.seconds for d in data)), ties)


def check_turn(
    sol: PlanSolution,
    k: int,
    planned_t: NDArray[np.float64],
    turn_sigma_rad: float | None,
    config: PlanConfig | None = None,
) -> PoseCheck:
    """The measured turn into dwell ``k`` of a fit whose turns were left free (``sol``) against
    the commanded ``planned_t`` with the resolver's ``turn_sigma_rad`` (None: the estimated-turn
    tolerance): reached when within :attr:`PlanConfig.pose_sigmas` σ."""
    cfg = config or PlanConfig()
    miss, J = _miss(sol.refs, sol.ties, sol.x, k, sol.layout)
    s_plan = cfg.estimated_turn_tolerance_rad if turn_sigma_rad is None else turn_sigma_rad
    S = J @ sol.P @ J.T + np.eye(3) * s_plan**2
    d = float(np.sqrt(miss @ np.linalg.solve(S, miss)))
    x, lay = sol.x, sol.layout
    C_prev = rotation_matrix(-x[lay.psi(k - 1)]) @ sol.refs[k - 1]
    C_k = rotation_matrix(-x[lay.psi(k)]) @ sol.refs[k]
    measured = rotation_vector(C_k @ C_prev.T)
    th = float(np.linalg.norm(measured))
    if th > math.pi / 2 and float(measured @ planned_t) < 0:  # 184° said as 184°, not as −176°
        measured = -measured * (2 * math.pi - th) / th
    return PoseCheck(
        k, np.asarray(planned_t, float), measured, miss, np.sqrt(np.diag(S)), d, d <= cfg.pose_sigmas
    )


def _fold(f_b: NDArray[np.float64], sp: NDArray[np.float64], sn: NDArray[np.float64], f_launch: NDArray[np.float64]
          ) -> NDArray[np.float64]:
    return f_b + sp * np.maximum(f_launch, 0.0) + sn * np.minimum(f_launch, 0.0)


def estimate_from_plan_solution(
    sol: PlanSolution,
    cfg: PlanConfig,
    lab: CoefficientSet,
    g: float,
    stages: list[StageResult],
    min_dof: int = MIN_NOISE_DOF,
) -> PlanEstimate:
    """The :class:`PlanEstimate` of a fit (module doc: what is written); sigmas NaN when the noise
    rests on fewer than ``min_dof`` degrees of freedom."""
    lay = sol.layout
    info = _summarise(sol.P, sol.prior, lay, cfg, sol.seconds)
    obs = info.observable
    x = sol.x
    C_L = rotation_matrix(-x[lay.psi(lay.dwells - 1)]) @ sol.refs[-1] if lay.dwells > 1 else (
        (np.eye(3) - skew(x[lay.psi(0)])) @ sol.refs[0])
    f_L = C_L.T @ np.array([0.0, 0.0, g])  # the specific force at the launch pose, body axes
    f_b, g_b = x[lay.f], x[lay.g]
    n = lay.size
    J = np.zeros((6, n))  # [f_b written, g_b] from x
    J[:3, lay.f] = np.eye(3)
    J[3:, lay.g] = np.eye(3)
    J_bias = J.copy()  # [f_b bias alone, g_b]: what is written when the S± go to 0x2100
    sp = sn = np.zeros(3)
    sps = sns = np.full(3, np.nan)
    s_obs = np.zeros(6, bool)
    lab_update = None
    if lay.scale:
        sp, sn = x[lay.s_pos], x[lay.s_neg]
        J[:3, lay.s_pos] = np.diag(np.maximum(f_L, 0.0))
        J[:3, lay.s_neg] = np.diag(np.minimum(f_L, 0.0))
        sps, sns = np.sqrt(np.diag(sol.P)[lay.s_pos]), np.sqrt(np.diag(sol.P)[lay.s_neg])
        s_obs = np.r_[obs.s_pos_axes, obs.s_neg_axes]
        if s_obs.any():
            a = lab.accel
            pos = np.where(obs.s_pos_axes, a.scale_pos * (1 + sp), a.scale_pos)
            neg = np.where(obs.s_neg_axes, a.scale_neg * (1 + sn), a.scale_neg)
            lab_update = CoefficientSet(replace(a, scale_pos=pos, scale_neg=neg), lab.gyro, lab.F)
    f_written = _fold(f_b, sp, sn, f_L) if lay.scale else f_b
    cov = J @ sol.P @ J.T
    bias_cov = J_bias @ sol.P @ J_bias.T
    fd = obs.f * np.where(obs.f @ C_L[2] < -0.5, -1.0, 1.0)[:, None]  # a vertical one along up
    observability = from_directions(C_L, fd, obs.g)
    if sol.noise_dof < max(min_dof, 1):
        cov[:] = np.nan
        bias_cov[:] = np.nan
        sps = sns = np.full(3, np.nan)
    sig = np.sqrt(np.diag(cov))
    turns = []
    for k in range(1, lay.dwells):
        C_prev = (np.eye(3) - skew(x[lay.psi(k - 1)])) @ sol.refs[k - 1]
        C_k = (np.eye(3) - skew(x[lay.psi(k)])) @ sol.refs[k]
        turns.append(rotation_vector(C_k @ C_prev.T))
    atts = tuple((np.eye(3) - skew(x[lay.psi(k)])) @ sol.refs[k] for k in range(lay.dwells))
    return PlanEstimate(
        Corrections(f_written, g_b),
        sig[:3],
        sig[3:],
        observability,
        sol.alignment,
        stages,
        "batch",
        cov,
        sol.noise_dof,
        bias_f_b=np.array(f_b),
        scale_pos=np.array(sp),
        scale_neg=np.array(sn),
        scale_pos_sigma=sps,
        scale_neg_sigma=sns,
        scale_observable=s_obs,
        lab_update=lab_update,
        bias_covariance=bias_cov,
        turns_t=tuple(turns),
        dwell_attitudes=atts,
        information=info,
    )


class PlanEstimator(EstimatorBase):
    """The batch fit over the dwells of a plan: an :class:`~sinsbench.estimators.base.Estimator`.

    The runner calls :meth:`align` on the first dwell's alignment window, :meth:`run_stage` for
    each stage, and :meth:`begin_dwell` before each later dwell's stages (optionally followed by
    :meth:`align` on a levelling window in the new pose: it replaces that dwell's data so far and
    joins its fit). The first stage of a new dwell checks the pose (:class:`PoseNotReachedError`).
    Stages are running snapshots of the fit over everything so far."""

    name = "batch"

    def __init__(
        self,
        lab: CoefficientSet,
        site: Site,
        dt: float,
        countdown: Countdown | None,
        plan: Plan,
        config: PlanConfig | None = None,
        initial: Corrections | None = None,
        C_bt_nominal: NDArray[np.float64] | None = None,
    ) -> None:
        countdown = countdown or Countdown(stages=plan.total_stages)
        if countdown.stages != plan.total_stages:
            raise ValueError(
                f"the countdown has {countdown.stages} stages but plan {plan.name!r} takes {plan.total_stages} "
                f"({' + '.join(str(d.stages) for d in plan.dwells)} over its {plan.poses} poses)"
            )
        super().__init__(lab, site, dt, countdown, initial)
        self.plan = plan
        self.config = config or PlanConfig()
        self.dwell = 0
        self._stages_in_dwell = 0
        self.pose_checks: list[PoseCheck] = []
        self._chunks: list[list[Chunk]] = [[] for _ in plan.dwells]
        self._scale = bool(self.config.scale)  # None: decided on the alignment (models_scale)
        self.C_bt_nominal = None if C_bt_nominal is None else np.asarray(C_bt_nominal, dtype=float)
        self._ties: list[Tie | None] = []
        self._free_ties: list[Tie | None] = []
        # one pose: the batch estimator's own fit (the sway-carrying filter), not the means' fit
        self._single = (
            BatchEstimator(lab, site, dt, self.countdown, self.config.batch, initial) if plan.poses == 1 else None
        )

    @property
    def gyro_drift_prior(self) -> float:
        return self.config.batch.prior_g_sigma

    def align(
        self,
        dv_raw: NDArray[np.float64],
        dth_raw: NDArray[np.float64],
        temperature_c: NDArray[np.float64] | None = None,
    ) -> Alignment:
        """On the first dwell: the coarse alignment, its data joins the fit, everything before
        starts afresh. On a later dwell (after :meth:`begin_dwell`): a levelling window in the new
        pose, which replaces that dwell's data so far; the first alignment is kept.
        ``temperature_c``: taken, not used (no temperature term in this fit)."""
        if self._single is not None:
            self.alignment = self._single.align(dv_raw, dth_raw)
            self.stages = self._single.stages
            return self.alignment
        DV, DTH = self._compensated(dv_raw, dth_raw)
        if self.dwell == 0:
            self._coarse_align(DV, DTH)
            assert self.alignment is not None
            nominal = square_mount(self.alignment.C_bt) if self.C_bt_nominal is None else self.C_bt_nominal
            self._ties = plan_ties(self.plan, nominal, self.config.turn_frame)
            self._free_ties = plan_ties(self.plan, nominal, self.config.turn_frame, free=True)
            if self.config.scale is None:
                self._scale = models_scale(self.plan.attitudes(nominal))
            self._chunks[0] = [self._chunk(DV, DTH)]
            self.stages = []
            self._stages_in_dwell = 0
            return self.alignment
        self._chunks[self.dwell] = [self._chunk(DV, DTH)]
        return self._level_only(DV, DTH)

    def _level_only(self, DV: NDArray[np.float64], DTH: NDArray[np.float64]) -> Alignment:
        assert self.alignment is not None
        tie = self._ties[self.dwell]
        assert tie is not None
        C_pred = tie.predict(self._attitude(self.dwell - 1))
        f = DV.sum(0) / (DV.shape[0] * self.dt)
        C = rotation_matrix(level_turn(C_pred, f)) @ C_pred
        return replace(self.alignment, C_bt=C, specific_force_b=f, angular_rate_b=DTH.sum(0) / (DV.shape[0] * self.dt),
                       seconds=DV.shape[0] * self.dt)

    def _attitude(self, k: int) -> NDArray[np.float64]:
        """The commanded-and-levelled attitude of dwell ``k`` from the data so far."""
        assert self.alignment is not None
        C = self.alignment.C_bt
        for j in range(1, k + 1):
            tie = self._ties[j]
            assert tie is not None
            C = tie.predict(C)
            if self._chunks[j]:
                C = rotation_matrix(level_turn(C, np.sum([c.dv for c in self._chunks[j]], axis=0))) @ C
        return C

    def begin_dwell(self, dwell: Dwell) -> None:
        """The next pose of the plan (``dwell`` is the plan's next one; the first dwell: no-op)."""
        if dwell.turn_t is None:
            if self.dwell != 0 or self._stages_in_dwell:
                raise ValueError(f"dwell {dwell.label!r} has no turn: only the plan's first dwell may")
            return
        nxt = self.dwell + 1
        if nxt >= self.plan.poses:
            raise ValueError(f"plan {self.plan.name!r} has {self.plan.poses} poses: no pose after {self.dwell + 1}")
        expected = self.plan.dwells[nxt]
        if expected.turn_t is None or not np.allclose(expected.turn_t, dwell.turn_t, atol=1e-12):
            raise ValueError(
                f"dwell {dwell.label!r} is not pose {nxt + 1} of plan {self.plan.name!r} ({expected.label!r})"
            )
        if self._stages_in_dwell != self.plan.dwells[self.dwell].stages:
            raise ValueError(
                f"pose {self.dwell + 1} ({self.plan.dwells[self.dwell].label!r}) takes "
                f"{self.plan.dwells[self.dwell].stages} stage(s); {self._stages_in_dwell} were run before the next pose"
            )
        self.dwell = nxt
        self._stages_in_dwell = 0

    def _chunk(self, DV: NDArray[np.float64], DTH: NDArray[np.float64]) -> Chunk:
        return chunk(DV, DTH, self.dt, self.config.batch.block_seconds)

    def _data(self, extra: Chunk | None = None) -> list[DwellData]:
        out = []
        for k in range(self.dwell + 1):
            chunks = self._chunks[k] + ([extra] if extra is not None and k == self.dwell else [])
            if not chunks:
                break
            out.append(combine(chunks, self.dt, self.config.batch.block_seconds))
        return out

    def _solve(self, data: list[DwellData], free: bool = False) -> PlanSolution:
        assert self.alignment is not None
        K = len(data)
        ties = (self._free_ties if free else self._ties)[:K]
        # the running fit carries the s± once every pose is in; the pose check always (a scale error
        # read as a bias would move the levelled tilts of the poses before)
        scale = self._scale and (free or K == self.plan.poses)
        return solve_dwells(data, ties, self.alignment, self.site, self.config, scale)

    def check_pose(self, k: int | None = None) -> PoseCheck:
        """The measured turn into dwell ``k`` (default: the current one) against the plan's,
        every turn left free in the fit (:func:`check_turn`)."""
        k = self.dwell if k is None else k
        if k < 1:
            raise ValueError("the first pose has no turn to check")
        data = self._data()[: k + 1]
        if len(data) <= k:
            raise ValueError(f"pose {k + 1} has no data yet")
        d = self.plan.dwells[k]
        return check_turn(self._solve(data, free=True), k, self.plan.turn_for(k), d.turn_sigma_rad, self.config)

    def _snapshot(self, data: list[DwellData], index: int) -> StageResult:
        est = estimate_from_plan_solution(self._solve(data), self.config, self.lab, self.site.g, [], min_dof=1)
        return StageResult(index, est.corrections, est.f_sigma_b, est.g_sigma_b)

    def run_stage(
        self,
        dv_raw: NDArray[np.float64],
        dth_raw: NDArray[np.float64],
        temperature_c: NDArray[np.float64] | None = None,
    ) -> StageResult:
        """Add a stage's data to the current dwell; the fit over everything so far. In a later
        dwell every stage first checks the pose on the dwell's data so far (a 5° miss in azimuth
        shows in the Earth rate the more clearly the longer the dwell):
        :class:`PoseNotReachedError` (the stage's data is not kept) when the block is not where
        the plan put it."""
        if self.alignment is None:
            raise RuntimeError("align first")
        if self._single is not None:
            self.stages = self._single.stages
            return self._single.run_stage(dv_raw, dth_raw)
        if self._stages_in_dwell >= self.plan.dwells[self.dwell].stages:
            raise ValueError(
                f"pose {self.dwell + 1} ({self.plan.dwells[self.dwell].label!r}) takes "
                f"{self.plan.dwells[self.dwell].stages} stage(s): call begin_dwell for the next pose"
            )
        n = self.stage_samples()
        DV, DTH = self._compensated(dv_raw[:n], dth_raw[:n])
        self._chunks[self.dwell].append(self._chunk(DV, DTH))
        if self.dwell > 0:
            check = self.check_pose()
            self.pose_checks.append(check)
            if not check.reached:
                self._chunks[self.dwell].pop()
                raise PoseNotReachedError(self.dwell, self.plan.dwells[self.dwell].label, check)
        self._stages_in_dwell += 1
        snap = self._snapshot(self._data(), len(self.stages) + 1)
        self.stages.append(snap)
        return snap

    def preview(
        self,
        dv_raw: NDArray[np.float64],
        dth_raw: NDArray[np.float64],
        temperature_c: NDArray[np.float64] | None = None,
    ) -> StageResult | None:
        if dv_raw.shape[0] < 2 or self.alignment is None:
            return None
        if self._single is not None:
            return self._single.preview(dv_raw, dth_raw)
        DV, DTH = self._compensated(dv_raw, dth_raw)
        return self._snapshot(self._data(self._chunk(DV, DTH)), len(self.stages) + 1)

    def result(self) -> PlanEstimate:
        if self._single is not None:
            e = self._single.result()
            base = {f.name: getattr(e, f.name) for f in fields(Estimate)}
            return PlanEstimate(**base, bias_f_b=e.corrections.f_b, dwell_attitudes=(e.alignment.C_bt,))
        if self.alignment is None or not self._chunks[0]:
            raise RuntimeError("no data")
        sol = self._solve(self._data())
        return estimate_from_plan_solution(sol, self.config, self.lab, self.site.g, list(self.stages))


def run_on_dwells(
    est: PlanEstimator,
    records: list[tuple[NDArray[np.float64], NDArray[np.float64]]],
    align_seconds: float,
) -> PlanEstimate:
    """Feed one still record per dwell of ``est.plan`` (raw increments, m/s and rad): the first
    starts with the alignment window (``align_seconds``, s), each then holds its dwell's stages;
    the result."""
    plan = est.plan
    if len(records) != plan.poses:
        raise ValueError(f"plan {plan.name!r} has {plan.poses} poses; {len(records)} records given")
    n_stage = est.stage_samples()
    n_align = round(align_seconds / est.dt)
    for k, ((dv, dth), d) in enumerate(zip(records, plan.dwells, strict=True)):
        start = n_align if k == 0 else 0
        need = start + d.stages * n_stage
        if dv.shape[0] < need:
            raise ValueError(f"the record of pose {k + 1} holds {dv.shape[0]} samples; it needs {need}")
        if k == 0:
            est.align(dv[:n_align], dth[:n_align])
        est.begin_dwell(d)
        for j in range(d.stages):
            s = slice(start + j * n_stage, start + (j + 1) * n_stage)
            est.run_stage(dv[s], dth[s])
    return est.result()
