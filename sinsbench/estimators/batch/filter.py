"""The batch fit's Kalman filter over blocks (method.md §4, §6): the error state of a still
navigator with the lever arm, the initial attitude and the wander states, stepped for every
hypothesis of the grid at once (:class:`_Filter`, a swaying or a still launcher per hypothesis),
its transition and process noise by Van Loan's discretisation, and the LDLᵀ solve of each step's
innovation covariance (:func:`_ldl_solve`)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import skew
from sinsbench.estimators.batch.config import MODE_GAUSS_MARKOV, MODE_RAMP, MODE_THERMAL, BatchConfig
from sinsbench.estimators.batch.hypotheses import (
    MOTION_COL,
    RAMP_HORIZONTAL_SIGMA,
    RAMP_HORIZONTAL_SIGMA_STILL,
    SWAY_SIGMA,
    THERMAL_HORIZONTAL_SIGMA,
    _hypotheses,
)

INNOVATION_BURN_IN = 10
"""Blocks the filter takes before its position innovations count towards the velocity random walk
(the first ones are set by the priors of the initial velocity and lever arm, not by the noise)."""


# --- the error-state filter -------------------------------------------------------------------
_P, _V, _PSI, _F, _G, _R, _C = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15), slice(15, 18), 18


_MF, _MG = slice(19, 22), slice(22, 25)  # the wander states of the accelerometers and gyros (body axes)


_N = 25  # the state of a filter of one motion: a still one holds ψ_h(0) where a swaying one holds r_b[:2]


_N_BOTH = 27  # both motions at once: ψ_h(0) after the wander states


_T0_STILL, _T0_BOTH = slice(15, 17), slice(25, 27)  # ψ_E(0), ψ_N(0): the initial horizontal tilt error


def _vec(x: NDArray[np.float64]) -> tuple[float, ...]:
    return tuple(float(f"{v:.4g}") for v in np.ravel(x))


def _ldl_solve(
    S: NDArray[np.float64], B: NDArray[np.float64], nu: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The factorisation ``S = L D L'`` (``L`` unit lower triangular, ``D`` diagonal) of each k×k
    ``S`` (G, k, k; k a few), written out over the leading axis (one vectorised pass, no LAPACK call
    per matrix), and with it ``U = B L'⁻¹`` (G, n, k) and ``e = L⁻¹ ν`` (G, k). Returns ``(diag D, U,
    e)``: then ``B S⁻¹ ν = U D⁻¹ e``, ``B S⁻¹ B' = U D⁻¹ U'``, ``log |det S| = Σ log |d|``,
    ``ν' S⁻¹ ν = Σ e²/d``. No square root: a pivot that rounding leaves a hair below zero (a heading
    innovation free within 1 rad, its variance the difference of two equal ones) is taken as it is,
    as an LU solve takes it; a zero pivot (a diverging hypothesis) gives inf or NaN in its rows,
    never an exception: call under ``np.errstate(all="ignore")``."""
    k = S.shape[1]
    Lo = np.zeros_like(S)  # Lo[:, i, j] = L_ij, i > j
    d = np.empty(S.shape[:2])
    for j in range(k):
        ld = Lo[:, j, :j] * d[:, :j]
        d[:, j] = S[:, j, j] - np.einsum("gk,gk->g", ld, Lo[:, j, :j]) if j else S[:, 0, 0]
        for i in range(j + 1, k):
            t = S[:, i, j] - np.einsum("gk,gk->g", Lo[:, i, :j], ld) if j else S[:, i, 0]
            Lo[:, i, j] = t / d[:, j]
    U = np.empty_like(B)
    e = np.empty_like(nu)
    U[:, :, 0], e[:, 0] = B[:, :, 0], nu[:, 0]
    for i in range(1, k):  # forward substitution L u = b, for the rows of B and for ν at once
        U[:, :, i] = B[:, :, i] - np.einsum("gnk,gk->gn", U[:, :, :i], Lo[:, i, :i])
        e[:, i] = nu[:, i] - np.einsum("gk,gk->g", e[:, :i], Lo[:, i, :i])
    return d, U, e


