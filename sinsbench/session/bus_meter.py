"""The bus load measured live: :class:`FrameMeter`, which the live view and ``sinsbench monitor``
hand to a CAN link (:meth:`sinsbench.link.BlockLink.watch_frames`): the link counts each batch of
frames it drains into it, with the block time the batch's samples span, so the load is the
frames' bits per second of the block's own clock (what the stream puts on a real bus, however
fast an unpaced virtual block runs). It is also a python-can listener, one frame at a time on the
host's clock. What the stream needs on paper is :mod:`sinsbench.protocol.bus_budget`'s."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from sinsbench.protocol.bus_budget import stuffed_frame_bits

Clock = Literal["block", "host"]


@dataclass
class FrameMeter:
    """The bus load measured: frames counted per 11-bit identifier with each one's last payload,
    from the link's drained batches (:meth:`count`, with the block time they span) or frame by
    frame as a python-can listener (:meth:`on_message_received`, on the host's clock);
    :meth:`share` turns them into bits — each identifier's last frame at its exact stuffed length
    (:func:`stuffed_frame_bits`) times its count — per second of the block's time where the
    frames came with some, else of the host's clock, over at least ``window_s`` of the host's
    clock or of the block's. Error, remote and extended frames are not counted (``dropped``).

    Attributes:
        clock: the clock of the last :meth:`share`: ``block`` or ``host``.
        dropped: frames seen and not counted.
    """

    window_s: float = 1.0
    counts: dict[int, int] = field(default_factory=dict)
    last: dict[int, bytes] = field(default_factory=dict)
    block_s: float = 0.0  # block time the counted frames span, s
    clock: Clock = "host"
    dropped: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _since: float = field(default_factory=time.monotonic)
    _share: float | None = None
    _fps: float | None = None

    def count(
        self, ids: NDArray[np.integer], rows: NDArray[np.uint8], lengths: NDArray[np.integer], block_s: float
    ) -> None:
        """A batch of frames in bus order: CAN-IDs (n,), payloads (n, 8) zero-padded, payload
        lengths (n,), and the block time their samples span, s (0 where they carried none). An
        identifier above 0x7FF (an extended frame, as the link marks one) is dropped."""
        ids = np.asarray(ids, np.int64)
        ok = (ids >= 0) & (ids <= 0x7FF)
        kept = ids[ok]
        uniq, first_rev, n = np.unique(kept[::-1], return_index=True, return_counts=True)
        at = np.flatnonzero(ok)[len(kept) - 1 - first_rev]  # each identifier's last frame in the batch
        lengths = np.asarray(lengths, np.int64)
        with self._lock:
            self.dropped += int(ids.size - kept.size)
            self.block_s += block_s
            for can_id, c, k in zip(uniq.tolist(), n.tolist(), at.tolist(), strict=True):
                self.counts[can_id] = self.counts.get(can_id, 0) + c
                self.last[can_id] = bytes(rows[k, : min(int(lengths[k]), 8)])

    def on_message_received(self, msg: object) -> None:
        if (
            getattr(msg, "is_error_frame", False)
            or getattr(msg, "is_remote_frame", False)
            or getattr(msg, "is_extended_id", False)
        ):
            with self._lock:
                self.dropped += 1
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
        """The counts since the last take, the last payloads and the seconds they cover: the block
        time they span where they came with some, else the host's (:attr:`clock` says which)."""
        now = time.monotonic()
        with self._lock:
            counts, self.counts = self.counts, {}
            dt, self._since = now - self._since, now
            block_s, self.block_s = self.block_s, 0.0
            self.clock = "block" if block_s > 0 else "host"
            return counts, dict(self.last), (block_s if block_s > 0 else max(dt, 1e-9))

    def share(self, bitrate: int) -> tuple[float | None, float | None]:
        """(share of ``bitrate``, frames per second) over the last window: ``window_s`` of the host's
        clock, or as soon as the frames counted span that much of the block's time (an unpaced
        block's stream can come faster than the host's clock runs); (None, None) before the first
        window has passed. A window in which nothing was counted (a link that is not read
        meanwhile counts nothing) keeps the figure of the last one that had frames."""
        if time.monotonic() - self._since >= self.window_s or self.block_s >= self.window_s:
            clock = self.clock
            counts, last, dt = self.take()
            if not counts and self._share is not None:
                self.clock = clock  # the figure kept is the last window's, on its clock
                return self._share, self._fps
            bits = sum(c * stuffed_frame_bits(i, last[i]) for i, c in counts.items() if i in last and i <= 0x7FF)
            self._share = bits / dt / bitrate
            self._fps = sum(counts.values()) / dt
        return self._share, self._fps
