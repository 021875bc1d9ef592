"""Shipped scenarios and sites, checked file reading, the CLI, and the wheel's contents."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

import sinsbench
from sinsbench.cli import EXIT_CONFIG, EXIT_OK, main
from sinsbench.core.units import DEG_PER_H
from sinsbench.files.site_file import load_site
from sinsbench.files.tomlcheck import ConfigError
from sinsbench.sim.scenarios import known_scenarios, load_scenario

ROOT = Path(__file__).resolve().parent.parent


def test_the_shipped_scenarios_load_and_mean_what_they_say() -> None:
    assert {"quiet", "paper-test-2", "paper-test-3"} <= set(known_scenarios())
    t2 = load_scenario("paper-test-2")
    assert len(t2.spec.vibrations) == 1 and list(t2.spec.vibrations[0].axis_b) == [1, 0, 0]
    t3 = load_scenario("paper-test-3")
    stored, true = t3.spec.lab.gyro.bias, t3.spec.true.gyro.bias
    assert stored[1] == pytest.approx(1.7 * -2.77 * DEG_PER_H, rel=1e-6)  # stored Y bias raised by 70 %
    assert true[1] == pytest.approx(-2.77 * DEG_PER_H, rel=1e-6)  # the block itself unchanged
    assert list(t3.spec.vibrations[0].axis_b) == [0, 1, 0]
    assert load_site("example-range").azimuth_rad == pytest.approx(np.radians(47.0))


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


BASE = (ROOT / "profiles" / "scenarios" / "quiet.toml").read_text()


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("height_m = 1190.0", "height_m = 1190.0\nheigth = 3", r"unknown key 'site\.heigth'"),
        ("latitude_deg = 35.69", "latitude_deg = 95.0", r"site\.latitude_deg' = 95.0 ° is outside \[-90, 90\]"),
        ("latitude_deg = 35.69", "", r"site\.latitude_deg' is missing"),
        ("latitude_deg = 35.69", 'latitude_deg = "north"', r"site\.latitude_deg' must be a number"),
        (
            "latitude_deg = 35.69",
            "latitude_dg = 35.69",
            r"'site\.latitude_deg' is missing \(found 'site\.latitude_dg': a typo\?\)",
        ),
        ("rate_hz = 200 ", "rate_hz = -200 ", r"'rate_hz' = -200 is not a SINS-R1 rate"),
        ('up = "+X"', 'up = "+W"', r"attitude\.up'.*not a body axis"),
        (
            "gyro_bias_deg_h = [1.2, -1.8, 0.9]",
            "gyro_bias_deg_h = [1.2, -1.8]",
            r"drift\.gyro_bias_deg_h' must be a list",
        ),
        ('reference_axis = "+Y"', 'reference_axis = "+X"', r"reference axis \+X is within 5° of the vertical"),
        ('coefficients = "sins-r1-lab"', 'coefficients = "nope"', r"'coefficients'.*no coefficient named 'nope'"),
    ],
)
def test_a_malformed_scenario_names_file_and_key(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in BASE
    p = write(tmp_path, BASE.replace(old, new, 1))
    with pytest.raises(ConfigError, match=message) as info:
        load_scenario(p)
    assert str(p) in str(info.value)


@pytest.mark.slow
def test_cli_offline_json_reports_corrections_against_truth(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["offline", "quiet", "--json"]) == EXIT_OK
    doc = json.loads(capsys.readouterr().out)
    f, g = doc["corrections"]["f_b"], doc["corrections"]["g_b"]
    assert f["observable"] == [True, False, False] and all(g["observable"])
    for key in ("value_rad_s", "sigma_rad_s", "truth_rad_s"):
        assert len(g[key]) == 3
    z = (np.array(g["value_rad_s"]) - g["truth_rad_s"]) / np.array(g["sigma_rad_s"])
    assert np.all(np.abs(z) < 5)
    nav = doc["navigation_radial_error_m"]
    assert nav["with corrections"] < nav["lab set only"]
    # the fit's weight on a wander beyond the profile's spec, as result.json has it: a quiet block
    # within the spec, no warning
    beyond = doc["wander_beyond_spec"]
    assert set(beyond) == {"accelerometers", "gyros", "warn_above_bayes_factor"}
    for k in ("accelerometers", "gyros"):
        assert 0.0 <= beyond[k]["posterior"] < 0.5 and beyond[k]["bayes_factor"] < 10.0, beyond
    assert doc["warnings"] == []


@pytest.mark.slow
def test_cli_table_and_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["offline", "quiet"]) == EXIT_OK
    out = capsys.readouterr().out
    assert "f_b X" in out and "°/h" in out and "mg" in out
    assert main(["offline", "no-such-scenario"]) == EXIT_CONFIG
    assert "no scenario named 'no-such-scenario'" in capsys.readouterr().err
    bad = write(tmp_path, BASE.replace("latitude_deg = 35.69", "latitude_deg = 95.0"))
    assert main(["offline", str(bad)]) == EXIT_CONFIG
    assert "latitude_deg" in capsys.readouterr().err
    assert main(["scenarios"]) == EXIT_OK
    assert "paper-test-3" in capsys.readouterr().out


def test_the_wheel_carries_the_packages_and_the_profiles(tmp_path: Path) -> None:
    from hatchling.builders.wheel import WheelBuilder

    wheel = Path(next(iter(WheelBuilder(str(ROOT)).build(directory=str(tmp_path), versions=["standard"]))))
    names = set(zipfile.ZipFile(wheel).namelist())
    for must in (
        "sinsbench/estimators/paper.py",
        "sinsbench/drivers/__init__.py",
        "sinsbench/drivers/uart.py",
        "sinsbench/_profiles/scenarios/quiet.toml",
        "sinsbench/_profiles/coefficients/sins-r1-lab.toml",
        "sinsbench/_profiles/sites/example-range.toml",
    ):
        assert must in names, must
    # only sinsbench at the top of site-packages: drivers/ ships inside it, as sinsbench.drivers, once
    assert {n.split("/")[0] for n in names} == {"sinsbench", f"sinsbench-{sinsbench.__version__}.dist-info"}
    assert len(names) == len(set(names)) and not any(n.endswith(".pyc") for n in names)


@pytest.mark.parametrize("where", [["--tcp", "0"], ["--pty"]])
def test_sim_runs_as_its_own_process_and_a_driver_talks_to_it(where: list[str]) -> None:
    import subprocess
    import sys

    from sinsbench.drivers.uart import UartLink

    from .conftest import TEST_REPLY_TIMEOUT_S

    proc = subprocess.Popen(
        [sys.executable, "-m", "sinsbench.cli", "sim", "--link", "uart", *where, "--speed", "max", "--seconds", "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        banner = proc.stdout.readline()
        url = proc.stdout.readline().strip()
        assert "listening on UART" in banner, banner + proc.stderr.read()
        with UartLink(url, reply_timeout=TEST_REPLY_TIMEOUT_S) as link:
            assert link.identity().name == "SINS-R1"
            n = 0
            while n < 500:
                n += len(link.read_samples(1.0))
            assert link.stats.lost == 0 and link.stats.bad_frames == 0
    finally:
        proc.terminate()
        assert proc.wait(120) == 0  # a loaded machine may take its time; 0 is what is checked


def test_sim_refuses_a_can_channel_that_does_not_exist(capsys: pytest.CaptureFixture[str]) -> None:
    from sinsbench.cli import EXIT_LINK

    assert (
        main(["sim", "--link", "canopen", "--interface", "socketcan", "--channel", "nocan9", "--seconds", "0"])
        == EXIT_LINK
    )
    assert "nocan9" in capsys.readouterr().err
