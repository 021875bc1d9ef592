"""The plan fit over the dwells (:func:`solve_dwells`: weighted least squares, relinearised about
the later dwells' levelled attitudes) and its answer (:class:`PlanSolution`,
:class:`PlanEstimate`: the corrections 0x2300 takes, the scale factors it cannot carry); what is
written is in docs/method.md §8."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import Alignment
from sinsbench.core.attitude import rotation_matrix, rotation_vector, skew
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.fitting import MIN_NOISE_DOF
from sinsbench.core.observability import from_directions
from sinsbench.core.plan import level_turn
from sinsbench.core.site import Site
from sinsbench.estimators.base import Estimate, StageResult
from sinsbench.estimators.dwells.config import PlanConfig
from sinsbench.estimators.dwells.data import DwellData
from sinsbench.estimators.dwells.equations import PlanInformation, _prior, _summarise, _system
from sinsbench.estimators.dwells.ties import Layout, Tie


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
    ties: list[tuple[Tie, ...]]


def solve_dwells(
    data: list[DwellData],
    ties: list[tuple[Tie, ...]],
    alignment: Alignment,
    site: Site,
    config: PlanConfig | None = None,
    scale: bool = False,
    mount_sigma_rad: float | None = None,
) -> PlanSolution:
    """The fit over the dwells' statistics ``data`` (the first dwell aligned as ``alignment``),
    tied by ``ties`` (:func:`plan_ties`); ``mount_sigma_rad``: the prior 1σ of the bearing's mount
    the ties about it carry (the plan's stated one)."""
    cfg = config or PlanConfig()
    K = len(data)
    lay = Layout(K, scale, any(t.G_mount is not None for ts in ties[:K] for t in ts))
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
        C_pred = ties[k][0].predict(refs[k - 1])
        refs.append(rotation_matrix(level_turn(C_pred, data[k].f_mean)) @ C_pred)
    prior = _prior(lay, alignment.method == "surveyed", cfg, mount_sigma_rad)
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


def _fold(
    f_b: NDArray[np.float64], sp: NDArray[np.float64], sn: NDArray[np.float64], f_launch: NDArray[np.float64]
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
    C_L = (
        rotation_matrix(-x[lay.psi(lay.dwells - 1)]) @ sol.refs[-1]
        if lay.dwells > 1
        else ((np.eye(3) - skew(x[lay.psi(0)])) @ sol.refs[0])
    )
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
