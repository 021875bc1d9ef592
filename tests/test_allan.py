"""The Allan deviation and the noise figures (sinsbench/core/allan.py) against noise of known
figures: white rate noise, rate random walk, flicker (bias instability) and a first-order
Gauss–Markov bias, each with a fixed seed, array-level (the point is the maths)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sinsbench.core.allan import (
    BIAS_INSTABILITY_FACTOR,
    AllanAccumulator,
    allan_deviation,
    chi2_quantile,
    edf,
    gauss_markov_shape,
    noise_figures,
    normal_quantile,
)
from sinsbench.core.units import DEG_PER_SQRT_H, UG_PER_SQRT_HZ

DT = 0.005  # 200 Hz, the SINS-R1 default
N_GYRO = 0.02 * DEG_PER_SQRT_H  # the quiet scenario's ARW, rad/√s
N_ACCEL = 50.0 * UG_PER_SQRT_HZ  # its VRW, m/s/√s


def white(rng: np.random.Generator, n: int, coeff: float) -> np.ndarray:
    """(n, 3) increments of white rate noise of coefficient ``coeff`` (unit/√s)."""
    return rng.standard_normal((n, 3)) * coeff * math.sqrt(DT)


def direct_avar(x: np.ndarray, m: int) -> np.ndarray:
    """The overlapping Allan variance by its definition, a loop over the clusters (slow, plain)."""
    rate = x / DT
    means = np.array([rate[k : k + m].mean(axis=0) for k in range(len(x) - m + 1)])
    d = means[m:] - means[:-m]
    return 0.5 * np.mean(d**2, axis=0)


def test_overlapping_avar_is_the_definition() -> None:
    rng = np.random.default_rng(1)
    x = white(rng, 600, N_GYRO) + 3e-7  # a constant rate cancels
    ad = allan_deviation(x, DT, taus=np.array([DT, 5 * DT, 40 * DT]))
    for j, m in enumerate((1, 5, 40)):
        np.testing.assert_allclose(ad.adev[j] ** 2, direct_avar(x, m), rtol=1e-9)
    assert list(ad.clusters) == [1, 5, 40]


def test_default_taus_run_from_one_sample_to_a_quarter_of_the_record() -> None:
    ad = allan_deviation(white(np.random.default_rng(2), 4000, N_GYRO), DT)
    assert ad.tau[0] == pytest.approx(DT)
    assert 1000 * DT / 1.34 < ad.tau[-1] <= 1000 * DT  # the last grid point at or below T/4
    ratios = ad.tau[1:] / ad.tau[:-1]
    assert np.all(ratios > 1.0) and ratios.max() <= 2.0 and ratios[-5:].max() < 1.4  # 8 a decade


def test_accumulator_is_the_batch_curve_piece_by_piece() -> None:
    """The live running sums, fed in pieces of random length, give the batch curve of all the data
    fed (same τ, same values), and forget everything on reset."""
    rng = np.random.default_rng(8)
    x = white(rng, 7777, N_GYRO) + np.array([1e-3, 2e-3, -4e-3])
    acc = AllanAccumulator(DT, max_tau_s=100.0)
    i = 0
    while i < len(x):
        k = int(rng.integers(1, 300))
        acc.feed(x[i : i + k])
        i += k
    live, batch = acc.deviation(), allan_deviation(x, DT)
    assert live is not None
    np.testing.assert_allclose(live.tau, batch.tau)
    np.testing.assert_allclose(live.adev, batch.adev, rtol=1e-9)
    np.testing.assert_allclose(live.dof, batch.dof)
    acc.reset()
    assert acc.deviation() is None
    acc.feed(x[:1000])
    again = acc.deviation()
    assert again is not None
    np.testing.assert_allclose(again.adev, allan_deviation(x[:1000], DT).adev, rtol=1e-9)


def test_quantiles() -> None:
    assert normal_quantile(0.975) == pytest.approx(1.959964, abs=1e-5)
    assert normal_quantile(0.5) == pytest.approx(0.0, abs=1e-12)
    # Wilson-Hilferty against the tabulated χ² quantiles (ν = 5, 30: 1.145/11.07, 18.49/43.77)
    np.testing.assert_allclose(chi2_quantile(0.05, np.array([5.0, 30.0])), [1.145, 18.49], rtol=0.02)
    np.testing.assert_allclose(chi2_quantile(0.95, np.array([5.0, 30.0])), [11.07, 43.77], rtol=0.02)


def test_edf_formulas() -> None:
    # white FM at m = 1 of N = 1001 phase points: [3·1000/2 − 2·999/1001]·4/9 = 665.8
    assert edf(1001, np.array([1.0]), np.array([0]))[0] == pytest.approx((1500 - 2 * 999 / 1001) * 4 / 9)
    # dof fall with τ for every noise type
    m = np.array([1.0, 10.0, 100.0])
    for alpha in (0, -1, -2):
        nu = edf(1001, m, np.full(3, alpha))
        assert np.all(np.diff(nu) < 0)


def test_white_noise_figures_within_their_uncertainty() -> None:
    """ARW/VRW of white noise: N within 3 stated σ on every axis, and the stated σ itself about
    the theory's (a 60 s record gives N to under 1 %)."""
    rng = np.random.default_rng(3)
    for coeff in (N_GYRO, N_ACCEL):
        fig = noise_figures(allan_deviation(white(rng, 12000, coeff), DT))
        assert np.all(np.abs(fig.n - coeff) < 3 * fig.n_sigma), (fig.n / coeff, fig.n_sigma / coeff)
        assert np.all(fig.n_sigma / coeff < 0.02)
        assert np.all(fig.n_sigma / coeff > 0.002)
        lower, upper = fig.n_bounds(0.999)
        assert np.all(lower < coeff) and np.all(upper > coeff)


