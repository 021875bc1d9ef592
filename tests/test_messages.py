"""Messages for people: no numpy reprs, no ``None`` where a name belongs, nothing said twice."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sinsbench.cli import main
from sinsbench.core.coefficients import Corrections
from sinsbench.files.eds import load_od
from sinsbench.protocol.abort import ParameterError

from .conftest import short_settle_args

SHORT = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]


@pytest.mark.slow
def test_the_demo_says_nothing_in_numpy_reprs_or_none(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--yes", "--record", str(tmp_path / "r"), *SHORT, *short_settle_args(tmp_path)]) == 0
    out = capsys.readouterr()
    text = out.out + out.err
    assert "WRITTEN" in text
    assert "np.float" not in text and "np.int" not in text and "None" not in text


def test_range_messages_show_plain_numbers() -> None:
    bad = Corrections(np.array([0.06, 0.0, 0.0]), np.array([0.0, 0.0, math.nan]))
    msgs = bad.range_violations(load_od().ranges)
    assert msgs == ["f_b[X] = 0.06 exceeds ±0.05", "g_b[Z] = nan exceeds ±0.0001"]
    entry = load_od().entry(0x2300, 1)
    with pytest.raises(ParameterError) as info:
        entry.check_range(np.float64(0.07))
    assert "np.float" not in str(info.value) and "0.07 is outside" in str(info.value)
    with pytest.raises(ParameterError) as info:
        entry.check_range(np.float64(math.inf))
    assert "np.float" not in str(info.value) and "inf is not a finite number" in str(info.value)


def test_no_can_interface_anywhere_says_so_not_none(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.canrc, ~/can.conf
    monkeypatch.chdir(tmp_path)  # no ./can.ini
    assert main(["countdown", "--link", "canopen", "--lat", "10", "--alt", "0"]) == 4
    err = " ".join(capsys.readouterr().err.split())
    assert "no CAN interface: give --interface and --channel" in err and "None" not in err


@pytest.mark.slow
def test_a_reboot_mid_countdown_says_nothing_was_written_once(tmp_path: Path) -> None:
    from .test_faults_session import run_hooked

    def cut(block):
        block.faults.reboot_s = 0.2
        block.power_cut()

    result, _, _, _ = run_hooked("uart-pty", tmp_path, "stage 2", cut)
    assert result["status"] == "aborted" and "restarted" in result["message"]
    assert result["message"].count("nothing was written") == 1, result["message"]


def test_replay_of_a_missing_folder_is_a_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path / "nowhere")]) == 3
    assert "no record folder" in capsys.readouterr().err
