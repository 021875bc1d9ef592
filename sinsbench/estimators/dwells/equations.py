"""The plan fit's equations (docs/method.md §8): the normal matrix and right side of the dwells'
means with the turns' pseudo-measurements (:func:`_system`, :func:`_miss`), the priors, and what
a posterior covariance makes observable with its Cramér–Rao bounds (:func:`_summarise`:
:class:`Observable`, :class:`Bounds`, :class:`PlanInformation`)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import rotation_vector, skew
from sinsbench.core.observability import shrunk_directions
from sinsbench.estimators.dwells.config import PlanConfig
from sinsbench.estimators.dwells.ties import Layout, Tie


def _system(
    refs: list[NDArray[np.float64]],
    ties: list[tuple[Tie, ...]],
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
        for tie in ties[k]:
            if tie.free:
                continue
            eps, J = _miss(refs, tie, np.zeros(n), k, lay)
            W = tie.weight_t(refs[k - 1])
            A += J.T @ W @ J
            b += J.T @ W @ (-eps)
    return A, b


def _miss(
    refs: list[NDArray[np.float64]], tie: Tie, x: NDArray[np.float64], k: int, lay: Layout
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(δ_k, J)``: the miss of ``tie`` into dwell ``k`` (tangent frame, rad) at the solution ``x``
    and its Jacobian in ``x``: ``C_k = R(δ_k) L C_{k-1} Q`` with ``C_j = (I - [ψ_j×]) Ĉ_j``, so
    ``δ_k = ε_k - ψ_k + L ψ_{k-1}``, ``ε_k`` the turn from the tie's prediction to the reference,
    less the gyro correction's part ``G g_b`` of a measured turn."""
    eps = rotation_vector(refs[k] @ tie.predict(refs[k - 1]).T)
    J = np.zeros((3, lay.size))
    J[:, lay.psi(k - 1)] = tie.L
    J[:, lay.psi(k)] = -np.eye(3)
    if tie.G is not None:
        J[:, lay.g] = -tie.L @ refs[k - 1] @ tie.G
    if tie.G_mount is not None and lay.mount:
        J[:, lay.mu] = -refs[k - 1] @ tie.G_mount
    return eps + J @ x, J


def _observed(
    P: NDArray[np.float64], prior_sigma: NDArray[np.float64], ratio: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The directions the data shrank below ``ratio`` of the prior (1σ ``prior_sigma`` per axis,
    :func:`~sinsbench.core.observability.shrunk_directions`) and per coordinate axis whether it
    lies within 10° of their span."""
    W = shrunk_directions(P, prior_sigma, ratio)
    if W.shape[0] == 3:
        return W, np.ones(3, bool)
    inside = np.sum(W**2, axis=0)
    return W, np.clip(1.0 - inside, 0.0, 1.0) < math.sin(math.radians(10.0)) ** 2


def _prior(
    lay: Layout, surveyed: bool, cfg: PlanConfig, mount_sigma_rad: float | None = None
) -> NDArray[np.float64]:
    b = cfg.batch
    psi = np.full(3 * lay.dwells, cfg.turn_free_sigma_rad)
    psi[:3] = [1.0, 1.0, b.heading_sigma_rad if surveyed else 1.0]
    parts = [psi, np.full(3, b.prior_f_sigma), np.full(3, b.prior_g_sigma)]
    if lay.scale:
        parts.append(np.full(6, cfg.prior_scale_sigma))
    if lay.mount:
        parts.append(np.full(3, mount_sigma_rad if mount_sigma_rad is not None else 1.0))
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
    e = k + (12 if lay.scale else 6)
    cov = P[k:e, k:e]
    sig = np.sqrt(np.diag(P))
    return PlanInformation(Observable(fd, gd, sp, sn, fa, ga, spa, sna), Bounds(sig[lay.f], sig[lay.g], bp, bn, cov, T))
