"""What the virtual block's servers share: their lifetime (:class:`ThreadedServer`: the work runs
in named daemon threads that watch one stop event; ``stop`` sets it, wakes what waits on
something else, joins the threads and lets go of what they used; ``with`` starts and stops) and
the bytes they hold for a host that has not taken them yet (:func:`send_pending`)."""

from __future__ import annotations

import os
import threading
import tty
from collections.abc import Callable
from typing import Self

__all__ = ["JOIN_S", "ThreadedServer", "send_pending"]

JOIN_S = 2.0
"""How long :meth:`ThreadedServer.stop` waits for each thread to end, s."""


class ThreadedServer:
    """A server whose work runs in daemon threads, stopped by the event ``_stop``. A subclass
    names its work (:meth:`_workers`) and may add what comes before the threads start
    (:meth:`_open`), what wakes a thread that waits on something else (:meth:`_wake`) and what is
    let go once they ended (:meth:`_close`)."""

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def _workers(self) -> list[tuple[Callable[[], None], str]]:
        """The work: a (function, thread name) a thread, started in this order."""
        raise NotImplementedError

    def _open(self) -> None:
        """What comes before the threads start (nothing by default)."""

    def _wake(self) -> None:
        """Wake a thread that waits on something other than the stop event (nothing by default)."""

    def _close(self) -> None:
        """Let go of what the threads used, once they ended (nothing by default)."""

    def start(self) -> Self:
        self._open()
        for target, name in self._workers():
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake()
        for t in self._threads:
            t.join(timeout=JOIN_S)
        self._close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def send_pending(write: Callable[[bytearray], int], out: bytearray) -> None:
    """Write what ``out`` holds, as much as ``write`` (``os.write`` on a pty, a socket's ``send``)
    takes now, and drop that from ``out``; a closed other end (an OSError) drops it all."""
    try:
        n = write(out)
    except (BlockingIOError, InterruptedError):
        return
    except OSError:
        out.clear()
        return
    del out[:n]


def open_pty() -> tuple[int, int, str]:
    """A new pseudo-terminal for a simulated device: (master fd, raw and non-blocking; slave fd,
    raw, to be kept open so the master never sees a hang-up; the slave's path, for the host)."""
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)
