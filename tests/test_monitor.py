"""``sinsbench monitor`` on both links: the identity, the state, each interval's
samples decoded in SI and mg / °/h against what the simulated block's physics makes (gravity),
the status bits by name; on CAN the NMT state, heartbeat, EMCY and the bus load. Plain lines when
stdout is not a terminal (pytest's capture is not one); ``--seconds`` ends it."""

from __future__ import annotations

import itertools
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

from sinsbench.cli import main
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.can_server import CanBlockServer
from sinsbench.sim.scenarios import load_scenario
from sinsbench.sim.uart_server import UartBlockServer
from tests.conftest import generous_profile

_n = itertools.count()


@contextmanager
def _block(kind: str) -> Iterator[list[str]]:
    sc = load_scenario("quiet")
    block = VirtualBlock(sc.spec, 4, link="can" if kind == "can" else "uart")
    if kind == "can":
        ch = f"monitor-{os.getpid()}-{next(_n)}"
        with CanBlockServer(block, interface="virtual", channel=ch, speed=1.0):
            yield ["--link", "canopen", "-i", "virtual", "-c", ch]
    else:
        with UartBlockServer.tcp(block, speed=1.0) as server:
            yield ["--link", "uart", "--port", server.url]


@pytest.mark.parametrize("kind", ["can", "uart"])
def test_monitor_shows_the_block_decoded(kind: str, tmp_path, capsys) -> None:
    g = load_scenario("quiet").spec.site.g
    with _block(kind) as link:
        rc = main(["monitor", *link, "--seconds", "2", "--interval", "0.5", "--profile", generous_profile(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    head, *lines = out.strip().splitlines()
    assert "SINS-R1 serial" in head and "(matches)" in head and "200 Hz" in head
    # --seconds 2 at 0.5 s: four intervals on the host's clock (the last may be short); a host stalled by load
    # reads one late and shows the two as one, so the count is bounded, not fixed
    assert 1 <= len(lines) <= 5, out
    full = [ln for ln in lines if "|f|" in ln]
    assert full, out
    for ln in full:
        f = float(re.search(r"\|f\| ([0-9.]+) m/s²", ln).group(1))
        assert abs(f - g) < 0.01, ln  # a still block: gravity, within its bias and 0.5 s of noise
        assert " mg " in ln and "°/h" in ln and "status all clear" in ln and "lost 0 bad 0" in ln
        rate = float(re.search(r"\|\s+([0-9.]+) Hz", ln).group(1))
        assert rate == pytest.approx(200.0, abs=0.5)  # on the block's clock
    if kind == "can":
        assert "the stream needs 810 frames/s" in head and "11% of 1000 kbit/s" in head
        for ln in full:
            assert "NMT OPERATIONAL heartbeat ok EMCY none" in ln
            load = float(re.search(r"load ([0-9.]+)%", ln).group(1))
            assert 2.0 < load < 20.0, ln  # ~800 frames/s of ~122 bits at 1 Mbit/s is ~10 %
    else:
        assert "NMT" not in out


def test_monitor_is_registered_lazily() -> None:
    from sinsbench.cli import COMMANDS

    assert COMMANDS["monitor"][0] == "monitor"


def _iv(**kw):
    from sinsbench.commands.monitor import Interval

    base = dict(t_s=12.0, samples=100, rate_hz=200.0, seq=7, block_time_s=1.0, f_b=[9.79, 0.0, 0.0],
                w_b=[0.0, 0.0, 0.0], status=0, status_names=[], lost=0, bad_frames=0, interval_s=0.5,
                total_samples=2400)
    base.update(kw)
    return Interval(**base)


def test_the_screen_says_what_counts_per_interval_and_what_since_the_start() -> None:
    from rich.console import Console

    from sinsbench.commands.monitor import plain_line, table

    line = plain_line(_iv())
    assert "since start, 2400 samples" in line and "this 0.50 s: 100 samples" in line and "lost 0 bad 0" in line
    lossy = _iv(lost=1195, lost_new=5)
    assert "LOST 1195 (+5 this interval)" in plain_line(lossy)
    con = Console(record=True, width=160, color_system="truecolor", file=open(os.devnull, "w"))
    con.print(table(lossy, "t"))
    rows = {str(seg.text).strip(): seg.style for seg in con.render(table(lossy, "t")) if "lost" in seg.text}
    (style,) = [s for t, s in rows.items() if t.startswith("lost 1195")]
    assert style is not None and style.bgcolor is not None and style.bgcolor.name == "red"  # highlighted
    text = con.export_text()
    assert "since start" in text and "this interval" in text and "12.0 s, 2400 samples" in text
    con.file.close()
    clean = Console(record=True, width=160, color_system="truecolor", file=open(os.devnull, "w"))
    assert all(seg.style is None or seg.style.bgcolor is None for seg in clean.render(table(_iv(), "t")))


def test_the_revision_is_shown_as_cia_301_lays_it_out() -> None:
    from sinsbench.commands.status import revision_text

    assert revision_text(0x00010000) == "1.0" and revision_text(65536) == "1.0"
    assert revision_text(0x00020003) == "2.3" and revision_text(0) == "0.0"
