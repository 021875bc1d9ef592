"""A still block's gyro noise is what its grade states, channel by channel, and the still bound is
what a filter knowing that noise computes: on the ARW 0.05 °/√h, VRW 150 µg/√Hz block of
bench.accuracy's grid, the white noise each gyro channel carries is the generator's own normals ×
ARW·√dt (nothing filtered, shared between channels or clamped), its spread and Allan deviation are
the stated ARW's, and the steady still filter's σ is N/√T_still (docs/benchmarks.md "The bound on
every grade of block")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.accuracy import BOUND_CASES, T_STILL, _case_spec, pad_bound
from sinsbench.core.error_model import compensate
from sinsbench.estimators.batch import MOTION_COL
from sinsbench.sim.physics import BlockSpec, SimRecord, simulate

CASE = BOUND_CASES[4]  # ARW 0.05 °/√h, VRW 150 µg/√Hz, Z up at 35.7° N
CELL_SEED = 110_000  # bench.accuracy's first seed of this case (10000·(k + 1), k = 10)


def _rate_error(spec: BlockSpec, rec: SimRecord) -> np.ndarray:
    """The compensated gyro rate less the Earth rate and the truth's bias: the record's gyro
    noise, rad/s, shape (n, 3)."""
    _, DTH = compensate(rec.dv_raw, rec.dth_raw, rec.dt, spec.lab)
    return DTH / rec.dt - spec.C_bt.T @ spec.site.w_ie_t() + rec.truth.g_b


def _allan(w: np.ndarray, dt: float, m: int) -> np.ndarray:
    """Overlapping Allan deviation of the rate ``w`` (rad/s, (n, 3)) at τ = m·dt, rad/s."""
    th = np.concatenate([np.zeros((1, 3)), np.cumsum(w * dt, axis=0)])
    d = th[2 * m :] - 2 * th[m:-m] + th[: -2 * m]
    return np.sqrt(np.mean(d**2, axis=0) / (2 * (m * dt) ** 2))


def test_each_gyro_channel_carries_the_generators_normals_times_its_arw() -> None:
    """The cell's first record: its gyro noise, sample by sample, is ARW/√dt × the standard
    normals its seed's generator draws after the six turn-on ones and the accelerometers' (the
    simulator's stated order), to the quantization of 1 LSB per sample: no filter, no noise
    shared by the channels of the two 2-DOF gyros, no clamp."""
    spec, _, _ = _case_spec(CASE)
    rec = simulate(spec, T_STILL, CELL_SEED)
    rng = np.random.default_rng(CELL_SEED)
    rng.standard_normal(6)  # the turn-on biases
    rng.standard_normal((rec.n, 3))  # the accelerometers' white noise
    expected = rng.standard_normal((rec.n, 3)) * (spec.noise.gyro_arw / math.sqrt(rec.dt))
    lsb_rate = spec.dth_lsb / rec.dt
    err = _rate_error(spec, rec) - expected
    assert np.abs(err).max() < 1.5 * lsb_rate  # 1e-7 rad/s against a noise of 1.5e-4 rad/s per sample
    assert np.abs(err.mean(axis=0)).max() < 1e-3 * spec.noise.gyro_arw / math.sqrt(T_STILL)


@pytest.mark.slow
def test_the_gyro_noise_has_the_stated_arw_on_every_channel_and_every_scale() -> None:
    """Over 120 records of 60 s (seeds of no benchmark table): the per-sample spread and the
    Allan deviation at 0.1, 1 and 10 s are ARW/√τ on each channel; the record means scatter as
    ARW/√T; the channels' means are uncorrelated."""
    spec, _, _ = _case_spec(CASE)
    arw = spec.noise.gyro_arw
    T = 60.0
    spread, allan, means = [], [], []
    for seed in range(3000, 3120):
        rec = simulate(spec, T, seed)
        w = _rate_error(spec, rec)
        spread.append(w.std(axis=0) * math.sqrt(rec.dt) / arw)
        allan.append([_allan(w, rec.dt, m) * math.sqrt(m * rec.dt) / arw for m in (10, 100, 1000)])
        means.append(w.mean(axis=0) * math.sqrt(T) / arw)
    assert np.all(np.abs(np.mean(spread, axis=0) - 1.0) < 0.005)  # 720 000 samples a channel
    adev = np.sqrt(np.mean(np.square(allan), axis=0))  # (τ, channel)
    tolerance = np.array([0.01, 0.03, 0.11])[:, None]  # 4 × its draw's 1σ from 120 records: 0.2, 0.7, 2.6 %
    assert np.all(np.abs(adev - 1.0) < tolerance), adev
    m = np.array(means)
    rms = np.sqrt(np.mean(m**2, axis=0))
    assert np.all(np.abs(rms - 1.0) < 0.2), rms  # 120 means a channel: ±6.5 % at 1σ
    corr = np.corrcoef(m.T)[np.triu_indices(3, 1)]
    assert np.all(np.abs(corr) < 0.3), corr  # ±0.09 at 1σ


def test_the_still_bound_is_what_the_filter_knowing_the_noise_computes() -> None:
    """The bound bench.accuracy divides by, N/√T_still with T_still the whole record (the 60 s
    alignment's share in it) and the one ARW on every axis, is the steady still filter's σ given
    the true white noise: every gyro to 0.5 %, the vertical accelerometer to 1 %."""
    spec, _, bound = _case_spec(CASE)
    rec = simulate(spec, T_STILL, CELL_SEED)
    rw = np.zeros(MOTION_COL + 1)
    rw[MOTION_COL] = 1.0  # still, steady
    sigma, _ = pad_bound(spec, rec, rw)
    ratio = sigma / bound
    assert np.all(np.abs(ratio[3:] - 1.0) < 0.005), ratio
    assert abs(ratio[2] - 1.0) < 0.01, ratio
