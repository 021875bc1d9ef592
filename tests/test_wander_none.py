"""A device profile that states "no bias wander" (``[noise] bias_wander = "none"``): the key parsed
and carried into the batch fit's ``BatchConfig.wander_stated``, a malformed or contradictory value
refused naming the key (exit 3), a still block's gyro σ at its Cramér–Rao bound with it and wider
without it, and the records: a session's ``meta.json`` and ``result.json`` carry the stated none,
its replay uses it, and a record without the field (as every record written before it) replays
exactly as its session ran."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from bench.accuracy import BOUND_CASES, T_STILL, _case_spec
from sinsbench.cli import main
from sinsbench.core.allan import WanderSpec
from sinsbench.core.countdown import Countdown
from sinsbench.errors import EXIT_CONFIG
from sinsbench.estimators import make_estimator
from sinsbench.estimators.base import run_on_record
from sinsbench.estimators.batch import SPEC_STEADY_PRIOR, STEADY_PRIOR, BatchEstimator, steady_prior
from sinsbench.files.device_profile import load_profile
from sinsbench.files.tomlcheck import ConfigError
from sinsbench.session.replay import replay
from sinsbench.session.runner import SessionConfig
from sinsbench.sim.physics import simulate

from .test_console_live import session_run
from .test_wander_spec import profile_with

NONE = {"bias_wander": '"none"'}
SEEDS = (70000, 70001, 70002)  # bench.accuracy's first seeds of its still bound cases
LONG_ENOUGH = SessionConfig(align_seconds=12, stages=3, stage_seconds=18, mark_seconds=1.2, settle_seconds=2, yes=True)
"""66 s of still data: the batch fit weighs its wander hypotheses from 60 (``WALK_MIN_BLOCKS``)."""


def _batch_config(wander: WanderSpec):
    """The batch fit's configuration a session builds from a profile's wander (``make_estimator``)."""
    spec, site, _ = _case_spec(BOUND_CASES[0])
    est = make_estimator("batch", spec.lab, site, 0.01, Countdown(), (spec.dv_lsb, spec.dth_lsb), wander=wander)
    assert isinstance(est, BatchEstimator)
    return est.config


def test_a_stated_none_is_parsed_and_reaches_the_batch_fit(tmp_path: Path) -> None:
    w = load_profile(profile_with(tmp_path, NONE)).noise.wander
    assert w == WanderSpec(wander_stated=True)
    assert w.given and w.text() == "stated: no bias wander"
    assert WanderSpec.from_dict(w.to_dict()) == w and w.to_dict()["wander_stated"] is True
    cfg = _batch_config(w)
    assert cfg.wander_stated and steady_prior(cfg, 0) == steady_prior(cfg, 1) == SPEC_STEADY_PRIOR
    # a zero figure beside it agrees with it; nothing stated stays unknown, as before
    zeros = {**NONE, "gyro_bias_instability_deg_h": "0.0", "accel_rrw_ug_per_sqrt_h": "0"}
    assert load_profile(profile_with(tmp_path, zeros)).noise.wander == w
    unknown = load_profile(profile_with(tmp_path, {})).noise.wander
    assert not unknown.wander_stated and not unknown.given
    assert steady_prior(_batch_config(unknown), 1) == STEADY_PRIOR
    # the shipped profile states its figures and not a none: its behaviour is unchanged
    shipped = load_profile().noise.wander
    assert not shipped.wander_stated and shipped.gyro_bias_instability > 0.0


@pytest.mark.parametrize(
    ("keys", "named"),
    [
        ({"bias_wander": '"None"'}, "key 'noise.bias_wander' must be \"none\""),
        ({"bias_wander": "0"}, "key 'noise.bias_wander' must be \"none\""),
        ({"bias_wander": "false"}, "key 'noise.bias_wander' must be \"none\""),
        ({"bias_wander": '"stated"'}, "key 'noise.bias_wander' must be \"none\""),
        (
            {**NONE, "gyro_bias_instability_deg_h": "0.01", "gyro_bias_tau_s": "600"},
            "key 'noise.bias_wander' = \"none\" contradicts noise.gyro_bias_instability_deg_h = 0.01 °/h",
        ),
        (
            {**NONE, "accel_bias_instability_ug": "5", "accel_bias_tau_s": "600"},
            "key 'noise.bias_wander' = \"none\" contradicts noise.accel_bias_instability_ug = 5 µg",
        ),
        (
            {**NONE, "accel_rrw_ug_per_sqrt_h": "30"},
            "key 'noise.bias_wander' = \"none\" contradicts noise.accel_rrw_ug_per_sqrt_h = 30 µg/√h",
        ),
        (
            {**NONE, "gyro_rrw_deg_h_per_sqrt_h": "0.5"},
            "key 'noise.bias_wander' = \"none\" contradicts noise.gyro_rrw_deg_h_per_sqrt_h = 0.5 °/h/√h",
        ),
    ],
)
def test_a_malformed_or_contradictory_none_is_refused_by_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], keys: dict[str, str], named: str
) -> None:
    path = profile_with(tmp_path, keys)
    with pytest.raises(ConfigError, match=re.escape(named)) as exc:
        load_profile(path)
    assert str(exc.value).startswith(str(path))
    assert main(["offline", "quiet", "--profile", str(path)]) == EXIT_CONFIG
    out = capsys.readouterr()
    assert "noise.bias_wander" in out.out + out.err and "Traceback" not in out.out + out.err


def _gyro_sigma_ratio(profile: Path, case: int, seed: int) -> np.ndarray:
    """A still block's gyro σ over its bound N/√T (per body axis) from the batch fit a session
    builds from ``profile``'s wander, on a seeded 240 s record of a bench.accuracy bound case."""
    spec, site, bound = _case_spec(BOUND_CASES[case])
    rec = simulate(spec, T_STILL, seed)
    wander = load_profile(profile).noise.wander
    est = make_estimator(
        "batch", spec.lab, site, rec.dt, Countdown(), (spec.dv_lsb, spec.dth_lsb), wander=wander
    )  # fmt: skip
    run_on_record(est, rec.dv_raw, rec.dth_raw, 60.0, rec.temperature_c)
    e = est.result()
    return np.asarray(e.g_sigma_b) / bound[3:]


