"""The one rule both links' reply waits follow (:func:`sinsbench.drivers.base.reply_wait`): wait to
the window's end; past it, the block's silence once the host's reader looked after the window
without the reply (or does not read at all), the host's lateness once its grace ran out first,
and till then wait on to the grace's end."""

from __future__ import annotations

import pytest

from sinsbench.drivers.base import Miss, reply_wait

DEADLINE, GRACE = 10.0, 1.0


@pytest.mark.parametrize(
    ("now", "heard", "reading", "expected"),
    [
        (9.75, 9.5, True, 0.25),  # the window is open: wait to its end
        (9.75, 12.0, False, 0.25),  # open, whatever the reader does
        (10.0, 10.0, True, Miss.SILENT),  # the reader looked at the window's end: no reply there
        (10.5, 10.25, True, Miss.SILENT),  # looked after the end
        (10.5, 9.5, False, Miss.SILENT),  # not reading at all: nothing but the block to wait for
        (10.25, 9.5, True, 0.75),  # not looked since the end: wait on to the grace's end
        (11.0, 9.5, True, Miss.HOST_LATE),  # the grace ran out first: the host was late
        (12.0, 9.99, True, Miss.HOST_LATE),
    ],
)
def test_a_reply_window_is_judged_by_when_the_reader_looked(
    now: float, heard: float, reading: bool, expected: float | Miss
) -> None:
    got = reply_wait(now, DEADLINE, heard, reading, GRACE)
    if isinstance(expected, Miss):
        assert got is expected
    else:
        assert got == pytest.approx(expected)
