"""Start the virtual block on a transport and connect a link to it: the one harness of
``sinsbench demo``, ``sinsbench accept``, ``sinsbench sim`` and the tests.

The rule: ``sim/`` never imports ``drivers``. :func:`serve` starts the block's server and says
where it listens, as a :class:`~sinsbench.link.LinkAddress`; :func:`connect` also builds a link
to that address with a factory the caller gives — the CLI's composition root
(``sinsbench.commands.common.make_link``, from the device profile), or a test through it — opens
it, and closes the link, then the server, however the caller's block ends.

Transports (:data:`TRANSPORTS`): ``uart-pty`` (a new pseudo-terminal), ``uart-tcp`` (loopback
127.0.0.1, a free port unless one is given), ``can`` (any python-can ``interface``/``channel``:
by default the in-process ``virtual`` bus on a channel of its own; ``socketcan``/``vcan0`` on a
bench). The block answers with its profile's object dictionary on every transport (the CAN
server's canopen node reads the same EDS), and :func:`new_block` gives it the profile.
"""

from __future__ import annotations

import contextlib
import itertools
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Literal

from sinsbench.files.device_profile import DeviceProfile
from sinsbench.link import BlockLink, LinkAddress
from sinsbench.sim.block import VirtualBlock
from sinsbench.sim.can_server import CanBlockServer
from sinsbench.sim.physics import BlockSpec
from sinsbench.sim.uart_server import UartBlockServer

Transport = Literal["uart-pty", "uart-tcp", "can"]
TRANSPORTS: tuple[Transport, ...] = ("uart-pty", "uart-tcp", "can")

BlockServer = UartBlockServer | CanBlockServer
"""A running virtual block's server, on a UART or a CAN bus."""

LinkFactory = Callable[[LinkAddress], BlockLink]
"""Builds (does not open) the link to a block at an address: the composition root's driver."""

_channels = itertools.count()


def wire(transport: Transport) -> Literal["uart", "can"]:
    """The block's link behaviour a transport needs (:class:`VirtualBlock`'s ``link``)."""
    if transport not in TRANSPORTS:
        raise ValueError(f"transport must be one of {', '.join(TRANSPORTS)}, got {transport!r}")
    return "can" if transport == "can" else "uart"


def new_block(
    spec: BlockSpec, seed: int, transport: Transport, profile: DeviceProfile | None = None, serial: int = 1
) -> VirtualBlock:
    """A virtual block for ``transport``, described by ``profile`` (default: the shipped one)."""
    return VirtualBlock(spec, seed, link=wire(transport), serial=serial, profile=profile)


@dataclass(frozen=True)
class Served:
    """A block being served: the block, its server and where a link reaches it."""

    block: VirtualBlock
    server: BlockServer
    address: LinkAddress


@dataclass(frozen=True)
class Connected(Served):
    """A served block and an open link to it."""

    link: BlockLink


@contextlib.contextmanager
def serve(
    block: VirtualBlock,
    transport: Transport,
    speed: float | None = None,
    *,
    tcp_port: int = 0,
    interface: str = "virtual",
    channel: str | None = None,
    node_id: int | None = None,
    bus: Any = None,
) -> Iterator[Served]:
    """Serve ``block`` on ``transport`` until the block of the ``with`` ends.

    Args:
        block: the block (made for this transport: :func:`new_block`).
        transport: ``uart-pty``, ``uart-tcp`` or ``can``.
        speed: device time per wall time (1.0 real time); None: as fast as the link carries.
        tcp_port: ``uart-tcp``: the loopback port (0 picks a free one).
        interface, channel: ``can``: the python-can bus; no channel on ``virtual`` is a new one.
        node_id: ``can``: the block's node-ID (default: its profile's).
        bus: ``can``: a python-can bus already opened (the CLI's bus options) that the block
            serves on instead of ``interface``/``channel``; it is the server's to close.

    Raises:
        ValueError: a transport the block was not made for.
        OSError, can.CanError, ImportError: the port or bus cannot be had (a busy ``tcp_port``,
            no such CAN interface); nothing is left open.
    """
    if wire(transport) != block.link:
        raise ValueError(f"a block made for the {block.link} link cannot be served on {transport}")
    server: BlockServer
    if transport == "uart-pty":
        server = UartBlockServer.pty(block, speed)
        address = LinkAddress("uart", port=server.url)
    elif transport == "uart-tcp":
        server = UartBlockServer.tcp(block, tcp_port, speed)
        address = LinkAddress("uart", port=server.url)
    else:
        node = block.profile.can_node_id if node_id is None else node_id
        if channel is None:
            channel = f"sinsbench-{os.getpid()}-{next(_channels)}"  # a virtual bus of its own
        server = CanBlockServer(block, interface, channel, node, speed, bus=bus)
        address = LinkAddress("canopen", interface=interface, channel=channel, node_id=node)
    try:
        server.start()
    except BaseException:
        with contextlib.suppress(Exception):
            server.stop()
        raise
    try:
        yield Served(block, server, address)
    finally:
        server.stop()


@contextlib.contextmanager
def connect(
    block: VirtualBlock,
    transport: Transport,
    make_link: LinkFactory,
    speed: float | None = None,
    *,
    start_stream: bool = False,
    **where: Any,
) -> Iterator[Connected]:
    """Serve ``block`` (:func:`serve`, ``where`` its keyword arguments: ``tcp_port``,
    ``interface``, ``channel``, ``node_id``, ``bus``) and open ``make_link(address)`` to it; with
    ``start_stream`` the block is made to stream. The link is closed before the server stops."""
    with serve(block, transport, speed, **where) as served:
        link = make_link(served.address)
        link.open()
        try:
            if start_stream:
                link.start_stream()
            yield Connected(served.block, served.server, served.address, link)
        finally:
            link.close()
