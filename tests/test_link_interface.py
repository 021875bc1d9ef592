"""The one link interface: every optional capability of a link has a default on
:class:`sinsbench.link.BlockLink`, so nothing asks a link ``hasattr``. That only the composition
root imports ``drivers`` is a layer rule (tests/test_layers.py)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from .conftest import open_link

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "sinsbench"


def _sources() -> list[tuple[Path, ast.Module]]:
    return [(p, ast.parse(p.read_text(), str(p))) for p in sorted(PACKAGE.rglob("*.py"))]


def test_nothing_asks_a_link_hasattr_or_getattr() -> None:
    found = []
    drivers = [(p, ast.parse(p.read_text())) for p in sorted((ROOT / "drivers").glob("*.py"))]
    for path, tree in [*_sources(), *drivers]:
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.args):
                continue
            if node.func.id in ("hasattr", "getattr") and "link" in ast.unparse(node.args[0]):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {ast.unparse(node)}")
    assert not found, found


@pytest.mark.parametrize("kind", ["uart-pty", "can-virtual"])
def test_every_capability_answers_on_both_links(kind: str) -> None:
    with open_link(kind, start=False) as (block, _server, link):
        can = kind.startswith("can")
        assert link.has_pdo_mapping is can and link.has_heartbeat is can
        assert link.bootups == 0 and link.heartbeat_missing() is False
        mapping = link.read_mapping()
        assert (len(mapping) == 4) if can else mapping == []
        assert len(link.read_layout(mapping)) == (4 if can else 0) and len(link.layout) == (4 if can else 0)
        # the heartbeat reports the NMT state (CAN); a UART link has none to wait for
        assert link.wait_for_heartbeat(5.0) == ("PRE-OPERATIONAL" if can else None)
        link.set_reply_window(1.5)
        assert link.reply_window_s == 1.5 and link.read(0x1018, 4) == block.serial
        link.stop_capture(object())  # never started: nothing to stop, on either link
