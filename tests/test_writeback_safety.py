"""What the block applies is never a mixed set: the write-back and the fold interrupted at every
step (a power cut, a pulled cable, late replies, Ctrl-C, a killed host), on UART and CANopen,
with and without an earlier set applied; a block that lies on read-back; a restart mid-write.

After each case the block applies nothing (0x2300 sub 8 = 0) or one whole verified set, read
from the virtual block itself (the truth), and the outcome names it. A monitor on the block checks
the same after every single write it accepts, not only at the end.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.cli import main
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.protocol.od import STORE_SIGNATURE
from sinsbench.session.writeback import fold_corrections, wait_for_block, write_corrections
from sinsbench.sim.block import Bank, Faults, VirtualBlock
from sinsbench.sim.scenarios import load_scenario

from .conftest import NO_REPLY_DUE_S, generous_profile, open_link, set_reply_timeout, short_window_for_lost_replies
from .test_session import run

KINDS = ["uart-pty", "can-virtual"]
EARLIER = Corrections([2.0e-4, -1.0e-4, 3.0e-4], [3.0e-6, -2.0e-6, 1.0e-6])  # m/s², rad/s
EARLIER_STAMP = 1_780_000_100
NEW = Corrections([5.0e-4, 0.0, 0.0], [4.0e-6, -5.0e-6, 6.0e-6])
NEW_STAMP = 1_780_000_200
STEPS = range(1, 10)  # the write-back's writes: apply = 0, subs 1–7, apply = 1


def f32(x: float) -> float:
    return float(np.float32(x))


def values(c: Corrections, stamp: int, apply: int) -> list[float | int]:
    return [*(f32(v) for v in c.f_b), *(f32(v) for v in c.g_b), stamp, apply]


NEW_SET = values(NEW, NEW_STAMP, 1)
ZERO_SET = values(Corrections(), 0, 0)


def held(block: VirtualBlock) -> list[float | int]:
    """The block's 0x2300, straight from the block."""
    with block.lock:
        return [*block.prelaunch, block.stamp, block.apply]


def applies(block: VirtualBlock) -> list[float | int] | None:
    """What the block applies: None for nothing, else its whole 0x2300."""
    h = held(block)
    return None if h[7] == 0 else h


def preset(earlier: bool):
    return (lambda b: b.preset_corrections(EARLIER, EARLIER_STAMP, 1)) if earlier else None


def watch(block: VirtualBlock, allowed: list[list[float | int]], seen: list) -> None:
    """After every write the block accepts, record what it applies if that is not allowed."""

    def check(b: VirtualBlock) -> None:
        now = applies(b)
        if now is not None and now not in allowed:
            seen.append(now)
        b.faults.after_write.append((1, check))

    block.faults.after_write.append((1, check))


class Host:
    """The real link with a host-side fault: Ctrl-C right after the k-th 0x2300 write returns, or
    the cable put back (the block lit and prompt again) once a request has failed.

    ``silent_from``: the 0x2300 write on whose acceptance the block goes silent (a pulled cable,
    :func:`arm`). No reply is due from that write on until the cable is put back, so the link waits
    :data:`NO_REPLY_DUE_S` instead of its generous window there (on UART, five windows of 2 s were
    waited out per case); every reply that is due is still waited for with the generous window."""

    def __init__(
        self,
        link,
        block: VirtualBlock,
        ctrl_c_after: int | None = None,
        heal: bool = False,
        silent_from: int | None = None,
    ) -> None:
        self._link, self._block, self._ctrl_c, self._heal, self._n = link, block, ctrl_c_after, heal, 0
        self._silent_from, self._window = silent_from, link.reply_window_s

    def __getattr__(self, name):
        return getattr(self._link, name)

    def _call(self, fn, *args):
        try:
            return fn(*args)
        except Exception:
            if self._heal:
                self._heal = False
                self._block.faults.silent = False
                self._block.faults.reply_delay_s = 0.0
                set_reply_timeout(self._link, self._window)  # replies are due again
            raise

    def read(self, index, sub=0):
        return self._call(self._link.read, index, sub)

    def read_corrections(self):
        return self._call(self._link.read_corrections)

    def write(self, index, sub, value):
        if index == 0x2300 and self._n + 1 == self._silent_from:
            # its reply, and all until the heal, never come; once only: this write fails, so the
            # count stays, and the put-back's first write (a reply due) used to get 50 ms too
            self._silent_from = None
            set_reply_timeout(self._link, NO_REPLY_DUE_S)
        self._call(self._link.write, index, sub, value)
        if index == 0x2300:
            self._n += 1
            if self._n == self._ctrl_c:
                raise KeyboardInterrupt


