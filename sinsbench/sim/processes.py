"""The random processes of the simulated block with a memory, as functions of the time since
power-up and the power-up's seed (keyed random streams, so chunks join without a step): the
Gauss–Markov bias and the bias random walk on their grids, the AR(1) recursion under them, and
band-limited noise (vibration); docs/method.md §7 (the simulated pad)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.special import ar1_filter

# Keys of the random streams of a power-up's continuous processes (see _keyed_normals).
_STREAM_GM_ACCEL, _STREAM_GM_GYRO, _STREAM_RW_ACCEL, _STREAM_RW_GYRO, _STREAM_GUST = 1, 2, 3, 4, 5


_STREAM_TEMPERATURE = 6


_KEYED_BLOCK = 4096


_RW_STEP_S = 0.1


def _keyed_normals(seed: int, stream: int, m: int) -> NDArray[np.float64]:
    """The first ``m`` (3-vector) standard normals of stream ``stream`` of the power-up ``seed``:
    drawn in keyed blocks, so the first values never depend on how many are asked for."""
    blocks = [
        np.random.default_rng([seed, stream, b]).standard_normal((_KEYED_BLOCK, 3))
        for b in range(-(-m // _KEYED_BLOCK))
    ]
    return np.concatenate(blocks)[:m] if blocks else np.zeros((0, 3))


def _interp_grid(values: NDArray[np.float64], step: float, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear interpolation of grid ``values`` (at ``j·step``, shape (J, 3)) at times ``t``."""
    x = np.asarray(t, dtype=float) / step
    j = np.clip(np.floor(x).astype(np.int64), 0, values.shape[0] - 2)
    u = (x - j)[:, None]
    return np.asarray(values[j] * (1 - u) + values[j + 1] * u, dtype=np.float64)


def gauss_markov_at(t: NDArray[np.float64], seed: int, stream: int, sigma: float, tau: float) -> NDArray[np.float64]:
    """(n, 3) first-order Gauss–Markov process (stationary 1σ ``sigma``, correlation time ``tau`` s)
    at times ``t`` (s since power-up) of the power-up ``seed``: exact on a grid of ``tau/50``
    (0.1 s at most, 1 ms at least) from its stationary start at power-up, linear between."""
    t = np.asarray(t, dtype=float)
    if sigma <= 0.0 or t.shape[0] == 0:
        return np.zeros((t.shape[0], 3))
    step = float(np.clip(tau / 50.0, 1e-3, _RW_STEP_S))
    J = int(np.ceil(max(float(t.max()), 0.0) / step)) + 2
    z = _keyed_normals(seed, stream, J)
    phi = float(np.exp(-step / tau))
    w = z[1:] * (sigma * np.sqrt(1.0 - phi**2))
    x0 = z[0] * sigma
    grid = np.concatenate([x0[None], ar1_filter(w, phi, x0)])
    return _interp_grid(grid, step, t)


def random_walk_at(t: NDArray[np.float64], seed: int, stream: int, rw: float) -> NDArray[np.float64]:
    """(n, 3) random walk of ``rw`` per √s (1σ per axis), 0 at power-up, at times ``t`` (s since
    power-up) of the power-up ``seed``: exact on a 0.1 s grid, linear between."""
    t = np.asarray(t, dtype=float)
    if rw <= 0.0 or t.shape[0] == 0:
        return np.zeros((t.shape[0], 3))
    J = int(np.ceil(max(float(t.max()), 0.0) / _RW_STEP_S)) + 2
    z = _keyed_normals(seed, stream, J - 1) * (rw * np.sqrt(_RW_STEP_S))
    grid = np.concatenate([np.zeros((1, 3)), np.cumsum(z, axis=0)])
    return _interp_grid(grid, _RW_STEP_S, t)


def _gauss_markov(rng: np.random.Generator, n: int, dt: float, sigma: float, tau: float) -> NDArray[np.float64]:
    """(n, 3) first-order Gauss–Markov process of stationary 1σ ``sigma``, correlation time ``tau``
    (s), exact on the sample grid, drawn from ``rng`` (a record that is its own power-up)."""
    if sigma <= 0.0 or n == 0:
        return np.zeros((n, 3))
    phi = np.exp(-dt / tau)
    w = rng.standard_normal((n, 3)) * sigma * np.sqrt(1.0 - phi**2)
    x0 = rng.standard_normal(3) * sigma
    return ar1_filter(w, phi, x0)


def _band_noise(
    rng: np.random.Generator, n: int, dt: float, band: tuple[float, float], rms: float
) -> NDArray[np.float64]:
    """Gaussian noise of RMS ``rms`` with a flat spectrum over ``band`` (Hz), clipped to 0.45/dt."""
    if n < 4 or rms <= 0:
        return np.zeros(n)
    lo, hi = band
    nyq = 0.45 / dt
    hi_c = min(hi, nyq)
    if hi_c <= lo:
        return np.zeros(n)
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, dt)
    spec[(f < lo) | (f > hi_c)] = 0.0
    x = np.fft.irfft(spec, n)
    s = x.std()
    # Keep the PSD level: only the part of the band below the clip survives.
    return x * (rms * np.sqrt((hi_c - lo) / (hi - lo)) / s) if s > 0 else x
