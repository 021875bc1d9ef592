"""The operator's commands: the port lock, ``status``, safe ``coeffs``, ``records``,
``ports``, ``--log-file``/``-v`` and the operator's name and notes in the record. Every block here
is the virtual SINS-R1 behind a real pseudo-terminal or a real python-can virtual bus."""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import pty
import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from sinsbench.cli import main
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.files.coefficient_file import coefficients_from_toml
from sinsbench.protocol.samples import STATUS_CORRECTIONS_APPLIED, STATUS_SPIN_MOTOR
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.scenarios import load_scenario

from .conftest import HANG_S, TEST_REPLY_TIMEOUT_S, generous_profile, short_settle_args

ROOT = Path(__file__).resolve().parent.parent
_channels = itertools.count()


@contextlib.contextmanager
def served(
    kind: str, speed: float | None = 1.0, setup=None, serial: int = 1
) -> Iterator[tuple[VirtualBlock, list[str]]]:
    """A virtual block served on a pty or a python-can virtual channel, with no host link open:
    (block, the CLI's link options, with the tests' generous profile: the block's replies share the
    loaded cores with the command)."""
    import shutil
    import tempfile

    from sinsbench.sim.can_server import CanBlockServer
    from sinsbench.sim.uart_server import UartBlockServer

    block = VirtualBlock(load_scenario("quiet").spec, 1, link="uart" if kind == "uart" else "can", serial=serial)
    if setup is not None:
        setup(block)
    if kind == "uart":
        server = UartBlockServer.pty(block, speed=speed)
        args = ["--link", "uart", "--port", server.url]
    else:
        channel = f"opcli-{os.getpid()}-{next(_channels)}"
        server = CanBlockServer(block, interface="virtual", channel=channel, speed=speed)
        args = ["--link", "canopen", "--interface", "virtual", "--channel", channel]
    folder = tempfile.mkdtemp(prefix="sinsbench-served-")
    args = ["--profile", generous_profile(folder), *args]  # the port or channel stays last
    server.start()
    try:
        yield block, args
    finally:
        server.stop()
        shutil.rmtree(folder, ignore_errors=True)


