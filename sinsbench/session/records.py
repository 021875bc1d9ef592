"""The session record: a folder that is written as the session goes, flushed, never left
truncated and unreadable.

* ``meta.json``: what ran (link, profile, site, configuration, identity), written at the start;
* ``events.jsonl``: one JSON object per line, flushed line by line;
* ``capture.bin`` (UART: the raw bytes as received) or ``capture.<format>`` (CAN: every frame on
  the bus, in the format its suffix names, ``log`` by default: :data:`CAN_CAPTURE_FORMATS`;
  written by :class:`~sinsbench.session.can_capture.CanCapture`);
* ``coefficients-before.toml`` / ``coefficients-after.toml`` and ``corrections-*.json``, and the
  block's ``as-found.dcf`` / ``as-left.dcf`` (CiA 306: its EDS with the values read);
* ``result.json``: the outcome, with the capture's size and SHA-256 so a replay can refuse a
  truncated or tampered record (and, where the capture failed while writing, why).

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
from typing import IO, TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sinsbench.core.coefficients import CoefficientSet, Corrections
    from sinsbench.core.site import Site

CAN_CAPTURE_FORMATS: dict[str, str] = {
    "log": "can-utils candump log (1 µs)",
    "asc": "Vector ASCII (1 µs, relative to the measurement's start)",
    "blf": "Vector binary logging format (1 ns; compressed itself)",
    "trc": "PEAK trace 2.1 (1 µs)",
    "csv": "python-can CSV (the timestamp's every digit)",
    "mf4": "ASAM MDF 4 (asammdf: pip install 'sinsbench[mf4]')",
    "log.gz": "candump log, gzip",
    "asc.gz": "ASC, gzip",
    "trc.gz": "TRC, gzip",
    "csv.gz": "CSV, gzip",
}
"""The CAN capture formats (``capture.<format>``, written as python-can's ``can.Logger`` writes
them, ``log`` and ``log.gz`` a batch at a time, and read by ``can.LogReader``, both choosing by
the suffix) and the timestamp resolution each keeps, as the
round-trip tests check it (tests/test_can_captures.py). BLF compresses itself (no ``blf.gz``)."""
CAN_CAPTURE_DEFAULT = "log"
DCF_NAMES = {"before": "as-found.dcf", "after": "as-left.dcf"}
"""The block's configuration as CiA 306 DCFs, beside ``coefficients-before/after.toml``."""


TEMPERATURE_FILE = "temperature.csv"
"""The record's file of the temperatures given to the estimator where the capture has none (CAN)."""


