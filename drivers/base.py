"""The link interface the drivers implement: :class:`~sinsbench.link.BlockLink` and its types,
defined in :mod:`sinsbench.link` (so the session and the commands type against it without importing
a driver) and named here for the drivers."""

from sinsbench.link import BlockIdentity, BlockLink, LinkAddress, LinkError, LinkStats, ParameterError

__all__ = ["BlockIdentity", "BlockLink", "LinkAddress", "LinkError", "LinkStats", "ParameterError"]
