"""The outcome of a session, typed: :class:`SessionResult` and its parts.

``SessionResult.to_dict()`` is the schema of ``result.json`` (and of the last line of
``--json``): every key, its nesting and its unit (SI throughout) is written in the ``to_dict`` of
the part it belongs to, nowhere else. ``SessionResult.from_dict()`` reads it back (replay); a
value there is a numpy array where ``to_dict`` gives one (JSON lists on disk).

Top level, in order: ``status``, ``wrong_device``, ``message``, ``estimator``, ``block`` (the
identity), ``link`` (:class:`LinkCounts`), ``motion_events``, ``restarts``, ``fault_samples``,
``windows`` (:class:`Windows`), ``record``; when the countdown gave an estimate ``corrections``
(:class:`CorrectionsResult`), ``alignment`` (:class:`AlignmentResult`), ``stages``
(:class:`StageSummary`); ``review`` (:class:`ReviewSummary`) once reviewed; ``written``
(:class:`WrittenResult`, null when nothing was written); ``capture`` (:class:`Capture`, added
by the record when it writes ``result.json``). The command's output (``--json``) adds ``signal``
(the first of SIGINT/SIGTERM/SIGHUP that ended the session) and what the command adds
(``demo_truth``: the simulator's injected ``f_b_m_s2``, ``g_b_rad_s``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import Alignment
from sinsbench.core.coefficients import Corrections
from sinsbench.estimators.base import Estimate, StageResult
from sinsbench.session.records import corrections_dict
from sinsbench.session.writeback import WriteCause, WriteOutcome

STATUS_WRITTEN = "written"
"""The corrections are in the block, verified."""
STATUS_NO_GO = "no-go"
"""The review said NO-GO: nothing was written."""
STATUS_ABORTED = "aborted"
"""The operator or the runner stopped the session: nothing was written (or it was put back)."""
STATUS_LINK_ERROR = "link-error"
"""The link failed or the block is not the profile's."""
STATUS_UNVERIFIED = "unverified"
"""The write-back and its rollback could not be verified: the block applies nothing, or its state is unknown."""
STATUS_ROLLED_BACK = "rolled-back"
"""The block, on a healthy link, refused the write or read it back wrong: the previous set was put back, verified."""


def write_status(outcome: WriteOutcome) -> str:
    """A finished write's status: ``written``; ``unverified`` when neither set could be verified;
    ``rolled-back`` when a block that answered refused or misread the write and the previous set
    is back, verified; otherwise (the link failed, the block restarted) ``link-error``."""
    if outcome.ok:
        return STATUS_WRITTEN
    if outcome.unverified:
        return STATUS_UNVERIFIED
    if outcome.rolled_back and outcome.cause in (WriteCause.REFUSED, WriteCause.MISMATCH):
        return STATUS_ROLLED_BACK
    return STATUS_LINK_ERROR


def _floats(x: Any) -> NDArray[np.float64]:
    return np.asarray(x, dtype=float)


def _corrections(d: dict[str, Any]) -> Corrections:
    return Corrections(_floats(d["f_b_m_s2"]), _floats(d["g_b_rad_s"]))


def _fields(obj: Any, like: Any = None) -> dict[str, Any]:
    """``obj``'s attributes under the names of the fields of the dataclass ``like`` (default:
    ``obj``'s own), in their order: a result whose keys are its fields, or the values a result
    takes from an object that has the same names."""
    return {f.name: getattr(obj, f.name) for f in fields(like if like is not None else obj)}


def _keyed(cls: Any, d: dict[str, Any]) -> dict[str, Any]:
    """The values of ``d`` under the names of the dataclass ``cls``'s fields, in their order."""
    return {f.name: d[f.name] for f in fields(cls)}


