"""The project's documents are its own and say what the program does: no pointer outside the
repository, every exit code listed, the JSON keys and the command options as the program has them."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import pytest

from sinsbench import errors
from sinsbench.cli import _parser, main

from .conftest import short_settle_args

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")


USAGE = (ROOT / "docs" / "usage.md").read_text(encoding="utf-8")


def _generator():
    """docs/generate.py, the script that writes the generated reference pages."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("docs_generate", ROOT / "docs" / "generate.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def section(name: str, text: str = USAGE) -> str:
    m = re.search(rf"<!-- {name} -->\n(.*?)<!-- /{name} -->", text, re.S)
    assert m, f"docs/usage.md has no <!-- {name} --> section"
    return m.group(1)


def test_the_readme_is_a_front_page() -> None:
    """What it is, the two commands, a quick start, links: at most 200 lines and 2,000 words."""
    assert len(README.splitlines()) <= 200
    assert len(README.split()) <= 2000
    for page in ("usage.md", "cli.md", "result.md", "exit-codes.md", "method.md", "icd.md"):
        assert f"(docs/{page})" in README, page
        assert (ROOT / "docs" / page).is_file(), page
    assert "<!-- install-and-run -->" in README and "<!-- test-command -->" in README


def test_the_cli_reference_is_what_the_parser_prints() -> None:
    """docs/cli.md is every subcommand's --help as the parser has it now (docs/generate.py)."""
    gen = _generator()
    assert (ROOT / "docs" / "cli.md").read_text(encoding="utf-8") == gen.cli_reference(), (
        "docs/cli.md differs from the parser: run docs/generate.py"
    )


def test_the_exit_codes_page_is_the_exception_tree() -> None:
    gen = _generator()
    page = (ROOT / "docs" / "exit-codes.md").read_text(encoding="utf-8")
    assert page == gen.exit_codes(), "docs/exit-codes.md differs from the code: run docs/generate.py"
    listed = {int(c) for c in re.findall(r"^\| (\d+) \|", page, re.M)}
    constants = {v for k, v in vars(errors).items() if k.startswith("EXIT_") and isinstance(v, int)}
    assert constants <= listed
    assert {0, 2, 3, 4, 5, 6, 7, 8, 9} <= listed


def test_no_document_points_outside_the_project() -> None:
    docs = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "profiles").glob("*.toml"))]
    for path in docs:
        assert "../shared" not in path.read_text(encoding="utf-8"), path
    for name in ("method.md", "icd.md"):
        assert (ROOT / "docs" / name).is_file() and f"(docs/{name})" in README


def test_method_cites_the_paper_and_keeps_the_section_numbers_the_code_cites() -> None:
    method = (ROOT / "docs" / "method.md").read_text(encoding="utf-8")
    assert "Taghavi" in method and "Abdoli" in method and "Pre-launch Compensation" in method
    cited = set()
    for path in (ROOT / "sinsbench").rglob("*.py"):
        cited |= set(re.findall(r"method\.md §(\d+)", path.read_text(encoding="utf-8")))
    headings = set(re.findall(r"^## (\d+)\.", method, re.M))
    assert cited and cited <= headings, f"cited §{sorted(cited)}, the page has §{sorted(headings)}"


def _resolve(doc, path: str) -> bool:
    node = doc
    for part in path.split("."):
        many = part.endswith("[]")
        key = part[:-2] if many else part
        if not isinstance(node, dict) or key not in node:
            return False
        node = node[key]
        if many:
            if not isinstance(node, list) or not node:
                return False
            node = node[0]
    return True


@pytest.mark.slow
def test_the_result_page_names_every_key_of_a_real_result(tmp_path: Path) -> None:
    """docs/result.md lists exactly the key paths of the reference demos' result.json (docs/generate.py)."""
    gen = _generator()
    results = []
    for k, options in enumerate(gen.REFERENCE_DEMOS):
        folder = tmp_path / f"r{k}"
        args = ["demo", "--yes", "--history", "off", "--record", str(folder), *options]
        assert main([*args, *short_settle_args(tmp_path)]) == 0
        results.append(json.loads((folder / "result.json").read_text(encoding="utf-8")))
    page = (ROOT / "docs" / "result.md").read_text(encoding="utf-8")
    documented = set(re.findall(r"^\| (?:\*\*)?`([^`]+)`(?:\*\*)? \|", page, re.M))
    real = {path for path, _ in gen.key_paths(results)}
    assert real - documented == set(), f"keys of result.json not in docs/result.md: {sorted(real - documented)}"
    extra = documented - real - {k for r in results for k in r}  # a top-level object's row is its note
    assert extra == set(), f"docs/result.md names keys the result lacks: {sorted(extra)}"
    keys = ("status", "corrections.f_b.sigma_m_s2", "review.go", "written.verified")
    assert all(_resolve(results[0], k) for k in keys)


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    """Each subcommand's full parser (the CLI builds a subcommand's options only when it is named)."""

    def subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
        return dict(next(a for a in p._actions if isinstance(a, argparse._SubParsersAction)).choices)

    return {name: subparsers(_parser(name))[name] for name in subparsers(_parser())}


GLOBAL = {"--help", "--verbose", "--log-file"}
"""Options every command takes (the manual's "Every command" bullet)."""


def _options(p: argparse.ArgumentParser) -> set[str]:
    return {o for a in p._actions for o in a.option_strings if o.startswith("--") and o not in GLOBAL}


def test_the_manual_commands_match_their_help() -> None:
    text = section("commands")
    bullets = {}
    for m in re.finditer(r"^- (?:`sinsbench (\w+)|(session options))(.*?)(?=^- |\Z)", text, re.M | re.S):
        bullets[m.group(1) or m.group(2)] = m.group(0)
    shared = {
        "demo": ["session options"],
        "countdown": ["session options"],
        "coeffs": ["countdown"],
        "status": ["countdown"],
    }
    commands = _subcommands()
    assert set(commands) <= set(bullets), f"commands without an entry in docs/usage.md: {set(commands) - set(bullets)}"
    for name, parser in commands.items():
        said = set(re.findall(r"--[a-z][\w-]*", bullets[name]))
        known = _options(parser)
        assert said <= known, f"docs/usage.md {name}: no such option {said - known}"
        for other in shared.get(name, []):
            said |= set(re.findall(r"--[a-z][\w-]*", bullets[other]))
        assert known <= said, f"docs/usage.md {name}: options not described: {sorted(known - said)}"
    session_said = set(re.findall(r"--[a-z][\w-]*", bullets["session options"]))
    assert session_said <= _options(commands["demo"]) and session_said <= _options(commands["countdown"])
