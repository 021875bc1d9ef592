"""Link supervision and identity: the CANopen heartbeat counted and
acted on, identity by what the ICD fixes, exit 8 only for identity, and duplicated or reordered
samples told apart from a restart. Every test goes through the real links to the virtual block."""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import os
import threading
import time
from pathlib import Path

import pytest

from sinsbench.cli import main
from sinsbench.files.device_profile import load_profile

from .conftest import generous_profile, wait_until
from .test_faults_session import STAGE_2_S, at_device_time, run_hooked
from .test_session import SHORT, ZERO
from .test_session import run as _run

# These tests are about identity and the sample stream, not reply timing: their links wait the
# tests' generous TEST_REPLY_TIMEOUT_S (open_link's default; 250 ms here was missed once in a loaded
# run, a retry in test_reserved_status_bits_make_a_sample_unfit), their commands the generous profile.


def run(kind: str, tmp_path: Path, **kw):
    return _run(kind, tmp_path, **kw)

# --- finding 4: the heartbeat ---------------------------------------------------------------


@pytest.mark.slow
def test_a_heartbeat_stopped_mid_countdown_is_a_no_go(tmp_path: Path) -> None:
    stop = at_device_time(STAGE_2_S, lambda b: setattr(b.faults, "heartbeat_stopped", True))
    events: list[dict] = []
    result, _, _, held = run("can-virtual", tmp_path, setup=stop, on_event=events.append)
    assert result["status"] == "no-go", result["message"]
    assert result["link"]["heartbeat_lost"] >= 1
    assert result["written"] is None and held == (ZERO, 0)
    assert result["link"]["lost"] == 0  # the PDOs went on: it is the heartbeat alone
    assert any(e["event"] == "heartbeat-lost" for e in events)  # told when it happened, not only at the end


@pytest.mark.slow
def test_a_healthy_session_loses_no_heartbeat(tmp_path: Path) -> None:
    result, _, _, (_, apply) = run("can-virtual", tmp_path, short_settle=True)
    assert result["status"] == "written" and apply == 1
    assert result["link"]["heartbeat_lost"] == 0


@pytest.mark.slow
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


# --- finding 8: identity by what the ICD fixes --------------------------------------------

OTHER_MAKE = (0x4F544852, 0x00000777)  # a vendor id and product code that are not the project's


def another_make(block) -> None:
    block.vendor_id, block.product_code = OTHER_MAKE


@contextlib.contextmanager
def cli_link(kind: str, setup=None):
    """A virtual block served for the command line: (block, the link options)."""
    from sinsbench.sim.block import VirtualBlock
    from sinsbench.sim.can_server import CanBlockServer
    from sinsbench.sim.scenarios import load_scenario
    from sinsbench.sim.uart_server import UartBlockServer

    block = VirtualBlock(load_scenario("quiet").spec, 3, link="uart" if kind.startswith("uart") else "can")
    if setup is not None:
        setup(block)
    if kind.startswith("uart"):
        with UartBlockServer.tcp(block, speed=None) as server:
            yield block, ["--link", "uart", "--port", server.url]
    else:
        channel = f"identity-{os.getpid()}-{next(_channels)}"
        with CanBlockServer(block, interface="virtual", channel=channel, speed=None):
            yield block, ["--link", "canopen", "--interface", "virtual", "--channel", channel]


_channels = itertools.count()
SHORT_CLI = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]


def countdown(opts: list[str], tmp_path: Path, capsys, profile: Path) -> tuple[int, dict]:
    args = ["--site", "example-range", "--yes", "--json", "--record", str(tmp_path / "r"), *SHORT_CLI]
    rc = main(["countdown", *opts, *args, "--profile", str(profile)])
    return rc, json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def profile_copy(tmp_path: Path, pin_vendor: bool = False) -> Path:
    """The tests' generous copy of the shipped profile (:func:`generous_profile`: 2 s UART and SDO
    reply windows, a loaded test host keeps them; the shipped 50 ms / 300 ms are a real block's),
    with the project's own vendor id pinned when asked."""
    text = Path(generous_profile(tmp_path)).read_text()
    assert "# vendor_id = 0x00000000" in text and "reply_timeout_ms = 2000" in text  # the shipped profile pins no maker
    if pin_vendor:
        text = text.replace("# vendor_id = 0x00000000", "vendor_id = 0x53494E53")
    out = tmp_path / ("pinned.toml" if pin_vendor else "profile.toml")
    out.write_text(text)
    return out


