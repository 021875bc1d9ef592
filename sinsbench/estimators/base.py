"""What every estimator is, shares and gives (docs/method.md §4): the :class:`Estimator` interface the
session, the replay and :func:`run_on_record` call (fed one window of raw increments at a time:
:meth:`~Estimator.align`, :meth:`~Estimator.next_dwell` before a new pose, each stage either fed
piece by piece as it comes, :meth:`~Estimator.feed_stage`, :meth:`~Estimator.preview_stage`,
:meth:`~Estimator.end_stage`, or whole, :meth:`~Estimator.run_stage`, then
:meth:`~Estimator.result`; no I/O), the parts the estimators share (:class:`EstimatorBase`, and
:class:`StageFeedBase` for one that keeps what a stage's pieces give instead of the pieces), the
per-stage :class:`StageResult` and the answer, :class:`Estimate`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import Alignment, GyroPrior, align
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.countdown import Countdown
from sinsbench.core.error_model import compensate
from sinsbench.core.fitting import Fit
from sinsbench.core.observability import Observability
from sinsbench.core.plan import Dwell, single_pose_only
from sinsbench.core.site import Site

if TYPE_CHECKING:
    from sinsbench.estimators.dwells.ties import MeasuredTurn

Raw = NDArray[np.float64]
"""Raw increments of one triad, counts × LSB (m/s or rad), shape (n, 3), the lab set not applied."""
Temps = NDArray[np.float64] | None
"""The block's temperature per sample, °C, shape (n,), NaN where the link carried none; None for none."""
Axis = NDArray[np.float64]
"""A body axis, unit vector in body axes, shape (3,)."""


@dataclass(frozen=True)
class StageFit:
    """The per-stage fits of an estimator that fits each stage on its own (the paper's, method.md §4).

    Attributes:
        t_marks: mark times from the stage start, s, shape (m,).
        tv: velocity error at the marks, tangent frame, m/s, shape (m, 3) (11 × 3 by default).
        ta: angle error at the marks, tangent frame, rad, shape (m, 3).
        f_t, f_t_sigma: this stage's accelerometer correction (increment), tangent frame, m/s².
        g_t, g_t_sigma: this stage's gyro correction (increment), tangent frame, rad/s.
        coupling_g_t, coupling_sigma_t: horizontal gyro residual (tangent axes 1, 2) implied by the
            ``t²/2`` terms of the horizontal velocity fits, rad/s: the tilt–gyro coupling.
        fits: the six fits by name (``f1 f2 f3 g1 g2 g3``), each with its singular values.
    """

    t_marks: NDArray[np.float64]
    tv: NDArray[np.float64]
    ta: NDArray[np.float64]
    f_t: NDArray[np.float64]
    f_t_sigma: NDArray[np.float64]
    g_t: NDArray[np.float64]
    g_t_sigma: NDArray[np.float64]
    coupling_g_t: NDArray[np.float64]
    coupling_sigma_t: NDArray[np.float64]
    fits: dict[str, Fit] = field(repr=False)

    @property
    def singular_values(self) -> dict[str, NDArray[np.float64]]:
        """Singular values of each fit's design matrix, by fit name."""
        return {k: f.singular_values for k, f in self.fits.items()}