def test_stated_sigma_covers_the_scatter_over_seeds() -> None:
    """The figures' σ (with the correlation factor) is the scatter of N̂ over seeds: 20 seeds × 3
    axes of 30 s of white noise, the RMS of (N̂ − N)/σ is 0.6–1.3."""
    pulls = []
    for seed in range(20):
        fig = noise_figures(allan_deviation(white(np.random.default_rng(100 + seed), 6000, N_GYRO), DT))
        pulls.append((fig.n - N_GYRO) / fig.n_sigma)
    rms = float(np.sqrt(np.mean(np.square(pulls))))
    assert 0.6 < rms < 1.3, rms


def test_rate_random_walk() -> None:
    """White + rate random walk crossing at τ = √3 N/K ≈ 5 s: both N and K within 3σ."""
    rng = np.random.default_rng(4)
    n = 60000
    k_true = N_GYRO / 3.0
    rate = np.cumsum(rng.standard_normal((n, 3)) * k_true * math.sqrt(DT), axis=0)
    x = white(rng, n, N_GYRO) + rate * DT
    fig = noise_figures(allan_deviation(x, DT))
    assert np.all(np.abs(fig.n - N_GYRO) < 3 * fig.n_sigma), fig.n / N_GYRO
    assert np.all(np.abs(fig.k - k_true) < 3 * fig.k_sigma), (fig.k / k_true, fig.k_sigma / k_true)
    assert np.all(fig.k_sigma < 0.5 * k_true)
    white_only = noise_figures(allan_deviation(white(rng, n, N_GYRO), DT))
    assert np.all(white_only.k < 3 * white_only.k_sigma + 0.1 * k_true)  # no RRW: K consistent with 0


def flicker(rng: np.random.Generator, n: int, b: float) -> np.ndarray:
    """(n, 3) increments of flicker rate noise, IEEE Std 952 S(f) = B²/(2π f) (two-sided): shaped
    white noise over 16 × the record, of which the first n samples (so the record sees the low
    frequencies a finite, periodic series would lack)."""
    n_all = 16 * n
    f = np.fft.rfftfreq(n_all, DT)
    s = np.zeros_like(f)
    s[1:] = b**2 / (math.pi * f[1:])  # one-sided: twice IEEE 952's B²/(2πf), as white noise is 2N²
    amp = np.sqrt(s * n_all / (2 * DT))[:, None]
    spec = amp * (rng.standard_normal((f.size, 3)) + 1j * rng.standard_normal((f.size, 3))) / math.sqrt(2)
    return np.fft.irfft(spec, n_all, axis=0)[:n] * DT


