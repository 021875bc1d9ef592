"""The block's history as a prior: the scatter of its corrections between sessions tested against
their σ, the turn-on repeatability and the specified wander (a block beyond it is warned of with
the factor, and the next session's fit carries the wander it expects); sessions within a day are
scatter, not a trend; the prior a session takes from a real SQLite history; the profile's new
keys read in SI and refused by name; the gyro prior a record keeps for its replay."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.alignment import GyroPrior
from sinsbench.core.allan import WanderSpec
from sinsbench.core.review_limits import HistoryLimits, ReviewLimits
from sinsbench.core.units import DEG_PER_H, UG
from sinsbench.errors import RecordError
from sinsbench.estimators import make_estimator
from sinsbench.estimators.batch import BatchEstimator
from sinsbench.files.device_profile import load_profile
from sinsbench.files.tomlcheck import ConfigError
from sinsbench.history.check import check_block
from sinsbench.history.entry import Correction, SessionEntry
from sinsbench.history.hook import SessionHistory
from sinsbench.history.store import HistoryStore
from sinsbench.history.wander import DAY_S, WIDENED_TAU_S, block_prior, scatters, series
from sinsbench.session.config import SessionConfig
from sinsbench.session.replay import recorded_gyro_prior

T0 = 1.8e9
SPEC = WanderSpec(accel_bias_instability=5 * UG, gyro_bias_instability=0.01 * DEG_PER_H)
LIMITS = HistoryLimits(accel_turn_on=10 * UG, gyro_turn_on=0.02 * DEG_PER_H)
SIGMA_G = 0.02 * DEG_PER_H  # each session's own gyro 1σ
SIGMA_F = 5 * UG


def entries(seed: int, n: int, gyro_wander: float, spacing_s: float = DAY_S, serial: str = "B1") -> list[SessionEntry]:
    """``n`` GO sessions of one block: per axis a fixed correction, the turn-on and a Gauss–Markov
    end value of 1σ ``gyro_wander`` (rad/s) drawn afresh each power-up, and each session's own
    error at its stated σ; the vertical accelerometer within its spec."""
    rng = np.random.default_rng(seed)
    g0 = np.array([1.2, -1.8, 0.9]) * DEG_PER_H
    out = []
    for k in range(n):
        g = g0 + rng.normal(0, 1, 3) * math.hypot(LIMITS.gyro_turn_on, gyro_wander) + rng.normal(0, SIGMA_G, 3)
        f = 40 * UG + rng.normal() * math.hypot(LIMITS.accel_turn_on, SPEC.accel_bias_instability, SIGMA_F)
        corr = [Correction("g_b", i, float(g[i]), SIGMA_G, True) for i in range(3)]
        corr += [Correction("f_b", 0, float(f), SIGMA_F, True)]
        corr += [Correction("f_b", i, 0.0, 1e-3, False) for i in (1, 2)]
        t = T0 + k * spacing_s
        out.append(
            SessionEntry(
                f"{serial}-{seed}-{k}", serial, "2027-01-15T08:00:00Z", t, "written",
                identity={"coefficient_crc": 7, "serial": serial}, review_go=True, corrections=tuple(corr),
            )
        )
    return out


def gyro_scatter(past: list[SessionEntry]):
    return next(s for s in scatters(past, SPEC, LIMITS) if s.kind == "g_b")


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_block_wandering_beyond_its_spec_is_found_with_the_factor(seed: int) -> None:
    """5 × the spec (0.05 °/h) over eight sessions (the test's power there is about 0.95): beyond,
    the measured wander within a factor 2 of the truth, a warning with the factor in the finding
    that is never a NO-GO."""
    past = entries(seed, 8, 0.05 * DEG_PER_H)
    sc = gyro_scatter(past)
    assert sc.beyond and sc.dof == 3 * (8 - 1) and sc.birge > 1.0  # a constant per axis: a week is scatter
    assert 0.025 * DEG_PER_H < sc.measured < 0.1 * DEG_PER_H
    assert sc.factor == pytest.approx(sc.measured / SPEC.gyro_bias_instability)
    # the review of an eighth session: the seven before it and its own estimate are the scatter
    f = check_block(past[:-1], list(past[-1].corrections), past[-1].started_s, 7, LIMITS, ReviewLimits(), SPEC)
    assert [w.kind for w in f.wander] == ["g_b"] and not f.no_go
    d = f.to_dict()["wander"][0]  # type: ignore[index]
    assert d["kind"] == "g_b" and d["beyond"] and d["factor"] == pytest.approx(sc.factor)
    assert any(m.startswith("g_b wanders beyond its spec") for m in f.messages())


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_a_block_within_its_spec_is_not_warned_of(seed: int) -> None:
    """At its spec (0.01 °/h) and turn-on: no group beyond, no warning."""
    past = entries(seed, 6, 0.01 * DEG_PER_H)
    assert not any(s.beyond for s in scatters(past, SPEC, LIMITS))
    f = check_block(past, [], T0 + 7 * DAY_S, 7, LIMITS, ReviewLimits(), SPEC)
    assert f.wander == []


def test_sessions_within_a_day_are_scatter_not_a_trend() -> None:
    """Four sessions ten minutes or a day apart are fitted a constant; four ten days apart, a line;
    three a month apart still a constant (one degree of freedom per axis would be left)."""
    assert not series(entries(1, 4, 0.0, spacing_s=600.0), "g_b", 0).linear
    assert not series(entries(1, 4, 0.0, spacing_s=DAY_S), "g_b", 0).linear
    assert series(entries(1, 4, 0.0, spacing_s=10 * DAY_S), "g_b", 0).linear
    assert not series(entries(1, 3, 0.0, spacing_s=30 * DAY_S), "g_b", 0).linear


def test_the_prior_widens_the_wander_and_knows_the_gyros() -> None:
    """The widened spec is the wander the history expects (the fleet mixture's mean; never below
    the spec), at a correlation time between the beyond component's and the spec's; the gyro
    prior's mean is the sessions' and its 1σ at least the turn-on and the wander."""
    past = entries(2, 6, 0.04 * DEG_PER_H, spacing_s=600.0)
    p = block_prior(past, T0 + DAY_S, SPEC, LIMITS)
    sc = gyro_scatter(past)
    assert p.wander.gyro_bias_instability == pytest.approx(max(sc.expected, SPEC.gyro_bias_instability))
    assert WIDENED_TAU_S <= p.wander.gyro_bias_tau_s <= SPEC.gyro_bias_tau_s
    assert p.wander.accel_bias_instability >= SPEC.accel_bias_instability
    assert p.gyro is not None
    g = np.array([[c.value for c in e.corrections if c.kind == "g_b"] for e in past])
    assert np.allclose(p.gyro.mean_b, g.mean(axis=0), atol=1e-12)  # equal weights: the mean
    floor = math.hypot(LIMITS.gyro_turn_on, p.wander.gyro_bias_instability)
    assert all(s > floor for s in p.gyro.sigma_b)
    few = block_prior(past[:2], T0 + DAY_S, SPEC, LIMITS)  # below min_sessions: the spec, no gyro prior
    assert few.wander == SPEC and few.gyro is None and few.scatter == ()


def test_a_session_gets_its_prior_from_a_real_sqlite_history(tmp_path: Path) -> None:
    """Six sessions stored; the hook's prior for that serial is the pure one's; another lab set
    (a new CRC) starts afresh; another serial has none."""
    db = tmp_path / "fleet.sqlite"
    past = entries(3, 6, 0.04 * DEG_PER_H)
    with HistoryStore(str(db)) as store:
        for e in past:
            assert store.add(e)
    profile = load_profile()
    profile = replace(profile, history=LIMITS, noise=replace(profile.noise, wander=SPEC))
    h = SessionHistory(str(db), profile, None)
    p = h.prior("B1", T0 + 7 * DAY_S)
    assert p is not None and p.sessions == 6
    assert p.beyond and p.beyond[0].kind == "g_b"
    assert p.wander == block_prior(past, T0 + 7 * DAY_S, SPEC, LIMITS).wander
    other = h.prior("nobody", T0)
    assert other is not None and other.sessions == 0 and other.gyro is None
    (tmp_path / "not-sqlite").write_text("not a database")
    h2 = SessionHistory(str(tmp_path / "not-sqlite"), profile, None)
    assert h2.prior("B1") is None and h2.failure is not None  # unreachable: none, said once


def test_the_profile_keys_are_read_in_si_and_refused_by_name(tmp_path: Path) -> None:
    prof = load_profile()
    assert prof.review.gyro_prior == pytest.approx(10 * DEG_PER_H)
    assert prof.history.gyro_turn_on == pytest.approx(0.2 * DEG_PER_H)
    assert prof.history.accel_turn_on == pytest.approx(30 * UG)
    (tmp_path / Path(prof.eds).name).write_bytes(Path(prof.eds).read_bytes())
    text = prof.path.read_text()
    assert prof.history.at_spec == 0.5  # the shipped profile states the fleet prior's default
    good = text.replace("gyro_prior_deg_h = 10.0", "gyro_prior_deg_h = 0.05").replace(
        "gyro_turn_on_deg_h = 0.2", "gyro_turn_on_deg_h = 0.03"
    ).replace("at_spec = 0.5", "at_spec = 0.9")
    (tmp_path / "p.toml").write_text(good)
    p = load_profile(tmp_path / "p.toml")
    assert p.review.gyro_prior == pytest.approx(0.05 * DEG_PER_H)
    assert p.history.gyro_turn_on == pytest.approx(0.03 * DEG_PER_H) and p.history.at_spec == 0.9
    for old, new, key in (
        ("at_spec = 0.5", "at_spec = 1.0", "at_spec"),
        ("gyro_prior_deg_h = 10.0", "gyro_prior_deg_h = 0", "gyro_prior_deg_h"),
        ("gyro_turn_on_deg_h = 0.2", "gyro_turn_on_deg_h = -1", "gyro_turn_on_deg_h"),
        ("wander_alpha = 0.05", "wander_alpha = 0.9", "wander_alpha"),
    ):
        (tmp_path / "bad.toml").write_text(text.replace(old, new))
        with pytest.raises(ConfigError, match=key):
            load_profile(tmp_path / "bad.toml")


def test_the_gyro_prior_reaches_the_fit_and_the_record(tmp_path: Path) -> None:
    """make_estimator: a 1σ or a history's GyroPrior into the batch fit; SessionConfig refuses a
    prior that is not a positive rate; the record's dict form is read back, a malformed one refused."""
    from sinsbench.core.coefficients import CoefficientSet
    from sinsbench.core.countdown import Countdown
    from sinsbench.sim.scenarios import load_scenario

    spec = load_scenario("quiet").spec
    lab: CoefficientSet = spec.lab
    prior = GyroPrior((1e-6, -2e-6, 3e-6), (1e-7, 2e-7, 3e-7))
    est = make_estimator("batch", lab, spec.site, 0.005, Countdown(), gyro_prior=prior)
    assert isinstance(est, BatchEstimator) and est.config.gyro_prior == prior
    x0, P0 = est.config.gyro_prior_state()
    assert np.allclose(x0, prior.mean_b) and np.all(np.diag(P0) > 0) and np.all(np.diag(P0) <= np.square(prior.sigma_b))
    est = make_estimator("batch", lab, spec.site, 0.005, Countdown(), gyro_prior=0.05 * DEG_PER_H)
    assert isinstance(est, BatchEstimator) and est.config.prior_g_sigma == pytest.approx(0.05 * DEG_PER_H)
    with pytest.raises(ValueError, match="gyro prior"):
        SessionConfig(gyro_prior=-1.0)
    with pytest.raises(ValueError, match="sigma_b"):
        GyroPrior((0.0, 0.0, 0.0), (1e-7, 0.0, 1e-7))
    from dataclasses import asdict

    assert recorded_gyro_prior(asdict(SessionConfig(gyro_prior=prior))["gyro_prior"], tmp_path) == prior
    assert recorded_gyro_prior(1e-5, tmp_path) == 1e-5 and recorded_gyro_prior(None, tmp_path) is None
    with pytest.raises(RecordError, match="gyro_prior"):
        recorded_gyro_prior({"mean_b": [0.0]}, tmp_path)
