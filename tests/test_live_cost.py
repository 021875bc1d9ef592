"""The live session's cost: the operator's console lays its corrections table
out once per change, not at every refresh; and what ``bench/speed.py``'s end-to-end measurement
needs of the virtual block (a pace set while it serves starts from then)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from typing import Any, cast

import numpy as np
from rich.console import Console
from rich.table import Table

from sinsbench.console import render
from sinsbench.core.coefficients import Corrections
from sinsbench.core.units import DEG_PER_H, MG
from sinsbench.link import BlockLink
from sinsbench.session.view import LiveView
from sinsbench.sim.uart_server import UartBlockServer

from .conftest import open_link


def _stage_view() -> LiveView:
    """A view in the middle of a stage with a running estimate (values no other test shows)."""
    return LiveView(
        phase="stage 2",
        stage=2,
        stages=3,
        phase_done=30_000,
        phase_total=1_200_000,
        rate_hz=1000.0,
        identity={"name": "SINS-R1", "serial": 7, "coefficient_crc": 0xABCD, "rate_hz": 1000},
        running=Corrections(np.array([0.0371, 0.0, 0.0]) * MG, np.array([1.2345, -1.7654, 0.9123]) * DEG_PER_H),
        f_sigma=np.array([0.0032, 0.1, 0.1]) * MG,
        g_sigma=np.array([0.0775, 0.0776, 0.0777]) * DEG_PER_H,
        f_observable=np.array([True, False, False]),
        g_observable=np.ones(3, bool),
        samples=123_456,
        still=True,
        align_samples=60_000,
        stage_samples=1_200_000,
    )


def _screen(v: LiveView) -> str:
    con = Console(record=True, width=130, file=open(os.devnull, "w"), force_terminal=True, color_system="truecolor")
    con.print(render(v, "35.7 N", now=0.0, wall=0.0))
    return con.export_text(styles=True)


def test_the_corrections_table_is_laid_out_once_per_change_and_drawn_the_same(monkeypatch) -> None:
    """rich lays a table out (its column widths) each time it is drawn: the corrections table was
    laid out at every refresh (4 a second, 7 of a refresh's 10 ms), though it changes only at a
    preview. Now a screen whose estimate did not change draws the same table without laying it
    out again, to the same characters and styles; a changed estimate is laid out and shown."""
    laid: list[str] = []
    layout = Table._calculate_column_widths

    def counted(self: Table, console: Console, options: Any) -> Any:
        if self.title is not None and "estimate" in str(self.title):
            laid.append(str(self.title))
        return layout(self, console, options)

    monkeypatch.setattr(Table, "_calculate_column_widths", counted)
    v = _stage_view()
    first = _screen(v)
    v.samples += 250  # a refresh later: the link's counters moved, the estimate did not
    second = _screen(v)
    assert len(laid) == 1, laid
    assert "+1.2345 °/h" in second and "123706 samples" in second
    assert first.replace("123456 samples", "123706 samples") == second
    assert v.running is not None
    v.running = Corrections(v.running.f_b, v.running.g_b + np.array([0.0101, 0.0, 0.0]) * DEG_PER_H)  # a preview
    third = _screen(v)
    assert len(laid) == 2
    assert "+1.2446 °/h" in third and "+1.2345 °/h" not in third


def test_a_pace_set_while_the_block_serves_starts_from_then() -> None:
    """``bench/speed.py`` streams the middle of an hour's countdown unpaced and its last minute in
    real time, setting the server's ``speed`` while it serves. The paced stream counted its
    device time from when it started: after 30 s of device time read unpaced in a second or two,
    a pace of 1× stalled the block for those 30 s less the wall time. Now it streams at once,
    from the moment the pace was set."""
    with open_link("uart-tcp", "quiet-1khz", speed=None) as (block, srv, lnk):
        server, link = cast(UartBlockServer, srv), cast(BlockLink, lnk)
        got = 0
        while got < 30_000:  # 30 s of device time, as fast as the host reads
            b = link.read_samples(timeout=10.0)
            assert len(b), "the unpaced block stopped streaming"
            got += len(b)
        server.speed = 1.0
        start = block.sample_index
        moved = threading.Event()

        def drain() -> None:  # the host goes on reading, as a session does
            while not moved.is_set():
                link.read_samples(timeout=0.1)
                if block.sample_index >= start + 200:
                    moved.set()

        t = threading.Thread(target=drain, daemon=True)
        t.start()
        ok = moved.wait(15.0)  # 0.2 s of device time at 1x; the stall was ~28 s
        moved.set()
        t.join(5.0)
        assert ok, f"the block streamed {block.sample_index - start} samples in 15 s after the pace was set"


BLAS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _cli_blas(extra: dict[str, str]) -> list[str]:
    code = (
        "import os, sys\n"
        "from sinsbench.cli import main\n"
        "assert 'numpy' not in sys.modules\n"
        "main(['scenarios'])\n"
        "assert 'numpy' in sys.modules\n"
        f"print(' '.join(os.environ.get(k, '-') for k in {BLAS!r}))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in BLAS} | extra
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip().splitlines()[-1].split()


def test_the_cli_loads_numpy_with_one_blas_thread_unless_the_environment_says() -> None:
    """Every matrix of the session is small; OpenBLAS's thread pool spun on a busy two-core
    machine (one 38 × 38 ``expm`` of the batch filter, once per block of the live session: 8 ms
    of CPU against 0.14 ms with one thread). The CLI sets one BLAS thread before numpy loads, and
    keeps what the operator's environment sets."""
    assert _cli_blas({}) == ["1", "1", "1"]
    assert _cli_blas({"OPENBLAS_NUM_THREADS": "2"}) == ["2", "1", "1"]