def check_capture_format(fmt: str) -> str:
    """``fmt`` as a CAN capture format (a leading dot and the case ignored); ValueError naming
    ``--capture-format`` and the formats, and for ``mf4`` without asammdf what to install."""
    f = fmt.strip().lower().lstrip(".")
    if f not in CAN_CAPTURE_FORMATS:
        hint = " (BLF compresses itself: use blf)" if f == "blf.gz" else ""
        raise ValueError(f"--capture-format {fmt!r}: not one of {', '.join(CAN_CAPTURE_FORMATS)}{hint}")
    if f == "mf4":
        import importlib.util

        if importlib.util.find_spec("asammdf") is None:
            raise ValueError("--capture-format mf4 needs asammdf: pip install 'sinsbench[mf4]'")
    return f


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
    identity: dict[str, Any] | None,
    pdo_layout: list[dict[str, Any]],
    wander_spec: dict[str, float] | None = None,
) -> dict[str, Any]:
    """``meta.json``: what ran — sinsbench's version, how the link was opened, the profile's file,
    the site (SI: rad, m, m/s²; the azimuth null when gyrocompassing), the session's
    configuration, the block's identity (None before it was read), (CANopen) the TPDO layout a
    replay decodes with, and the block's specified bias wander the estimator was given (``wander_spec``: the profile's
    ``[noise]`` as :meth:`~sinsbench.core.allan.WanderSpec.to_dict`, SI; a replay uses it, not
    today's profile)."""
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
        **({} if wander_spec is None else {"wander_spec": wander_spec}),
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
        self._meta: dict[str, Any] = {}
        self.can_logger: Any = None  # the CAN capture (can_capture.CanCapture)
        self.capture_error: str | None = None
        """Why the CAN capture stopped writing before the record closed (None: it did not)."""

    # --- pieces ----------------------------------------------------------------------------
    def meta(self, obj: dict[str, Any]) -> None:
        self._meta = obj  # what the DCFs are made of (identity, layout, link, profile)
        write_json_atomic(self.folder / "meta.json", {"started_utc": self.started_utc, **obj, **self.meta_extra})

    def event(self, obj: dict[str, Any]) -> None:
        """Append one event line and flush it to the file."""
        self._events.write(json.dumps(obj, default=jsonable) + "\n")
        self._events.flush()

    def temperature(self, seq: Any, time_us: Any, temperature_c: Any) -> None:
        """Append samples' temperatures (°C, as the link gave them to the estimator) to
        ``temperature.csv`` (``seq,time_us,temperature_c``, exact decimal floats, ``nan`` where
        none): what a CAN capture does not carry, for the replay."""
        import numpy as np

        path = self.folder / TEMPERATURE_FILE
        new = not path.exists()
        with path.open("a", encoding="utf-8") as f:
            if new:
                f.write("seq,time_us,temperature_c\n")
            values, which = np.unique(np.asarray(temperature_c, np.float64), return_inverse=True)
            text = [repr(float(c)) for c in values]  # the few values polled, each made text once
            rows = zip(np.asarray(seq).tolist(), np.asarray(time_us).tolist(), which.ravel().tolist(), strict=True)
            f.write("".join([f"{q},{t},{text[c]}\n" for q, t, c in rows]))

    def coefficients(self, tag: str, cs: CoefficientSet, corrections: Corrections, stamp: int, apply: int) -> None:
        """``coefficients-<tag>.toml`` and ``corrections-<tag>.json``."""
        path = self.folder / f"coefficients-{tag}.toml"
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(cs.to_toml(), encoding="utf-8")
        os.replace(tmp, path)
        write_json_atomic(
            self.folder / f"corrections-{tag}.json", {**corrections_dict(corrections), "stamp": stamp, "apply": apply}
        )
        if tag in DCF_NAMES:
            try:
                self.dcf(tag, cs, corrections, stamp, apply)
            except Exception as exc:  # the DCF is for other tools: never the session's failure
                self.event({"event": "warning", "message": f"{DCF_NAMES[tag]} not written: {exc}"})

    def dcf(self, tag: str, cs: CoefficientSet, corrections: Corrections, stamp: int, apply: int) -> Path:
        """``as-found.dcf`` (tag ``before``) or ``as-left.dcf`` (``after``): the block's EDS with
        the values the session read (:mod:`sinsbench.files.dcf`)."""
        from sinsbench.files.dcf import block_values, dcf_text, identity_values, layout_values
        from sinsbench.files.device_profile import load_profile

        meta = self._meta
        ident = dict(meta.get("identity") or {})
        if tag != "before":  # 0x2400 was read as the session began: after a fold it is not what it was
            for k in ("lab_date", "coefficient_revision", "coefficient_crc", "power_on_count"):
                ident.pop(k, None)
        profile = load_profile(meta["profile"]) if meta.get("profile") else load_profile()
        link = meta.get("link") or {}
        values = {
            **identity_values(ident, profile.objects),
            **layout_values(meta.get("pdo_layout") or [], profile.objects),
            **block_values(
                cs.accel_od(), cs.gyro_od(), corrections.f_b, corrections.g_b, stamp, apply, profile.objects
            ),
        }
        what = "as found when the session began" if tag == "before" else "as left when the session ended"
        text = dcf_text(
            profile.eds,
            values,
            int(link.get("node_id") or profile.can_node_id),
            link.get("bitrate") or (profile.can_bitrate if link.get("kind") == "canopen" else None),
            f"{ident.get('name', profile.device_name)} serial {ident.get('serial', '?')}",
            f"{profile.name} serial {ident.get('serial', '?')}, {what} (sinsbench record {self.folder.name})",
        )
        path = self.folder / DCF_NAMES[tag]
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
        return path

    def open_capture(self, kind: str, fmt: str | None = None) -> Any:
        """Start the raw capture of a link of ``kind`` (``uart``, or ``canopen``/``can``); returns
        what the link's ``start_capture`` takes. UART: ``capture.bin``, the bytes as received (no
        ``fmt``). CAN: ``capture.<fmt>``, a :class:`~sinsbench.session.can_capture.CanCapture`
        (``fmt`` one of :data:`CAN_CAPTURE_FORMATS`, default ``log``)."""
        if kind == "uart":
            if fmt not in (None, "bin"):
                raise ValueError(f"--capture-format {fmt}: a UART capture is the raw bytes (capture.bin)")
            return self._open_uart_capture()
        if kind not in ("canopen", "can"):
            raise ValueError(f"no capture for a link of kind {kind!r}")
        return self._open_can_capture(check_capture_format(fmt or CAN_CAPTURE_DEFAULT))

    def open_uart_capture(self) -> Any:
        """``open_capture("uart")``."""
        return self.open_capture("uart")

    def open_can_capture(self, fmt: str | None = None) -> Any:
        """``open_capture("canopen", fmt)``."""
        return self.open_capture("canopen", fmt)

    def _open_uart_capture(self) -> Any:
        self.capture_path = self.folder / "capture.bin"
        self._raw = self.capture_path.open("ab")

        def sink(data: bytes) -> None:
            with self._raw_lock:
                if self._raw is not None:
                    self._raw.write(data)

        return sink

    def _open_can_capture(self, fmt: str) -> Any:
        from sinsbench.session.can_capture import CanCapture

        self.capture_path = self.folder / f"capture.{fmt}"
        self.can_logger = CanCapture(self.capture_path)
        return self.can_logger

    def flush(self) -> None:
        """Push what was captured to the file (called every few tenths of a second)."""
        with self._raw_lock:
            if self._raw is not None:
                self._raw.flush()
        if self.can_logger is not None:
            self.can_logger.flush()
            self._capture_failed()

    def _capture_failed(self) -> None:
        """Say once, as a warning event, that the CAN capture failed (:attr:`capture_error`)."""
        error = getattr(self.can_logger, "error", None)
        if error and self.capture_error is None:
            self.capture_error = error
            name = self.capture_path.name if self.capture_path is not None else "the capture"
            self.event({"event": "warning", "message": f"{name} stopped being written: {error}"})

    def result(self, obj: dict[str, Any]) -> None:
        """Close the capture and write ``result.json`` with the capture's size and digest."""
        self.close_capture()
        if self.capture_path is not None and self.capture_path.exists():
            size, digest = file_digest(self.capture_path)
            capture = {"file": self.capture_path.name, "bytes": size, "sha256": digest}
            if self.capture_error is not None:  # the file ends where the capture failed
                capture["error"] = self.capture_error
            obj = {**obj, "capture": capture}
        write_json_atomic(self.folder / "result.json", obj)

    def close_capture(self) -> None:
        with self._raw_lock:
            if self._raw is not None:
                self._raw.close()
                self._raw = None
        if self.can_logger is not None:
            self.can_logger.stop()  # the frames the link still holds first
            self._capture_failed()
            self.can_logger = None

    def close(self) -> None:
        self.close_capture()
        if not self._events.closed:
            self._events.close()
