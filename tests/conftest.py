"""Shared fixtures and strategies."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import strategies as st

from sinsbench.coefficients import CoefficientSet, SensorTriad
from sinsbench.scenarios import load_coefficients


def _arr(n: int, lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    return st.lists(st.floats(lo, hi, allow_nan=False), min_size=n, max_size=n).map(np.array)


def _triad(bias_max: float) -> st.SearchStrategy[SensorTriad]:
    return st.builds(
        SensorTriad,
        _arr(3, 0.9, 1.1),
        _arr(3, 0.9, 1.1),
        _arr(3, -bias_max, bias_max),
        _arr(6, -0.05, 0.05),
        _arr(6, -0.05, 0.05),
    )


coefficient_sets = st.builds(CoefficientSet, _triad(0.5), _triad(1e-3), _arr(9, -1e-4, 1e-4))
"""Any coefficient set the ICD's write checks accept."""


@pytest.fixture(scope="session")
def lab() -> CoefficientSet:
    """The shipped example lab set."""
    return load_coefficients("sins-r1-lab")


# --- links to the virtual block ------------------------------------------------------------
import contextlib  # noqa: E402
import itertools  # noqa: E402
import os  # noqa: E402
from collections.abc import Iterator  # noqa: E402

from sinsbench.scenarios import load_scenario  # noqa: E402
from sinsbench.virtual_block.block import VirtualBlock  # noqa: E402

HAVE_VCAN0 = os.path.exists("/sys/class/net/vcan0")
LINKS = [
    "uart-pty",
    "uart-tcp",
    "can-virtual",
    pytest.param(
        "can-vcan0",
        marks=pytest.mark.skipif(not HAVE_VCAN0, reason="no SocketCAN vcan0 on this machine (no CAN in the kernel)"),
    ),
]
_channels = itertools.count()


@contextlib.contextmanager
def open_link(
    kind: str,
    scenario: str = "quiet",
    seed: int = 1,
    speed: float | None = None,
    start: bool = True,
    spec=None,
    setup=None,
    **link_kw,
) -> Iterator[tuple[VirtualBlock, object, object]]:
    """A virtual block served on ``kind`` and a driver connected to it: (block, server, link)."""
    from drivers.canopen_link import CanopenLink
    from drivers.uart import UartLink
    from sinsbench.virtual_block.can_server import CanBlockServer
    from sinsbench.virtual_block.uart_server import UartBlockServer

    spec = spec or load_scenario(scenario).spec
    if kind.startswith("uart"):
        block = VirtualBlock(spec, seed, link="uart")
        server = (UartBlockServer.pty if kind == "uart-pty" else UartBlockServer.tcp)(block, speed=speed)
        link = UartLink(server.url, **link_kw)
    else:
        block = VirtualBlock(spec, seed, link="can")
        if kind == "can-vcan0":
            server = CanBlockServer(block, interface="socketcan", channel="vcan0", speed=speed)
            link = CanopenLink(interface="socketcan", channel="vcan0", **link_kw)
        else:
            channel = f"test-{os.getpid()}-{next(_channels)}"
            server = CanBlockServer(block, interface="virtual", channel=channel, speed=speed)
            link = CanopenLink(interface="virtual", channel=channel, **link_kw)
    if setup is not None:
        setup(block)  # before the block streams a single sample
    server.start()
    link.open()
    try:
        if start:
            link.start_stream()
        yield block, server, link
    finally:
        link.close()
        server.stop()


def collect(link, n: int, timeout: float = 20.0):
    """At least ``n`` samples from ``link`` (fails the test after ``timeout`` seconds)."""
    import time

    from sinsbench.protocol.samples import SampleBatch

    out, got, end = [], 0, time.monotonic() + timeout
    while got < n:
        if time.monotonic() > end:
            raise AssertionError(f"only {got} of {n} samples in {timeout} s")
        b = link.read_samples(0.2)
        out.append(b)
        got += len(b)
    return SampleBatch.concat(out)
