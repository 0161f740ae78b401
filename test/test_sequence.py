"""Counting what a writer sent and the recorder never got, from sequence numbers."""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from piezo_ros.core.bag.sequence import SequenceGaps


def missing(arrived: list[int]) -> int:
    """The reference: numbers between the first and the highest that never arrived."""
    return len(set(range(arrived[0], max(arrived) + 1)) - set(arrived))


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 10**9), st.lists(st.tuples(st.booleans(), st.integers(0, 3)),
                                       min_size=1, max_size=400))
def test_gaps_are_the_numbers_that_never_came(first, plan):
    """Numbers first, first+1, ... each dropped or not, and each kept one delayed by up to
    three places (a second reader's copy); a repeated copy is refused before it gets here."""
    order = []
    for i, (dropped, delay) in enumerate(plan):
        if not dropped:
            order.append((i + delay, first + i))
    arrived = [seq for _, seq in sorted(order)]
    if not arrived:
        return
    gaps = SequenceGaps()
    for seq in arrived:
        gaps.note(seq)
    assert gaps.lost == missing(arrived) and gaps.last == max(arrived)


def test_a_gap_older_than_the_window_is_final():
    gaps = SequenceGaps(window=10)
    for seq in (1, 2, 5, *range(6, 30), 3):  # 3 comes after 16 newer numbers: too late
        gaps.note(seq)
    assert gaps.lost == 2


def test_a_restart_keeps_what_the_old_writer_lost():
    gaps = SequenceGaps()
    for seq in (1, 2, 4, 5):
        gaps.note(seq)
    gaps.restart()
    for seq in (1, 2, 3, 7):
        gaps.note(seq)
    assert (gaps.lost, gaps.last) == (1 + 3, 7)
