"""The short countdown against the issue's yardstick, the paper's 3 × 60 s accuracy: seeded blocks
with three earlier 3 × 60 s sessions in their history, their next power-up met by the paper's
estimator over 3 × 60 s and by 30 s on the history's prior (the same block and seed, each record
its own draw of the noise), the truth known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.history_prior import (
    DAY,
    LIMITS,
    SHORT_ALIGN,
    SHORT_STILL,
    SPEC,
    T0,
    T_ALIGN,
    _z_rows,
    block_spec,
    entry,
    run_session,
)
from sinsbench.estimators.paper import estimate_paper
from sinsbench.history.wander import block_prior

BLOCKS = 4

pytestmark = pytest.mark.xdist_group("short-countdown-yardstick")  # one worker fits the module's blocks once


@pytest.fixture(scope="module")
def met() -> dict[str, np.ndarray]:
    """Per block the errors and 1σ of f_up and the three gyros (SI): the paper's 3 × 60 s and 30 s
    on the prior; and the prior's own 1σ."""
    out: dict[str, list[np.ndarray]] = {"paper_e": [], "short_e": [], "short_s": [], "prior_s": []}
    for b in range(BLOCKS):
        spec = block_spec(0.01)
        past = [entry(run_session(spec, 93000 + 100 * b + k, SPEC)[0], k, f"Y{b}") for k in range(3)]
        prior = block_prior(past, T0 + 3 * DAY, SPEC, LIMITS)
        assert prior.gyro is not None and prior.accel is not None
        seed = 93000 + 100 * b + 3
        _, rec = run_session(spec, seed, prior.wander)  # the 3 × 60 s record
        paper = estimate_paper(rec.dv_raw, rec.dth_raw, rec.dt, spec.lab, spec.site, T_ALIGN)
        short, rec30 = run_session(  # the same block and seed: its own draw of the noise
            spec, seed, prior.wander, prior.gyro, True, SHORT_STILL, prior.accel, True, SHORT_ALIGN
        )
        e_p, _ = _z_rows(paper, rec)
        e_s, s_s = _z_rows(short, rec30)
        up = int(np.argmax(np.abs(rec.C_rest[2])))
        out["paper_e"].append(e_p)
        out["short_e"].append(e_s)
        out["short_s"].append(s_s)
        out["prior_s"].append(np.r_[prior.accel.sigma_b[up], prior.gyro.sigma_b])
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.slow
def test_30_s_on_the_prior_is_honest_against_the_truth(met: dict[str, np.ndarray]) -> None:
    """Every correction of the 30 s countdown within 3.5 of its σ of the truth."""
    assert np.all(np.abs(met["short_e"] / met["short_s"]) < 3.5)


@pytest.mark.slow
def test_the_gyros_reach_the_papers_3_x_60_s_accuracy_from_30_s(met: dict[str, np.ndarray]) -> None:
    """Over the blocks' three gyros, the 30 s countdown's RMS is at most the paper's 3 × 60 s RMS."""
    rms = {k: math.sqrt(float(np.mean(met[k][:, 1:] ** 2))) for k in ("short_e", "paper_e")}
    assert rms["short_e"] <= rms["paper_e"]


@pytest.mark.slow
def test_what_bounds_f_up_is_the_turn_on_repeatability(met: dict[str, np.ndarray]) -> None:
    """The prior's σ of f_up is never below the block's turn-on repeatability, and 30 s of data
    narrow it by no more than their own white σ allows: the 30 s σ is at least
    1 / √(1/σ_prior² + 1/σ_30s²) with σ_30s = VRW / √30 s."""
    assert np.all(met["prior_s"][:, 0] >= LIMITS.accel_turn_on)
    vrw = block_spec(0.01).noise.accel_vrw
    floor = 1.0 / np.sqrt(1.0 / met["prior_s"][:, 0] ** 2 + SHORT_STILL / vrw**2)
    assert np.all(met["short_s"][:, 0] >= 0.95 * floor)
