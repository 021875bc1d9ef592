"""What the subcommands share: exit codes, link and site options, opening a link."""

from __future__ import annotations

import argparse
import math
from typing import Any

from ..attitude import parse_axis
from ..device_profile import DeviceProfile, load_profile
from ..scenarios import load_site
from ..site import Site
from ..units import DEG

EXIT_OK = 0
"""Done (a session: corrections written and verified)."""
EXIT_USAGE = 2
"""Bad arguments or data."""
EXIT_CONFIG = 3
"""A missing or malformed file (profile, site, scenario)."""
EXIT_LINK = 4
"""The link could not be opened or failed (a session: status link-error)."""
EXIT_NOGO = 5
"""A session's review said NO-GO: nothing was written."""
EXIT_ABORTED = 6
"""A session was aborted (Ctrl-C, no confirmation, a block never still): nothing was written."""
EXIT_REPLAY = 7
"""A replay was refused (truncated or tampered record) or did not reproduce the corrections."""
EXIT_BLOCK = 8
"""The device on the link is not the block the profile describes."""
EXIT_UNVERIFIED = 9
"""A write-back could not be verified and neither could its rollback: the block applies nothing
(0x2300 sub 8 = 0) or its state is unknown (session status unverified)."""

STATUS_EXIT = {
    "written": EXIT_OK,
    "no-go": EXIT_NOGO,
    "aborted": EXIT_ABORTED,
    "link-error": EXIT_LINK,
    "unverified": EXIT_UNVERIFIED,
}


class LinkUnavailableError(Exception):
    """A link the command was asked to use cannot be opened."""


def add_link_options(p: argparse.ArgumentParser, required: bool = True) -> None:
    """``--link uart --port URL`` or ``--link canopen --interface NAME --channel NAME [--node-id N]``."""
    g = p.add_argument_group("link")
    g.add_argument("--link", choices=("uart", "canopen"), required=required, help="how the block is connected")
    g.add_argument("--port", help="UART: a pyserial URL or device (/dev/ttyUSB0, socket://127.0.0.1:PORT)")
    g.add_argument("--baudrate", type=int, help="UART line rate (default: the profile's, 921600)")
    g.add_argument(
        "--interface", help="CANopen: python-can interface (socketcan, pcan, ...; default: python-can's config)"
    )
    g.add_argument("--channel", help="CANopen: python-can channel (can0, vcan0, ...; default: python-can's config)")
    g.add_argument("--bitrate", type=int, help="CANopen bit rate (default: the profile's, 1 Mbit/s)")
    g.add_argument("--node-id", type=lambda x: int(x, 0), help="CANopen node-ID (default: the profile's, 0x20)")
    p.add_argument("--profile", default="sins-r1", help="device profile name or file (default: the shipped SINS-R1)")


def add_site_options(p: argparse.ArgumentParser) -> None:
    """``--site FILE`` or ``--lat --alt --azimuth [--gravity] [--azimuth-axis]`` (degrees, metres)."""
    g = p.add_argument_group("site")
    g.add_argument("--site", help="site file (profiles/sites/*.toml) or shipped site name")
    g.add_argument("--lat", type=float, help="geodetic latitude, degrees")
    g.add_argument("--alt", type=float, help="height, metres")
    g.add_argument(
        "--azimuth",
        type=float,
        help="surveyed azimuth of the reference axis, degrees from true north (omit to gyrocompass)",
    )
    g.add_argument("--gravity", type=float, help="local gravity, m/s² (default: WGS-84 normal gravity)")
    g.add_argument("--azimuth-axis", help="body axis the azimuth refers to: +X, -Y, ... (default +X)")


def site_from_args(args: argparse.Namespace, default: Site | None = None) -> Site:
    """The site the options describe; ValueError for conflicting or missing ones."""
    manual = [x is not None for x in (args.lat, args.alt, args.azimuth, args.gravity, args.azimuth_axis)]
    if args.site and any(manual):
        raise ValueError("give either --site or --lat/--alt/--azimuth/--gravity/--azimuth-axis, not both")
    if args.site:
        return load_site(args.site)
    if args.lat is None:
        if default is not None and not any(manual):
            return default
        raise ValueError("the site is needed: --site FILE, or --lat (and --alt, --azimuth)")
    if not -90.0 <= args.lat <= 90.0:
        raise ValueError(f"--lat {args.lat} is outside [-90, 90] degrees")
    axis = parse_axis(args.azimuth_axis) if args.azimuth_axis else parse_axis("+X")
    return Site(
        math.radians(args.lat),
        args.alt or 0.0,
        None if args.azimuth is None else args.azimuth * DEG,
        axis,
        args.gravity,
    )


def open_link(args: argparse.Namespace, profile: DeviceProfile) -> tuple[Any, dict[str, Any]]:
    """Open the link the options name; (link, description for the record)."""
    from drivers.base import LinkError
    from drivers.canopen_link import CanopenLink
    from drivers.uart import UartLink

    if args.link == "uart":
        if args.interface or args.channel or args.node_id is not None or args.bitrate:
            raise ValueError("--interface/--channel/--node-id/--bitrate are CANopen options; this is --link uart")
        if not args.port:
            raise ValueError("--link uart needs --port (a device such as /dev/ttyUSB0, or socket://HOST:PORT)")
        link = UartLink(
            args.port,
            args.baudrate or profile.uart_baudrate,
            profile.uart_reply_timeout_s,
            profile.uart_retries,
            profile.od(uart=True),
        )
        info = {"kind": "uart", "port": args.port}
    else:
        if args.port or args.baudrate:
            raise ValueError("--port/--baudrate are UART options; this is --link canopen")
        link = CanopenLink(
            args.interface,
            args.channel,
            args.node_id or profile.can_node_id,
            args.bitrate or profile.can_bitrate,
            profile.can_sdo_timeout_s,
            heartbeat_factor=profile.can_heartbeat_factor,
        )
        info = {
            "kind": "canopen",
            "interface": args.interface,
            "channel": args.channel,
            "node_id": args.node_id or profile.can_node_id,
        }
    try:
        link.open()
    except LinkError as exc:
        raise LinkUnavailableError(str(exc)) from None
    return link, info


def profile_from_args(args: argparse.Namespace) -> DeviceProfile:
    return load_profile(args.profile)
