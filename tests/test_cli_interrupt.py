"""Ctrl-C in the first moments of a command (while its modules are still being imported) ends it as
Ctrl-C does later: ``interrupted`` on stderr and exit 130, never a ``KeyboardInterrupt`` traceback.

The moment is made exact, not timed: an import hook in the child sends the process SIGINT as the
first of the heavy modules (numpy, rich, python-can, canopen, pyserial, sqlalchemy) starts to load.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sinsbench.errors import EXIT_INTERRUPTED

ROOT = Path(__file__).resolve().parent.parent
HOOK = """
import os, signal, sys
HEAVY = {"numpy", "rich", "can", "canopen", "serial", "sqlalchemy"}
class Interrupt:
    fired = False
    def find_spec(self, name, path=None, target=None):
        if not Interrupt.fired and name.split(".")[0] in HEAVY:
            Interrupt.fired = True
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C, now: delivered before the import goes on
        return None
sys.meta_path.insert(0, Interrupt())
from sinsbench.cli import main
code = main(sys.argv[1:])
print("FIRED" if Interrupt.fired else "NOT FIRED")
sys.exit(code)
"""
NOBODY = ["--link", "uart", "--port", "socket://127.0.0.1:1"]


@pytest.mark.parametrize(
    "argv",
    [
        ["status", *NOBODY],
        ["countdown", *NOBODY, "--lat", "35.69", "--alt", "1190"],
        ["demo", "--json"],
        ["records", "--dir", "/nonexistent"],
        ["history", "--history", "off-by-one.sqlite"],
        ["offline", "quiet"],
        ["status", "--help"],
    ],
)
def test_ctrl_c_while_a_command_loads_is_interrupted_without_a_traceback(argv: list[str], tmp_path: Path) -> None:
    p = subprocess.run(
        [sys.executable, "-c", HOOK, *argv],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
    )
    assert "FIRED" in p.stdout.splitlines()  # the interrupt came during an import of the command
    assert p.returncode == EXIT_INTERRUPTED, p.stderr
    assert "Traceback" not in p.stderr and "KeyboardInterrupt" not in p.stderr
    assert p.stderr.strip().splitlines()[-1].endswith("interrupted")