def test_bias_instability_is_the_flat_floor() -> None:
    """Flicker rate noise of B = 2N/√s over white noise (200 s): the fitted floor / 0.664 within
    3σ of B on every axis, N still within 3σ; white noise alone has no floor (B an upper bound)."""
    rng = np.random.default_rng(5)
    n = 40000
    b_true = 2.0 * N_GYRO
    fig = noise_figures(allan_deviation(white(rng, n, N_GYRO) + flicker(rng, n, b_true), DT))
    assert np.all(fig.b_resolved)
    assert np.all(np.abs(fig.b - b_true) < 3 * fig.b_sigma), (fig.b / b_true, fig.b_sigma / b_true)
    assert np.all(fig.b_sigma < 0.2 * b_true)
    assert np.all(np.abs(fig.n - N_GYRO) < 3 * fig.n_sigma)
    alone = noise_figures(allan_deviation(white(rng, 6000, N_GYRO), DT))
    assert not np.any(alone.b_resolved)
    assert np.all(alone.b < 0.2 * N_GYRO)  # white noise of N: no floor worth a fraction of N/√s


def gm_avar(tau_m: np.ndarray, sigma: float, t_c: float, coeff: float) -> np.ndarray:
    """The exact Allan variance of white noise ``coeff`` plus the simulator's discrete first-order
    Gauss–Markov rate (stationary σ, correlation time t_c), at cluster sizes ``tau_m``."""
    phi = math.exp(-DT / t_c)

    def d(m: int) -> float:  # E[(θ(t + m dt) − θ(t))²] of the GM part
        k = np.arange(1, m)
        return DT**2 * sigma**2 * (m + 2 * float(np.sum((m - k) * phi**k)))

    gm = np.array([(4 * d(int(m)) - d(2 * int(m))) / (2 * (m * DT) ** 2) for m in tau_m])
    return gm + coeff**2 / (tau_m * DT)


def test_gauss_markov_curve_within_its_intervals_and_n_unbiased() -> None:
    """A Gauss–Markov bias (σ = 2N/√s, T_c = 5 s: its hump well above the white floor near T_c),
    300 s: the measured curve lies within its 99.7 % intervals about the exact one at 97 % of the
    τ; N within 3σ; B within 3σ of the exact curve's lowest point / 0.664."""
    rng = np.random.default_rng(6)
    n, t_c, sigma = 60000, 5.0, 2.0 * N_GYRO
    phi = math.exp(-DT / t_c)
    w = rng.standard_normal((n, 3)) * sigma * math.sqrt(1 - phi**2)
    gm = np.empty((n, 3))
    gm[0] = rng.standard_normal(3) * sigma
    for i in range(1, n):  # the simulator's recursion (a loop here in the test only)
        gm[i] = phi * gm[i - 1] + w[i]
    x = white(rng, n, N_GYRO) + gm * DT
    ad = allan_deviation(x, DT, confidence=0.997)
    exact = np.sqrt(gm_avar(ad.clusters.astype(float), sigma, t_c, N_GYRO))
    inside = (ad.ci_low <= exact[:, None]) & (exact[:, None] <= ad.ci_high)
    assert inside.mean() > 0.97, ad.tau[~inside.all(axis=1)]
    fig = noise_figures(allan_deviation(x, DT))
    assert np.all(np.abs(fig.n - N_GYRO) < 3 * fig.n_sigma), fig.n / N_GYRO
    b_exact = exact.min() / BIAS_INSTABILITY_FACTOR
    assert np.all(np.abs(fig.b - b_exact) < 3 * fig.b_sigma), fig.b / b_exact


def test_bad_input_is_a_value_error_naming_it() -> None:
    x = white(np.random.default_rng(7), 100, N_GYRO)
    with pytest.raises(ValueError, match="n, 3"):
        allan_deviation(x[:, :2], DT)
    with pytest.raises(ValueError, match="at least"):
        allan_deviation(x[:5], DT)
    with pytest.raises(ValueError, match="dt"):
        allan_deviation(x, 0.0)
    with pytest.raises(ValueError, match="T/2"):
        allan_deviation(x, DT, taus=np.array([60 * DT]))
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        allan_deviation(bad, DT)


