"""The layer rules of docs/architecture.md, kept: every import of every module under ``sinsbench/``
and ``drivers/`` (at any depth, inside functions too) is one its layer may make.

The layers and the rules are in :mod:`tests.layers` (``python -m tests.layers --dot`` draws the
graph); the imports that break a rule today, each with its reason, are in ``ALLOWED_VIOLATIONS``
below: this test fails on any other, and on an entry whose import is gone.
"""

from __future__ import annotations

import graphlib
from pathlib import Path

import pytest

from .layers import (
    LAYERS,
    MAY_IMPORT,
    MODULE_MAY_IMPORT,
    ORDER,
    PACKAGES,
    ROOT,
    Import,
    as_dot,
    as_text,
    graph,
    imports_of,
    layer_of,
    module_name,
    modules,
    problem,
    violations,
    walk,
)

# --- known violations -------------------------------------------------------------------------
# (importing module, imported module or package; a package covers its modules): why it is still
# here. The list that the move into subpackages left is empty: keep it so. Never add an
# entry: fix the import, or change the rule in tests/layers.py and docs/architecture.md together.
ALLOWED_VIOLATIONS: dict[tuple[str, str], str] = {}


def allowed(imp: Import) -> bool:
    """Whether ``imp`` is a known violation of :data:`ALLOWED_VIOLATIONS`."""
    return any(imp.module == m and (imp.target == t or imp.target.startswith(t + ".")) for m, t in ALLOWED_VIOLATIONS)


def _where(imp: Import) -> str:
    return f"{imp.path.relative_to(ROOT)}:{imp.line}"


def test_every_module_is_in_a_layer() -> None:
    names = [module_name(p) for p in modules()]
    assert len(names) > 50 and "sinsbench.session.runner" in names and "sinsbench.drivers.uart" in names
    unplaced = [n for n in names if layer_of(n) is None]
    assert not unplaced, f"modules in no layer (add them to tests/layers.py LAYERS): {unplaced}"


def test_no_new_import_breaks_a_layer_rule() -> None:
    new = [f"{_where(imp)}: {why}" for imp, why in violations() if not allowed(imp)]
    assert not new, "imports that break the layer rules (docs/architecture.md):\n" + "\n".join(new)


def test_every_allowed_violation_still_happens() -> None:
    """The allow-list only shrinks: an entry whose import is gone (fixed) must be removed."""
    found = violations()
    stale = [
        f"{m} -> {t}"
        for m, t in ALLOWED_VIOLATIONS
        if not any(imp.module == m and (imp.target == t or imp.target.startswith(t + ".")) for imp, _ in found)
    ]
    assert not stale, f"fixed: remove from ALLOWED_VIOLATIONS in tests/test_layers.py: {stale}"


def test_the_rules_are_layered() -> None:
    """A layer imports only layers at or below it in ORDER: the rules allow no cycle."""
    rank = {name: i for i, name in enumerate(ORDER)}
    assert set(rank) == set(MAY_IMPORT) == set(LAYERS.values())
    rules = [*MAY_IMPORT.items(), *((m, a) for m, a in MODULE_MAY_IMPORT.items())]
    for who, may in rules:
        here = rank[layer_of(who) or who]
        above = sorted(b for b in may if rank[b] > here)
        assert not above, f"{who} may import {above}, above it in ORDER"
    for layer in ("core", "estimators", "protocol", "files", "drivers", "session", "sim", "console", "cli"):
        assert "drivers" not in MAY_IMPORT[layer] or layer == "drivers", layer
    assert "drivers" in MAY_IMPORT["commands"]


def test_no_module_imports_itself_through_others() -> None:
    """No import circle between modules (``a`` imports ``b`` imports ``a``, deferred imports too):
    one of them holds what both need."""
    project = {i.module for i in walk()}
    deps: dict[str, set[str]] = {m: set() for m in project}
    for i in walk():
        if i.target in project and i.target != i.module:
            deps[i.module].add(i.target)
    try:
        graphlib.TopologicalSorter(deps).prepare()
    except graphlib.CycleError as exc:
        pytest.fail(f"an import circle: {' -> '.join(exc.args[1])}")