def cli(*args: str, stdin=subprocess.DEVNULL, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """``python -m sinsbench.cli ARGS`` as its own process."""
    return subprocess.run(
        [sys.executable, "-m", "sinsbench.cli", *args],
        capture_output=True,
        text=True,
        stdin=stdin,
        timeout=timeout,
        cwd=ROOT,
    )


# --- the port lock ---------------------------------------------------------------------------
def test_a_second_process_on_a_held_pty_is_told_the_port_is_busy_and_sends_nothing() -> None:
    from sinsbench.drivers.uart import UartLink

    with served("uart") as (block, args):
        link = UartLink(args[-1], reply_timeout=TEST_REPLY_TIMEOUT_S)  # the ICD's 50 ms failed a loaded run here
        link.open()
        try:
            assert link.read(0x1018, 4) == 1
            reads_before = block.read(0x2400, 4)
            p = cli("coeffs", "read", *args)  # a command main has too: there it stole bytes
            assert p.returncode == 4, p.stderr
            assert "port busy" in p.stderr and f"held by PID {os.getpid()}" in p.stderr, p.stderr
            assert "no reply" not in p.stderr
            # the session that holds the port lost nothing and still talks to the block
            assert link.stats.bad_frames == 0 and link.stats.garbage_bytes == 0
            assert link.read(0x2400, 4) == reads_before
        finally:
            link.close()
        p = cli("status", *args, "--json")  # released: the next process gets the port
        assert p.returncode == 0, p.stderr
        assert json.loads(p.stdout)["identity"]["serial"] == 1


def test_a_second_process_on_a_held_can_node_is_told_it_is_busy() -> None:
    from sinsbench.drivers.canopen_link import CanopenLink

    with served("can") as (_block, args):
        link = CanopenLink("virtual", args[-1], sdo_timeout=TEST_REPLY_TIMEOUT_S)
        link.open()
        try:
            assert link.read(0x1018, 4) == 1
            p = cli("coeffs", "read", *args)
            assert p.returncode == 4, p.stderr
            assert "port busy" in p.stderr and f"PID {os.getpid()}" in p.stderr and "node 0x20" in p.stderr
            # another node on the same channel is another block: not locked
            other = CanopenLink("virtual", args[-1], node_id=0x21)
            other.open()
            other.close()
        finally:
            link.close()


def test_two_opens_in_one_process_and_a_symlinked_device_share_the_lock(tmp_path: Path) -> None:
    from sinsbench.drivers.lock import PortBusyError
    from sinsbench.drivers.uart import UartLink

    with served("uart") as (_block, args):
        first = UartLink(args[-1])
        first.open()
        alias = tmp_path / "ttyBLOCK"
        alias.symlink_to(args[-1])
        try:
            for url in (args[-1], str(alias)):
                with pytest.raises(PortBusyError, match=f"PID {os.getpid()}"):
                    UartLink(url).open()
        finally:
            first.close()
        again = UartLink(str(alias), reply_timeout=TEST_REPLY_TIMEOUT_S)
        again.open()
        assert again.read(0x1008, 0) == "SINS-R1"
        again.close()


def test_a_device_another_program_opened_exclusively_is_busy() -> None:
    import serial

    from sinsbench.drivers.lock import PortBusyError
    from sinsbench.drivers.uart import UartLink

    with served("uart") as (_block, args):
        other = serial.Serial(args[-1], exclusive=True)  # e.g. a terminal program that asked for it
        try:
            with pytest.raises(PortBusyError, match="another program"):
                UartLink(args[-1]).open()
        finally:
            other.close()
        link = UartLink(args[-1])
        link.open()
        try:  # and ours is exclusive too: the other program now cannot have it
            with pytest.raises(serial.SerialException, match="exclusively lock"):
                serial.Serial(args[-1], exclusive=True)
        finally:
            link.close()


def test_a_killed_holder_leaves_no_stale_lock(tmp_path: Path) -> None:
    from sinsbench.drivers.lock import BlockLock, PortBusyError, lock_holder

    key = f"uart:/dev/opcli-test-{os.getpid()}-{time.monotonic_ns()}"
    code = (
        "import sys, time\nfrom sinsbench.drivers.lock import BlockLock\n"
        f"BlockLock({key!r}, 'test port').acquire()\nprint('locked', flush=True)\ntime.sleep(600)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "locked"
        assert lock_holder(key) == f"PID {proc.pid} (-c)"
        with pytest.raises(PortBusyError, match=f"PID {proc.pid}"):
            BlockLock(key, "test port").acquire()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert lock_holder(key) is None
    with BlockLock(key, "test port") as lock:
        assert lock.held


# --- status ----------------------------------------------------------------------------------
F_B = [0.0003, -0.0002, 0.0001]  # m/s²
G_B = [2e-6, -1e-6, 5e-7]  # rad/s


def _status_setup(block: VirtualBlock) -> None:
    for sub, v in enumerate(F_B + G_B, start=1):
        block.write(0x2300, sub, v)
    block.write(0x2300, 7, 1_790_000_000)
    block.write(0x2300, 8, 1)
    block.faults.temperature_c = 31.37
    block.faults.status_bits = STATUS_SPIN_MOTOR | (1 << 9)


@pytest.mark.parametrize("kind", ["uart", "can"])
def test_status_shows_what_the_block_is_and_holds(kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    with served(kind, setup=_status_setup) as (block, args):
        assert main(["status", *args, "--json"]) == 0
        s = json.loads(capsys.readouterr().out)
        assert s["identity"]["serial"] == block.serial and s["profile_matches"]
        assert s["temperature_c"] == pytest.approx(31.37)
        c = s["corrections"]
        assert c["applied"] and c["apply"] == 1 and c["stamp_utc"] == "2026-09-21T14:13:20Z"
        assert c["f_b_mg"] == pytest.approx([x / MG for x in F_B], rel=1e-6)
        assert c["g_b_deg_h"] == pytest.approx([x / DEG_PER_H for x in G_B], rel=1e-6)
        st = s["stored_set"]
        assert st["revision"] == block.read(0x2400, 2) == 1 and st["crc"] == block.read(0x2400, 3)
        assert st["ram_matches_stored"]
        if kind == "uart":  # streams from power-up: the status word is the stream's
            assert s["state"] == {"nmt": "OPERATIONAL", "streaming": True, "note": None}
            assert s["status_word"]["source"] == "stream"
            assert s["status_word"]["value"] == STATUS_SPIN_MOTOR | STATUS_CORRECTIONS_APPLIED | (1 << 9)
            assert s["status_word"]["bits"] == [
                "gyro spin motor not at speed",
                "pre-launch corrections applied",
                "reserved bit 9 (the ICD says it reads 0)",
            ]
        else:  # pre-operational after boot-up: the heartbeat says so, nothing streams
            assert s["state"]["nmt"] == "PRE-OPERATIONAL" and not s["state"]["streaming"]
            assert s["state"]["heartbeat_ms"] == 100
            assert s["status_word"]["source"].startswith("0x2010 sub 8")
        # RAM changed but not stored: status says RAM differs from the stored set
        block.accel[6] += 1e-4
        assert main(["status", *args]) == 0
        text = capsys.readouterr().out
        assert "RAM differs from the stored set" in text and "31.37 °C" in text
        assert "applied (sub 8 = 1)" in text and f"{F_B[0] / MG:+.4f} mg" in text
        assert f"{G_B[0] / DEG_PER_H:+.4f} °/h" in text


def test_status_on_a_streaming_can_block_reads_the_status_word_from_the_stream(
    capsys: pytest.CaptureFixture[str],
) -> None:
    import can

    with served("can", setup=_status_setup) as (_block, args):
        with can.Bus(interface="virtual", channel=args[-1]) as bus:
            bus.send(can.Message(arbitration_id=0, data=[0x01, 0x20], is_extended_id=False))  # NMT start
        assert main(["status", *args, "--json"]) == 0
        s = json.loads(capsys.readouterr().out)
        assert s["state"]["nmt"] == "OPERATIONAL" and s["state"]["streaming"]
        assert s["status_word"]["source"] == "stream"
        assert "gyro spin motor not at speed" in s["status_word"]["bits"]


# --- coeffs ----------------------------------------------------------------------------------
def test_backup_never_overwrites_and_records_the_serial(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with served("uart", serial=42) as (_block, args):
        path = tmp_path / "b.toml"
        assert main(["coeffs", "backup", str(path), *args]) == 0
        first = path.read_text()
        assert "\n[backup]" in first and "serial = 42\n" in first
        from sinsbench.commands.coeffs import file_serial

        assert file_serial(path, first)[0] == 42
        capsys.readouterr()
        assert main(["coeffs", "backup", str(path), *args]) == 3
        assert "never overwrites" in capsys.readouterr().err
        assert path.read_text() == first
        assert main(["coeffs", "backup", str(path), "--force", *args]) == 2  # not offered for a backup


def _edited(path: Path, out: Path, accel_bias_delta_mg: float, gyro_bias_delta_deg_h: float, serial: int) -> None:
    text = path.read_text()
    cs = coefficients_from_toml(text)
    new = cs.with_bias(
        accel_bias=cs.accel.bias + np.array([accel_bias_delta_mg * MG, 0, 0]),
        gyro_bias=cs.gyro.bias + np.array([0, gyro_bias_delta_deg_h * DEG_PER_H, 0]),
    )
    backup = text[text.index("\n[backup]") :].replace("serial = 1\n", f"serial = {serial}\n")
    out.write_text(new.to_toml() + backup)


def test_restore_diffs_asks_and_refuses_another_serial(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with served("uart") as (block, args):
        backup = tmp_path / "b.toml"
        assert main(["coeffs", "backup", str(backup), *args]) == 0
        new = tmp_path / "new.toml"
        _edited(backup, new, 0.5, 2.0, serial=1)
        capsys.readouterr()
        # no terminal, no --yes: the diff, then a refusal that names --yes; nothing stored
        assert main(["coeffs", "restore", str(new), *args]) == 6
        out = capsys.readouterr().out
        assert "changes 2 of 51 coefficients" in out and "--yes" in out
        assert "+0.5000 mg" in out and "+2.0000 °/h" in out
        assert out.count("0x2100") == 1 and out.count("0x2200") == 1  # only what changes
        assert block.read(0x2400, 2) == 1
        # a file from another serial: refused even with --yes, stored with --force
        other = tmp_path / "other.toml"
        _edited(backup, other, 0.5, 2.0, serial=9)
        assert main(["coeffs", "restore", str(other), "--yes", *args]) == 2
        err = capsys.readouterr().err
        assert "serial is 9" in err and "this block is serial 1" in err and "--force" in err
        assert block.read(0x2400, 2) == 1
        assert main(["coeffs", "restore", str(other), "--yes", "--force", *args]) == 0
        assert block.read(0x2400, 2) == 2
        stored = block.stored_coefficients()
        want = coefficients_from_toml(other.read_text()).as_float32()
        assert stored.accel_od() == want.accel_od() and stored.gyro_od() == want.gyro_od()
        # a file that names no block (a lab file): refused without --force
        lab = ROOT / "profiles" / "coefficients" / "sins-r1-lab.toml"
        assert main(["coeffs", "restore", str(lab), "--yes", *args]) == 2
        assert "names no block" in capsys.readouterr().err and block.read(0x2400, 2) == 2
        # a set from a session record of this block (no [backup] table, the record's meta.json names it)
        folder = tmp_path / "records" / "s1"
        folder.mkdir(parents=True)
        (folder / "meta.json").write_text(json.dumps({"identity": {"serial": 1}}))
        (folder / "coefficients-before.toml").write_text(coefficients_from_toml(backup.read_text()).to_toml())
        assert main(["coeffs", "restore", str(folder / "coefficients-before.toml"), "--yes", *args]) == 0
        assert block.read(0x2400, 2) == 3 and block.stored_coefficients().crc32() == block.read(0x2400, 3)
        assert main(["coeffs", "restore", str(other), "--yes", "--force", *args]) == 0
        assert block.read(0x2400, 2) == 4
        capsys.readouterr()
        # the same set again: nothing to store
        assert main(["coeffs", "restore", str(other), "--yes", "--force", *args]) == 0
        assert "nothing to store" in capsys.readouterr().out and block.read(0x2400, 2) == 4
        # RAM changed but not stored: the note says the diff is against RAM
        block.accel[0] = 1.01
        assert main(["coeffs", "restore", str(other), "--force", *args]) == 6  # no terminal: nothing stored
        assert "is not its stored set" in capsys.readouterr().out


def _run_on_a_terminal(argv: list[str], answer: bytes) -> tuple[int, str]:
    """Run the CLI with its stdin and stdout on a new pseudo-terminal, answer its question."""
    master, slave = pty.openpty()
    cmd = [sys.executable, "-m", "sinsbench.cli", *argv]
    proc = subprocess.Popen(cmd, stdin=slave, stdout=slave, stderr=slave, cwd=ROOT, close_fds=True)
    os.close(slave)
    seen = b""
    answered = False
    while True:  # until the child closes the terminal (or exits); silence for HANG_S is a hang
        r, _, _ = select.select([master], [], [], HANG_S)
        if not r:
            if proc.poll() is not None:
                break
            proc.kill()
            raise AssertionError(f"the CLI wrote nothing for {HANG_S:g} s: {seen.decode('utf-8', 'replace')!r}")
        try:
            chunk = os.read(master, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        seen += chunk
        if not answered and b"[y/N]" in seen:
            os.write(master, answer)
            answered = True
    rc = proc.wait(timeout=HANG_S)
    os.close(master)
    return rc, seen.decode("utf-8", "replace")


def test_restore_asks_y_n_on_a_terminal(tmp_path: Path) -> None:
    with served("uart") as (block, args):
        backup = tmp_path / "b.toml"
        assert main(["coeffs", "backup", str(backup), *args]) == 0
        new = tmp_path / "new.toml"
        _edited(backup, new, -0.25, 0.0, serial=1)
        rc, seen = _run_on_a_terminal(["coeffs", "restore", str(new), *args], b"n\n")
        assert rc == 6 and "Store this set in block serial 1? [y/N]" in seen and "nothing was written" in seen
        assert block.read(0x2400, 2) == 1
        rc, seen = _run_on_a_terminal(["coeffs", "restore", str(new), *args], b"y\n")
        assert rc == 0 and "stored and verified" in seen, seen
        assert block.read(0x2400, 2) == 2
        assert block.stored_coefficients().accel.bias[0] == pytest.approx(
            coefficients_from_toml(new.read_text()).accel.bias[0], rel=1e-6
        )


def test_coeffs_read_shows_0x2300_and_whether_it_is_applied(capsys: pytest.CaptureFixture[str]) -> None:
    with served("can", setup=_status_setup) as (_block, args):
        assert main(["coeffs", "read", *args]) == 0
        out = capsys.readouterr().out
        assert "pre-launch corrections 0x2300: applied (sub 8 = 1)" in out
        assert f"{F_B[0] / MG:+.4f} mg" in out and "RAM holds the stored set" in out
    with served("can") as (_block, args):
        assert main(["coeffs", "read", *args]) == 0
        assert "not applied (sub 8 = 0)" in capsys.readouterr().out


def test_coeffs_read_prints_float32_values_and_peoples_units(capsys: pytest.CaptureFixture[str]) -> None:
    import numpy as np

    from sinsbench.commands.coeffs import float32_text, people_text

    b = float(np.float32(-0.0008))  # what a REAL32 of -0.0008 m/s² reads back as, in a double
    assert repr(b) != "-0.0008" and float32_text(b) == "-0.0008"
    assert people_text("b X", b, MG, "mg") == f"{b / MG:+.4f} mg"
    assert people_text("S+ X", float(np.float32(1.0001234)), 1e-6, "ppm") == "+123.4 ppm from 1"
    assert people_text("bg Y", 2.0 * DEG_PER_H, DEG_PER_H, "°/h") == "+2.0000 °/h"
    with served("uart") as (block, args):
        assert main(["coeffs", "read", *args]) == 0
        out = capsys.readouterr().out
        lab = block.coefficients()
    assert "for people" in out and "from 1" in out
    for v in (*lab.accel_od()[6:9], *lab.gyro_od()[6:9]):  # the biases: as float32, and in mg / °/h
        assert float32_text(v) in out


# --- records, operator and notes ---------------------------------------------------------------
SHORT = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]


@pytest.mark.slow
def test_records_list_and_show_with_operator_and_notes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = tmp_path / "records"
    argv = ["demo", "--yes", "--json", "--record", str(rec / "s1"), "--operator", "A. Tester", "--notes", "pad 2 [dry]"]
    assert main([*argv, *SHORT, *short_settle_args(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    meta = json.loads((rec / "s1" / "meta.json").read_text())
    assert meta["operator"] == "A. Tester" and meta["notes"] == "pad 2 [dry]" and meta["started_utc"].endswith("Z")
    (rec / "s2").mkdir()
    (rec / "s2" / "meta.json").write_text('{"broken')  # a record cut short and damaged
    assert main(["records", "--dir", str(rec), "--json"]) == 0
    rows = {r["record"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(rows) == {"s1", "s2"}
    s1 = rows["s1"]
    assert s1["status"] == "written" and s1["serial"] == 1 and s1["operator"] == "A. Tester" and s1["virtual"]
    assert meta["virtual_block"] == {"scenario": "quiet", "seed": 1}
    assert s1["written"]["corrections"] == result["written"]["corrections"]
    assert s1["site"].startswith("35.6900°, 1190 m")
    assert rows["s2"]["status"] == "incomplete" and any("meta.json unreadable" in p for p in rows["s2"]["problems"])
    assert main(["records", "list", "--dir", str(rec)]) == 0
    text = capsys.readouterr().out
    assert "s1" in text and "written" in text and "incomplete" in text and "A. Tester" in text
    assert "virtual" in text
    assert main(["records", "show", "s1", "--dir", str(rec), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["notes"] == "pad 2 [dry]" and d["review"]["go"] and "capture.log" in d["files"]
    assert main(["records", "show", str(rec / "s1")]) == 0
    text = capsys.readouterr().out
    assert "pad 2 [dry]" in text and "f_b (mg)" in text and "a virtual block (scenario quiet, seed 1)" in text
    assert "observed axes" in text and "[True" not in text and "False" not in text  # no Python list
    from sinsbench.commands.records_cmd import _observable_text

    assert _observable_text(d["corrections"]["f_b"]["observable"]) == "X"  # the X-up block sees f_b X only
    assert _observable_text([True, True, True]) == "X Y Z" and _observable_text([False] * 3) == "none"
    assert main(["records", "show", "nope", "--dir", str(rec)]) == 3
    assert main(["records", "--dir", str(tmp_path / "none")]) == 3
    assert "no such folder" in capsys.readouterr().err


# --- ports -----------------------------------------------------------------------------------
def test_ports_lists_serial_ports_and_probes_only_local_can_interfaces(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import can
    from serial.tools import list_ports

    from sinsbench.commands.ports import NETWORK_CAN_INTERFACES, socketcan_available

    asked: list[object] = []
    real = can.detect_available_configs

    def spy(interfaces=None, **kw):  # the real detection, with what it was asked recorded
        asked.append(interfaces)
        return real(interfaces=interfaces, **kw)

    monkeypatch.setattr(can, "detect_available_configs", spy)
    assert main(["ports", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert [p["device"] for p in s["serial"]] == sorted(p.device for p in list_ports.comports())
    assert s["can"]["socketcan"] == socketcan_available()
    for interfaces in asked:
        assert interfaces is not None and not set(interfaces) & NETWORK_CAN_INTERFACES
    if s["can"]["socketcan"]:
        assert any("--channel vcan0" in line for line in s["simulator"]["canopen_vcan0"])
    else:
        assert s["simulator"]["canopen_vcan0"] is None and asked == []
    assert main(["ports"]) == 0
    out = capsys.readouterr().out
    assert "127.0.0.1" in out and ("vcan0" in out if s["can"]["socketcan"] else "no SocketCAN" in out)


# --- logging ---------------------------------------------------------------------------------
@pytest.mark.slow
def test_canopen_log_lines_go_to_the_log_file_or_verbose_never_raw_on_stderr(tmp_path: Path) -> None:
    silent = ["coeffs", "read", "--link", "canopen", "--interface", "virtual", "--channel", f"nobody-{os.getpid()}"]
    p = cli(*silent)
    assert p.returncode == 4 and "no reply" in p.stderr
    assert "Transfer aborted" not in p.stderr, p.stderr  # canopen's own lines are not on stderr
    log = tmp_path / "bench.log"
    p = cli("--log-file", str(log), *silent)
    assert p.returncode == 4 and "Transfer aborted" not in p.stderr
    text = log.read_text()
    assert "canopen" in text and "Transfer aborted by client with code 0x05040000" in text
    assert "sinsbench 0.1.0: " in text and "exit code 4" in text
    p = cli(*silent, "-v")  # after the subcommand works too
    assert p.returncode == 4 and "Transfer aborted by client" in p.stderr
    p = cli("--log-file", str(tmp_path / "no" / "such" / "dir.log"), "ports")
    assert p.returncode == 3 and "--log-file" in p.stderr and "Traceback" not in p.stderr


def test_the_lock_folder_and_files_are_open_to_every_user(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A session of another user on the same port must be able to see (and take) the lock: the
    folder is made like /tmp (1777) and the files 0666, whatever the umask."""
    import stat

    from sinsbench.drivers.lock import BlockLock, lock_dir

    monkeypatch.setenv("SINSBENCH_LOCK_DIR", str(tmp_path / "locks"))
    old = os.umask(0o022)
    try:
        with BlockLock("uart:/dev/ttyUSB-opcli", "UART /dev/ttyUSB-opcli") as lock:
            assert lock.path.parent == lock_dir() == tmp_path / "locks"
            assert stat.S_IMODE(lock.path.parent.stat().st_mode) == 0o1777
            assert stat.S_IMODE(lock.path.stat().st_mode) == 0o666
            assert lock.path.read_text().splitlines()[0] == str(os.getpid())
    finally:
        os.umask(old)