@dataclass(frozen=True)
class LinkCounts:
    """What the link counted over the whole connection (``link``): samples, lost samples, bad
    frames, resynchronisations, garbage bytes, reply timeouts, retries, EMCY (code, register) pairs,
    heartbeat losses, repeated and out-of-order samples."""

    samples: int = 0
    lost: int = 0
    bad_frames: int = 0
    resyncs: int = 0
    garbage_bytes: int = 0
    timeouts: int = 0
    retries: int = 0
    emcy: list[list[int]] = field(default_factory=list)
    heartbeat_lost: int = 0
    duplicates: int = 0
    reordered: int = 0

    @classmethod
    def from_stats(cls, st: Any) -> LinkCounts:
        """From a link's ``stats`` (:class:`drivers.base.LinkStats`)."""
        return cls(**{**_fields(st, cls), "emcy": [list(e[:2]) for e in st.emcy]})

    def to_dict(self) -> dict[str, Any]:
        return _fields(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LinkCounts:
        return cls(**_keyed(cls, d))


@dataclass(frozen=True)
class Window:
    """Where a window of the stream lies: stream positions ``start``…``stop`` (samples taken by
    the session), its first and last samples' ``(sequence, block time µs)``, by which a replay
    finds it in the capture, and for a stage the index of the alignment window it ran on."""

    start: int
    stop: int
    first: tuple[int, int]
    last: tuple[int, int]
    align: int | None = None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"start": self.start, "stop": self.stop, "first": list(self.first), "last": list(self.last)}
        if self.align is not None:
            d["align"] = self.align
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Window:
        f, la = d["first"], d["last"]
        return cls(int(d["start"]), int(d["stop"]), (int(f[0]), int(f[1])), (int(la[0]), int(la[1])), d.get("align"))


@dataclass
class Windows:
    """The stream windows the estimate used (``windows``): every alignment, then each stage's."""

    align: list[Window] = field(default_factory=list)
    stages: list[Window] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"align": [w.to_dict() for w in self.align], "stages": [w.to_dict() for w in self.stages]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Windows:
        return cls(
            [Window.from_dict(w) for w in d.get("align", [])], [Window.from_dict(w) for w in d.get("stages", [])]
        )


@dataclass(frozen=True)
class TriadResult:
    """One triad's corrections (``corrections.f_b`` in m/s², ``corrections.g_b`` in rad/s; the
    unit is in each key's name), body axes unless the key says ``_t`` (tangent frame).

    Attributes:
        kind: ``"f_b"`` or ``"g_b"``.
        value, sigma, observable: the estimate, its 1σ and the per-axis observability flags.
        to_write: what was to be written, ``P_b · value`` (method.md §6) unless ``--write-unobservable``.
        observable_directions_b: the observed unit directions (rows), body axes.
        along, along_sigma: the estimate along each direction, and its 1σ.
        projector_b: ``P_b``, 3 × 3.
        to_write_t: ``to_write`` in the tangent frame (``C_bt · to_write``).
    """

    kind: str
    value: NDArray[np.float64]
    sigma: NDArray[np.float64]
    observable: NDArray[np.bool_]
    to_write: NDArray[np.float64]
    observable_directions_b: NDArray[np.float64]
    along: NDArray[np.float64]
    along_sigma: NDArray[np.float64]
    projector_b: NDArray[np.float64]
    to_write_t: NDArray[np.float64]

    @property
    def unit(self) -> str:
        """The unit in the keys' names: ``m_s2`` or ``rad_s``."""
        return "m_s2" if self.kind == "f_b" else "rad_s"

    @classmethod
    def from_estimate(cls, est: Estimate, kind: str, to_write: NDArray[np.float64]) -> TriadResult:
        which = kind[0]
        D, along, along_sigma = est.along_observable(which)
        f = which == "f"
        return cls(
            kind,
            est.corrections.f_b if f else est.corrections.g_b,
            est.f_sigma_b if f else est.g_sigma_b,
            est.f_observable_b if f else est.g_observable_b,
            to_write,
            D,
            along,
            along_sigma,
            est.observability.projector_b(which),
            est.alignment.C_bt @ np.asarray(to_write, dtype=float),
        )

    def to_dict(self) -> dict[str, Any]:
        u = self.unit
        return {
            f"value_{u}": self.value,
            f"sigma_{u}": self.sigma,
            "observable": self.observable,
            f"to_write_{u}": self.to_write,
            "observable_directions_b": self.observable_directions_b,  # unit rows, body axes
            f"along_directions_{u}": self.along,  # the estimate along each, and its 1σ
            f"along_directions_sigma_{u}": self.along_sigma,
            "projector_b": self.projector_b,
            f"to_write_t_{u}": self.to_write_t,  # tangent frame
        }

    @classmethod
    def from_dict(cls, kind: str, d: dict[str, Any]) -> TriadResult:
        u = "m_s2" if kind == "f_b" else "rad_s"
        return cls(
            kind,
            _floats(d[f"value_{u}"]),
            _floats(d[f"sigma_{u}"]),
            np.asarray(d["observable"], dtype=bool),
            _floats(d[f"to_write_{u}"]),
            _floats(d["observable_directions_b"]).reshape(-1, 3),
            _floats(d[f"along_directions_{u}"]),
            _floats(d[f"along_directions_sigma_{u}"]),
            _floats(d["projector_b"]),
            _floats(d[f"to_write_t_{u}"]),
        )