def arm(block: VirtualBlock, link, fault: str, k: int) -> None:
    """The block-side half of a fault, after the k-th write from now."""
    if fault == "cut":
        block.faults.reboot_s = 0.3
        block.faults.power_cut_after_writes = k
    elif fault in ("pull", "pull-forever"):
        block.faults.after_write.append((k, lambda b: setattr(b.faults, "silent", True)))
    elif fault == "late":  # never within the window of a try sent while replies are late (NO_REPLY_DUE_S)
        late = 3 * NO_REPLY_DUE_S
        block.faults.after_write.append((k, lambda b: setattr(b.faults, "reply_delay_s", late)))


@pytest.fixture(scope="module", params=KINDS)
def bench(request):
    """One block and link per kind for the matrix (opening them costs more than a case); each
    case starts from :func:`fresh`."""
    # One resend (the links' defaults are 3 and 2). Every reply that is due is waited for with the
    # generous test window on both links (the CAN bench waited 150 ms, a margin a loaded machine
    # can miss); a try whose reply the block will not send (cut, pulled, late, lost) waits 50 ms.
    with open_link(request.param, start=False, speed=1.0, retries=1) as (block, _server, link):
        short_window_for_lost_replies(link, block)
        yield block, link


def fresh(bench, earlier: bool) -> tuple[VirtualBlock, object, list[float | int], int]:
    """The block lit, not streaming, no faults, 0x2300 zero or an earlier set applied; (block,
    link, 0x2300 as read through the link, power-on count)."""
    block, link = bench
    block.faults = Faults()
    assert wait_for_block(link, 20.0) is not None
    link.stop_stream()  # a UART block streams from power-up; the write-back does not need it
    if earlier:
        block.preset_corrections(EARLIER, EARLIER_STAMP, 1)
    else:
        block.preset_corrections(Corrections(), 0, 0)
    return block, link, link.read_corrections(), int(link.read(0x2400, 4))


MATRIX = [(f, k) for f in ("cut", "pull", "ctrl-c") for k in STEPS]
# Every fault at every step on both links. (A power cut on UART cost the whole 2 s reply window of
# the write it cuts, so it ran at five steps plus one hypothesis picked; the cut try now waits
# 50 ms and the reboot, short_window_for_lost_replies, and the UART runs all nine.)


def _matrix():
    for kind in KINDS:
        for fault, k in MATRIX:
            yield pytest.param(kind, fault, k, id=f"{kind}-{fault}-{k}")


# replies late from write k on, and a cable that never comes back: on CANopen (the cheaper link),
# at the steps where what the host can know differs (before, at and after apply = 0; apply = 1)
CAN_ONLY = [("late", k) for k in (5, 9)] + [("pull-forever", k) for k in (1, 2, 9)]


@pytest.mark.slow
@pytest.mark.parametrize("earlier", [False, True], ids=["first-session", "earlier-set-applied"])
@pytest.mark.parametrize(("bench", "fault", "k"), list(_matrix()), indirect=["bench"])
def test_an_interrupted_write_back_leaves_nothing_or_one_whole_set(bench, fault: str, k: int, earlier: bool) -> None:
    interrupted_write_back(bench, fault, k, earlier)


@pytest.mark.parametrize("bench", ["can-virtual"], indirect=True)
@pytest.mark.parametrize("earlier", [False, True], ids=["first-session", "earlier-set-applied"])
@pytest.mark.parametrize(("fault", "k"), CAN_ONLY)
def test_late_replies_and_a_cable_never_put_back(bench, fault: str, k: int, earlier: bool) -> None:
    interrupted_write_back(bench, fault, k, earlier)


