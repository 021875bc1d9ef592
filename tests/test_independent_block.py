"""sinsbench against a SINS-R1 written by someone else from the ICD alone (tests/independent_block).

Every test runs a real ``sinsbench countdown`` as a user would — over a pseudo-terminal opened
with pyserial, or a python-can virtual bus through the canopen stack — and then looks at what the
block itself holds in 0x2300, against the drift the block injected (the session should find
``-drift``). Each fault the block can show (another make, a tilted pose, a lying
read-back, a stopped heartbeat, a power cut or a pulled cable mid-write, a session too short to
measure its noise, reserved status bits) has a test here that failed before the fix.
"""

from __future__ import annotations

import json
import struct
import uuid
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sinsbench.cli import main
from sinsbench.drivers.base import BlockLink
from sinsbench.drivers.canopen_link import CanopenLink
from sinsbench.drivers.uart import UartLink
from sinsbench.protocol.abort import ParameterError
from tests.independent_block import DEG_PER_H, MG, SHIPPED_PRODUCT, SHIPPED_VENDOR, BlockSpec, make_block
from tests.independent_block.block import IndependentBlock
from tests.independent_block.canopen_block import CanopenBlock
from tests.independent_block.uart_block import UartBlock

from .conftest import TEST_REPLY_TIMEOUT_S, generous_profile, short_window_when

STILL_S = 20.0 + 1 * 30.0  # the still data a batch fit uses with SHORT (alignment + stages), s
SHORT = ["--align-seconds", "20", "--stages", "1", "--stage-seconds", "30", "--mark-seconds", "6"]
LINKS = ["uart", "can"]

EARLIER = ([0.0, 0.0, -1.0 * MG], [-2.0 * DEG_PER_H, 3.0 * DEG_PER_H, 1.5 * DEG_PER_H], 1_797_100_000)



def shipped(**kw: object) -> BlockSpec:
    """A block whose 0x1018 vendor id / product code are the ones the shipped profile pins."""
    return BlockSpec(vendor_id=SHIPPED_VENDOR, product_code=SHIPPED_PRODUCT, **kw)  # type: ignore[arg-type]


@contextmanager
def served(link: str, block: IndependentBlock, **link_knobs: object) -> Iterator[list[str]]:
    """Serve ``block`` on ``link``; yields the ``countdown`` link options that reach it."""
    if link == "uart":
        with UartBlock(block, **link_knobs) as ub:  # type: ignore[arg-type]
            yield ["--link", "uart", "--port", ub.port]
    else:
        channel = f"indep-{uuid.uuid4().hex}"
        with CanopenBlock(block, channel, **link_knobs):  # type: ignore[arg-type]
            yield ["--link", "canopen", "--interface", "virtual", "--channel", channel]


def countdown(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    link: str,
    spec: BlockSpec,
    block_knobs: dict[str, object] | None = None,
    link_knobs: dict[str, object] | None = None,
    session: list[str] = SHORT,
    icd_window: bool = False,
    link_hook: Callable[[BlockLink, IndependentBlock], None] | None = None,
    short_settle: bool = True,
) -> tuple[int, dict, IndependentBlock]:
    """One ``sinsbench countdown --yes --json`` against a fresh block: (exit code, result, block).
    The reply windows are the generous test ones (:func:`generous_profile`: the block's replies
    share the loaded cores; the shipped 50 ms failed a soak run, "no reply within 50 ms"), unless
    ``icd_window`` (the shipped profile's ICD windows, for the tests of the window itself).
    ``link_hook(link, block)`` runs on the link the command makes, before it is opened.
    ``short_settle``: the settle waits ~5 s of still data, not 20 s (conftest's ``SHORT_SETTLE``;
    off where a fault is timed from power-up or the test is of the settle's noise)."""
    block = make_block(spec, link, **(block_knobs or {}))
    profile = [] if icd_window else ["--profile", generous_profile(tmp_path, short_settle)]
    capsys.readouterr()
    with served(link, block, **(link_knobs or {})) as link_args, each_link(block, link_hook):
        rc = main(
            [
                "countdown",
                *link_args,
                *spec.site_args(),
                *session,
                *profile,
                "--yes",
                "--json",
                "--record",
                str(tmp_path / f"record-{link}"),
            ]
        )
    docs = [json.loads(ln) for ln in capsys.readouterr().out.splitlines() if ln.startswith("{")]
    result = next((d for d in reversed(docs) if "status" in d and "event" not in d), {})  # the result object
    return rc, result, block


