"""A sinsbench command run with the CPU time of each of its threads kept, by the side it works for:
``block`` for a thread started by the virtual block's code (``sinsbench/sim/``: its servers, its
TPDO sender, its own python-can Notifier: on a real bench that CPU is the block's, not the
host's), ``host`` for every other (the main thread, the link's reader or Notifier, the capture's
writer, the console). A thread's side is the project's innermost frame that started it. Each
thread's CPU (``time.thread_time``: user + system) is read as it ends, or at the end for one
still running; the process's own (``getrusage``) beside it. The figures go to a JSON file:

    python -m bench.thread_cpu OUT.json demo --yes --history off
"""

from __future__ import annotations

import json
import resource
import sys
import threading
import time
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parent.parent
_PROJECT = (str(_ROOT / "sinsbench"), str(_ROOT / "drivers"))
_SIM = str(_ROOT / "sinsbench" / "sim")

_done: list[dict[str, Any]] = []
_lock = threading.Lock()


def _origin() -> str:
    """The file (relative to the repository) of the innermost project frame that started the
    thread being started, or ``"?"``."""
    f = sys._getframe(2)
    while f is not None:
        name = f.f_code.co_filename
        if name.startswith(_PROJECT):
            return str(Path(name).relative_to(_ROOT))
        f = f.f_back
    return "?"


def _side(origin: str) -> str:
    return "block" if str(_ROOT / origin).startswith(_SIM) else "host"


def _install() -> None:
    start, inner = threading.Thread.start, threading.Thread._bootstrap_inner  # type: ignore[attr-defined]

    def started(self: threading.Thread) -> None:
        self._bench_origin = _origin()  # type: ignore[attr-defined]
        start(self)

    def bootstrap(self: threading.Thread) -> None:
        try:
            inner(self)
        finally:
            with _lock:
                _done.append(_row(self, time.thread_time()))

    threading.Thread.start = started  # type: ignore[method-assign]
    threading.Thread._bootstrap_inner = bootstrap  # type: ignore[attr-defined]


def _row(t: threading.Thread, cpu: float) -> dict[str, Any]:
    origin = getattr(t, "_bench_origin", "main" if t is threading.main_thread() else "?")
    return {"name": t.name, "origin": origin, "side": "host" if origin == "main" else _side(origin), "cpu_s": cpu}


def _running() -> list[dict[str, Any]]:
    rows = []
    for t in threading.enumerate():
        if t.ident is None:
            continue
        try:
            cpu = time.clock_gettime(time.pthread_getcpuclockid(t.ident))
        except OSError:  # ended meanwhile: its row came from its own end
            continue
        rows.append(_row(t, cpu))
    return rows


def run(out: Path, argv: list[str]) -> int:
    """Run ``sinsbench ARGV`` in this process, then write each thread's CPU to ``out``."""
    _install()
    from sinsbench.cli import main

    try:
        rc = main(argv)
    finally:
        with _lock:
            rows = [*_done, *_running()]
        r = resource.getrusage(resource.RUSAGE_SELF)
        sides = {s: sum(x["cpu_s"] for x in rows if x["side"] == s) for s in ("host", "block")}
        out.write_text(json.dumps({"threads": rows, "process_s": r.ru_utime + r.ru_stime, **sides}, indent=1))
    return rc


if __name__ == "__main__":
    raise SystemExit(run(Path(sys.argv[1]), sys.argv[2:]))
