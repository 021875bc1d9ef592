"""Block faults and bad input around a session: each injected, each outcome checked."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sinsbench.cli import main
from sinsbench.protocol.pdo import PdoAssembler, PdoLayout
from sinsbench.protocol.samples import SampleBatch
from sinsbench.protocol.uart_framing import IMU_FRAME, FrameParser, encode_imu
from sinsbench.sim.scenarios import load_scenario

from .conftest import generous_profile, wait_until
from .test_session import SHORT, ZERO, run


def at_phase(phase: str, action):
    box = {}

    def hook(ev):
        if ev.get("event") == "phase" and ev.get("phase") == phase:
            action(box["block"])

    return box, hook


def run_hooked(kind, tmp_path, phase, action, config=SHORT, spec=None):
    box, hook = at_phase(phase, action)
    keep = lambda b: box.__setitem__("block", b)  # noqa: E731
    # the fault comes at a phase's start, whatever the settle's length: ~5 s of settle, not 20 s
    return run(kind, tmp_path, config=config, spec=spec, on_event=hook, prepare=keep, short_settle=True)


STAGE_2_S = 2 + 12 + 12 + 5  # settle + align + stage 1, and 5 s into stage 2 (device time)


def at_device_time(t_s: float, action):
    """A ``prepare`` that schedules ``action`` at device time ``t_s`` (s since power-up)."""
    return lambda block: block.faults.at.append((t_s, action))


def test_temperature_out_of_range_mid_countdown_is_a_no_go(tmp_path: Path) -> None:
    hot = at_device_time(STAGE_2_S, lambda b: setattr(b.faults, "temperature_c", 85.0))
    result, _, _, held = run("uart-pty", tmp_path, setup=hot)
    assert result["status"] == "no-go" and "temperature out of range" in result["message"]
    assert held == (ZERO, 0)


def test_a_coefficient_crc_mismatch_is_a_no_go(tmp_path: Path) -> None:
    mismatch = lambda b: setattr(b.faults, "nv_crc_mismatch", True)  # noqa: E731
    result, _, _, held = run("uart-pty", tmp_path, prepare=mismatch, short_settle=True)
    assert result["status"] == "no-go" and "CRC mismatch" in result["message"]
    assert held == (ZERO, 0)


@pytest.mark.slow
def test_the_session_waits_for_the_gyros_to_spin_up(tmp_path: Path) -> None:
    result, _, _, (_, apply) = run("uart-pty", tmp_path, setup=lambda b: setattr(b.faults, "spin_up_s", 20.0))
    assert result["status"] == "written" and apply == 1
    first_t = result["windows"]["align"][0]["first"][1] * 1e-6
    assert first_t > 20.0  # nothing before the spin motor was at speed went into the estimate


def test_a_block_that_is_never_still_aborts(tmp_path: Path) -> None:
    spec = load_scenario("paper-test-2").spec  # shaken all through the countdown, and no [session] override here
    spec = replace(spec, vibrations=tuple(replace(v, start_s=0.0, duration_s=1e4) for v in spec.vibrations))
    result, _, _, held = run("uart-pty", tmp_path, config=replace(SHORT, settle_timeout_s=8.0), spec=spec)
    assert result["status"] == "aborted" and "not still" in result["message"]
    assert held == (ZERO, 0)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_a_reboot_mid_countdown_aborts_and_writes_nothing(kind: str, tmp_path: Path) -> None:
    def cut(block):
        block.faults.reboot_s = 0.2
        block.power_cut()

    result, block, _, held = run_hooked(kind, tmp_path, "stage 2", cut)
    assert block.power_on_counter == 2
    assert result["status"] == "aborted" and "restarted" in result["message"]
    assert held == (ZERO, 0)


def test_a_sample_rate_change_mid_countdown_aborts(tmp_path: Path) -> None:
    # a faulty block: the rate changes while operational (the ICD forbids it; the hook bypasses the check)
    faulty = at_device_time(STAGE_2_S, lambda b: b._apply_write(0x2000, 1, 400))
    result, _, _, held = run("uart-pty", tmp_path, setup=faulty)
    assert result["status"] == "aborted" and "sample period changed" in result["message"]
    assert held == (ZERO, 0)


def test_a_block_that_is_not_the_profiles_make_exits_8(tmp_path: Path, capsys) -> None:
    from sinsbench.files.device_profile import load_profile
    from sinsbench.sim.block import VirtualBlock
    from sinsbench.sim.uart_server import UartBlockServer

    load_profile()
    generous = Path(generous_profile(tmp_path))  # the virtual block's replies share loaded cores with the host
    (tmp_path / "other.toml").write_text(
        generous.read_text().replace('device_name = "SINS-R1"', 'device_name = "XYZ-9"')
    )
    block = VirtualBlock(load_scenario("quiet").spec, 1, link="uart")
    with UartBlockServer.tcp(block, speed=None) as server:
        rc = main(
            [
                "countdown",
                "--link",
                "uart",
                "--port",
                server.url,
                "--site",
                "example-range",
                "--yes",
                "--json",
                "--profile",
                str(tmp_path / "other.toml"),
                "--record",
                str(tmp_path / "r"),
            ]
        )
    assert rc == 8
    final = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert final["wrong_device"] and final["status"] == "link-error"
    assert "0x1008 device name is 'SINS-R1'" in final["message"] and "device_name is 'XYZ-9'" in final["message"]
    assert list(block.prelaunch) == ZERO


@pytest.mark.slow
def test_a_session_killed_mid_run_leaves_a_readable_record(tmp_path: Path) -> None:
    rec = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sinsbench.cli",
            "demo",
            "--link",
            "uart",
            "--yes",
            "--json",
            "--realtime",
            "--record",
            str(rec),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    def mid_run() -> bool:  # identified (meta.json is written as the record starts, the identity once read), and raw
        cap = rec / "capture.bin"  # bytes on disk: the session is under way
        meta = rec / "meta.json"
        identified = meta.exists() and json.loads(meta.read_text())["identity"] is not None
        return identified and cap.exists() and cap.stat().st_size > 0

    try:
        wait_until(mid_run, timeout=120, what="the demo's first captured bytes")
    finally:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    lines = (rec / "events.jsonl").read_text().splitlines()
    assert lines and all(json.loads(x)["event"] for x in lines)  # every line whole
    assert json.loads((rec / "meta.json").read_text())["identity"]["name"] == "SINS-R1"
    assert (rec / "capture.bin").stat().st_size > 0
    assert main(["replay", str(rec)]) == 7  # refused: the session never finished


# --- fuzzing the parser and the assembler ---------------------------------------------------
def _batch(n: int, seed: int) -> SampleBatch:
    rng = np.random.default_rng(seed)
    i = np.arange(n)
    return SampleBatch(
        (i % 65536).astype(np.uint16),
        (i * 5000 % 2**32).astype(np.uint32),
        rng.integers(-(2**31), 2**31, (n, 3)).astype(np.int32),
        rng.integers(-(2**31), 2**31, (n, 3)).astype(np.int32),
        rng.integers(0, 2**16, n).astype(np.uint16),
        np.zeros(n),
    )


def _rows(b: SampleBatch) -> set[tuple]:
    return {
        (int(s), int(t), *map(int, d), *map(int, g), int(x))
        for s, t, d, g, x in zip(b.seq, b.time_us, b.dv, b.dth, b.status, strict=True)
    }


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    flips=st.integers(0, 400),
    cuts=st.integers(0, 60),
    junk=st.binary(min_size=0, max_size=4000),
)
def test_uart_parser_fuzz(seed: int, flips: int, cuts: int, junk: bytes) -> None:
    """~100 kB of frames a case with bit flips, deleted runs and junk spliced in: never a crash,
    never a sample that was not sent, and every frame lost is accounted for by a count."""
    rng = np.random.default_rng(seed)
    sent = _batch(2500, seed)
    data = bytearray(encode_imu(sent))
    for _ in range(flips):
        data[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
    for _ in range(cuts):
        a = int(rng.integers(0, len(data)))
        del data[a : a + int(rng.integers(1, 80))]
    pos = int(rng.integers(0, len(data)))
    data[pos:pos] = junk
    p = FrameParser()
    got = []
    i = 0
    while i < len(data):
        step = int(rng.integers(1, 9000))
        got.append(p.feed(bytes(data[i : i + step]))[0])
        i += step
    out = SampleBatch.concat(got)
    # Never a sample that was not sent — up to the ICD's CRC-16: a spliced frame (the head of one,
    # the tail of another after a deleted run) passes its check with probability 2^-16. Such a
    # splice is the only way in: it must carry a valid CRC, and there is at most one per case here.
    extra = _rows(out) - _rows(sent)
    assert len(extra) <= (1 if cuts or junk else 0), extra
    lost = len(sent) - len(out)
    s = p.stats
    # every frame lost shows up as a bad frame, a resync, garbage bytes, or lies inside a deleted run
    assert lost <= s.bad_crc + s.bad_header + s.resyncs + s.garbage_bytes // IMU_FRAME + 2 * cuts + 1
    if flips == 0 and cuts == 0 and not junk:
        assert lost == 0 and s.bad_crc == 0 and s.resyncs == 0


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), drop=st.floats(0, 0.3), junk=st.integers(0, 200))
def test_pdo_assembler_fuzz(seed: int, drop: float, junk: int) -> None:
    rng = np.random.default_rng(seed)
    sent = _batch(2000, seed)
    layout = [
        PdoLayout.from_mapping(0x1A0, [0x20100120, 0x20100220], 0x2010),
        PdoLayout.from_mapping(0x2A0, [0x20100320, 0x20100420], 0x2010),
        PdoLayout.from_mapping(0x3A0, [0x20100520, 0x20100620], 0x2010),
        PdoLayout.from_mapping(0x4A0, [0x20100710, 0x20100810, 0x20100920], 0x2010),
    ]
    frames = []
    for k in range(len(sent)):
        frames += [
            (0x1A0, struct.pack("<ii", *sent.dv[k, :2])),
            (0x2A0, struct.pack("<ii", sent.dv[k, 2], sent.dth[k, 0])),
            (0x3A0, struct.pack("<ii", *sent.dth[k, 1:])),
            (0x4A0, struct.pack("<HHI", sent.seq[k], sent.status[k], sent.time_us[k])),
        ]
    keep = rng.random(len(frames)) >= drop
    frames = [f for f, k in zip(frames, keep, strict=True) if k]
    # The ICD's one ambiguity: TPDO1-3 carry no sequence number, so when sample s-1's closing TPDO4
    # is lost and s loses the data PDOs that s-1 delivered, s closes over s-1's data. No receiver
    # can tell; every other delivered sample must be exactly one that was sent.
    closing_lost = {int(sent.seq[k]) for k in range(len(sent)) if not keep[4 * k + 3]}
    ambiguous = {(s + 1) % 65536 for s in closing_lost}
    ids = [0x1A0, 0x2A0, 0x3A0, 0x4A0]
    bad = 0
    for _ in range(junk):  # frames of other nodes, and the block's own COB-IDs cut short
        own = rng.random() < 0.5
        cid = int(rng.choice(ids)) if own else int(rng.integers(0, 0x800))
        if not own and cid in ids:
            continue
        n = int(rng.integers(0, 8)) if own else 8
        bad += own
        frames.insert(int(rng.integers(0, len(frames) + 1)), (cid, bytes(rng.integers(0, 256, n).astype(np.uint8))))
    asm = PdoAssembler(layout)
    payload = np.zeros((len(frames), 8), np.uint8)
    for k, (_, data) in enumerate(frames):
        payload[k, : len(data)] = np.frombuffer(data, np.uint8)
    got = asm.feed_frames(np.array([c for c, _ in frames]), payload, np.array([len(d) for _, d in frames]))
    rows = [
        (*map(int, got.dv[k]), *map(int, got.dth[k]), int(got.seq[k]), int(got.status[k]), int(got.time_us[k]))
        for k in range(len(got))
    ]
    sent_rows = {
        (
            int(sent.dv[k, 0]),
            int(sent.dv[k, 1]),
            int(sent.dv[k, 2]),
            int(sent.dth[k, 0]),
            int(sent.dth[k, 1]),
            int(sent.dth[k, 2]),
            int(sent.seq[k]),
            int(sent.status[k]),
            int(sent.time_us[k]),
        )
        for k in range(len(sent))
    }
    assert {r for r in rows if r[6] not in ambiguous} <= sent_rows  # never a sample that was not sent
    assert asm.bad_length == bad  # every short frame counted
    if drop == 0 and junk == 0:
        assert len(rows) == len(sent) - 1 and asm.incomplete == 0  # the last waits for the next close


@pytest.mark.slow
def test_a_bump_during_the_alignment_realigns(tmp_path: Path) -> None:
    from sinsbench.core.attitude import parse_axis
    from sinsbench.sim.physics import Bump

    sc = load_scenario("quiet").spec
    # the UART block runs ahead of the session by up to the reader's queue (10 s): a bump at 47 s
    # of device time lands in the alignment of a session that waits 20 s for the spin motor and
    # settles for 20 s (two windows of the stillness check)
    spec = replace(sc, bumps=(Bump(47.0, parse_axis("+Y"), 3.0, 0.2, 0.05 * np.pi / 180, parse_axis("+Z")),))
    result, _, _, (_, apply) = run(
        "uart-pty", tmp_path, spec=spec, setup=lambda b: setattr(b.faults, "spin_up_s", 20.0)
    )
    assert result["status"] == "written", result["message"]
    assert result["motion_events"] >= 1 and len(result["windows"]["align"]) == 1 and apply == 1
    first_align = result["windows"]["align"][0]["first"][1] * 1e-6
    assert first_align > 47.2  # the alignment that counted began after the knock


def _site(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "site.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("latitude_deg = 95.0\n", "latitude_deg"),
        ("height_m = 10.0\n", "latitude_deg' is missing"),
        ('latitude_deg = "north"\n', "must be a number"),
        ("latitude_deg = 10.0\nazimuth_deg = 500.0\n", "azimuth_deg"),
        ('latitude_deg = 10.0\nreference_axis = "+Q"\n', "not a body axis"),
        ("latitude_deg = 10.0\nlongitude_deg = 5.0\n", "unknown key 'longitude_deg'"),
        ("latitude_deg = 10.0\ngravity_m_s2 = 12.0\n", "gravity_m_s2"),
        ("latitude_deg = [\n", "not valid TOML"),
    ],
)
def test_a_malformed_site_file_is_refused_by_name(tmp_path: Path, capsys, text: str, key: str) -> None:
    site = _site(tmp_path, text)
    rc = main(["countdown", "--link", "uart", "--port", "socket://127.0.0.1:9", "--site", str(site)])
    err = capsys.readouterr().err
    assert rc == 3 and key in err and str(site) in err and "Traceback" not in err


def test_unknown_interfaces_ports_and_not_a_block(tmp_path: Path, capsys) -> None:
    import socket
    import threading

    site = ["--lat", "10", "--alt", "0"]
    assert main(["countdown", "--link", "canopen", "--interface", "nosuchbus", "--channel", "x", *site]) == 4
    assert "cannot open CAN interface 'nosuchbus'" in capsys.readouterr().err
    assert main(["countdown", "--link", "canopen", "-i", "socketcan", "-c", "nosuchcan9", *site]) == 4
    assert "cannot open CAN interface 'socketcan' channel 'nosuchcan9'" in capsys.readouterr().err
    assert main(["countdown", "--link", "uart", "--port", "/dev/does-not-exist", *site]) == 4
    assert "cannot open UART '/dev/does-not-exist'" in capsys.readouterr().err
    # a port that is not a block: something on loopback that answers with noise
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    stop = threading.Event()

    def noise():
        conn, _ = srv.accept()
        while not stop.is_set():
            try:
                conn.sendall(os.urandom(512))
            except OSError:
                return
            time.sleep(0.01)

    threading.Thread(target=noise, daemon=True).start()
    try:
        rc = main(
            [
                "countdown",
                "--link",
                "uart",
                "--port",
                f"socket://127.0.0.1:{srv.getsockname()[1]}",
                "--lat",
                "35",
                "--alt",
                "0",
                "--azimuth",
                "10",
                "--yes",
                "--json",
                "--record",
                str(tmp_path / "r"),
            ]
        )
    finally:
        stop.set()
        srv.close()
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == 4 and json.loads(out[-1])["status"] == "link-error" and "no reply" in json.loads(out[-1])["message"]


@pytest.mark.slow
@pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")  # no Notifier traceback
def test_a_can_bus_off_mid_countdown_is_a_link_error_and_writes_nothing(tmp_path: Path) -> None:
    """The host's CAN controller goes bus-off (here: its bus is shut down under it)."""
    box = {}

    def wrap(link):
        box["link"] = link
        return link

    def hook(ev):
        if ev.get("event") == "phase" and ev.get("phase") == "stage 1":
            box["link"].network.bus.shutdown()

    result, _, _, held = run("can-virtual", tmp_path, wrap=wrap, on_event=hook, short_settle=True)
    assert result["status"] == "link-error" and result["written"] is None
    assert held == (ZERO, 0)