@dataclass(frozen=True)
class CorrectionsResult:
    """``corrections``: the two triads and, where the estimator has one, the covariance of
    ``[f_b (m/s²), g_b (rad/s)]`` (6 × 6, ``covariance_si``)."""

    f_b: TriadResult
    g_b: TriadResult
    covariance_si: NDArray[np.float64] | None = None

    @classmethod
    def from_estimate(cls, est: Estimate, to_write: Corrections) -> CorrectionsResult:
        return cls(
            TriadResult.from_estimate(est, "f_b", to_write.f_b),
            TriadResult.from_estimate(est, "g_b", to_write.g_b),
            est.covariance,
        )

    @property
    def to_write(self) -> Corrections:
        return Corrections(self.f_b.to_write, self.g_b.to_write)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"f_b": self.f_b.to_dict(), "g_b": self.g_b.to_dict()}
        if self.covariance_si is not None:
            d["covariance_si"] = self.covariance_si
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CorrectionsResult:
        cov = d.get("covariance_si")
        return cls(
            TriadResult.from_dict("f_b", d["f_b"]),
            TriadResult.from_dict("g_b", d["g_b"]),
            None if cov is None else _floats(cov),
        )


@dataclass(frozen=True)
class AlignmentResult:
    """``alignment``: how the block was aligned (``gyrocompass`` or ``surveyed``), the azimuth and
    its 1σ (and the part of it from the gyro noise), rad, the east-gyro drift prior, rad/s, the
    measured up (body axes) and ``C_bt``."""

    method: str
    azimuth_rad: float
    azimuth_sigma_rad: float
    azimuth_noise_sigma_rad: float
    gyro_drift_prior_rad_s: float
    up_b: NDArray[np.float64]
    C_bt: NDArray[np.float64]

    @classmethod
    def from_alignment(cls, al: Alignment) -> AlignmentResult:
        return cls(**_fields(al, cls))

    def to_dict(self) -> dict[str, Any]:
        return _fields(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> AlignmentResult:
        return cls(
            d["method"],
            float(d["azimuth_rad"]),
            float(d["azimuth_sigma_rad"]),
            float(d["azimuth_noise_sigma_rad"]),
            float(d["gyro_drift_prior_rad_s"]),
            _floats(d["up_b"]),
            _floats(d["C_bt"]),
        )


@dataclass(frozen=True)
class StageSummary:
    """One entry of ``stages``: its index and ``cumulative`` corrections (``f_b_m_s2``,
    ``g_b_rad_s``), and the stage's own fits where the estimator fits each stage (the paper's:
    tangent-frame increments and 1σ, the tilt–gyro coupling, ``tv_m_s`` and ``ta_rad`` at the
    marks, the fits' singular values). An estimator that fits all the data at once (the batch
    one) has no per-stage fits: those keys are null."""

    index: int
    cumulative: Corrections
    f_t: NDArray[np.float64] | None = None
    f_t_sigma: NDArray[np.float64] | None = None
    g_t: NDArray[np.float64] | None = None
    g_t_sigma: NDArray[np.float64] | None = None
    coupling_g_t: NDArray[np.float64] | None = None
    tv: NDArray[np.float64] | None = None
    ta: NDArray[np.float64] | None = None
    singular_values: dict[str, NDArray[np.float64]] | None = None

    @classmethod
    def from_stage(cls, s: StageResult) -> StageSummary:
        f = s.fit
        if f is None:
            return cls(s.index, s.cumulative)
        return cls(
            s.index, s.cumulative, f.f_t, f.f_t_sigma, f.g_t, f.g_t_sigma, f.coupling_g_t, f.tv, f.ta, f.singular_values
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "f_t_m_s2": self.f_t,
            "f_t_sigma_m_s2": self.f_t_sigma,
            "g_t_rad_s": self.g_t,
            "g_t_sigma_rad_s": self.g_t_sigma,
            "coupling_g_t_rad_s": self.coupling_g_t,
            "cumulative": corrections_dict(self.cumulative),
            "tv_m_s": self.tv,
            "ta_rad": self.ta,
            "singular_values": self.singular_values,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StageSummary:
        def arr(key: str) -> NDArray[np.float64] | None:
            return None if d.get(key) is None else _floats(d[key])

        sv = d.get("singular_values")
        return cls(
            int(d["index"]),
            _corrections(d["cumulative"]),
            arr("f_t_m_s2"),
            arr("f_t_sigma_m_s2"),
            arr("g_t_rad_s"),
            arr("g_t_sigma_rad_s"),
            arr("coupling_g_t_rad_s"),
            arr("tv_m_s"),
            arr("ta_rad"),
            None if sv is None else {k: _floats(v) for k, v in sv.items()},
        )


@dataclass(frozen=True)
class ReviewSummary:
    """``review``: the go/no-go and its reasons, in plain words."""

    go: bool
    reasons: list[str]

    def to_dict(self) -> dict[str, Any]:
        return {"go": self.go, "reasons": self.reasons}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ReviewSummary:
        return cls(d["go"], list(d["reasons"]))


@dataclass(frozen=True)
class WrittenResult:
    """``written``: what was to be written (``corrections``), whether it was verified, rolled back
    or interrupted, what the block holds now (as read back) and which set that is: ``"new"``,
    ``"old"``, ``"none"`` (it applies no corrections) or ``"unknown"``."""

    corrections: Corrections
    verified: bool
    rolled_back: bool
    block_holds: dict[str, Any] | None
    block_holds_set: str
    unverified: bool
    interrupted: bool

    def to_dict(self) -> dict[str, Any]:
        return {**_fields(self), "corrections": corrections_dict(self.corrections)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> WrittenResult:
        return cls(**{**_keyed(cls, d), "corrections": _corrections(d["corrections"])})


@dataclass(frozen=True)
class Capture:
    """``capture``: the raw capture's file name (in the record folder), size in bytes and SHA-256,
    and (only where the capture failed while it was written) why it ends early."""

    file: str
    bytes: int
    sha256: str
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"file": self.file, "bytes": self.bytes, "sha256": self.sha256}
        if self.error is not None:
            out["error"] = self.error
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Capture:
        return cls(d["file"], int(d["bytes"]), d["sha256"], d.get("error"))


@dataclass(frozen=True)
class TemperatureResult:
    """``temperature``: the block's temperature over the session's data, °C.

    Attributes:
        mean_c: the mean over the data the estimate used (the alignment and the stages); None
            when the link carried none during them.
        end_c: the last value of the countdown's data (at its end), °C.
        lab_c: the lab calibration's temperature T_lab (the profile's ``temperature.lab_c``).
        rate_c_per_min: dT/dt when the warm-up was judged over, °C/min (None: not judged).
    """

    mean_c: float | None
    end_c: float | None
    lab_c: float
    rate_c_per_min: float | None = None

    @property
    def from_lab_c(self) -> float | None:
        """|T − T_lab| of the mean (else of the last value), °C."""
        t = self.mean_c if self.mean_c is not None else self.end_c
        return None if t is None else abs(t - self.lab_c)

    def to_dict(self) -> dict[str, Any]:
        return {
            "mean_c": self.mean_c,
            "end_c": self.end_c,
            "lab_c": self.lab_c,
            "from_lab_c": self.from_lab_c,
            "rate_c_per_min": self.rate_c_per_min,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TemperatureResult:
        def num(k: str) -> float | None:
            v = d.get(k)
            return None if v is None else float(v)

        return cls(num("mean_c"), num("end_c"), float(d["lab_c"]), num("rate_c_per_min"))


@dataclass
class SessionResult:
    """The outcome of a session (module doc for the keys). ``status`` is one of the ``STATUS_*``
    of this module; ``wrong_device`` says the block's identity is not the profile's."""

    status: str
    message: str
    estimator: str
    block: dict[str, Any]
    link: LinkCounts
    wrong_device: bool = False
    motion_events: int = 0
    restarts: int = 0
    fault_samples: int = 0
    windows: Windows = field(default_factory=Windows)
    record: str | None = None
    corrections: CorrectionsResult | None = None
    alignment: AlignmentResult | None = None
    stages: list[StageSummary] | None = None
    review: ReviewSummary | None = None
    written: WrittenResult | None = None
    capture: Capture | None = None
    signal: str | None = None
    temperature: TemperatureResult | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def set_estimate(self, est: Estimate, to_write: Corrections) -> None:
        """The estimate's parts: corrections (with what was to be written), alignment, stages."""
        self.corrections = CorrectionsResult.from_estimate(est, to_write)
        self.alignment = AlignmentResult.from_alignment(est.alignment)
        self.stages = [StageSummary.from_stage(s) for s in est.stages]

    def to_dict(self) -> dict[str, Any]:
        """The JSON document (``result.json``); numpy arrays as they are (serialised by
        :func:`sinsbench.session.records.jsonable`)."""
        out: dict[str, Any] = {
            "status": self.status,
            "wrong_device": self.wrong_device,
            "message": self.message,
            "estimator": self.estimator,
            "block": self.block,
            "link": self.link.to_dict(),
            "motion_events": self.motion_events,
            "restarts": self.restarts,
            "fault_samples": self.fault_samples,
            "windows": self.windows.to_dict(),
            "record": self.record,
        }
        if self.corrections is not None:
            out["corrections"] = self.corrections.to_dict()
        if self.temperature is not None:
            t = self.temperature
            out["temperature"] = t.to_dict()
            out["temperature_c"] = t.mean_c  # the fleet history's key (sinsbench/history/entry.py)
            if "corrections" in out:  # T with the corrections it is the estimate at
                out["corrections"]["temperature_mean_c"] = t.mean_c
                out["corrections"]["temperature_end_c"] = t.end_c
        if self.alignment is not None:
            out["alignment"] = self.alignment.to_dict()
        if self.stages is not None:
            out["stages"] = [s.to_dict() for s in self.stages]
        if self.review is not None:
            out["review"] = self.review.to_dict()
        out["written"] = None if self.written is None else self.written.to_dict()
        if self.capture is not None:
            out["capture"] = self.capture.to_dict()
        if self.signal is not None:
            out["signal"] = self.signal
        return {**out, **self.extra}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SessionResult:
        """Read a ``result.json`` document back (KeyError, TypeError or ValueError for a malformed one)."""

        def part(key: str, parse: Any) -> Any:
            return None if d.get(key) is None else parse(d[key])

        return cls(
            status=d["status"],
            message=d["message"],
            estimator=d["estimator"],
            block=dict(d["block"]),
            link=LinkCounts.from_dict(d["link"]),
            wrong_device=bool(d.get("wrong_device", False)),
            motion_events=int(d.get("motion_events", 0)),
            restarts=int(d.get("restarts", 0)),
            fault_samples=int(d.get("fault_samples", 0)),
            windows=Windows.from_dict(d.get("windows") or {}),
            record=d.get("record"),
            corrections=part("corrections", CorrectionsResult.from_dict),
            alignment=part("alignment", AlignmentResult.from_dict),
            stages=part("stages", lambda s: [StageSummary.from_dict(x) for x in s]),
            review=part("review", ReviewSummary.from_dict),
            written=part("written", WrittenResult.from_dict),
            capture=part("capture", Capture.from_dict),
            signal=d.get("signal"),
            temperature=part("temperature", TemperatureResult.from_dict),
        )
