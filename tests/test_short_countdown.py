"""A short countdown on the block history's prior: the χ² of a group's prior against the data's own
estimate (known values), a 30 s countdown on a prior that agrees (kept, tighter than the data
alone, within its σ of the truth) and on one the block's jumped biases disagree with (dropped:
the data alone, said so), the history's accelerometer prior on the axes it observed, and the
session option refused by name and handed over from a real SQLite history."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.alignment import GyroPrior
from sinsbench.core.countdown import Countdown
from sinsbench.core.units import DEG_PER_H, UG
from sinsbench.estimators.base import Estimate, run_on_record
from sinsbench.estimators.batch import BatchConfig, BatchEstimator
from sinsbench.estimators.batch.config import AccelPrior
from sinsbench.estimators.batch.prior_check import fallback_messages, group_test
from sinsbench.files.device_profile import load_profile
from sinsbench.history.hook import SessionHistory
from sinsbench.history.store import HistoryStore
from sinsbench.history.wander import DAY_S, accel_prior
from sinsbench.session.config import SessionConfig
from sinsbench.sim.physics import SimRecord, simulate

from .test_history_prior import LIMITS, SPEC, T0, entries

ALIGN, STAGE = 12.0, 18.0  # 30 s of still data
PRIOR_G, PRIOR_F = 0.02 * DEG_PER_H, 10 * UG  # the history's 1σ (a turn-on of this grade)


def test_the_chi2_of_a_prior_against_the_data_is_the_known_value() -> None:
    """Two observed directions (the third left at its prior): χ² = Σ r² / (σ_d² + σ_0²) over them."""
    P_d = np.diag([1e-14, 4e-14, 1e-2])  # the third axis not observed (at the fit's prior, 0.1²)
    prior = GyroPrior((1e-7, -2e-7, 5.0), (1e-7, 1e-7, 1e-7))  # the third's mean is never tested
    x_d = np.array([1e-7 + 6e-7, -2e-7 - 1e-7, 0.0])
    t = group_test(x_d, P_d, prior, 0.1, math.sin(math.radians(10.0)) ** 2, "g_b", 0.01)
    want = 6e-7**2 / (1e-14 + 1e-14) + 1e-7**2 / (4e-14 + 1e-14)
    assert t.dof == 2 and t.chi2 == pytest.approx(want, rel=1e-9)
    assert t.threshold == pytest.approx(9.21034, rel=1e-5) and not t.agrees  # 18.2 > χ²₀.₉₉(2)
    near = group_test(prior.mean_b + np.array([1e-7, 1e-7, 0.0]), P_d, prior, 0.1, 0.03, "g_b", 0.01)
    assert near.agrees and near.chi2 == pytest.approx(1e-14 / 2e-14 + 1e-14 / 5e-14, rel=1e-9)


def _block(seed: int) -> tuple[object, SimRecord]:
    from bench.history_prior import block_spec

    spec = block_spec(0.01)
    return spec, simulate(spec, ALIGN + STAGE, seed)


def _run(spec, rec: SimRecord, g: GyroPrior | None, f: AccelPrior | None) -> Estimate:
    from bench.history_prior import SPEC as BENCH_SPEC

    cfg = BatchConfig(
        lsb=(spec.dv_lsb, spec.dth_lsb), accel_bias_instability=BENCH_SPEC.accel_bias_instability,
        gyro_bias_instability=BENCH_SPEC.gyro_bias_instability, gyro_prior=g, accel_prior=f, prior_check=True,
    )  # fmt: skip
    est = BatchEstimator(spec.lab, spec.site, rec.dt, Countdown(1, STAGE, 6.0), cfg)
    return run_on_record(est, rec.dv_raw, rec.dth_raw, ALIGN)


def _priors(rec: SimRecord, rng: np.random.Generator, jump: float = 0.0) -> tuple[GyroPrior, AccelPrior]:
    """A history's priors about the truth of this power-up, drawn at their 1σ (``jump`` × 0.3 °/h and
    × 100 µg off it: the block's biases jumped since its history)."""
    g = rec.truth_end.g_b + rng.normal(0, PRIOR_G, 3) + jump * 0.3 * DEG_PER_H
    up = int(np.argmax(np.abs(rec.C_rest[2])))
    fm, fs = np.zeros(3), np.full(3, 1e-3)
    fm[up] = rec.truth_end.f_b[up] + rng.normal(0, PRIOR_F) + jump * 100 * UG
    fs[up] = PRIOR_F
    return GyroPrior(tuple(g), (PRIOR_G,) * 3), AccelPrior(tuple(fm), tuple(fs))