def interrupted_write_back(bench, fault: str, k: int, earlier: bool) -> None:
    """One case: the fault after the k-th write-back write; then what the block applies (the
    truth) is nothing or one whole set, and the outcome names it."""
    block, link, previous, power_on = fresh(bench, earlier)
    old_set = values(*previous)
    seen: list = []
    watch(block, [NEW_SET, old_set], seen)
    arm(block, link, fault, k)
    window = link.reply_window_s
    host = Host(
        link,
        block,
        ctrl_c_after=k if fault == "ctrl-c" else None,
        heal=fault in ("pull", "late"),
        silent_from=k if fault in ("pull", "pull-forever") else None,
    )
    wait_s = 0.5 if fault == "pull-forever" else 5.0  # the block never comes back: do not wait long for it
    try:
        out = write_corrections(host, NEW, NEW_STAMP, previous, power_on, wait_s)
    finally:
        set_reply_timeout(link, window)  # the next case starts with the bench's window, whatever happened
    block.faults.silent = False
    now = held(block)
    assert not seen, f"the block applied a mixed set between two writes: {seen}"
    assert applies(block) in (None, NEW_SET, old_set if earlier else None), now
    which = out.holds_set
    if fault == "cut":  # restarted: nothing from before it is written, its own zeroed 0x2300 stays
        assert block.power_on_counter == power_on + 1
        assert now == ZERO_SET, now
        assert which == ("none" if earlier else "old") and not out.ok and not out.unverified, out.message
        assert "restarted" in out.message
    elif fault in ("pull", "late"):  # the link came back: the host knows, and it is one whole set
        assert block.power_on_counter == power_on
        assert which == ("new" if k == 9 else "old"), out.message
        assert now == (NEW_SET if which == "new" else old_set)
        assert out.ok == (which == "new") and out.rolled_back == (which == "old") and not out.unverified
    elif fault == "pull-forever":  # never answers again: what the writes sent allow, no more
        assert out.unverified and not out.ok
        if (k == 1 and earlier) or k == 9:
            assert which == "unknown" and "block state unknown" in out.message
            assert "nothing" in out.message and ("the new set" in out.message) == (k == 9)
        else:
            assert which == "none" and "block applies nothing" in out.message
            assert now[7] == 0
    else:  # Ctrl-C: the previous set put back, whole and verified
        assert out.interrupted and which == "old" and now == old_set, out.message


@pytest.mark.parametrize("earlier", [False, True], ids=["first-session", "earlier-set-applied"])
@pytest.mark.parametrize("kind", KINDS)
def test_a_block_that_lies_on_read_back_is_left_applying_nothing(kind: str, earlier: bool) -> None:
    """Sub 4 stores a different value every time: neither the new set nor the old one can be
    verified; the block is left with apply = 0 (read back) and the outcome is unverified."""
    with open_link(kind, start=False, speed=1.0, setup=preset(earlier)) as (block, _server, link):
        link.stop_stream()
        previous = link.read_corrections()
        seen: list = []
        watch(block, [NEW_SET, values(*previous)], seen)
        block.faults.lie_on = {(0x2300, 4)}
        out = write_corrections(link, NEW, NEW_STAMP, previous, int(link.read(0x2400, 4)))
    assert not seen
    assert out.unverified and not out.ok and not out.rolled_back
    assert out.holds_set == "none" and "block applies nothing" in out.message
    assert block.apply == 0 and out.holds["apply"] == 0


@pytest.mark.slow
def test_the_lying_block_ends_a_session_unverified_with_exit_9(tmp_path: Path, capsys) -> None:
    from sinsbench.sim.uart_server import UartBlockServer

    block = VirtualBlock(load_scenario("quiet").spec, 3, link="uart")
    block.preset_corrections(EARLIER, EARLIER_STAMP, 1)
    block.faults.lie_on = {(0x2300, 4)}
    short = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]
    with UartBlockServer.tcp(block, speed=None) as server:
        rc = main(
            [
                "countdown",
                *("--link", "uart", "--port", server.url, "--site", "example-range"),
                *("--yes", "--json", "--record", str(tmp_path / "r"), *short),
                *("--profile", generous_profile(tmp_path, short_settle=True)),
            ]
        )
    final = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 9 and final["status"] == "unverified", final["message"]
    assert final["written"]["block_holds_set"] == "none" and final["written"]["unverified"]
    assert "block applies nothing" in final["message"] and block.apply == 0
    assert json.loads((tmp_path / "r" / "result.json").read_text())["status"] == "unverified"