class _Filter:
    """The Kalman filter over blocks: state ``[δp, δv, ψ, f_b, g_b, r_b, ψ_up(0), m_f, m_g]``
    (SI, tangent frame but the corrections, the lever arm and the wander states, body axes; a
    filter of still hypotheses alone holds the initial horizontal tilt ``ψ_h(0)`` in the lever
    arm's first two slots, one of both motions after ``m_g``) and its covariance, for ``G``
    hypotheses at once (``rw``: rows of :func:`walk_grid` with the motion column, or ``[q_accel,
    q_gyro]`` for walks alone), each with its log-likelihood.
    Each block observes the navigated position, the heading change and the horizontal tilt
    change: a swaying hypothesis takes the tilt change as the sway (white, :data:`SWAY_SIGMA`
    about the error's), its position carried by the lever arm; a still one (the motion column 1)
    takes it as the attitude error's own change (the gyro means, to the increments' rounding) and
    has no lever arm. Per group the wander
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
        self.rw = _hypotheses(cfg.floor_hypothesis() if rw is None else rw)
        G = self.rw.shape[0]
        self.still = self.rw[:, MOTION_COL] == 1.0
        # the position's model error per block: the lever arm turned by the tilt error, none when still
        self.pos_var = np.where(self.still, cfg.still_position_sigma_m, cfg.position_sigma_m) ** 2
        self.swaying = bool((~self.still).any())  # the lever arm's states are in use
        both = self.swaying and bool(self.still.any())
        N = self.N = _N_BOTH if both else _N
        self.t0 = _T0_BOTH if both else _T0_STILL  # where ψ_h(0) is (none in a swaying filter)
        P = np.zeros((N, N))
        P[_V, _V] = np.eye(3) * cfg.velocity_sigma_m_s**2
        P[_PSI, _PSI] = np.diag([cfg.tilt_sigma_rad**2, cfg.tilt_sigma_rad**2, heading**2])
        f0, P[_F, _F] = cfg.accel_prior_state()
        g0, P[_G, _G] = cfg.gyro_prior_state()
        P[_R, _R] = np.eye(3) * cfg.lever_sigma_m**2
        P[_C, _C] = P[8, 8] = P[8, _C] = P[_C, 8] = heading**2  # ψ_up(0) is the initial heading error
        if self.still.any():
            if not both:
                P[_R, _R] = 0.0  # a still launcher carries no lever arm: its slots hold ψ_h(0)
            t0 = self.t0
            P[t0, t0] = P[6:8, t0] = P[t0, 6:8] = np.eye(2) * cfg.tilt_sigma_rad**2  # ψ_h(0) the initial tilt
        self.x = np.zeros((G, N))
        self.x[:, _F] = f0
        self.x[:, _G] = g0
        self.P = np.broadcast_to(P, (G, N, N)).copy()
        if both:  # a still launcher carries no lever arm
            self.P[np.ix_(self.still, np.r_[_R], np.r_[_R])] = 0.0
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
        self._phi_t = np.zeros((0, N, N))
        F = np.zeros((N, N))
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
        ramp = RAMP_HORIZONTAL_SIGMA_STILL if h[MOTION_COL] == 1.0 else RAMP_HORIZONTAL_SIGMA
        across = {MODE_RAMP: ramp, MODE_THERMAL: THERMAL_HORIZONTAL_SIGMA}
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
        Qc = np.zeros((self.N, self.N))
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
        A = np.zeros((G, 12, self.N))
        A[:, np.arange(12), np.r_[6:18]] = 1.0
        if not self.swaying:
            A[:, 9:12] = 0.0  # no lever arm (its slots hold ψ_h(0))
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
        ramp = np.where(h[:, MOTION_COL] == 1.0, RAMP_HORIZONTAL_SIGMA_STILL, RAMP_HORIZONTAL_SIGMA)
        vf = vf + np.where(h[:, 2] == MODE_RAMP, (ramp * T) ** 2, 0.0)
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

        N = self.N

        def van_loan(F: NDArray[np.float64], Qc: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
            M = np.zeros((2 * N, 2 * N))
            M[:N, :N] = -F * h
            M[:N, N:] = Qc * h
            M[N:, N:] = F.T * h
            E = expm(M)
            Phi = E[N:, N:].T
            Qi = Phi @ E[:N, N:]
            return Phi, 0.5 * (Qi + Qi.T)

        units = []
        for i in range(3):
            U = np.zeros((N, N))
            U[3 + i, 3 + i] = 1.0
            units.append(U)
        for i in range(3):
            U = np.zeros((N, N))
            U[_PSI, _PSI] = np.outer(self.C0[:, i], self.C0[:, i])
            units.append(U)
        G = self.rw.shape[0]
        Phi = np.empty((G, N, N))
        Qk = np.empty((G, 7, N, N))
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
            Q = np.zeros((N, N))
            for i, B in enumerate(blocks):
                c = float(np.max(np.abs(Qc[B, B])))
                if c == 0.0:
                    continue
                U = np.zeros((N, N))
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
        # H = [[I at δp, L at r_b], [-1 at ψ_up, +1 at ψ_up(0)], [-1 at ψ_h, +1 at ψ_h(0)]], used
        # through its structure; the tilt change -(ψ_h(t) - ψ_h(0)) read from L as the heading's is.
        # A filter of swaying hypotheses alone leaves the tilt rows out: they would weigh every
        # hypothesis alike and move no estimate (SWAY_SIGMA), so only a grid with a still one needs them
        k = 6 if self.still.any() else 4
        t0 = self.t0
        PHt = np.empty((P.shape[0], self.N, k))
        PHt[:, :, :3] = P[:, :, _P] + P[:, :, _R] @ L.T if self.swaying else P[:, :, _P]
        PHt[:, :, 3] = P[:, :, _C] - P[:, :, 8]
        if k == 6:
            PHt[:, :, 4:] = P[:, :, t0] - P[:, :, 6:8]
        S = np.empty((P.shape[0], k, k))
        S[:, :3] = PHt[:, _P] + L @ PHt[:, _R] if self.swaying else PHt[:, _P]
        S[:, 3] = PHt[:, _C] - PHt[:, 8]
        nu = np.empty((P.shape[0], k))
        nu[:, :3] = y - x[:, _P] - x[:, _R] @ L.T if self.swaying else y - x[:, _P]
        nu[:, 3] = z + x[:, 8] - x[:, _C]
        if k == 6:
            M = L @ self.C0.T
            S[:, 4:] = PHt[:, t0] - PHt[:, 6:8]
            nu[:, 4:] = 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0]]) + x[:, 6:8] - x[:, t0]
        S = 0.5 * (S + np.swapaxes(S, 1, 2))
        S[:, np.arange(3), np.arange(3)] += self.pos_var[:, None]
        S[:, 3, 3] += heading_noise**2
        if k == 6:
            S[:, 4:, 4:] += np.where(self.still, heading_noise**2, SWAY_SIGMA**2)[:, None, None] * np.eye(2)
        with np.errstate(all="ignore"):  # a diverging hypothesis is dropped below, not warned about
            # one factorisation S = L D L' per hypothesis serves the gain, the likelihood's
            # determinant and its quadratic form (:func:`_ldl_solve`): K ν = U D⁻¹ e and
            # K H P = K S K' = U D⁻¹ U' (the Joseph form with the optimal gain is P - U D⁻¹ U')
            dS, U, e = _ldl_solve(S, PHt, nu)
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
            # a position innovation's variance is at least pos_var in exact arithmetic: one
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
