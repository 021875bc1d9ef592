"""The bus load measured live: :class:`FrameMeter`, a python-can listener the live view and
``sinsbench monitor`` put on a CAN link's Notifier (:meth:`sinsbench.link.BlockLink.watch_frames`).
What the stream needs on paper is :mod:`sinsbench.protocol.bus_budget`'s."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

from sinsbench.protocol.bus_budget import stuffed_frame_bits


@dataclass
class FrameMeter:
    """The bus load measured: a python-can listener (duck-typed; add it to the link's Notifier)
    that counts the frames per 11-bit identifier and keeps each one's last payload (cheap in the
    Notifier thread); :meth:`share` turns them into bits — each identifier's last frame at its
    exact stuffed length (:func:`stuffed_frame_bits`) times its count — per second of the host's
    clock, over at least ``window_s``."""

    window_s: float = 1.0
    counts: dict[int, int] = field(default_factory=dict)
    last: dict[int, bytes] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _since: float = field(default_factory=time.monotonic)
    _share: float | None = None
    _fps: float | None = None

    def on_message_received(self, msg: object) -> None:
        if getattr(msg, "is_error_frame", False) or getattr(msg, "is_remote_frame", False):
            return
        if getattr(msg, "is_extended_id", False):
            return
        can_id = int(getattr(msg, "arbitration_id", 0))
        with self._lock:
            self.counts[can_id] = self.counts.get(can_id, 0) + 1
            self.last[can_id] = bytes(getattr(msg, "data", b""))

    __call__ = on_message_received

    def on_error(self, exc: Exception) -> None:
        pass

    def stop(self) -> None:
        pass

    def take(self) -> tuple[dict[int, int], dict[int, bytes], float]:
        """The counts since the last take, the last payloads and the seconds they cover."""
        now = time.monotonic()
        with self._lock:
            counts, self.counts = self.counts, {}
            dt, self._since = now - self._since, now
            return counts, dict(self.last), dt

    def share(self, bitrate: int) -> tuple[float | None, float | None]:
        """(share of ``bitrate``, frames per second) over the last window; (None, None) before the
        first window has passed."""
        if time.monotonic() - self._since >= self.window_s:
            counts, last, dt = self.take()
            bits = sum(c * stuffed_frame_bits(i, last[i]) for i, c in counts.items() if i in last and i <= 0x7FF)
            self._share = bits / dt / bitrate
            self._fps = sum(counts.values()) / dt
        return self._share, self._fps
