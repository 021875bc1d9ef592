"""The pre-launch session end to end against the virtual block, its no-go and abort paths, the
write-back's rollback, records and replay, and the console."""

from __future__ import annotations

import io
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from sinsbench.cli import main
from sinsbench.console import ConsoleUI, render
from sinsbench.core.attitude import parse_axis
from sinsbench.core.coefficients import Corrections
from sinsbench.core.evaluation import stationary_navigation
from sinsbench.core.units import DEG, DEG_PER_H, MG
from sinsbench.files.coefficient_file import coefficients_from_toml
from sinsbench.files.device_profile import load_profile
from sinsbench.protocol.samples import STATUS_GYRO_FAULT
from sinsbench.session.replay import RecordError, replay
from sinsbench.session.runner import LiveView, Session, SessionConfig
from sinsbench.sim.physics import Bump, drifted
from sinsbench.sim.scenarios import load_scenario

from .conftest import generous_profile, open_link, recording, short_settle_args, short_settle_profile

SHORT = SessionConfig(align_seconds=12, stages=3, stage_seconds=12, mark_seconds=1.2, settle_seconds=2, yes=True)
ZERO = [0.0] * 6


def run(
    kind: str,
    tmp_path: Path,
    config: SessionConfig = SHORT,
    profile=None,
    prepare=None,
    spec=None,
    on_event=None,
    wrap=None,
    confirm=None,
    setup=None,
    link_kw=None,
    short_settle=False,
    site=None,
    link_info=None,
    on_session=None,
):
    """One session on ``kind``; returns (result, block, record folder, what 0x2300 holds afterwards).
    ``short_settle``: the profile's motion and temperature-rate windows the shortest allowed
    (conftest's ``SHORT_SETTLE``): the settle waits ~5 s of still data instead of 20 s, for tests
    whose point is not the settle. ``site``: default the scenario's; ``on_session``: given the
    session before it runs."""
    folder = tmp_path / f"rec-{kind}"
    with open_link(kind, start=False, spec=spec, setup=setup, **(link_kw or {})) as (block, _server, link):
        if prepare is not None:
            prepare(block)
        record = recording(link, kind, folder)
        target = wrap(link) if wrap is not None else link
        s = Session(
            target,
            short_settle_profile(profile) if short_settle else profile or load_profile(),
            site or (spec or load_scenario("quiet").spec).site,
            config,
            record,
            on_event=on_event,
            confirm=confirm,
            link_info=link_info or {"kind": "uart" if kind.startswith("uart") else "canopen"},
        )
        if on_session is not None:
            on_session(s)
        result = s.run().to_dict()
        record.close()
        held = list(block.prelaunch), block.apply
    return result, block, folder, held


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_a_drifted_block_is_corrected_end_to_end(kind: str, tmp_path: Path) -> None:
    result, block, folder, (held, apply) = run(kind, tmp_path, short_settle=True)
    assert result["status"] == "written", result["message"]
    truth = block.truth()
    c = result["corrections"]
    value = np.r_[c["f_b"]["value_m_s2"], c["g_b"]["value_rad_s"]]
    sigma = np.r_[c["f_b"]["sigma_m_s2"], c["g_b"]["sigma_rad_s"]]
    observable = np.r_[c["f_b"]["observable"], c["g_b"]["observable"]]
    assert list(observable) == [True, False, False, True, True, True]  # X up, azimuth surveyed
    z = (value - np.r_[truth.f_b, truth.g_b]) / sigma
    assert np.all(np.abs(z[observable]) < 4), z
    # what the block holds is what was written: observable values, the accelerometers' along the
    # measured up only (X to within the levelling tilt), 0 along the horizontal plane
    written = np.r_[c["f_b"]["to_write_m_s2"], c["g_b"]["to_write_rad_s"]]
    assert np.all(np.abs(written[1:3]) < 1e-3 * abs(written[0]))
    assert np.all(np.abs(np.asarray(c["f_b"]["to_write_t_m_s2"])[:2]) < 1e-9 * abs(written[0]))
    assert held == pytest.approx(list(np.float32(written).astype(float)), abs=0, rel=1e-7) and apply == 1
    assert result["written"]["verified"] and not result["written"]["rolled_back"]
    # the block, applying them, navigates better than before (60 s, the same samples for both)
    spec = block.spec
    batch, _ = block.next_samples(round(120 * block.rate_hz))
    dv, dth = batch.dv * spec.dv_lsb, batch.dth * spec.dth_lsb
    applied = Corrections(held[:3], held[3:])
    err = {
        name: stationary_navigation(dv, dth, block.dt, spec.lab, spec.site, corr, 60.0, 60.0).radial_error[-1]
        for name, corr in (("before", None), ("after", applied))
    }
    assert err["after"] < 0.5 * err["before"], err
    # the record is complete and replays to the same corrections
    for name in ("meta.json", "events.jsonl", "result.json", "coefficients-before.toml", "coefficients-after.toml"):
        assert (folder / name).exists(), name
    again = replay(folder)
    assert again.identical
    assert json.loads((folder / "result.json").read_text())["status"] == "written"


