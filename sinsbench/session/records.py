"""The session record: a folder that is written as the session goes, flushed, never left
truncated and unreadable.

* ``meta.json``: what ran (link, profile, site, configuration, identity), written at the start;
* ``events.jsonl``: one JSON object per line, flushed line by line;
* ``capture.bin`` (UART: the raw bytes as received) or ``capture.log`` (CAN: a python-can log);
* ``coefficients-before.toml`` / ``coefficients-after.toml`` and ``corrections-*.json``;
* ``result.json``: the outcome, with the capture's size and SHA-256 so a replay can refuse a
  truncated or tampered record.

JSON files are written whole to a temporary name, synced and renamed, so a reader never sees
half of one.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
import time
from pathlib import Path
from typing import IO, Any

from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.site import Site


def default_record_dir(serial: int | str = "block", root: str | Path = "records") -> Path:
    """``records/<UTC time>-<serial>``: a new folder per session."""
    return Path(root) / f"{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-{serial}"


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON to ``path`` so that it is either the old file or the whole new one."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        json.dump(obj, fh, indent=2, sort_keys=False, default=jsonable)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def jsonable(x: Any) -> Any:
    """``json.dumps(default=...)`` for numpy arrays and scalars and paths."""
    import numpy as np

    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-serialisable: {type(x).__name__}")


def corrections_dict(c: Corrections) -> dict[str, list[float]]:
    """``{"f_b_m_s2": [...], "g_b_rad_s": [...]}``."""
    return {"f_b_m_s2": [float(x) for x in c.f_b], "g_b_rad_s": [float(x) for x in c.g_b]}


def session_meta(
    version: str,
    link: dict[str, Any],
    profile: Path,
    site: Site,
    config: dict[str, Any],
    identity: dict[str, Any],
    pdo_layout: list[dict[str, Any]],
) -> dict[str, Any]:
    """``meta.json``: what ran — sinsbench's version, how the link was opened, the profile's file,
    the site (SI: rad, m, m/s²; the azimuth null when gyrocompassing), the session's
    configuration, the block's identity and (CANopen) the TPDO layout a replay decodes with."""
    return {
        "sinsbench": version,
        "link": link,
        "profile": str(profile),
        "site": {
            "latitude_rad": site.latitude_rad,
            "height_m": site.height_m,
            "azimuth_rad": site.azimuth_rad,
            "reference_axis_b": site.reference_axis_b,
            "gravity_m_s2": site.gravity_m_s2,
        },
        "config": config,
        "identity": identity,
        "pdo_layout": pdo_layout,
    }


def file_digest(path: Path) -> tuple[int, str]:
    """(size in bytes, SHA-256 hex) of a file."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return path.stat().st_size, h.hexdigest()


class RecordWriter:
    """Writes one session's record folder (created if missing; refused if it holds a result)."""

    def __init__(self, folder: str | Path, meta_extra: dict[str, Any] | None = None) -> None:
        self.folder = Path(folder)
        self.started_utc = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        self.meta_extra = dict(meta_extra or {})  # the operator's name and notes, say: kept in meta.json
        self.folder.mkdir(parents=True, exist_ok=True)
        if (self.folder / "result.json").exists():
            raise FileExistsError(f"{self.folder} already holds a session record: choose another --record folder")
        self._events = (self.folder / "events.jsonl").open("a", encoding="utf-8")
        self._raw: IO[bytes] | None = None
        self._raw_lock = threading.Lock()
        self.capture_path: Path | None = None
        self.can_logger: Any = None  # a python-can Logger while capturing

    # --- pieces ----------------------------------------------------------------------------
    def meta(self, obj: dict[str, Any]) -> None:
        write_json_atomic(self.folder / "meta.json", {"started_utc": self.started_utc, **obj, **self.meta_extra})

    def event(self, obj: dict[str, Any]) -> None:
        """Append one event line and flush it to the file."""
        self._events.write(json.dumps(obj, default=jsonable) + "\n")
        self._events.flush()

    def coefficients(self, tag: str, cs: CoefficientSet, corrections: Corrections, stamp: int, apply: int) -> None:
        """``coefficients-<tag>.toml`` and ``corrections-<tag>.json``."""
        path = self.folder / f"coefficients-{tag}.toml"
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(cs.to_toml(), encoding="utf-8")
        os.replace(tmp, path)
        write_json_atomic(
            self.folder / f"corrections-{tag}.json", {**corrections_dict(corrections), "stamp": stamp, "apply": apply}
        )

    def open_uart_capture(self) -> Any:
        """Start ``capture.bin``; returns the sink to give the UART link."""
        self.capture_path = self.folder / "capture.bin"
        self._raw = self.capture_path.open("ab")

        def sink(data: bytes) -> None:
            with self._raw_lock:
                if self._raw is not None:
                    self._raw.write(data)

        return sink

    def open_can_capture(self) -> Any:
        """Start ``capture.log`` (python-can's canutils log); returns the listener for the link."""
        import can

        self.capture_path = self.folder / "capture.log"
        self.can_logger = can.Logger(str(self.capture_path))
        return self.can_logger

    def flush(self) -> None:
        """Push what was captured to the file (called every few tenths of a second)."""
        with self._raw_lock:
            if self._raw is not None:
                self._raw.flush()
        if self.can_logger is not None:
            fh = getattr(self.can_logger, "file", None)
            if fh is not None:
                fh.flush()

    def result(self, obj: dict[str, Any]) -> None:
        """Close the capture and write ``result.json`` with the capture's size and digest."""
        self.close_capture()
        if self.capture_path is not None and self.capture_path.exists():
            size, digest = file_digest(self.capture_path)
            obj = {**obj, "capture": {"file": self.capture_path.name, "bytes": size, "sha256": digest}}
        write_json_atomic(self.folder / "result.json", obj)

    def close_capture(self) -> None:
        with self._raw_lock:
            if self._raw is not None:
                self._raw.close()
                self._raw = None
        if self.can_logger is not None:
            self.can_logger.stop()
            self.can_logger = None

    def close(self) -> None:
        self.close_capture()
        if not self._events.closed:
            self._events.close()
