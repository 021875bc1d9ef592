"""The history's wander test and the σ it hands the next session, on many seeded histories with
known truth (synthetic stored sessions, no fit: milliseconds each): the posterior mean of the
excess variance against an independent quadrature; the warning's false-alarm rate on blocks
within their spec at most the profile's α; the warning on blocks wandering 3–5 × by their fourth
session; the next power-up predicted with the widened wander honest (σ/RMS) on those blocks."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import integrate

from sinsbench.core.review_limits import HistoryLimits, ReviewLimits
from sinsbench.core.units import DEG_PER_H
from sinsbench.history.check import check_block
from sinsbench.history.wander import AxisSeries, block_prior, group_scatter, posterior_wander, scatters
from tests.test_history_prior import LIMITS, SPEC, T0, entries

BLOCKS = 400


def test_the_posterior_mean_is_the_quadrature_of_the_restricted_likelihood() -> None:
    """One axis, equal σ, a constant: the restricted likelihood is V^-(n-1)/2 exp(-SS / 2V) with
    V = σ² + base + s²; under the prior 1/(spec² + s²) on [0, 10⁴ (σ² + base)] (with no spec,
    σ² + base in its place) its posterior mean of s², by scipy's quad, is what the grid gives to 1 %."""
    rng = np.random.default_rng(5)
    sigma, base = 2.0, 1.5
    for n, spread, spec in ((4, 1.0, 0.5), (6, 3.0, 1.0), (9, 5.0, 0.0), (5, 2.0, 0.0)):
        y = rng.normal(0.0, spread, n)
        a = AxisSeries(np.arange(n) * 86400.0, y, np.full(n, sigma))
        ss = float(np.sum((y - y.mean()) ** 2))
        v = sigma**2 + base

        scale = spec**2 if spec > 0 else v

        def post(s2: float, k: int, ss: float = ss, n: int = n, v: float = v, scale: float = scale) -> float:
            V = v + s2
            return s2**k * V ** (-(n - 1) / 2) * math.exp(-ss / (2 * V)) / (scale + s2)

        hi = 1e4 * v
        num = integrate.quad(post, 0.0, hi, args=(1,), points=[v, 10 * v, 100 * v], limit=400)[0]
        den = integrate.quad(post, 0.0, hi, args=(0,), points=[v, 10 * v, 100 * v], limit=400)[0]
        assert posterior_wander([a], base, spec) == pytest.approx(math.sqrt(num / den), rel=0.01)


def _warned(n: int, wander_deg_h: float, seed0: int, blocks: int = BLOCKS) -> float:
    """The share of ``blocks`` histories whose review of session ``n`` warns of a gyro wander:
    the test over the ``n - 1`` sessions before it and its own, at the profile's α."""
    alpha = HistoryLimits().wander_alpha
    hits = 0
    for s in range(blocks):
        es = entries(seed0 + s, n, wander_deg_h * DEG_PER_H)
        sc = group_scatter(es, "g_b", SPEC.gyro_bias_instability, LIMITS.gyro_turn_on, alpha)
        hits += sc is not None and sc.beyond
    return hits / blocks


def test_the_review_warns_as_the_test_says() -> None:
    """The review of a fourth session (check_block) warns of the gyros exactly when the test over
    the four sessions says beyond, at the profile's α."""
    lim = replace(LIMITS, wander_alpha=HistoryLimits().wander_alpha)
    for s in range(20):
        es = entries(60000 + s, 4, 0.03 * DEG_PER_H)
        f = check_block(es[:-1], list(es[-1].corrections), es[-1].started_s, 7, lim, ReviewLimits(), SPEC)
        sc = group_scatter(es, "g_b", SPEC.gyro_bias_instability, lim.gyro_turn_on, lim.wander_alpha)
        assert sc is not None and any(w.kind == "g_b" for w in f.wander) == sc.beyond


def test_a_block_within_its_spec_is_warned_of_at_most_at_the_stated_rate() -> None:
    """400 blocks at their spec (0.01 °/h), their fourth and sixth sessions' review: the share
    warned is within the binomial 99.9 % bound of the profile's α (the test's false-alarm rate)."""
    a = HistoryLimits().wander_alpha
    bound = a + 3.3 * math.sqrt(a * (1 - a) / BLOCKS)
    for n in (4, 6):
        assert _warned(n, 0.01, 1000 * n) <= bound


def test_a_block_wandering_3_to_5_times_its_spec_is_warned_of_by_its_fourth_session() -> None:
    """400 blocks wandering 0.05 °/h (5 × the spec) and 0.03 °/h (3 ×): their fourth session's
    review warns of most of them at the profile's α (the χ² on 9 degrees of freedom: its power
    about 0.85 and 0.45 at α = 0.05), more at the sixth (15 dof)."""
    four = _warned(4, 0.03, 30000, 200)
    assert _warned(4, 0.05, 20000, 200) > 0.75
    assert four > 0.35
    assert _warned(6, 0.03, 40000, 200) > four


@pytest.mark.parametrize(("wander_deg_h", "lo", "hi"), [(0.01, 0.95, 1.3), (0.03, 0.9, 1.15), (0.05, 0.85, 1.15)])
def test_the_next_power_up_on_the_widened_wander_is_honest(wander_deg_h: float, lo: float, hi: float) -> None:
    """Three sessions of a block at its spec, or wandering 3 or 5 × it, predict its fourth
    power-up's gyro corrections (the history's prior: the trend and √(σ_on² + s²), ``s`` the
    posterior mean of the wander): over 200 blocks σ/RMS of (estimate − prediction) against its
    1σ within [lo, hi]: honest beyond the spec (the point estimate it replaced gave 0.84–0.90
    there), on the safe side within it (three sessions cannot show that a block is quiet)."""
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


def test_the_widened_wander_is_the_posterior_mean_and_at_least_the_spec() -> None:
    """The next session's wander is the posterior mean where that exceeds the spec (beyond the
    point estimate on a few sessions: ν / (ν − 2) of it and more), else the spec."""
    es = entries(3, 4, 0.05 * DEG_PER_H)
    sc = next(s for s in scatters(es, SPEC, LIMITS) if s.kind == "g_b")
    assert sc.expected > sc.measured > 0.0
    p = block_prior(es, T0 + 5 * 86400.0, SPEC, LIMITS)
    assert p.wander.gyro_bias_instability == pytest.approx(max(sc.expected, SPEC.gyro_bias_instability))
    assert sc.to_dict()["expected_si"] == sc.expected
