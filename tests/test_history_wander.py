"""The history's wander test and the σ it hands the next session, on many seeded histories with
known truth (synthetic stored sessions, no fit: milliseconds each): the fleet mixture's posterior
against an independent quadrature, narrow on quiet histories and wide on wandering ones; the
warning's false-alarm rate on blocks within their spec at most the profile's α; the warning on
blocks wandering 3–5 × as often as the Neyman–Pearson bound allows; the next power-up predicted
with the widened wander (σ/RMS) on those blocks."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import integrate

from sinsbench.core.review_limits import HistoryLimits, ReviewLimits
from sinsbench.core.units import DEG_PER_H
from sinsbench.history.check import check_block
from sinsbench.history.wander import (
    WANDER_CEILING,
    WIDENED_TAU_S,
    AxisSeries,
    block_prior,
    group_scatter,
    mixture_tau,
    scatters,
    wander_posterior,
)
from tests.test_history_prior import LIMITS, SIGMA_G, SPEC, T0, entries

BLOCKS = 400


def test_the_mixture_is_the_quadrature_of_the_restricted_likelihood() -> None:
    """One axis, equal σ, a constant: the restricted likelihood is V^-(n-1)/2 exp(-SS / 2V) with
    V = σ² + base + s²; under the fleet prior (s = spec with probability π₀, else log-uniform
    from spec to 30 × spec; with no spec, s = 0 or log-uniform from a tenth of √(σ² + base)) the
    probability beyond the spec and E[s²] by scipy's quad are what the grid gives to 1 %."""
    rng = np.random.default_rng(5)
    sigma, base = 2.0, 1.5
    for n, spread, spec, pi0 in ((4, 1.0, 0.5, 0.8), (6, 3.0, 1.0, 0.5), (9, 5.0, 0.0, 0.9), (5, 2.0, 0.0, 0.8)):
        y = rng.normal(0.0, spread, n)
        a = AxisSeries(np.arange(n) * 86400.0, y, np.full(n, sigma))
        ss = float(np.sum((y - y.mean()) ** 2))
        lo = spec if spec > 0 else 0.1 * math.sqrt(sigma**2 + base)

        def lik(s: float, ss: float = ss, n: int = n) -> float:
            V = sigma**2 + base + s**2
            return V ** (-(n - 1) / 2) * math.exp(-ss / (2 * V))

        span = math.log(WANDER_CEILING)
        m = integrate.quad(lambda s: lik(s) / s, lo, WANDER_CEILING * lo, limit=400)[0] / span
        m2 = integrate.quad(lambda s: s * lik(s), lo, WANDER_CEILING * lo, limit=400)[0] / span
        odds = m / lik(spec) * (1 - pi0) / pi0
        p = odds / (1 + odds)
        got = wander_posterior([a], base, spec, pi0)
        assert got.beyond == pytest.approx(p, rel=0.01)
        assert got.s2 == pytest.approx((1 - p) * spec**2 + p * m2 / m, rel=0.01)


def test_the_mixture_is_narrow_on_a_quiet_history_and_wide_on_a_wandering_one() -> None:
    """Six sessions of 100 blocks at their spec (0.01 °/h) and of 100 wandering 5 × it: the quiet
    blocks' expected wander is at most 1.3 × the spec's on the median, their probability beyond
    it small (median ≤ 0.3); the wandering blocks' is near what their scatter beyond the sessions'
    σ and the turn-on holds (0.05 °/h within 30 % on the median), beyond the spec with a median
    probability ≥ 0.9. (The fleet prior puts half the blocks at their spec; the quiet ones' median
    is 1.22 × the spec, their median probability beyond 0.20.)"""
    med = {}
    for w in (0.01, 0.05):
        got = [
            next(s for s in scatters(entries(7000 + s, 6, w * DEG_PER_H), SPEC, LIMITS) if s.kind == "g_b")
            for s in range(100)
        ]
        med[w] = (np.median([g.expected for g in got]) / DEG_PER_H, np.median([g.p_beyond for g in got]))
    assert 0.01 <= med[0.01][0] <= 0.013 and med[0.01][1] <= 0.3
    assert med[0.05][0] == pytest.approx(0.05, rel=0.3) and med[0.05][1] >= 0.9


