"""Taking every message already queued on a subscription in one callback."""
from __future__ import annotations

from collections.abc import Iterator

from rclpy.exceptions import InvalidHandle
from rclpy.subscription import Subscription

from piezo_ros.nodes.rclpy_compat import RCLError, take


def queued(sub: Subscription) -> Iterator:
    """Yield the messages waiting on sub, without waiting for more.

    One executor wake-up then serves a burst: at 10 kHz the executor's per-callback
    cost, not the work, is what falls behind. Ends quietly if the subscription is gone.
    """
    return (msg for msg, _ in queued_with_info(sub))


def queued_with_info(sub: Subscription) -> Iterator[tuple]:
    """As `queued`, (message, message info) pairs: the info holds the DDS source and
    received timestamps and the publication sequence number."""
    try:
        while (taken := take(sub)) is not None:
            yield taken
    except (InvalidHandle, RCLError):
        return
