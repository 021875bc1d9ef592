"""The paper's estimator (method.md §4): three chained stages of velocity- and angle-error fits.

Choices where the paper is ambiguous, each fixed by the physics and pinned by a test:

* **Rows of ``tv``.** Eq. 7's index ranges are off by one. ``tv`` has ``stage/mark + 1`` rows
  (11 for 60 s / 6 s): row 0 is the zero initial condition, then one row per mark; all are used.
* **Input of the fit.** The paper fits against ``G × T`` and then divides by 6 and multiplies by
  ``dt``. Those are unit conversions: here the velocity error is fitted against time in seconds,
  so the slope is directly in m/s² (our biases are per second, method.md §2). Same estimate.
* **Sign.** A slope ``a_t`` of the velocity error means the compensated increments carry
  ``a_t dt`` too much, so the correction that cancels it is ``f_t = -a_t``, rotated into the
  body as ``f_b = C_bt' f_t``. Likewise ``g_t = -`` (slope of the angle error).
* **Horizontal axes.** After levelling, a horizontal velocity error grows from two causes: an
  accelerometer residual (``∝ t``, not observable in one pose, see :mod:`.observability`) and a
  horizontal gyro residual tilting the frame (``g · eps · t²/2``, method.md §6). The horizontal
  axes are fitted against ``[t, t²/2]`` by SVD least squares so the coupling is separated, not
  read as an accelerometer bias, and the implied tilt rate is reported (``coupling_g_t``).
* **Vertical axis.** Ordinary least squares on ``[t]`` (normal equations, eq. 3/7).
* **Gyros.** The angle error in the tangent frame (``C_bt DTH - w_ie_t dt``, accumulated; the
  block does not turn, so ``C_bt`` is the aligned one) is compared with the Earth rate on every
  axis alike: one-parameter ordinary least squares per axis. In the body frame this is exactly the
  method.md form ``DTH - C_bt' w_ie_t dt``.
* **Stage navigation.** Each stage starts from ``v = 0`` and the aligned ``C_bt`` and runs the
  strapdown of :mod:`.navigation` (attitude propagated, so gyro residuals tilt the frame as they do
  in flight; Coriolis ``2 w_ie × v``).
* **Chaining.** Stage n compensates with the lab set plus the cumulative corrections of stages
  1..n-1 and estimates what is left; stage 3's cumulative set is the answer. Its noise is stage
  3's alone, so the reported sigma is stage 3's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GYRO_DRIFT_PRIOR, Alignment, align
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.error_model import compensate
from sinsbench.core.fitting import Fit, fit_random_walk
from sinsbench.core.navigation import navigate
from sinsbench.core.observability import DEFAULT_TOLERANCE_RAD, Observability, still_pose
from sinsbench.core.site import Site


@dataclass(frozen=True)
class PaperConfig:
    """Parameters of the paper's estimator.

    Attributes:
        stages: number of chained stages (3).
        stage_seconds: length of a stage, s (60).
        mark_seconds: interval between stored velocities, s (6).
        observable_tolerance_rad: a body axis counts as observable within this angle (rad) (the
            per-axis flags; what is written is the projection onto the observable directions).
        gyro_drift_sigma: prior 1σ of the east gyro drift for the gyrocompass azimuth sigma,
            rad/s (:data:`sinsbench.core.alignment.GYRO_DRIFT_PRIOR`).
    """

    stages: int = 3
    stage_seconds: float = 60.0
    mark_seconds: float = 6.0
    observable_tolerance_rad: float = DEFAULT_TOLERANCE_RAD
    gyro_drift_sigma: float = GYRO_DRIFT_PRIOR

    def __post_init__(self) -> None:
        if self.stages < 1:
            raise ValueError(f"stages must be at least 1, got {self.stages}")
        if self.mark_seconds <= 0 or self.stage_seconds < 2 * self.mark_seconds:
            raise ValueError(f"a stage of {self.stage_seconds} s needs at least two marks of {self.mark_seconds} s")

    def samples(self, dt: float) -> tuple[int, int]:
        """(samples per mark, marks per stage) at sample time ``dt`` (s)."""
        per_mark = round(self.mark_seconds / dt)
        return per_mark, round(self.stage_seconds / self.mark_seconds)


@dataclass(frozen=True)
class StageResult:
    """One stage.

    Attributes:
        index: 1-based stage number.
        t_marks: mark times from the stage start, s, shape (m,).
        tv: velocity error at the marks, tangent frame, m/s, shape (m, 3) (11 × 3 by default).
        ta: angle error at the marks, tangent frame, rad, shape (m, 3).
        f_t, f_t_sigma: this stage's accelerometer correction (increment), tangent frame, m/s².
        g_t, g_t_sigma: this stage's gyro correction (increment), tangent frame, rad/s.
        coupling_g_t, coupling_sigma_t: horizontal gyro residual (tangent axes 1, 2) implied by the
            ``t²/2`` terms of the horizontal velocity fits, rad/s: the tilt–gyro coupling.
        cumulative: corrections after this stage (body), m/s² and rad/s.
        f_sigma_b, g_sigma_b: 1σ of this stage's estimate in body axes.
        fits: the six fits by name (``f1 f2 f3 g1 g2 g3``), each with its singular values.
    """

    index: int
    t_marks: NDArray[np.float64]
    tv: NDArray[np.float64]
    ta: NDArray[np.float64]
    f_t: NDArray[np.float64]
    f_t_sigma: NDArray[np.float64]
    g_t: NDArray[np.float64]
    g_t_sigma: NDArray[np.float64]
    coupling_g_t: NDArray[np.float64]
    coupling_sigma_t: NDArray[np.float64]
    cumulative: Corrections
    f_sigma_b: NDArray[np.float64]
    g_sigma_b: NDArray[np.float64]
    fits: dict[str, Fit] = field(repr=False)

    @property
    def singular_values(self) -> dict[str, NDArray[np.float64]]:
        """Singular values of each fit's design matrix, by fit name."""
        return {k: f.singular_values for k, f in self.fits.items()}