@dataclass(frozen=True)
class StageResult:
    """One stage, as every estimator reports it.

    Attributes:
        index: 1-based stage number.
        cumulative: the corrections after this stage (body axes), m/s² and rad/s: the paper's
            chained sum, the batch estimator's fit over all the still data so far.
        f_sigma_b, g_sigma_b: 1σ of that estimate in body axes, m/s² and rad/s (the paper's: this
            stage's own noise).
        fit: the stage's own fits, for an estimator that fits each stage (the paper's); None for
            one that fits all the data at once (the batch estimator).
    """

    index: int
    cumulative: Corrections
    f_sigma_b: NDArray[np.float64]
    g_sigma_b: NDArray[np.float64]
    fit: StageFit | None = None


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
        temperature_term: how the estimate modelled a bias that moves with temperature: the batch
            fit's ``"thermal"`` (the bias ``b_end + k·(T − T_end)``, the temperature from the
            samples) or ``"ramp: …"`` (no temperature: a time ramp, and why); None: not modelled.
        wander_beyond: the batch fit's posterior weight, per sensor group (accelerometers,
            gyros), of a bias that wanders beyond what the profile states (its ``[noise]`` wander
            spec; a steady bias where it states none), and the Bayes factor of that against the
            spec: ``((w_f, w_g), (B_f, B_g))``; None: not weighed (no wander grid).
        history_prior: the batch fit's test of the block history's prior against the data
            (:meth:`sinsbench.estimators.batch.prior_check.PriorCheck.to_dict`: per sensor group χ²,
            dof, threshold, whether it agrees; the groups kept and dropped); None: not tested.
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
    temperature_term: str | None = None
    wander_beyond: tuple[tuple[float, float], tuple[float, float]] | None = None
    history_prior: dict[str, object] | None = None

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
        last = self.stages[-1].fit if self.stages else None
        if last is not None and np.size(last.f_t_sigma) == 3:
            s_t = last.f_t_sigma if which == "f" else last.g_t_sigma
            C = self.alignment.C_bt
            return C.T @ np.diag(np.square(s_t)) @ C
        s_b = self.f_sigma_b if which == "f" else self.g_sigma_b
        return np.diag(np.square(s_b))


