"""The write journal: one small JSON file per block (by vendor, product and serial) that says what
the host was about to write into that block (an :class:`Intent`, made durable before the first
write) or what it last wrote and verified (a :class:`Verified`), so that the next command opening
the block after a killed host, a power cut or a pulled cable knows what to put right. Written
whole to a temporary file, fsync'd, renamed over the old one and the folder fsync'd (the folders
a first write makes are fsync'd once, as they are made): a reader finds the old record or the new
one, never a part. The protocol is in docs/reliability.md ("The write journal"); the folder is
``$SINSBENCH_JOURNAL_DIR``, else ``$XDG_STATE_HOME/sinsbench/writes``, else
``~/.local/state/sinsbench/writes``.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from sinsbench.errors import FileError

JOURNAL_DIR_ENV = "SINSBENCH_JOURNAL_DIR"
FORMAT = 1
"""The journal file's ``format``; a file of another format is read as unreadable (repaired as such)."""


class WriteKind(StrEnum):
    """Which write an intent is about."""

    CORRECTIONS = "corrections"  # 0x2300 alone
    SCALE = "scale"  # 0x2100 subs 1–6 (S±, RAM only) with 0x2300
    RESTORE = "restore"  # a whole set written to 0x2100/0x2200 and stored (coeffs restore)
    FOLD = "fold"  # 0x2300 folded into the biases and stored (--fold)


@dataclass(frozen=True, kw_only=True)
class Intent:
    """What a write was about to do, and what the block held before it (as read).

    Attributes:
        kind: the write.
        power_on: 0x2400 sub 4 of the power-up the write is for (its ``previous_2300`` and RAM set
            were read in it, and the write begins only in it); a block that restarted since reloaded
            its RAM from the stored bank and zeroed 0x2300 itself.
        stored_crc, stored_revision: 0x2400 subs 3 and 2 before the write.
        ram_crc: CRC-32 of the RAM set (0x2100, 0x2200 as REAL32) before the write.
        ram_own: that RAM set was the stored one or the one the journal's :class:`Verified`
            record said the tool wrote and verified in this power-up (False: foreign, or not known),
            so that a write put back to it records it as the tool's only when it was.
        previous_2300: 0x2300 subs 1–8 before (m/s², rad/s, stamp, apply).
        new_2300: 0x2300 subs 1–8 to be written (None: the write does not set a correction).
        new_scale, old_scale: 0x2100 subs 1–6 after and before (``SCALE``; None otherwise).
        target_crc: CRC-32 of the set to be stored (``RESTORE``, ``FOLD``; None otherwise).
        started_unix: when the intent was written (UNIX time, s).
    """

    kind: WriteKind
    power_on: int
    stored_crc: int
    stored_revision: int
    ram_crc: int
    previous_2300: list[float | int]
    ram_own: bool = False
    new_2300: list[float | int] | None = None
    new_scale: list[float] | None = None
    old_scale: list[float] | None = None
    target_crc: int | None = None
    started_unix: float = field(default_factory=time.time)


@dataclass(frozen=True, kw_only=True)
class Verified:
    """What the host last wrote into the block and read back whole, in one power-up: the RAM set's
    CRC-32 (which may be a set of the tool's own that is not stored, such as new ``S±``) and 0x2300."""

    kind: WriteKind
    power_on: int
    ram_crc: int
    stored_crc: int
    corrections_2300: list[float | int]
    verified_unix: float = field(default_factory=time.time)


@dataclass(frozen=True, kw_only=True)
class Unreadable:
    """A journal file that exists but cannot be read as one (truncated by hand, another format):
    treated as an intent of unknown kind."""

    path: Path
    reason: str


Record = Intent | Verified | Unreadable


def journal_dir(virtual: bool = False) -> Path:
    """The folder of the journal files (module doc); ``virtual``: the virtual blocks' folder beside
    it, ``virtual`` inside ``$SINSBENCH_JOURNAL_DIR`` or ``virtual-writes`` beside ``writes`` (a
    demo's block has a real block's identity, serial 1: its writes never meet a real one's). A
    command hands the folder it chose down to where the journal is opened; nothing here is set."""
    env = os.environ.get(JOURNAL_DIR_ENV)
    if env:
        return Path(env) / "virtual" if virtual else Path(env)
    state = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(state) / "sinsbench" / ("virtual-writes" if virtual else "writes")


