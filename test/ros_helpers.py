"""Launch-free helpers: a private rclpy context, an executor, and waiting on conditions."""
from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from piezo_ros.nodes.services import call_again_until


@contextmanager
def ros_context(args: list[str] | None = None) -> Iterator[Context]:
    """A fresh rclpy context, shut down afterwards."""
    context = Context()
    rclpy.init(args=args, context=context)
    try:
        yield context
    finally:
        rclpy.shutdown(context=context)


class Graph:
    """Nodes spun together in one executor, with waits on conditions instead of sleeps."""

    def __init__(self, context: Context, executor: str | None = None) -> None:
        self.context = context
        # the nodes' own default; PIEZO_TEST_EXECUTOR=single runs the suite on the other one
        if (executor or os.environ.get('PIEZO_TEST_EXECUTOR', 'events')) == 'events':
            self.executor = EventsExecutor(context=context)
        else:
            self.executor = SingleThreadedExecutor(context=context)
        self.nodes: list[Node] = []

    def add(self, node: Node) -> Node:
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def wait_for(self, condition: Callable[[], bool], timeout_s: float = 10.0,
                 what: str = 'condition') -> None:
        """Spin until condition() is true; fail after timeout_s."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.01)

    def wait_future(self, future, timeout_s: float = 10.0, what: str = 'future'):
        self.wait_for(future.done, timeout_s, what)
        return future.result()

    def call(self, client, request, took_effect: Callable[[], bool] = lambda: False,
             timeout_s: float = 20.0):
        """Call a service of another process, asked again while unanswered (see
        piezo_ros.nodes.services); the response, or None if only its effect came."""
        return call_again_until(client, request, lambda: self.executor.spin_once(
            timeout_sec=0.01), took_effect, timeout_s)

    def close(self) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()


@contextmanager
def graph(args: list[str] | None = None, executor: str | None = None) -> Iterator[Graph]:
    """A context and an executor for one test; executor='single' where a callback takes the
    message info (rclpy 7.1's EventsExecutor fails on those)."""
    with ros_context(args) as context:
        g = Graph(context, executor)
        try:
            yield g
        finally:
            g.close()


def fifo_allowed() -> bool:
    """Whether processes started here may use SCHED_FIFO (CAP_SYS_NICE or an rtprio limit)."""
    return subprocess.run(['chrt', '-f', '1', 'true'], capture_output=True).returncode == 0


class StateLog:
    """joint_states (or applied_commands) as they arrive: stamps [ns] and one row per message."""

    def __init__(self) -> None:
        self.stamps: list[int] = []
        self.position: list[list[float]] = []
        self.velocity: list[list[float]] = []
        self.effort: list[list[float]] = []
        self.names: list[list[str]] = []

    def __call__(self, msg) -> None:
        self.stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        self.names.append(list(msg.name))
        self.position.append(list(msg.position))
        self.velocity.append(list(msg.velocity))
        self.effort.append(list(msg.effort))

    def __len__(self) -> int:
        return len(self.stamps)

    def x(self, joint: int = 0) -> list[float]:
        return [row[joint] for row in self.position]

    def u(self, joint: int = 0) -> list[float]:
        return [row[joint] for row in self.effort]
