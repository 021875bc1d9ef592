"""Coefficient-set files (TOML: ``profiles/coefficients/``, a ``coeffs backup``) → a
:class:`~sinsbench.core.coefficients.CoefficientSet`.

The format itself (keys, units, CRC) is :func:`~sinsbench.core.coefficients.from_toml_dict`'s and
:meth:`~sinsbench.core.coefficients.CoefficientSet.to_toml`'s; this module parses the TOML text
(:func:`coefficients_from_toml`), finds a file and turns a malformed one into a
:class:`~sinsbench.errors.ConfigError` naming it (exit 3).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from sinsbench.core.coefficients import CoefficientSet, Ranges, from_toml_dict
from sinsbench.errors import ConfigError
from sinsbench.files.device_profile import load_profile
from sinsbench.files.resources import find_profile

__all__ = ["coefficients_from_toml", "load_coefficients"]


def coefficients_from_toml(text: str, source: str = "<string>", ranges: Ranges | None = None) -> CoefficientSet:
    """Parse a TOML document written by :meth:`CoefficientSet.to_toml`; errors (ValueError) name
    ``source`` and the key. With ``ranges`` (a block's, from its EDS) a value the block would
    refuse is an error too."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: not valid TOML: {exc}") from exc
    return from_toml_dict(doc, source, ranges)


def load_coefficients(path: str | Path) -> CoefficientSet:
    """A coefficient-set file, by path or shipped name (``profiles/coefficients/``)."""
    p = find_profile("coefficients", str(path))
    try:
        return coefficients_from_toml(p.read_text(), str(p), load_profile().ranges)  # the SINS-R1's ranges
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
