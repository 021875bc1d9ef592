"""bench/accuracy.py's --seed-offset (docs/benchmarks.md "The bound on every grade of block"): the
still cases' seeds move by the offset, so a second, independent draw of a case comes from the
script itself."""

from __future__ import annotations

import pytest

from bench.accuracy import main


@pytest.mark.slow
def test_seed_offset_moves_the_still_cases_seeds(capsys) -> None:
    argv = ["--grades", "ARW 0.05, VRW 150", "--sessions", "1", "--batch-only", "--pad-sessions", "0"]
    assert main([*argv, "--seed-offset", "1000000"]) == 0
    out = capsys.readouterr().out
    assert "(seeds 1110000–1110000)" in out  # the 11th still case: 10000·11 + 1000000
    assert "| g_b Z |" in out
