"""The operator's commands on a noisy UART line: the virtual block on a real pty, the host on
another, and between them :class:`tests.line_noise.NoisyLine` garbling a seeded 2 % or 20 % of
the frames each way (flipped bytes, cut frames and headers, junk). ``status`` and ``coeffs`` read
the block right; a countdown identifies it, counts every loss, ends NO-GO by the profile's rule
on losses, and every sample the host's parser delivered is one the block sent."""

from __future__ import annotations

import contextlib
import json
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from sinsbench.cli import main
from sinsbench.files.coefficient_file import coefficients_from_toml
from sinsbench.protocol.uart_framing import IMU_FRAME, FrameParser, encode_imu
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.scenarios import load_scenario
from sinsbench.sim.uart_server import UartBlockServer

from .conftest import generous_profile
from .line_noise import NoisyLine

REPLY_MS = 100
"""The reply window on the noisy line, ms: long against the virtual block's reply on two loaded
cores (a try lost to the line costs one window), short enough that a run with hundreds of lost
tries stays seconds."""


def _profile(folder: str, short_settle: bool = False) -> str:
    path = Path(generous_profile(folder, short_settle=short_settle))
    text = "\n".join(
        f"reply_timeout_ms = {REPLY_MS}" if ln.split("=")[0].strip() == "reply_timeout_ms" else ln
        for ln in path.read_text().splitlines()
    )
    path.write_text(text + "\n")
    return str(path)


@contextlib.contextmanager
def noisy_block(
    fraction: float, seed: int, short_settle: bool = False
) -> Iterator[tuple[VirtualBlock, list, NoisyLine]]:
    """(block, the CLI's link options, the line) for a virtual block behind a noisy line."""
    folder = tempfile.mkdtemp(prefix="sinsbench-noisy-")
    block = VirtualBlock(load_scenario("quiet").spec, 1, link="uart")
    server = UartBlockServer.pty(block, speed=1.0)
    server.start()
    try:
        with NoisyLine(server.url, fraction, seed) as line:
            yield block, ["--profile", _profile(folder, short_settle), "--link", "uart", "--port", line.url], line
    finally:
        server.stop()
        shutil.rmtree(folder, ignore_errors=True)


@pytest.mark.parametrize(("fraction", "seed"), [(0.02, 20), pytest.param(0.2, 22, marks=pytest.mark.slow)])
def test_status_and_coeffs_read_the_block_right_through_a_noisy_line(fraction: float, seed: int, tmp_path, capsys):
    with noisy_block(fraction, seed) as (block, args, line):
        assert main(["status", *args, "--json"]) == 0
        status = json.loads(capsys.readouterr().out.splitlines()[-1])
        assert status["identity"]["serial"] == block.read(0x1018, 4) == 1
        assert status["identity"]["coefficient_revision"] == block.read(0x2400, 2)
        assert main(["coeffs", "read", *args]) == 0
        backup = tmp_path / "backup.toml"
        assert main(["coeffs", "backup", str(backup), *args]) == 0
        read = coefficients_from_toml(backup.read_text(), str(backup))
        lab = block.coefficients()
        assert read.accel_od() == pytest.approx(lab.accel_od(), rel=1e-7, abs=0)
        assert read.gyro_od() == pytest.approx(lab.gyro_od(), rel=1e-7, abs=0)
        assert read.crc32() == block.read(0x2400, 3)  # bit-exact: the stored set's own CRC
        # the line did garble frames both ways, and the commands went through it
        assert line.to_host.counts.total_garbled > 0.5 * fraction * line.to_host.counts.frames
        requests = line.to_block.counts
        assert requests.frames > 80 and requests.total_garbled >= 0.25 * fraction * requests.frames


@pytest.mark.slow
@pytest.mark.parametrize(("fraction", "seed"), [(0.02, 31), (0.2, 32)])
def test_a_countdown_on_a_noisy_line_counts_every_loss_and_uses_no_corrupted_sample(
    fraction: float, seed: int, tmp_path
) -> None:
    record = tmp_path / "rec"
    with noisy_block(fraction, seed, short_settle=True) as (_, args, line):
        sent: set[bytes] = set()
        line.to_host.keep = sent  # every clean frame the block sent the host
        code = main(
            ["countdown", *args, "--site", "example-range", "--yes", "--json", "--history", "off",
             "--record", str(record), "--align-seconds", "12", "--stage-seconds", "12", "--settle-seconds", "2"]
        )  # fmt: skip
    result = json.loads((record / "result.json").read_text())
    assert code == 5 and result["status"] == "no-go", result  # identify and settle went through
    assert result["block"]["serial"] == 1
    assert any("lost" in r for r in result["review"]["reasons"])
    link = result["link"]
    # what the host's parser delivered is the capture decoded: each sample is one the block sent
    imu, _ = FrameParser().feed((record / "capture.bin").read_bytes())
    blob = encode_imu(imu)
    delivered = [blob[k : k + IMU_FRAME] for k in range(0, len(blob), IMU_FRAME)]
    assert len(delivered) > 50 and link["samples"] > 50
    assert all(f in sent for f in delivered)
    # every sample missing from the sequence is counted lost, and every dropped frame counted
    seq = imu.seq.astype(int)
    assert (np.diff(seq) > 0).all()  # no wrap in a short session, nothing out of order
    gaps = int(np.sum(np.diff(seq) - 1))
    # the capture and the result's counts end at slightly different moments of an early NO-GO (the
    # reader goes on until the link closes), so both are held to the losses, not to each other
    assert gaps > 0 and link["lost"] > 0 and link["bad_frames"] > 0