@dataclass(frozen=True)
class Estimate:
    """An estimator's answer.

    Attributes:
        corrections: the estimated ``f_b`` (m/s²) and ``g_b`` (rad/s), as the fits returned them.
        f_sigma_b, g_sigma_b: their 1σ, body axes, m/s² and rad/s.
        observability: what the pose can see; see :meth:`observable_corrections`.
        alignment: the coarse alignment the estimate rests on.
        stages: per-stage results (the paper's estimator; the batch estimator's running snapshots).
        estimator: name of the estimator.
        covariance: the full covariance of [f_b, g_b] (6 × 6, SI) where the estimator has one.
        noise_dof: degrees of freedom of the noise measurement the sigmas rest on (None: not
            stated); below :data:`~sinsbench.core.fitting.MIN_NOISE_DOF` the sigmas are not trusted.
    """

    corrections: Corrections
    f_sigma_b: NDArray[np.float64]
    g_sigma_b: NDArray[np.float64]
    observability: Observability
    alignment: Alignment
    stages: list[StageResult]
    estimator: str = "paper"
    covariance: NDArray[np.float64] | None = None
    noise_dof: int | None = None

    @property
    def f_observable_b(self) -> NDArray[np.bool_]:
        return self.observability.f_observable_b

    @property
    def g_observable_b(self) -> NDArray[np.bool_]:
        return self.observability.g_observable_b

    def observable_corrections(self) -> Corrections:
        """``P_b · value`` for each triad: the corrections projected onto the directions the pose
        observes (body axes), whatever the attitude — what the data supports (method.md §6),
        nothing where it supports nothing."""
        obs = self.observability
        return Corrections(obs.projector_b("f") @ self.corrections.f_b, obs.projector_b("g") @ self.corrections.g_b)

    def along_observable(self, which: str) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(D_b, values, sigmas)`` for ``which`` (``"f"``/``"g"``): the observable body directions
        (rows), the estimate's component along each and its 1σ (NaN where the noise is unknown), SI."""
        D = self.observability.directions_b(which)
        x = self.corrections.f_b if which == "f" else self.corrections.g_b
        var = np.einsum("ij,jk,ik->i", D, self.covariance_b(which), D)
        sig = np.sqrt(np.where(np.isfinite(var), np.maximum(var, 0.0), np.nan))
        return D, D @ np.asarray(x, dtype=float), sig

    def covariance_b(self, which: str) -> NDArray[np.float64]:
        """Covariance (3 × 3, body axes, SI²) of ``f_b`` (``"f"``) or ``g_b`` (``"g"``): the
        estimator's own where it has one; else from the last stage's independent tangent-frame
        sigmas (the paper's fits are per tangent axis); else the per-axis sigmas."""
        k = 0 if which == "f" else 3
        if self.covariance is not None:
            return np.asarray(self.covariance)[k : k + 3, k : k + 3]
        if self.stages and np.size(self.stages[-1].f_t_sigma) == 3:
            s_t = self.stages[-1].f_t_sigma if which == "f" else self.stages[-1].g_t_sigma
            C = self.alignment.C_bt
            return C.T @ np.diag(np.square(s_t)) @ C
        s_b = self.f_sigma_b if which == "f" else self.g_sigma_b
        return np.diag(np.square(s_b))


def _rotate_sigma(C_bt: NDArray[np.float64], sigma_t: NDArray[np.float64]) -> NDArray[np.float64]:
    """1σ in body axes of a tangent-frame vector with independent components of 1σ ``sigma_t``."""
    return np.sqrt((C_bt.T**2) @ (sigma_t**2))


