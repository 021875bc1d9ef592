"""Re-running a session's estimate from its record: decode the raw capture exactly as the link
did, take the same windows, run the same estimator, compare with what the session reported.

A record whose capture is missing, shorter or different from what ``result.json`` says (size and
SHA-256), or whose windows do not fit the decoded stream, is refused with a clear message.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .coefficients import CoefficientSet
from .estimators import make_estimator
from .paper_estimator import Estimate, PaperConfig
from .protocol.pdo import PdoAssembler, PdoLayout, rows_to_batch
from .protocol.samples import SampleBatch, SequenceTracker
from .protocol.uart_framing import FrameParser
from .records import file_digest
from .site import Site


class RecordError(ValueError):
    """The record cannot be replayed (missing, truncated, tampered, inconsistent)."""


@dataclass(frozen=True)
class Replay:
    """A replayed estimate next to what the session reported."""

    estimate: Estimate
    reported_f_b: np.ndarray
    reported_g_b: np.ndarray
    samples: int

    @property
    def identical(self) -> bool:
        """The same corrections, to the last bit."""
        c = self.estimate.corrections
        return bool(np.array_equal(c.f_b, self.reported_f_b) and np.array_equal(c.g_b, self.reported_g_b))


def _load(folder: Path, name: str) -> dict[str, Any]:
    p = folder / name
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordError(f"{folder} is not a complete session record: {name} is missing") from None
    except json.JSONDecodeError as exc:
        raise RecordError(f"{p} is damaged (not valid JSON: {exc})") from None


def decode_capture(path: Path, layout: list[dict[str, Any]] | None) -> SampleBatch:
    """The sample stream of a capture: UART bytes (``.bin``) or a python-can log (``.log``)."""
    if path.suffix == ".bin":
        parser = FrameParser()
        imu, _ = parser.feed(path.read_bytes())
        return SequenceTracker().feed(imu)[0]  # repeated and late samples dropped, as the link did
    import can

    if not layout:
        raise RecordError(f"{path}: a CAN capture needs the TPDO layout in meta.json")
    asm = PdoAssembler([PdoLayout.from_dict(d) for d in layout])
    rows = []
    for msg in can.LogReader(str(path)):
        row = asm.feed(msg.arbitration_id, bytes(msg.data))
        if row is not None:
            rows.append(row)
    return SequenceTracker().feed(rows_to_batch(rows))[0]


def replay(folder: str | Path) -> Replay:
    """Replay the record in ``folder``; raises RecordError for a record that cannot be trusted."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordError(f"no record folder {folder}")
    meta = _load(folder, "meta.json")
    result = _load(folder, "result.json")
    cap = result.get("capture")
    if not cap:
        raise RecordError(f"{folder}/result.json names no capture: the session did not record its stream")
    path = folder / cap["file"]
    if not path.exists():
        raise RecordError(f"{path} is missing")
    size, digest = file_digest(path)
    if size != cap["bytes"] or digest != cap["sha256"]:
        raise RecordError(
            f"{path} is not the capture the session wrote ({size} bytes, expected {cap['bytes']}; "
            "the digest differs): truncated or tampered"
        )
    if "corrections" not in result:
        raise RecordError(f"{folder}: the session ended ({result.get('status')}) before it had an estimate")
    try:
        lab = CoefficientSet.from_toml((folder / "coefficients-before.toml").read_text(encoding="utf-8"))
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
    win = result["windows"]
    if not win.get("align") or not win.get("stages"):
        raise RecordError(f"{folder}/result.json lists no alignment or stage windows")
    key = stream.seq.astype(np.int64) << 32 | stream.time_us.astype(np.int64)

    def locate(w: dict[str, Any]) -> slice:
        first = np.flatnonzero(key == (w["first"][0] << 32 | w["first"][1]))
        n = w["stop"] - w["start"]
        if first.size == 0 or first[0] + n > len(stream):
            raise RecordError(
                f"{path}: the window starting at sequence {w['first'][0]} is not in the capture: "
                "truncated or not this session's"
            )
        i = int(first[0])
        if [int(stream.seq[i + n - 1]), int(stream.time_us[i + n - 1])] != w["last"]:
            raise RecordError(
                f"{path}: the window starting at sequence {w['first'][0]} does not end where the "
                "session's did: the capture is not this session's stream"
            )
        return slice(i, i + n)

    est = make_estimator(
        cfg.get("estimator", "paper"),
        lab,
        site,
        1.0 / ident["rate_hz"],
        PaperConfig(cfg["stages"], cfg["stage_seconds"], cfg["mark_seconds"]),
    )
    aligned = None
    for w in win["stages"]:
        if w["align"] != aligned:  # the stage was run on this alignment (a bump makes the session align again)
            s_al = locate(win["align"][w["align"]])
            est.align(dv[s_al], dth[s_al])
            aligned = w["align"]
        s_st = locate(w)
        est.run_stage(dv[s_st], dth[s_st])
    c = result["corrections"]
    return Replay(est.result(), np.asarray(c["f_b"]["value_m_s2"]), np.asarray(c["g_b"]["value_rad_s"]), len(stream))
