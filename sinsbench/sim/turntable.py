"""The virtual block's turntable: :class:`~sinsbench.turntable.Turntable` for the simulated
SINS-R1. A move turns the simulated block itself (:meth:`sinsbench.sim.block.VirtualBlock.turn`),
from the block's present device time, with a launcher's slew profile (:class:`~sinsbench.sim.physics.Slew`:
accelerate, cruise, decelerate), so every link that serves the block (UART, CANopen) streams the
turn and the new pose. The move ends when the block's device time passes the slew's end, however
fast the block streams (unpaced, paced, real time).

The table's axes carry the block: a move's ``turn_t`` is about the table's axes as the plan
describes them in the tangent frame of the block's nominal attitude (the block mounted square on the
table: its true attitude at the first move with its up put exactly on the nearest body axis when
within 1°, as the plan fit takes it, :func:`sinsbench.estimators.dwells.square_mount`), so the axis
of every turn is fixed in the block, and a block whose launcher is not quite level keeps that tilt
about the turned axes (what makes a flip separate the horizontal accelerometer biases from the
tilt: two-position alignment).

When to start. A real table turns when it is told, and a real block streams in real time, so
the sample the session read last is within the link's latency of the block's present. An unpaced
virtual block is not: it runs ahead of the host by what the link holds queued (the UART reader's
backpressure: up to ~10 s of samples at 200 Hz under load), so a move "now" would start at a
block time that depends on the machine's load, and which samples fall in the next pose's stages
with it (the simulator's noise is fixed in block time: a test with a fixed seed read another
stretch of it each run). With ``start_lead_s`` the move starts ``start_lead_s`` after the block
time the session says it has read (``move(..., at_s=...)``: the table's reaction time, as it were,
chosen longer than the link can hold), so the same seed gives the same samples in every pose;
if the block has already run beyond that, the move starts at its present and is listed in
:attr:`VirtualTurntable.late_starts`.

For the tests a table can miss on purpose (``miss_rad``: it turns that much more than commanded,
about the same axis, and reports the commanded turn, as a launcher with a slipping resolver would).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import rotation_matrix, rotation_vector
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.physics import Slew
from sinsbench.turntable import Turntable, TurntableError

TIME_WRAP_S = 2.0**32 * 1e-6
"""The stream's time stamp wraps after this many seconds (32-bit µs, ICD)."""

RAMP_S = 1.0
"""Seconds the virtual table takes to reach its cruise rate (and to stop from it): its acceleration
is the rate over this (3 °/s² at a launcher's 3 °/s)."""

UNPACED_LEAD_S = 20.0
"""The ``start_lead_s`` of a table on an unpaced block (``accept``, ``demo`` without
``--realtime``): longer than the UART link can hold queued (~10 s of samples at 200 Hz, plus the
pty's buffer), so every move starts where the session's samples put it. A block in real time
needs none (its present is the session's, to the link's latency): 0 there, no wait per turn."""


def square_mount(C_bt: NDArray[np.float64], within_rad: float = math.radians(1.0)) -> NDArray[np.float64]:
    """``C_bt`` with its up put exactly on the nearest body axis when within ``within_rad`` (the
    smallest turn that does it), else ``C_bt``: the nominal attitude of a block mounted square."""
    up = np.asarray(C_bt, dtype=float)[2]
    i = int(np.argmax(np.abs(up)))
    if abs(up[i]) < math.cos(within_rad):
        return np.asarray(C_bt, dtype=float)
    e = np.zeros(3)
    e[i] = math.copysign(1.0, up[i])
    a_t = C_bt @ e
    k = np.cross(a_t, [0.0, 0.0, 1.0])
    s = float(np.linalg.norm(k))
    if s < 1e-15:
        return np.asarray(C_bt, dtype=float)
    return np.asarray(rotation_matrix(math.atan2(s, float(a_t[2])) * k / s) @ C_bt, dtype=np.float64)


