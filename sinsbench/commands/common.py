"""What the subcommands share: the exit codes of statuses and errors, link and site options, opening a link.

The CLI is the composition root: :func:`make_link` is where a driver (``drivers/``) is chosen and
built from a :class:`~sinsbench.link.LinkAddress` and the device profile; nothing else in
``sinsbench`` imports ``drivers``.

Exceptions end a command with the exit code of their type (:func:`error_exit`). Importing this
module and the argument types is light (no numpy, rich, python-can or canopen): a command's
``--help`` builds its parser from them, and what opens a link or reads a file imports its parts
when it runs."""

from __future__ import annotations

import argparse
import contextlib
import errno
import io
import math
import os
import stat
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sinsbench.core.units import DEG
from sinsbench.errors import (
    EXIT_ABORTED,
    EXIT_CONFIG,
    EXIT_LINK,
    EXIT_NOGO,
    EXIT_OK,
    EXIT_ROLLED_BACK,
    EXIT_UNVERIFIED,
    EXIT_USAGE,
    FileError,
    LinkError,
    LinkUnavailableError,
    SinsbenchError,
    UsageError,
    VerifyError,
)

if TYPE_CHECKING:
    from sinsbench.core.site import Site
    from sinsbench.files.device_profile import DeviceProfile
    from sinsbench.link import BlockLink, LinkAddress
    from sinsbench.session.write_repair import RamSet, Repair

__all__ = ["ERROR_EXITS", "STATUS_EXIT", "error_exit"]

NETWORK_CAN_INTERFACES = frozenset({"udp_multicast", "socketcand"})
"""python-can interfaces that carry CAN over a network: refused, and never probed by ``ports``."""

STATUS_EXIT = {
    "written": EXIT_OK,
    "no-go": EXIT_NOGO,
    "aborted": EXIT_ABORTED,
    "link-error": EXIT_LINK,
    "unverified": EXIT_UNVERIFIED,
    "rolled-back": EXIT_ROLLED_BACK,
}
"""A session's status (``result.json``) → the command's exit code."""

ERROR_EXITS: dict[type[BaseException], tuple[int, str]] = {
    FileNotFoundError: (EXIT_CONFIG, ""),
    FileExistsError: (EXIT_CONFIG, ""),
    ValueError: (EXIT_USAGE, ""),
}
"""Python's own exceptions that are expected failures → (exit code, words before the message).
The tree of :mod:`sinsbench.errors` is not listed: each of its classes carries its own code and
words (``exit_code``, ``lead``), which :func:`error_exit` reads."""


def error_exit(exc: BaseException | type[BaseException]) -> tuple[int, str] | None:
    """(exit code, the words the CLI puts before the message) of an exception or exception type,
    by type alone: a :class:`~sinsbench.errors.SinsbenchError`'s class attributes ``exit_code``
    and ``lead`` (inherited from its family: a ``ConfigError`` is a ``FileError``, 3, before it is
    a ``ValueError``), else the first of its bases in :data:`ERROR_EXITS`; None for one that is
    not an expected failure (a bug: the CLI lets its traceback show)."""
    cls = exc if isinstance(exc, type) else type(exc)
    if issubclass(cls, SinsbenchError):
        return None if cls.exit_code is None else (cls.exit_code, cls.lead)
    for base in cls.__mro__:
        if base in ERROR_EXITS:
            return ERROR_EXITS[base]
    return None


