"""One process per block: an advisory lock file per serial port and per CAN node.

A link takes the lock of what it opens (a UART port, or a CAN interface + channel + node-ID)
before it sends a byte. The lock is ``fcntl.flock`` on a file in a runtime folder, so a process
that dies (killed, power-cut host) releases it with its file descriptors: there is no stale
lock to clean up. The file holds the holder's PID and command line, which a second process names
in its refusal ("port busy: held by PID 1234 (sinsbench countdown ...)").

Where the lock files live: ``$SINSBENCH_LOCK_DIR`` if set, else ``$XDG_RUNTIME_DIR/sinsbench-locks``,
else ``<tmp>/sinsbench-locks``. The lock guards against a second sinsbench (or anything that uses
this module); on a serial device the UART link also asks pyserial for an exclusive open
(``flock`` on the device itself), which another pyserial program that asks the same respects.
Where ``fcntl`` does not exist (Windows) there is no lock and the OS's own exclusive COM ports apply.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import sys
import tempfile
from pathlib import Path

from sinsbench.errors import LinkError, LinkUnavailableError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["BlockLock", "PortBusyError", "can_lock_key", "lock_dir", "lock_holder", "uart_lock_key"]


class PortBusyError(LinkUnavailableError):
    """Another process holds the port or the CAN node (its PID is in the message)."""

    def __init__(self, what: str, holder: str) -> None:
        self.what = what
        self.holder = holder
        super().__init__(f"port busy: {what} is held by {holder}; end that session first (nothing was sent)")


def lock_dir() -> Path:
    """The folder of the lock files (created on first use)."""
    env = os.environ.get("SINSBENCH_LOCK_DIR")
    if env:
        return Path(env)
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and os.path.isdir(runtime):
        return Path(runtime) / "sinsbench-locks"
    return Path(tempfile.gettempdir()) / "sinsbench-locks"


def uart_lock_key(url: str) -> str:
    """The lock key of a UART port: a device's real path (symlinks such as /dev/serial/by-id
    resolve to the same device), or the URL itself (``socket://host:port``, lower-cased)."""
    if "://" in url:
        return "uart:" + url.strip().lower()
    return "uart:" + os.path.realpath(url)


def can_lock_key(interface: str | None, channel: str | None, node_id: int) -> str:
    """The lock key of a CANopen node: interface, channel and node-ID (``None`` is python-can's
    configured default)."""
    return f"can:{interface or 'default'}:{channel or 'default'}:0x{node_id:02X}"


def _file_name(key: str) -> str:
    readable = re.sub(r"[^A-Za-z0-9_.-]+", "_", key).strip("_")[:60]
    digest = hashlib.sha256(key.encode()).hexdigest()[:12]
    return f"{readable}-{digest}.lock"


def lock_holder(key: str) -> str | None:
    """Who holds the lock of ``key`` ("PID 1234 (...)"), or None when it is free. Only looks:
    the lock is taken for an instant and given back at once, nothing is written."""
    if fcntl is None:
        return None
    path = lock_dir() / _file_name(key)
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None  # never locked
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return BlockLock._holder(fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


class BlockLock:
    """An exclusive, non-blocking lock on one port or node, held until :meth:`release` (or the
    process ends).

    Args:
        key: what is locked (:func:`uart_lock_key`, :func:`can_lock_key`).
        what: how to name it to a person ("UART /dev/ttyUSB0").
    """

    def __init__(self, key: str, what: str) -> None:
        self.key = key
        self.what = what
        self.path = lock_dir() / _file_name(key)
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> None:
        """Take the lock at once or raise :class:`PortBusyError` naming the holder's PID;
        :class:`LinkError` when the lock folder cannot be used."""
        if fcntl is None or self._fd is not None:
            return
        fd = self._open()
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = self._holder(fd)
            os.close(fd)
            raise PortBusyError(self.what, holder) from None
        text = f"{os.getpid()}\n{' '.join(sys.argv)[:300]}\n{self.key}\n"
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            os.pwrite(fd, text.encode("utf-8", "replace"), 0)
        self._fd = fd

    def _open(self) -> int:
        """The lock file's descriptor. The folder and the files are made for every user (a folder
        like /tmp: anyone may add a lock, a session of another user on the same port must see it);
        a file another user made is opened read-only, which ``flock`` takes as well."""
        folder = self.path.parent
        try:
            folder.mkdir(parents=True)
            os.chmod(folder, 0o1777)
        except FileExistsError:
            pass
        except OSError as exc:
            raise LinkError(f"cannot create the lock folder {folder} for {self.what}: {exc}") from None
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        except PermissionError:
            try:
                return os.open(self.path, os.O_RDONLY)
            except OSError as exc:
                raise LinkError(f"cannot open the lock file {self.path} for {self.what}: {exc}") from None
        except OSError as exc:
            raise LinkError(f"cannot create the lock file {self.path} for {self.what}: {exc}") from None
        with contextlib.suppress(OSError):
            if os.fstat(fd).st_uid == os.getuid():
                os.fchmod(fd, 0o666)  # not the umask's 0o644: another user must open it too
        return fd

    @staticmethod
    def _holder(fd: int) -> str:
        try:
            lines = os.pread(fd, 4096, 0).decode("utf-8", "replace").splitlines()
        except OSError:
            lines = []
        if not lines or not lines[0].strip().isdigit():
            return "another process (its PID is not yet written)"
        pid = lines[0].strip()
        cmd = lines[1].strip() if len(lines) > 1 else ""
        return f"PID {pid}" + (f" ({cmd})" if cmd else "")

    def release(self) -> None:
        """Give the lock up; idempotent. The file stays (removing it would race a new holder)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
            os.close(fd)  # closing the descriptor releases the flock

    def __enter__(self) -> BlockLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