@pytest.mark.slow
@pytest.mark.parametrize("after", [5])
def test_a_session_on_canopen_cut_mid_write_leaves_the_blocks_own_zeroed_set(after: int, tmp_path: Path) -> None:
    """End to end on CANopen, an earlier set applied: the cut zeroes 0x2300; the session writes
    nothing estimated before it, and the record says the block applies nothing."""
    box: dict = {}

    def hook(ev):
        if ev.get("event") == "phase" and ev.get("phase") == "write":
            box["block"].faults.reboot_s = 0.3
            box["block"].faults.power_cut_after_writes = after

    def short_for_the_cut(link):  # the cut write's reply dies: its try waits 50 ms, not the 2 s window
        short_window_for_lost_replies(link, box["block"])
        return link

    result, block, folder, (prelaunch, apply) = run(
        "can-virtual",
        tmp_path,
        on_event=hook,
        prepare=lambda b: box.__setitem__("block", b),
        setup=preset(True),
        wrap=short_for_the_cut,
        short_settle=True,  # the cut is in the write: ~5 s of settle, not 20 s
    )
    assert block.power_on_counter == 2
    assert result["status"] == "link-error" and "restarted" in result["message"], result["message"]
    assert prelaunch == [0.0] * 6 and apply == 0 and block.stamp == 0  # nothing from before the restart
    assert result["written"]["block_holds_set"] == "none" and not result["written"]["verified"]
    assert json.loads((folder / "result.json").read_text())["written"]["block_holds_set"] == "none"


@pytest.mark.slow
@pytest.mark.parametrize("k", [5, 9])
def test_the_host_killed_mid_write_leaves_nothing_or_a_whole_set(k: int, tmp_path: Path) -> None:
    """The session runs in its own process against a block on loopback TCP (an earlier set
    applied); the block kills the host with SIGKILL right after accepting the k-th write-back
    write, before replying. Nothing can clean up: what the block applies is what the order left."""
    from sinsbench.sim.uart_server import UartBlockServer

    block = VirtualBlock(load_scenario("quiet").spec, 4, link="uart")
    block.preset_corrections(EARLIER, EARLIER_STAMP, 1)
    old_set = held(block)
    box: dict = {}

    def kill(_b):
        os.kill(box["pid"], signal.SIGKILL)

    # the session's first write is the stream start (0x2001); the write-back's come next
    block.faults.after_write.append((1, lambda b: b.faults.after_write.append((k, kill))))
    short = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]
    with UartBlockServer.tcp(block, speed=None) as server:
        cmd = [sys.executable, "-m", "sinsbench.cli", "countdown", "--link", "uart", "--port", server.url]
        cmd += ["--site", "example-range", "--yes", "--json", "--record", str(tmp_path / "r"), *short]
        cmd += ["--profile", generous_profile(tmp_path, short_settle=True)]  # replies share the loaded cores
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        box["pid"] = proc.pid
        rc = proc.wait(180)
    assert rc == -signal.SIGKILL
    now = applies(block)
    assert now is None or now == old_set or (now[7] == 1 and now[6] != EARLIER_STAMP), held(block)
    if k < 9:
        assert now is None  # apply = 0 went first: the values in between apply to nothing
    else:
        assert now is not None and now != old_set  # the last write: the whole new set, verified before it


# --- the fold ---------------------------------------------------------------------------------
def _folded(lab: CoefficientSet, c: Corrections) -> CoefficientSet:
    return CoefficientSet(
        replace(lab.accel, bias=lab.accel.bias + c.f_b), replace(lab.gyro, bias=lab.gyro.bias + c.g_b), lab.F
    ).as_float32()