def _no_write(held, apply) -> None:
    assert held == ZERO and apply == 0


def test_a_fault_bit_is_a_no_go(tmp_path: Path) -> None:
    result, _, _, held = run(
        "uart-pty", tmp_path, prepare=lambda b: setattr(b.faults, "status_bits", STATUS_GYRO_FAULT), short_settle=True
    )
    assert result["status"] == "no-go" and result["fault_samples"] > 0 and result["written"] is None
    _no_write(*held)


def test_lost_samples_are_a_no_go(tmp_path: Path) -> None:
    def lossy(block) -> None:
        block.write(0x2001, 0, 0)  # the stream starts with the session: its window is the same samples every run
        block.faults.drop_probability = 0.002  # ~20 of the window's 10 000 (a fixed pattern: the server's seed)

    result, _, _, held = run("uart-pty", tmp_path, setup=lossy)
    assert result["status"] == "no-go" and result["link"]["lost"] > 0 and result["written"] is None, result["message"]
    _no_write(*held)


@pytest.mark.slow
def test_an_out_of_range_correction_is_a_no_go(tmp_path: Path) -> None:
    sc = load_scenario("quiet").spec
    spec = replace(sc, true=drifted(sc.lab, gyro_bias=np.array([0.0, 15.0, 0.0]) * DEG_PER_H))
    result, _, _, held = run("uart-pty", tmp_path, spec=spec, short_settle=True)
    assert result["status"] == "no-go"
    assert any("g_b Y" in r and "exceeds the limit" in r for r in result["review"]["reasons"])
    _no_write(*held)


def _bumped_spec():
    sc = load_scenario("quiet").spec
    # in stage 1: after the settle (two 10 s windows of the stillness check) and the 12 s alignment
    return replace(sc, bumps=(Bump(38.0, parse_axis("+Y"), 3.0, 0.2, 0.05 * DEG, parse_axis("+Z")),))


@pytest.mark.slow
def test_a_bump_restarts_the_stage(tmp_path: Path) -> None:
    result, _, _, (_held, apply) = run("uart-pty", tmp_path, spec=_bumped_spec())
    assert result["status"] == "written", result["message"]
    assert result["motion_events"] == 1 and result["restarts"] == 1
    assert len(result["windows"]["align"]) == 2  # aligned again after the knock
    assert apply == 1


def test_a_bump_aborts_when_the_profile_says_so(tmp_path: Path) -> None:
    prof = load_profile()
    prof = replace(prof, review=replace(prof.review, on_motion="abort"))
    result, _, _, held = run("uart-pty", tmp_path, spec=_bumped_spec(), profile=prof)
    assert result["status"] == "aborted" and result["motion_events"] == 1 and result["written"] is None
    _no_write(*held)


PHASES = ["identify", "stream", "settle", "align", "stage 1", "stage 2", "stage 3", "review", "write"]


@pytest.mark.slow
@pytest.mark.parametrize("phase", PHASES)
def test_ctrl_c_at_every_phase_writes_nothing(phase: str, tmp_path: Path) -> None:
    def interrupt(ev):
        if ev.get("event") == "phase" and ev.get("phase") == phase:
            raise KeyboardInterrupt

    result, _, folder, held = run("uart-pty", tmp_path, on_event=interrupt, short_settle=True)
    assert result["status"] == "aborted"
    _no_write(*held)
    assert json.loads((folder / "result.json").read_text())["status"] == "aborted"


class Flaky:
    """A link whose n-th 0x2300 write raises (Ctrl-C, or a link that dies), or whose first
    read-back of 0x2300 is off by a bit: the failures a write-back must survive."""

    def __init__(
        self, link, fail_on_write: int | None = None, exc: BaseException | None = None, corrupt_readback: bool = False
    ) -> None:
        self._link, self._n, self._fail, self._exc, self._corrupt = link, 0, fail_on_write, exc, corrupt_readback

    def __getattr__(self, name):
        return getattr(self._link, name)

    def write(self, index, sub, value):
        if index == 0x2300:
            self._n += 1
            if self._n == self._fail:
                raise self._exc
        return self._link.write(index, sub, value)

    def read_corrections(self):
        c, stamp, apply = self._link.read_corrections()
        if self._corrupt and apply == 1:  # the new values read back wrong this many times
            self._corrupt -= 1
            c = Corrections(c.f_b * (1 + 1e-3), c.g_b)
        return c, stamp, apply