def _warned(n: int, wander_deg_h: float, seed0: int, blocks: int = BLOCKS) -> float:
    """The share of ``blocks`` histories whose review of session ``n`` warns of a gyro wander:
    the test over the ``n - 1`` sessions before it and its own, at the profile's α."""
    alpha = HistoryLimits().wander_alpha
    hits = 0
    for s in range(blocks):
        es = entries(seed0 + s, n, wander_deg_h * DEG_PER_H)
        sc = group_scatter(es, "g_b", SPEC.gyro_bias_instability, LIMITS.gyro_turn_on, alpha, LIMITS.at_spec)
        hits += sc is not None and sc.beyond
    return hits / blocks


def test_the_review_warns_as_the_test_says() -> None:
    """The review of a fourth session (check_block) warns of the gyros exactly when the test over
    the four sessions says beyond, at the profile's α."""
    lim = replace(LIMITS, wander_alpha=HistoryLimits().wander_alpha)
    for s in range(20):
        es = entries(60000 + s, 4, 0.03 * DEG_PER_H)
        f = check_block(es[:-1], list(es[-1].corrections), es[-1].started_s, 7, lim, ReviewLimits(), SPEC)
        sc = group_scatter(es, "g_b", SPEC.gyro_bias_instability, lim.gyro_turn_on, lim.wander_alpha, lim.at_spec)
        assert sc is not None and any(w.kind == "g_b" for w in f.wander) == sc.beyond


def test_a_block_within_its_spec_is_warned_of_at_most_at_the_stated_rate() -> None:
    """400 blocks at their spec (0.01 °/h), their fourth and sixth sessions' review: the share
    warned is within the binomial 99.9 % bound of the profile's α (the test's false-alarm rate)."""
    a = HistoryLimits().wander_alpha
    bound = a + 3.3 * math.sqrt(a * (1 - a) / BLOCKS)
    for n in (4, 6):
        assert _warned(n, 0.01, 1000 * n) <= bound


@pytest.mark.parametrize(("n", "factor", "seed0"), [(4, 3.0, 30000), (4, 5.0, 20000), (6, 3.0, 40000)])
def test_the_warning_is_as_often_as_the_information_allows(n: int, factor: float, seed0: int) -> None:
    """200 blocks wandering 3 or 5 × the spec, the review of their fourth or sixth session: the
    share warned is the Neyman–Pearson bound within its binomial 99.9 % band. With every
    session's σ alike the χ² is the likelihood-ratio test of the spec against any wander beyond
    it, the most powerful at α: P(χ²_ν > χ²_ν(1 − α) · V₀ / V₁), V = σ² + σ_on² + s² (0.44 and 0.87
    at the fourth session, 0.66 at 3 × by the sixth); no test on these data warns more often
    at the same false-warning rate."""
    from scipy.stats import chi2

    alpha, dof = HistoryLimits().wander_alpha, 3 * (n - 1)
    v0 = SIGMA_G**2 + LIMITS.gyro_turn_on**2 + SPEC.gyro_bias_instability**2
    v1 = SIGMA_G**2 + LIMITS.gyro_turn_on**2 + (factor * SPEC.gyro_bias_instability) ** 2
    bound = float(chi2.sf(chi2.ppf(1 - alpha, dof) * v0 / v1, dof))
    assert abs(_warned(n, factor * 0.01, seed0, 200) - bound) <= 3.3 * math.sqrt(bound * (1 - bound) / 200)


