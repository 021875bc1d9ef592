"""One text for a UNIX time (a 0x2300 stamp, a 0x2400 lab date) wherever it is shown: the
session's sentences, the console and ``status`` (its tables and --json)."""

from __future__ import annotations

from sinsbench.session.view import stamp_text, utc


def test_a_stamp_reads_the_same_in_a_sentence_and_in_status() -> None:
    assert utc(1_700_000_000) == "2023-11-14T22:13:20Z" == stamp_text(1_700_000_000)
    assert utc(0) is None and stamp_text(0) == "none (0)"  # never set: null in JSON, said in words
    assert utc(2**32 - 1) == "2106-02-07T06:28:15Z"  # the UINT32 stamp's last second
