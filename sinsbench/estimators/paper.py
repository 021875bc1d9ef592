"""The paper's estimator (``--estimator paper``): three chained stages, each fitting the velocity- and
angle-error histories of a strapdown navigation over the stage (the horizontal velocity against
``[t, t²/2]``, so the tilt–gyro coupling is separated), its corrections chained into the next
stage's compensation; the method and the choices where the paper is ambiguous are in
docs/method.md §4, each pinned by a test."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GYRO_DRIFT_PRIOR
from sinsbench.core.coefficients import Corrections
from sinsbench.core.fitting import Fit, fit_random_walk
from sinsbench.core.navigation import navigate
from sinsbench.core.observability import DEFAULT_TOLERANCE_RAD, still_pose
from sinsbench.estimators.base import Estimate, Raw, StageFeedBase, StageFit, StageResult, Temps

CHUNK_SAMPLES = 2**16
"""Samples a stage is navigated in at a time (:class:`_StageHistories`): a 60 s stage at 1000 Hz is
one piece; a longer one costs memory of a piece (~50 MB while it is navigated), not of the stage."""


@dataclass(frozen=True)
class PaperConfig:
    """Parameters of the paper's estimator beyond the countdown's shape (:class:`~sinsbench.core.countdown.Countdown`).

    Attributes:
        observable_tolerance_rad: a body axis counts as observable within this angle (rad) (the
            per-axis flags; what is written is the projection onto the observable directions).
        gyro_drift_sigma: prior 1σ of the east gyro drift for the gyrocompass azimuth sigma,
            rad/s (:data:`sinsbench.core.alignment.GYRO_DRIFT_PRIOR`).
    """

    observable_tolerance_rad: float = DEFAULT_TOLERANCE_RAD
    gyro_drift_sigma: float = GYRO_DRIFT_PRIOR


def _rotate_sigma(C_bt: NDArray[np.float64], sigma_t: NDArray[np.float64]) -> NDArray[np.float64]:
    """1σ in body axes of a tangent-frame vector with independent components of 1σ ``sigma_t``."""
    return np.sqrt((C_bt.T**2) @ (sigma_t**2))


class _StageHistories:
    """The velocity error (m/s) and the angle error (rad), tangent frame, at a stage's marks, its
    samples navigated as they come :data:`CHUNK_SAMPLES` at a time from the stage start (each
    piece from where the last ended: attitude, velocity, angle), only the samples of the piece
    under way kept (raw, at most a piece's): the marks of a stage of any length, at the memory
    of a piece. Navigation at an epoch does not depend on the samples after it, so the marks so
    far (:meth:`upto`) are those of the stage navigated up to them, to the last bit."""

    def __init__(self, est: PaperEstimator, n: int, idx: NDArray[np.int64]) -> None:
        assert est.alignment is not None
        self.est, self.n, self.idx = est, n, idx
        self.C_bt = est.alignment.C_bt
        self.w_ie_t = est.site.w_ie_t(est.alignment.azimuth_rad)
        self.tv, self.ta = np.empty((idx.size, 3)), np.empty((idx.size, 3))
        self.tv[0], self.ta[0] = 0.0, 0.0
        self.a = 0  # the piece under way starts here (samples from the stage start)
        self.C_k, self.v_k, self.angle_k = self.C_bt, None, np.zeros(3)
        size = min(CHUNK_SAMPLES, max(n, 1))
        self.dv, self.dth = np.empty((size, 3)), np.empty((size, 3))
        self.fill = 0  # samples of the piece under way held

    def feed(self, dv_raw: Raw, dth_raw: Raw) -> None:
        """The next raw samples (m/s, rad); a piece navigated once whole."""
        k0 = 0
        while k0 < dv_raw.shape[0]:
            size = min(CHUNK_SAMPLES, self.n - self.a)
            k = min(dv_raw.shape[0] - k0, size - self.fill)
            self.dv[self.fill : self.fill + k], self.dth[self.fill : self.fill + k] = (
                dv_raw[k0 : k0 + k],
                dth_raw[k0 : k0 + k],
            )
            self.fill += k
            k0 += k
            if self.fill == size:
                self._navigate(size, keep=True)

    def _navigate(self, m: int, keep: bool) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Navigate the piece under way's first ``m`` samples from its start; store the marks in
        it; ``keep``: the piece is whole, the next one starts at its end."""
        est = self.est
        a, b = self.a, self.a + m
        DV, DTH = est._compensated(self.dv[:m], self.dth[:m])
        nav = navigate(DV, DTH, est.dt, self.C_k, self.w_ie_t, est.site.g, self.v_k)
        angle = np.cumsum(np.vstack([self.angle_k[None], DTH @ self.C_bt.T - self.w_ie_t * est.dt]), axis=0)
        at = (self.idx >= a) & (self.idx <= b)
        tv, ta = nav.v_t[self.idx[at] - a], angle[self.idx[at] - a]
        if keep:
            self.tv[at], self.ta[at] = tv, ta
            self.C_k, self.v_k, self.angle_k = nav.C_bt[-1], nav.v_t[-1], angle[-1]
            self.a, self.fill = b, 0
        return tv, ta

    def upto(self, marks: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The histories at the first ``marks + 1`` epochs (the stage start and ``marks`` marks),
        each (marks + 1, 3); the samples up to the last of them fed."""
        end = int(self.idx[marks])
        tv, ta = self.tv[: marks + 1].copy(), self.ta[: marks + 1].copy()
        if end > self.a:  # marks in the piece under way: navigate it up to the last of them
            at = self.idx[: marks + 1] >= self.a
            tv[at], ta[at] = self._navigate(end - self.a, keep=False)
        return tv, ta


class PaperEstimator(StageFeedBase):
    """The chained-stage estimator, fed one window at a time (no I/O): an
    :class:`~sinsbench.estimators.base.Estimator`.

    Use: :meth:`align` on the alignment window, then each stage fed as it comes
    (:meth:`feed_stage`, :meth:`preview_stage`, :meth:`end_stage`) or whole (:meth:`run_stage`),
    then :meth:`result`. Raw increments are counts × LSB in m/s and rad, shape (n, 3).
    """

    name = "paper"
    config_type = PaperConfig
    config: PaperConfig

    def _start(self) -> None:
        self.cumulative = self.initial
        self._histories: _StageHistories | None = None  # the stage under way

    @property
    def gyro_drift_prior(self) -> float:
        return self.config.gyro_drift_sigma

    def _compensation(self) -> Corrections:
        """The chained corrections so far (the initial ones before the first stage)."""
        return self.cumulative

    def _begin_stage(self) -> None:
        if self.alignment is None:
            raise RuntimeError("align() must run before the stages")
        per_mark, marks = self.countdown.samples(self.dt)
        self._histories = _StageHistories(self, per_mark * marks, np.arange(marks + 1) * per_mark)

    def _feed(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps) -> None:
        self._stage_histories().feed(dv_raw, dth_raw)

    def _stage_histories(self) -> _StageHistories:
        assert self._histories is not None, "a stage is under way"
        return self._histories

    def _dropped(self) -> None:
        self._histories = None

    def _preview(self) -> StageResult | None:
        """The running estimate of the stage under way from its whole marks so far (None before
        two marks); nothing is chained."""
        per_mark, marks = self.countdown.samples(self.dt)
        done = min(self._stage_n // per_mark, marks)
        if done < 2:
            return None
        return self._fit(*self._stage_histories().upto(done), per_mark)

    def _end(self) -> StageResult:
        """The stage's fit over all its marks; its corrections chained into the cumulative set."""
        per_mark, marks = self.countdown.samples(self.dt)
        result = self._fit(*self._stage_histories().upto(marks), per_mark)
        self.cumulative = result.cumulative
        return result

    def _fit(self, tv: NDArray[np.float64], ta: NDArray[np.float64], per_mark: int) -> StageResult:
        """The stage's fits from its histories at the marks (``tv`` m/s, ``ta`` rad, (marks + 1, 3)),
        ``per_mark`` samples apart."""
        assert self.alignment is not None
        C = self.alignment.C_bt
        t_marks = np.asarray(np.arange(tv.shape[0]) * per_mark * self.dt, dtype=np.float64)  # the epochs × dt

        g = self.site.g
        fits: dict[str, Fit] = {}
        for i in (0, 1):
            fits[f"f{i + 1}"] = fit_random_walk(t_marks, tv[:, i], quadratic=True, solver="svd")
        fits["f3"] = fit_random_walk(t_marks, tv[:, 2], quadratic=False, solver="ols")
        for i in range(3):
            fits[f"g{i + 1}"] = fit_random_walk(t_marks, ta[:, i], quadratic=False, solver="ols")

        f_t = -np.array([fits[f"f{i}"].coef[0] for i in (1, 2, 3)])
        f_t_sigma = np.array([fits[f"f{i}"].sigma[0] for i in (1, 2, 3)])
        g_t = -np.array([fits[f"g{i}"].coef[0] for i in (1, 2, 3)])
        g_t_sigma = np.array([fits[f"g{i}"].sigma[0] for i in (1, 2, 3)])
        # v1'' = -g * g_t2, v2'' = +g * g_t1 (attitude error psi = g_t * t): the implied gyro residual.
        c1, c2 = fits["f1"].coef[1], fits["f2"].coef[1]
        coupling = np.array([c2 / g, -c1 / g])
        coupling_sigma = np.array([fits["f2"].sigma[1], fits["f1"].sigma[1]]) / g

        step = Corrections(C.T @ f_t, C.T @ g_t)
        fit = StageFit(
            t_marks=t_marks,
            tv=tv,
            ta=ta,
            f_t=f_t,
            f_t_sigma=f_t_sigma,
            g_t=g_t,
            g_t_sigma=g_t_sigma,
            coupling_g_t=coupling,
            coupling_sigma_t=coupling_sigma,
            fits=fits,
        )
        return StageResult(
            index=len(self.stages) + 1,
            cumulative=self.cumulative + step,
            f_sigma_b=_rotate_sigma(C, f_t_sigma),
            g_sigma_b=_rotate_sigma(C, g_t_sigma),
            fit=fit,
        )

    def result(self) -> Estimate:
        """The answer: the last stage's cumulative corrections with that stage's sigmas."""
        if self.alignment is None or not self.stages:
            raise RuntimeError("no stage has run")
        last = self.stages[-1]
        obs = still_pose(
            self.alignment.C_bt,
            self.alignment.azimuth_rad,
            self.alignment.method == "gyrocompass",
            self.config.observable_tolerance_rad,
        )
        assert last.fit is not None  # this estimator's stages always carry their fits
        dof = min(f.dof for name, f in last.fit.fits.items() if name in ("f3", "g1", "g2", "g3"))
        return Estimate(
            last.cumulative, last.f_sigma_b, last.g_sigma_b, obs, self.alignment, list(self.stages), noise_dof=dof
        )


estimate_paper = PaperEstimator.on_record
"""The paper's pre-launch estimate over a whole still record (:meth:`EstimatorBase.on_record`:
the alignment window, ``align_seconds`` s, then the stages of ``countdown``, default 3 × 60 s)."""
