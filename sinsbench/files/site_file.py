"""Launch-site files (TOML, ``profiles/sites/``) and a scenario's ``[site]`` table → :class:`~sinsbench.core.site.Site`.

Degrees and metres in the file (``latitude_deg``, ``height_m``, ``azimuth_deg``, ``gravity_m_s2``,
``reference_axis``), SI in the :class:`~sinsbench.core.site.Site`. A bad key is a
:class:`~sinsbench.errors.ConfigError` naming the file and the key (exit 3).
"""

from __future__ import annotations

from pathlib import Path

from sinsbench.core.site import Site
from sinsbench.core.units import DEG
from sinsbench.errors import ConfigError
from sinsbench.files.resources import find_profile
from sinsbench.files.tomlcheck import Table, load_toml

__all__ = ["load_site", "read_site"]


def read_site(t: Table) -> Site:
    """A site from a ``[site]`` table or a site file's top level."""
    lat = t.number("latitude_deg", lo=-90.0, hi=90.0, unit="°")
    height = t.number("height_m", 0.0, lo=-500.0, hi=10000.0, unit="m")
    az = t.number("azimuth_deg", None, lo=-360.0, hi=360.0, unit="°")
    ref = t.axis("reference_axis", "+X")
    g = t.number("gravity_m_s2", None, lo=9.7, hi=9.9, unit="m/s²")
    given = t.has("reference_axis")  # none: the session takes the pose's most horizontal body axis
    return Site(lat * DEG, height, None if az is None else az * DEG, ref, g, reference_axis_given=given)


def load_site(path: str | Path) -> Site:
    """A site file (``profiles/sites/*.toml``), by path or shipped name; its height (or its
    surveyed gravity) is required, never assumed 0 m."""
    p = find_profile("sites", str(path))
    t = Table(load_toml(p), str(p))
    t.string("name", "")
    t.string("description", "")
    site = read_site(t)
    t.finish()
    if not t.has("height_m") and not t.has("gravity_m_s2"):
        raise ConfigError(f"{p}: key 'height_m' is missing (or give gravity_m_s2): a site's height is not assumed 0 m")
    return site