def test_the_shipped_profile_pins_no_maker() -> None:
    prof = load_profile()
    assert prof.vendor_id is None and prof.product_code is None
    assert prof.device_name == "SINS-R1"


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_a_block_of_another_make_works_with_the_shipped_profile(kind: str, tmp_path: Path) -> None:
    result, _, _, (held, apply) = run(kind, tmp_path, setup=another_make, short_settle=True)
    assert result["status"] == "written", result["message"]
    assert not result["wrong_device"] and apply == 1 and held != ZERO
    assert (result["block"]["vendor_id"], result["block"]["product_code"]) == OTHER_MAKE


@pytest.mark.parametrize("kind", ["uart-tcp", "can-virtual"])
def test_a_profile_that_pins_the_vendor_refuses_another_make_with_exit_8(kind: str, tmp_path: Path, capsys) -> None:
    with cli_link(kind, another_make) as (block, opts):
        rc, final = countdown(opts, tmp_path, capsys, profile_copy(tmp_path, pin_vendor=True))
    assert rc == 8 and final["wrong_device"] and final["status"] == "link-error"
    msg = final["message"]
    assert "vendor id" in msg and "0x4F544852" in msg and "vendor_id = 0x53494E53" in msg  # what differed
    assert "set vendor_id = 0x4F544852" in msg  # and how to pin this maker
    assert "nothing was written" in msg and list(block.prelaunch) == ZERO and block.apply == 0


@pytest.mark.parametrize("kind", ["uart-tcp", "can-virtual"])
def test_a_block_named_differently_is_refused(kind: str, tmp_path: Path, capsys) -> None:
    with cli_link(kind, lambda b: setattr(b, "device_name", "SINS-R2")) as (block, opts):
        rc, final = countdown(opts, tmp_path, capsys, profile_copy(tmp_path))
    assert rc == 8 and final["wrong_device"]
    assert "0x1008 device name is 'SINS-R2'" in final["message"] and "device_name is 'SINS-R1'" in final["message"]
    assert list(block.prelaunch) == ZERO


def test_a_block_with_other_lsbs_is_refused(tmp_path: Path) -> None:
    from dataclasses import replace

    from sinsbench.sim.scenarios import load_scenario

    spec = replace(load_scenario("quiet").spec, dv_lsb=2e-6)
    result, _, _, held = run("uart-pty", tmp_path, spec=spec)
    assert result["wrong_device"] and result["status"] == "link-error"
    assert "dv LSB (0x2000 sub 2)" in result["message"] and "sampling.dv_lsb_m_s" in result["message"]
    assert held == (ZERO, 0)


def test_a_block_without_the_icd_objects_is_refused(tmp_path: Path) -> None:
    from sinsbench.protocol import abort

    result, _, _, held = run(
        "can-virtual", tmp_path, setup=lambda b: b.faults.abort_codes.__setitem__((0x2200, 30), abort.NO_SUBINDEX)
    )
    assert result["wrong_device"] and "no 0x2200 sub 30" in result["message"]
    assert held == (ZERO, 0)
    result, _, _, _ = run(
        "uart-pty", tmp_path, setup=lambda b: b.faults.abort_codes.__setitem__((0x2400, 4), abort.NO_OBJECT)
    )
    assert result["wrong_device"] and "no 0x2400 sub 4 (no such object)" in result["message"]


def test_a_tpdo_mapping_that_is_not_the_icds_is_refused() -> None:
    from sinsbench.session.identity import WrongDeviceError, check_mapping

    from .conftest import open_link

    with open_link("can-virtual", start=False) as (_, _, link):
        mapping = link.read_mapping()  # what the virtual block maps, read through the real stack
    check_mapping(mapping, link.od)  # the ICD's: accepted
    regrouped = [(mapping[0][0], [*mapping[0][1], *mapping[1][1]]), *mapping[2:]]
    check_mapping(regrouped, link.od)  # another grouping of the same fields: accepted (the link reads it)
    narrow = [(mapping[0][0], [mapping[0][1][0] & ~0xFF | 16, mapping[0][1][1]]), *mapping[1:]]
    with pytest.raises(WrongDeviceError, match=r"0x2010 sub 1 \(16 bits\): the ICD's is 32 bits"):
        check_mapping(narrow, link.od)
    with pytest.raises(WrongDeviceError, match=r"0x2010 subs \[9\] are mapped in no TPDO"):
        check_mapping([*mapping[:3], (mapping[3][0], mapping[3][1][:2])], link.od)