class PaperEstimator:
    """The chained-stage estimator, fed one window at a time (no I/O).

    Use: :meth:`align` on the alignment window, then :meth:`run_stage` once per stage, then
    :meth:`result`. Raw increments are counts × LSB in m/s and rad, shape (n, 3).
    """

    name = "paper"

    def __init__(
        self,
        lab: CoefficientSet,
        site: Site,
        dt: float,
        config: PaperConfig | None = None,
        initial: Corrections | None = None,
    ) -> None:
        self.lab = lab
        self.site = site
        self.dt = float(dt)
        self.config = config or PaperConfig()
        self.cumulative = initial or Corrections()
        self.alignment: Alignment | None = None
        self.stages: list[StageResult] = []

    def stage_samples(self) -> int:
        """Samples in one stage at this sample time."""
        per_mark, marks = self.config.samples(self.dt)
        return per_mark * marks

    def align(self, dv_raw: NDArray[np.float64], dth_raw: NDArray[np.float64]) -> Alignment:
        """Coarse alignment on a still window compensated with the lab set (+ initial corrections)."""
        DV, DTH = compensate(dv_raw, dth_raw, self.dt, self.lab, self.cumulative)
        self.alignment = align(DV, DTH, self.dt, self.site, self.config.gyro_drift_sigma)
        return self.alignment

    def run_stage(self, dv_raw: NDArray[np.float64], dth_raw: NDArray[np.float64]) -> StageResult:
        """Estimate one stage from its raw window (at least one stage long; extra samples ignored)
        and chain its corrections into the cumulative set."""
        per_mark, marks = self.config.samples(self.dt)
        n = per_mark * marks
        if dv_raw.shape[0] < n or dth_raw.shape[0] < n:
            raise ValueError(f"a stage needs {n} samples, got {min(dv_raw.shape[0], dth_raw.shape[0])}")
        result = self._fit(dv_raw[:n], dth_raw[:n], marks)
        self.cumulative = result.cumulative
        self.stages.append(result)
        return result

    def preview(self, dv_raw: NDArray[np.float64], dth_raw: NDArray[np.float64]) -> StageResult | None:
        """The running estimate of a stage still under way, from its whole marks so far (None before
        two marks); nothing is chained."""
        per_mark, marks = self.config.samples(self.dt)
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
        g = self.site.g
        DV, DTH = compensate(dv_raw[:n], dth_raw[:n], dt, self.lab, self.cumulative)
        nav = navigate(DV, DTH, dt, C, w_ie_t, g)
        idx = np.arange(marks + 1) * per_mark
        t_marks = nav.t[idx]
        tv = nav.v_t[idx]
        angle_t = np.zeros((n + 1, 3))
        angle_t[1:] = np.cumsum(DTH @ C.T - w_ie_t * dt, axis=0)
        ta = angle_t[idx]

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
        return StageResult(
            index=len(self.stages) + 1,
            t_marks=t_marks,
            tv=tv,
            ta=ta,
            f_t=f_t,
            f_t_sigma=f_t_sigma,
            g_t=g_t,
            g_t_sigma=g_t_sigma,
            coupling_g_t=coupling,
            coupling_sigma_t=coupling_sigma,
            cumulative=self.cumulative + step,
            f_sigma_b=_rotate_sigma(C, f_t_sigma),
            g_sigma_b=_rotate_sigma(C, g_t_sigma),
            fits=fits,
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
        dof = min(f.dof for name, f in last.fits.items() if name in ("f3", "g1", "g2", "g3"))
        return Estimate(
            last.cumulative, last.f_sigma_b, last.g_sigma_b, obs, self.alignment, list(self.stages), noise_dof=dof
        )


def estimate_paper(
    dv_raw: NDArray[np.float64],
    dth_raw: NDArray[np.float64],
    dt: float,
    lab: CoefficientSet,
    site: Site,
    align_seconds: float = 60.0,
    config: PaperConfig | None = None,
) -> Estimate:
    """Run the whole pre-launch estimate on a still record: alignment window, then the stages.

    Args:
        dv_raw, dth_raw: raw increments (counts × LSB), m/s and rad, shape (n, 3).
        dt: sample time, s.
        lab: the coefficient set stored in the block.
        site: the launch site.
        align_seconds: length of the alignment window at the start of the record, s.
        config: stage parameters.
    """
    return run_on_record(PaperEstimator(lab, site, dt, config), dv_raw, dth_raw, align_seconds)


def run_on_record(
    est: Any, dv_raw: NDArray[np.float64], dth_raw: NDArray[np.float64], align_seconds: float
) -> Estimate:
    """Feed a still record to an estimator (this module's or the batch one): the alignment window
    at its start, then one stage after another; its result."""
    n_align = round(align_seconds / est.dt)
    n_stage = est.stage_samples()
    need = n_align + est.config.stages * n_stage
    if dv_raw.shape[0] < need:
        raise ValueError(
            f"the record holds {dv_raw.shape[0]} samples; alignment and {est.config.stages} stages need {need}"
        )
    est.align(dv_raw[:n_align], dth_raw[:n_align])
    for k in range(est.config.stages):
        s = slice(n_align + k * n_stage, n_align + (k + 1) * n_stage)
        est.run_stage(dv_raw[s], dth_raw[s])
    return est.result()
