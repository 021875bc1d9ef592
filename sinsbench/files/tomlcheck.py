"""Checked reading of TOML files that people write (profiles, sites, scenarios).

Every error names the file, the key (as a dotted path) and what was expected, and unknown keys are
refused, so a typo is caught instead of silently ignored.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

from sinsbench.core.attitude import parse_axis
from sinsbench.errors import ConfigError

MAX_TOML_BYTES = 4 << 20
"""The largest TOML file read (4 MiB): profiles, sites and scenarios are a few KiB."""
MAX_KEY_PARTS = 64
"""Most dotted parts in one line's keys (tomllib takes time quadratic in them: 100 000 take hours)."""
_TOKENS = re.compile(r"[^\w.+\-]+")
_FLOAT = re.compile(r"[+-]?\d[\d_]*(?:\.\d[\d_]*)?(?:[eE][+-]?\d[\d_]*)?")


def _check_key_depth(p: Path, text: str) -> None:
    """Refuse a line whose keys have more than MAX_KEY_PARTS dotted parts (linear time)."""
    for n, line in enumerate(text.splitlines(), start=1):
        if line.count(".") <= MAX_KEY_PARTS:
            continue
        dots = sum(t.count(".") for t in _TOKENS.split(line) if "." in t and not _FLOAT.fullmatch(t))
        if dots > MAX_KEY_PARTS:
            raise ConfigError(
                f"{p}: line {n}: a key of more than {MAX_KEY_PARTS} dotted parts: not valid TOML here "
                "(nested too deeply)"
            )



def read_text_file(path: Path, kind: str, max_bytes: int, expected: str) -> str:
    """A file people write (TOML, EDS) as text, read at most ``max_bytes``; a missing, unreadable,
    oversized, binary or NUL-holding one raises :class:`ConfigError` naming the file, ``kind``
    (``"a TOML file"``) and what was ``expected`` (never a traceback)."""
    try:
        # opened without blocking and checked before a byte is read: a FIFO would wait for ever for a
        # writer, a device such as /dev/zero never ends
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as fh:
            mode = os.fstat(fh.fileno()).st_mode
            if stat.S_ISDIR(mode):
                raise IsADirectoryError
            if not stat.S_ISREG(mode):
                raise ConfigError(f"{path}: is not a regular file (a FIFO, a device?): not {kind}")
            data = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file (expected {kind})") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, not {kind}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    size = f"{max_bytes >> 20} MiB" if max_bytes >= 1 << 20 else f"{max_bytes >> 10} KiB"
    if len(data) > max_bytes:
        raise ConfigError(f"{path}: larger than {size}: not {kind}")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{path}: not {kind} (expected {expected}; byte {exc.start} is 0x{data[exc.start]:02X})"
        ) from None
    if "\0" in text:
        raise ConfigError(f"{path}: not {kind} (expected {expected}; it holds NUL bytes)")
    return text

