"""The CAN capture of a session record: every frame on the bus written to ``capture.<format>`` in
a thread of its own (:class:`CanCapture`). The CANopen link hands it the frames it drains, a
batch at a time as arrays (:meth:`CanCapture.write_frames`); the default format, python-can's
candump ``.log`` (and ``.log.gz``), is then written a batch at a time in numpy, line for line
what python-can's ``CanutilsLogWriter`` writes (:class:`CandumpText`); every other format goes
through the writer python-can's ``can.Logger`` picks by the suffix, one ``Message`` a frame. It is
also a python-can listener (one frame at a time), for a caller that puts it on a Notifier."""

from __future__ import annotations

import gzip
import io
import math
import queue
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["BULK_FORMATS", "CanCapture", "CandumpText"]

BULK_FORMATS = ("log", "log.gz")
"""The capture formats written a batch at a time (python-can's candump log, plain or gzip)."""

_FEW = 16
"""Batches of at most this many frames are written by python-can's own writer, frame by frame."""
_HEX = np.frombuffer("".join(f"{i:02X}" for i in range(256)).encode(), np.uint16)  # a byte's two digits
_ID3 = np.frombuffer("".join(f"{i:03X}" for i in range(0x800)).encode(), np.uint8).reshape(0x800, 3)
_D3 = np.frombuffer("".join(f"{i:03d}" for i in range(1000)).encode(), np.uint8).reshape(1000, 3)


def _log_channel(channel: Any) -> str:
    """The channel as python-can's candump writer puts it in a line."""
    channel = "vcan0" if channel is None else channel
    if isinstance(channel, int) or (isinstance(channel, str) and channel.isdigit()):
        return f"can{channel}"
    return f"{channel}"


def _micros(ts: NDArray[np.float64], whole: NDArray[np.float64]) -> NDArray[np.int64]:
    """The microseconds of ``ts`` (s, finite, >= 0) past ``whole`` (its floor), rounded as Python's
    ``"%f"`` rounds the exact value of the double: to nearest, a tie to even. The fraction is
    exact, its product with 1e6 is not; rounding is monotonic, so the rounded product is wrong only
    where it lands exactly on a half that the exact one is not: there the product's exact error
    (Dekker's, 1e6 having 14 significant bits) says which way."""
    frac = ts - whole
    prod = frac * 1e6
    micros = np.round(prod).astype(np.int64)  # a tie to even, as "%f"
    half = np.flatnonzero(prod - np.floor(prod) == 0.5)
    if half.size:
        a = frac[half]
        t = a * 134217729.0  # Veltkamp's split: a = hi + lo, 26 bits each, so hi·1e6 and lo·1e6 are exact
        hi = t - (t - a)
        lo = a - hi
        err = (hi * 1e6 - prod[half]) + lo * 1e6  # the exact product less the rounded one
        low = np.floor(prod[half]).astype(np.int64)
        micros[half] = np.where(err > 0, low + 1, np.where(err < 0, low, micros[half]))
    return micros


