"""The block's specified bias wander from the device profile: the ``[noise]``
wander keys parsed and refused by name, carried into a real session's batch fit (its record and
result say so, a replay uses the record's), and, on arrays, a seeded wander record's gyro sigma
with the spec at the bound of the end value rather than the white N/√T."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.allan import WanderSpec
from sinsbench.core.countdown import Countdown
from sinsbench.core.units import DEG_PER_H, UG
from sinsbench.estimators import make_estimator
from sinsbench.estimators.base import run_on_record
from sinsbench.files.device_profile import load_profile
from sinsbench.files.tomlcheck import ConfigError
from sinsbench.session.replay import replay
from sinsbench.sim.physics import simulate
from sinsbench.sim.scenarios import load_scenario

from .test_console_live import session_run
from .test_session import SHORT

WANDER_KEYS = (
    "accel_bias_instability_ug",
    "accel_bias_tau_s",
    "gyro_bias_instability_deg_h",
    "gyro_bias_tau_s",
    "accel_rrw_ug_per_sqrt_h",
    "gyro_rrw_deg_h_per_sqrt_h",
)
PER_SQRT_H = 1.0 / 60.0


def profile_with(tmp_path: Path, keys: dict[str, str]) -> Path:
    """The shipped profile (with its EDS) in ``tmp_path``, its ``[noise]`` wander keys replaced by ``keys``."""
    prof = load_profile()
    (tmp_path / Path(prof.eds).name).write_bytes(Path(prof.eds).read_bytes())
    lines = [ln for ln in prof.path.read_text().splitlines() if ln.split("=")[0].strip() not in WANDER_KEYS]
    at = lines.index(next(ln for ln in lines if ln.startswith("[noise]")))
    lines[at + 1 : at + 1] = [f"{k} = {v}" for k, v in keys.items()]
    path = tmp_path / "spec.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_shipped_profile_states_the_virtual_blocks_wander() -> None:
    """sins-r1.toml: 5 µg and 0.01 °/h (1σ, τ 600 s), no random walks (the quiet block's)."""
    w = load_profile().noise.wander
    assert w.accel_bias_instability == pytest.approx(5.0 * UG) and w.accel_bias_tau_s == 600.0
    assert w.gyro_bias_instability == pytest.approx(0.01 * DEG_PER_H) and w.gyro_bias_tau_s == 600.0
    assert w.accel_rrw == 0.0 and w.gyro_rrw == 0.0 and w.given
    assert w.text() == "bias instability 5 µg (τ 600 s) · 0.01 °/h (τ 600 s); random walk none · none"


def test_the_wander_keys_are_read_in_si(tmp_path: Path) -> None:
    """People's units in the file (µg, °/h, µg/√h, °/h/√h), SI inside; absent keys: none specified."""
    keys = {
        "accel_bias_instability_ug": "20.0",
        "accel_bias_tau_s": "120.0",
        "gyro_bias_instability_deg_h": "0.2",
        "gyro_bias_tau_s": "300",
        "accel_rrw_ug_per_sqrt_h": "30.0",
        "gyro_rrw_deg_h_per_sqrt_h": "0.8",
    }
    w = load_profile(profile_with(tmp_path, keys)).noise.wander
    assert w.accel_bias_instability == pytest.approx(20.0 * UG) and w.accel_bias_tau_s == 120.0
    assert w.gyro_bias_instability == pytest.approx(0.2 * DEG_PER_H) and w.gyro_bias_tau_s == 300.0
    assert w.accel_rrw == pytest.approx(30.0 * UG * PER_SQRT_H)
    assert w.gyro_rrw == pytest.approx(0.8 * DEG_PER_H * PER_SQRT_H)
    assert WanderSpec.from_dict(w.to_dict()) == w
    none = load_profile(profile_with(tmp_path, {})).noise.wander
    assert none == WanderSpec() and not none.given and none.text() == "none specified"


@pytest.mark.parametrize(
    ("keys", "named"),
    [
        (
            {"gyro_bias_instability_deg_h": "-0.1", "gyro_bias_tau_s": "600"},
            "key 'noise.gyro_bias_instability_deg_h' = -0.1 °/h is outside [0, 100]",
        ),
        (
            {"accel_bias_instability_ug": '"lots"', "accel_bias_tau_s": "600"},
            "key 'noise.accel_bias_instability_ug' must be a number in µg",
        ),
        (
            {"gyro_bias_instability_deg_h": "0.01", "gyro_bias_tau_s": "0.5"},
            "key 'noise.gyro_bias_tau_s' = 0.5 s is outside [1, 1e+07]",
        ),
        (
            {"gyro_bias_instability_deg_h": "0.01"},
            "key 'noise.gyro_bias_tau_s' is needed with noise.gyro_bias_instability_deg_h",
        ),
        ({"accel_rrw_ug_per_sqrt_h": "-3"}, "key 'noise.accel_rrw_ug_per_sqrt_h' = -3 µg/√h is outside"),
        (
            {"gyro_rrw_deg_h_per_sqrt_h": "1e6"},
            "key 'noise.gyro_rrw_deg_h_per_sqrt_h' = 1000000.0 °/h/√h is outside [0, 100]",
        ),
    ],
)
def test_a_bad_wander_key_is_refused_by_name(tmp_path: Path, keys: dict[str, str], named: str) -> None:
    """Each refused naming the file and the key, with why (a range, a type, a missing correlation time)."""
    with pytest.raises(ConfigError, match=re.escape(named)) as exc:
        load_profile(profile_with(tmp_path, keys))
    assert str(exc.value).startswith(str(tmp_path / "spec.toml"))


@pytest.mark.slow
def test_a_uart_session_carries_the_profiles_wander_and_its_replay_uses_the_records(tmp_path: Path) -> None:
    """A session over a pseudo-terminal whose profile specifies a wander of 0.3 °/h (τ 120 s) and
    20 µg: meta.json and result.json carry it, the gyro sigmas are wider than the white ones (1.27 ×
    on 48 s: the same record replayed without the spec), and the replay (which takes the spec from the
    record, not from a profile) gives the session's result to the bit. A record without the spec
    is replayed with none, and says so."""
    keys = {
        "accel_bias_instability_ug": "20",
        "accel_bias_tau_s": "120",
        "gyro_bias_instability_deg_h": "0.3",
        "gyro_bias_tau_s": "120",
    }
    profile = load_profile(profile_with(tmp_path, keys))
    result, _s, _held, _events = session_run("uart-pty", tmp_path, profile=profile)
    assert result["status"] == "written", result["message"]
    folder = tmp_path / "rec-uart-pty"
    want = profile.noise.wander.to_dict()
    assert json.loads((folder / "meta.json").read_text())["wander_spec"] == want
    assert {k: v for k, v in result["wander_spec"].items() if k != "text"} == want
    assert result["wander_spec"]["text"].startswith("bias instability 20 µg (τ 120 s) · 0.3 °/h (τ 120 s)")
    r = replay(folder)
    assert r.identical, r.differences
    assert r.wander == profile.noise.wander and r.notes == ()
    # the same record without the spec (as a record from before sessions carried it)
    meta = json.loads((folder / "meta.json").read_text())
    del meta["wander_spec"]
    (folder / "meta.json").write_text(json.dumps(meta))
    r0 = replay(folder)
    assert r0.wander is None and "no specified bias wander" in r0.notes[0]
    assert not r0.identical and any(d.startswith("g_b σ") for d in r0.differences)
    sig_spec, sig_white = np.asarray(result["corrections"]["g_b"]["sigma_rad_s"]), r0.estimate.g_sigma_b
    assert np.all(sig_spec > 1.15 * sig_white), (sig_spec / DEG_PER_H, sig_white / DEG_PER_H)


def test_with_the_spec_a_wander_records_gyro_sigma_is_the_bound_not_the_white_one() -> None:
    """A seeded `wander` record (Gauss–Markov 0.2 °/h at 120 s and 0.8 °/h/√h of rate random walk,
    100 Hz, 30 s + 2 × 30 s) through make_estimator with the scenario's wander as the spec: each
    gyro σ within 10 % of the bound of the end value (the posterior σ of the filter that knows the
    true wander, bench.accuracy.pad_bound; 0.18–0.21 °/h), where the white N/√T is 0.126 °/h
    (the σ without the spec: 0.13–0.18 °/h on this seed)."""
    from bench.accuracy import pad_bound, true_hypothesis

    spec = replace(load_scenario("wander").spec, rate_hz=100.0)
    n = spec.noise
    wander = WanderSpec(
        n.accel_bias_instability, n.gyro_bias_instability, n.accel_bias_tau, n.gyro_bias_tau, n.accel_rrw, n.gyro_rrw
    )
    rec = simulate(spec, 90.0, 2)
    est = make_estimator(
        "batch", spec.lab, spec.site, rec.dt, Countdown(stages=2, stage_seconds=30.0),
        (spec.dv_lsb, spec.dth_lsb), wander=wander,
    )
    e = run_on_record(est, rec.dv_raw, rec.dth_raw, 30.0)
    bound = pad_bound(spec, rec, true_hypothesis(spec, "wander"))[0][3:]
    white = n.gyro_arw / math.sqrt(90.0)
    ratio = e.g_sigma_b / bound
    assert np.all((ratio > 0.95) & (ratio < 1.10)), ratio
    assert np.all(e.g_sigma_b > 1.4 * white), (e.g_sigma_b / DEG_PER_H, white / DEG_PER_H)
    z = (e.corrections.g_b - rec.truth_end.g_b) / e.g_sigma_b
    assert np.all(np.abs(z) < 3.0), z


def test_the_console_shows_the_spec_in_ug_and_deg_h() -> None:
    """The live view's wander row: the profile's spec the sigmas carry, in µg and °/h."""
    from rich.console import Console

    from sinsbench.console import render
    from sinsbench.session.view import LiveView

    v = LiveView()
    v.wander_spec = load_profile().noise.wander.text()
    con = Console(record=True, width=160)
    con.print(render(v))
    assert "wander  spec: bias instability 5 µg (τ 600 s) · 0.01 °/h (τ 600 s); random walk none · none" in (
        con.export_text()
    )


def _pad_record(name: str, seed: int):
    """A seeded 240 s record of a pad scenario (bench.accuracy's session) and the batch estimate of
    it given the shipped profile's wander spec, as a session against that block gets it."""
    from bench.accuracy import PAD_CASES, T_STILL, _pad_spec

    spec = _pad_spec(name)
    rec = simulate(spec, T_STILL, seed, start_s=PAD_CASES[name][0])
    wander = load_profile().noise.wander
    est = make_estimator("batch", spec.lab, spec.site, rec.dt, Countdown(), (spec.dv_lsb, spec.dth_lsb), wander=wander)
    return spec, rec, run_on_record(est, rec.dv_raw, rec.dth_raw, 60.0, rec.temperature_c)


@pytest.mark.slow
def test_a_block_within_its_spec_gets_the_bounds_sigma_not_a_wider_one() -> None:
    """A warm-up record (seed 194000 of docs/benchmarks.md's final table: the block within the
    profile's 5 µg / 0.01 °/h, its noise hinting at a wander) with the profile's spec: the
    vertical accelerometer's and the gyros' σ within 15 % of the bound (the posterior σ of the
    filter that knows the true model, bench.accuracy.pad_bound), each within 3σ of the truth at
    the end, and no wander warning. With a prior of 0.9 on the spec (before the prior trusted a
    stated spec 0.99) the gyro σ were 1.60 / 1.32 / 1.41 × the bound."""
    from bench.accuracy import pad_bound, true_hypothesis
    from sinsbench.session.review import wander_warnings

    spec, rec, e = _pad_record("warm-up", 194000)
    bound = pad_bound(spec, rec, true_hypothesis(spec, "warm-up"))[0]
    up = rec.C_rest.T @ np.array([0.0, 0.0, 1.0])
    sig = np.r_[math.sqrt(float(up @ e.covariance_b("f") @ up)), e.g_sigma_b]
    ratio = sig / bound[[0, 3, 4, 5]]
    assert np.all((ratio > 0.9) & (ratio < 1.15)), ratio
    err = np.r_[up @ (e.corrections.f_b - rec.truth_end.f_b), e.corrections.g_b - rec.truth_end.g_b]
    assert np.all(np.abs(err / sig) < 3.0), err / sig
    assert e.wander_beyond is not None and max(e.wander_beyond[1]) < 10.0
    assert wander_warnings(e, load_profile().noise.wander) == []


@pytest.mark.slow
def test_a_block_wandering_beyond_its_spec_is_said_so() -> None:
    """A `wander` record (Gauss–Markov 20 µg / 0.2 °/h at 120 s plus random walks: 4–20 × the
    profile's 5 µg / 0.01 °/h at 600 s) whose 240 s show the accelerometers' wander (seed 193001):
    the Bayes factor of a wander beyond the spec against it is above 10, and the warning names the
    group, the factor and the spec."""
    from sinsbench.session.review import WANDER_WARN_BAYES, wander_warnings

    _spec, _rec, e = _pad_record("wander", 193001)
    assert e.wander_beyond is not None
    (w_f, _w_g), (b_f, b_g) = e.wander_beyond
    assert b_f > WANDER_WARN_BAYES and 0.0 < w_f < 1.0, e.wander_beyond
    text = load_profile().noise.wander.text()
    said = wander_warnings(e, load_profile().noise.wander)
    assert said and said[0].startswith("the accelerometers' bias may wander beyond the profile's wander spec (")
    odds = f"{b_f:.0f}" if b_f < 1e6 else "more than a million"  # the review's wording of the factor
    assert text in said[0] and f"{odds} to 1" in said[0]
    assert len(said) == 1 + (b_g > WANDER_WARN_BAYES)


@pytest.mark.slow
def test_a_session_on_a_block_wandering_beyond_its_spec_warns_in_the_review(tmp_path: Path) -> None:
    """Over a pseudo-terminal, 66 s of still data (past the minute the fit needs to weigh a
    wander) from a block whose accelerometers wander by a Gauss–Markov 200 µg at τ 30 s, 40 × the
    shipped profile's 5 µg: the review event and result.json say the accelerometers wander beyond
    the spec, with the Bayes factor; the gyros (the profile's 0.01 °/h, this block's none) do not."""
    base = load_scenario("quiet").spec
    spec = replace(base, noise=replace(base.noise, accel_bias_instability=200.0 * UG, accel_bias_tau=30.0))
    config = replace(SHORT, stage_seconds=18.0, mark_seconds=1.8)
    events: list = []
    result, s, _held, _events = session_run("uart-pty", tmp_path, config=config, spec=spec, events=events)
    beyond = result["wander_beyond_spec"]
    assert beyond["accelerometers"]["bayes_factor"] > beyond["warn_above_bayes_factor"] == 10.0, beyond
    assert beyond["gyros"]["bayes_factor"] < 10.0, beyond
    review = next(e for e in events if e["event"] == "review")
    said = [w for w in review["warnings"] if "may wander beyond the profile's wander spec" in w]
    assert len(said) == 1 and said[0].startswith("the accelerometers' bias"), review["warnings"]
    assert "bias instability 5 µg (τ 600 s)" in said[0]
    # and on the console: the outcome panel lists the review's warnings
    from rich.console import Console

    from sinsbench.console import render

    assert said[0] in s.view.warnings
    con = Console(record=True, width=400)
    con.print(render(s.view))
    assert "! the accelerometers' bias may wander beyond the profile's wander spec" in con.export_text()