@pytest.mark.slow
def test_a_stated_none_puts_a_still_block_at_its_bound(tmp_path: Path) -> None:
    """ARW 0.05 °/√h, VRW 20 µg/√Hz, a steady bias (bench.accuracy's still bound case): its gyro σ
    is N/√T to 5 % with the none stated (1.00–1.01 measured on these seeds) and wider on every
    axis with nothing stated (1.01–1.06: the wander hypotheses keep their prior's weight)."""
    (tmp_path / "none").mkdir()
    (tmp_path / "unknown").mkdir()
    stated_profile = profile_with(tmp_path / "none", NONE)
    unknown_profile = profile_with(tmp_path / "unknown", {})
    stated = np.array([_gyro_sigma_ratio(stated_profile, 3, s) for s in SEEDS])
    unknown = np.array([_gyro_sigma_ratio(unknown_profile, 3, s) for s in SEEDS])
    assert np.all(stated <= 1.05) and np.all(stated >= 0.95), stated
    assert np.all(unknown > stated), (unknown, stated)
    assert np.sqrt(np.mean(unknown**2)) > np.sqrt(np.mean(stated**2)) + 0.01, (unknown, stated)


def _strip_stated(folder: Path) -> None:
    """The record as a session before the stated none wrote it: ``wander_spec`` without ``wander_stated``."""
    for name in ("meta.json", "result.json"):
        p = folder / name
        d = json.loads(p.read_text())
        del d["wander_spec"]["wander_stated"]
        p.write_text(json.dumps(d))
    meta = json.loads((folder / "meta.json").read_text())
    assert set(meta["wander_spec"]) == set(WanderSpec.FIGURES)


@pytest.mark.slow
def test_the_records_carry_the_stated_none_and_an_old_record_replays_the_same(tmp_path: Path) -> None:
    """Two real sessions over a pseudo-terminal, 66 s of still data each (the wander weighed).
    One stating none: its record and result carry ``wander_stated``, its replay uses it
    (identical); without the field its σ is the unstated one (the replay differs: the field is
    what replays it). One stating nothing, its record put in the form every record before the
    field had: it replays exactly (the field's default is what such a session ran with)."""
    (tmp_path / "none").mkdir()
    (tmp_path / "unknown").mkdir()
    profile = load_profile(profile_with(tmp_path / "none", NONE))
    result, _s, _held, _events = session_run("uart-pty", tmp_path / "none", config=LONG_ENOUGH, profile=profile)
    assert result["status"] == "written", result["message"]
    folder = tmp_path / "none" / "rec-uart-pty"
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["wander_spec"] == profile.noise.wander.to_dict() and meta["wander_spec"]["wander_stated"] is True
    assert result["wander_spec"]["wander_stated"] is True and result["wander_spec"]["text"] == "stated: no bias wander"
    r = replay(folder)
    assert r.identical, r.differences
    assert r.wander == WanderSpec(wander_stated=True)
    _strip_stated(folder)
    r0 = replay(folder)
    assert r0.wander == WanderSpec() and not r0.identical
    assert any(d.startswith("g_b σ") for d in r0.differences), r0.differences
    assert np.all(r0.estimate.g_sigma_b > np.asarray(result["corrections"]["g_b"]["sigma_rad_s"]))

    profile = load_profile(profile_with(tmp_path / "unknown", {}))
    result, _s, _held, _events = session_run("uart-pty", tmp_path / "unknown", config=LONG_ENOUGH, profile=profile)
    assert result["status"] == "written", result["message"]
    old = tmp_path / "unknown" / "rec-uart-pty"
    _strip_stated(old)
    r = replay(old)
    assert r.identical, r.differences
    assert r.wander == WanderSpec() and r.notes == ()