def any_pending(folder: Path | None = None) -> bool:
    """Whether any block's journal in ``folder`` (default :func:`journal_dir`) holds a write not yet
    verified (pending, or a file that cannot be read): what a check that could not learn which
    block it is on must assume may be this one."""
    where = folder if folder is not None else journal_dir()
    return any(not isinstance(WriteJournal(p).read(), Verified) for p in where.glob("block-*.json"))


class WriteJournal:
    """The journal file of one block: :meth:`begin` before its first write, :meth:`verified` once
    the block reads back whole, :meth:`read` when a command opens it."""

    def __init__(self, path: Path) -> None:
        self.path = path

    @classmethod
    def for_block(cls, vendor_id: int, product_code: int, serial: int, folder: Path | None = None) -> WriteJournal:
        """The journal of the block with this 0x1018 identity, in ``folder`` (default :func:`journal_dir`)."""
        where = folder if folder is not None else journal_dir()
        return cls(where / f"block-{int(vendor_id):08x}-{int(product_code):08x}-{int(serial)}.json")

    def begin(self, intent: Intent) -> None:
        """Make ``intent`` durable (fsync'd) before the write it announces starts."""
        self._put({"format": FORMAT, "state": "pending", **_plain(asdict(intent))})

    def verified(self, record: Verified) -> None:
        """The write is done and read back whole: the pending intent gives way to ``record``."""
        self._put({"format": FORMAT, "state": "verified", **_plain(asdict(record))})

    def read(self) -> Record | None:
        """What the file holds; None when there is no file."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        except OSError as exc:
            return Unreadable(path=self.path, reason=f"cannot be read ({exc.strerror or exc})")
        try:
            d = json.loads(text)
            if not isinstance(d, dict) or d.get("format") != FORMAT:
                raise ValueError(f"not a format-{FORMAT} journal")
            state = d.pop("state")
            d.pop("format")
            d["kind"] = WriteKind(d["kind"])
            if state == "pending":
                return Intent(**d)
            if state == "verified":
                return Verified(**d)
            raise ValueError(f"unknown state {state!r}")
        except (ValueError, KeyError, TypeError) as exc:
            return Unreadable(path=self.path, reason=str(exc))

    def clear(self) -> None:
        """Remove the file (the block holds its stored set and nothing of the tool's is pending)."""
        try:
            self.path.unlink()
        except FileNotFoundError:
            return
        except OSError as exc:
            raise FileError(f"the write journal {self.path} cannot be removed: {exc.strerror or exc}") from None
        _sync_dir(self.path.parent)

    def _put(self, doc: dict[str, Any]) -> None:
        try:
            _make_folders(self.path.parent)
            tmp = self.path.with_name(f"{self.path.name}.{os.getpid()}.tmp")
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(json.dumps(doc, indent=1) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
            _sync_dir(self.path.parent)
        except OSError as exc:
            raise FileError(
                f"the write journal {self.path} cannot be written ({exc.strerror or exc}): nothing is written "
                f"into the block without it (set {JOURNAL_DIR_ENV} to a writable folder)"
            ) from None


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    """JSON-ready: enums as their values, tuples as lists."""
    return {k: (str(v) if isinstance(v, StrEnum) else list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _make_folders(folder: Path) -> None:
    """``folder`` and any missing parents made, each new one and the folder above the topmost
    fsync'd once, so that a power loss after the first write finds the folders it is in."""
    if folder.is_dir():
        return
    missing = [folder]
    while not missing[-1].parent.exists():
        missing.append(missing[-1].parent)
    folder.mkdir(parents=True, exist_ok=True)
    for f in (*missing, missing[-1].parent):  # each new folder's entry lives in the one above it
        _sync_dir(f)


def _sync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
