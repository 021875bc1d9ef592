"""The block's temperature on the host side: on CANopen 0x2011 polled once a
second of block time (held between polls, NaN before the first), the session waiting for the
warm-up before the countdown, |T − T_lab| reported, and T in the result and the record."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.files.device_profile import load_profile
from sinsbench.files.tomlcheck import ConfigError
from sinsbench.session.runner import SessionConfig
from sinsbench.sim.scenarios import load_scenario

from .conftest import collect, open_link
from .test_session import run

SHORT = SessionConfig(align_seconds=12, stages=2, stage_seconds=12, mark_seconds=1.2, settle_seconds=2, yes=True)


def fast_warm_up(tau_s: float = 10.0, rate_hz: float = 100.0):
    """The warm-up scenario's block (10 → 35 °C) with a short time constant: with 10 s, |dT/dt| =
    150 °C/min · e^(−t/10 s) is 0.1 °C/min at 73 s."""
    spec = load_scenario("warm-up").spec
    assert spec.thermal is not None
    return replace(spec, rate_hz=rate_hz, thermal=replace(spec.thermal, tau_s=tau_s))


def test_canopen_polls_the_temperature_once_a_block_second_and_holds_it() -> None:
    spec = fast_warm_up(30.0, 200.0)
    with open_link("can-virtual", spec=spec) as (_block, _server, link):
        b = collect(link, 2000)  # 10 s at 200 Hz
    t = b.temperature_c
    assert np.isnan(t[0])  # before the first poll
    ok = np.isfinite(t)
    assert ok[-1] and np.all(ok[int(np.argmax(ok)) :])  # from the first poll on, every sample has one
    held = t[ok]
    steps = np.count_nonzero(np.diff(held))
    # warming at ~0.8 °C/s: a new value each poll, at most one poll per block second (10 s: ≤ 10)
    assert 1 <= steps <= 11, steps
    assert np.all(np.diff(held) >= 0)  # a warm-up: each poll newer than the one before
    # the warm-up's own values (10 → 35 °C), not a constant: what 0x2011 said, never invented. How
    # old a held value may be is not bounded here: a loaded reader drains many block seconds at once
    # (one poll per read), and the unpaced virtual block may run ahead of the samples read
    assert 10.0 <= held[0] and held[-1] <= 35.0 and held[-1] > held[0] + 1.0


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_the_session_waits_for_the_warm_up_and_reports_the_temperature(kind: str, tmp_path: Path) -> None:
    events: list[dict] = []
    result, _, folder, _ = run(kind, tmp_path, SHORT, spec=fast_warm_up(), on_event=events.append)
    assert result["status"] in ("written", "no-go"), result["message"]
    done = [e for e in events if e["event"] == "temperature"]
    assert len(done) >= 1, [e["event"] for e in events]
    lim = load_profile().temperature
    first = done[0]
    assert abs(first["rate_c_per_min"]) <= lim.max_rate * 60
    # |dT/dt| is 0.1 °C/min at 73 s of block time (its fit over 20 s lags 10 s): it waited
    assert first["waited_s"] > 40.0, first
    assert [e for e in events if e["event"] == "warm-up"]  # progress while it waited
    assert first["from_lab_c"] == pytest.approx(abs(first["temperature_c"] - 25.0))
    assert first["temperature_c"] > 34.0 and first["from_lab_c"] > 9.0
    T = result["temperature"]
    assert 34.0 < T["mean_c"] <= 35.01 and 34.0 < T["end_c"] <= 35.01 and T["lab_c"] == 25.0
    assert T["from_lab_c"] == pytest.approx(abs(T["mean_c"] - 25.0))
    assert result["temperature_c"] == T["mean_c"]
    assert result["corrections"]["temperature_mean_c"] == T["mean_c"]
    stages = [e for e in events if e["event"] == "stage"]
    assert all(34.0 < e["temperature_mean_c"] <= 35.01 for e in stages)
    on_disk = json.loads((folder / "result.json").read_text())
    assert on_disk["temperature"]["mean_c"] == T["mean_c"]


def test_a_block_that_does_not_warm_up_in_time_aborts_naming_the_rate(tmp_path: Path) -> None:
    prof = load_profile()
    prof = replace(prof, temperature=replace(prof.temperature, timeout_s=5.0))
    result, _, _, (_held, apply) = run("uart-pty", tmp_path, SHORT, profile=prof, spec=fast_warm_up())
    assert result["status"] == "aborted", result["message"]
    assert "did not warm up within 5 s" in result["message"] and "°C/min" in result["message"]
    assert apply == 0


def test_the_profiles_temperature_table_is_checked(tmp_path: Path) -> None:
    prof = load_profile()
    shutil_eds = tmp_path / Path(prof.eds).name
    shutil_eds.write_bytes(Path(prof.eds).read_bytes())
    p = tmp_path / "p.toml"
    p.write_text(prof.path.read_text().replace("max_rate_c_per_min = 0.1", 'max_rate_c_per_min = "fast"'))
    with pytest.raises(ConfigError, match=r"temperature\.max_rate_c_per_min"):
        load_profile(p)
    p.write_text(prof.path.read_text().replace("lab_c = 25.0", "lab_c = 20.0"))
    assert load_profile(p).temperature.lab_c == 20.0