class CandumpText:
    """python-can's candump log lines (``CanutilsLogWriter``: ``(seconds.micros) channel ID#DATA R``),
    a batch of frames at a time: the received standard data frames of one channel laid out in
    numpy, any other frame (a ``Message``) through python-can's own writer, in bus order, with the
    writer's rule for timestamps (one before the first frame's is written as the first's)."""

    def __init__(self) -> None:
        import can

        self._text = io.StringIO()
        self._one = can.CanutilsLogWriter(self._text)  # the frames not laid out in bulk
        self.first: float | None = None  # the first frame's timestamp, s

    def lines(
        self,
        ids: NDArray[np.integer],
        rows: NDArray[np.uint8],
        lengths: NDArray[np.integer],
        stamps: list[Any],
        channel: Any,
    ) -> bytes:
        """The lines of ``n`` frames in bus order: CAN-IDs (n,), payloads (n, 8) zero-padded and
        their lengths (n,), and for each its receive timestamp (s, a float: a received standard
        data frame of ``channel``) or the python-can ``Message`` itself (any other frame)."""
        n = len(stamps)
        if n == 0:
            return b""
        if self.first is None:
            x0 = stamps[0]
            self.first = (x0 if isinstance(x0, float) else x0.timestamp) or 0.0
        if n <= _FEW:  # a few frames (an SDO transfer's): python-can's writer costs less than the layout
            return self._splice(b"", np.zeros(n, np.int64), np.zeros(n, bool), ids, rows, lengths, stamps, channel)
        try:
            ts, special = np.fromiter(stamps, np.float64, n), []  # all received standard data frames
        except TypeError:  # a Message among them
            special = [k for k, x in enumerate(stamps) if not isinstance(x, float)]
            ts = np.array([x if isinstance(x, float) else math.nan for x in stamps], np.float64)
        bulk = np.isfinite(ts)
        ts = np.where(bulk, np.maximum(ts, self.first), 0.0)
        bulk &= ts < 1e18
        ts[~bulk] = 0.0
        whole = np.floor(ts)
        micros = _micros(ts, whole)
        seconds = whole.astype(np.int64) + (micros == 1_000_000)
        micros %= 1_000_000
        lengths = np.minimum(np.asarray(lengths, np.int64), 8)
        values, which = np.unique(seconds, return_inverse=True)  # a batch spans a few whole seconds
        digits = np.array([len(str(v)) for v in values.tolist()], np.int64)[which.ravel()]
        width = int(digits.max())
        head = f") {_log_channel(channel)} ".encode()
        # a row: "(" seconds (right-aligned in `width`) "." micros(6) head ID(3) "#" hex(16) " R\n"
        w = 1 + width + 1 + 6 + len(head) + 3 + 1 + 16 + 3
        out = np.empty((n, w), np.uint8)
        out[:, 0] = ord("(")
        col = 1 + width
        texts = "".join(f"{v:>{width}}" for v in values.tolist()).encode()
        out[:, 1:col] = np.frombuffer(texts, np.uint8).reshape(len(values), width)[which.ravel()]
        out[:, col] = ord(".")
        out[:, col + 1 : col + 4] = _D3[micros // 1000]
        out[:, col + 4 : col + 7] = _D3[micros % 1000]
        col += 7
        out[:, col : col + len(head)] = np.frombuffer(head, np.uint8)
        col += len(head)
        out[:, col : col + 3] = _ID3[np.asarray(ids, np.int64) & 0x7FF]
        out[:, col + 3] = ord("#")
        col += 4
        out[:, col : col + 16] = np.take(_HEX, rows).view(np.uint8).reshape(n, 16)
        out[:, col + 16 :] = np.frombuffer(b" R\n", np.uint8)
        whole_batch = not special and bool(bulk.all())
        if whole_batch and digits.min() == width and lengths.min() == 8:
            return out.tobytes()  # every line of one width
        keep = np.ones((n, w), bool)
        keep[:, 1 : 1 + width] = np.arange(width)[None, :] >= (width - digits)[:, None]
        keep[:, col : col + 16] = np.arange(16)[None, :] < 2 * lengths[:, None]
        keep[~bulk] = False
        for k in special:
            keep[k] = False
        text = out[keep].tobytes()
        if whole_batch:
            return text
        return self._splice(text, keep.sum(axis=1), bulk, ids, rows, lengths, stamps, channel)

    def _splice(
        self,
        text: bytes,
        sizes: NDArray[np.int64],
        bulk: NDArray[np.bool_],
        ids: NDArray[np.integer],
        rows: NDArray[np.uint8],
        lengths: NDArray[np.integer],
        stamps: list[Any],
        channel: Any,
    ) -> bytes:
        """``text`` (the bulk lines, of ``sizes`` bytes each, 0 for a frame not in bulk) with the
        other frames' lines put in their places, written by python-can's own writer (a float
        stamp the bulk lines do not lay out, NaN, infinite or past 1e18 s, as the ``Message``
        the link would have made of the frame)."""
        import can

        ends = np.cumsum(sizes).tolist()
        pieces, at = [], 0
        for k in np.flatnonzero(~bulk).tolist():
            x = stamps[k]
            msg = x if isinstance(x, can.Message) else None
            if msg is None:
                msg = can.Message(
                    timestamp=x,
                    arbitration_id=int(ids[k]),
                    is_extended_id=False,
                    data=rows[k, : int(lengths[k])].tobytes(),
                    channel=channel,
                )
            start = ends[k]  # == the end of the line before (this frame's is empty)
            pieces.append(text[at:start])
            self._one.last_timestamp = self.first
            self._one.on_message_received(msg)
            pieces.append(self._text.getvalue().encode())
            self._text.seek(0)
            self._text.truncate()
            at = start
        pieces.append(text[at:])
        return b"".join(pieces)


class CanCapture:
    """The record's CAN capture: every frame handed to it written to ``path`` in the format of its
    suffix, in a thread of its own, so that writing never holds up the link's reader or its
    Notifier (which hands the SDO replies to the canopen stack). Frames come a batch at a time
    from the link (:meth:`write_frames`) or one at a time as a python-can listener; they are
    written in the order given, all of them by :meth:`stop`. The link sets :attr:`pull`, which
    hands it the frames it still holds: :meth:`flush` and :meth:`stop` call it first, so a record
    flushed or closed without the link's ``stop_capture`` still has every frame received. It runs
    the link's drain, so it is called from the thread that reads the link (in sinsbench the
    session's one thread reads the link and writes the record; the link locks its drain besides).
    A failure in the writing thread ends the capture: :attr:`error` says it, and frames handed in
    after it are dropped, not queued."""

    _FLUSH = object()
    _STOP = object()

    def __init__(self, path: Path) -> None:
        self.path = path
        name = path.name.lower()
        self.bulk = name.endswith(tuple("." + f for f in BULK_FORMATS))
        self._file: Any = None  # the bulk formats' file (plain or gzip)
        self.writer: Any = None
        if self.bulk:
            self._file = gzip.open(path, "wb") if name.endswith(".gz") else path.open("wb")
            self._text = CandumpText()
        else:
            import can

            self.writer = can.Logger(str(path))  # the writer of its suffix
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.stopped = False  # the file is closed: frames handed in now are dropped
        self.pull: Callable[[], None] | None = None
        """Hands on the frames the link still holds (set by the link's ``start_capture``)."""
        self.error: str | None = None
        """Why the capture stopped writing before :meth:`stop` (None while it writes)."""
        self._thread = threading.Thread(target=self._run, name=f"capture {path.name}", daemon=True)
        self._thread.start()

    def write_frames(
        self,
        ids: NDArray[np.integer],
        rows: NDArray[np.uint8],
        lengths: NDArray[np.integer],
        stamps: list[Any],
        channel: Any,
    ) -> None:
        """Frames in bus order, as the link drains them (see :meth:`CandumpText.lines`); dropped
        once :meth:`stop` closed the file."""
        if not self.stopped:
            self._queue.put((ids, rows, lengths, stamps, channel))

    # the can.Listener interface (duck-typed: the Notifier calls these)
    def on_message_received(self, msg: Any) -> None:
        if not self.stopped:
            self._queue.put(msg)

    __call__ = on_message_received

    def on_error(self, exc: Exception) -> None:
        pass

    def flush(self) -> None:
        """Have the frames the link holds handed in, and all so far pushed to the file (not
        waited for)."""
        self._pull()
        if not self.stopped:
            self._queue.put(self._FLUSH)

    def stop(self) -> None:
        """Have the frames the link holds handed in, write what is queued, then close the file."""
        self._pull()
        self.pull = None
        self.stopped = True
        if self._thread.is_alive():
            self._queue.put(self._STOP)
            self._thread.join()

    def _pull(self) -> None:
        pull = self.pull
        if pull is None or self.stopped:
            return
        try:
            pull()
        except Exception as exc:  # the capture's loss, said by `error`; never the caller's failure
            self.error = self.error or f"the link's frames not handed on: {exc}"

    def _run(self) -> None:
        try:
            while True:
                item = self._queue.get()
                if item is self._STOP:
                    return
                if item is self._FLUSH:
                    fh = self._file if self.bulk else getattr(self.writer, "file", None)
                    if fh is not None:
                        fh.flush()
                elif isinstance(item, tuple):
                    self._batch(*item)
                else:
                    self._batch(np.zeros(1, np.int64), np.zeros((1, 8), np.uint8), np.zeros(1, np.int64), [item], None)
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            self.stopped = True  # nothing more is queued
            while not self._queue.empty():  # nor kept: what was queued will not be written
                self._queue.get_nowait()
        finally:
            try:
                if self._file is not None:
                    self._file.close()
                if self.writer is not None:
                    self.writer.stop()
            except Exception as exc:
                self.error = self.error or f"{type(exc).__name__}: {exc}"

    def _batch(
        self,
        ids: NDArray[np.integer],
        rows: NDArray[np.uint8],
        lengths: NDArray[np.integer],
        stamps: list[Any],
        channel: Any,
    ) -> None:
        if self._file is not None:
            self._file.write(self._text.lines(ids, rows, lengths, stamps, channel))
            return
        import can

        for k, x in enumerate(stamps):
            if isinstance(x, float):
                x = can.Message(
                    timestamp=x,
                    arbitration_id=int(ids[k]),
                    is_extended_id=False,
                    data=rows[k, : int(lengths[k])].tobytes(),
                    channel=channel,
                )
            self.writer.on_message_received(x)