@pytest.mark.parametrize("seed", [91001, 91002, 91003])
def test_a_30_s_countdown_keeps_a_prior_that_agrees_and_is_tighter_for_it(seed: int) -> None:
    spec, rec = _block(seed)
    g, f = _priors(rec, np.random.default_rng(seed))
    est = _run(spec, rec, g, f)
    alone = _run(spec, rec, None, None)
    assert est.history_prior is not None and est.history_prior["kept"] == ["f_b", "g_b"]
    assert alone.history_prior is None  # nothing to test
    assert np.all(est.g_sigma_b < alone.g_sigma_b) and np.all(est.g_sigma_b < PRIOR_G)
    z = (est.corrections.g_b - rec.truth_end.g_b) / est.g_sigma_b
    assert np.all(np.abs(z) < 4.0)
    D, v, s = est.along_observable("f")
    assert D.shape[0] == 1 and abs(float(v[0] - D[0] @ rec.truth_end.f_b)) < 4.0 * float(s[0])
    assert fallback_messages(est.history_prior) == []


@pytest.mark.parametrize("seed", [91011, 91012])
def test_a_prior_the_jumped_block_disagrees_with_is_dropped_for_the_data_alone(seed: int) -> None:
    spec, rec = _block(seed)
    g, f = _priors(rec, np.random.default_rng(seed), jump=1.0)
    est = _run(spec, rec, g, f)
    alone = _run(spec, rec, None, None)
    check = est.history_prior
    assert check is not None and check["kept"] == [] and check["dropped"] == ["f_b", "g_b"]
    assert all(not t["agrees"] and t["chi2"] > t["threshold"] for t in check["tests"])  # type: ignore[attr-defined,index]
    assert np.array_equal(est.corrections.g_b, alone.corrections.g_b)  # the data alone, to the bit
    assert np.array_equal(est.corrections.f_b, alone.corrections.f_b)
    assert np.array_equal(est.g_sigma_b, alone.g_sigma_b)
    msgs = fallback_messages(check)
    assert len(msgs) == 2 and "accelerometers'" in msgs[0] and "gyros'" in msgs[1]


def test_only_the_gyro_prior_is_dropped_when_only_the_gyros_jumped() -> None:
    spec, rec = _block(91021)
    g, f = _priors(rec, np.random.default_rng(91021))
    g = GyroPrior(tuple(np.asarray(g.mean_b) + 0.3 * DEG_PER_H), g.sigma_b)
    est = _run(spec, rec, g, f)
    assert est.history_prior is not None and est.history_prior["kept"] == ["f_b"]
    assert est.history_prior["dropped"] == ["g_b"]
    only_f = _run(spec, rec, None, f)  # the refit keeps the accelerometers' prior
    assert np.array_equal(est.corrections.g_b, only_f.corrections.g_b)


def test_the_history_s_accelerometer_prior_is_on_the_axes_it_observed() -> None:
    """entries(): the X accelerometer observed (40 µg), Y and Z never: the prior is the sessions'
    mean ± (its uncertainty, the turn-on and the wander) on X, the fit's own 0 ± 1 mg elsewhere."""
    past = entries(4, 6, 0.01 * DEG_PER_H)
    p = accel_prior(past, T0 + 7 * DAY_S, SPEC, LIMITS.accel_turn_on, 3)
    assert p is not None
    x = np.array([c.value for e in past for c in e.corrections if c.kind == "f_b" and c.axis == 0])
    assert p.mean_b[0] == pytest.approx(float(x.mean()), abs=1e-12)  # equal weights: the mean
    floor = math.hypot(LIMITS.accel_turn_on, SPEC.accel_bias_instability)
    assert floor < p.sigma_b[0] < 1.2 * math.hypot(floor, 5 * UG / math.sqrt(6))
    assert p.mean_b[1:] == (0.0, 0.0) and p.sigma_b[1:] == (BatchConfig().prior_f_sigma,) * 2
    assert accel_prior(past[:2], T0, SPEC, LIMITS.accel_turn_on, 3) is None


def test_the_session_option_is_refused_by_name_and_handed_over_from_a_real_history(tmp_path: Path) -> None:
    from sinsbench.commands.session import _with_history_prior
    from sinsbench.sim.scenarios import load_scenario

    with pytest.raises(ValueError, match="unknown prior 'trend'"):
        SessionConfig(prior="trend")
    with pytest.raises(ValueError, match="--prior history"):
        SessionConfig(prior="history", estimator="paper", stage_seconds=60.0)
    db = tmp_path / "fleet.sqlite"
    with HistoryStore(str(db)) as store:
        for e in entries(5, 5, 0.01 * DEG_PER_H):
            assert store.add(e)
    profile = load_profile()
    profile = replace(profile, history=LIMITS, noise=replace(profile.noise, wander=SPEC))
    site = load_scenario("quiet").spec.site
    assert site.azimuth_rad is not None  # surveyed
    h = SessionHistory(str(db), profile, None)
    short = SessionConfig(align_seconds=ALIGN, stages=1, stage_seconds=STAGE, prior="history")
    _, cfg = _with_history_prior(profile, short, site, h, "B1")
    assert isinstance(cfg.gyro_prior, GyroPrior) and isinstance(cfg.accel_prior, AccelPrior)
    assert cfg.accel_prior.sigma_b[0] < 1e-3 and cfg.accel_prior.sigma_b[1] == 1e-3
    _, plain = _with_history_prior(profile, replace(short, prior="profile"), site, h, "B1")
    assert plain.gyro_prior == profile.review.gyro_prior and plain.accel_prior is None  # the data alone


