"""Every use of rclpy's internals, in one place, with what each works around.

Checked against rclpy 7.1 (ROS 2 Jazzy, `RCLPY_CHECKED`); test/test_rclpy_compat.py holds
each workaround to its purpose, so an rclpy that changes one fails there by name.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.clock import Clock
from rclpy.node import Node
from rclpy.parameter_service import ParameterService
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rclpy.time_source import TimeSource

RCLPY_CHECKED = '7.1'

# rcl's error (a refused publish, malformed arguments): rclpy exports it only from its
# C extension
RCLError = _rclpy.RCLError


def take(sub: Subscription) -> tuple | None:
    """One (message, message info) waiting on sub, or None, without waiting.

    rclpy takes one message per executor callback; taking the rest of a burst from the
    handle serves it in one wake-up (Subscription has no public take).
    """
    with sub.handle:
        return sub.handle.take_message(sub.msg_type, sub.raw)


@contextmanager
def serialized_publish(pub: Publisher) -> Iterator[Callable[[bytes], None]]:
    """A publish of serialized messages on pub, for a batch of them.

    Publisher.publish takes its handle and checks the message's type once per message: for
    a servo's 20 a tick that is a good part of their cost. This takes the handle once.
    """
    handle = pub.handle
    with handle:  # held: not destroyed meanwhile
        yield handle.publish_raw


def now_ns(clock: Clock) -> int:
    """clock's time [ns]: Clock.now() without the Time it builds and checks (the stage's
    loop reads its clock several times a tick)."""
    return clock.handle.get_now().nanoseconds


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
    """Have the executor pass the message info to sub's `with_info` callback: rclpy reads
    one parameter of *args as a message-only callback and has no argument to say so."""
    sub._callback_type = Subscription.CallbackType.WithMessageInfo
    return sub


class SetParametersService(ParameterService):
    """rclpy's parameter services with the SetParameters request handed to
    `set_parameters(request, response)`: rclpy has no hook for the request as a whole,
    only its method that the service calls (parameter_service.py)."""

    def _set_parameters_callback(self, request, response):
        return self.set_parameters(request, response)

    def set_parameters(self, request, response):
        """Fill response for request (rclpy's own behaviour unless overridden)."""
        return super()._set_parameters_callback(request, response)

    def node(self) -> Node:
        """The node served."""
        return self._get_node()


def take_clock(node: Node) -> TimeSource:
    """node's time source, with its /clock subscription removed so that a caller can feed
    it steps through `TimeSource.clock_callback` (rclpy's Node has no public accessor; a
    time source subscribes again when use_sim_time is set anew)."""
    source = node._time_source
    if source._clock_sub is not None:
        node.destroy_subscription(source._clock_sub)
        source._clock_sub = None
    return source