def number(lo: float, hi: float, unit: str = "", lo_open: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: a finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``).
    argparse names the option in its message and exits 2 (usage) before anything is opened."""
    u = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number{(' of ' + unit) if unit else ''}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number{(' of ' + unit) if unit else ''}")
        if v < lo or v > hi or (lo_open and v == lo):
            raise argparse.ArgumentTypeError(f"{v:g}{u} is outside {'(' if lo_open else '['}{lo:g}, {hi:g}]{u}")
        return v

    return parse


def integer(lo: int, hi: int, what: str = "") -> Callable[[str], int]:
    """An argparse ``type``: an integer (decimal or ``0x`` hex) in ``[lo, hi]``."""

    def parse(text: str) -> int:
        try:
            v = int(text, 0)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is outside [{lo}, {hi}]{(' (' + what + ')') if what else ''}")
        return v

    return parse


def body_axis(text: str) -> str:
    """An argparse ``type``: a signed body axis name (``+X``, ``-Z``, ``Y``), checked by the rule of
    :func:`sinsbench.core.attitude.parse_axis` (without importing numpy to parse a command line)."""
    s = text.strip().upper()
    name = s.lstrip("+-")
    if name not in ("X", "Y", "Z") or len(s) - len(name) > 1:
        raise argparse.ArgumentTypeError(f"not a body axis: {text!r} (expected one of +X, -X, +Y, -Y, +Z, -Z)")
    return text


def _path_refusal(text: str, folder: bool | None) -> str | None:
    """Why ``text`` cannot be the path of a file (``folder`` False), a folder (True) or either
    (None), or None when it can.
    A path that does not exist is not refused here (a shipped name, a file or folder to be made)."""
    if not text:
        return "is empty: no path"
    try:
        mode = os.stat(text).st_mode
    except ValueError:  # an embedded NUL
        return "has a NUL character in it"
    except OSError as exc:
        if exc.errno in (errno.ENOENT, errno.ENOTDIR):
            return None
        if exc.errno == errno.ENAMETOOLONG:
            return f"is {len(text)} characters long: too long a path for this system (a name is at most 255 bytes)"
        return f"cannot be looked at: {exc.strerror or exc}"
    if stat.S_ISDIR(mode):
        return None if folder in (True, None) else "is a folder, not a regular file"
    if stat.S_ISREG(mode):
        return None if folder in (False, None) else "is a file, not a folder"
    kind = (
        "a FIFO" if stat.S_ISFIFO(mode)
        else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
        else "a socket" if stat.S_ISSOCK(mode)
        else "something"
    )
    return f"is {kind}, not a {'folder' if folder else 'regular file'}"


class _PathArgument(argparse.Action):
    """An argparse action for a path argument, checked as it is parsed (before anything is read
    or opened): a refusal is a :class:`~sinsbench.errors.FileError` (exit 3) naming the option."""

    folder: bool | None = False
    """True: a folder; False: a regular file; None: either."""

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: str | None = None
    ) -> None:
        for text in values if isinstance(values, list) else [values]:
            if not isinstance(text, str):  # an optional positional not given: its default
                continue
            why = _path_refusal(text, folder=self.folder)
            if why is not None:
                raise FileError(f"{option or self.metavar or self.dest} {_shown(text)}: {why}")
        setattr(namespace, self.dest, values)


class FilePath(_PathArgument):
    """``action=FilePath``: a file's path (or a shipped name), refused when it is empty, too long
    for the system, or names something that is not a regular file (a folder, a FIFO, a device
    such as ``/dev/zero``: reading one would hang or never end)."""


class FileOrFolderPath(_PathArgument):
    """``action=FileOrFolderPath``: a file or a folder (a record, or a scenario file), refused when
    it is empty, too long for the system, or names something that is neither (a FIFO, a device)."""

    folder = None


class FolderPath(_PathArgument):
    """``action=FolderPath``: a folder's path (it need not exist yet), refused when it is empty,
    too long for the system, or names something that is not a folder."""

    folder = True


def _shown(text: str, most: int = 60) -> str:
    """``text`` quoted for a message, a long one cut in the middle."""
    return repr(text) if len(text) <= most else repr(text[: most // 2] + "…" + text[-most // 2 :])


NODE_IDS = (1, 127)
"""CANopen node-IDs a block may have (CiA 301; the ICD's default is 0x20)."""
BAUDRATES = (1200, 20_000_000)
"""UART line rates accepted, bit/s (as the profile's ``uart.baudrate``)."""
BITRATES = (10_000, 1_000_000)
"""CAN bit rates accepted, bit/s (CiA 301: 10 kbit/s to 1 Mbit/s; as the profile's ``canopen.bitrate``)."""
HEIGHT_M = (-500.0, 10_000.0)
"""Site heights accepted, m (as a site file's ``height_m``)."""
GRAVITY_M_S2 = (9.7, 9.9)
"""Local gravity accepted, m/s² (everywhere on Earth's surface lies inside)."""


def add_link_options(p: argparse.ArgumentParser, required: bool = True) -> None:
    """``--link uart --port URL`` or ``--link canopen`` with python-can's own bus options
    (:func:`add_can_bus_options`) and ``[--node-id N]``."""
    g = p.add_argument_group("link")
    g.add_argument("--link", choices=("uart", "canopen"), required=required, help="how the block is connected")
    g.add_argument("--port", help="UART: a pyserial URL or device (/dev/ttyUSB0, socket://127.0.0.1:PORT)")
    g.add_argument(
        "--baudrate", type=integer(*BAUDRATES, "bit/s"), help="UART line rate (default: the profile's, 921600)"
    )
    g.add_argument(
        "--node-id",
        type=integer(*NODE_IDS, "the CANopen node-IDs of CiA 301"),
        help="CANopen node-ID, 1–127 (default: the profile's, 0x20)",
    )
    add_can_bus_options(p)
    add_profile_option(p)


PROFILE_HELP = "device profile name or file (default: the shipped SINS-R1)"


def add_profile_option(p: argparse.ArgumentParser, help_text: str = PROFILE_HELP) -> None:
    """``--profile NAME|FILE`` (default ``sins-r1``, the shipped profile); ``help_text`` may say
    what the command takes from it."""
    p.add_argument("--profile", default="sins-r1", action=FilePath, help=help_text)


CAN_BUS_OPTIONS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing", "bus_kwargs")
"""The namespace keys of python-can's bus options (absent from the namespace when not given)."""


def add_can_bus_options(p: argparse.ArgumentParser) -> None:
    """python-can's own bus options, through :func:`can.cli.add_bus_arguments`: ``-i/--interface``,
    ``-c/--channel``, ``-b/--bitrate``, ``--fd``, ``--data-bitrate``, ``--timing``, ``--bus-kwargs``.
    What is not given comes from python-can's configuration (``~/can.conf``, ``~/.canrc``,
    ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE``/``CAN_CONFIG``; ``--bus-kwargs
    config_context=NAME`` reads the section ``[NAME]`` instead of ``[default]``). ``--bitrate``
    keeps the CiA 301 range check (10 kbit/s to 1 Mbit/s); ``--timing`` does not print to stdout
    (python-can's action does, which would break ``--json``)."""
    from can.cli import add_bus_arguments

    add_bus_arguments(p, group_title="CAN bus (python-can's own options; default: python-can's configuration)")
    for a in p._actions:
        if a.dest == "bitrate":
            a.type = integer(*BITRATES, "bit/s")
            a.help = "CAN bit rate, bit/s (default: python-can's configuration, else the profile's, 1 Mbit/s)"
        elif a.dest == "interface":
            # python-can's choices would make an unknown name argparse's exit 2 before the other
            # options and files are checked; it is a link that cannot be opened (exit 4), named
            a.choices = None
            a.metavar = "INTERFACE"
            a.help = (
                "python-can interface: socketcan, pcan, kvaser, vector, ixxat, slcan, virtual, ... (any python-can "
                "knows; the network ones, udp_multicast and socketcand, are refused)"
            )
        elif a.dest == "channel":
            a.help = "python-can channel: can0, vcan0, PCAN_USBBUS1, 0, ..."
        elif a.dest == "timing":
            a.__class__ = _quiet_timing_action()


def _quiet_timing_action() -> type[argparse.Action]:
    from can.cli import _BitTimingAction  # python-can's own parser of --timing; it prints what it parsed

    class QuietTiming(_BitTimingAction):
        def __call__(self, *args: Any, **kwargs: Any) -> None:
            with contextlib.redirect_stdout(io.StringIO()):
                super().__call__(*args, **kwargs)

    return QuietTiming


def can_options_given(args: argparse.Namespace) -> list[str]:
    """The python-can bus options on the command line (``--interface``, ...)."""
    return ["--" + k.replace("_", "-") for k in CAN_BUS_OPTIONS if k in args]


@dataclass(frozen=True)
class CanBus:
    """The CAN bus the options and python-can's configuration name, resolved before it is opened.

    Attributes:
        interface, channel: python-can's interface and channel.
        bitrate: the bit rate, bit/s (``--timing``'s, ``--bitrate``, the configuration's or the
            profile's, in that order).
        configured: the keys python-can's configuration supplied (empty: all from the command line).
        extra: what :func:`can.cli.create_bus_from_namespace` is given beyond the namespace (the
            profile's bit rate when neither the options nor the configuration name one).
    """

    interface: str
    channel: Any
    bitrate: int
    configured: tuple[str, ...]
    extra: dict[str, Any]

    def describe(self) -> str:
        src = f" (from python-can's configuration: {', '.join(self.configured)})" if self.configured else ""
        return f"{self.interface} channel {self.channel!r} at {self.bitrate / 1e3:g} kbit/s{src}"


def resolve_can_bus(args: argparse.Namespace, default_bitrate: int) -> CanBus:
    """The bus the options name, python-can's configuration filling in what they do not;
    LinkUnavailableError (exit 4) when there is none; ValueError (exit 2) when it is a network
    CAN interface (CAN over UDP or TCP: sinsbench talks to a block on a local bus only), or its
    bit rate is out of range."""
    import can

    given = {k: getattr(args, k) for k in CAN_BUS_OPTIONS[:-1] if k in args}
    kwargs = dict(getattr(args, "bus_kwargs", None) or {})
    context = kwargs.pop("config_context", None)

    def named_by(key: str) -> str:
        """Where the value of ``key`` came from, for a message."""
        if key in kwargs:
            return "--bus-kwargs"
        return f"--{key.replace('_', '-')}" if key in given else "python-can's configuration"

    try:
        cfg = can.util.load_config(config={**given, **kwargs}, context=context)
    except can.CanInterfaceNotImplementedError:
        wanted = {**given, **kwargs}.get("interface")
        if wanted is None:  # a link that cannot be opened: exit 4, as before
            raise LinkUnavailableError(
                "no CAN interface: give --interface and --channel (-i, -c), or name them in python-can's "
                "configuration (~/can.conf or ~/.canrc, section [default], or CAN_INTERFACE and CAN_CHANNEL)"
            ) from None
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise LinkUnavailableError(
            f"{named_by('interface')}: cannot open CAN interface {wanted!r}: python-can has no such interface "
            f"(it has {known})"
        ) from None
    except (ValueError, TypeError) as exc:
        raise ValueError(f"python-can's configuration: {exc}") from None
    keys = ("interface", "channel", "bitrate", "timing")
    configured = tuple(k for k in keys if cfg.get(k) is not None and k not in given)
    iface = str(cfg["interface"])
    if iface in NETWORK_CAN_INTERFACES:
        raise ValueError(
            f"{named_by('interface')} names {iface!r}, which carries CAN over a network: sinsbench talks to a "
            "block on a local bus only (socketcan, pcan, kvaser, vector, ..., or virtual)"
        )
    extra: dict[str, Any] = {}
    timing = cfg.get("timing")
    if timing is not None:
        if not isinstance(timing, (can.BitTiming, can.BitTimingFd)):
            raise UsageError(
                f"{named_by('timing')} gives timing={timing!r}, which is no bit timing: give it with --timing "
                "(f_clock=... brp=... tseg1=... tseg2=... sjw=...)"
            )
        bitrate = int(timing.nom_bitrate if isinstance(timing, can.BitTimingFd) else timing.bitrate)
    elif cfg.get("bitrate") is not None:
        try:
            bitrate = int(cfg["bitrate"])
        except (TypeError, ValueError):
            why = f"{named_by('bitrate')} gives bitrate={cfg['bitrate']!r}: not a whole number of bit/s"
            raise UsageError(why) from None
    else:
        bitrate = default_bitrate
        extra["bitrate"] = default_bitrate
    if not BITRATES[0] <= bitrate <= BITRATES[1]:
        where = f"{named_by('timing')}'s bit timing" if timing is not None else named_by("bitrate")
        raise ValueError(f"{where} gives {bitrate} bit/s, outside the CiA 301 range [{BITRATES[0]}, {BITRATES[1]}]")
    return CanBus(iface, cfg.get("channel"), bitrate, configured, extra)


def create_can_bus(args: argparse.Namespace, bus: CanBus) -> Any:
    """Open the bus the options name (:func:`can.cli.create_bus_from_namespace`, the profile's bit
    rate added when nothing names one); python-can's error as a ``can.CanError``."""
    import can
    from can.cli import create_bus_from_namespace

    try:
        return create_bus_from_namespace(args, **bus.extra)
    except argparse.ArgumentError as exc:  # python-can wraps the interface's own error
        cause = exc.__cause__
        raise can.CanInitializationError(str(cause) if cause is not None else str(exc)) from cause


def add_site_options(p: argparse.ArgumentParser) -> None:
    """``--site FILE`` or ``--lat --alt --azimuth [--gravity] [--azimuth-axis]`` (degrees, metres)."""
    g = p.add_argument_group("site")
    g.add_argument("--site", action=FilePath, help="site file (profiles/sites/*.toml) or shipped site name")
    g.add_argument("--lat", type=number(-90.0, 90.0, "°"), help="geodetic latitude, degrees (-90..90)")
    g.add_argument(
        "--alt",
        type=number(*HEIGHT_M, "m"),
        help="ellipsoidal height, metres (-500..10000); with --lat, this or --gravity is required",
    )
    g.add_argument(
        "--azimuth",
        type=number(-360.0, 360.0, "°"),
        help="surveyed azimuth of the reference axis, degrees from true north, wrapped to 0..360 (omit to gyrocompass)",
    )
    g.add_argument(
        "--gravity", type=number(*GRAVITY_M_S2, "m/s²"), help="local gravity, m/s² (default: WGS-84 normal gravity)"
    )
    g.add_argument(
        "--azimuth-axis",
        type=body_axis,
        help="body axis the azimuth refers to: +X, -Y, ... (default: the pose's most horizontal body axis)",
    )


def site_from_args(args: argparse.Namespace, default: Site | None = None) -> Site:
    """The site the options describe; ValueError for conflicting or missing ones.

    Nothing is assumed: with ``--lat`` the height (``--alt``) or the surveyed gravity
    (``--gravity``) is required, since normal gravity falls by 0.31 mg per 1000 m (a missing
    height taken as 0 m at a 1200 m site is a 0.37 mg vertical error). The azimuth is wrapped to
    [0°, 360°)."""
    from sinsbench.core.attitude import parse_axis
    from sinsbench.core.site import Site
    from sinsbench.files.site_file import load_site

    manual = [x is not None for x in (args.lat, args.alt, args.azimuth, args.gravity, args.azimuth_axis)]
    if args.site and any(manual):
        raise UsageError("give either --site or --lat/--alt/--azimuth/--gravity/--azimuth-axis, not both")
    if args.site:
        return load_site(args.site)
    if args.lat is None:
        if default is not None and not any(manual):
            return default
        raise UsageError(
            "the site is needed: --site FILE, or --lat DEG with --alt M (or --gravity M_S2) [--azimuth DEG]"
        )
    if args.alt is None and args.gravity is None:
        raise UsageError(
            "--lat needs the site's height, --alt M (or its surveyed gravity, --gravity M_S2): a missing height "
            "is not taken as 0 m (normal gravity changes by 0.31 mg per 1000 m of height)"
        )
    axis = parse_axis(args.azimuth_axis or "+X")  # none named: the session takes the pose's most horizontal
    return Site(
        math.radians(args.lat),
        0.0 if args.alt is None else args.alt,
        None if args.azimuth is None else (args.azimuth % 360.0) * DEG,
        axis,
        args.gravity,
        reference_axis_given=bool(args.azimuth_axis),
    )


def stream_budget(link: Any, bitrate: int) -> Any:
    """The bus load of the block's stream (:class:`sinsbench.protocol.bus_budget.BusLoad`), from
    what the block says: its TPDO mappings (the TPDO mapping objects, the mapped bits give each frame's
    length), its sample rate and heartbeat period, at ``bitrate``."""
    from sinsbench.protocol.bus_budget import stream_load
    from sinsbench.protocol.od import HEARTBEAT, TPDO_MAPPING

    dlcs = []
    for index in range(TPDO_MAPPING, TPDO_MAPPING + link.od.tpdo_count):
        count = int(link.read(index, 0))
        bits = sum(int(link.read(index, k)) & 0xFF for k in range(1, count + 1))
        if count:
            dlcs.append((bits + 7) // 8)
    rate_hz = float(link.read(*link.od.objects.rate))
    heartbeat_s = int(link.read(HEARTBEAT, 0)) / 1000.0
    return stream_load(dlcs, rate_hz, bitrate, heartbeat_s or None)


def make_link(
    address: LinkAddress, profile: DeviceProfile, reply_timeout_s: float | None = None, **driver_kw: Any
) -> BlockLink:
    """The driver for ``address`` (not opened), set up from the device profile: its EDS (the
    link's object dictionary, on CANopen also the canopen stack's), line or bit rate, node-ID,
    reply timeout, retries, heartbeat factor. What ``address`` names wins over the profile;
    ``reply_timeout_s`` over the profile's timeout (a virtual block in this process shares the CPU:
    ``sinsbench.sim.uart_server.IN_PROCESS_REPLY_TIMEOUT_S``); ``driver_kw``, in the driver's own
    argument names (``reply_timeout``, ``sdo_timeout``, ``retries``, ...), over both.

    This is the composition root's one place that imports ``drivers``."""
    from sinsbench.drivers.canopen_link import CanopenLink
    from sinsbench.drivers.uart import UartLink
    from sinsbench.files.eds import load_od

    if address.kind == "uart":
        if address.port is None:
            raise ValueError("a UART link needs a port")
        uart: dict[str, Any] = {
            "baudrate": address.baudrate or profile.uart_baudrate,
            "reply_timeout": profile.uart_reply_timeout_s if reply_timeout_s is None else reply_timeout_s,
            "retries": profile.uart_retries,
            "od": profile.od(uart=True),
        }
        return UartLink(address.port, **{**uart, **driver_kw})
    node_id = address.node_id or profile.can_node_id
    can: dict[str, Any] = {
        "node_id": node_id,
        "bitrate": address.bitrate or profile.can_bitrate,
        "sdo_timeout": profile.can_sdo_timeout_s if reply_timeout_s is None else reply_timeout_s,
        "heartbeat_factor": profile.can_heartbeat_factor,
        "od": load_od(profile.eds, node_id, objects=profile.objects),  # the profile's own object map
    }
    return CanopenLink(address.interface, address.channel, **{**can, **driver_kw})


def link_address(args: argparse.Namespace, profile: DeviceProfile) -> tuple[LinkAddress, CanBus | None]:
    """The link the options name, and on CANopen the bus python-can's options and configuration
    name (resolved once); UsageError for options of the other link or a missing port."""
    from sinsbench.link import LinkAddress

    if args.link == "uart":
        if can_options_given(args) or args.node_id is not None:
            given = ", ".join([*can_options_given(args), *(["--node-id"] if args.node_id is not None else [])])
            raise UsageError(f"{given}: CANopen options; this is --link uart")
        if not args.port:
            raise UsageError("--link uart needs --port (a device such as /dev/ttyUSB0, or socket://HOST:PORT)")
        return LinkAddress("uart", port=args.port, baudrate=args.baudrate), None
    if args.port or args.baudrate:
        raise UsageError("--port/--baudrate are UART options; this is --link canopen")
    bus = resolve_can_bus(args, profile.can_bitrate)
    address = LinkAddress(
        "canopen", interface=bus.interface, channel=bus.channel, node_id=args.node_id, bitrate=bus.bitrate
    )
    return address, bus


@dataclass(frozen=True)
class OpenedBlock:
    """A block just opened and checked (:func:`open_block`): the link, its description for the
    record, and the RAM set the write journal's check read (after any repair; None: not read),
    which a countdown's identify takes instead of reading it again."""

    link: BlockLink
    info: dict[str, Any]
    ram: RamSet | None


def open_link(
    args: argparse.Namespace, profile: DeviceProfile, budget: bool = False
) -> tuple[BlockLink, dict[str, Any]]:
    """Open the link the options name and check the block (:func:`open_block`); (link, description
    for the record)."""
    opened = open_block(args, profile, budget)
    return opened.link, opened.info


def open_block(args: argparse.Namespace, profile: DeviceProfile, budget: bool = False) -> OpenedBlock:
    """Open the link the options name, and before anything else find and put right an interrupted
    write (:func:`check_writes`). With ``budget``, a CAN bus that cannot carry the block's stream
    is refused once the link is open, before anything else is done
    (:class:`~sinsbench.protocol.bus_budget.BusBudgetError`, exit 2, with the figure:
    :func:`stream_budget`)."""
    address, bus = link_address(args, profile)
    driver_kw: dict[str, Any] = {}
    if bus is not None:  # python-can opens the bus the options and its configuration name
        driver_kw["bus_factory"] = lambda: create_can_bus(args, bus)
    link = make_link(address, profile, **driver_kw)
    try:
        link.open()
    except LinkError as exc:
        raise LinkUnavailableError(str(exc)) from None
    info = address.info(profile.can_node_id)
    if budget and address.kind == "canopen":
        from sinsbench.protocol.bus_budget import check_stream_fits

        try:
            load = stream_budget(link, address.bitrate or profile.can_bitrate)
            info["bus_load_worst"] = round(load.share_worst, 4)
            check_stream_fits(load)
        except BaseException:
            link.close()
            raise
    try:
        repair = _repair(link, strict=vars(args).get("command") == "countdown")
    except BaseException:
        link.close()
        raise
    if repair.said:
        info["write_repair"] = _said(repair)
    return OpenedBlock(link, info, repair.ram)


def check_writes(link: BlockLink, strict: bool = False) -> dict[str, str] | None:
    """Before anything else on a block just opened: find and put right an interrupted write
    (:func:`sinsbench.session.write_repair.check_block`; ``strict``, a countdown, also reloads a RAM
    set the tool did not write) and say it on stderr; what was done (``action``, ``message``) or
    None. A block a countdown needs put right that cannot be is refused (:class:`VerifyError`, exit 9),
    and so is one whose check the link did not let finish while a write is pending in the journal
    (:class:`LinkError`, exit 4; with none pending the countdown goes on and meets the link its own way)."""
    repair = _repair(link, strict)
    return _said(repair) if repair.said else None


def _said(repair: Repair) -> dict[str, str]:
    return {"action": str(repair.action), "message": repair.message}


def _repair(link: BlockLink, strict: bool) -> Repair:
    """:func:`check_writes`, its whole outcome."""
    from rich.console import Console

    from sinsbench.files.write_journal import any_pending
    from sinsbench.session.write_repair import RepairAction, check_block

    repair = check_block(link, strict=strict)
    if not repair.said:
        return repair
    Console(stderr=True, soft_wrap=True).print(f"write journal: {repair.message}", markup=False, highlight=False)
    if strict and repair.action == RepairAction.FAILED:
        raise VerifyError(f"{repair.message}; the countdown does not start on a block it cannot put right")
    if strict and repair.action == RepairAction.UNCHECKED and any_pending():
        # the block could not say who it is, and some block's write is still pending: it may be this one's
        raise LinkError(f"{repair.message}; the countdown does not start on a block whose writes it could not check")
    return repair


def profile_from_args(args: argparse.Namespace) -> DeviceProfile:
    """The profile ``--profile`` names, its EDS read and checked (before any link is opened)."""
    from sinsbench.files.device_profile import load_profile

    profile = load_profile(args.profile)
    profile.od()  # a bad EDS is a ConfigError naming it now, not a driver's failure later
    return profile
