"""The lifetime both ends of the independent block share: their work in daemon threads that one
stop event ends; :meth:`Threaded.stop` sets it, joins them (5 s each) and lets go of what they
used; ``with`` starts and stops."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Self


class Threaded:
    """Work in daemon threads, named ``(function, thread name)`` at construction; a subclass may
    add what comes before they start (:meth:`_begin`) and after they ended (:meth:`_end`)."""

    def __init__(self, work: list[tuple[Callable[[], None], str]]) -> None:
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=f, name=name, daemon=True) for f, name in work]

    def _begin(self) -> None:
        """Before the threads start (nothing by default)."""

    def _end(self) -> None:
        """After the threads ended (nothing by default)."""

    def start(self) -> None:
        self._begin()
        for t in self._threads:
            t.start()

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5.0)
        self._end()

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
