"""The project's documents are its own and say what the program does: no pointer outside the
repository, every exit code listed, the JSON keys and the command options as the program has them."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import pytest

from sinsbench.cli import _parser, main
from sinsbench.commands import common

from .conftest import short_settle_args

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")


def section(name: str) -> str:
    m = re.search(rf"<!-- {name} -->\n(.*?)<!-- /{name} -->", README, re.S)
    assert m, f"README has no <!-- {name} --> section"
    return m.group(1)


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


def test_every_exit_code_is_in_the_readme() -> None:
    table = section("exit-codes")
    listed = {int(c) for c in re.findall(r"^\| (\d+) \|", table, re.M)}
    constants = {v for k, v in vars(common).items() if k.startswith("EXIT_") and isinstance(v, int)}
    assert constants <= listed, f"exit codes {sorted(constants - listed)} are not in the README"
    assert {0, 2, 3, 4, 5, 6, 7, 8, 9, 129, 130, 143} <= listed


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
def test_the_json_keys_the_readme_names_are_the_real_ones(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    short = ["--align-seconds", "12", "--stage-seconds", "12", "--mark-seconds", "1.2", "--settle-seconds", "2"]
    assert main(["demo", "--yes", "--json", "--record", str(tmp_path / "r"), *short, *short_settle_args(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    keys = re.findall(r"`([a-z_][\w.\[\]]*)`", section("json-keys"))
    assert len(keys) > 10
    missing = [k for k in keys if not _resolve(result, k)]
    assert not missing, f"the README names JSON keys the result does not have: {missing}"


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    """Each subcommand's full parser (the CLI builds a subcommand's options only when it is named)."""

    def subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
        return dict(next(a for a in p._actions if isinstance(a, argparse._SubParsersAction)).choices)

    return {name: subparsers(_parser(name))[name] for name in subparsers(_parser())}


GLOBAL = {"--help", "--verbose", "--log-file"}
"""Options every command takes (the README's "Every command" bullet)."""


def _options(p: argparse.ArgumentParser) -> set[str]:
    return {o for a in p._actions for o in a.option_strings if o.startswith("--") and o not in GLOBAL}


def test_the_readme_commands_match_their_help() -> None:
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
    assert set(commands) <= set(bullets), f"commands without a README entry: {set(commands) - set(bullets)}"
    for name, parser in commands.items():
        said = set(re.findall(r"--[a-z][\w-]*", bullets[name]))
        known = _options(parser)
        assert said <= known, f"README {name}: no such option {said - known}"
        for other in shared.get(name, []):
            said |= set(re.findall(r"--[a-z][\w-]*", bullets[other]))
        assert known <= said, f"README {name}: options not described: {sorted(known - said)}"
    session_said = set(re.findall(r"--[a-z][\w-]*", bullets["session options"]))
    assert session_said <= _options(commands["demo"]) and session_said <= _options(commands["countdown"])
