"""Taking every message already queued on a subscription in one callback, and a callback
that gets the message info under any executor."""
from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription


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
        while True:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            yield taken
    except (InvalidHandle, _rclpy.RCLError):
        return


def with_info(callback: Callable[[Any, dict], None]) -> Callable[..., None]:
    """A subscription callback for callback(msg, info) under any rclpy executor; mark the
    subscription with `wants_info`.

    rclpy 7.1's EventsExecutor hands a message-info callback one (msg, info) tuple where the
    other executors pass two arguments (events_executor.cpp, HandleSubscriptionReady), so a
    two-parameter callback fails there. This one takes either form.
    """
    def deliver(*args) -> None:
        callback(*(args if len(args) == 2 else args[0]))
    return deliver


def wants_info(sub: Subscription) -> Subscription:
    """Have the executor pass the message info to sub's `with_info` callback (one
    parameter of *args reads to rclpy as a message-only callback)."""
    sub._callback_type = Subscription.CallbackType.WithMessageInfo
    return sub
