"""The one turntable interface: what a session asks of whatever turns the block between the poses
of a plan (a launcher's azimuth and elevation drives, a bench's tilt or rate table).

:class:`Turntable` is to a table what :class:`sinsbench.link.BlockLink` is to a block: an abstract
base the session talks to, handed in by a command (the composition root), so the session never
imports a driver or the simulator. A move is commanded in the tangent frame (method.md §3), as the
plan gives it: a rotation vector ``turn_t`` (rad; after the move ``C_bt = exp([turn_t×]) C_bt``
before), at a cruise rate. The one implementation here is the virtual block's
(:class:`sinsbench.sim.turntable.VirtualTurntable`); a real table or launcher is a driver away.

A move does not block: :meth:`Turntable.move` starts it, :meth:`Turntable.wait_done` says whether
it has ended (the session keeps reading the block's stream meanwhile: a block streams while it
turns). What the table reports is only reported: the session judges the pose from the block's own
measurement, never from the table's word.
"""

from __future__ import annotations

import abc

import numpy as np
from numpy.typing import NDArray

from sinsbench.errors import LinkError

__all__ = ["Turntable", "TurntableError"]


class TurntableError(LinkError):
    """The turntable refused a move or failed (exit 4, a link error: the session cannot go on)."""


class Turntable(abc.ABC):
    """A table that turns the block.

    Attributes:
        name: what it is, for the console and the record (``"virtual"``, a driver's model).
    """

    name: str = "turntable"

    @abc.abstractmethod
    def move(self, turn_t: NDArray[np.float64], rate_rad_s: float, at_s: float | None = None) -> None:
        """Start turning the block by the rotation vector ``turn_t`` (rad, tangent frame) at the
        cruise rate ``rate_rad_s`` (rad/s, > 0); returns at once. TurntableError when the table
        refuses (already moving, out of its travel).

        ``at_s``: the block time (s, the stream's time stamp) of the last sample the session has
        read, the session's present. A real table turns at once, and a real block streaming in real
        time is then within the link's latency of that sample, so a real table may ignore it; a
        simulated one whose block runs ahead of what the host has read (unpaced) starts from it
        (:class:`sinsbench.sim.turntable.VirtualTurntable`)."""

    @abc.abstractmethod
    def wait_done(self, timeout_s: float) -> bool:
        """Whether the last move has ended (the table at rest), waiting at most ``timeout_s`` s
        (0: just ask); True when no move was commanded."""

    @property
    @abc.abstractmethod
    def angles(self) -> NDArray[np.float64]:
        """What the table reports it turned in its last move: a rotation vector, rad, tangent
        frame (zeros before any move)."""

    @abc.abstractmethod
    def position(self) -> NDArray[np.float64]:
        """What the table reports of its attitude since it was opened: the rotation vector (rad,
        tangent frame) of all its moves composed."""

    def close(self) -> None:  # noqa: B027 - optional: a table that holds nothing closes by doing nothing
        """Release the table (a driver's port); the block stays where it is."""

    def __enter__(self) -> Turntable:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
