"""Coefficient-set files (TOML: ``profiles/coefficients/``, a ``coeffs backup``) → a
:class:`~sinsbench.core.coefficients.CoefficientSet`.

The format itself (keys, units, CRC) is :meth:`~sinsbench.core.coefficients.CoefficientSet.from_toml`'s;
this module finds the file and turns a malformed one into a
:class:`~sinsbench.errors.ConfigError` naming it (exit 3).
"""

from __future__ import annotations

from pathlib import Path

from sinsbench.core.coefficients import CoefficientSet
from sinsbench.errors import ConfigError
from sinsbench.files.device_profile import load_profile
from sinsbench.files.resources import find_profile

__all__ = ["load_coefficients"]


def load_coefficients(path: str | Path) -> CoefficientSet:
    """A coefficient-set file, by path or shipped name (``profiles/coefficients/``)."""
    p = find_profile("coefficients", str(path))
    try:
        return CoefficientSet.from_toml(p.read_text(), str(p), load_profile().ranges)  # the SINS-R1's ranges
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
