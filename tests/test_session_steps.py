"""The session's steps on their own: the slew's progress through a plan's turn (SlewWatch), pure,
against counts worked out by hand."""

from __future__ import annotations

from sinsbench.session.confirm import Answer
from sinsbench.session.turn import TURN_SHOWN_SHARE, SlewState, SlewWatch

DT = 0.005  # s, 200 Hz
TIMEOUT_S = 10.0


def test_a_slew_ends_once_the_stream_has_shown_it_and_the_table_is_done() -> None:
    w = SlewWatch(angle=1.0, dt=DT, timeout_s=TIMEOUT_S)
    w.feed(50, 0.3, table_done=False)  # turning, the table still moving
    assert (w.got, w.last_turning, w.table_done) == (50, 50, -1)
    assert not w.ended and w.still_from == -1 and w.state(turning=True) is SlewState.SLEWING
    w.feed(50, 0.3, table_done=True)  # 0.6 rad swept: more than half the commanded turn
    assert w.swept >= TURN_SHOWN_SHARE * w.angle and w.ended
    assert w.still_from == 100 and w.state(turning=True) is SlewState.SLEWING  # it still turns
    w.feed(50, None, table_done=False)  # still; the table's word is kept from its first "done"
    assert (w.table_done, w.still_from) == (100, 100) and w.state(turning=False) is SlewState.SETTLING
    assert not w.late(slew_s=1.0)
    w.feed(round(TIMEOUT_S / DT) - 50, None, table_done=False)  # exactly the timeout after the slew: not late
    assert not w.late(slew_s=1.0)
    w.feed(1, None, table_done=False)
    assert w.late(slew_s=1.0)


def test_a_nudge_is_not_the_slew_and_a_table_that_never_says_done_is_late() -> None:
    w = SlewWatch(angle=1.0, dt=DT, timeout_s=TIMEOUT_S)
    w.feed(50, 0.1, table_done=True)  # a nudge: a tenth of the turn, then the table is done
    assert w.last_turning == 50 and not w.ended  # not shown: the slew may still be queued behind it
    w.feed(round(TIMEOUT_S / DT), None, table_done=False)
    assert not w.ended  # exactly the timeout after the table's "done"
    w.feed(1, None, table_done=False)
    assert w.ended and w.still_from == 50  # measured as it is (a pose not reached)

    never = SlewWatch(angle=1.0, dt=DT, timeout_s=TIMEOUT_S)
    never.feed(round((TIMEOUT_S + 2.0) / DT) + 1, None, table_done=False)
    assert never.late(slew_s=2.0) and not never.late(slew_s=3.0)


def test_the_confirmation_answers_are_the_strings_a_console_draws() -> None:
    assert [a.value for a in Answer] == ["yes", "no", "timeout", "interrupted"]
    assert {"yes": 1}.get(Answer.YES) == 1 and Answer.TIMEOUT == "timeout"  # a console's lookup by text
