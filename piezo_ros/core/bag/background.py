"""A BagWriter fed from any thread and driven by a thread of its own."""
from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from piezo_ros.core.bag.errors import BagError
from piezo_ros.core.bag.writer import BagWriter

POLL_S = 0.01  # how often the writing thread looks at the queue when it is idle
FLUSH_CHECK_EVERY = 64  # queued operations between two looks at the chunk's age


class BackgroundWriter:
    """Queues the operations on an open BagWriter; a writing thread carries them out in
    order and flushes the open chunk once its first message is half the flush interval
    old, also while a backlog is being worked off. The caller (an executor thread) then
    never waits on compression, indexes or the disk, so the log times it stamps stay
    accurate, until the writer falls half a flush interval behind: then `make_room` waits
    for it (back-pressure). What is not on disk yet (the backlog and the open chunk) thus
    came in within the last flush interval, which is all a kill can lose, and memory stays
    bounded.

    The writing stops at the first error of any kind, kept in `error`; what was written
    before stays in the bag and `written` counts it.
    """

    def __init__(self, writer: BagWriter, flush_interval_s: float = 0.5) -> None:
        if not flush_interval_s > 0.0:
            raise BagError(f'flush_interval_s must be > 0, got {flush_interval_s}')
        self._writer = writer
        self._ops: deque[tuple[Callable, tuple, float]] = deque()
        self._max_lag_s = flush_interval_s / 2.0
        self._chunk_since = 0.0  # when the open chunk's first message was queued
        self._closing = threading.Event()
        self._progress = threading.Condition()
        self.error: BaseException | None = None
        self.waited_s = 0.0  # time write() spent held back by a slow writer
        self.discarded = 0  # messages given to write() after the writing had stopped
        self._thread = threading.Thread(target=self._run, name='bag_writer', daemon=True)
        self._thread.start()

    @property
    def path(self) -> Path:
        """The bag directory."""
        return self._writer.path

    @property
    def written(self) -> dict[str, int]:
        """Messages written per topic."""
        return self._writer.counts

    @property
    def backlog(self) -> int:
        """Operations queued and not carried out yet."""
        return len(self._ops)

    def add_topic(self, name: str, msgtype: str, definition: str,
                  offered_qos_profiles: str = '', type_hash: str = '') -> None:
        """Queue BagWriter.add_topic."""
        self._queue(self._writer.add_topic,
                    (name, msgtype, definition, offered_qos_profiles, type_hash))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Queue BagWriter.add_metadata."""
        self._queue(self._writer.add_metadata, (name, data))

    def make_room(self) -> None:
        """Wait while the oldest queued operation is more than half a flush interval old
        (the back-pressure); call it before stamping a message, so that its log time is
        when it was taken."""
        if self._lag() > self._max_lag_s:
            start = time.monotonic()
            with self._progress:
                self._progress.wait_for(lambda: self.error is not None
                                        or self._lag() <= self._max_lag_s / 2)
            self.waited_s += time.monotonic() - start

    def write(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Queue one serialized message; once writing has stopped, only count it in
        `discarded`."""
        if self.error is not None:
            self.discarded += 1
            return
        self._queue(self._writer.write, (topic, data, log_time_ns))

    def _lag(self) -> float:
        """Age of the oldest queued operation [s], 0 if none."""
        try:
            return time.monotonic() - self._ops[0][2]
        except IndexError:
            return 0.0

    def close(self, timeout_s: float | None = None) -> bool:
        """Carry out everything queued, then finish the bag; idempotent.

        Args:
            timeout_s: How long to wait for the backlog; None: as long as it takes.

        Returns:
            Whether the bag was finished (False: the backlog took longer than timeout_s;
            what was flushed is on disk).

        Raises:
            OSError: If finishing the bag fails.
        """
        self._closing.set()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            return False
        self._writer.close()
        return True

    def _queue(self, op: Callable, args: tuple) -> None:
        self._ops.append((op, args, time.monotonic()))

    def _run(self) -> None:
        while True:
            closing = self._closing.is_set()
            done = 0
            while self._ops and self.error is None:
                op, args, queued_at = self._ops[0]
                if not self._writer.pending:
                    self._chunk_since = queued_at
                self._attempt(op, *args)
                self._ops.popleft()
                done += 1
                if done % FLUSH_CHECK_EVERY == 0:
                    self._flush_if_due()  # the age counts during a backlog too
                    with self._progress:
                        self._progress.notify_all()
            with self._progress:
                self._progress.notify_all()
            if closing or self.error is not None:
                return
            self._flush_if_due()
            self._closing.wait(POLL_S)

    def _flush_if_due(self) -> None:
        if self._writer.pending and time.monotonic() - self._chunk_since >= self._max_lag_s:
            self._attempt(self._writer.flush)

    def _attempt(self, op: Callable, *args) -> None:
        if self.error is not None:
            return
        try:
            op(*args)
        except Exception as exc:  # any failure stops the writing and is reported
            self.error = exc
            if isinstance(exc, OSError):  # the disk: what is on it is uncertain, recount it
                try:
                    self._writer.salvage()
                except Exception as salvage_error:  # noqa: BLE001 - reported with the first
                    exc.add_note(f'and metadata.yaml could not be corrected: {salvage_error}')
