"""The history's pure math and decision, on arrays with a known truth: the trend recovers a
drift it was given, its prediction interval covers as often as it says, the between-session
scatter is estimated, a jump is flagged (NO-GO or warning as the profile says) with the figure,
a trend that leaves the limits says when; the profile's [history] keys."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.units import DEG_PER_H
from sinsbench.files.device_profile import HistoryLimits, ReviewLimits, load_profile
from sinsbench.files.tomlcheck import ConfigError
from sinsbench.history.check import apply_finding, check_block
from sinsbench.history.entry import Correction, SessionEntry
from sinsbench.history.trend import fit_trend, t975
from sinsbench.session.review import Review

DAY = 86400.0
T0 = 1.78e9


def test_the_trend_recovers_a_known_drift_and_its_sigma() -> None:
    rng = np.random.default_rng(5)
    t = T0 + np.arange(12) * 30 * DAY
    sigma = np.full(12, 0.2 * DEG_PER_H)
    slope = 0.3 * DEG_PER_H / (30 * DAY)  # 0.3 °/h a month
    y = 1.0 * DEG_PER_H + slope * (t - T0) + rng.normal(0.0, sigma)
    tr = fit_trend(t, y, sigma)
    assert tr is not None and tr.linear and tr.n == 12 and tr.dof == 10
    assert abs(tr.slope - slope) < 3 * tr.slope_sigma
    # the slope's σ is the WLS one: σ / sqrt(Σ (t - t̄)²) (τ estimated 0 or near it)
    expected = sigma[0] / np.sqrt(np.sum((t - t.mean()) ** 2))
    assert tr.slope_sigma == pytest.approx(expected, rel=0.3)


def test_the_prediction_interval_covers_as_often_as_it_says() -> None:
    """Monte Carlo: sessions with their own σ and an unexplained scatter τ; the 95 % interval of
    the block's value at the next session's time holds the truth about 95 % of the time."""
    rng = np.random.default_rng(11)
    n, trials, hits = 10, 500, 0
    t = T0 + np.sort(rng.uniform(0, 365 * DAY, n))
    t_next = t[-1] + 30 * DAY
    sigma = rng.uniform(0.5, 1.5, n) * 1e-6
    tau = 1.0e-6
    a, b = 2e-6, 1e-6 / (100 * DAY)
    taus = []
    for _ in range(trials):
        truth = a + b * (t - T0) + rng.normal(0.0, tau, n)
        y = truth + rng.normal(0.0, sigma)
        tr = fit_trend(t, y, sigma)
        assert tr is not None
        taus.append(tr.tau)
        value, s = tr.predict(t_next)
        true_next = a + b * (t_next - T0) + rng.normal(0.0, tau)
        hits += abs(true_next - float(value)) <= tr.q95 * float(s)
    coverage = hits / trials
    assert 0.92 <= coverage <= 0.99, coverage  # 95 % ± 3 binomial σ of 500 trials
    assert np.median(taus) == pytest.approx(tau, rel=0.35)


def test_the_t_quantile_is_students() -> None:
    from scipy.stats import t

    for dof in (1, 2, 3, 7, 30, 31, 45, 200, 10_000):
        assert t975(dof) == pytest.approx(float(t.ppf(0.975, dof)), abs=2e-6)


def test_few_sessions_give_a_constant_and_one_gives_itself() -> None:
    one = fit_trend([T0], [3e-6], [1e-6])
    assert one is not None and one.slope == 0.0 and not one.linear
    v, s = one.predict(T0 + 100 * DAY)
    assert float(v) == 3e-6 and float(s) == pytest.approx(1e-6)
    two = fit_trend([T0, T0 + DAY], [1e-6, 3e-6], [1e-6, 1e-6])
    assert two is not None and two.slope == 0.0 and float(two.predict(T0)[0]) == pytest.approx(2e-6)
    assert fit_trend([], [], []) is None
    assert fit_trend([T0, np.nan], [1.0, 2.0], [1.0, 1.0]) is not None  # non-finite points left out
    with pytest.raises(ValueError, match="one length"):
        fit_trend([T0], [1.0, 2.0], [1.0])


def test_the_limit_is_reached_when_the_line_says() -> None:
    t = T0 + np.arange(6) * 30 * DAY
    slope = 1.0 * DEG_PER_H / (30 * DAY)  # 1 °/h a month, from 0
    y = slope * (t - T0)
    tr = fit_trend(t, y, np.full(6, 0.01 * DEG_PER_H))
    assert tr is not None
    when = tr.crossing(10 * DEG_PER_H, t[-1])
    assert when is not None and when == pytest.approx(T0 + 10 * 30 * DAY, abs=DAY)
    flat = fit_trend(t, np.full(6, 1e-6), np.full(6, 1e-7))
    assert flat is not None and flat.crossing(10 * DEG_PER_H, t[-1]) is None


def _entry(i: int, t_s: float, g_y: float, sigma: float, *, go: bool = True, crc: int = 7) -> SessionEntry:
    cs = tuple(Correction("g_b", ax, g_y if ax == 1 else 0.0, sigma, True) for ax in range(3)) + tuple(
        Correction("f_b", ax, 0.0, 1e-5, ax == 0) for ax in range(3)
    )
    return SessionEntry(
        digest=f"{i:064d}", serial="9", started_utc="", started_s=t_s, status="written" if go else "no-go",
        identity={"serial": 9, "coefficient_crc": crc}, review_go=go, corrections=cs,
    )


SCATTER = (0.5, -0.8, 0.3, 0.9, -0.6)
"""A block's five earlier sessions' g_b Y about its -1.8 °/h, in their σ: a typical history (χ² ≈ 2.2 on 3 dof)."""


def _past(sigma: float = 0.2 * DEG_PER_H) -> list[SessionEntry]:
    return [_entry(i, T0 + i * 30 * DAY, -1.8 * DEG_PER_H + k * sigma, sigma) for i, k in enumerate(SCATTER)]


def _new(g_y: float, sigma: float = 0.2 * DEG_PER_H) -> list[Correction]:
    return list(_entry(99, 0, g_y, sigma).corrections)


def test_a_gyro_that_jumped_10_sigma_is_a_no_go_with_the_figure() -> None:
    sigma = 0.2 * DEG_PER_H
    now = T0 + 5 * 30 * DAY
    f = check_block(_past(), _new(-1.8 * DEG_PER_H + 10 * sigma), now, 7, HistoryLimits(), ReviewLimits())
    assert f.no_go and [j.name for j in f.jumps] == ["g_b Y"]
    (j,) = f.jumps
    assert j.z > 5.0
    msg = j.message()
    assert msg.startswith(f"g_b Y is {abs(j.z):.1f} σ from this block's trend: damaged or swapped block?")
    verdict = apply_finding(Review(True, [], []), f)
    assert not verdict.go and verdict.reasons == [msg]
    quiet = check_block(_past(), _new(-1.8 * DEG_PER_H), now, 7, HistoryLimits(), ReviewLimits())
    assert not quiet.jumps and not quiet.no_go and "g_b Y" in quiet.predictions
    assert apply_finding(Review(True, [], []), quiet).go


def test_on_jump_warn_keeps_the_review() -> None:
    now = T0 + 5 * 30 * DAY
    warn = HistoryLimits(on_jump="warn")
    f = check_block(_past(), _new(-1.8 * DEG_PER_H + 12 * 0.2 * DEG_PER_H), now, 7, warn, ReviewLimits())
    assert f.jumps and not f.no_go and apply_finding(Review(True, [], []), f).go
    assert any("damaged or swapped block?" in m for m in f.messages())


def test_the_trend_rests_only_on_trusted_sessions_with_the_same_lab_set() -> None:
    now = T0 + 5 * 30 * DAY
    jump = _new(-1.8 * DEG_PER_H + 10 * 0.2 * DEG_PER_H)
    lim = HistoryLimits()
    # the same sessions under another lab set (a recalibration, a fold): no baseline yet
    other = check_block(_past(), jump, now, 8, lim, ReviewLimits())
    assert not other.jumps and other.sessions == 0 and "from 3 on" in other.note
    # NO-GO sessions do not count; two trusted ones are fewer than min_sessions
    mixed = [dataclasses.replace(e, review_go=False) for e in _past()[:3]] + _past()[3:]
    assert not check_block(mixed, jump, now, 7, lim, ReviewLimits()).jumps
    # an axis the new pose does not observe is not judged
    unobs = [dataclasses.replace(c, observable=False) if c.name == "g_b Y" else c for c in jump]
    assert not check_block(_past(), unobs, now, 7, lim, ReviewLimits()).jumps


def test_a_trend_leaving_the_limits_says_when_the_lab_is_due() -> None:
    sigma = 0.05 * DEG_PER_H
    past = [_entry(i, T0 + i * 30 * DAY, (2.0 + 1.0 * i) * DEG_PER_H, sigma) for i in range(6)]  # +1 °/h a month
    now = T0 + 6 * 30 * DAY
    f = check_block(past, _new(8.0 * DEG_PER_H, sigma), now, 7, HistoryLimits(), ReviewLimits())
    (d,) = f.due
    assert d.name == "g_b Y" and d.date_s == pytest.approx(T0 + 8 * 30 * DAY, abs=2 * DAY)  # 10 °/h after 8 months
    assert d.message().startswith("due for lab calibration by ")
    assert not f.no_go  # a calibration due never stops a session
    later = check_block(past, _new(8.0 * DEG_PER_H, sigma), now, 7, HistoryLimits(due_days=30), ReviewLimits())
    assert not later.due


def test_the_profile_history_keys(tmp_path: Path) -> None:
    assert load_profile().history == HistoryLimits(jump_sigma=5.0, on_jump="no-go", min_sessions=3, due_days=180.0)
    prof = load_profile()
    text = prof.path.read_text().replace('eds = "sins-r1.eds"', f'eds = "{prof.eds}"')
    p = tmp_path / "p.toml"
    p.write_text(text.replace('on_jump = "no-go"', 'on_jump = "maybe"'))
    with pytest.raises(ConfigError, match=r"history\.on_jump' must be \"warn\" or \"no-go\""):
        load_profile(p)
    p.write_text(text.replace("jump_sigma = 5.0", "jump_sigma = 0.5"))
    with pytest.raises(ConfigError, match=r"jump_sigma"):
        load_profile(p)
    p.write_text(text.replace("min_sessions = 3", "min_sessions = 3\nbogus = 1"))
    with pytest.raises(ConfigError, match="bogus"):
        load_profile(p)


def test_sessions_within_a_day_are_the_blocks_scatter_not_its_trend() -> None:
    """Four sessions ten minutes apart: no slope from them (their spread is scatter); the same
    four spread over a month give one."""
    y = np.array([1.0, 1.3, 0.8, 1.6]) * 1e-5
    sigma = np.full(4, 5e-7)
    minutes = fit_trend(T0 + np.arange(4) * 600.0, y, sigma)
    assert minutes is not None and not minutes.linear and minutes.slope == 0.0 and minutes.slope_sigma == 0.0
    assert minutes.crossing(1e-6, T0 + 1800.0) is None  # no "due for calibration" from minutes
    assert float(minutes.predict(T0)[0]) == pytest.approx(y.mean(), rel=0.05) and minutes.tau > 0
    month = fit_trend(T0 + np.arange(4) * 10 * DAY, y, sigma)
    assert month is not None and month.linear and month.slope != 0.0


def test_history_of_a_block_counted_down_four_times_in_ten_minutes_reports_no_slope(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """`history 9` over four sessions minutes apart: their spread is scatter, no slope a month and
    no date the trend reaches a limit (the issue's '-2009 mg a month, due by today')."""
    import json as _json
    import time as _time

    from sinsbench.cli import main
    from sinsbench.history.store import HistoryStore

    h = str(tmp_path / "h.sqlite")
    now = _time.time()
    drifts = (0.0, 3.0, -2.0, 6.0)  # in σ: a block wandering within a morning
    with HistoryStore(h) as store:
        for i, k in enumerate(drifts):
            t = now - (len(drifts) - i) * 150.0
            e = _entry(i, t, -1.8 * DEG_PER_H + k * 0.2 * DEG_PER_H, 0.2 * DEG_PER_H)
            store.add(dataclasses.replace(e, started_utc=_time.strftime("%Y-%m-%dT%H:%M:%SZ", _time.gmtime(t))))
    assert main(["history", "9", "--history", h, "--json"]) == 0
    trend = _json.loads(capsys.readouterr().out)["trends"]["g_b Y"]
    assert trend["sessions"] == 4 and not trend["linear"] and trend["slope_si_per_s"] == 0.0
    assert trend["reaches_limit_utc"] is None and not trend["due"]
    monkeypatch.setenv("COLUMNS", "200")  # the table unwrapped
    assert main(["history", "9", "--history", h]) == 0
    assert "within a day: scatter" in capsys.readouterr().out
