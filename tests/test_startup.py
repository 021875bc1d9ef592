"""Start-up imports only what the command uses: ``--help`` of every subcommand imports nothing of
numpy, scipy, rich, canopen, pyserial or sqlalchemy (python-can only for a command whose options
are python-can's own ``can.cli`` ones). Checked by what a fresh interpreter has in ``sys.modules``
(deterministic), not by a clock; the time itself is ``bench/startup.py``'s."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
HEAVY = (
    "numpy", "scipy", "rich", "can", "canopen", "serial", "sqlalchemy", "sinsbench.drivers",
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


def test_the_shared_argument_types_import_nothing_heavy() -> None:
    """``commands/common.py`` (its number, integer, axis and path types, the error table) is what
    every subcommand's parser is built from."""
    code = (
        "from sinsbench.commands import common as c\n"
        "c.number(0, 1)('0.5'); c.integer(0, 9)('3'); c.body_axis('-Z'); c.error_exit(ValueError())"
    )
    assert _modules_after(code) == []


@pytest.mark.parametrize("argv", [["--help"], ["--version"], [], ["no-such-command"]])
def test_help_and_version_import_nothing_heavy(argv: list[str]) -> None:
    assert _modules_after(f"from sinsbench.cli import main\nmain({argv!r})") == []


def _has_can_cli_options(name: str) -> bool:
    """Whether ``name``'s parser carries python-can's own bus options (``--bus-kwargs`` is one)."""
    import argparse

    from sinsbench.cli import _parser

    sub = next(a for a in _parser(name)._actions if isinstance(a, argparse._SubParsersAction))
    return any(a.dest == "bus_kwargs" for a in sub.choices[name]._actions)


def _commands() -> list[str]:
    from sinsbench.cli import COMMANDS

    return list(COMMANDS)


@pytest.mark.parametrize("name", _commands())
def test_every_subcommand_help_imports_nothing_heavy(name: str) -> None:
    """``sinsbench CMD --help`` builds a parser: no numpy, rich, canopen, pyserial or sqlalchemy,
    and python-can only where the options are its own (``can.cli``)."""
    loaded = set(_modules_after(f"from sinsbench.cli import main\nmain([{name!r}, '--help'])"))
    allowed = {"can"} if _has_can_cli_options(name) else set()
    assert loaded - allowed == set(), loaded


def test_a_subcommand_imports_only_its_own_module() -> None:
    # ``records`` opens no link, reads no EDS and runs no session; ``coeffs`` needs no session
    # (and nothing of scipy); a countdown without a history has no sqlalchemy
    loaded = _modules_after("from sinsbench.cli import main\nmain(['records', '--dir', '/nonexistent'])")
    assert set(loaded) <= {"rich"}, loaded
    loaded = _modules_after(
        "from sinsbench.cli import main\n"
        "main(['countdown', '--link', 'uart', '--port', 'socket://127.0.0.1:1', '--lat', '1', '--alt', '1', "
        "'--history', 'off'])"
    )
    assert "sqlalchemy" not in loaded and "sinsbench.drivers" in loaded, loaded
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
