"""The layers of sinsbench, what each may import, and the import graph they make.

One AST walk of every module under ``sinsbench/`` and ``drivers/`` (imports at any depth: inside
functions, classes and ``if TYPE_CHECKING:`` blocks too, since a deferred import is still a
dependency), used by ``tests/test_layers.py`` to keep the rules and by this module's command to
draw the graph (docs/architecture.md)::

    .venv/bin/python -m tests.layers          # layer -> layer, with counts, as text
    .venv/bin/python -m tests.layers --dot    # the same as Graphviz DOT (| dot -Tsvg > layers.svg)

Not seen: imports by a computed name (``importlib.import_module(f"sinsbench.commands.{mod}")`` in
``cli.py``, which may import the commands anyway).
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = {"sinsbench": "sinsbench", "drivers": "sinsbench.drivers"}
"""The source folders walked, and the dotted name each is imported as: ``drivers/`` is the top-level
folder of the layout and ships as ``sinsbench.drivers`` (the ``sinsbench/drivers`` link, and the
wheel)."""
PACKAGES = ("sinsbench", "drivers")
"""The project's first-party top-level names (``drivers`` only as the folder: an ``import drivers``
is an import of a module in no layer)."""

# --- the layers --------------------------------------------------------------------------------
LAYERS = {
    "sinsbench": "root",  # the package's __init__: the version, nothing else
    "sinsbench.errors": "errors",
    "sinsbench.core": "core",
    "sinsbench.estimators": "estimators",
    "sinsbench.protocol": "protocol",
    "sinsbench.files": "files",
    "sinsbench.link": "link",
    "sinsbench.turntable": "link",  # the turntable interface, beside the link's: the session talks to both
    "sinsbench.session": "session",
    "sinsbench.history": "history",
    "sinsbench.sim": "sim",
    "sinsbench.console": "console",
    "sinsbench.commands": "commands",
    "sinsbench.cli": "cli",
    "sinsbench.drivers": "drivers",
}
"""Module (or package) → layer; a module is in the layer of its longest listed prefix."""

ORDER = ("root", "errors", "core", "estimators", "protocol", "files", "link", "drivers", "session", "history", "sim",
         "console", "commands", "cli")  # fmt: skip
"""The layers bottom-up (the graph's order)."""

_PURE_FIRST_PARTY = {"root", "errors"}
MAY_IMPORT: dict[str, set[str]] = {
    "root": set(),
    "errors": {"errors"},
    "core": {"core", *_PURE_FIRST_PARTY},
    "estimators": {"estimators", "core", *_PURE_FIRST_PARTY},
    "protocol": {"protocol", "core", *_PURE_FIRST_PARTY},
    "files": {"files", "protocol", "core", *_PURE_FIRST_PARTY},
    "link": {"link", "protocol", "core", *_PURE_FIRST_PARTY},
    "drivers": {"drivers", "link", "files", "protocol", "core", *_PURE_FIRST_PARTY},
    "session": {"session", "link", "estimators", "files", "protocol", "core", *_PURE_FIRST_PARTY},
    "history": {"history", "session", "estimators", "files", "protocol", "core", *_PURE_FIRST_PARTY},
    "sim": {"sim", "link", "files", "protocol", "core", *_PURE_FIRST_PARTY},
    "console": {"console", "session", "link", "estimators", "files", "protocol", "core", *_PURE_FIRST_PARTY},
    "commands": set(ORDER) - {"cli"},  # the composition root: everything but the parser above it
    "cli": set(ORDER) - {"drivers"},  # the parser and the exit codes; links are opened by the commands
}
"""Layer → the project layers its modules may import. Together: only ``commands`` (and the
simulator's harness) imports ``drivers``; the session, the simulator and the drivers never import
one another (the session talks to a link through its interface, handed in by a command); nothing
below ``commands`` imports ``commands``, ``cli`` or ``console``."""

MODULE_MAY_IMPORT: dict[str, set[str]] = {
    # the go/no-go is a pure decision (numbers in, a verdict out): its limits come in as a value
    "sinsbench.session.review": {"session", "estimators", "core", *_PURE_FIRST_PARTY},
    # the one place that starts a virtual block and connects a real link to it, for the CLI,
    # accept and the tests: composition like commands/, so it may import drivers
    "sinsbench.sim.harness": MAY_IMPORT["sim"] | {"drivers"},
}
"""Modules whose rule differs from their layer's (it replaces it)."""

SIM_COMMANDS = {"accept", "allan", "offline", "session", "sim"}
"""The commands that use the simulator (``demo`` is in ``commands/session.py``); every other module of
``commands/`` serves real blocks and records, and never imports ``sinsbench.sim``."""

PURE = {"core", "estimators", "protocol", "errors"}
"""Layers held to :data:`PURE_STDLIB` and :data:`NUMERIC` outside the project."""
PURE_MODULES = {"sinsbench.session.review"}
"""Modules outside those layers held to the same."""

PURE_STDLIB = {
    "__future__", "abc", "array", "binascii", "bisect", "cmath", "collections", "copy", "dataclasses",
    "decimal", "difflib", "enum", "fractions", "functools", "hashlib", "heapq", "itertools", "math",
    "numbers", "operator", "re", "statistics", "string", "struct", "textwrap", "types", "typing", "zlib",
}  # fmt: skip
"""The standard library a pure layer may use: computation only. Refused by omission, among others:
``os``, ``io``, ``sys``, ``pathlib``, ``shutil``, ``tempfile`` (files), ``socket``, ``select``,
``fcntl``, ``termios``, ``tty`` (ports and terminals), ``threading``, ``multiprocessing``,
``subprocess``, ``signal``, ``queue`` (concurrency), ``time`` (the clock), ``logging``, ``warnings``
(output), ``random`` (global state: numpy's ``Generator`` is passed in), and the file formats
``tomllib``, ``json``, ``configparser``, ``csv``, ``pickle``, ``sqlite3`` (parsing files is the
``files`` layer's job). A module that does none of that may be added here."""
PURE_EXCEPTIONS = {
    # the dictionary keeps the Path of the EDS it was read from (a value the links hand to canopen);
    # it opens nothing: reading the file is sinsbench.files.eds's
    ("sinsbench.protocol.od", "pathlib"),
}
"""(pure module, standard module) pairs allowed for a reason given beside each."""
NUMERIC = {"numpy", "scipy"}
"""The third-party packages a pure layer may use (no ``serial``, ``can``, ``canopen``, ``rich``,
``matplotlib``)."""

# --- the walk ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Import:
    """One imported module, as a module of the project sees it."""

    module: str
    """The importing module, dotted (``sinsbench.session.review``)."""
    target: str
    """The imported module, dotted and absolute; for ``from X import Y`` it is ``X.Y`` when that is a
    module of the project, else ``X``."""
    path: Path
    line: int
    deferred: bool
    """Inside a function (imported when it runs, not with the module)."""


def module_name(path: Path) -> str:
    """``sinsbench/session/review.py`` → ``sinsbench.session.review``, ``drivers/uart.py`` →
    ``sinsbench.drivers.uart`` (a package: its ``__init__``)."""
    first, *rest = path.relative_to(ROOT).with_suffix("").parts
    parts = [*FOLDERS.get(first, first).split("."), *rest]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> list[Path]:
    """Every module of the source folders, sorted (``sinsbench/drivers``, the link to ``drivers/``,
    is walked once, as ``drivers/``)."""
    link = ROOT / "sinsbench" / "drivers"
    return sorted(p for folder in FOLDERS for p in (ROOT / folder).rglob("*.py") if not p.is_relative_to(link))


def _is_project_module(name: str) -> bool:
    p = ROOT.joinpath(*name.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def _absolute(module: str, is_package: bool, level: int, name: str | None) -> str:
    """The absolute name of a relative import ``from .name`` (``level`` dots) in ``module``."""
    base = module.split(".")
    base = base if is_package else base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join([*base, name] if name else base)


def imports_of(path: Path, source: str | None = None, module: str | None = None) -> list[Import]:
    """Every import in one module (``source``: its text, read from ``path`` when None; ``module``: its
    dotted name, from ``path`` when None), at any depth."""
    module = module_name(path) if module is None else module
    text = path.read_text(encoding="utf-8") if source is None else source
    tree = ast.parse(text, filename=str(path))
    out: list[Import] = []

    def visit(node: ast.AST, deferred: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = deferred or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            if isinstance(child, ast.Import):
                out.extend(Import(module, a.name, path, child.lineno, deferred) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = (
                    _absolute(module, path.name == "__init__.py", child.level, child.module)
                    if child.level
                    else child.module or ""
                )
                for a in child.names:
                    sub = f"{base}.{a.name}"
                    first_party = base.split(".")[0] in PACKAGES
                    target = sub if first_party and a.name != "*" and _is_project_module(sub) else base
                    out.append(Import(module, target, path, child.lineno, deferred))
            visit(child, inner)

    visit(tree, False)
    return list(dict.fromkeys(out))  # ``from x import a, b`` is one import of x


@cache
def walk() -> tuple[Import, ...]:
    """Every import of every module of the packages (parsed once per process)."""
    return tuple(i for p in modules() for i in imports_of(p))


def layer_of(name: str) -> str | None:
    """The layer of a project module, or None (the standard library, a third party, or a module of
    the project that is in no layer)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        prefix = ".".join(parts[:n])
        if prefix == "sinsbench" and n < len(parts):
            return None  # sinsbench.x: x is in no layer (the root is sinsbench/__init__.py alone)
        if prefix in LAYERS:
            return LAYERS[prefix]
    return None


# --- the rules -----------------------------------------------------------------------------------
def problem(imp: Import) -> str | None:
    """What rule ``imp`` breaks (None: it keeps them all)."""
    here = layer_of(imp.module)
    if here is None:
        return f"{imp.module} is in no layer (add it to tests.layers.LAYERS and docs/architecture.md)"
    there = layer_of(imp.target)
    top = imp.target.split(".")[0]
    if there is None and top in PACKAGES:
        return f"imports {imp.target}, a module in no layer"
    if there is not None:
        allowed = MODULE_MAY_IMPORT.get(imp.module, MAY_IMPORT[here])
        if there not in allowed:
            return (
                f"{imp.module} ({here}) imports {imp.target} ({there}); "
                f"it may import the layers {', '.join(sorted(allowed))}"
            )
        command = imp.module.split(".")[2] if imp.module.count(".") >= 2 else ""
        if here == "commands" and there == "sim" and command not in SIM_COMMANDS:
            return (
                f"{imp.module} serves real blocks but imports the simulator ({imp.target}); only the "
                f"commands {', '.join(sorted(SIM_COMMANDS))} use it"
            )
        return None
    pure = here in PURE or imp.module in PURE_MODULES
    if pure and top not in PURE_STDLIB | NUMERIC and (imp.module, top) not in PURE_EXCEPTIONS:
        what = "the I/O, clock, concurrency or file-format module" if top in sys.stdlib_module_names else "the package"
        return (
            f"{imp.module} is pure (no I/O) but imports {what} {imp.target}; pure code may use "
            "tests.layers.PURE_STDLIB, numpy and scipy"
        )
    return None


def violations(walked: Iterable[Import] | None = None) -> list[tuple[Import, str]]:
    """Every import that breaks a rule, allowed or not."""
    out = []
    for imp in walk() if walked is None else walked:
        why = problem(imp)
        if why is not None:
            out.append((imp, why))
    return out


# --- the graph -----------------------------------------------------------------------------------
def graph(walked: Iterable[Import] | None = None) -> dict[tuple[str, str], tuple[int, int]]:
    """Layer → layer (not a layer to itself): (distinct module → module imports, how many of them
    break a rule)."""
    edges: dict[tuple[str, str], set[tuple[str, str]]] = {}
    broken: dict[tuple[str, str], set[tuple[str, str]]] = {}
    for imp in walk() if walked is None else walked:
        a, b = layer_of(imp.module), layer_of(imp.target)
        if a is None or b is None or a == b:
            continue
        edges.setdefault((a, b), set()).add((imp.module, imp.target))
        if problem(imp) is not None:
            broken.setdefault((a, b), set()).add((imp.module, imp.target))
    rank = {name: i for i, name in enumerate(ORDER)}
    order = sorted(edges, key=lambda e: (-rank[e[0]], -rank[e[1]]))
    return {e: (len(edges[e]), len(broken.get(e, ()))) for e in order}


def as_text(g: dict[tuple[str, str], tuple[int, int]]) -> str:
    """One line an edge (``session -> core  15``; ``! 1`` says how many of them break a rule), then
    every import that breaks a rule, with where it is."""
    width = max((len(a) for a, _ in g), default=0)
    lines = [f"{a:<{width}} -> {b:<10} {n:3d}{f'  ! {bad}' if bad else ''}" for (a, b), (n, bad) in g.items()]
    lines.append("(distinct module -> module imports between two layers; ! how many break a rule)")
    broken = violations()
    if broken:
        lines.append("")
        lines.append("imports that break a rule (test_layers fails on any not in its ALLOWED_VIOLATIONS):")
        lines += [f"  {i.path.relative_to(ROOT)}:{i.line}: {why}" for i, why in broken]
    return "\n".join(lines)


def as_dot(g: dict[tuple[str, str], tuple[int, int]]) -> str:
    """The graph in Graphviz DOT (an importer above what it imports); an edge with imports that
    break a rule is red and dashed, labelled ``count (broken !)``."""
    out = ["digraph sinsbench {", '  node [shape=box, fontname="Helvetica"];']
    used = {x for e in g for x in e}
    out += [f'  "{name}";' for name in ORDER if name in used]
    for (a, b), (n, bad) in g.items():
        style = f' ({bad} !)", color=red, fontcolor=red, style=dashed' if bad else '"'
        out.append(f'  "{a}" -> "{b}" [label="{n}{style}];')
    out.append("}")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m tests.layers", description="The package-level import graph of sinsbench and drivers."
    )
    p.add_argument("--dot", action="store_true", help="Graphviz DOT instead of text")
    args = p.parse_args(argv)
    g = graph()
    print(as_dot(g) if args.dot else as_text(g))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