@pytest.mark.parametrize(("wander_deg_h", "lo", "hi"), [(0.01, 1.03, 1.25), (0.03, 0.87, 1.07), (0.05, 0.82, 1.0)])
def test_the_next_power_up_on_the_widened_wander_is_honest(wander_deg_h: float, lo: float, hi: float) -> None:
    """Three sessions of a block at its spec, or wandering 3 or 5 × it, predict its fourth
    power-up's gyro corrections (the history's prior: the trend and √(σ_on² + s²), ``s`` the
    fleet mixture's mean of the wander, half the blocks at their spec): over 200 blocks σ/RMS of
    (estimate − prediction) against its 1σ within [lo, hi] (±3.5 × its sampling scatter about
    what the mixture gives: 1.14, 0.97, 0.91). Six degrees of freedom cannot tell
    a block at its spec from one at 3 ×: the mixture is honest over the fleet it states, a little
    wide on the quiet blocks and a little narrow on the wanderers."""
    z = []
    for s in range(200):
        es = entries(50000 + s, 4, wander_deg_h * DEG_PER_H)
        p = block_prior(es[:3], es[3].started_s, SPEC, LIMITS)
        assert p.gyro is not None
        for i in range(3):
            c = es[3].correction("g_b", i)
            assert c is not None
            z.append((c.value - p.gyro.mean_b[i]) / math.hypot(p.gyro.sigma_b[i], c.sigma))
    ratio = 1.0 / math.sqrt(float(np.mean(np.square(z))))
    assert lo <= ratio <= hi


def test_the_widened_wander_is_the_mixture_mean_and_at_least_the_spec() -> None:
    """The fit's gyro wander is the mixture's mean where that exceeds the spec, at the τ that
    keeps the mixture's walk intensity; the accelerometers' stays the spec unless the test says
    beyond (a countdown weighs a vertical wander itself), while their prior carries the mean."""
    es = entries(3, 4, 0.05 * DEG_PER_H)
    found = scatters(es, SPEC, LIMITS)
    g = next(s for s in found if s.kind == "g_b")
    f = next(s for s in found if s.kind == "f_b")
    p = block_prior(es, T0 + 5 * 86400.0, SPEC, LIMITS)
    assert g.expected > SPEC.gyro_bias_instability
    assert p.wander.gyro_bias_instability == pytest.approx(g.expected)
    tau = mixture_tau(SPEC.gyro_bias_instability, SPEC.gyro_bias_tau_s, g)
    assert p.wander.gyro_bias_tau_s == pytest.approx(tau) and WIDENED_TAU_S <= tau <= SPEC.gyro_bias_tau_s
    assert not f.beyond and p.wander.accel_bias_instability == SPEC.accel_bias_instability
    assert g.to_dict()["expected_si"] == g.expected and g.to_dict()["p_beyond"] == g.p_beyond


@pytest.mark.parametrize("factor, n", [(50.0, 8), (100.0, 6), (100.0, 10)])
def test_a_block_far_beyond_its_spec_is_carried_at_what_its_scatter_shows(factor: float, n: int) -> None:
    """A damaged block wandering 50–100 × its spec (beyond the fleet prior's ceiling of 30 ×):
    the spec's likelihood underflows, and the posterior must still say beyond (no division by
    zero), and hand the next power-up a wander at least about the one its scatter measures, never
    the ceiling's (20 blocks each)."""
    for s in range(20):
        past = entries(9100 + s, n, factor * SPEC.gyro_bias_instability)
        sc = next(x for x in scatters(past, SPEC, LIMITS) if x.kind == "g_b")
        assert sc.p_beyond == pytest.approx(1.0) and math.isfinite(sc.expected)
        assert sc.measured > WANDER_CEILING * SPEC.gyro_bias_instability  # beyond the prior's ceiling
        assert sc.expected >= 0.9 * sc.measured
        assert block_prior(past, T0 + n * 86400.0, SPEC, LIMITS).wander.gyro_bias_instability >= 0.9 * sc.measured
