"""The identify step of a session: the block's identity checked against the profile (by what the
ICD fixes: name, LSBs, the objects and, on CANopen, the TPDO mapping; :mod:`.identity`), its lab set
and 0x2300 as it is read (kept for the rollback), the record's meta and ``coefficients-before``."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from sinsbench import __version__
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.link import BlockIdentity
from sinsbench.session.context import SessionContext
from sinsbench.session.identity import check_identity, check_mapping, probe_layout, read_identity
from sinsbench.session.records import session_meta

__all__ = ["Identified", "identify", "write_meta"]


@dataclass(frozen=True)
class Identified:
    """What the identify step read: the block's identity and 0x2300 as it was (corrections, stamp,
    apply flag), what the write-back puts back on a failure."""

    identity: BlockIdentity
    previous: tuple[Corrections, int, int]


def identify(ctx: SessionContext, link_info: dict[str, Any]) -> Identified:
    """Read and check who the block is; fill in ``ctx.dt`` and ``ctx.lab`` (and the stream's) and
    the view's identity. Raises :class:`~sinsbench.session.identity.WrongDeviceError` for a block
    that is not the profile's."""
    ctx.phase("identify", "reading the block's identity and coefficient set")
    link, p = ctx.link, ctx.profile
    can = link.has_pdo_mapping
    mapping = None
    ident = read_identity(link.identity)
    check_identity(ident, p)
    probe_layout(link.read, can, link.od)
    if can:
        mapping = link.read_mapping()
        check_mapping(mapping, link.od)
    view = ctx.view
    view.identity = asdict(ident)
    view.rate_hz = float(ident.rate_hz)
    view.wander_spec = p.noise.wander.text()
    ctx.dt = ctx.stream.dt = 1.0 / ident.rate_hz
    lab = ctx.lab = ctx.stream.lab = _ram_set(ctx, ident)
    if lab.crc32() != ident.coefficient_crc:
        ctx.event(
            "warning",
            message=f"the coefficients read (CRC 0x{lab.crc32():08X}) are not the "
            f"stored set (0x{ident.coefficient_crc:08X}): RAM was changed since the last store",
        )
    previous = link.read_corrections()
    if mapping is not None:
        link.read_layout(mapping)  # CANopen: the TPDO mapping checked above, before the stream starts
    ctx.link_info, ctx.identity = link_info, ident
    write_meta(ctx)
    if ctx.record is not None:
        ctx.record.coefficients("before", lab, *previous)
    ctx.event("identity", **asdict(ident))
    return Identified(ident, previous)


def _ram_set(ctx: SessionContext, ident: BlockIdentity) -> CoefficientSet:
    """The block's RAM set: as the command's opening read it (``ctx.opened_ram``) when that was in
    this power-up, else read now (a block that restarted since reloaded its RAM from the stored bank)."""
    opened = ctx.opened_ram
    if opened is not None and opened.power_on == int(ident.power_on_count):
        return opened.coefficients
    return ctx.link.read_coefficients()


def write_meta(ctx: SessionContext) -> None:
    """The record's ``meta.json`` (again after the settle when the pose chose the site's reference axis)."""
    if ctx.record is not None and ctx.identity is not None:
        ctx.record.meta(
            session_meta(
                __version__,
                ctx.link_info,
                ctx.profile.path,
                ctx.site,
                asdict(ctx.config),
                asdict(ctx.identity),
                [q.to_dict() for q in ctx.link.layout],
                ctx.profile.noise.wander.to_dict(),
            )
        )
