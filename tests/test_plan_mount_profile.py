"""The bearing's mount stated by a device profile (``[plan] mount_sigma_arcsec``): checked by name
like every profile key, carried into a plan that states none (the plan file's own key wins), and
reaching the plan fit of a session on the virtual block."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.plan import ARCSEC, builtin_plan
from sinsbench.core.units import UG
from sinsbench.errors import ConfigError
from sinsbench.files.device_profile import DeviceProfile, load_profile
from sinsbench.files.plan_file import load_plan
from sinsbench.session.plan_run import with_profile_mount
from sinsbench.session.runner import Session
from sinsbench.sim.scenarios import load_scenario
from sinsbench.sim.turntable import VirtualTurntable

from .conftest import open_link, short_settle_profile
from .test_plan_session import _short_config

SHIPPED_LINE = "# mount_sigma_arcsec = 2.0"


def profile_with_plan(folder: Path, lines: str) -> Path:
    """A copy of the shipped profile (beside its EDS, in ``folder``) whose ``[plan]`` holds ``lines``."""
    shipped = load_profile()
    shutil.copy(shipped.eds, folder / shipped.eds.name)
    text = shipped.path.read_text()
    assert SHIPPED_LINE in text  # the shipped SINS-R1 states no mount
    path = folder / "mounted.toml"
    path.write_text(text.replace(SHIPPED_LINE, lines))
    return path


def test_the_shipped_profile_states_no_mount() -> None:
    assert load_profile().plan_mount_sigma_rad is None


def test_a_profile_s_mount_is_read_in_radians(tmp_path: Path) -> None:
    p = load_profile(profile_with_plan(tmp_path, "mount_sigma_arcsec = 2.0"))
    assert p.plan_mount_sigma_rad == pytest.approx(2.0 * ARCSEC)


@pytest.mark.parametrize(
    ("lines", "match"),
    [
        ("mount_sigma_arcsec = 0.0", "key 'plan.mount_sigma_arcsec' must be more than 0"),
        ("mount_sigma_arcsec = -3", "key 'plan.mount_sigma_arcsec' = -3.*is outside"),
        ('mount_sigma_arcsec = "square"', "key 'plan.mount_sigma_arcsec' must be a number in ″"),
        ("mount_sigma_arcsec = 36001", "key 'plan.mount_sigma_arcsec' = 36001.*is outside"),
        ("mount_sigma_arcsec = true", "key 'plan.mount_sigma_arcsec' must be a number"),
        ("mount_sigma = 2.0", "unknown key 'plan.mount_sigma'"),
    ],
)
def test_a_malformed_mount_in_a_profile_is_refused_naming_the_file_and_the_key(
    tmp_path: Path, lines: str, match: str
) -> None:
    path = profile_with_plan(tmp_path, lines)
    with pytest.raises(ConfigError, match=match) as err:
        load_profile(path)
    assert str(path) in str(err.value) and err.value.exit_code == 3


def test_the_profile_s_mount_joins_a_plan_that_states_none_and_never_overrides_one(tmp_path: Path) -> None:
    """What the session and ``demo``'s preview take: the built-in flip with the profile's 2″ (from
    the profile), a plan file's own 10′ kept (from the plan), neither stated: none."""
    flip = builtin_plan("flip")
    plan, where = with_profile_mount(flip, 2.0 * ARCSEC)
    assert plan.mount_sigma_rad == pytest.approx(2.0 * ARCSEC) and where == "profile"
    assert plan.dwells == flip.dwells and plan.name == "flip"
    assert with_profile_mount(flip, None) == (flip, None)
    f = tmp_path / "own.toml"
    f.write_text('name = "own"\nmount_sigma_arcsec = 600.0\n[[dwell]]\nstages = 1\n'
                 "[[dwell]]\nstages = 1\nazimuth_deg = 90\n")  # fmt: skip
    own, where = with_profile_mount(load_plan(f), 2.0 * ARCSEC)
    assert own.mount_sigma_rad == pytest.approx(600.0 * ARCSEC) and where == "plan"


def _flip_session(profile: DeviceProfile, plan: str) -> tuple[dict, object]:
    """A flip of the quiet block on the virtual turntable (about the block's own axis: a bearing it
    is mounted square on), 20 s alignment and 2 + 2 stages of 15 s (time enough for the horizontal
    f_b's σ to be clear of the observability ratio, 17.7 µg); the ``plan`` event and the result."""
    sc = load_scenario("quiet")
    seen: list[dict] = []
    with open_link("uart-pty", start=False) as (block, _server, link):
        table = VirtualTurntable(block)
        longer = {"align_seconds": 20.0, "stage_seconds": 15.0}
        cfg = _short_config(plan, plan_stages=2, **longer) if plan == "flip" else _short_config(plan, **longer)
        result = Session(link, short_settle_profile(profile), sc.spec.site, cfg, on_event=seen.append,
                         turntable=table).run()  # fmt: skip
    (ev,) = [e for e in seen if e["event"] == "plan"]
    return ev, result


@pytest.mark.slow
def test_the_profile_s_mount_reaches_the_fit_of_a_flip(tmp_path: Path) -> None:
    """``--plan flip`` with a profile stating the mount to 2″: the plan takes it (the ``plan``
    event says so and where it came from) and the fit separates the horizontal accelerometer
    biases (every f_b direction observable, as `bench/plans.py --mounts` finds with the mount
    stated); without it the same flip observes the vertical one only."""
    mounted = load_profile(profile_with_plan(tmp_path, "mount_sigma_arcsec = 2.0"))
    ev, result = _flip_session(mounted, "flip")
    assert ev["mount_sigma_rad"] == pytest.approx(2.0 * ARCSEC) and ev["mount_from"] == "profile"
    assert result.status == "written", result.message
    assert result.corrections is not None
    f_b = result.corrections.f_b
    assert list(f_b.observable) == [True, True, True]
    assert np.all(np.asarray(f_b.sigma)[1:] < 15.0 * UG)  # the horizontal ones: 2″ across a flip and the noise


@pytest.mark.slow
def test_a_plan_file_s_own_mount_overrides_the_profile_s(tmp_path: Path) -> None:
    """A plan file stating 10′ run with a profile stating 2″: the plan's own key wins, and a mount
    known to 10′ separates no horizontal accelerometer bias (g · 2 · 10′ is 57 µg against the
    0.1 mg prior: not below the observability ratio)."""
    plan = tmp_path / "loose.toml"
    plan.write_text(
        'name = "loose"\nmount_sigma_arcsec = 600.0\nturn_sigma_arcsec = 2.0\n'
        "[[dwell]]\nstages = 2\n[[dwell]]\nstages = 2\nazimuth_deg = 180.0\n"
    )
    mounted = load_profile(profile_with_plan(tmp_path, "mount_sigma_arcsec = 2.0"))
    ev, result = _flip_session(mounted, str(plan))
    assert ev["mount_sigma_rad"] == pytest.approx(600.0 * ARCSEC) and ev["mount_from"] == "plan"
    assert result.status == "written", result.message
    assert result.corrections is not None
    assert sum(result.corrections.f_b.observable) == 1
