"""Link supervision and identity (issue 9, findings 4, 8 and 10): the CANopen heartbeat counted and
acted on, identity by what the ICD fixes, exit 8 only for identity, and duplicated or reordered
samples told apart from a restart. Every test goes through the real links to the virtual block."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from sinsbench.cli import main
from sinsbench.device_profile import load_profile

from .test_faults_session import STAGE_2_S, at_device_time
from .test_session import ZERO, run

# --- finding 4: the heartbeat ---------------------------------------------------------------


def test_a_heartbeat_stopped_mid_countdown_is_a_no_go(tmp_path: Path) -> None:
    stop = at_device_time(STAGE_2_S, lambda b: setattr(b.faults, "heartbeat_stopped", True))
    events: list[dict] = []
    result, _, _, held = run("can-virtual", tmp_path, setup=stop, on_event=events.append)
    assert result["status"] == "no-go", result["message"]
    assert result["link"]["heartbeat_lost"] >= 1
    assert "heartbeat" in result["message"] and held == (ZERO, 0)
    assert result["link"]["lost"] == 0  # the PDOs went on: it is the heartbeat alone
    assert any(e["event"] == "heartbeat-lost" for e in events)  # told when it happened, not only at the end


def test_a_healthy_session_loses_no_heartbeat(tmp_path: Path) -> None:
    result, _, _, (_, apply) = run("can-virtual", tmp_path)
    assert result["status"] == "written" and apply == 1
    assert result["link"]["heartbeat_lost"] == 0


def test_the_healthy_demo_reports_no_heartbeat_lost(tmp_path: Path, capsys) -> None:
    rc = main(
        [
            "demo",
            "--yes",
            "--json",
            "--align-seconds",
            "12",
            "--stages",
            "2",
            "--stage-seconds",
            "12",
            "--mark-seconds",
            "1.2",
            "--settle-seconds",
            "2",
            "--record",
            str(tmp_path / "demo"),
        ]
    )
    final = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and final["status"] == "written", final["message"]
    assert final["link"]["heartbeat_lost"] == 0
