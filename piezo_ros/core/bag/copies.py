"""One copy of each message where a topic is read by two readers at once.

A reliable reader cannot match a best-effort publisher, so when one joins a topic that is
recorded reliably, the recorder adds a best-effort reader (rosbag2 #830 / #802 leave such a
publisher unrecorded). That reader also hears the reliable publishers, so each of their
messages then arrives twice, in either order. A DDS sample is named by its writer's source
timestamp and sequence number; with a hash of the bytes, two different messages cannot share
a key unless they are the same bytes, published at the same nanosecond, as the same number.
"""
from __future__ import annotations

from collections import OrderedDict
from collections.abc import Hashable

WINDOW = 1 << 15  # keys kept: both copies arrive within milliseconds, this is seconds


class CopyFilter:
    """Admits the first copy of each key to arrive and refuses the other reader's copy.

    Args:
        window: How many keys waiting for their second copy are kept. A key that never
            gets one (a best-effort reader's only copy, or one it missed) leaves after
            `window` newer keys, so memory stays bounded.
    """

    def __init__(self, window: int = WINDOW) -> None:
        self._window = window
        self._waiting: OrderedDict[Hashable, Hashable] = OrderedDict()
        self.refused = 0

    def admit(self, reader: Hashable, key: Hashable) -> bool:
        """Whether the message `key` that arrived on `reader` is the first copy."""
        first = self._waiting.get(key)
        if first is not None and first != reader:
            del self._waiting[key]
            self.refused += 1
            return False
        self._waiting[key] = reader
        if len(self._waiting) > self._window:
            self._waiting.popitem(last=False)
        return True


def sample_key(info: dict, data: bytes) -> tuple:
    """The key of a received message: its writer's source timestamp and sequence number (from
    rclpy's message info) and a hash of its bytes."""
    return info['source_timestamp'], info['publication_sequence_number'], hash(data)