@pytest.mark.parametrize("kind", ["uart-tcp", "can-virtual"])
def test_a_general_error_in_coeffs_is_a_link_error_not_a_wrong_device(kind: str, tmp_path: Path, capsys) -> None:
    from sinsbench.protocol import abort

    with cli_link(kind, lambda b: b.faults.abort_codes.__setitem__((0x2100, 5), abort.GENERAL)) as (_, opts):
        rc = main(["coeffs", "read", *opts, "--profile", str(profile_copy(tmp_path))])
    err = capsys.readouterr().err
    assert rc == 4, err
    assert "general error" in err and "0x08000000" in err and "wrong device" not in err


def test_coeffs_refuses_a_block_named_differently_with_exit_8(tmp_path: Path, capsys) -> None:
    with cli_link("uart-tcp", lambda b: setattr(b, "device_name", "XYZ-9")) as (_, opts):
        rc = main(["coeffs", "read", *opts, "--profile", str(profile_copy(tmp_path))])
    assert rc == 8 and "0x1008 device name is 'XYZ-9'" in capsys.readouterr().err


# --- finding 10: repeated and late samples are not a restart; reserved status bits ----------

MID_COUNTDOWN = STAGE_2_S * 200  # a sample number in stage 2 (200 Hz)


@pytest.mark.slow
def test_a_repeated_uart_frame_is_dropped_not_a_restart(tmp_path: Path) -> None:
    from sinsbench.session.replay import replay

    events: list[dict] = []
    result, _, folder, (_, apply) = run(
        "uart-pty",
        tmp_path,
        setup=lambda b: b.faults.repeat_samples.add(MID_COUNTDOWN),
        on_event=events.append,
    )
    assert result["status"] == "written", result["message"]  # the stream the estimate saw is the block's, exactly
    assert result["link"]["duplicates"] == 1 and result["link"]["lost"] == 0 and apply == 1
    told = [e for e in events if e["event"] == "sequence"]
    assert told and "repeated" in told[0]["message"] and "not a restart" in told[0]["message"]
    assert replay(folder).identical  # the replay drops the repeated frame as the link did


@pytest.mark.slow
def test_a_late_can_sample_is_told_as_such_not_as_a_restart(tmp_path: Path) -> None:
    # run to the end: the gap the late sample leaves is a certain NO-GO, and ending early at the gap
    # could come before the late sample itself is read (a batch boundary), so nothing could tell it
    config = dataclasses.replace(SHORT, run_to_end=True)
    result, _, _, held = run(
        "can-virtual", tmp_path, config=config, setup=lambda b: b.faults.late_samples.add(MID_COUNTDOWN)
    )
    assert result["status"] == "no-go", result["message"]  # its place in the stream is a gap: lost samples
    assert "restarted" not in result["message"]
    # the assembler drops the late sample (its TPDOs do not follow the close before them) and the
    # two whose TPDOs follow a close of no adjacent sequence number (a loss could have mixed them)
    assert result["link"]["lost"] == 3 and result["link"]["reordered"] == 0
    assert held == (ZERO, 0)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_a_real_restart_is_still_a_restart(kind: str) -> None:
    from .conftest import collect, open_link

    def until(cond, what: str) -> None:
        wait_until(cond, what=what, step=lambda: link.read_samples(0.1))

    with open_link(kind) as (block, _, link):
        collect(link, 3000)  # far past the tracker's reorder window
        block.faults.reboot_s = 0.2
        block.power_cut()
        if kind.startswith("can"):  # a CANopen block says so: it boots up (pre-operational)
            until(lambda: link.bootups >= 1, "boot-up")
            link.start_stream()
            collect(link, 300)
        else:  # a UART block streams on: its sequence and time start again
            until(lambda: link.stats.discontinuities >= 1, "restart seen in the sequence")
            assert link.stats.discontinuities == 1 and "→ 0," in link.sequence.jumps[-1]
    assert link.stats.duplicates == 0 and link.stats.reordered == 0, link.stats  # never a repeat or a late one


