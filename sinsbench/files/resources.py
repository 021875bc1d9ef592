"""Where the shipped profiles live: ``profiles/`` in a checkout, ``sinsbench/_profiles`` in a wheel."""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent.parent  # the sinsbench package


def profiles_dir() -> Path:
    """The directory of the shipped profiles (device profiles, sites, scenarios, coefficients)."""
    for candidate in (_HERE / "_profiles", _HERE.parent / "profiles"):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError("the shipped profiles are missing: reinstall sinsbench")


def find_profile(kind: str, name: str, suffix: str = ".toml") -> Path:
    """A file by path, or by name among the shipped ``profiles/<kind>/`` files."""
    p = Path(name)
    if p.suffix and p.exists():
        return p
    shipped = profiles_dir() / kind / (name if name.endswith(suffix) else name + suffix)
    if shipped.exists():
        return shipped
    known = ", ".join(sorted(f.stem for f in (profiles_dir() / kind).glob(f"*{suffix}")))
    raise FileNotFoundError(f"no {kind[:-1] if kind.endswith('s') else kind} named {name!r} (shipped: {known})")


def list_profiles(kind: str, suffix: str = ".toml") -> list[Path]:
    """The shipped files of one kind, sorted by name."""
    return sorted((profiles_dir() / kind).glob(f"*{suffix}"))
