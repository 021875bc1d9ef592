"""A newcomer's first countdown: the simulator prints the options that fit the block it simulates,
and a countdown given them writes; the still pose's checks (gravity against the site, the reference
axis taken from the pose when none is named) as pure functions."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sinsbench.cli import main
from sinsbench.core.pose_check import PoseError, check_gravity, check_still_pose, most_horizontal_axis
from sinsbench.core.site import Site
from sinsbench.core.units import DEG, MG
from sinsbench.sim.scenarios import load_scenario

from .conftest import generous_profile

F_LIMIT = 1.0 * MG  # the shipped profile's [review] f_b limit


def test_the_most_horizontal_axis_is_taken_without_noise_picking_it() -> None:
    assert most_horizontal_axis([1.0, 0.0, 0.0]).tolist() == [0.0, 1.0, 0.0]  # X up: Y and Z tie, Y first
    assert most_horizontal_axis([1.0, 1e-4, -2e-4]).tolist() == [0.0, 1.0, 0.0]  # noise does not pick Z
    assert most_horizontal_axis([0.0, 0.0, -1.0]).tolist() == [1.0, 0.0, 0.0]
    tilted = np.array([math.sin(40 * DEG), 0.0, math.cos(40 * DEG)])  # a rail at 40°: Y is horizontal
    assert most_horizontal_axis(tilted).tolist() == [0.0, 1.0, 0.0]
    leaning = np.array([0.3, 0.2, 0.93])  # Y is 11.5° above the horizontal, X 17.5°
    assert most_horizontal_axis(leaning).tolist() == [0.0, 1.0, 0.0]


def test_no_reference_axis_named_takes_the_pose_and_a_vertical_named_one_is_refused() -> None:
    site = Site(35.69 * DEG, 1190.0, 47.0 * DEG, np.array([1.0, 0.0, 0.0]), reference_axis_given=False)
    f_b = np.array([site.g, 0.0, 0.0])  # X up
    pose = check_still_pose(site, f_b, F_LIMIT)
    assert pose.reference_axis_chosen and pose.site.reference_axis_given
    assert pose.site.reference_axis_b.tolist() == [0.0, 1.0, 0.0]
    assert pose.reference_axis_from_vertical_deg == pytest.approx(90.0)
    assert pose.site.azimuth_rad == site.azimuth_rad and pose.gravity_measured_m_s2 == pytest.approx(site.g)
    named = Site(35.69 * DEG, 1190.0, 47.0 * DEG, np.array([1.0, 0.0, 0.0]))  # --azimuth-axis +X, named
    refused = check_still_pose(named, f_b, F_LIMIT)
    assert refused.error is not None and "reference axis +X is 0.0° from the vertical" in str(refused.error)
    assert refused.reference_axis_from_vertical_deg == pytest.approx(0.0) and not refused.event()["fits_site"]
    assert pose.error is None and pose.event()["fits_site"]


def test_a_site_gravity_off_by_more_than_the_vertical_correction_may_be_is_refused() -> None:
    site = Site(45.0 * DEG, 100.0, 30.0 * DEG)
    check_gravity(site.g + 0.99 * F_LIMIT, site, F_LIMIT)
    check_gravity(site.g - 0.99 * F_LIMIT, site, F_LIMIT)
    for off in (1.01, -1.01, 1.5):  # 1.5: passed with the old "limit + 1 mg", written as a bias
        with pytest.raises(PoseError, match="would absorb the site's error"):
            check_gravity(site.g + off * F_LIMIT, site, F_LIMIT)
    # the case: the simulator's site (35.69°, 1190 m) counted down as 45°, 100 m
    sim = load_scenario("quiet").spec.site
    with pytest.raises(PoseError) as refused:
        check_gravity(sim.g, site, F_LIMIT)
    assert refused.value.gravity_difference_m_s2 / MG == pytest.approx(-1.187, abs=1e-3)  # 9.79425 vs 9.80589


def test_the_gravity_source_is_said() -> None:
    assert Site(45.0 * DEG, 100.0, gravity_m_s2=9.8061).gravity_source == "surveyed"
    assert "at 45.0000° and 100 m" in Site(45.0 * DEG, 100.0).gravity_source


@pytest.mark.slow
def test_the_simulators_own_options_give_a_written_countdown(tmp_path: Path) -> None:
    """As a newcomer runs it: `sinsbench sim --link uart --pty --json` in one process, its JSON read,
    a countdown given exactly those options in another. As fast as the host reads (--speed max) and
    with a short countdown, so the test takes seconds."""
    env = {"HOME": str(tmp_path), "XDG_DATA_HOME": str(tmp_path / "data"), "PATH": "/usr/bin:/bin"}
    sim = subprocess.Popen(
        [sys.executable, "-m", "sinsbench.cli", "sim", "--link", "uart", "--pty", "--json", "--speed", "max",
         "--seconds", "600"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        line = sim.stdout.readline() if sim.stdout else ""
        assert line, sim.stderr.read() if sim.stderr else ""
        told = json.loads(line)
        truth = load_scenario("quiet").spec.site
        assert told["lat_deg"] == pytest.approx(truth.latitude_rad / DEG)
        assert told["height_m"] == truth.height_m and told["azimuth_axis"] == "+Y"
        assert told["azimuth_deg"] == pytest.approx(truth.azimuth_rad / DEG)
        assert told["port"].startswith("/dev/")
        options = ["--link", "uart", "--port", told["port"], "--lat", str(told["lat_deg"]),
                   "--alt", str(told["height_m"]), "--azimuth", str(told["azimuth_deg"]),
                   "--azimuth-axis", told["azimuth_axis"], "--history", told["history"]]
        assert told["countdown"][:4] == options[:4]
        assert told["history"] == str(tmp_path / "data" / "sinsbench" / "virtual-history.sqlite")  # not the fleet's
        short = ["--align-seconds", "12", "--stages", "1", "--stage-seconds", "12", "--mark-seconds", "1.2",
                 "--settle-seconds", "2"]
        cd = subprocess.run(
            [sys.executable, "-m", "sinsbench.cli", "countdown", *options, *short, "--yes", "--json",
             "--profile", generous_profile(tmp_path, short_settle=True), "--record", str(tmp_path / "rec")],
            capture_output=True,
            text=True,
            env=env,
            timeout=600,
        )
        result = json.loads(cd.stdout.strip().splitlines()[-1])
        assert result["status"] == "written", result.get("message", "") + cd.stderr
        assert cd.returncode == 0
        assert result["gravity"]["used_m_s2"] == pytest.approx(truth.g) and result["gravity"]["source"] == "model"
        assert "vertical accelerometer correction" in result["gravity"]["absorbed_by"]
        assert result["history"]["stored"] and not (tmp_path / "data" / "sinsbench" / "history.sqlite").exists()
    finally:
        sim.terminate()
        sim.wait(120)


@pytest.mark.slow
def test_a_demo_writes_its_journal_beside_the_real_blocks_never_into_theirs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The demo's block has a real block's identity (serial 1): its write journal is the virtual
    blocks' folder, so a killed demo never leaves an intent a real serial-1 block's next command
    would act on."""
    monkeypatch.delenv("SINSBENCH_JOURNAL_DIR", raising=False)
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))
    short = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]
    assert main(["demo", "--yes", "--history", "off", "--record", str(tmp_path / "r"), *short]) == 0
    assert not (tmp_path / "state" / "sinsbench" / "writes").exists()
    assert list((tmp_path / "state" / "sinsbench" / "virtual-writes").glob("block-*.json"))
