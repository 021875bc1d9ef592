"""The fit's accelerometer floor against a history whose vertical accelerometer scatters beyond
its spec: the floor stays the spec (a countdown weighs a vertical wander itself, and a scatter
between power-ups cannot tell a wander from a turn-on beyond its repeatability), while the
prior of the next power-up's value carries the wander the history expects."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sinsbench.core.units import UG
from sinsbench.history.entry import SessionEntry
from sinsbench.history.wander import block_prior, scatters
from tests.test_history_prior import LIMITS, SPEC, T0, entries


def scattered(past: list[SessionEntry], sigma_f: float, seed: int) -> list[SessionEntry]:
    """``past`` with the vertical accelerometer's corrections drawn at 1σ ``sigma_f`` (m/s²) about 40 µg."""
    rng = np.random.default_rng(seed)
    out = []
    for e in past:
        f = 40 * UG + sigma_f * rng.normal()
        corr = tuple(replace(c, value=f) if (c.kind, c.axis) == ("f_b", 0) else c for c in e.corrections)
        out.append(replace(e, corrections=corr))
    return out


@pytest.mark.parametrize("seed", [4, 5])
def test_an_accelerometer_scatter_beyond_the_spec_widens_the_prior_not_the_fit(seed: int) -> None:
    past = scattered(entries(seed, 6, 0.0), 60 * UG, seed)  # 6 × the 10 µg turn-on between power-ups
    f = next(s for s in scatters(past, SPEC, LIMITS) if s.kind == "f_b")
    assert f.beyond and f.expected > 3 * SPEC.accel_bias_instability
    p = block_prior(past, T0 + 7 * 86400.0, SPEC, LIMITS)
    assert p.wander.accel_bias_instability == SPEC.accel_bias_instability
    assert p.wander.accel_bias_tau_s == SPEC.accel_bias_tau_s
    assert p.accel is not None
    assert p.accel.sigma_b[0] > math.hypot(LIMITS.accel_turn_on, f.expected)