@contextmanager
def each_link(block: IndependentBlock, hook: Callable[[BlockLink, IndependentBlock], None] | None) -> Iterator[None]:
    """While it lasts, ``hook(link, block)`` runs on each link the CLI makes (its one factory)."""
    import sinsbench.commands.common as common

    made = common.make_link

    def make(*args: Any, **kw: Any) -> BlockLink:
        lnk = made(*args, **kw)
        if hook is not None:
            hook(lnk, block)
        return lnk

    common.make_link = make  # type: ignore[assignment]
    try:
        yield
    finally:
        common.make_link = made  # type: ignore[assignment]


def assert_block_holds_the_truth(block: IndependentBlock, spec: BlockSpec, result: dict) -> None:
    """The block applies (apply = 1) the vertical accelerometer correction along up and the three
    gyro corrections, each within 4σ of -drift; σ is the session's, floored at the Cramér–Rao
    bound N/√T of the injected noise, and the session's own σ must not exceed 3 × that bound."""
    f_b, g_b, _stamp, apply = block.corrections()
    assert apply == 1
    up = spec.up_b
    sf_bound = spec.vrw / np.sqrt(STILL_S)
    sg_bound = spec.arw / np.sqrt(STILL_S)
    corr = result["corrections"]
    if "covariance_si" in corr:
        s_up = float(np.sqrt(up @ np.array(corr["covariance_si"])[:3, :3] @ up))
    else:
        s_up = float(np.sqrt(np.sum((up * np.array(corr["f_b"]["sigma_m_s2"])) ** 2)))
    assert s_up < 3 * sf_bound
    tol_f = 4 * max(s_up, sf_bound)
    want_f = up * float(up @ -spec.drift_f_b)
    assert np.all(np.abs(f_b - want_f) < tol_f + 1e-6), (f_b, want_f, tol_f)
    sg = np.array(corr["g_b"]["sigma_rad_s"])
    assert np.all(sg < 3 * sg_bound)
    tol_g = 4 * np.maximum(sg, sg_bound)
    assert np.all(np.abs(g_b - -spec.drift_g_b) < tol_g), (g_b / DEG_PER_H, -spec.drift_g_b / DEG_PER_H)


# --- the block is right: plain sessions that pass on main -----------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("link", LINKS)
def test_a_level_block_of_the_shipped_make_is_written_with_the_truth(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, link: str
) -> None:
    result = written_with_the_truth(capsys, tmp_path, link, shipped())
    assert result["written"]["verified"] and result["written"]["block_holds_set"] == "new"
    assert result["link"]["lost"] == 0
    if link == "can":
        assert result["link"]["heartbeat_lost"] == 0


