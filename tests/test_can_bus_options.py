"""python-can's own bus options (``-i/-c/-b``, ``--bus-kwargs``, ``--timing``) and its
configuration file / environment on every command that opens a CAN bus.

The python-can ``virtual`` bus lives inside one process: the block server runs here, in its own
threads, and the command's ``main()`` in the test's thread, on the same channel.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from sinsbench.cli import main
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.can_server import CanBlockServer
from sinsbench.sim.scenarios import load_scenario
from tests.conftest import generous_profile

_n = itertools.count()
SHORT = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]


def _channel() -> str:
    return f"busopt-{os.getpid()}-{next(_n)}"


def _served(channel: str, scenario: str = "quiet") -> CanBlockServer:
    block = VirtualBlock(load_scenario(scenario).spec, 5, link="can")
    return CanBlockServer(block, interface="virtual", channel=channel, speed=None)


@pytest.fixture
def no_can_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A HOME with no python-can configuration and none of its environment variables."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    for k in list(os.environ):
        if k.startswith(("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG")):
            monkeypatch.delenv(k)
    return home


@pytest.mark.slow
def test_countdown_with_python_cans_short_options(tmp_path: Path, capsys, no_can_config: Path) -> None:
    ch = _channel()
    prof = generous_profile(tmp_path)
    with _served(ch):
        rc = main(
            ["countdown", "--link", "canopen", "-i", "virtual", "-c", ch, "-b", "1000000", "--profile", prof,
             "--site", "example-range", "--yes", "--json", "--record", str(tmp_path / "r"), *SHORT]
        )  # fmt: skip
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0, result.get("message")
    assert result["status"] == "written"
    meta = json.loads((tmp_path / "r" / "meta.json").read_text())
    assert meta["link"]["interface"] == "virtual" and meta["link"]["channel"] == ch


def _status(argv: list[str], capsys) -> tuple[int, dict, str]:
    rc = main(["status", "--link", "canopen", "--json", *argv])
    cap = capsys.readouterr()
    lines = cap.out.strip().splitlines()
    return rc, (json.loads(lines[-1]) if rc == 0 else {}), cap.err


def test_a_can_conf_section_names_the_bus(tmp_path: Path, capsys, no_can_config: Path) -> None:
    """``~/can.conf``'s ``[default]`` section, then another section through ``--bus-kwargs
    config_context=NAME``, then the environment: each names the bus nothing on the command line names."""
    ch_default, ch_bench = _channel(), _channel()
    (no_can_config / "can.conf").write_text(
        f"[default]\ninterface = virtual\nchannel = {ch_default}\n\n"
        f"[bench2]\ninterface = virtual\nchannel = {ch_bench}\n"
    )
    prof = generous_profile(tmp_path)
    with _served(ch_default):
        rc, s, err = _status(["--profile", prof], capsys)
    assert rc == 0, err
    assert s["link"]["interface"] == "virtual" and s["link"]["channel"] == ch_default
    assert s["link"]["bitrate"] == 1_000_000  # nothing names one: the profile's
    with _served(ch_bench):
        rc, s, err = _status(["--profile", prof, "--bus-kwargs", "config_context=bench2"], capsys)
    assert rc == 0, err
    assert s["link"]["channel"] == ch_bench


def test_the_environment_names_the_bus(tmp_path: Path, capsys, no_can_config: Path, monkeypatch) -> None:
    ch = _channel()
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", ch)
    monkeypatch.setenv("CAN_BITRATE", "800000")
    with _served(ch):
        rc, s, err = _status(["--profile", generous_profile(tmp_path)], capsys)
    assert rc == 0, err
    assert s["link"]["channel"] == ch and s["link"]["bitrate"] == 800_000


def test_no_bus_named_anywhere_is_a_clear_link_error(capsys, no_can_config: Path) -> None:
    rc, _, err = _status([], capsys)
    assert rc == 4 and "no CAN interface" in err and "can.conf" in err and "Traceback" not in err


@pytest.mark.parametrize("iface", ["udp_multicast", "socketcand"])
def test_network_can_interfaces_are_refused(capsys, no_can_config: Path, iface: str) -> None:
    """Loopback only: python-can's CAN-over-a-network interfaces are refused before any bus is opened,
    named on the command line or in python-can's configuration."""
    rc, _, err = _status(["-i", iface, "-c", "x"], capsys)
    assert rc == 2 and iface in err and "network" in err
    (no_can_config / "can.conf").write_text(f"[default]\ninterface = {iface}\nchannel = 239.74.163.2\n")
    rc, _, err = _status([], capsys)
    assert rc == 2 and iface in err and "configuration" in err