@pytest.mark.slow
def test_a_session_on_a_restarted_block_still_says_restarted(tmp_path: Path) -> None:
    def cut(block) -> None:
        block.faults.reboot_s = 0.2
        block.power_cut()

    result, block, _, held = run_hooked("can-virtual", tmp_path, "stage 2", cut)
    assert block.power_on_counter == 2 and result["status"] == "aborted"
    assert "restarted" in result["message"] and "out of order" not in result["message"] and held == (ZERO, 0)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_reserved_status_bits_make_a_sample_unfit(kind: str, tmp_path: Path) -> None:
    odd = at_device_time(STAGE_2_S, lambda b: setattr(b.faults, "status_bits", 0x0A00))  # bits 9 and 11
    result, _, _, held = run(kind, tmp_path, setup=odd)
    assert result["status"] == "no-go", result["message"]
    assert result["fault_samples"] > 0 and "reserved status bit(s) 9, 11" in result["message"]
    assert held == (ZERO, 0)


def test_the_tracker_decides_the_same_however_the_stream_is_split() -> None:
    """The replay feeds the whole capture at once, the link feeds it as it comes: same verdicts."""
    import numpy as np

    from sinsbench.protocol.samples import SampleBatch, SequenceTracker
    from sinsbench.sim.block import VirtualBlock
    from sinsbench.sim.scenarios import load_scenario

    block = VirtualBlock(load_scenario("quiet").spec, 2, link="uart")
    block.faults.repeat_samples = {50, 51, 300, 65}
    block.faults.late_samples = {120, 400}
    parts = [block.next_samples(n)[0] for n in (37, 1, 90, 64, 200, 113, 5)]
    whole = SampleBatch.concat(parts)
    one = SequenceTracker()
    kept_whole, lost_whole = one.feed(whole)
    rng = np.random.default_rng(3)
    for _ in range(5):
        cuts = np.sort(rng.choice(np.arange(1, len(whole)), 12, replace=False))
        t = SequenceTracker()
        kept = SampleBatch.concat([t.feed(whole[a:b])[0] for a, b in zip([0, *cuts], [*cuts, len(whole)], strict=True)])
        assert kept.equal_samples(kept_whole) and t.lost == lost_whole
        assert (t.duplicates, t.reordered, t.discontinuities) == (one.duplicates, one.reordered, 0)
    assert (one.duplicates, one.reordered) == (4, 2) and lost_whole == 2
    assert np.all(np.diff(kept_whole.seq.astype(np.int64)) >= 1)


def test_a_start_sent_as_soon_as_the_boot_up_is_seen_is_not_lost() -> None:
    """The virtual CANopen block's boot sent the boot-up, then set pre-operational: a host that
    answered the boot-up with a start at once (a soak run: the booting thread preempted between the
    two) had its start undone, the stream never came back ("only 174 of 300 samples" in
    test_a_real_restart_is_still_a_restart). Here the boot is held between the two on purpose."""
    from .conftest import collect, open_link

    with open_link("can-virtual") as (block, server, link):
        collect(link, 300)
        nmt = server.node.nmt
        base = type(nmt)

        class PreemptedBoot(base):  # type: ignore[misc, valid-type]
            @property
            def state(self) -> str:
                return base.state.fget(self)

            @state.setter
            def state(self, new: str) -> None:
                if new == "PRE-OPERATIONAL":
                    time.sleep(0.5)  # the booting thread preempted right after the boot-up went out
                base.state.fset(self, new)
                if new == "PRE-OPERATIONAL":
                    booted.set()

        booted = threading.Event()  # the boot has set pre-operational, the last of its steps
        nmt.__class__ = PreemptedBoot
        block.faults.reboot_s = 0.2
        bootups = link.bootups
        block.power_cut()
        wait_until(lambda: link.bootups != bootups, what="the boot-up", step=lambda: link.read_samples(0.01))
        link.start_stream()  # at once, as a host may
        wait_until(
            lambda: booted.is_set() and nmt.state == "OPERATIONAL" and block.operational,
            what="the start, served after the boot (undone by it, the block stays pre-operational)",
        )
        link.read_samples(0.0)
        got = collect(link, 300)
    assert len(got) >= 300