@pytest.mark.slow
def test_ctrl_c_in_the_middle_of_the_write_puts_the_old_values_back(tmp_path: Path) -> None:
    result, _, _, held = run("uart-pty", tmp_path, wrap=lambda ln: Flaky(ln, 4, KeyboardInterrupt()), short_settle=True)
    assert result["status"] == "aborted" and result["written"]["rolled_back"]
    assert result["written"]["block_holds_set"] == "old"
    _no_write(*held)


@pytest.mark.slow
def test_a_transient_bad_read_back_is_read_again(tmp_path: Path) -> None:
    flaky = lambda ln: Flaky(ln, corrupt_readback=1)  # noqa: E731
    result, _, _, (_held, apply) = run("uart-pty", tmp_path, wrap=flaky, short_settle=True)
    assert result["status"] == "written"
    assert result["written"]["block_holds_set"] == "new" and apply == 1


def test_a_failed_verification_restores_the_previous_values(tmp_path: Path) -> None:
    result, _, _, held = run("uart-pty", tmp_path, wrap=lambda ln: Flaky(ln, corrupt_readback=99), short_settle=True)
    assert result["status"] == "rolled-back"  # the block answered: its own status, exit 10
    assert result["written"]["rolled_back"] and not result["written"]["verified"]
    assert result["written"]["block_holds_set"] == "old"
    _no_write(*held)


def test_no_confirmation_writes_nothing(tmp_path: Path) -> None:
    cfg = replace(SHORT, yes=False)
    result, _, _, held = run("uart-pty", tmp_path, config=cfg, confirm=lambda review: False, short_settle=True)
    assert result["status"] == "aborted" and "did not confirm" in result["message"]
    _no_write(*held)