def test_bitrate_range_and_cross_link_options_are_usage_errors(capsys, no_can_config: Path) -> None:
    assert main(["status", "--link", "canopen", "-i", "virtual", "-c", "x", "-b", "5000000"]) == 2
    assert "5000000 is outside" in capsys.readouterr().err
    assert main(["status", "--link", "uart", "--port", "socket://127.0.0.1:9", "-i", "virtual"]) == 2
    assert "--interface: CANopen options; this is --link uart" in capsys.readouterr().err
    (no_can_config / "can.conf").write_text("[default]\ninterface = virtual\nchannel = x\nbitrate = 2000000\n")
    assert main(["status", "--link", "canopen"]) == 2
    assert "python-can's configuration gives 2000000 bit/s" in capsys.readouterr().err


def test_timing_is_python_cans_and_prints_nothing_on_stdout(tmp_path: Path, capsys, no_can_config: Path) -> None:
    """``--timing`` (python-can's own parser) sets the bit rate; its parse prints nothing on stdout,
    where ``--json`` writes its one object."""
    ch = _channel()
    timing = ["--timing", "f_clock=8000000", "brp=1", "tseg1=5", "tseg2=2", "sjw=1", "nof_samples=1"]  # 1 Mbit/s
    with _served(ch):
        rc = main(["status", "--link", "canopen", "-i", "virtual", "-c", ch, *timing, "--json",
                   "--profile", generous_profile(tmp_path)])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0
    assert len(out.strip().splitlines()) == 1
    assert json.loads(out)["link"]["bitrate"] == 1_000_000


def test_an_interface_python_can_does_not_know_is_a_link_error_naming_what_it_has(capsys) -> None:
    assert main(["status", "--link", "canopen", "-i", "nosuchbus", "-c", "x"]) == 4
    err = capsys.readouterr().err
    assert "cannot open CAN interface 'nosuchbus': python-can has no such interface" in err and "socketcan" in err


def test_sim_takes_the_same_bus_options_and_has_no_default_of_its_own(capsys, no_can_config: Path) -> None:
    """``sim --link canopen`` names its bus as countdown does: -i/-c, else python-can's
    configuration (no socketcan/vcan0 of its own); a host on that bus sees the block."""
    assert main(["sim", "--link", "canopen", "--seconds", "0"]) == 4
    assert "no CAN interface" in capsys.readouterr().err
    ch = _channel()
    (no_can_config / "can.conf").write_text(f"[default]\ninterface = virtual\nchannel = {ch}\n")
    import can

    heard: list[can.Message] = []
    listening = threading.Event()

    def listen() -> None:  # the block's boot-up or heartbeat on 0x700 + 0x20, then SIGTERM ends the sim
        with can.Bus(interface="virtual", channel=ch) as bus:
            listening.set()
            for _ in range(600):
                msg = bus.recv(0.1)
                if msg is not None and msg.arbitration_id == 0x720:
                    heard.append(msg)
                    break
        for _ in range(600):  # the simulator's own SIGTERM handler (installed after it starts) ends it
            if signal.getsignal(signal.SIGTERM) is not old:
                break
            time.sleep(0.1)
        os.kill(os.getpid(), signal.SIGTERM)

    old = signal.getsignal(signal.SIGTERM)
    t = threading.Thread(target=listen, daemon=True)
    t.start()
    assert listening.wait(30)
    try:
        rc = main(["sim", "--link", "canopen", "--speed", "max", "--seconds", "300"])
    finally:
        signal.signal(signal.SIGTERM, old)
    t.join(30)
    assert rc == 0 and heard, "the simulator on the configured bus was never heard"
    assert f"on virtual {ch}" in capsys.readouterr().out


@pytest.mark.skipif(not os.path.exists("/sys/class/net/vcan0"), reason="no SocketCAN vcan0 (no vcan in this kernel)")
def test_a_demo_over_socketcan_vcan0(tmp_path: Path, capsys) -> None:
    """The virtual block and the host on a real kernel CAN bus: two sockets on vcan0, every frame
    through SocketCAN, the session written and replayed from its capture."""
    rec = tmp_path / "r"
    rc = main(["demo", "-i", "socketcan", "-c", "vcan0", "--yes", "--json", "--record", str(rec), *SHORT])
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0, result.get("message")
    meta = json.loads((rec / "meta.json").read_text())
    assert meta["link"]["interface"] == "socketcan" and meta["link"]["channel"] == "vcan0"
    assert main(["replay", str(rec), "--json"]) == 0


def test_a_demo_or_sim_on_a_bus_that_cannot_open_is_a_link_error(capsys, no_can_config: Path) -> None:
    assert main(["demo", "-i", "socketcan", "-c", "nosuchcan9", "--yes", "--json"]) == 4
    assert "cannot open CAN bus socketcan channel 'nosuchcan9'" in capsys.readouterr().err
    assert main(["sim", "--link", "canopen", "-i", "socketcan", "-c", "nosuchcan9", "--seconds", "0"]) == 4
    assert "cannot open CAN bus socketcan channel 'nosuchcan9'" in capsys.readouterr().err
