"""bench/accuracy.py's --pad-seed-offset (docs/benchmarks.md "Round 4 — the final code"): the pad
cases' seeds move by the offset, so the final round's fresh seeds come from the script itself."""

from __future__ import annotations

import pytest

from bench.accuracy import main


@pytest.mark.slow
def test_pad_seed_offset_moves_the_seeds(capsys) -> None:
    assert main(["--no-still", "--pad", "warm-up", "--pad-sessions", "1", "--pad-seed-offset", "100000"]) == 0
    out = capsys.readouterr().out
    assert "(seeds 194000–194000)" in out  # warm-up is the 5th pad case: 90000 + 4·1000 + 100000
    assert "| g_b X |" in out