def test_the_record_keeps_the_history_prior_for_its_replay(tmp_path: Path) -> None:
    """meta.json's config (asdict) is read back into the same AccelPrior; a malformed one is refused."""
    from dataclasses import asdict

    from sinsbench.errors import RecordError
    from sinsbench.session.replay import _recorded_accel_prior

    f = AccelPrior((2e-4, 0.0, 0.0), (1e-4, 1e-3, 1e-3))
    cfg = asdict(SessionConfig(accel_prior=f, prior="history"))
    assert cfg["prior"] == "history" and _recorded_accel_prior(cfg["accel_prior"], tmp_path) == f
    assert _recorded_accel_prior(None, tmp_path) is None
    for bad in ({"mean_b": [0.0]}, 1e-4):
        with pytest.raises(RecordError, match="accel_prior"):
            _recorded_accel_prior(bad, tmp_path)


@pytest.mark.parametrize("extra", [["--estimator", "paper"], ["--plan", "flip"]])
def test_the_cli_refuses_the_history_prior_off_a_one_pose_batch_countdown(
    extra: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sinsbench.cli import main

    code = main(["demo", "--yes", "--history", "off", "--prior", "history", "--record", str(tmp_path / "r"), *extra])
    assert code == 2 and "--prior history" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()  # refused before a block or link was started


@pytest.mark.slow
def test_a_short_countdown_on_a_history_the_block_disagrees_with_falls_back_said_so(tmp_path: Path) -> None:
    """Through the virtual block and a real SQLite history: one short demo on an empty history (no
    prior: it says so and is its data alone) stored, and a history of
    four copies of it with every gyro 2 °/h off (a block that no longer matches it); a 30 s demo on
    ``--prior history`` drops the gyros' prior (χ² far above its threshold), keeps the
    accelerometers', warns in its review and says so in result.json."""
    import json

    from sinsbench.cli import main
    from sinsbench.commands.session import NO_HISTORY_PRIOR

    from .conftest import short_settle_args

    db, moved = str(tmp_path / "h.sqlite"), str(tmp_path / "moved.sqlite")
    common = ["demo", "--yes", "--align-seconds", "12", "--stages", "1", "--mark-seconds", "1.2",
              "--settle-seconds", "2", *short_settle_args(tmp_path)]  # fmt: skip
    first_run = ["--history", db, "--seed", "71", "--stage-seconds", "24", "--prior", "history"]
    assert main([*common, *first_run, "--record", str(tmp_path / "r1")]) == 0
    lines = (tmp_path / "r1" / "events.jsonl").read_text(encoding="utf-8").splitlines()
    said = [e["message"] for e in map(json.loads, lines) if e.get("event") == "warning"]
    assert NO_HISTORY_PRIOR in said  # an empty history: no prior to be had, and the session says so
    assert "history_prior" not in json.loads((tmp_path / "r1" / "result.json").read_text(encoding="utf-8"))
    with HistoryStore(db) as store:
        (block,) = store.blocks()
        (first,) = store.sessions(block.serial)
    corr = tuple(replace(c, value=c.value + 2 * DEG_PER_H) if c.kind == "g_b" else c for c in first.corrections)
    with HistoryStore(moved) as store:
        for k in range(4):  # four sessions alike, each gyro 2 °/h from what the block has now
            t = first.started_s - k * 600.0
            assert store.add(replace(first, digest=f"{first.digest[:-2]}{k:02d}", corrections=corr, started_s=t))
    args = ["--history", moved, "--seed", "74", "--stage-seconds", "18", "--prior", "history"]
    code = main([*common, *args, "--record", str(tmp_path / "r4")])
    result = json.loads((tmp_path / "r4" / "result.json").read_text(encoding="utf-8"))
    check = result["history_prior"]
    assert check["dropped"] == ["g_b"] and check["kept"] == ["f_b"], (code, check)
    g = next(t for t in check["tests"] if t["kind"] == "g_b")
    assert g["dof"] == 3 and g["chi2"] > g["threshold"]
    events = [json.loads(x) for x in (tmp_path / "r4" / "events.jsonl").read_text(encoding="utf-8").splitlines()]
    review = next(e for e in events if e.get("event") == "review")
    assert any(w.startswith("the gyros' corrections disagree with the block's history") for w in review["warnings"])
