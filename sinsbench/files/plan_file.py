"""Pose-plan files (TOML, ``profiles/plans/``) and built-in plan names → :class:`~sinsbench.core.plan.Plan`.

A plan file lists its dwells in order; angles in degrees and arcseconds, units in the keys::

    name = "launcher-flip"
    description = "the launcher slews 180° in azimuth"
    turn_sigma_arcsec = 2.0        # default resolver 1σ of every turn's angle; absent: estimated
    mount_sigma_arcsec = 10.0      # the bearing's mount to the block, stated: every turn is about the
                                   # block's own axis nearest the commanded one to this 1σ; absent: the
                                   # axis is what the block's gyros measure through the slew

    [[dwell]]
    label = "start"                # the first dwell: where the block stands (no turn)
    stages = 2

    [[dwell]]
    label = "flipped"
    stages = 2
    azimuth_deg = 180.0            # a turn: azimuth_deg (clockwise seen from above, about up),
                                   # elevation_deg (the reference axis raised, about tangent axis 2),
                                   # or turn_deg = [a1, a2, a3] (rotation vector, tangent frame, °)
    turn_sigma_arcsec = 5.0        # this turn's 1σ; or turn_estimated = true

A device profile may state the mount for every plan run with it (``[plan] mount_sigma_arcsec``,
read by :func:`read_mount`, the same check); a plan file's own key overrides it.

A bad key is a :class:`~sinsbench.errors.ConfigError` naming the file and the key (exit 3).
:func:`load_plan` takes a built-in name (:data:`~sinsbench.core.plan.BUILTIN_PLANS`), a shipped
plan's name or a path.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.plan import ARCSEC, BUILTIN_PLANS, Dwell, Plan, builtin_plan
from sinsbench.errors import ConfigError
from sinsbench.files.resources import find_profile
from sinsbench.files.tomlcheck import Table, load_toml

__all__ = ["load_plan", "read_mount", "read_plan"]

MAX_DWELLS = 24
"""Most dwells in a plan file."""
MAX_STAGES_PER_DWELL = 10
"""Most stages in one dwell (the countdown's own bound)."""
MAX_MOUNT_SIGMA_ARCSEC = 36000.0
"""Largest stated 1σ of the bearing's mount (10°): beyond it the mount is not known."""


def _turn(t: Table) -> NDArray[np.float64] | None:
    keys = [k for k in ("turn_deg", "azimuth_deg", "elevation_deg") if t.has(k)]
    if len(keys) > 1:
        raise ConfigError(f"{t.source}: dwell {t.path.rstrip('.')!r} gives {' and '.join(keys)}: give one turn")
    if not keys:
        return None
    if keys[0] == "turn_deg":
        v = t.vector("turn_deg", 3, lo=-180.0, hi=180.0, unit="°")
        if float(np.linalg.norm(v)) > 180.0:
            raise ConfigError(f"{t.source}: key '{t.path}turn_deg' = {list(v)} turns more than 180°")
        if not np.any(v):
            raise ConfigError(
                f"{t.source}: key '{t.path}turn_deg' = {list(v)} does not turn the block: a dwell after the first "
                "is a new pose (more time in the same pose is the dwell's stages)"
            )
        return np.radians(v)
    if keys[0] == "azimuth_deg":
        az = t.number("azimuth_deg", lo=-180.0, hi=180.0, unit="°")
        if az == 0.0:
            raise ConfigError(f"{t.source}: key '{t.path}azimuth_deg' = 0 does not turn the block")
        # azimuth is clockwise from above; a positive rotation about up (tangent axis 3) is counter-clockwise
        return np.array([0.0, 0.0, -math.radians(az)])
    el = t.number("elevation_deg", lo=-90.0, hi=90.0, unit="°")
    if el == 0.0:
        raise ConfigError(f"{t.source}: key '{t.path}elevation_deg' = 0 does not turn the block")
    return np.array([0.0, -math.radians(el), 0.0])


def read_mount(t: Table) -> float | None:
    """The bearing's stated mount to the block, ``mount_sigma_arcsec`` of ``t`` (a plan file, or a
    device profile's ``[plan]``): its 1σ per axis in rad, None where absent; a value that is not a
    number in (0, 36000] ″ is refused naming the file and the key."""
    mount = t.number("mount_sigma_arcsec", None, lo=0.0, hi=MAX_MOUNT_SIGMA_ARCSEC, unit="″")
    if mount is not None and mount <= 0:
        raise ConfigError(
            f"{t.source}: key '{t.path}mount_sigma_arcsec' must be more than 0 "
            "(or absent: the turn's axis is the gyros')"
        )
    return None if mount is None else mount * ARCSEC


def read_plan(doc: Table) -> Plan:
    """A plan from a parsed plan file (module doc)."""
    name = doc.string("name")
    description = doc.string("description", "")
    default_sigma = doc.number("turn_sigma_arcsec", None, lo=0.0, hi=36000.0, unit="″")
    if default_sigma is not None and default_sigma <= 0:
        raise ConfigError(f"{doc.source}: key 'turn_sigma_arcsec' must be more than 0 (or absent: estimated)")
    mount = read_mount(doc)
    dwells_t = doc.tables("dwell")
    doc.finish()
    if not dwells_t:
        raise ConfigError(f"{doc.source}: no [[dwell]]: a plan needs at least one")
    if len(dwells_t) > MAX_DWELLS:
        raise ConfigError(f"{doc.source}: {len(dwells_t)} dwells; at most {MAX_DWELLS}")
    dwells = []
    for i, t in enumerate(dwells_t):
        label = t.string("label", f"pose {i + 1}")
        stages = t.integer("stages", lo=1, hi=MAX_STAGES_PER_DWELL)
        turn = _turn(t)
        estimated = t.has("turn_estimated") and t.data["turn_estimated"] is True
        if t.has("turn_estimated") and not isinstance(t.data["turn_estimated"], bool):
            raise ConfigError(f"{t.source}: key '{t.path}turn_estimated' must be true or false")
        t.used.add("turn_estimated")
        sigma = t.number("turn_sigma_arcsec", None, lo=0.0, hi=36000.0, unit="″")
        if sigma is not None and sigma <= 0:
            raise ConfigError(f"{t.source}: key '{t.path}turn_sigma_arcsec' must be more than 0")
        if estimated and sigma is not None:
            raise ConfigError(f"{t.source}: dwell {i + 1} gives turn_sigma_arcsec and turn_estimated = true: one")
        t.finish()
        if i == 0:
            if turn is not None or sigma is not None or estimated:
                raise ConfigError(
                    f"{t.source}: the first [[dwell]] is where the block stands: it takes no turn "
                    "(turn_deg, azimuth_deg, elevation_deg, turn_sigma_arcsec, turn_estimated)"
                )
            dwells.append(Dwell(None, None, stages, label))
            continue
        if turn is None:
            raise ConfigError(
                f"{t.source}: dwell {i + 1} ({label!r}) has no turn: give turn_deg, azimuth_deg or elevation_deg"
            )
        s = None if estimated else (sigma if sigma is not None else default_sigma)
        dwells.append(Dwell(turn, None if s is None else s * ARCSEC, stages, label))
    return Plan(name, tuple(dwells), description, mount)


def load_plan(name: str | Path, C_bt0: NDArray[np.float64] | None = None) -> Plan:
    """A plan by built-in name (``still``, ``flip``, ``six-position``, ``elevation``: the
    six-position plan needs the block's initial attitude ``C_bt0``), shipped plan name
    (``profiles/plans/``) or path."""
    if str(name) in BUILTIN_PLANS:
        try:
            return builtin_plan(str(name), C_bt0)
        except ValueError as exc:
            raise ConfigError(f"plan {name!r}: {exc}") from None
    try:
        p = find_profile("plans", str(name))
    except FileNotFoundError as exc:
        raise ConfigError(f"{exc} (built-in: {', '.join(BUILTIN_PLANS)})") from None
    t = Table(load_toml(p), str(p))
    try:
        return read_plan(t)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{p}: {exc}") from None
