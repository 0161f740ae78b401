"""Taking every message already queued on a subscription in one callback."""
from __future__ import annotations

from collections.abc import Iterator

from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription


def queued(sub: Subscription) -> Iterator:
    """Yield the messages waiting on sub, without waiting for more.

    One executor wake-up then serves a burst: at 10 kHz the executor's per-callback
    cost, not the work, is what falls behind. Ends quietly if the subscription is gone.
    """
    return (msg for msg, _ in _taken(sub))


def queued_info(sub: Subscription) -> Iterator[dict]:
    """As `queued`, the message info (DDS timestamps and sequence numbers) of each."""
    return (info for _, info in _taken(sub))


def _taken(sub: Subscription) -> Iterator[tuple]:
    try:
        while True:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            yield taken
    except (InvalidHandle, _rclpy.RCLError):
        return
