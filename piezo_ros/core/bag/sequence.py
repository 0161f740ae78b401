"""Messages a writer sent that never reached the recorder, from its sequence numbers.

A DDS writer numbers its samples 1, 2, 3, ... A reliable KEEP_LAST writer whose reader falls
behind overwrites what the reader has not acknowledged, and a best-effort one drops it: DDS
tells no reader, and rosbag2 records the rest as if nothing happened. The numbers the reader
does get show each gap. rclpy 7.1's message info names no writer, so this counts a topic's
gaps only while it has a single publisher.
"""
from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence

WINDOW = 1 << 15  # how far back a missing number may still arrive (a second reader's copy)


class SequenceGaps:
    """The publication sequence numbers of one writer's messages as they arrive.

    A number below the highest fills a gap if it is one (the same message through a second
    reader arrives in either order), and is otherwise ignored. Gaps more than `window`
    numbers behind the highest are final.
    """

    def __init__(self, window: int = WINDOW) -> None:
        self._window = window
        self._holes: list[list[int]] = []  # [first, last] missing, in order
        self._final = 0
        self.last: int | None = None

    @property
    def lost(self) -> int:
        """Messages missing between the first number seen and the highest."""
        return self._final + sum(b - a + 1 for a, b in self._holes)

    def note(self, seq: int) -> None:
        """One message's publication sequence number."""
        if self.last is None or seq > self.last:
            if self.last is not None and seq > self.last + 1:
                self._holes.append([self.last + 1, seq - 1])
            self.last = seq
            while self._holes and self._holes[0][1] < seq - self._window:
                a, b = self._holes.pop(0)
                self._final += b - a + 1
            return
        for i, (a, b) in enumerate(self._holes):
            if a <= seq <= b:
                self._holes[i:i + 1] = [h for h in ([a, seq - 1], [seq + 1, b]) if h[0] <= h[1]]
                return

    def restart(self) -> None:
        """A new writer (another publisher, or one restarted): its numbers start again; the
        old writer's gaps stay counted."""
        self._final = self.lost
        self._holes, self.last = [], None


class Losses:
    """Per topic, the messages its writer sent that never came, as a recorder sees them.

    Counts a topic while the graph shows one writer for it; a number that does not follow
    the last asks the graph whether another writer joined (counting pauses while there are
    several, and resumes from the next number once one is left) or the writer was replaced
    (its numbers start again), or whether it is a gap (a reader gets no sample from a writer
    it has not discovered, so the graph already shows whoever sent it).

    Args:
        writers: The graph: the identities (DDS endpoint GIDs) of a topic's writers now.
        log: Told in a sentence when a topic's counting pauses.
    """

    def __init__(self, writers: Callable[[str], Sequence[Hashable]],
                 log: Callable[[str], None] = lambda _message: None) -> None:
        self._writers, self._log = writers, log
        self._gaps: dict[str, SequenceGaps | None] = {}  # None: paused, several writers
        self._writer_of: dict[str, Hashable] = {}
        self._earlier: dict[str, int] = {}  # lost before a pause
        self._paused_once: set[str] = set()

    def track(self, topic: str) -> None:
        """Start counting topic (paused if it has several writers now)."""
        self._earlier.setdefault(topic, 0)
        self._gaps[topic] = None
        if not self.resume(topic):
            self._paused_once.add(topic)

    def resume(self, topic: str) -> bool:
        """Count a paused topic again if it has one writer now, from its next number;
        whether the topic is being counted."""
        if topic not in self._gaps or self._gaps[topic] is not None:
            return topic in self._gaps
        writers = self._writers(topic)
        if len(writers) != 1:
            return False
        self._gaps[topic], self._writer_of[topic] = SequenceGaps(), writers[0]
        return True

    def paused(self, topic: str) -> bool:
        """Whether topic is tracked but not counted now (several writers)."""
        return topic in self._gaps and self._gaps[topic] is None

    def note(self, topic: str, seq: int) -> None:
        """One message of topic, by its publication sequence number."""
        gaps = self._gaps[topic]
        if gaps is None:
            return
        if gaps.last is not None and seq != gaps.last + 1:
            writers = self._writers(topic)
            if len(writers) > 1:
                self._earlier[topic] += gaps.lost
                self._gaps[topic] = None
                self._paused_once.add(topic)
                self._log(f'{topic} has {len(writers)} publishers: its losses are not counted '
                          'until it has one again')
                return
            if writers and writers[0] != self._writer_of[topic]:
                self._writer_of[topic] = writers[0]
                gaps.restart()  # a new writer (restarted): its own numbers
        gaps.note(seq)

    @property
    def lost(self) -> dict[str, int]:
        """Per topic tracked, messages sent that never came."""
        return {t: self._earlier[t] + (g.lost if g is not None else 0)
                for t, g in self._gaps.items()}

    @property
    def uncounted(self) -> set[str]:
        """Topics not counted for a while: they had several writers at a time."""
        return set(self._paused_once)

    @property
    def last(self) -> dict[str, int]:
        """Per topic counted, the highest sequence number so far."""
        return {t: g.last for t, g in self._gaps.items() if g is not None and g.last is not None}