FOLD_STEPS = [1, 2, 26, 52, 53, 54, 60]  # apply = 0, coefficient writes 1, 25, 51, the store, zeroing 0x2300


def fresh_fold(bench, earlier: bool):
    """As :func:`fresh`, and the block stores (and holds in RAM) the lab set again, revision 1."""
    block, link = bench
    block.faults = Faults()
    assert wait_for_block(link, 20.0) is not None
    with block.lock:
        lab = block.spec.lab
        block.banks = [Bank(lab.accel_od(), lab.gyro_od(), 1, lab.crc32()), Bank(lab.accel_od(), lab.gyro_od(), 0, 0)]
        block.active_bank = 0
        block.accel, block.gyro = lab.accel_od(), lab.gyro_od()
    return fresh(bench, earlier)


@pytest.mark.slow
@pytest.mark.parametrize("bench", ["can-virtual"], indirect=True)
@pytest.mark.parametrize("earlier", [False, True], ids=["first-session", "earlier-set-applied"])
@pytest.mark.parametrize("fault", ["cut", "pull", "ctrl-c"])
@pytest.mark.parametrize("after", FOLD_STEPS)
def test_an_interrupted_fold_never_applies_folded_biases_and_0x2300_together(
    bench, after: int, fault: str, earlier: bool, tmp_path: Path
) -> None:
    interrupted_fold(bench, after, fault, earlier, tmp_path)


@pytest.mark.parametrize("bench", ["uart-pty"], indirect=True)
@pytest.mark.parametrize("after", [1, 26, 53, 60])  # the UART costs 10 ms a request: the cuts, an earlier set
def test_the_same_on_uart(bench, after: int, tmp_path: Path) -> None:
    interrupted_fold(bench, after, "cut", True, tmp_path)


def interrupted_fold(bench, after: int, fault: str, earlier: bool, tmp_path: Path) -> None:
    """One case: the fault after the fold's ``after``-th write (1: apply = 0; 2–52: the
    coefficients; 53: the store; 54–60: zeroing 0x2300 subs 1–7)."""
    block, link, previous, power_on = fresh_fold(bench, earlier)
    old_set = values(*previous)
    lab = link.read_coefficients()
    folded = _folded(lab, NEW)
    bad: list = []

    def check(b: VirtualBlock) -> None:  # the folded biases in RAM while 0x2300 is applied: never
        if b.apply == 1 and b.coefficients().accel_od() != lab.as_float32().accel_od():
            bad.append(held(b))
        b.faults.after_write.append((1, check))

    block.faults.after_write.append((1, check))
    arm(block, link, fault, after)
    host = Host(link, block, heal=fault == "pull")
    if fault == "ctrl-c":  # Ctrl-C right after the write the step names (0x2300 or not)
        n = {"n": 0}
        inner = host.write

        def write(index, sub, value):
            inner(index, sub, value)
            n["n"] += 1
            if n["n"] == after:
                raise KeyboardInterrupt

        host.write = write
        host.store = lambda: write(0x1010, 1, STORE_SIGNATURE)
    out = fold_corrections(host, lab, NEW, tmp_path / "backup.toml", previous, power_on)
    now = held(block)
    assert not bad, bad
    stored, ram = block.stored_coefficients(), block.coefficients()
    assert ram.accel_od() == stored.accel_od() and ram.gyro_od() == stored.gyro_od()  # RAM is one stored set
    assert out.holds_set in ("new", "old", "none"), out.message
    assert not out.unverified, out.message
    if out.holds_set == "new":
        assert stored.accel_od() == folded.accel_od() and stored.gyro_od() == folded.gyro_od()
        assert now[7] == 0  # nothing applied twice
    else:
        assert stored.accel_od() == lab.as_float32().accel_od() and stored.gyro_od() == lab.as_float32().gyro_od()
        assert now == (old_set if out.holds_set == "old" else ZERO_SET) or (out.holds_set == "none" and now[7] == 0)
    if fault == "cut":
        assert block.power_on_counter == power_on + 1 and now == ZERO_SET  # nothing from before the restart
