"""``sinsbench status`` on a block written from the ICD alone (``tests/independent_block``): over
UART it asks only for what the ICD says a UART block has. The ICD lists the error register 0x1001
for CANopen only; a UART block without it is conformant, and status read it and failed (exit 4,
"no such object")."""

from __future__ import annotations

import json

import pytest

from sinsbench.cli import main
from sinsbench.errors import EXIT_OK
from tests.independent_block import make_block
from tests.test_independent_block import served, shipped


@pytest.mark.parametrize("link", ["uart", "can"])
def test_status_on_an_icd_block_reads_the_error_register_where_the_link_offers_it(
    link: str, capsys: pytest.CaptureFixture[str]
) -> None:
    block = make_block(shipped(), link)
    if link == "uart":  # as the ICD allows: 0x1001 is CANopen's
        del block.entries[(0x1001, 0)]
    with served(link, block) as args:
        assert main(["status", *args, "--json"]) == EXIT_OK
        s = json.loads(capsys.readouterr().out)
        assert s["identity"]["serial"] == block.serial and s["profile_matches"]
        assert s["error_register"] == (None if link == "uart" else 0)
        assert main(["status", *args]) == EXIT_OK  # the tables too
    text = capsys.readouterr().out
    assert ("error register" in text) == (link == "can")