class VirtualTurntable(Turntable):
    """Turns a :class:`~sinsbench.sim.block.VirtualBlock`.

    Args:
        block: the simulated block it carries.
        ramp_s: seconds to reach the cruise rate (the acceleration is ``rate / ramp_s``), s.
        miss_rad: an error it makes on purpose, rad: each move turns this much further than
            commanded (about the commanded axis) and reports the commanded turn.
        axes_C_bt: the nominal attitude its axes are given in (default: the block's true attitude
            at the first move, mounted square, module doc).
        start_lead_s: a move told the session's present (``at_s``) starts this long after it,
            block time, s (0: at the block's present, as before; module doc).
    """

    name = "virtual"

    def __init__(
        self,
        block: VirtualBlock,
        ramp_s: float = RAMP_S,
        miss_rad: float = 0.0,
        axes_C_bt: NDArray[np.float64] | None = None,
        start_lead_s: float = 0.0,
    ) -> None:
        if not ramp_s > 0:
            raise ValueError(f"ramp_s must be positive, got {ramp_s!r}")
        if not (math.isfinite(start_lead_s) and start_lead_s >= 0):
            raise ValueError(f"start_lead_s must be finite and >= 0, got {start_lead_s!r}")
        self.start_lead_s = float(start_lead_s)
        self.late_starts: list[tuple[float, float]] = []  # (intended, actual) block times of moves started late
        self.block = block
        self.ramp_s = float(ramp_s)
        self.miss_rad = float(miss_rad)
        self.slews: list[Slew] = []
        self._angles = np.zeros(3)
        self._position = np.eye(3)
        self._closed = threading.Event()
        self.nominal: NDArray[np.float64] | None = None if axes_C_bt is None else np.asarray(axes_C_bt, dtype=float)

    def _start(self, at_s: float | None) -> float | None:
        """The block time a move told the session's present ``at_s`` starts at (None: now)."""
        if at_s is None or self.start_lead_s == 0.0:
            return None
        now = self.block.device_time_s
        at = float(at_s)
        if math.isfinite(at):  # the stream's time stamp wraps (32-bit µs): the turn nearest below the present
            at += math.floor((now - at) / TIME_WRAP_S + 1e-9) * TIME_WRAP_S if now > at else 0.0
        want = at + self.start_lead_s
        if want < now:
            self.late_starts.append((want, now))
            return None
        return want

    def move(self, turn_t: NDArray[np.float64], rate_rad_s: float, at_s: float | None = None) -> None:
        if self._closed.is_set():
            raise TurntableError("the virtual turntable is closed")
        turn = np.asarray(turn_t, dtype=float).reshape(3)
        if not (np.all(np.isfinite(turn)) and np.isfinite(rate_rad_s) and rate_rad_s > 0):
            raise TurntableError(f"cannot turn by {turn} rad at {rate_rad_s} rad/s")
        if not self.wait_done(0.0):
            raise TurntableError("the turntable is still moving")
        angle = float(np.linalg.norm(turn))
        actual = turn if angle == 0 or self.miss_rad == 0 else turn * (angle + self.miss_rad) / angle
        if self.nominal is None:
            self.nominal = square_mount(self.block.attitude())
        try:  # about the table's axis, fixed in the block: its body direction in the nominal attitude
            slew = self.block.turn(
                self.nominal.T @ actual, float(rate_rad_s), float(rate_rad_s) / self.ramp_s, self._start(at_s)
            )
        except RuntimeError as exc:
            raise TurntableError(str(exc)) from None
        self.slews.append(slew)
        self._angles = turn.copy()  # what it reports: the commanded turn
        self._position = rotation_matrix(turn) @ self._position
        self.nominal = rotation_matrix(turn) @ self.nominal  # the commanded pose: the next move's axes

    def wait_done(self, timeout_s: float) -> bool:
        end = time.monotonic() + max(float(timeout_s), 0.0)
        while True:
            if not self.slews or self.block.device_time_s >= self.slews[-1].end_s:
                return True
            if time.monotonic() >= end:
                return False
            time.sleep(min(0.01, max(end - time.monotonic(), 0.0)))

    @property
    def angles(self) -> NDArray[np.float64]:
        return self._angles.copy()

    def position(self) -> NDArray[np.float64]:
        return np.asarray(rotation_vector(self._position), dtype=np.float64)

    def close(self) -> None:
        self._closed.set()
