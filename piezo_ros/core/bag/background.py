"""A BagWriter fed from any thread and driven by a thread of its own."""
from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path

from piezo_ros.core.bag.errors import BagError
from piezo_ros.core.bag.writer import BagWriter

POLL_S = 0.01  # how often the writing thread looks at the queue when it is idle


class BackgroundWriter:
    """Queues the operations on an open BagWriter; a writing thread carries them out in
    order and flushes the chunks when due. The caller (an executor thread) then never
    waits on compression, indexes or the disk, so the log times it stamps stay accurate.

    The writing stops at the first OSError or BagError, kept in `error`; what was written
    before stays in the bag.
    """

    def __init__(self, writer: BagWriter) -> None:
        self._writer = writer
        self._ops: deque[tuple[Callable, tuple]] = deque()
        self._closing = threading.Event()
        self.error: OSError | BagError | None = None
        self._thread = threading.Thread(target=self._run, name='bag_writer', daemon=True)
        self._thread.start()

    @property
    def path(self) -> Path:
        """The bag directory."""
        return self._writer.path

    def add_topic(self, name: str, msgtype: str, definition: str,
                  offered_qos_profiles: str = '', type_hash: str = '') -> None:
        """Queue BagWriter.add_topic."""
        self._ops.append((self._writer.add_topic,
                          (name, msgtype, definition, offered_qos_profiles, type_hash)))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Queue BagWriter.add_metadata."""
        self._ops.append((self._writer.add_metadata, (name, data)))

    def write(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Queue one serialized message."""
        self._ops.append((self._writer.write, (topic, data, log_time_ns)))

    def close(self) -> None:
        """Carry out everything queued, then finish the bag; idempotent.

        Raises:
            OSError: If finishing the bag fails.
        """
        self._closing.set()
        self._thread.join()
        self._writer.close()

    def _run(self) -> None:
        while True:
            closing = self._closing.is_set()
            while self._ops:
                op, args = self._ops.popleft()
                self._attempt(op, *args)
            if closing:
                return
            self._attempt(self._writer.flush_if_due)
            self._closing.wait(POLL_S)

    def _attempt(self, op: Callable, *args) -> None:
        if self.error is not None:
            return
        try:
            op(*args)
        except (OSError, BagError) as exc:
            self.error = exc
