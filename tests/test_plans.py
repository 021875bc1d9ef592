"""Pose plans (sinsbench.core.plan), plan files (sinsbench.files.plan_file), the registry's plan
routing and what a plan makes observable before the session (plan_information): array-level."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sinsbench.core.attitude import parse_axis, rotation_matrix, tangent_from_up_and_reference
from sinsbench.core.coefficients import CoefficientSet
from sinsbench.core.countdown import Countdown
from sinsbench.core.plan import (
    ARCSEC,
    BUILTIN_PLANS,
    Dwell,
    Plan,
    builtin_plan,
    level_turn,
    plan_from_attitudes,
    six_position_attitudes,
)
from sinsbench.core.site import Site
from sinsbench.core.units import DEG_PER_SQRT_H, UG_PER_SQRT_HZ
from sinsbench.errors import ConfigError
from sinsbench.estimators import make_estimator
from sinsbench.estimators.batch import BatchEstimator
from sinsbench.estimators.dwells import PlanConfig, PlanEstimator, describe_plan, plan_information
from sinsbench.estimators.paper import PaperEstimator
from sinsbench.files.plan_file import load_plan
from sinsbench.sim.physics import NoiseModel

SITE = Site(math.radians(35.69), 1190.0, math.radians(47.0), parse_axis("+Y"))
NOISE = NoiseModel(accel_vrw=50.0 * UG_PER_SQRT_HZ, gyro_arw=0.02 * DEG_PER_SQRT_H)
X_UP = tangent_from_up_and_reference([1.0, 0.0, 0.0], parse_axis("+Y"))
Z_UP = tangent_from_up_and_reference([0.0, 0.0, 1.0], parse_axis("+X"))
TILTED = tangent_from_up_and_reference([0.3, -0.2, 0.93], parse_axis("+X"))


def test_builtin_plans_shape() -> None:
    still, flip, elev = (builtin_plan(n, X_UP) for n in ("still", "flip", "elevation"))
    assert (still.poses, still.total_stages) == (1, 3)
    assert (flip.poses, flip.total_stages) == (2, 4)
    np.testing.assert_allclose(flip.turn_for(1), [0, 0, math.pi])
    np.testing.assert_allclose(flip.turn_for(0), np.zeros(3))
    assert [flip.stage_dwell(k) for k in range(4)] == [0, 0, 1, 1]
    # the flip turns the reference axis' heading by 180° and keeps the up
    C0, C1 = flip.attitudes(X_UP)
    np.testing.assert_allclose(C1[2], C0[2], atol=1e-12)
    np.testing.assert_allclose(C1[0], -C0[0], atol=1e-12)
    # elevation raises tangent axis 1's body direction by 30° per step
    a = elev.attitudes(Z_UP)
    for k, C in enumerate(a):
        ref_t = C @ Z_UP[0]  # the body axis that was along tangent axis 1
        assert math.degrees(math.asin(ref_t[2])) == pytest.approx(30.0 * k, abs=1e-9)
    assert set(BUILTIN_PLANS) == {"still", "flip", "six-position", "elevation"}


@pytest.mark.parametrize("C0", [X_UP, Z_UP, TILTED], ids=["X up", "Z up", "tilted 21°"])
def test_six_position_puts_every_axis_up_and_down(C0: np.ndarray) -> None:
    plan = builtin_plan("six-position", C0)
    att = plan.attitudes(C0)
    ups = np.array([C[2] for C in att])
    tilted = C0 is TILTED
    assert plan.poses == (7 if tilted else 6)
    poses = ups[1:] if tilted else ups
    # each pose has one body axis exactly up; all six signed axes, once each
    signed = {(int(np.argmax(np.abs(u))), float(np.sign(u[np.argmax(np.abs(u))]))) for u in poses}
    assert signed == {(i, s) for i in range(3) for s in (1.0, -1.0)}
    np.testing.assert_allclose(np.max(np.abs(poses), axis=1), 1.0, atol=1e-12)
    # the commanded turns reproduce the attitudes the labels name
    for (label, C), C_plan in zip(six_position_attitudes(C0), att, strict=True):
        np.testing.assert_allclose(C, C_plan, atol=1e-12)
        if label != "start":
            assert np.allclose(C[2], parse_axis(label.split()[0]), atol=1e-12)


def test_dwell_and_plan_refuse_bad_values() -> None:
    with pytest.raises(ValueError, match="stages"):
        Dwell(None, None, 0, "a")
    with pytest.raises(ValueError, match="more than 180"):
        Dwell(np.array([0.0, 0.0, 3.5]), None, 1, "b")
    with pytest.raises(ValueError, match="turn_sigma_rad"):
        Dwell(np.array([0.0, 0.0, 1.0]), -1.0, 1, "c")
    with pytest.raises(ValueError, match="first dwell has no turn"):
        Plan("p", (Dwell(np.array([0.0, 0.0, 1.0]), None, 1, "x"),))
    with pytest.raises(ValueError, match="needs its turn"):
        Plan("p", (Dwell(None, None, 1, "a"), Dwell(None, None, 1, "b")))
    with pytest.raises(ValueError, match="unknown plan"):
        builtin_plan("twirl", X_UP)
    with pytest.raises(ValueError, match="C_bt0"):
        builtin_plan("six-position")


def test_plan_files_shipped() -> None:
    flip = load_plan("launcher-flip")
    assert flip.poses == 2 and flip.total_stages == 4
    assert flip.dwells[1].turn_sigma_rad == pytest.approx(2.0 * ARCSEC)
    # azimuth 180° clockwise: a half turn about up
    R = rotation_matrix(flip.turn_for(1))
    np.testing.assert_allclose(R, np.diag([-1.0, -1.0, 1.0]), atol=1e-12)
    six = load_plan("bench-six")
    for C_file, C_builtin in zip(six.attitudes(X_UP), builtin_plan("six-position", X_UP).attitudes(X_UP), strict=True):
        np.testing.assert_allclose(C_file, C_builtin, atol=1e-12)
    assert load_plan("flip").name == "flip"


def test_plan_file_turn_keys(tmp_path) -> None:
    p = tmp_path / "p.toml"
    p.write_text(
        'name = "p"\n[[dwell]]\nstages = 1\n'
        "[[dwell]]\nstages = 1\nazimuth_deg = 90.0\nturn_estimated = true\n"
        "[[dwell]]\nstages = 2\nelevation_deg = 30.0\nturn_sigma_arcsec = 5.0\n"
    )
    plan = load_plan(p)
    assert plan.dwells[1].turn_sigma_rad is None
    assert plan.dwells[2].turn_sigma_rad == pytest.approx(5 * ARCSEC)
    # azimuth is clockwise seen from above: tangent axis 1 turns to the right (−axis 2)
    np.testing.assert_allclose(rotation_matrix(plan.turn_for(1)) @ [1.0, 0, 0], [0, -1.0, 0], atol=1e-12)
    # elevation raises tangent axis 1
    np.testing.assert_allclose(rotation_matrix(plan.turn_for(2)) @ [1.0, 0, 0], [math.cos(math.pi / 6), 0, 0.5])


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ("[[dwell]]\nstages = 1\nazimuth_deg = 10.0\n", "first \\[\\[dwell\\]\\] is where the block stands"),
        ("[[dwell]]\nstages = 1\n[[dwell]]\nstages = 1\n", "dwell 2 .* has no turn"),
        ("[[dwell]]\nstages = 1\n[[dwell]]\nstages = 1\nazimuth_deg = 1.0\nturn_deg = [0, 0, 1]\n", "give one turn"),
        ("[[dwell]]\nstages = 0\n", "stages' = 0 is outside"),
        ("[[dwell]]\nstages = 1\n[[dwell]]\nstages = 1\nazimut_deg = 1.0\n", "azimut_deg"),
        (
            "[[dwell]]\nstages = 1\n[[dwell]]\nstages = 1\nazimuth_deg = 1.0\nturn_sigma_arcsec = -2\n",
            "turn_sigma_arcsec. = -2",
        ),
        ("", "no \\[\\[dwell\\]\\]"),
        ("[[dwell]]\nstages = 1\n[[dwell]]\nstages = 1\nturn_deg = [0, 0, 200]\n", "turn_deg"),
    ],
)
def test_plan_file_errors_name_file_and_key(tmp_path, body: str, match: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('name = "bad"\n' + body)
    with pytest.raises(ConfigError, match=match) as err:
        load_plan(p)
    assert "bad.toml" in str(err.value)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("0.0", "key 'mount_sigma_arcsec' must be more than 0"),
        ("-3", "key 'mount_sigma_arcsec' = -3.*is outside"),
        ('"square"', "key 'mount_sigma_arcsec' must be a number in ″"),
        ("36001", "key 'mount_sigma_arcsec' = 36001.*is outside"),
        ("true", "key 'mount_sigma_arcsec' must be a number"),
    ],
)
def test_the_bearing_mount_key_is_checked_and_named(tmp_path, value: str, match: str) -> None:
    """``mount_sigma_arcsec``: the bearing's stated mount to the block (arcseconds, 1σ per axis);
    a bad value is a ConfigError naming the file and the key (exit 3); a good one reaches the plan
    in rad; absent, the plan states none (the turn's axis is the gyros')."""
    body = "[[dwell]]\nstages = 1\n[[dwell]]\nstages = 1\nazimuth_deg = 180.0\n"
    p = tmp_path / "mount.toml"
    p.write_text(f'name = "m"\nmount_sigma_arcsec = {value}\n' + body)
    with pytest.raises(ConfigError, match=match) as err:
        load_plan(p)
    assert "mount.toml" in str(err.value) and err.value.exit_code == 3
    p.write_text('name = "m"\nmount_sigma_arcsec = 2.0\n' + body)
    assert load_plan(p).mount_sigma_rad == pytest.approx(2.0 * ARCSEC)
    p.write_text('name = "m"\n' + body)
    assert load_plan(p).mount_sigma_rad is None
    with pytest.raises(ValueError, match="mount_sigma_rad"):
        builtin_plan("flip", X_UP, mount_sigma_rad=0.0)


def test_plan_file_missing_names_the_built_ins() -> None:
    with pytest.raises(ConfigError, match="six-position"):
        load_plan("no-such-plan")


def test_registry_routes_plans() -> None:
    lab = CoefficientSet()
    flip = builtin_plan("flip", X_UP)
    est = make_estimator("batch", lab, SITE, 0.01, Countdown(stages=4), plan=flip)
    assert isinstance(est, PlanEstimator) and est.name == "batch"
    with pytest.raises(ValueError, match="single-pose only"):
        make_estimator("paper", lab, SITE, 0.01, Countdown(stages=4), plan=flip)
    still = builtin_plan("still", X_UP)
    assert isinstance(make_estimator("batch", lab, SITE, 0.01, Countdown(), plan=still), BatchEstimator)
    with pytest.raises(ValueError, match="takes 4"):
        make_estimator("batch", lab, SITE, 0.01, Countdown(stages=3), plan=flip)
    # the single-pose estimators take the first dwell and refuse the next
    for single in (BatchEstimator(lab, SITE, 0.01), PaperEstimator(lab, SITE, 0.01)):
        single.begin_dwell(flip.dwells[0])
        with pytest.raises(ValueError, match="single-pose only"):
            single.begin_dwell(flip.dwells[1])


def _info(plan: Plan, C0: np.ndarray = X_UP, gyro_turns: bool = True, **cfg: object):
    return plan_information(plan, SITE, C0, NOISE, 60.0, 60.0, PlanConfig(**cfg), gyro_turns)  # type: ignore[arg-type]


def test_plan_information_what_each_plan_observes() -> None:
    still = _info(builtin_plan("still", X_UP))
    assert still.observable.f.shape[0] == 1 and still.observable.g.shape[0] == 3
    np.testing.assert_allclose(np.abs(still.observable.f[0]), [1, 0, 0], atol=1e-4)  # X is up
    # the still bound is the white-noise Cramér–Rao bound N/√T over the 240 s
    assert still.bounds.f[0] == pytest.approx(NOISE.accel_vrw / math.sqrt(240.0), rel=1e-3)
    assert still.bounds.g == pytest.approx(np.full(3, NOISE.gyro_arw / math.sqrt(240.0)), rel=2e-2)
    # a flip whose bearing's mount is stated (2″) separates the horizontal biases from the tilt
    flip = _info(builtin_plan("flip", X_UP, mount_sigma_rad=2 * ARCSEC))
    assert flip.observable.f.shape[0] == 3 and flip.observable.f_axes.all()
    assert not np.isfinite(flip.bounds.s_pos).any()  # no S± modelled with two poses
    six = _info(builtin_plan("six-position", X_UP))
    assert six.observable.f_axes.all() and six.observable.s_pos_axes.all() and six.observable.s_neg_axes.all()


def test_plan_information_turn_knowledge_is_what_separates_the_tilt() -> None:
    # the bearing's mount stated to 2″: g · 2 · 2″ across a flip's axis, 10 µg on the horizontal axes
    square = _info(builtin_plan("flip", X_UP, mount_sigma_rad=2 * ARCSEC))
    assert square.observable.f.shape[0] == 3
    assert np.all(square.bounds.f[1:] < 12e-6 * 9.8) and np.all(square.bounds.f[1:] > 8e-6 * 9.8)
    # what separates the tilt is the turn's axis, not its angle: an estimated angle about a stated
    # axis still does; a turn neither measured nor stated ties nothing (the second pose's tilt is free)
    angle_free = _info(builtin_plan("flip", X_UP, turn_sigma_rad=None, mount_sigma_rad=2 * ARCSEC))
    assert angle_free.observable.f.shape[0] == 3
    free = _info(builtin_plan("flip", X_UP, turn_sigma_rad=None), gyro_turns=False)
    assert free.observable.f.shape[0] == 1
    # a mount known to 1′ only: g · 2′ is 0.6 mg, six times the prior: nothing gained
    coarse = _info(builtin_plan("flip", X_UP, mount_sigma_rad=60 * ARCSEC))
    assert coarse.observable.f.shape[0] == 1
    # no mount stated: the turn's axis is what the gyros measure (to their 1e-4 rad misalignment,
    # g times it the 0.1 mg prior): a turn about the true vertical and one about a body axis read
    # alike, and no horizontal bias is separated; the resolver's angle still gives the heading
    gyro = _info(builtin_plan("flip", X_UP))
    assert gyro.observable.f.shape[0] == 1 and gyro.observable.g.shape[0] == 3
    # the six-position order matters: quarter turns only (a, b, c, −a, −b, −c) leave a bias
    # along (1, 1, 1) with opposite S± errors unseen
    order, C = [], X_UP
    for axis, sign in ((0, 1.0), (1, 1.0), (2, 1.0), (0, -1.0), (1, -1.0), (2, -1.0)):
        C = rotation_matrix(level_turn(C, sign * np.eye(3)[axis])) @ C
        order.append((f"{axis}{sign}", C))
    quarter = _info(plan_from_attitudes("quarter", order, 1, 2 * ARCSEC))
    assert quarter.observable.f.shape[0] == 2
    assert _info(builtin_plan("six-position", X_UP)).observable.f.shape[0] == 3


def test_describe_plan_prints_time_and_observability() -> None:
    plan = builtin_plan("flip", X_UP, mount_sigma_rad=2 * ARCSEC)
    lines = describe_plan(plan, _info(plan), 60.0, 60.0)
    text = "\n".join(lines)
    assert "300 s still" in text
    assert "accelerometer f_b: observable along 3 direction(s), axes X, Y, Z" in text
    assert "scale factors: not modelled" in text
    still = builtin_plan("still", X_UP)
    assert "axes X;" in "\n".join(describe_plan(still, _info(still), 60.0, 60.0))


def test_gyrocompassing_a_flip_separates_the_east_gyro_from_the_azimuth() -> None:
    """Without a surveyed azimuth one pose cannot see its east gyro (it turns the found north);
    two poses 180° apart in azimuth can (method.md §6, §8)."""
    site = SITE.with_azimuth(None)
    still = plan_information(builtin_plan("still", X_UP), site, X_UP, NOISE, 60.0, 60.0)
    flip = plan_information(builtin_plan("flip", X_UP), site, X_UP, NOISE, 60.0, 60.0)
    assert still.observable.g.shape[0] == 2
    assert flip.observable.g.shape[0] == 3 and flip.observable.g_axes.all()
    # about the noise's bound, not the 10 °/h prior
    assert np.all(flip.bounds.g < 3 * NOISE.gyro_arw / math.sqrt(300.0))