def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable, binary, oversized, too deeply nested or unparsable
    file raises :class:`ConfigError` naming it (never a traceback)."""
    p = Path(path)
    text = read_text_file(p, "a TOML file", MAX_TOML_BYTES, "UTF-8 text")
    _check_key_depth(p, text)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{p}: not valid TOML here: arrays or inline tables nested too deeply") from None


_MISSING = object()


class Table:
    """A TOML table read with checks. ``source`` is the file, ``path`` the dotted key prefix."""

    def __init__(self, data: dict[str, Any], source: str, path: str = "") -> None:
        self.data = data
        self.source = source
        self.path = path
        self.used: set[str] = set()

    def _where(self, key: str) -> str:
        return f"{self.source}: key '{self.path}{key}'"

    def _get(self, key: str, default: Any) -> Any:
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            close = difflib.get_close_matches(key, [k for k in self.data if isinstance(k, str)], n=1)
            hint = f" (found '{self.path}{close[0]}': a typo?)" if close else ""
            raise ConfigError(f"{self._where(key)} is missing{hint}")
        return default

    def has(self, key: str) -> bool:
        """Whether ``key`` is present."""
        return key in self.data

    @overload
    def number(self, key: str, default: None, lo: float = ..., hi: float = ..., unit: str = ...) -> float | None: ...
    @overload
    def number(self, key: str, default: float = ..., lo: float = ..., hi: float = ..., unit: str = ...) -> float: ...
    def number(
        self, key: str, default: Any = _MISSING, lo: float = -math.inf, hi: float = math.inf, unit: str = ""
    ) -> float | None:
        """A finite number in ``[lo, hi]`` (``None`` where the key is absent and the default is None)."""
        v = self._get(key, default)
        if v is None:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{self._where(key)} must be a number{(' in ' + unit) if unit else ''}, got {v!r}")
        if not lo <= v <= hi:
            raise ConfigError(f"{self._where(key)} = {v} {unit} is outside [{lo:g}, {hi:g}]".replace("  ", " "))
        return float(v)

    def integer(self, key: str, default: Any = _MISSING, lo: int = -(2**63), hi: int = 2**63 - 1) -> int:
        """An integer in ``[lo, hi]``."""
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{self._where(key)} must be an integer, got {v!r}")
        if not lo <= v <= hi:
            raise ConfigError(f"{self._where(key)} = {v} is outside [{lo}, {hi}]")
        return v

    def string(self, key: str, default: Any = _MISSING) -> str:
        """A string."""
        v = self._get(key, default)
        if not isinstance(v, str):
            raise ConfigError(f"{self._where(key)} must be a string, got {v!r}")
        return v

    def vector(
        self, key: str, n: int = 3, default: Any = _MISSING, lo: float = -math.inf, hi: float = math.inf, unit: str = ""
    ) -> NDArray[np.float64]:
        """A list of ``n`` finite numbers, each in ``[lo, hi]``."""
        v = self._get(key, default)
        if isinstance(v, np.ndarray):
            return v
        ok = (
            isinstance(v, list)
            and len(v) == n
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
        )
        if not ok:
            raise ConfigError(
                f"{self._where(key)} must be a list of {n} numbers{(' in ' + unit) if unit else ''}, got {v!r}"
            )
        arr = np.array(v, dtype=float)
        if np.any(arr < lo) or np.any(arr > hi):
            raise ConfigError(f"{self._where(key)} = {v} has values outside [{lo:g}, {hi:g}] {unit}".rstrip())
        return arr

    def axis(self, key: str, default: Any = _MISSING) -> NDArray[np.float64]:
        """A signed body axis (``"+X"``, ``"-Z"``) or a list of three numbers, as a unit vector."""
        v = self._get(key, default)
        if isinstance(v, str):
            try:
                return parse_axis(v)
            except ValueError as exc:
                raise ConfigError(f"{self._where(key)}: {exc}") from None
        vec = self.vector(key, 3)
        norm = float(np.linalg.norm(vec))
        if norm == 0:
            raise ConfigError(f"{self._where(key)} must not be the zero vector")
        return vec / norm

    def table(self, key: str, required: bool = True) -> Table | None:
        """A sub-table, or None when it is optional and absent."""
        v = self._get(key, _MISSING if required else None)
        if v is None:
            return None
        if not isinstance(v, dict):
            raise ConfigError(f"{self._where(key)} must be a table, got {v!r}")
        return Table(v, self.source, f"{self.path}{key}.")

    def tables(self, key: str) -> list[Table]:
        """An array of tables (``[[key]]``), possibly empty."""
        v = self._get(key, [])
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise ConfigError(f"{self._where(key)} must be an array of tables ([[{key}]])")
        return [Table(x, self.source, f"{self.path}{key}[{i}].") for i, x in enumerate(v)]

    def finish(self) -> None:
        """Refuse keys nobody read (typos, keys of another version)."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise ConfigError(f"{self.source}: unknown key '{self.path}{unknown[0]}'")
