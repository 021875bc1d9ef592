"""Is the block still? A quasi-static detector over compensated increments.

A launcher sways in the wind and its pad vibrates: the instantaneous rate and specific force of a
block on it oscillate far beyond anything a still block reads, and yet it is still for the
countdown's purpose, because the oscillation is zero-mean. Motion is what zero-mean sway and
vibration cannot explain (method.md §7): a *net* change of attitude (a bump that turns the block, a
crew member on the launcher, a slew) or of the mean specific force (the block carried or pushed),
or a jolt. The tests, on 1 s blocks of samples (``STEP_S``) and sliding windows of ``window_s``
(default 10 s, long against sway periods of 1–10 s):

* **net turn**: the attitude integrated from the gyros (the reference rate removed), averaged over
  the window, off the straight line fitted to the attitude before it (at most ``BASELINE_WINDOWS``
  windows back; the line carries the gyro bias and Earth rate the reference rate left), by more
  than ``angle`` (rad). The window mean of a sway of amplitude θ at f ≥ 0.1 Hz is at most
  0.22 θ (|sin x / x| beyond its first zero), a bump's turn is there whole;
* **mean force**: the window's mean specific force off the reference by more than ``accel``
  (m/s²); a sway's lever-arm acceleration averages to its velocity change over the window
  (≤ 2 L θ ω / W: 1.5 mg for 2′ at 1 Hz, 20 m above the pivot, over 10 s);
* **jolt**: the specific force scattering within 1 s by more than ``scatter`` (m/s²);
* **slew** (a one-shot check of ≥ 2 windows that knows the Earth rate, i.e. the settle): the
  least-squares rate over the span off the Earth rate's magnitude by more than ``rate`` (rad/s).

:class:`MotionMonitor` checks a stream block by block against a reference (the alignment), and
:func:`check_motion` checks one span of data against itself (the settle, the alignment: there a
net turn is a step anywhere with a window and a third of data either side). Vectorised numpy,
no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

STEP_S = 1.0
"""The blocks the detector works on, s: the jolt test's span and the sliding windows' step."""
BASELINE_WINDOWS = 12
"""The reference line of the net-turn test is fitted to at most this many windows before the one
tested (120 s at 10 s): long against the sway, short against a bias that wanders."""


@dataclass(frozen=True)
class StillLimits:
    """What counts as motion, SI (the profile's ``[review]`` ``motion_*`` keys).

    Attributes:
        accel: a window's mean specific force off the reference, m/s².
        angle: a window's mean attitude off the reference line (a net turn), rad.
        rate: the span's rate off the Earth rate's magnitude (a slew; one-shot checks), rad/s.
        scatter: the specific force's standard deviation within 1 s (a jolt), m/s².
        window_s: the sliding window's length, s.
    """

    accel: float
    angle: float
    rate: float
    scatter: float
    window_s: float = 10.0


@dataclass(frozen=True)
class MotionCheck:
    """Outcome for one block of samples.

    Attributes:
        moving: True when any test tripped.
        first_window: index of the first moving 1 s block (or -1).
        accel_dev: the largest window mean specific-force deviation seen, m/s².
        rate_dev: the slew seen (the span's rate off the Earth rate, one-shot checks), rad/s.
        scatter: the largest 1 s scatter seen, m/s².
        angle_dev: the largest net turn seen, rad.
        reason: which test tripped first, for people ("" when still).
    """

    moving: bool
    first_window: int
    accel_dev: float
    rate_dev: float
    scatter: float
    angle_dev: float = 0.0
    reason: str = ""


STILL = MotionCheck(False, -1, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class _Blocks:
    """Per 1 s block: times (s, block centres), mean specific force (m/s²), mean attitude (rad),
    specific-force scatter (m/s²), sample counts."""

    t: NDArray[np.float64]
    f: NDArray[np.float64]
    phi: NDArray[np.float64]
    spread: NDArray[np.float64]
    n: NDArray[np.float64]


_FIELDS = ("t", "f", "phi", "spread", "n")


def _blocks(
    DV: NDArray[np.float64],
    DTH: NDArray[np.float64],
    dt: float,
    m: int,
    w_ref: NDArray[np.float64],
    phi0: NDArray[np.float64],
    t0: float,
) -> tuple[_Blocks, NDArray[np.float64]]:
    """Whole blocks of ``m`` samples of ``DV`` (m/s), ``DTH`` (rad), the attitude integrated from
    ``phi0`` (rad) with ``w_ref`` (rad/s) removed, the first block starting at ``t0`` (s); and the
    attitude after the last sample."""
    k = DV.shape[0] // m
    n = k * m
    phi = phi0 + np.cumsum(DTH[:n] - w_ref * dt, axis=0)
    f = (DV[:n] / dt).reshape(k, m, 3)
    out = _Blocks(
        t0 + (np.arange(k) + 0.5) * m * dt,
        f.mean(axis=1),
        phi.reshape(k, m, 3).mean(axis=1),
        np.sqrt(np.sum(f.var(axis=1), axis=1)),
        np.full(k, float(m)),
    )
    return out, (phi[-1] if n else phi0)


def _line_at(t: NDArray[np.float64], y: NDArray[np.float64], w: NDArray[np.float64], at: NDArray[np.float64]):
    """The weighted least-squares line through ``(t, y)`` (y shape (k, 3)), evaluated at ``at``."""
    W = w.sum()
    tm = (w @ t) / W
    ym = (w @ y) / W
    stt = w @ (t - tm) ** 2
    slope = ((w * (t - tm)) @ (y - ym)) / stt if stt > 0 else np.zeros(3)
    return ym + np.multiply.outer(at - tm, slope)


def _moving_mean(x: NDArray[np.float64], m: int) -> NDArray[np.float64]:
    """Means of ``m`` consecutive rows of ``x`` (k, ...) along axis 0: shape (k - m + 1, ...)."""
    c = np.cumsum(np.concatenate([np.zeros((1, *x.shape[1:])), x]), axis=0)
    return (c[m:] - c[:-m]) / m


def _step_estimates(
    t: NDArray[np.float64], y: NDArray[np.float64], splits: NDArray[np.int64], m: int
) -> NDArray[np.float64]:
    """For each split block ``j``, the step ``s`` (shape (len(splits), 3)) of the least-squares fit
    of the ``m``-block moving means of ``y`` by ``a + b t + s·H_j``, ``H_j`` the moving mean of the
    step at block ``j``: a net turn at ``j`` with the drift line fitted jointly. The moving mean
    takes sway out before the fit (a mean over ``m`` s keeps at most 0.22 of a sway at ≥ 1/m Hz):
    fitted to the blocks themselves, the line's slope would follow the sway within each side."""
    yf = _moving_mean(y, m)
    tf = _moving_mean(t, m)
    H = _moving_mean((np.arange(t.size)[:, None] >= splits[None, :]).astype(float), m).T  # (J, k')
    X = np.stack([np.ones_like(H), np.broadcast_to(tf - tf.mean(), H.shape), H], axis=2)
    A = np.einsum("jki,jkl->jil", X, X)
    b = np.einsum("jki,kc->jic", X, yf)
    return np.linalg.solve(A, b)[:, 2, :]


def check_motion(
    DV: NDArray[np.float64],
    DTH: NDArray[np.float64],
    dt: float,
    limits: StillLimits,
    w_earth: float | None = None,
) -> MotionCheck:
    """Check one span of compensated increments ``DV`` (m/s), ``DTH`` (rad), shape (n, 3), against
    itself (the settle, the alignment): its 1 s blocks for jolts, its sliding windows' mean force
    against the span's mean, a net turn at any point with a window and a third of data on either side, and,
    given the Earth rate's magnitude ``w_earth`` (rad/s) and two windows of data, a slew. A partial
    last block joins the previous one."""
    n = DV.shape[0]
    m = max(1, round(STEP_S / dt))
    if n < m:
        return STILL
    mw = max(1, round(limits.window_s / STEP_S))
    w_ref = DTH.mean(0) / dt
    f_ref = DV.mean(0) / dt
    b, _ = _blocks(DV, DTH, dt, m, w_ref, np.zeros(3), 0.0)
    k = b.t.size
    flags: list[tuple[int, str]] = []
    spread = b.spread
    if np.any(spread > limits.scatter):
        i = int(np.argmax(spread > limits.scatter))
        flags.append((i, f"a jolt: specific force scattering {spread[i]:.3f} m/s² within 1 s"))
    ww = min(mw, k)
    kern = np.ones(ww) / ww
    fw = np.stack([np.convolve(b.f[:, j], kern, mode="valid") for j in range(3)], axis=1)
    a_dev = np.linalg.norm(fw - f_ref, axis=1)
    if np.any(a_dev > limits.accel):
        i = int(np.argmax(a_dev > limits.accel))
        flags.append((i + ww - 1, f"mean specific force off by {a_dev[i]:.4f} m/s² over {ww * STEP_S:g} s"))
    ang = np.zeros(0)
    edge = mw + max(1, mw // 3)  # blocks on either side of a split: a window and a bit more
    if k >= 2 * edge + 1:
        splits = np.arange(edge, k - edge + 1)
        ang = np.linalg.norm(_step_estimates(b.t, b.phi, splits, mw), axis=1)
        if np.any(ang > limits.angle):
            i = int(np.argmax(ang > limits.angle))
            flags.append((int(splits[i]), f"a net turn of {np.degrees(ang[i]):.4f}° (a bump or a slew)"))
    r_dev = 0.0
    if w_earth is not None and k >= 2 * mw:
        slope = _line_at(b.t, b.phi, b.n, np.array([0.0, 1.0]))
        w_ls = w_ref + (slope[1] - slope[0])
        r_dev = abs(float(np.linalg.norm(w_ls)) - w_earth)
        if r_dev > limits.rate:
            flags.append((0, f"turning: {np.degrees(r_dev):.4f} °/s off the Earth rate (a slew)"))
    flags.sort()
    return MotionCheck(
        bool(flags),
        flags[0][0] if flags else -1,
        float(a_dev.max()),
        r_dev,
        float(spread.max()),
        float(ang.max()) if ang.size else 0.0,
        flags[0][1] if flags else "",
    )


@dataclass
class MotionMonitor:
    """Checks a stream block by block against a reference: the specific force ``f_ref`` (m/s²) and
    the rate ``w_ref`` (rad/s) of the alignment, whose data :meth:`seed` gives as the start of the
    attitude history the net-turn test fits its line to. Pieces are buffered until a 1 s block is
    complete (a few samples alone would read their noise as motion); one monitor may see
    several stages (a bump at the end of one is seen in the next).

    Attributes:
        dt: sample time, s.
        f_ref, w_ref: the reference, m/s² and rad/s.
        limits: what counts as motion.
    """

    dt: float
    f_ref: NDArray[np.float64]
    w_ref: NDArray[np.float64]
    limits: StillLimits
    _dv: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._m = max(1, round(STEP_S / self.dt))
        self._mw = max(1, round(self.limits.window_s / STEP_S))
        self._keep = self._mw * (BASELINE_WINDOWS + 1)
        self._dv = np.zeros((0, 3))
        self._dth = np.zeros((0, 3))
        self._phi = np.zeros(3)
        self._t = 0.0
        self._seeded = 0  # blocks of the reference, never tested themselves
        self._hist = _Blocks(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))

    def _take(self, DV: NDArray[np.float64], DTH: NDArray[np.float64]) -> _Blocks:
        self._dv = np.concatenate([self._dv, DV])
        self._dth = np.concatenate([self._dth, DTH])
        new, self._phi = _blocks(self._dv, self._dth, self.dt, self._m, self.w_ref, self._phi, self._t)
        used = new.t.size * self._m
        self._dv, self._dth = self._dv[used:], self._dth[used:]
        self._t += new.t.size * self._m * self.dt
        h = self._hist
        self._hist = _Blocks(*(np.concatenate([getattr(h, f), getattr(new, f)]) for f in _FIELDS))
        return new

    def seed(self, DV: NDArray[np.float64], DTH: NDArray[np.float64]) -> None:
        """The reference's own increments (the alignment), m/s and rad: history, not tested."""
        self._seeded += self._take(DV, DTH).t.size

    def feed(self, DV: NDArray[np.float64], DTH: NDArray[np.float64]) -> MotionCheck:
        """Add compensated increments (m/s, rad); check every 1 s block they complete."""
        new = self._take(DV, DTH).t.size
        if new == 0:
            return STILL
        h, lim, mw = self._hist, self.limits, self._mw
        k = h.t.size
        first, reason = -1, ""
        a_max = s_max = ang_max = 0.0
        for j in range(k - new, k):  # each new block closes a window
            s = float(h.spread[j])
            s_max = max(s_max, s)
            lo = max(0, j + 1 - mw)
            a = float(np.linalg.norm(np.average(h.f[lo : j + 1], axis=0, weights=h.n[lo : j + 1]) - self.f_ref))
            a_max = max(a_max, a)
            ang = 0.0
            b0 = max(0, lo - BASELINE_WINDOWS * mw)
            if lo - b0 >= mw:  # a line needs a window of history before the window tested
                wn = h.n[lo : j + 1]
                line = _line_at(h.t[b0:lo], h.phi[b0:lo], h.n[b0:lo], h.t[lo : j + 1])
                ang = float(np.linalg.norm(np.average(h.phi[lo : j + 1] - line, axis=0, weights=wn)))
                ang_max = max(ang_max, ang)
            if first < 0:
                if s > lim.scatter:
                    first, reason = j, f"a jolt: specific force scattering {s:.3f} m/s² within 1 s"
                elif a > lim.accel:
                    first, reason = j, f"mean specific force off by {a:.4f} m/s² over {(j + 1 - lo) * STEP_S:g} s"
                elif ang > lim.angle:
                    first, reason = j, f"a net turn of {np.degrees(ang):.4f}° (a bump or a slew)"
        if k > self._keep:  # the history the tests can reach
            drop = k - self._keep
            self._hist = _Blocks(*(getattr(h, f)[drop:] for f in _FIELDS))
        return MotionCheck(first >= 0, first, a_max, 0.0, s_max, ang_max, reason)
