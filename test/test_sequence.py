"""Counting what a writer sent and the recorder never got, from sequence numbers."""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from piezo_ros.core.bag.sequence import Losses, SequenceGaps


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


class Graph:
    """The writers of each topic, as a test sets them: the graph a recorder asks."""

    def __init__(self) -> None:
        self.writers: dict[str, list[str]] = {}

    def __call__(self, topic: str) -> list[str]:
        return list(self.writers.get(topic, []))


def test_losses_count_one_writer_s_gaps_and_a_restart_starts_afresh():
    graph, said = Graph(), []
    losses = Losses(graph, said.append)
    graph.writers['/a'] = ['w1']
    losses.track('/a')
    for seq in (1, 2, 5, 6):  # 3 and 4 never came
        losses.note('/a', seq)
    graph.writers['/a'] = ['w2']  # the writer restarted: its numbers begin again
    for seq in (1, 2, 3):
        losses.note('/a', seq)
    assert losses.lost == {'/a': 2} and losses.last == {'/a': 3}
    assert losses.uncounted == set() and not said


def test_losses_pause_while_a_topic_has_two_writers_and_keep_what_came_before():
    graph, said = Graph(), []
    losses = Losses(graph, said.append)
    graph.writers['/a'] = ['w1']
    losses.track('/a')
    for seq in (10, 12):  # 11 lost
        losses.note('/a', seq)
    graph.writers['/a'] = ['w1', 'w2']
    for seq in (1, 13, 2, 14):  # two writers' numbers interleaved: no count of either
        losses.note('/a', seq)
    assert losses.paused('/a') and losses.lost == {'/a': 1} and '/a' in losses.uncounted
    assert said == ['/a has 2 publishers: its losses are not counted until it has one again']
    assert not losses.resume('/a')  # still two
    graph.writers['/a'] = ['w2']
    assert losses.resume('/a') and not losses.paused('/a')
    for seq in (3, 5):  # 4 lost, counted from the next number on
        losses.note('/a', seq)
    assert losses.lost == {'/a': 2}


def test_a_topic_that_starts_with_two_writers_is_counted_once_one_is_left():
    graph = Graph()
    losses = Losses(graph)
    graph.writers['/b'] = ['w1', 'w2']
    losses.track('/b')
    losses.note('/b', 1)
    losses.note('/b', 7)
    assert losses.paused('/b') and losses.uncounted == {'/b'} and losses.lost == {'/b': 0}
    assert not losses.resume('/untracked') and not losses.paused('/untracked')