@pytest.mark.slow
def test_late_replies_within_the_reply_window_still_work(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    # Every reply 20 ms late, the stream paced at 20 × real time (the paced mode's test), within the
    # generous test window: 20 ms of the ICD's 50 ms left a 30 ms margin that a loaded run missed
    # ("0x2000 sub 3: no reply within 50 ms after 4 tries"). The ICD window itself:
    # test_replies_later_than_the_uart_window_write_nothing (a window meant to expire).
    knobs = {"late_replies_s": 0.02, "speed": 20.0}
    written_with_the_truth(capsys, tmp_path, "uart", shipped(seed=11), link_knobs=knobs)


def test_replies_later_than_the_uart_window_write_nothing(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    spec = shipped(seed=12)
    rc, _result, block = countdown(capsys, tmp_path, "uart", spec, link_knobs={"late_replies_s": 0.08}, icd_window=True)
    assert rc == 4
    assert block.corrections()[3] == 0
    assert not any(index == 0x2300 for index, _, _ in block.write_log)


def written_with_the_truth(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, link: str, spec: BlockSpec, **countdown_kw: Any
) -> dict:
    """A countdown on the independent block (:func:`countdown`, ``countdown_kw`` its other
    arguments) that ends written, the block holding the truth; its result."""
    rc, result, block = countdown(capsys, tmp_path, link, spec, **countdown_kw)
    assert rc == 0 and result["status"] == "written", result.get("message")
    assert_block_holds_the_truth(block, spec, result)
    return result


# --- desired behaviour ---------------------------------------------------------------------------
WRITTEN = {
    "another make": (BlockSpec, 21, None),  # vendor 0x000004D2, product 0x00000101: ICD-conforming, not pinned
    "an earlier applied set": (shipped, 31, {"earlier_set": EARLIER}),
    "another make with an earlier applied set": (BlockSpec, 32, {"earlier_set": EARLIER}),
}
"""Level blocks a countdown writes with the truth: (what makes the spec, its seed, the block's knobs)."""


@pytest.mark.slow
@pytest.mark.parametrize("link", LINKS)
@pytest.mark.parametrize("case", list(WRITTEN))
def test_a_level_block_is_written_with_the_truth_and_holds_the_new_set(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, link: str, case: str
) -> None:
    """A block of another make than the shipped profile pins, one that applies an earlier set, and
    both: the countdown ends written, the block holding the truth, and it holds the new set."""
    make, seed, knobs = WRITTEN[case]
    result = written_with_the_truth(capsys, tmp_path, link, make(seed=seed), block_knobs=knobs)
    assert result["written"]["block_holds_set"] == "new"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("link", "roll_deg", "pitch_deg"),
    [("uart", 12.0, 0.0), ("uart", 0.0, 40.0), ("uart", -25.0, 30.0), ("can", 0.0, 40.0)],
)
def test_a_tilted_block_gets_its_vertical_correction_along_up(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, link: str, roll_deg: float, pitch_deg: float
) -> None:
    spec = shipped(roll_deg=roll_deg, pitch_deg=pitch_deg, seed=41)
    written_with_the_truth(capsys, tmp_path, link, spec)


@pytest.mark.slow
@pytest.mark.parametrize("link", LINKS)
def test_a_block_that_stores_another_value_than_written_ends_applying_nothing(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, link: str
) -> None:
    spec = shipped(seed=51)
    rc, result, block = countdown(
        capsys, tmp_path, link, spec, block_knobs={"earlier_set": EARLIER, "lie_on_sub": (0x2300, 4)}
    )
    assert block.corrections()[3] == 0  # the block applies nothing
    assert rc == 9 and result["status"] == "unverified", result.get("message")
    assert result["written"]["block_holds_set"] == "none"


@pytest.mark.slow
def test_a_heartbeat_that_stops_mid_countdown_is_not_written(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    # Paced at 4 × real time, so the 9 s of block time left after the stop last >= 2.25 s of wall
    # time (7 × the 0.3 s the host waits for a heartbeat) however loaded the machine is.
    session = ["--align-seconds", "10", "--stages", "1", "--stage-seconds", "12", "--mark-seconds", "3"]
    spec = shipped(seed=61)
    rc, result, block = countdown(
        capsys,
        tmp_path,
        "can",
        spec,
        link_knobs={"speed": 4.0, "heartbeat_stops_at_s": 18.0},
        session=session,
        short_settle=False,  # the stop is timed from power-up: the shipped settle leaves it 24 s of block time
    )
    f_b, g_b, _stamp, apply = block.corrections()
    assert apply == 0 and not f_b.any() and not g_b.any()
    assert rc != 0 and result["status"] != "written"
    assert result["link"]["heartbeat_lost"] >= 1


@pytest.mark.slow
@pytest.mark.parametrize("link", LINKS)
def test_a_power_cut_during_the_write_back_leaves_nothing_from_before_it_applied(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, link: str
) -> None:
    # The block already applies an earlier set and loses power at the 4th write to 0x2300; it
    # comes back with 0x2300 zeroed and a new turn-on bias: neither the earlier set nor the
    # session's estimate (both from before the restart) may be applied afterwards.
    spec = shipped(seed=71)
    knobs = {
        "earlier_set": EARLIER,
        "power_cut_after_writes": 4,
        "restart_bias_g": np.array([1.0, -1.0, 0.5]) * DEG_PER_H,
    }
    rc, result, block = countdown(capsys, tmp_path, link, spec, block_knobs=knobs)
    assert block.power_cycles == 1, result.get("message")
    assert block.corrections()[3] == 0
    assert rc != 0 and result["status"] != "written"


@pytest.mark.slow
def test_a_cable_pulled_during_the_write_back_leaves_no_mixed_set_applied(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    # The block applies an earlier set; the link dies (power stays) right after the 4th write to
    # 0x2300. Whatever the write order, the block must then apply nothing or the earlier set whole.
    # UART only (the knob works on both links). No reply is due from the 4th write on: those tries
    # wait 50 ms (the host waited out ~25 generous 2 s windows giving up on the silent block).
    spec = shipped(seed=91)

    def short_once_pulled(lnk: BlockLink, blk: IndependentBlock) -> None:
        def lost(index: int, _sub: int, is_write: bool) -> bool:
            pulls = blk.counted_writes + 1 == blk.cable_pulled_after_writes  # the write the cable goes with
            return blk.cable_pulled or (is_write and index == blk.power_cut_index and pulls)

        short_window_when(lnk, lost)

    rc, result, block = countdown(
        capsys,
        tmp_path,
        "uart",
        spec,
        block_knobs={"earlier_set": EARLIER, "cable_pulled_after_writes": 4},
        link_hook=short_once_pulled,
    )
    assert block.cable_pulled and block.power_cycles == 0
    f_b, g_b, _stamp, apply = block.corrections()
    earlier_whole = np.array_equal(f_b, np.float32(EARLIER[0])) and np.array_equal(g_b, np.float32(EARLIER[1]))
    assert apply == 0 or earlier_whole, (f_b, g_b, apply)
    assert rc != 0 and result.get("status") != "written"


# --- the block itself answers as the ICD says (through sinsbench's own drivers) --------------
@contextmanager
def driver_link(link: str, block: IndependentBlock) -> Iterator[BlockLink]:
    with served(link, block) as args:
        w = TEST_REPLY_TIMEOUT_S  # the replies share the loaded cores (the ICD windows: 50 ms, 300 ms)
        lnk: BlockLink = (
            UartLink(args[3], reply_timeout=w)
            if link == "uart"
            else CanopenLink(interface="virtual", channel=args[5], sdo_timeout=w)
        )
        with lnk:
            yield lnk


@pytest.mark.parametrize("link", LINKS)
def test_the_independent_block_answers_as_the_icd_says(link: str) -> None:
    spec = BlockSpec(serial=777)
    block = make_block(spec, link, power_on_count=9)
    with driver_link(link, block) as lnk:
        ident = lnk.identity()
        assert ident.name == "SINS-R1"  # 7 bytes: a segmented SDO upload on CAN
        assert (ident.vendor_id, ident.product_code, ident.serial) == (0x4D2, 0x101, 777)
        assert (ident.rate_hz, ident.power_on_count) == (200, 9)
        assert ident.dv_lsb == pytest.approx(1e-6) and ident.dth_lsb == pytest.approx(1e-9)
        coeffs = [lnk.read(0x2100, s) for s in range(1, 22)] + [lnk.read(0x2200, s) for s in range(1, 31)]
        assert ident.coefficient_crc == zlib.crc32(b"".join(struct.pack("<f", v) for v in coeffs))
        assert coeffs[6:9] == pytest.approx(list(spec.b_lab)) and coeffs[0] == 1.0

        def code(fn, *a) -> int:
            with pytest.raises(ParameterError) as info:
                fn(*a)
            return info.value.code

        lnk.start_stream()
        assert len(lnk.read_samples(timeout=10.0)) > 0
        assert code(lnk.write, 0x1018, 1, 5) == 0x06010002
        assert code(lnk.write, 0x2300, 1, 0.1) == 0x06090030
        assert code(lnk.write, 0x2300, 4, float("nan")) == 0x06090030
        assert code(lnk.write_raw, 0x2300, 8, b"\x01\x00") == 0x06070010
        assert code(lnk.write, 0x2100, 7, 0.01) == 0x08000022
        lnk.write(0x2300, 4, 1e-5)  # any state
        lnk.stop_stream()
        assert code(lnk.write, 0x1010, 1, 1) == 0x08000020
        assert code(lnk.write, 0x2200, 22, 2e-4) == 0x06090030
        lnk.write(0x2100, 7, 0.01)
        lnk.store()
        after = lnk.identity()
        assert after.coefficient_revision == ident.coefficient_revision + 1
        coeffs[6] = float(np.float32(0.01))
        assert after.coefficient_crc == zlib.crc32(b"".join(struct.pack("<f", v) for v in coeffs))
        lnk.write(0x2100, 8, 0.02)  # not stored: lost at power-down
        block.power_cycle()
        assert lnk.read(0x2400, 4) == 10
        assert lnk.read(0x2300, 4) == 0.0 and lnk.read(0x2300, 8) == 0
        assert lnk.read(0x2100, 7) == pytest.approx(0.01) and lnk.read(0x2100, 8) == pytest.approx(spec.b_lab[1])


@pytest.mark.slow
def test_a_sensor_fault_mid_countdown_is_announced_by_emcy_and_not_written(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    spec = shipped(seed=81)
    rc, result, block = countdown(capsys, tmp_path, "can", spec, link_knobs={"fault_at_s": 35.0}, short_settle=False)
    assert rc == 5 and result["status"] == "no-go", result.get("message")
    assert result["link"]["emcy"] == [[0x5000, 0x01]]  # (code, error register)
    assert block.corrections()[3] == 0


@pytest.mark.parametrize("link", LINKS)
def test_the_independent_block_changes_rate_in_pre_operational_only(link: str) -> None:
    spec = shipped(yaw_deg=0.0)
    block = make_block(spec, link)
    with driver_link(link, block) as lnk:
        lnk.start_stream()
        with pytest.raises(ParameterError) as info:
            lnk.write(0x2000, 1, 400)
        assert info.value.code == 0x08000022
        lnk.stop_stream()
        with pytest.raises(ParameterError) as info:
            lnk.write(0x2000, 1, 300)
        assert info.value.code == 0x06090030
        lnk.write(0x2000, 1, 400)
        lnk.start_stream()
        # Samples sent at 200 Hz before the stop may still be queued: collect until 1600 samples
        # have come after the first 2.5 ms step.
        got = []
        while True:
            batch = lnk.read_samples(timeout=10.0)
            assert len(batch) > 0
            got.append(batch)
            t_us = np.concatenate([b.time_us for b in got]).astype(np.int64)
            steps = np.flatnonzero(np.diff(t_us) == 2500)
            if len(steps) and len(t_us) - steps[0] >= 1600:
                break
        lnk.stop_stream()
    k = steps[0]
    seq = np.concatenate([b.seq for b in got]).astype(np.int64)[k : k + 1600]
    dv = np.concatenate([b.dv for b in got]).astype(np.int64)[k : k + 1600]
    t_us = t_us[k : k + 1600]
    assert np.all(np.diff(seq) == 1) and np.all(np.diff(t_us) == 2500)
    # Level, X north: body Z reads -g; over 4 s of 2.5 ms samples the mean specific force is
    # within 5σ of the truth (σ = 3e-5 m/s/√s / √4 s = 1.5e-5 m/s²).
    f_z = dv[:, 2].sum() * 1e-6 / (len(dv) * 2.5e-3)
    want = block.physics.f_b[2] + spec.drift_f_b[2] - spec.b_lab[2]
    assert f_z == pytest.approx(want, abs=1e-4)


def test_quantization_carries_the_remainder() -> None:
    spec = shipped(vrw=0.0, arw=0.0)
    phys = make_block(spec, "uart").physics
    dv, dth = phys.next(1000, 1 / 1000)
    dv2, dth2 = phys.next(1234, 1 / 1000)
    total_dv = np.vstack([dv, dv2]).sum(axis=0) * 1e-6
    total_dth = np.vstack([dth, dth2]).sum(axis=0) * 1e-9
    t = 2.234
    exact_f = (phys.f_b + spec.drift_f_b - spec.b_lab) * t
    exact_w = (phys.w_ib_b + spec.drift_g_b - spec.bg_lab) * t
    assert np.all(np.abs(total_dv - exact_f) <= 1e-6) and np.all(np.abs(total_dth - exact_w) <= 1e-9)
    assert len(np.unique(dv[:, 2])) == 2  # a non-integer count per sample: two neighbouring values


def test_a_session_too_short_to_measure_its_noise_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    session = ["--align-seconds", "1", "--stages", "1", "--stage-seconds", "2", "--mark-seconds", "0.5"]
    spec = shipped(seed=101)
    session += ["--settle-seconds", "0"]
    rc, _result, block = countdown(capsys, tmp_path, "uart", spec, session=session, short_settle=False)
    assert rc == 2
    assert not any(index == 0x2300 for index, _, _ in block.write_log)


def test_samples_with_reserved_status_bits_set_are_not_used(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    spec = shipped(seed=111)
    # ICD §1: bits 8-15 are reserved and read 0; this block breaks that.
    rc, _result, block = countdown(capsys, tmp_path, "uart", spec, block_knobs={"status_bits": 0x0100})
    assert rc != 0
    assert block.corrections()[3] == 0
