"""One stored session (plain data, no I/O) and how a finished record folder becomes one.

The live hook after a session and ``sinsbench history import`` share :func:`entry_from_record`:
the record folder (``meta.json``, ``events.jsonl``, ``result.json``, the capture) is the one
source. The record's digest — SHA-256 over ``meta.json``, ``events.jsonl`` and ``result.json``
(which carries the capture's own SHA-256) — is the key that makes an import idempotent: the same
session imported twice, or from a moved or copied folder, is stored once.
"""

from __future__ import annotations

import calendar
import hashlib
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sinsbench.errors import RecordError

KINDS = ("f_b", "g_b")
"""The corrections, in the record's order: accelerometer bias (m/s²) and gyro bias (rad/s)."""
AXES = "XYZ"
_UNIT = {"f_b": "m_s2", "g_b": "rad_s"}


class RecordUnreadableError(RecordError):
    """A record folder that cannot be stored (no result.json, bad JSON): the message names the file."""


@dataclass(frozen=True)
class Correction:
    """One correction of a session, one body axis, SI (m/s² for ``f_b``, rad/s for ``g_b``).

    Attributes:
        kind: ``f_b`` or ``g_b``; axis: 0, 1, 2 (X, Y, Z).
        value, sigma: the estimate and its 1σ.
        observable: whether the pose observed this axis.
        to_write: what the review planned to write on this axis (None: nothing planned).
    """

    kind: str
    axis: int
    value: float
    sigma: float
    observable: bool
    to_write: float | None = None

    @property
    def name(self) -> str:
        """``g_b Y`` and the like, as the review names it."""
        return f"{self.kind} {AXES[self.axis]}"


@dataclass(frozen=True)
class SessionEntry:
    """A finished session as the history keeps it.

    Attributes:
        digest: SHA-256 hex of the record (the key; see the module doc).
        serial: the block's serial (0x1018:4) as text, None when the session never read it.
        started_utc: ISO-8601 UTC (``2026-12-13T21:11:20Z``); started_s: the same, UNIX seconds.
        status: ``written``, ``no-go``, ``aborted``, ``unverified`` or ``link-error``.
        message: the outcome in words; estimator: ``batch`` or ``paper``.
        identity: the block's identity as read (name, vendor, product, revision, serial, LSBs,
            coefficient revision and CRC, lab date, power-on count).
        site: latitude_rad, height_m, azimuth_rad, gravity_m_s2 (as the record's meta.json).
        pose_up_b: the measured up direction, body axes (unit vector), None if never measured.
        temperature_c: the block's mean temperature during the session, °C, None where the
            record does not carry it (a CAN capture carries no temperature).
        review_go, review_reasons: the review's verdict (None: no review was made).
        written: the result's ``written`` object (what was written, verified, what the block holds).
        verified: whether the write was verified; block_holds_set: ``new``/``old``/``none``/``unknown``.
        record_path: where the record folder was when stored.
        operator, notes, link_kind: from the record (``link_kind`` "virtual uart", say, for a
            virtual block's).
        corrections: one :class:`Correction` per kind and axis (empty: no estimate was made).
    """

    digest: str
    serial: str | None
    started_utc: str
    started_s: float
    status: str
    message: str = ""
    estimator: str | None = None
    identity: dict[str, Any] = field(default_factory=dict)
    site: dict[str, Any] = field(default_factory=dict)
    pose_up_b: list[float] | None = None
    temperature_c: float | None = None
    review_go: bool | None = None
    review_reasons: list[str] = field(default_factory=list)
    written: dict[str, Any] | None = None
    verified: bool | None = None
    block_holds_set: str | None = None
    record_path: str = ""
    operator: str | None = None
    notes: str | None = None
    link_kind: str | None = None
    corrections: tuple[Correction, ...] = ()

    @property
    def virtual(self) -> bool:
        """Whether the session ran on a virtual block (its record says so: ``link_kind`` "virtual …")."""
        return (self.link_kind or "").startswith("virtual")

    @property
    def coefficient_crc(self) -> int | None:
        """The CRC of the lab set the session's estimate is relative to (a new set: a new baseline)."""
        v = self.identity.get("coefficient_crc")
        return int(v) if isinstance(v, int) else None

    def correction(self, kind: str, axis: int) -> Correction | None:
        for c in self.corrections:
            if c.kind == kind and c.axis == axis:
                return c
        return None


def record_digest(folder: Path) -> str:
    """SHA-256 hex over the record's meta.json, events.jsonl and result.json (each present one's
    name and bytes): the same record anywhere has the same digest."""
    h = hashlib.sha256()
    for name in ("meta.json", "events.jsonl", "result.json"):
        p = folder / name
        if p.is_file():
            data = p.read_bytes()
            h.update(f"{name}\0{len(data)}\0".encode())
            h.update(data)
    return h.hexdigest()


