"""Gyrocompassing on the block's history: three surveyed sessions of a seeded block in its history,
the fourth gyrocompassed at 45° latitude with the gyro prior the history gives (the east gyro is
known to nothing else) finds the azimuth to ≤ 0.5° (1σ) within 3σ of the truth and its north and
up gyro corrections within 3σ; with the profile's 10 °/h the review says to survey it. The
command hands the session the history's prior (a real SQLite history): gyrocompassing the
history's gyro prior, surveyed the profile's, and the wander widened where the history measured more."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bench.history_prior import LIMITS, SPEC, T0, block_spec, entry, run_session
from sinsbench.commands.session import _with_history_prior
from sinsbench.core.alignment import GyroPrior
from sinsbench.core.review_limits import ReviewLimits
from sinsbench.core.units import DEG, DEG_PER_H
from sinsbench.files.device_profile import load_profile
from sinsbench.history.hook import SessionHistory
from sinsbench.history.store import HistoryStore
from sinsbench.history.wander import DAY_S, block_prior
from sinsbench.session.config import SessionConfig
from sinsbench.session.review import gyrocompass_check

from .test_history_prior import entries

SECONDS = 120.0  # each session's still data, s (60 s of alignment and a 60 s stage): seconds of CPU


def history_of(seed: int, block) -> list:
    return [entry(run_session(block, seed + k, SPEC, seconds=SECONDS)[0], k, f"G{seed}") for k in range(3)]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [81000, 81100])
def test_a_block_with_three_sessions_gyrocompasses_to_half_a_degree(seed: int) -> None:
    block = block_spec(0.01, 45.0)
    prior = block_prior(history_of(seed, block), T0 + 3 * DAY_S, SPEC, LIMITS)
    assert prior.gyro is not None
    est, rec = run_session(block, seed + 3, prior.wander, prior.gyro, surveyed=False, seconds=SECONDS)
    al = est.alignment
    assert al.method == "gyrocompass" and al.azimuth_sigma_rad <= 0.5 * DEG
    true_az = block.site.azimuth_rad
    assert true_az is not None
    err = (al.azimuth_rad - true_az + math.pi) % (2 * math.pi) - math.pi
    assert abs(err) <= 3 * al.azimuth_sigma_rad
    assert gyrocompass_check(est, ReviewLimits()) is None  # usable: no "survey the azimuth"
    assert est.covariance is not None
    P = np.asarray(est.covariance)[3:, 3:]
    e = est.corrections.g_b - rec.truth_end.g_b
    for u in (rec.C_rest[1], rec.C_rest[2]):  # the true north and up, body axes
        assert abs(float(u @ e)) <= 3 * math.sqrt(float(u @ P @ u))
    profile_prior = load_profile().review.gyro_prior  # 10 °/h: the coarse alignment alone shows its effect
    from sinsbench.core.alignment import align
    from sinsbench.core.error_model import compensate

    DV, DTH = compensate(rec.dv_raw, rec.dth_raw, rec.dt, block.lab)
    n = int(60.0 / rec.dt)
    coarse = align(DV[:n], DTH[:n], rec.dt, block.site.with_azimuth(None), profile_prior)
    assert coarse.azimuth_sigma_rad > 20 * DEG
    assert gyrocompass_check(replace(est, alignment=coarse), ReviewLimits()) is not None


def test_the_command_hands_the_session_the_historys_prior(tmp_path: Path) -> None:
    db = tmp_path / "fleet.sqlite"
    with HistoryStore(str(db)) as store:
        for e in entries(5, 8, 0.05 * DEG_PER_H, spacing_s=3600.0):
            store.add(e)
    profile = load_profile()
    profile = replace(profile, history=LIMITS, noise=replace(profile.noise, wander=SPEC))
    site = block_spec(0.01, 45.0).site
    h = SessionHistory(str(db), profile, None)
    p2, c2 = _with_history_prior(profile, SessionConfig(), site, h, "B1")
    assert c2.gyro_prior == profile.review.gyro_prior  # surveyed: the data alone measure the gyros
    assert p2.noise.wander.gyro_bias_instability > SPEC.gyro_bias_instability  # the measured wander
    p3, c3 = _with_history_prior(profile, SessionConfig(), site.with_azimuth(None), h, "B1")
    assert isinstance(c3.gyro_prior, GyroPrior) and p3.noise.wander == p2.noise.wander
    p4, c4 = _with_history_prior(profile, SessionConfig(), site.with_azimuth(None), h, "another")
    assert c4.gyro_prior == profile.review.gyro_prior and p4.noise.wander == SPEC  # no history: the profile's
    p5, c5 = _with_history_prior(profile, SessionConfig(), site.with_azimuth(None), None, "B1")  # --history off
    assert c5.gyro_prior == profile.review.gyro_prior and p5 is profile