def test_gauss_markov_shape_is_the_closed_form_and_its_limits() -> None:
    """The Gauss–Markov Allan variance: the exact discrete one of the simulator's recursion (the
    test's :func:`gm_avar`) within 1 % at τ from 0.1 to 10 × T_c, a rate random walk of K² = 2σ²/T_c
    well below T_c and white noise of N² = 2σ²T_c well above."""
    t_c, sigma = 5.0, 2.0 * N_GYRO
    m = np.array([100.0, 1000.0, 5000.0, 10000.0])
    exact = gm_avar(m, sigma, t_c, 0.0)
    np.testing.assert_allclose(sigma**2 * gauss_markov_shape(m * DT, t_c), exact, rtol=0.01)
    tau = np.array([1e-4, 1e-2]) * t_c
    np.testing.assert_allclose(gauss_markov_shape(tau, t_c), 2.0 * tau / (3.0 * t_c), rtol=0.01)
    np.testing.assert_allclose(gauss_markov_shape(np.array([1e4 * t_c]), t_c), [2.0 / 1e4], rtol=1e-3)
    # below τ/T_c = 0.01 the series, which is the closed form there (computed here in full)
    x = np.array([0.003, 0.0099999])
    closed = (2.0 / x) * (1.0 - (3.0 - 4.0 * np.exp(-x) + np.exp(-2.0 * x)) / (2.0 * x))
    np.testing.assert_allclose(gauss_markov_shape(x * t_c, t_c), closed, rtol=1e-5)


@pytest.mark.slow
def test_wander_rate_random_walk_is_fitted_apart_from_the_gauss_markov_bias() -> None:
    """The ``wander`` scenario's block (Gauss–Markov 20 µg / 0.2 °/h, T_c 120 s; random walks
    30 µg/√h and 0.8 °/h/√h) over an hour, seed 1: the Gauss–Markov fit puts every accelerometer's
    injected K within its 68 % interval (two of the three gyros': seeds 1–6 cover 94 % and 89 %),
    and the accelerometers' bias σ and T_c within theirs, where the
    power-law fit alone reads the bias as a K about three times the injected one, 3.7–5.4σ above it."""
    from sinsbench.sim.physics import simulate
    from sinsbench.sim.scenarios import load_scenario

    sc = load_scenario("wander")
    rec = simulate(sc.spec, 3600.0, 1)
    noise = sc.spec.noise
    for x, k_true, gm_true, t_true, accel in (
        (rec.dv_counts * rec.dv_lsb, noise.accel_rrw, noise.accel_bias_instability, noise.accel_bias_tau, True),
        (rec.dth_counts * rec.dth_lsb, noise.gyro_rrw, noise.gyro_bias_instability, noise.gyro_bias_tau, False),
    ):
        ad = allan_deviation(np.asarray(x, dtype=float), rec.dt)
        fig = noise_figures(ad, gauss_markov=True)
        assert fig.k_low is not None and fig.k_high is not None and fig.gm is not None
        inside = (fig.k_low <= k_true) & (k_true <= fig.k_high)
        if not accel:  # 68 % intervals: all three axes inside for 31 % of seeds; two of three here
            assert np.count_nonzero(inside) >= 2, (fig.k_low / k_true, fig.k_high / k_true)
            continue  # the gyros' bias is not resolved on every axis within an hour: only K is asserted
        assert np.all(inside), (fig.k_low / k_true, fig.k_high / k_true)
        assert fig.gm_sigma is not None and fig.gm_tau is not None
        assert np.all(np.abs(fig.gm - gm_true) < fig.gm_sigma), fig.gm / gm_true
        assert np.all((fig.gm_tau[:, 1] <= t_true) & (t_true <= fig.gm_tau[:, 2])), fig.gm_tau
        plain = noise_figures(ad)
        assert np.all(plain.k - k_true > 3.0 * plain.k_sigma), (plain.k / k_true, plain.k_sigma / k_true)
        assert np.all(plain.k > 2.5 * k_true)