@pytest.mark.slow
def test_a_tampered_or_truncated_record_is_refused(tmp_path: Path) -> None:
    _result, _, folder, _ = run("uart-pty", tmp_path, short_settle=True)
    assert replay(folder).identical
    cap = folder / "capture.bin"
    data = bytearray(cap.read_bytes())
    data[len(data) // 2] ^= 0x40
    cap.write_bytes(bytes(data))
    with pytest.raises(RecordError, match="tampered"):
        replay(folder)
    cap.write_bytes(bytes(data[: len(data) // 3]))
    with pytest.raises(RecordError, match="truncated"):
        replay(folder)
    (folder / "result.json").write_text('{"status": "writ')
    with pytest.raises(RecordError, match="damaged"):
        replay(folder)


def test_the_console_renders_every_phase() -> None:
    def text(v: LiveView) -> str:
        buf = io.StringIO()
        Console(file=buf, width=110, color_system=None).print(render(v, "site: latitude 35.69°"))
        return buf.getvalue()

    ident = {"name": "SINS-R1", "serial": 7, "coefficient_revision": 3, "coefficient_crc": 0xABCD, "rate_hz": 200}
    v = LiveView(phase="settle", message="waiting", identity=ident, rate_hz=200, phase_total=400, phase_done=100)
    out = text(v)
    assert "settle" in out and "1.5 s left" in out and "SINS-R1 serial 7" in out and "0x0000ABCD" in out
    v.phase, v.stage, v.phase_total, v.phase_done = "stage 2", 2, 12000, 6000
    v.running = Corrections([4e-4, 0, 0], [5e-6, -8e-6, 6e-6])
    v.f_sigma, v.g_sigma = np.full(3, 7e-5), np.full(3, 8e-7)
    v.status_word, v.still = STATUS_GYRO_FAULT, False
    out = text(v)
    assert "stage 2 (of 3)" in out and "30.0 s left" in out and "mg" in out and "°/h" in out
    assert "MOTION" in out and "gyro channel fault" in out and f"{4e-4 / MG:+.4f} mg" in out
    v.verdict = "GO"
    assert " GO " in text(v)
    for status, word in (
        ("written", "WRITTEN"),
        ("no-go", "NO-GO"),
        ("aborted", "ABORTED"),
        ("link-error", "LINK ERROR"),
    ):
        v.status, v.verdict, v.reasons = status, "NO-GO" if status == "no-go" else "GO", ["g_b Y: too large"]
        out = text(v)
        assert word in out and ("g_b Y: too large" in out)


def test_the_console_session_asks_and_a_non_terminal_says_no(tmp_path: Path) -> None:
    buf = io.StringIO()
    cfg = replace(SHORT, yes=False)
    with open_link("uart-pty", start=False) as (block, _server, link):
        s = Session(link, load_profile(), load_scenario("quiet").spec.site, cfg)
        result = ConsoleUI(Console(file=buf, width=110, color_system=None), "site").run(s)
        held = list(block.prelaunch)
    assert result.status == "aborted" and held == ZERO
    out = buf.getvalue()
    assert "no terminal to ask" in out and "--yes" in out and "ABORTED" in out and "review: GO" in out


@pytest.mark.slow
def test_the_demo_command_and_its_exit_codes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    short = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]
    short += short_settle_args(tmp_path)
    rc = main(["demo", "--link", "uart", "--yes", "--json", "--record", str(tmp_path / "a"), *short])
    lines = capsys.readouterr().out.strip().splitlines()
    final = json.loads(lines[-1])
    assert rc == 0 and final["status"] == "written"
    assert all("event" in json.loads(x) for x in lines[:-1])  # one JSON object per line for events
    assert main(["replay", str(tmp_path / "a")]) == 0, capsys.readouterr()
    # without --yes and without a terminal: aborted, exit code 6, nothing written
    rc = main(["demo", "--link", "uart", "--record", str(tmp_path / "b"), *short])
    assert rc == 6 and json.loads((tmp_path / "b" / "result.json").read_text())["status"] == "aborted"
    # the same record folder twice is refused, not overwritten
    assert main(["demo", "--link", "uart", "--yes", "--record", str(tmp_path / "a"), *short]) == 3
    assert math.isfinite(final["corrections"]["g_b"]["sigma_rad_s"][0])


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_fold_stores_the_corrections_in_the_lab_biases(kind: str, tmp_path: Path) -> None:
    cfg = replace(SHORT, fold=True)
    result, block, folder, (held, apply) = run(kind, tmp_path, config=cfg, short_settle=True)
    assert result["status"] == "written", result["message"]
    c = result["corrections"]
    written = Corrections(c["f_b"]["to_write_m_s2"], c["g_b"]["to_write_rad_s"])
    stored = block.stored_coefficients()
    lab = load_scenario("quiet").spec.lab.as_float32()
    assert stored.accel.bias == pytest.approx(lab.accel.bias + written.f_b, rel=1e-6, abs=1e-12)
    assert stored.gyro.bias == pytest.approx(lab.gyro.bias + written.g_b, rel=1e-6, abs=1e-14)
    assert block.read(0x2400, 2) == 2 and block.read(0x2400, 3) == stored.crc32()
    assert held == ZERO and apply == 0  # cleared: nothing applied twice
    assert (folder / "coefficients-backup.toml").exists()


@pytest.mark.slow
def test_countdown_and_coeffs_commands_against_a_block_on_tcp(tmp_path: Path, capsys) -> None:
    from sinsbench.sim.block import VirtualBlock
    from sinsbench.sim.uart_server import UartBlockServer

    block = VirtualBlock(load_scenario("quiet").spec, 5, link="uart")
    with UartBlockServer.tcp(block, speed=None) as server:
        link = ["--link", "uart", "--port", server.url, "--profile", generous_profile(tmp_path)]
        backup = tmp_path / "backup.toml"
        assert main(["coeffs", "backup", str(backup), *link]) == 0
        assert main(["coeffs", "read", *link]) == 0
        assert "revision 1" in capsys.readouterr().out
        short = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]
        rc = main(
            ["countdown", *link, "--site", "example-range", "--yes", "--json", "--record", str(tmp_path / "r"), *short]
        )
        assert rc == 0 and json.loads(capsys.readouterr().out.strip().splitlines()[-1])["status"] == "written"
        # restore the backup with a changed bias: stored and verified (revision +1, CRC of the new set)

        old = coefficients_from_toml(backup.read_text())
        new = old.with_bias(accel_bias=[0.0013, *old.accel.bias[1:]])
        (tmp_path / "new.toml").write_text(new.to_toml())
        assert main(["coeffs", "restore", str(tmp_path / "new.toml"), "--yes", "--force", *link]) == 0  # no [backup]
        assert block.read(0x2400, 2) == 2 and block.stored_coefficients().accel.bias[0] == pytest.approx(0.0013)
        # conflicting and missing options: a clear message and a distinct exit code
        assert main(["countdown", *link, "--site", "example-range", "--lat", "10"]) == 2
        assert main(["countdown", "--link", "uart", "--lat", "10", "--alt", "0"]) == 2
        site = ["--lat", "10", "--alt", "0"]
        assert main(["countdown", "--link", "uart", "--port", "socket://127.0.0.1:1", *site]) == 4
    err = capsys.readouterr().err
    assert "not both" in err and "needs --port" in err and "cannot open UART" in err


# test_accept_runs_scenarios_and_reports: in test_accept_offline.py, whose accept run of quiet it shares
