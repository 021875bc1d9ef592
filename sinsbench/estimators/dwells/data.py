"""What the plan fit takes from each dwell's compensated still increments: the sums of a window
(:class:`Chunk`, :func:`chunk`) and a dwell's means, sub-mean variance and still time
(:class:`DwellData`, :func:`combine`); docs/method.md §8."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class DwellData:
    """What the fit takes from one dwell's compensated still increments (body axes, SI).

    Attributes:
        f_mean, w_mean: mean specific force (m/s²) and angular rate (rad/s).
        f_pos, f_neg: means of the positive and negative parts of the force, m/s².
        sub_var: variance of the one-second sub-means, per channel (f then ω), SI².
        sub_dof: its degrees of freedom (sub-means − 1; 0: not measured).
        seconds: length of the data, s.
    """

    f_mean: NDArray[np.float64]
    w_mean: NDArray[np.float64]
    f_pos: NDArray[np.float64]
    f_neg: NDArray[np.float64]
    sub_var: NDArray[np.float64]
    sub_dof: int
    seconds: float
    sub_seconds: float


class Chunk(NamedTuple):
    """Sums of one window of compensated increments (a stage, an alignment window): samples,
    the sums of ``DV`` (m/s), ``DTH`` (rad) and of ``DV``'s positive and negative parts, and the
    one-second sub-means of force and rate (rows; a window's last partial second is left out)."""

    n: int
    dv: NDArray[np.float64]
    dth: NDArray[np.float64]
    pos: NDArray[np.float64]
    neg: NDArray[np.float64]
    sub_f: NDArray[np.float64]
    sub_w: NDArray[np.float64]


def chunk(DV: NDArray[np.float64], DTH: NDArray[np.float64], dt: float, block_seconds: float) -> Chunk:
    """The :class:`Chunk` of one window."""
    n = DV.shape[0]
    m = max(1, round(block_seconds / dt))
    k = n // m
    sub_f = DV[: k * m].reshape(k, m, 3).sum(1) / (m * dt)
    sub_w = DTH[: k * m].reshape(k, m, 3).sum(1) / (m * dt)
    return Chunk(n, DV.sum(0), DTH.sum(0), np.maximum(DV, 0.0).sum(0), np.minimum(DV, 0.0).sum(0), sub_f, sub_w)


def combine(chunks: list[Chunk], dt: float, block_seconds: float) -> DwellData:
    """One dwell's :class:`DwellData` from its windows."""
    n = sum(c.n for c in chunks)
    T = n * dt
    sub_f = np.concatenate([c.sub_f for c in chunks])
    sub_w = np.concatenate([c.sub_w for c in chunks])
    k = sub_f.shape[0]
    var = np.r_[sub_f.var(0, ddof=1), sub_w.var(0, ddof=1)] if k >= 2 else np.full(6, np.nan)
    m = max(1, round(block_seconds / dt))

    def total(name: str) -> NDArray[np.float64]:
        return np.sum([getattr(c, name) for c in chunks], axis=0) / T

    return DwellData(
        total("dv"),
        total("dth"),
        total("pos"),
        total("neg"),
        var,
        max(k - 1, 0),
        T,
        m * dt,
    )
