"""Is the block still? A detector over one-second windows of compensated increments.

Motion is any of: the window's mean specific force off the reference by more than
``accel`` (a tilt or a push), its mean angular rate off the reference by more than ``rate`` (a
turn), or the specific force scattering within the window by more than ``scatter`` (a jolt).
The reference is the alignment's mean, so a vibration that was there all along is not motion,
but a knock is. Vectorised over windows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class MotionCheck:
    """Outcome for one block of samples.

    Attributes:
        moving: True when any window moved.
        first_window: index of the first moving window (or -1).
        accel_dev, rate_dev, scatter: the largest deviations seen, m/s², rad/s, m/s².
    """

    moving: bool
    first_window: int
    accel_dev: float
    rate_dev: float
    scatter: float


def check_motion(
    DV: NDArray[np.float64],
    DTH: NDArray[np.float64],
    dt: float,
    f_ref: NDArray[np.float64],
    w_ref: NDArray[np.float64],
    accel: float,
    rate: float,
    scatter: float,
    window_s: float = 1.0,
) -> MotionCheck:
    """Check compensated increments ``DV`` (m/s), ``DTH`` (rad), shape (n, 3), in windows of
    ``window_s`` seconds against the reference specific force ``f_ref`` (m/s²) and rate ``w_ref``
    (rad/s). A partial last window is checked too."""
    n = DV.shape[0]
    m = max(1, round(window_s / dt))
    if n == 0:
        return MotionCheck(False, -1, 0.0, 0.0, 0.0)
    k = -(-n // m)
    pad = k * m - n
    f = np.concatenate([DV, np.full((pad, 3), np.nan)]).reshape(k, m, 3) / dt
    w = np.concatenate([DTH, np.full((pad, 3), np.nan)]).reshape(k, m, 3) / dt
    f_mean = np.nanmean(f, axis=1)
    w_mean = np.nanmean(w, axis=1)
    a_dev = np.linalg.norm(f_mean - f_ref, axis=1)
    r_dev = np.linalg.norm(w_mean - w_ref, axis=1)
    spread = np.sqrt(np.nansum(np.nanvar(f, axis=1), axis=1))
    moving = (a_dev > accel) | (r_dev > rate) | (spread > scatter)
    first = int(np.argmax(moving)) if moving.any() else -1
    return MotionCheck(bool(moving.any()), first, float(a_dev.max()), float(r_dev.max()), float(spread.max()))


@dataclass
class MotionMonitor:
    """Checks a stream piece by piece, always over whole windows: pieces are buffered until a
    window is complete (a few samples alone would read their noise as motion)."""

    dt: float
    f_ref: NDArray[np.float64]
    w_ref: NDArray[np.float64]
    accel: float
    rate: float
    scatter: float
    window_s: float = 1.0

    def __post_init__(self) -> None:
        self._m = max(1, round(self.window_s / self.dt))
        self._dv = np.zeros((0, 3))
        self._dth = np.zeros((0, 3))

    def feed(self, DV: NDArray[np.float64], DTH: NDArray[np.float64]) -> MotionCheck:
        """Add compensated increments; check every window they complete."""
        self._dv = np.concatenate([self._dv, DV])
        self._dth = np.concatenate([self._dth, DTH])
        k = self._dv.shape[0] // self._m
        if k == 0:
            return MotionCheck(False, -1, 0.0, 0.0, 0.0)
        n = k * self._m
        out = check_motion(
            self._dv[:n],
            self._dth[:n],
            self.dt,
            self.f_ref,
            self.w_ref,
            self.accel,
            self.rate,
            self.scatter,
            self.window_s,
        )
        self._dv, self._dth = self._dv[n:], self._dth[n:]
        return out