class Estimator(Protocol):
    """The calls the session (:mod:`sinsbench.session.runner`), the replay and :func:`run_on_record`
    make on an estimator; :class:`~sinsbench.estimators.paper.PaperEstimator` and
    :class:`~sinsbench.estimators.batch.BatchEstimator` are the two.

    Attributes:
        name: the estimator's name (``--estimator``).
        dt: sample time, s.
        countdown: the countdown's shape it runs.
        alignment: the last coarse alignment (None before :meth:`align`).
    """

    name: str
    dt: float
    countdown: Countdown
    alignment: Alignment | None

    def stage_samples(self) -> int:
        """Samples in one stage at this sample time."""
        ...

    def align(
        self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None, reference_axis_b: Axis | None = None
    ) -> Alignment:
        """Coarse alignment on a still window; a new alignment (after a bump) starts afresh.
        ``temperature_c`` (every call): the block's temperature per sample, °C, shape (n,), NaN
        where the link carried none (CANopen before its first poll of 0x2011), None for none at
        all; an estimator that has no use for it ignores it. ``reference_axis_b``: the body axis
        the azimuth refers to (unit vector) as the session's settle chose it, which the estimator's
        site takes from here on; None: the site's (where it names none, the alignment window's
        most horizontal axis)."""
        ...

    def begin_dwell(self, dwell: Dwell) -> None:
        """A new pose of the plan (:mod:`sinsbench.core.plan`): the runner calls it (through
        :meth:`next_dwell`) after the slew to the pose, once the block has settled, before that
        dwell's stages (for the first dwell, after :meth:`align`; calling it there is optional). A
        single-pose estimator accepts the first dwell and raises ValueError ("single-pose only")
        for any later one."""
        ...

    def next_dwell(self, dwell: Dwell, turn: MeasuredTurn | None = None) -> None:
        """The plan's next pose after the slew into it: ``turn``, the turn the block's gyros
        measured through the slew (None: not measured), which a fit over the dwells ties them by
        (for an estimator that has no use for it, ignored), then :meth:`begin_dwell`. What the
        session, the replay and a record per dwell call."""
        ...

    def feed_stage(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> None:
        """The next samples of the stage under way (it starts with the first feed after
        :meth:`align` or :meth:`end_stage`); samples past the stage's :meth:`stage_samples` are
        ignored. The estimator keeps what it needs of them, not the caller."""
        ...

    def preview_stage(self) -> StageResult | None:
        """The running estimate over the stage under way so far (None when too short); nothing is
        closed."""
        ...

    def end_stage(self) -> StageResult:
        """Close the stage under way, fed whole (ValueError when it holds fewer than
        :meth:`stage_samples`); its result."""
        ...

    def run_stage(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult:
        """Take one stage's window (at least one stage long; extra samples ignored)."""
        ...

    def preview(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult | None:
        """The running estimate of a stage still under way from its window so far (None when too
        short); nothing is closed."""
        ...

    def result(self) -> Estimate:
        """The answer after the stages."""
        ...


class EstimatorBase:
    """What every estimator shares: the block's lab set, the site, the sample time and the
    countdown's shape it was made with, the host compensation of a raw window, the coarse
    alignment, and the single-pose :meth:`begin_dwell`. A subclass states its ``name`` and its
    gyro drift prior (:attr:`gyro_drift_prior`), adds what its fit keeps when a window is aligned
    (:meth:`_aligned`), and runs the stages.

    Attributes:
        lab: the coefficient set the block holds (what the host compensates with).
        site: the launch site.
        dt: sample time, s.
        countdown: the countdown's shape.
        initial: corrections the compensation adds to the lab set (SI).
        alignment: the last coarse alignment (None before :meth:`align`).
        stages: the stages' results so far.
    """

    name = ""
    config_type: ClassVar[type[Any]] = dict
    """What makes the estimator's default :attr:`config` (its configuration dataclass)."""
    config: Any

    def __init__(
        self,
        lab: CoefficientSet,
        site: Site,
        dt: float,
        countdown: Countdown | None = None,
        config: Any = None,
        initial: Corrections | None = None,
    ) -> None:
        self.lab = lab
        self.site = site
        self.dt = float(dt)
        self.countdown = countdown or Countdown()
        self.config = config if config is not None else self.config_type()
        self.initial = initial or Corrections()
        self.alignment: Alignment | None = None
        self.stages: list[StageResult] = []
        self._stage_n = 0  # samples of the stage under way fed so far
        self._stage_last: NDArray[np.float64] | None = None  # its last sample fed, [dv, dth] raw
        # the stage under way, where the estimator keeps none of it itself: raw dv, dth (n, 3) and
        # °C (n,), filled as it is fed; whether any piece carried temperatures
        self._fed: tuple[Raw, Raw, NDArray[np.float64]] | None = None
        self._fed_T = False
        self._start()

    def _start(self) -> None:
        """Set up what the estimator's own fit keeps, once the shared parts are in place."""

    @property
    def gyro_drift_prior(self) -> float | GyroPrior:
        """Prior 1σ of the east gyro drift for the gyrocompass azimuth sigma, rad/s (or what the
        block's history knows of each gyro, :class:`~sinsbench.core.alignment.GyroPrior`)."""
        raise NotImplementedError

    def stage_samples(self) -> int:
        """Samples in one stage at this sample time."""
        return self.countdown.stage_samples(self.dt)

    def _compensation(self) -> Corrections:
        """The corrections the host compensation adds to the lab set (SI): :attr:`initial`."""
        return self.initial

    def _compensated(
        self, dv: NDArray[np.float64], dth: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Raw increments (m/s, rad) compensated with the lab set and :meth:`_compensation`."""
        return compensate(dv, dth, self.dt, self.lab, self._compensation())

    def _coarse_align(self, DV: NDArray[np.float64], DTH: NDArray[np.float64]) -> Alignment:
        """The coarse alignment on compensated still increments; kept as :attr:`alignment`."""
        self.alignment = align(DV, DTH, self.dt, self.site, self.gyro_drift_prior)
        return self.alignment

    def _take_reference_axis(self, reference_axis_b: Axis | None) -> None:
        """The site from here on refers its azimuth to ``reference_axis_b`` (unit body vector; None:
        the site as it is), the axis the session's settle chose."""
        if reference_axis_b is not None:
            self.site = self.site.with_reference_axis(reference_axis_b)

    def align(
        self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None, reference_axis_b: Axis | None = None
    ) -> Alignment:
        """Coarse alignment on a still window compensated by :meth:`_compensated`, then
        :meth:`_aligned` (``temperature_c``: per sample, °C, NaN or None where not carried;
        ``reference_axis_b``: the settle's reference axis, see :class:`Estimator`)."""
        self._take_reference_axis(reference_axis_b)
        alignment = self._coarse_align(*self._compensated(dv_raw, dth_raw))
        self._stage_n, self._stage_last, self._fed = 0, None, None
        self._aligned(dv_raw, dth_raw, temperature_c)
        return alignment

    def _aligned(
        self, dv_raw: NDArray[np.float64], dth_raw: NDArray[np.float64], temperature_c: NDArray[np.float64] | None
    ) -> None:
        """What the fit keeps of the alignment window (raw increments, m/s and rad); nothing here."""

    def begin_dwell(self, dwell: Dwell) -> None:
        """Single-pose: the first dwell only (ValueError "single-pose only" for any later one)."""
        single_pose_only(self.name, dwell)

    def next_dwell(self, dwell: Dwell, turn: MeasuredTurn | None = None) -> None:
        """The plan's next pose (:meth:`Estimator.next_dwell`); a single pose has no turn to take."""
        self.begin_dwell(dwell)

    @classmethod
    def on_record(
        cls,
        dv_raw: Raw,
        dth_raw: Raw,
        dt: float,
        lab: CoefficientSet,
        site: Site,
        align_seconds: float = 60.0,
        countdown: Countdown | None = None,
        config: Any = None,
        temperature_c: Temps = None,
    ) -> Estimate:
        """This estimator's answer on a whole still record (raw increments, m/s and rad, shape
        (n, 3); ``dt`` s): the alignment window of ``align_seconds`` s at its start, then the
        stages of ``countdown`` (default 3 × 60 s), fed by :func:`run_on_record`; ``config`` the
        estimator's own parameters (None: its defaults), ``temperature_c`` per sample, °C (None:
        not carried)."""
        est = cast("Estimator", cls(lab, site, dt, countdown, config))  # a subclass completes the interface
        return run_on_record(est, dv_raw, dth_raw, align_seconds, temperature_c)

    def run_stage(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult:
        """Take one stage's window; see :class:`Estimator`."""
        raise NotImplementedError

    def preview(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult | None:
        """The running estimate of a stage's window so far; see :class:`Estimator`."""
        raise NotImplementedError

    # the stage under way, fed piece by piece: here for an estimator that fits a stage's window
    # (run_stage, preview), which is handed the stage so far (float64, 48 B a sample)
    def feed_stage(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> None:
        """The next samples of the stage under way, kept until it ends (extra ones ignored)."""
        n = self.stage_samples()
        a = self._stage_n
        k = min(dv_raw.shape[0], n - a)
        if k <= 0:
            return
        if a == 0 or self._fed is None:
            self._fed, self._fed_T = (np.empty((n, 3)), np.empty((n, 3)), np.full(n, np.nan)), False
        dv, dth, T = self._fed
        dv[a : a + k], dth[a : a + k] = dv_raw[:k], dth_raw[:k]
        if temperature_c is not None:
            T[a : a + k] = np.asarray(temperature_c, dtype=float)[:k]
            self._fed_T = True
        self._stage_n += k

    def _fed_window(self) -> tuple[Raw, Raw, Temps]:
        """The stage fed so far as one window (raw increments, m/s and rad; temperatures, °C, NaN
        where a piece carried none; None when none did)."""
        m = self._stage_n
        if self._fed is None or m == 0:
            return np.zeros((0, 3)), np.zeros((0, 3)), None
        dv, dth, T = self._fed
        return dv[:m], dth[:m], (T[:m] if self._fed_T else None)

    def preview_stage(self) -> StageResult | None:
        """The running estimate over the stage under way (:meth:`preview` on its pieces)."""
        return self.preview(*self._fed_window()) if self._stage_n else None

    def end_stage(self) -> StageResult:
        """Close the stage under way (:meth:`run_stage` on its pieces)."""
        window = self._fed_window()
        self._stage_n, self._fed = 0, None
        return self.run_stage(*window)


class StageFeedBase(EstimatorBase):
    """An estimator that keeps what each piece of a stage gives (its sums, its navigation, its
    filter), not the pieces: it states :meth:`_begin_stage`, :meth:`_feed`, :meth:`_preview`,
    :meth:`_end` and :meth:`_dropped`. The window calls (:meth:`run_stage`, :meth:`preview`)
    continue the stage under way when the window extends what was fed (its first samples the
    ones fed, as a session's growing stage is), else start the stage afresh; so a stage costs
    what its samples cost however it comes, and a record fed whole gives what its pieces give."""

    def _begin_stage(self) -> None:
        """A stage starts (its first piece follows)."""

    def _feed(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps) -> None:
        """Take the next piece of the stage under way (raw, m/s and rad; °C or None)."""
        raise NotImplementedError

    def _preview(self) -> StageResult | None:
        """The running estimate over the stage so far (None when too short)."""
        raise NotImplementedError

    def _end(self) -> StageResult:
        """The stage, fed whole, closed: its result (appended to :attr:`stages` by the caller)."""
        raise NotImplementedError

    def _dropped(self) -> None:
        """The stage under way is dropped: what it fed is forgotten."""

    def feed_stage(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> None:
        k = min(dv_raw.shape[0], self.stage_samples() - self._stage_n)
        if k <= 0:
            return
        if self._stage_n == 0:
            self._begin_stage()
        T = None if temperature_c is None else np.asarray(temperature_c, dtype=float)[:k]
        self._feed(dv_raw[:k], dth_raw[:k], T)
        self._stage_n += k
        self._stage_last = np.r_[dv_raw[k - 1], dth_raw[k - 1]]

    def preview_stage(self) -> StageResult | None:
        return self._preview() if self._stage_n else None

    def end_stage(self) -> StageResult:
        n = self.stage_samples()
        if self._stage_n < n:
            raise ValueError(f"a stage needs {n} samples, got {self._stage_n}")
        self._stage_n, self._stage_last = 0, None
        result = self._end()
        self.stages.append(result)
        return result

    def _window(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps) -> None:
        """Feed the window's samples after those the stage under way already holds, or the whole
        window afresh when it does not extend them."""
        m, p = dv_raw.shape[0], self._stage_n
        last = self._stage_last
        if p and not (p <= m and last is not None and np.array_equal(np.r_[dv_raw[p - 1], dth_raw[p - 1]], last)):
            self._stage_n, self._stage_last, p = 0, None, 0
            self._dropped()
        if m > p:
            self.feed_stage(dv_raw[p:], dth_raw[p:], None if temperature_c is None else temperature_c[p:])

    def run_stage(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult:
        """One stage's window (at least one stage long; extra samples ignored), continuing the
        stage under way where the window extends it (a stage after its previews)."""
        n = self.stage_samples()
        if dv_raw.shape[0] < n or dth_raw.shape[0] < n:
            raise ValueError(f"a stage needs {n} samples, got {min(dv_raw.shape[0], dth_raw.shape[0])}")
        self._window(dv_raw[:n], dth_raw[:n], None if temperature_c is None else temperature_c[:n])
        return self.end_stage()

    def preview(self, dv_raw: Raw, dth_raw: Raw, temperature_c: Temps = None) -> StageResult | None:
        """The running estimate of a stage's window so far, continuing the stage under way where
        the window extends it (only its new samples are taken)."""
        self._window(dv_raw, dth_raw, temperature_c)
        return self.preview_stage()


def run_on_record(
    est: Estimator,
    dv_raw: NDArray[np.float64],
    dth_raw: NDArray[np.float64],
    align_seconds: float,
    temperature_c: NDArray[np.float64] | None = None,
) -> Estimate:
    """Feed a still record to an estimator: the alignment window (``align_seconds``, s) at its
    start, then one stage after another; its result. ``temperature_c``: per sample, °C (None:
    not carried)."""
    n_align = round(align_seconds / est.dt)
    n_stage = est.stage_samples()
    stages = est.countdown.stages
    need = n_align + stages * n_stage
    if dv_raw.shape[0] < need:
        raise ValueError(f"the record holds {dv_raw.shape[0]} samples; alignment and {stages} stages need {need}")
    T = None if temperature_c is None else np.asarray(temperature_c, dtype=float)
    est.align(dv_raw[:n_align], dth_raw[:n_align], None if T is None else T[:n_align])
    for k in range(stages):
        s = slice(n_align + k * n_stage, n_align + (k + 1) * n_stage)
        est.run_stage(dv_raw[s], dth_raw[s], None if T is None else T[s])
    return est.result()
