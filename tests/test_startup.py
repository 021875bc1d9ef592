"""Start-up imports only what the command uses (issue 10: ``--help`` took 1.1–2.3 s, 76 % of it
importing scipy.signal). Checked by what a fresh interpreter has in ``sys.modules`` (deterministic),
not by a clock; the time itself is ``bench/startup.py``'s."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
HEAVY = (
    "numpy", "scipy", "rich", "can", "canopen", "serial", "drivers",
    "sinsbench.session.runner", "sinsbench.sim.physics",
)


def _modules_after(code: str) -> list[str]:
    """The HEAVY modules a fresh interpreter holds after running ``code``."""
    probe = f"{code}\nimport sys, json\nprint('MODULES:' + json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    line = [x for x in p.stdout.splitlines() if x.startswith("MODULES:")][-1]
    return json.loads(line[len("MODULES:") :])


def test_importing_the_cli_imports_nothing_heavy() -> None:
    assert _modules_after("import sinsbench.cli") == []


@pytest.mark.parametrize("argv", [["--help"], ["--version"], [], ["no-such-command"]])
def test_help_and_version_import_nothing_heavy(argv: list[str]) -> None:
    assert _modules_after(f"from sinsbench.cli import main\nmain({argv!r})") == []


def test_a_subcommand_imports_only_its_own_module() -> None:
    # ``records`` opens no link and runs no session (commands.common, shared by every command,
    # still reads the EDS through canopen); ``coeffs`` needs no session (and nothing of scipy)
    loaded = _modules_after("from sinsbench.cli import main\nmain(['records', '--dir', '/nonexistent'])")
    assert not {"serial", "drivers", "scipy", "sinsbench.session.runner"} & set(loaded), loaded
    loaded = _modules_after("from sinsbench.cli import main\nmain(['coeffs', '--help'])")
    assert not {"scipy", "sinsbench.session.runner"} & set(loaded), loaded


def test_the_simulator_does_not_import_scipy() -> None:
    assert "scipy" not in _modules_after("import sinsbench.sim.physics")


def test_every_command_help_line_is_the_modules_own() -> None:
    """The table the top-level --help is built from says what each module's parser says."""
    import argparse

    from sinsbench.cli import COMMANDS, _parser

    for name in COMMANDS:
        p = _parser(name)
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        helps = {a.dest: a.help for a in sub._choices_actions}
        assert helps[name] == COMMANDS[name][1], name
        assert p.parse_args([name, *_minimal_args(name)]).command == name


def _minimal_args(name: str) -> list[str]:
    return {
        "coeffs": ["read", "--link", "uart"],
        "countdown": ["--link", "uart"],
        "status": ["--link", "uart"],
        "monitor": ["--link", "uart"],
        "replay": ["x"],
        "accept": ["quiet"],
        "offline": ["quiet"],
        "allan": ["quiet"],
    }.get(name, [])


def test_the_ar1_filter_is_the_recurrence() -> None:
    from sinsbench.core.special import ar1_filter

    rng = np.random.default_rng(3)
    phi = float(np.exp(-0.005 / 100.0))
    for n in (0, 1, 5, 127, 128, 129, 1000):
        w = rng.standard_normal((n, 3))
        x0 = rng.standard_normal(3)
        want = np.empty((n, 3))
        x = x0
        for k in range(n):  # the definition, one sample at a time
            x = phi * x + w[k]
            want[k] = x
        got = ar1_filter(w, phi, x0)
        assert got.shape == (n, 3)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
