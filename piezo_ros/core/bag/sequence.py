"""Messages a writer sent that never reached the recorder, from its sequence numbers.

A DDS writer numbers its samples 1, 2, 3, ... A reliable KEEP_LAST writer whose reader falls
behind overwrites what the reader has not acknowledged, and a best-effort one drops it: DDS
tells no reader, and rosbag2 records the rest as if nothing happened. The numbers the reader
does get show each gap. rclpy 7.1's message info names no writer, so this counts a topic's
gaps only while it has a single publisher.
"""
from __future__ import annotations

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