def test_the_walk_finds_who_imports_the_drivers() -> None:
    """The rules are kept on the real imports: the commands (the composition root) and the
    simulator's harness import ``drivers``, and no other module outside it does."""
    importers = {i.module for i in walk() if layer_of(i.target) == "drivers" and layer_of(i.module) != "drivers"}
    assert "sinsbench.commands.common" in importers
    assert all(layer_of(m) == "commands" or m in MODULE_MAY_IMPORT for m in importers), importers


FAKE = Path(ROOT / "sinsbench" / "_fake.py")


def _check(module: str, source: str) -> list[str | None]:
    return [problem(i) for i in imports_of(FAKE, source, module) if i.target != "__future__"]


@pytest.mark.parametrize(
    ("module", "source", "broken"),
    [
        # the core: no I/O, no file format, no session, simulator or driver, even deferred
        ("sinsbench.core.earth", "import numpy as np\nfrom scipy.spatial.transform import Rotation", False),
        ("sinsbench.core.earth", "def f():\n    import os", True),
        ("sinsbench.core.earth", "import threading", True),
        ("sinsbench.core.earth", "import json", True),
        ("sinsbench.core.earth", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import serial", True),
        ("sinsbench.core.earth", "from sinsbench.session import runner", True),
        ("sinsbench.core.earth", "from ..sim import physics", True),
        ("sinsbench.core.earth", "from . import site", False),
        ("sinsbench.estimators.paper", "from sinsbench.core.fitting import fit", False),
        ("sinsbench.estimators.paper", "from sinsbench.files.device_profile import ReviewLimits", True),
        ("sinsbench.estimators.paper", "import rich", True),
        ("sinsbench.protocol.pdo", "import struct, binascii, zlib\nfrom .samples import SampleBatch", False),
        ("sinsbench.protocol.pdo", "import can", True),
        ("sinsbench.protocol.pdo", "from sinsbench.session.identity import check_identity", True),
        # the session: never a driver, the simulator, a command, the CLI or the console
        ("sinsbench.session.runner", "from sinsbench.protocol import abort\nimport threading, time", False),
        (
            "sinsbench.session.runner",
            "class S:\n    def run(self):\n        from sinsbench.drivers.base import LinkError",
            True,
        ),
        ("sinsbench.session.runner", "from sinsbench.sim.block import VirtualBlock", True),
        ("sinsbench.session.runner", "from sinsbench.commands.common import EXIT_OK", True),
        ("sinsbench.session.runner", "import sinsbench.cli", True),
        ("sinsbench.session.runner", "from sinsbench import console", True),
        ("sinsbench.session.review", "import time", True),
        ("sinsbench.session.review", "from sinsbench.files.device_profile import ReviewLimits", True),
        ("sinsbench.session.records", "from sinsbench.files.device_profile import DeviceProfile\nimport os", False),
        # the simulator: never the session, a command or a driver (the harness alone may connect one)
        ("sinsbench.sim.block", "from sinsbench.session.writeback import write_corrections", True),
        ("sinsbench.sim.block", "from sinsbench.commands import common", True),
        ("sinsbench.sim.block", "from sinsbench.drivers.uart import UartLink", True),
        ("sinsbench.sim.harness", "from sinsbench.drivers.uart import UartLink", False),
        # the drivers: never the session, the simulator or a command
        (
            "sinsbench.drivers.uart",
            "from .base import BlockLink\nfrom sinsbench.protocol import od\nimport serial",
            False,
        ),
        ("sinsbench.drivers.uart", "from sinsbench.session.review import review", True),
        ("sinsbench.drivers.uart", "def f():\n    from sinsbench.sim import uart_server", True),
        ("sinsbench.drivers.uart", "from sinsbench.commands.common import open_link", True),
        # the composition root imports everything; a real-block command never the simulator
        (
            "sinsbench.commands.session",
            "from sinsbench.drivers.uart import UartLink\nfrom sinsbench.sim import block",
            False,
        ),
        ("sinsbench.commands.status", "def f():\n    from sinsbench.sim.scenarios import load_scenario", True),
        # drivers/ is imported as sinsbench.drivers: its folder's own name is a module in no layer
        ("sinsbench.commands.common", "from drivers.uart import UartLink", True),
        ("sinsbench.commands.common", "from sinsbench.sim.scenarios import load_site", True),
        ("sinsbench.commands.status", "from sinsbench.cli import main", True),
        ("sinsbench.cli", "from sinsbench.drivers.base import LinkError", True),
        ("sinsbench.newthing", "import numpy", True),
    ],
)
def test_a_rule_refuses_what_it_says(module: str, source: str, broken: bool) -> None:
    """Each rule fails on the import it forbids (wherever it is written) and passes what it allows."""
    found = _check(module, source)
    assert found
    assert any(found) is broken, found


def test_imports_are_resolved_as_python_does() -> None:
    src = (
        "from . import abort\nfrom .samples import SampleBatch\nfrom sinsbench import __version__\n"
        "def f():\n    from ..core import units\n    import can.interfaces\n"
    )
    found = imports_of(FAKE, src, "sinsbench.protocol.pdo")
    assert [(i.target, i.deferred) for i in found] == [
        ("sinsbench.protocol.abort", False),
        ("sinsbench.protocol.samples", False),
        ("sinsbench", False),
        ("sinsbench.core.units", True),
        ("can.interfaces", True),
    ]
    assert [i.target for i in imports_of(FAKE, "from .base import BlockLink", "sinsbench.drivers.uart")] == [
        "sinsbench.drivers.base"
    ]
    init = ROOT / "sinsbench" / "estimators" / "__init__.py"
    assert [i.target for i in imports_of(init, "from .batch import BatchEstimator")] == ["sinsbench.estimators.batch"]


def test_the_walk_sees_deferred_imports_of_the_code() -> None:
    """cli.py imports its commands inside functions: the walk sees them."""
    cli = [i for i in walk() if i.module == "sinsbench.cli"]
    assert any(i.deferred and i.target == "sinsbench.commands.common" for i in cli)


def test_the_graph_counts_layer_to_layer_imports() -> None:
    g = graph()
    assert ("commands", "drivers") in g and ("drivers", "commands") not in g
    assert all(a != b for a, b in g)
    n, _ = g[("estimators", "core")]
    pairs = {(i.module, i.target) for i in walk() if (layer_of(i.module), layer_of(i.target)) == ("estimators", "core")}
    assert n == len(pairs) > 0
    assert ("session", "drivers") not in g and ("sim", "session") not in g
    assert all(bad == 0 for _, bad in g.values())  # no import breaks a rule (a broken one is drawn red)
    text, dot = as_text(g), as_dot(g)
    assert "estimators -> core" in " ".join(text.split()) and dot.startswith("digraph")
    assert f'"estimators" -> "core" [label="{n}"]' in dot


def test_the_architecture_page_states_these_rules() -> None:
    """docs/architecture.md's table of what may import what is MAY_IMPORT, cell for cell, and the
    page and the README say how to draw the graph."""
    page = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    rows = [line for line in page.splitlines() if line.startswith("| ")]
    header = next(r for r in rows if r.startswith("| imports → |"))
    columns = [c.strip() for c in header.strip("|").split("|")][1:]
    table = {}
    for r in rows:
        cells = [c.strip() for c in r.strip("|").split("|")]
        if cells[0].startswith("**") and len(cells) == len(columns) + 1:
            table[cells[0].strip("*")] = {col for col, cell in zip(columns, cells[1:], strict=True) if cell == "✓"}
    assert set(table) == set(MAY_IMPORT) - {"root", "errors"}
    for layer, said in table.items():
        assert said == MAY_IMPORT[layer] & set(columns), f"docs/architecture.md, row {layer}"
    assert "python -m tests.layers --dot" in page
    assert "(docs/architecture.md)" in (ROOT / "README.md").read_text(encoding="utf-8")


def test_the_independent_block_shares_no_code_with_the_project() -> None:
    """tests/independent_block/ is a SINS-R1 from the ICD alone: it imports nothing of sinsbench or drivers."""
    files = sorted((ROOT / "tests" / "independent_block").glob("*.py"))
    assert len(files) >= 4
    shared = [f"{_where(i)}: {i.target}" for p in files for i in imports_of(p) if i.target.split(".")[0] in PACKAGES]
    assert not shared, shared
