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
from sinsbench.estimators.base import Estimate, EstimatorBase, Raw, StageFit, StageResult, Temps

CHUNK_SAMPLES = 2**16
"""Samples a stage is navigated in at a time (:meth:`PaperEstimator._histories`): a 60 s stage at
1000 Hz is one piece; a longer one costs memory of a piece (~50 MB), not of the stage."""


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


class PaperEstimator(EstimatorBase):
    """The chained-stage estimator, fed one window at a time (no I/O): an
    :class:`~sinsbench.estimators.base.Estimator`.

    Use: :meth:`align` on the alignment window, then :meth:`run_stage` once per stage, then
    :meth:`result`. Raw increments are counts × LSB in m/s and rad, shape (n, 3).
    """

    name = "paper"
    config_type = PaperConfig
    config: PaperConfig

    def _start(self) -> None:
        self.cumulative = self.initial

    @property
    def gyro_drift_prior(self) -> float:
        return self.config.gyro_drift_sigma

    def _compensation(self) -> Corrections:
        """The chained corrections so far (the initial ones before the first stage)."""
        return self.cumulative

    def run_stage(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult:
        """Estimate one stage from its raw window (at least one stage long; extra samples ignored)
        and chain its corrections into the cumulative set."""
        per_mark, marks = self.countdown.samples(self.dt)
        n = per_mark * marks
        if dv_raw.shape[0] < n or dth_raw.shape[0] < n:
            raise ValueError(f"a stage needs {n} samples, got {min(dv_raw.shape[0], dth_raw.shape[0])}")
        result = self._fit(dv_raw[:n], dth_raw[:n], marks)
        self.cumulative = result.cumulative
        self.stages.append(result)
        return result

    def preview(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult | None:
        """The running estimate of a stage still under way, from its whole marks so far (None before
        two marks); nothing is chained."""
        per_mark, marks = self.countdown.samples(self.dt)
        done = min(dv_raw.shape[0] // per_mark, marks)
        if done < 2:
            return None
        return self._fit(dv_raw[: done * per_mark], dth_raw[: done * per_mark], done)

    def _fit(self, dv_raw: NDArray[np.float64], dth_raw: NDArray[np.float64], marks: int) -> StageResult:
        if self.alignment is None:
            raise RuntimeError("align() must run before the stages")
        per_mark = dv_raw.shape[0] // marks
        n = per_mark * marks
        dt = self.dt
        C = self.alignment.C_bt
        w_ie_t = self.site.w_ie_t(self.alignment.azimuth_rad)
        idx = np.arange(marks + 1) * per_mark
        t_marks = idx * dt
        tv, ta = self._histories(dv_raw[:n], dth_raw[:n], C, w_ie_t, idx)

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

    def _histories(
        self,
        dv_raw: NDArray[np.float64],
        dth_raw: NDArray[np.float64],
        C_bt: NDArray[np.float64],
        w_ie_t: NDArray[np.float64],
        idx: NDArray[np.int64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The velocity error (m/s) and the angle error (rad) in the tangent frame at the epochs
        ``idx`` of a stage navigated from ``C_bt`` at rest, each (len(idx), 3). The stage is
        compensated and navigated :data:`CHUNK_SAMPLES` at a time, each piece from where the last
        ended (attitude, velocity, angle), so the memory is that of a piece however long the
        stage; a stage of one piece is navigated whole."""
        n = dv_raw.shape[0]
        dt, g = self.dt, self.site.g
        tv, ta = np.empty((idx.size, 3)), np.empty((idx.size, 3))
        C_k, v_k, angle_k = C_bt, None, np.zeros(3)
        for a in range(0, max(n, 1), CHUNK_SAMPLES):
            b = min(a + CHUNK_SAMPLES, n)
            DV, DTH = self._compensated(dv_raw[a:b], dth_raw[a:b])
            nav = navigate(DV, DTH, dt, C_k, w_ie_t, g, v_k)
            angle = np.cumsum(np.vstack([angle_k[None], DTH @ C_bt.T - w_ie_t * dt]), axis=0)  # epochs a..b
            at = (idx >= a) & (idx <= b)
            tv[at], ta[at] = nav.v_t[idx[at] - a], angle[idx[at] - a]
            C_k, v_k, angle_k = nav.C_bt[-1], nav.v_t[-1], angle[-1]
        return tv, ta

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
