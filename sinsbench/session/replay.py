"""Re-running a session's estimate from its record: decode the raw capture exactly as the link
did, take the same windows, run the same estimator, compare with what the session reported.

The whole record is verified, and a record that fails any check is refused
(:class:`RecordError`, the CLI's exit 7) with a message naming what differs:

* ``meta.json``, ``result.json`` and ``events.jsonl`` exist and parse; every events line is one
  JSON object with an ``event`` name, and the file ends with a whole line (not cut in half);
* the event sequence is that of a finished session: the phases ``identify``, ``stream``,
  ``align``, ``stage 1`` … ``stage N`` (N from ``meta.json``) and ``review`` in that order, one
  ``identity``, an ``aligned`` per alignment window, one ``stage`` event per stage in order, one
  ``review``, the write-back's events (``written``/``write-failed``/``folded``/``fold-failed``)
  after it, and one ``result`` event last (only ``warning`` lines may follow it); other event
  kinds are allowed anywhere;
* ``result.json`` agrees with the events: status and message with the ``result`` event, the
  block identity with ``identity`` and ``meta.json``, ``review`` with the ``review`` event, what
  was to be written (``written.corrections`` and each ``to_write``) with the review's items, and
  ``written`` (verified, what the block holds, which set) with the last write-back event;
  a ``written`` status needs a GO, a verified write event and ``written.verified``;
* the capture is the one the session wrote (size and SHA-256), every window is in it, and
  re-running the estimator on it reproduces the corrections, their σ and observability, and every
  stage's cumulative corrections, to the last bit.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.alignment import GyroPrior
from sinsbench.core.allan import WanderSpec
from sinsbench.core.countdown import Countdown
from sinsbench.core.plan import Dwell, Plan
from sinsbench.core.site import Site
from sinsbench.errors import RecordError, RecordMissingError
from sinsbench.estimators import make_estimator
from sinsbench.estimators.base import Estimate
from sinsbench.estimators.batch.config import AccelPrior
from sinsbench.estimators.dwells import MeasuredTurn, PlanEstimate
from sinsbench.files.coefficient_file import coefficients_from_toml
from sinsbench.files.eds import load_od
from sinsbench.protocol.pdo import PdoAssembler, PdoLayout, frame_arrays
from sinsbench.protocol.samples import SampleBatch, SequenceTracker
from sinsbench.protocol.uart_framing import FrameParser
from sinsbench.session.records import file_digest, jsonable
from sinsbench.session.result import STATUS_WRITTEN, SessionResult, Window


@dataclass(frozen=True)
class Replay:
    """A replayed estimate next to what the session reported.

    Attributes:
        estimate: the replayed estimate.
        reported_f_b, reported_g_b: the session's corrections, m/s² and rad/s.
        samples: samples decoded from the capture.
        differences: what the replay did not reproduce, in words (empty: everything).
        wander: the specified bias wander the estimator was given: the record's (``meta.json``
            ``wander_spec``), None for a record from before sessions carried it (replayed with
            none specified, as those sessions ran).
        notes: what a reader should know about the replay, in words (not differences).
    """

    estimate: Estimate
    reported_f_b: np.ndarray
    reported_g_b: np.ndarray
    samples: int
    differences: tuple[str, ...] = ()
    wander: WanderSpec | None = None
    notes: tuple[str, ...] = ()

    @property
    def identical(self) -> bool:
        """The same corrections, σ, observability and stage results, to the last bit."""
        c = self.estimate.corrections
        same = np.array_equal(c.f_b, self.reported_f_b) and np.array_equal(c.g_b, self.reported_g_b)
        return bool(same and not self.differences)


WRITE_EVENTS = ("written", "write-failed", "folded", "fold-failed")
"""The write-back's events; the last one says what the result's ``written`` block must say."""
AFTER_RESULT = ("warning",)
"""Events that may follow the ``result`` event (the read-back of the block for the record)."""


def recorded_gyro_prior(value: Any, folder: Path, key: str = "gyro_prior") -> float | GyroPrior | None:
    """The gyro prior the session's estimator was given, as the record's config keeps it (a 1σ
    in rad/s, a history's per-axis mean and 1σ, or none; ``key`` the config's name for it, as the
    accelerometers' ``accel_prior`` is kept alike); RecordError when it is neither."""
    if value is None:
        return None
    try:
        if isinstance(value, dict):
            return GyroPrior(tuple(value["mean_b"]), tuple(value["sigma_b"]))
        return float(value)
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordError(f"{folder}/meta.json config.{key} is malformed ({exc}): truncated or tampered") from None


def _recorded_accel_prior(value: Any, folder: Path) -> AccelPrior | None:
    """The history's accelerometer prior a ``--prior history`` session ran with (None: none)."""
    p = recorded_gyro_prior(value, folder, "accel_prior")
    if p is not None and not isinstance(p, GyroPrior):
        raise RecordError(f"{folder}/meta.json config.accel_prior is malformed (a number): truncated or tampered")
    return None if p is None else AccelPrior(p.mean_b, p.sigma_b)


def _load(folder: Path, name: str) -> dict[str, Any]:
    p = folder / name
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordError(f"{folder} is not a complete session record: {name} is missing") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RecordError(f"{p} is damaged (not valid JSON: {exc})") from None
    if not isinstance(obj, dict):
        raise RecordError(f"{p} is damaged (not a JSON object)")
    return obj


def read_events(folder: Path) -> list[dict[str, Any]]:
    """Every line of ``events.jsonl`` as an event; RecordError for a cut, garbled or foreign line."""
    p = folder / "events.jsonl"
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise RecordError(f"{folder} is not a complete session record: events.jsonl is missing") from None
    if not raw:
        raise RecordError(f"{p} is empty: truncated")
    if not raw.endswith(b"\n"):
        raise RecordError(f"{p} ends in the middle of a line (byte {len(raw)}): truncated")
    events = []
    for i, line in enumerate(raw[:-1].split(b"\n"), start=1):
        try:
            ev = json.loads(line.decode("utf-8"))
        except (ValueError, UnicodeDecodeError):
            raise RecordError(
                f"{p} line {i} is not a JSON event ({bytes(line[:40])!r}): truncated or tampered"
            ) from None
        if not isinstance(ev, dict) or not isinstance(ev.get("event"), str):
            raise RecordError(f"{p} line {i} is not a session event (no 'event' name): tampered")
        events.append(ev)
    return events


def _same(a: Any, b: Any) -> bool:
    """JSON values equal, numbers exactly (as they were written; numpy arrays as their lists)."""
    return json.dumps(a, sort_keys=True, default=jsonable) == json.dumps(b, sort_keys=True, default=jsonable)


def verify_events(folder: Path, events: list[dict[str, Any]], meta: dict[str, Any], result: SessionResult) -> None:
    """The event sequence is a finished session's, and ``result.json`` agrees with it (module doc)."""
    ev_path, res_path = folder / "events.jsonl", folder / "result.json"
    kinds = [e["event"] for e in events]

    def refuse(what: str) -> RecordError:
        return RecordError(f"{folder}: {what}: the record is truncated or tampered")

    def one(kind: str) -> int:
        at = [i for i, k in enumerate(kinds) if k == kind]
        if not at and kind == "result":
            raise refuse(f"{ev_path.name} ends after '{kinds[-1]}', before the session's 'result' event")
        if len(at) != 1:
            raise refuse(f"{ev_path.name} holds {len(at)} '{kind}' events, a finished session has one")
        return at[0]

    t = [e["t_s"] for e in events if isinstance(e.get("t_s"), (int, float))]
    if any(b < a for a, b in itertools.pairwise(t)):
        raise refuse(f"the times of {ev_path.name} go backwards")
    i_result = one("result")
    late = [k for k in kinds[i_result + 1 :] if k not in AFTER_RESULT]
    if late:
        raise refuse(f"{ev_path.name} has a '{late[0]}' event after the 'result' event")
    end = events[i_result]
    for key, value in (("status", result.status), ("message", result.message)):
        if not _same(end.get(key), value):
            raise refuse(f"{res_path.name} {key} {value!r} is not the 'result' event's {end.get(key)!r}")
    c = result.corrections
    if c is None:
        return  # a session that ended before its estimate: replay() refuses it with its reason
    i_ident = one("identity")
    ident = {k: v for k, v in events[i_ident].items() if k not in ("event", "t_s")}
    if not _same(ident, meta.get("identity")) or not _same(ident, result.block):
        raise refuse(f"the block identity differs between {ev_path.name}, meta.json and {res_path.name}")
    plan = plan_of(events)
    stages = int(meta["config"]["stages"]) if plan is None else plan.total_stages
    phases = [(i, e.get("phase")) for i, e in enumerate(events) if e["event"] == "phase"]
    want = ["identify", "stream", "align", *(f"stage {k}" for k in range(1, stages + 1)), "review"]
    pos, seen_at = 0, []
    for i, name in phases:
        if pos < len(want) and name == want[pos]:
            seen_at.append(i)
            pos += 1
    if pos < len(want):
        raise refuse(f"{ev_path.name} lacks the phase '{want[pos]}' a finished session has")
    stage_ev = [e for e in events if e["event"] == "stage"]
    if [e.get("index") for e in stage_ev] != list(range(1, stages + 1)):
        got = [e.get("index") for e in stage_ev]
        raise refuse(f"{ev_path.name} has stage events {got}, a finished {stages}-stage session has 1..{stages}")
    win = result.windows
    if kinds.count("aligned") != len(win.align) or len(win.stages) != stages:
        raise refuse(f"the alignments and stages of {ev_path.name} are not the windows in {res_path.name}")
    rstages = result.stages or []
    if len(rstages) != stages:
        raise refuse(f"{res_path.name} lists {len(rstages)} stages, the session ran {stages}")
    for e, r in zip(stage_ev, rstages, strict=True):
        cum = r.cumulative
        if not (_same(e.get("f_b_m_s2"), cum.f_b) and _same(e.get("g_b_rad_s"), cum.g_b)):
            raise refuse(f"stage {e['index']} of {res_path.name} is not its stage event")
    i_review = one("review")
    if i_review < seen_at[-1] or kinds.index("stage") > i_review or i_review > i_result:
        raise refuse(f"the 'review' event of {ev_path.name} is out of order")
    rev_ev, rev = events[i_review], result.review
    go, reasons = (None, None) if rev is None else (rev.go, rev.reasons)
    if not (_same(rev_ev.get("go"), go) and _same(rev_ev.get("reasons"), reasons)):
        raise refuse(f"{res_path.name} review {None if rev is None else rev.to_dict()} is not the 'review' event's")
    to_write = [*c.f_b.to_write.tolist(), *c.g_b.to_write.tolist()]
    items = rev_ev.get("items")
    if not isinstance(items, list) or not all(isinstance(it, dict) for it in items):
        raise refuse(f"the 'review' event of {ev_path.name} has no items")
    if all("written" in it for it in items) and not _same([it["written"] for it in items], to_write):
        raise refuse(f"{res_path.name} corrections to_write are not what the review planned to write")
    writes = [i for i, k in enumerate(kinds) if k in WRITE_EVENTS]
    written = result.written
    if any(not i_review < i < i_result for i in writes):
        raise refuse(f"a write-back event of {ev_path.name} is outside the review … result span")
    if not rev_ev.get("go") and (writes or written is not None):
        raise refuse(f"{res_path.name} reports a write-back after a NO-GO")
    if written is not None:
        w_corr = written.corrections
        if not _same([*w_corr.f_b.tolist(), *w_corr.g_b.tolist()], to_write):
            raise refuse(f"{res_path.name} written.corrections are not what the review planned to write")
    if writes:
        last = events[writes[-1]]
        if written is None:
            raise refuse(f"{res_path.name} has no 'written' block although the session wrote ('{last['event']}')")
        checks: tuple[tuple[str, Any, Any], ...] = (
            ("verified", written.verified, last["event"] in ("written", "folded")),
            ("block_holds", written.block_holds, last.get("holds")),
            ("block_holds_set", written.block_holds_set, last.get("holds_set")),
        )
        for key, got, expect in checks:
            if not _same(got, expect):
                raise refuse(f"{res_path.name} written.{key} {got!r} is not the '{last['event']}' event's {expect!r}")
        holds = written.block_holds
        if last["event"] == "written" and written.block_holds_set == "new" and isinstance(holds, dict):
            f32 = [float(np.float32(x)) for x in to_write]
            if not _same([*holds.get("f_b_m_s2", []), *holds.get("g_b_rad_s", [])], f32):
                raise refuse(f"{res_path.name} says the block holds the new set, but not the values to write")
    if result.status == STATUS_WRITTEN:
        if not rev_ev.get("go") or not writes or written is None or not written.verified:
            raise refuse(f"{res_path.name} says 'written' without a GO and a verified write-back")


def capture_format_of(path: Path) -> str:
    """The format a capture's name gives: ``bin`` (UART) or a CAN one (``log``, ``asc.gz``, ...)."""
    from sinsbench.session.records import CAN_CAPTURE_FORMATS

    name = path.name.lower()
    if name.endswith(".bin"):
        return "bin"
    for fmt in sorted(CAN_CAPTURE_FORMATS, key=len, reverse=True):  # asc.gz before its .gz
        if name.endswith("." + fmt):
            return fmt
    raise RecordError(f"{path}: not a capture sinsbench writes (.bin, or {', '.join(CAN_CAPTURE_FORMATS)})")


def decode_capture(path: Path, layout: list[dict[str, Any]] | None) -> SampleBatch:
    """The sample stream of a capture: UART bytes (``.bin``) or a CAN log in any format python-can's
    ``can.LogReader`` reads by the suffix (``.log``, ``.asc``, ``.blf``, ``.trc``, ``.csv``,
    ``.mf4``, the text ones also ``.gz``)."""
    fmt = capture_format_of(path)
    if fmt == "bin":
        parser = FrameParser()
        imu, _ = parser.feed(path.read_bytes())
        return SequenceTracker().feed(imu)[0]  # repeated and late samples dropped, as the link did

    if not layout:
        raise RecordError(f"{path}: a CAN capture needs the TPDO layout in meta.json")
    asm = PdoAssembler([PdoLayout.from_dict(d) for d in layout])
    try:
        frames = _log_frames(path) if fmt in ("log", "log.gz") else None
        if frames is None:
            frames = _reader_frames(path)
    except ImportError as exc:
        need = exc.name or str(exc)
        raise RecordError(f"{path}: reading a .{fmt} capture needs {need}: pip install 'sinsbench[mf4]'") from None
    except (ValueError, KeyError, IndexError, EOFError, OSError) as exc:
        raise RecordError(f"{path}: python-can cannot read it as .{fmt} ({type(exc).__name__}: {exc})") from None
    return SequenceTracker().feed(asm.feed_frames(*frames))[0]


_CAN_ERR_FLAG = 0x20000000  # an error frame's ID in a .log (can-utils)
Frames = tuple[NDArray[np.int64], NDArray[np.uint8], NDArray[np.int64]]


def _reader_frames(path: Path) -> Frames:
    """The data frames of a capture through python-can's ``can.LogReader`` (any format), as the
    assembler's arrays: CAN-IDs, payloads (n, 8), lengths."""
    import can

    return frame_arrays(
        [
            (msg.arbitration_id, bytes(msg.data))
            for msg in can.LogReader(str(path))
            if not (msg.is_remote_frame or msg.is_error_frame)  # as canopen's listener on the live link
        ]
    )


def _log_frames(path: Path) -> Frames | None:
    """The data frames of a python-can ``.log`` (``.log.gz``) capture parsed in bulk: each line
    ``(timestamp) channel ID#DATA`` (python-can's ``CanutilsLogWriter``), CAN-IDs of 3 hex digits
    (standard) or 8 (extended), remote and error frames left out as the live link's listener
    leaves them; None for a CAN FD frame (then ``can.LogReader`` reads the file)."""
    import gzip

    raw = gzip.decompress(path.read_bytes()) if path.name.lower().endswith(".gz") else path.read_bytes()
    frames = [w[2] for w in map(bytes.split, raw.splitlines()) if len(w) >= 3]
    split = [f.partition(b"#") for f in frames]
    if any(x[2][:1] == b"#" for x in split):
        return None
    ids = np.array([int(x[0], 16) for x in split], np.int64)
    data_frame = np.array([x[2][:1] != b"R" for x in split], bool) & (ids & _CAN_ERR_FLAG == 0)
    ids = ids[data_frame] & 0x1FFFFFFF
    payloads = [x[2] for x, keep in zip(split, data_frame.tolist(), strict=True) if keep]
    lengths = np.array([len(x) // 2 for x in payloads], np.int64)
    data = np.frombuffer(bytes.fromhex(b"".join(x[:16].ljust(16, b"0") for x in payloads).decode()), np.uint8)
    return ids, data.reshape(-1, 8), lengths


def recorded_temperature(folder: Path, key: NDArray[np.int64]) -> NDArray[np.float64]:
    """The temperatures (°C) the session gave the estimator with the samples of ``key``
    (``seq << 32 | time_us``) where the capture carries none (CAN): the record's
    ``temperature.csv`` (:meth:`~sinsbench.session.records.RecordWriter.temperature`); NaN for
    a sample it does not list, all NaN for a record without it (a session before it was kept:
    its estimator had no temperature either)."""
    from sinsbench.session.records import TEMPERATURE_FILE

    out = np.full(key.shape[0], np.nan)
    path = folder / TEMPERATURE_FILE
    if not path.exists():
        return out
    try:
        rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=float)
    except ValueError as exc:
        raise RecordError(f"{path}: not a temperature file sinsbench writes ({exc})") from None
    if rows.size == 0:
        return out
    k = rows[:, 0].astype(np.int64) << 32 | rows[:, 1].astype(np.int64)
    order = np.argsort(key, kind="stable")
    pos = np.searchsorted(key[order], k)
    hit = pos < key.shape[0]
    hit[hit] = key[order][pos[hit]] == k[hit]
    out[order[pos[hit]]] = rows[hit, 2]
    return out


def replay(folder: str | Path) -> Replay:
    """Replay the record in ``folder``; raises RecordError for a record that cannot be trusted
    (RecordMissingError when there is no such folder)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordMissingError(f"no record folder {folder}")
    try:
        return _replay(folder)
    except RecordError:
        raise
    except (KeyError, IndexError, TypeError, ValueError, AttributeError) as exc:
        raise RecordError(
            f"{folder}: the record is malformed ({type(exc).__name__}: {exc}): truncated or tampered"
        ) from None


def plan_of(events: list[dict[str, Any]]) -> Plan | None:
    """The pose plan a session ran, from its ``plan`` event (None: one pose)."""
    ev = next((e for e in events if e.get("event") == "plan"), None)
    if ev is None:
        return None
    try:
        dwells = tuple(
            Dwell(
                None if d["turn_t_rad"] is None else np.asarray(d["turn_t_rad"], float),
                d["turn_sigma_rad"],
                int(d["stages"]),
                str(d["label"]),
            )
            for d in ev["dwells"]
        )
        return Plan(str(ev["name"]), dwells, str(ev.get("description", "")), ev.get("mount_sigma_rad"))
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordError(f"the plan event of the record is malformed: {exc}") from None


def _replay(folder: Path) -> Replay:
    meta = _load(folder, "meta.json")
    raw = _load(folder, "result.json")
    result = SessionResult.from_dict(raw)
    events = read_events(folder)
    verify_events(folder, events, meta, result)
    cap = result.capture
    if cap is None:
        raise RecordError(f"{folder}/result.json names no capture: the session did not record its stream")
    path = folder / cap.file
    if not path.exists():
        raise RecordError(f"{path} is missing")
    size, digest = file_digest(path)
    if size != cap.bytes or digest != cap.sha256:
        raise RecordError(
            f"{path} is not the capture the session wrote ({size} bytes, expected {cap.bytes}; "
            "the digest differs): truncated or tampered"
        )
    c = result.corrections
    if c is None or result.stages is None:
        raise RecordError(f"{folder}: the session ended ({result.status}) before it had an estimate")
    try:
        text = (folder / "coefficients-before.toml").read_text(encoding="utf-8")
        lab = coefficients_from_toml(text, ranges=load_od().ranges)  # what a SINS-R1 accepts
    except (FileNotFoundError, ValueError) as exc:
        raise RecordError(f"{folder}/coefficients-before.toml: {exc}") from None
    s = meta["site"]
    site = Site(
        s["latitude_rad"], s["height_m"], s["azimuth_rad"], np.asarray(s["reference_axis_b"]), s["gravity_m_s2"]
    )
    ident, cfg = meta["identity"], meta["config"]
    stream = decode_capture(path, meta.get("pdo_layout"))
    dv = stream.dv * ident["dv_lsb"]
    dth = stream.dth * ident["dth_lsb"]
    win = result.windows
    if not win.align or not win.stages:
        raise RecordError(f"{folder}/result.json lists no alignment or stage windows")
    key = stream.seq.astype(np.int64) << 32 | stream.time_us.astype(np.int64)
    temp = stream.temperature_c if capture_format_of(path) == "bin" else recorded_temperature(folder, key)

    def locate(w: Window) -> slice:
        first = np.flatnonzero(key == (w.first[0] << 32 | w.first[1]))
        n = w.stop - w.start
        if first.size == 0 or first[0] + n > len(stream):
            raise RecordError(
                f"{path}: the window starting at sequence {w.first[0]} is not in the capture: "
                "truncated or not this session's"
            )
        i = int(first[0])
        if (int(stream.seq[i + n - 1]), int(stream.time_us[i + n - 1])) != w.last:
            raise RecordError(
                f"{path}: the window starting at sequence {w.first[0]} does not end where the "
                "session's did: the capture is not this session's stream"
            )
        return slice(i, i + n)

    plan = plan_of(events)
    notes = []
    wander = None  # the spec the session's estimator was given, from the record (never today's profile)
    if meta.get("wander_spec") is not None:
        try:
            wander = WanderSpec.from_dict(meta["wander_spec"])
        except (KeyError, TypeError, ValueError) as exc:
            raise RecordError(f"{folder}/meta.json wander_spec is malformed ({exc}): truncated or tampered") from None
    else:
        notes.append(
            "the record carries no specified bias wander (meta.json wander_spec: written before sessions carried "
            "it): replayed with none specified, as such a session ran"
        )
    est = make_estimator(
        cfg.get("estimator", "paper"),
        lab,
        site,
        1.0 / ident["rate_hz"],
        Countdown(cfg["stages"] if plan is None else plan.total_stages, cfg["stage_seconds"], cfg["mark_seconds"]),
        (ident["dv_lsb"], ident["dth_lsb"]),
        plan=plan,
        wander=wander,
        gyro_prior=recorded_gyro_prior(cfg.get("gyro_prior"), folder),
        accel_prior=_recorded_accel_prior(cfg.get("accel_prior"), folder),
        prior_check=cfg.get("prior") == "history",
    )
    aligned = None
    stage_results = []
    gyro_turns = {  # the turn each pose's slew measured, by the pose (0-based)
        int(e["dwell"]) - 1: MeasuredTurn.from_dict(e["gyro_turn"])
        for e in events
        if e.get("event") == "turned" and e.get("gyro_turn") is not None
    }
    begins = (
        {}
        if plan is None
        else {  # stage index (0-based) → the dwell that begins there
            sum(d.stages for d in plan.dwells[:i]): d for i, d in enumerate(plan.dwells) if i > 0
        }
    )
    for k, w in enumerate(win.stages):
        if k in begins:  # a plan's next pose, as the session began it after the turn its gyros measured
            i_dwell = plan.dwells.index(begins[k]) if plan is not None else -1
            est.next_dwell(begins[k], gyro_turns.get(i_dwell))
        if w.align != aligned:  # the stage was run on this alignment (a bump makes the session align again)
            if w.align is None:
                raise RecordError(f"{folder}/result.json: a stage window names no alignment window")
            s_al = locate(win.align[w.align])
            est.align(dv[s_al], dth[s_al], temp[s_al])
            aligned = w.align
        s_st = locate(w)
        stage_results.append(est.run_stage(dv[s_st], dth[s_st], temp[s_st]))
    out = est.result()
    if (raw.get("scale_factors") or {}).get("f_b") == "bias only" and isinstance(out, PlanEstimate):
        out = out.with_scale_written()  # the session wrote the S± into 0x2100: f_b the bias alone
    differences = []
    for label, replayed, reported in (
        ("f_b σ", out.f_sigma_b, c.f_b.sigma),
        ("g_b σ", out.g_sigma_b, c.g_b.sigma),
        ("f_b observability", out.f_observable_b, c.f_b.observable),
        ("g_b observability", out.g_observable_b, c.g_b.observable),
    ):
        if not np.array_equal(np.asarray(replayed, dtype=float), np.asarray(reported, dtype=float), equal_nan=True):
            differences.append(f"{label}: replayed {np.asarray(replayed).tolist()}, reported {reported.tolist()}")
    if "temperature_term" in raw and raw["temperature_term"] != out.temperature_term:
        differences.append(f"temperature term: replayed {out.temperature_term!r}, reported {raw['temperature_term']!r}")
    for k, (st, rep) in enumerate(zip(stage_results, result.stages, strict=True), start=1):
        if not (
            np.array_equal(st.cumulative.f_b, rep.cumulative.f_b)
            and np.array_equal(st.cumulative.g_b, rep.cumulative.g_b)
        ):
            differences.append(f"stage {k}'s cumulative corrections")
    return Replay(out, c.f_b.value, c.g_b.value, len(stream), tuple(differences), wander, tuple(notes))
