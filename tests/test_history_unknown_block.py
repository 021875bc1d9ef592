"""``sinsbench history SERIAL`` for a block the history does not know: a bad argument (exit 2,
docs/exit-codes.md), said in one line that names the serial, the history and the blocks it knows;
no traceback, nothing on stdout."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sinsbench.cli import main
from sinsbench.errors import EXIT_OK, EXIT_USAGE
from sinsbench.history.entry import Correction, SessionEntry
from sinsbench.history.store import HistoryStore


def _entry(serial: str) -> SessionEntry:
    cs = tuple(Correction(kind, ax, 1e-5 * ax, 1e-6, True) for kind in ("f_b", "g_b") for ax in range(3))
    return SessionEntry(
        digest=serial.rjust(64, "0"), serial=serial, started_utc="2026-12-01T00:00:00Z", started_s=1.7e9,
        status="written", identity={"serial": int(serial), "coefficient_crc": 7}, review_go=True, corrections=cs,
    )  # fmt: skip


def test_a_block_the_history_does_not_know_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    h = str(tmp_path / "h.sqlite")
    assert main(["history", "42", "--history", h]) == EXIT_USAGE  # an empty history
    out, err = capsys.readouterr()
    assert out == "" and "no block of serial 42" in err and "holds no sessions yet" in err
    assert "Traceback" not in err
    with HistoryStore(h) as store:
        assert store.add(_entry("9")) and store.add(_entry("17"))
    assert main(["history", "42", "--history", h, "--json"]) == EXIT_USAGE
    out, err = capsys.readouterr()
    assert out == "" and "no block of serial 42" in err and "whose blocks are 9, 17" in err
    assert h in err and "Traceback" not in err and "--virtual" not in err  # a history named: not the virtual one's
    assert main(["history", "9", "--history", h, "--json"]) == EXIT_OK  # a block it knows
    assert json.loads(capsys.readouterr().out)["serial"] == "9"
