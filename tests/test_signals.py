"""SIGTERM, SIGHUP and a second Ctrl-C end a session like the first Ctrl-C: nothing
half-done, the record completed with its outcome and result.json, exit codes 143 / 129 / 130.
Real processes (``sinsbench demo`` against the virtual block) get real signals at several phases;
each test waits for the phase's event line, never for a time."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import pytest

from sinsbench.commands.session import SessionSignals
from sinsbench.files.device_profile import load_profile
from sinsbench.session.records import RecordWriter
from sinsbench.session.runner import Session
from sinsbench.sim.scenarios import load_scenario

from .conftest import generous_profile, open_link
from .test_session import SHORT, ZERO

# In real time (--realtime) each phase lasts seconds, so a signal sent when its line is read lands
# in it; the shortest countdown the batch estimator accepts (2 s + 3 × 4 s of still data ≥ 10 s)
# leaves 8 s or more between any phase signalled here and the write.
SHORT_ARGS = ["--align-seconds", "2", "--stage-seconds", "4", "--mark-seconds", "1", "--settle-seconds", "2"]
TIMEOUT_S = 120.0  # a process told to end that has not after this long is stuck (a loaded two-core machine)


def _lines(stream) -> queue.Queue:
    q: queue.Queue = queue.Queue()

    def pump() -> None:
        for line in iter(stream.readline, ""):
            q.put(line)
        q.put(None)

    threading.Thread(target=pump, daemon=True).start()
    return q


def _wait_for(q: queue.Queue, phase: str, seen: list[dict]) -> None:
    """Read the session's JSON lines until its ``phase`` event (the process's end fails it)."""
    while (line := q.get()) is not None:
        ev = json.loads(line)
        seen.append(ev)
        if ev.get("event") == "phase" and ev.get("phase") == phase:
            return
    raise AssertionError(f"the session ended before phase {phase!r}: {seen[-3:]}")


def _demo(rec: Path, *extra: str, **kw) -> subprocess.Popen:
    # the short settle (conftest.SHORT_SETTLE): ~5 s of still data, not 20 s (in real time, 15 s less per
    # test); the signals land in the phases they did, the write as far after them as before
    profile = generous_profile(rec.parent, short_settle=True)
    cmd = [sys.executable, "-m", "sinsbench.cli", "demo", "--record", str(rec), "--profile", profile, *SHORT_ARGS]
    cmd += ["--history", "off", *extra]  # the record is the point: no fleet history (~0.7 s of imports)
    return subprocess.Popen(cmd, text=True, **kw)


def _check_record(rec: Path, signame: str) -> dict:
    result = json.loads((rec / "result.json").read_text())
    assert result["status"] == "aborted", result["message"]
    assert result["signal"] == signame  # result.json says what ended the session, as the docs promise
    assert "nothing was written" in result["message"] and result["written"] is None
    events = [json.loads(x) for x in (rec / "events.jsonl").read_text().splitlines()]
    assert any(e["event"] == "result" and e["status"] == "aborted" for e in events)
    if signame != "SIGINT":
        assert f"ended by {signame}" in result["message"]
    else:
        assert "Ctrl-C" in result["message"]
    return {"result": result, "events": events}


@pytest.mark.slow
@pytest.mark.parametrize(
    ("signals", "phase", "code"),
    [
        ((signal.SIGTERM,), "align", 143),
        ((signal.SIGHUP,), "stage 1", 129),
        ((signal.SIGTERM,), "stage 2", 143),
        # a second Ctrl-C at once (two different signals at once are handled in signal-number
        # order, so that ordering is tested in-process, below)
        ((signal.SIGINT, signal.SIGINT), "settle", 130),
    ],
)
def test_a_signal_ends_the_session_like_ctrl_c(signals, phase: str, code: int, tmp_path: Path) -> None:
    rec = tmp_path / "rec"
    proc = _demo(rec, "--yes", "--json", "--realtime", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    seen: list[dict] = []
    try:
        _wait_for(_lines(proc.stdout), phase, seen)
        for sig in signals:
            os.kill(proc.pid, sig)
        rc = proc.wait(TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert rc == code, proc.stderr.read()
    first = signal.Signals(signals[0]).name
    got = _check_record(rec, first)
    ignored = [e["signal"] for e in got["events"] if e["event"] == "signal"]
    later = [signal.Signals(s).name for s in signals[1:]]
    if later == [first]:  # the same signal twice at once may reach the process as one (POSIX)
        assert ignored in ([], later)
    else:
        assert ignored == later


@pytest.mark.slow
def test_sigterm_while_the_confirmation_waits_on_a_terminal(tmp_path: Path) -> None:
    """The console session on a real pseudo-terminal, SIGTERM while its prompt waits."""
    rec = tmp_path / "rec"
    master, slave = os.openpty()
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "130", "LINES": "60"}
    # 6 s + 14 s: the sway-carrying batch fit levels with the gyros' attitude, not "the block does
    # not move", so in 10 s its horizontal gyro sigma is 1.3 °/h, past the 1 °/h trusted (NO-GO)
    one = ["--stages", "1", "--align-seconds", "6", "--stage-seconds", "14"]
    proc = _demo(rec, *one, stdin=slave, stdout=slave, stderr=slave, env=env, close_fds=True)
    os.close(slave)
    screen = bytearray()
    seen = threading.Condition()
    closed = threading.Event()

    def drain() -> None:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:
                data = b""
            with seen:
                screen.extend(data)
                if not data:
                    closed.set()
                seen.notify_all()
            if not data:
                return

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        with seen:  # the prompt on the terminal, or the terminal closed (the session ended)
            seen.wait_for(lambda: b"[y/N]" in screen or closed.is_set())
        assert not closed.is_set(), f"no confirmation: {bytes(screen[-2000:])!r}"
        os.kill(proc.pid, signal.SIGTERM)
        rc = proc.wait(TIMEOUT_S)
        reader.join()  # the terminal's last output, read to its end
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
    assert rc == 143
    got = _check_record(rec, "SIGTERM")
    assert "the block applies no pre-launch corrections" in got["result"]["message"]
    assert b"[y/N]" in bytes(screen)


class SignalOnWrite:
    """The real link; the 3rd write to 0x2300 sends this process ``first`` (the write is cut
    short there), and the first write after it, during the put-back, ``second``."""

    def __init__(self, link, first: int, second: int) -> None:
        self._link, self._n, self._first, self._second = link, 0, first, second

    def __getattr__(self, name):
        return getattr(self._link, name)

    def write(self, index, sub, value):
        if index == 0x2300:
            self._n += 1
            if self._n == 3:
                os.kill(os.getpid(), self._first)  # the handler raises here, like a Ctrl-C
            elif self._n == 4:
                os.kill(os.getpid(), self._second)  # during the put-back: noted, not obeyed
        return self._link.write(index, sub, value)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("kind", "first", "second", "code"),
    [
        ("uart-pty", signal.SIGTERM, signal.SIGINT, 143),
        ("can-virtual", signal.SIGTERM, signal.SIGINT, 143),
        ("uart-pty", signal.SIGINT, signal.SIGINT, 130),  # a second Ctrl-C during the put-back
        ("can-virtual", signal.SIGHUP, signal.SIGTERM, 129),
    ],
)
def test_signals_in_the_middle_of_the_write_let_the_put_back_finish(
    kind: str, first: int, second: int, code: int, tmp_path: Path
) -> None:
    folder = tmp_path / "rec"
    with open_link(kind, start=False) as (block, _server, link):
        record = RecordWriter(folder)
        site = load_scenario("quiet").spec.site
        s = Session(SignalOnWrite(link, first, second), load_profile(), site, replace(SHORT, stages=1), record)
        sigs = SessionSignals(s)
        old = signal.getsignal(signal.SIGTERM)
        with sigs:
            result = s.run().to_dict()
        record.close()
        held = (list(block.prelaunch), block.apply)
    assert signal.getsignal(signal.SIGTERM) is old  # put back
    assert sigs.received == [first, second] and sigs.exit_code == code
    assert result["status"] == "aborted" and "interrupted while writing" in result["message"]
    assert "put back" in result["message"]
    assert result["written"]["block_holds_set"] == "old" and held == (ZERO, 0)
    assert json.loads((folder / "result.json").read_text())["status"] == "aborted"