def _load_json(path: Path) -> dict[str, Any]:
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordUnreadableError(
            f"{path}: missing (not a finished session record: the session never wrote its result)"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RecordUnreadableError(f"{path}: not readable JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise RecordUnreadableError(f"{path}: expected a JSON object, got {type(obj).__name__}")
    return obj


def _events(folder: Path) -> list[dict[str, Any]]:
    """The parseable events (a torn last line is skipped: the history takes what it can)."""
    out: list[dict[str, Any]] = []
    try:
        text = (folder / "events.jsonl").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return out
    for line in text.splitlines():
        try:
            ev = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(ev, dict):
            out.append(ev)
    return out


def _utc_to_s(s: str) -> float:
    return float(calendar.timegm(time.strptime(s, "%Y-%m-%dT%H:%M:%SZ")))


def _started(folder: Path, meta: dict[str, Any]) -> str:
    """meta.json's ``started_utc``; else the folder name's ``YYYYmmddTHHMMSSZ``; else result.json's mtime."""
    s = meta.get("started_utc")
    if isinstance(s, str):
        try:
            _utc_to_s(s)
            return s
        except ValueError:
            pass
    m = re.match(r"(\d{8}T\d{6}Z)", folder.name)
    if m:
        t = time.strptime(m.group(1), "%Y%m%dT%H%M%SZ")
        return time.strftime("%Y-%m-%dT%H:%M:%SZ", t)
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime((folder / "result.json").stat().st_mtime))


def _temperature(folder: Path, result: dict[str, Any], meta: dict[str, Any]) -> float | None:
    """Mean block temperature, °C: a ``temperature_c`` the record states, else the UART capture's
    frames (they carry it); a CAN capture does not."""
    for src in (result, meta):
        v = src.get("temperature_c")
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
    cap = result.get("capture") or {}
    path = folder / str(cap.get("file", "capture.bin"))
    if path.suffix != ".bin" or not path.is_file():
        return None
    try:
        import numpy as np

        from sinsbench.protocol.uart_framing import FrameParser

        imu, _ = FrameParser().feed(path.read_bytes())
        t = np.asarray(imu.temperature_c, dtype=float)
        t = t[np.isfinite(t)]
        return float(t.mean()) if t.size else None
    except Exception:  # the temperature is a nicety: a capture it cannot read does not stop the import
        return None


def _corrections(result: dict[str, Any]) -> tuple[Correction, ...]:
    c = result.get("corrections")
    if not isinstance(c, dict):
        return ()
    out = []
    for kind in KINDS:
        d = c.get(kind) or {}
        u = _UNIT[kind]
        vals, sig, obs = d.get(f"value_{u}"), d.get(f"sigma_{u}"), d.get("observable")
        tw = d.get(f"to_write_{u}")
        if not (isinstance(vals, list) and isinstance(sig, list) and isinstance(obs, list)):
            continue
        for i in range(min(3, len(vals), len(sig), len(obs))):
            w = tw[i] if isinstance(tw, list) and i < len(tw) else None
            to_write = None if w is None else float(w)
            out.append(Correction(kind, i, float(vals[i]), float(sig[i]), bool(obs[i]), to_write))
    return tuple(out)


def entry_from_record(folder: str | Path) -> SessionEntry:
    """Read a finished record folder into a :class:`SessionEntry`.

    Raises:
        RecordUnreadableError: no folder, no ``result.json``, or one that is not JSON (named).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordUnreadableError(f"{folder}: not a session record folder")
    result = _load_json(folder / "result.json")
    meta = _load_json(folder / "meta.json") if (folder / "meta.json").is_file() else {}
    status = result.get("status")
    if not isinstance(status, str):
        raise RecordUnreadableError(f"{folder / 'result.json'}: no 'status'")
    identity = result.get("block") or meta.get("identity") or {}
    if not isinstance(identity, dict):
        identity = {}
    serial = identity.get("serial")
    pose = next((ev for ev in _events(folder) if ev.get("event") == "pose"), None)
    rev = result.get("review") if isinstance(result.get("review"), dict) else None
    written = result.get("written") if isinstance(result.get("written"), dict) else None
    started = _started(folder, meta)
    link = meta.get("link") if isinstance(meta.get("link"), dict) else {}
    site = meta.get("site") if isinstance(meta.get("site"), dict) else {}
    up = pose.get("up_b") if pose else None
    kind = (link or {}).get("kind")
    return SessionEntry(
        digest=record_digest(folder),
        serial=None if serial is None else str(serial),
        started_utc=started,
        started_s=_utc_to_s(started),
        status=status,
        message=str(result.get("message", "")),
        estimator=result.get("estimator") or (meta.get("config") or {}).get("estimator"),
        identity=identity,
        site=dict(site or {}),
        pose_up_b=[float(x) for x in up] if isinstance(up, list) else None,
        temperature_c=_temperature(folder, result, meta),
        review_go=None if rev is None else bool(rev.get("go")),
        review_reasons=[str(r) for r in (rev or {}).get("reasons", [])],
        written=written,
        verified=None if written is None else bool(written.get("verified")),
        block_holds_set=None if written is None else written.get("block_holds_set"),
        record_path=str(folder.resolve()),
        operator=meta.get("operator"),
        notes=meta.get("notes"),
        link_kind=f"virtual {kind}" if meta.get("virtual_block") else kind,
        corrections=_corrections(result),
    )
