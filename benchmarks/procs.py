"""Node processes and an in-process probe for the cross-process benchmarks."""
from __future__ import annotations

import time
from collections.abc import Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from piezo_ros.cli.processes import cpu_seconds, start, stop  # noqa: F401 (re-exported)
from piezo_ros.nodes.intake import queued_with_info
from piezo_ros.nodes.services import call_again_until


def rss_kib(pid: int) -> int:
    """Resident memory of a process [KiB]."""
    for line in open(f'/proc/{pid}/status'):
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise RuntimeError(f'no VmRSS for process {pid}')


class Probe:
    """A node of this process spun by an EventsExecutor, or by a SingleThreadedExecutor
    where callbacks take the message info (rclpy 7.1's EventsExecutor fails on those).
    """

    def __init__(self, name: str, message_info: bool = False,
                 domain_id: int | None = None) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = (SingleThreadedExecutor if message_info else EventsExecutor)(
            context=self.context)
        self.executor.add_node(self.node)

    def count_arrivals(self, msg_type, topic: str, qos, arrivals: list) -> None:
        """Append (taken [monotonic ns], source timestamp, publication sequence number,
        received timestamp) of each message on topic: taken serialized (nothing decoded) and
        every queued one per wake-up, a client that keeps up at 5 kHz where a callback per
        decoded message does not. The timestamps are the rmw's (system clock)."""
        def on_message(_raw: bytes, first: dict) -> None:
            now = time.monotonic_ns()
            for info in (first, *(i for _, i in queued_with_info(sub))):
                arrivals.append((now, info['source_timestamp'],
                                 info['publication_sequence_number'], info['received_timestamp']))
        sub = self.node.create_subscription(msg_type, topic, on_message, qos, raw=True)

    def spin_until(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise TimeoutError(f'timed out waiting for {what}')
            self.executor.spin_once(timeout_sec=0.01)

    def call(self, client, request, timeout_s: float, what: str):
        """A service call, asked again while unanswered (see piezo_ros.nodes.services)."""
        try:
            return call_again_until(client, request,
                                    lambda: self.executor.spin_once(timeout_sec=0.01),
                                    timeout_s=timeout_s)
        except TimeoutError:
            raise TimeoutError(f'timed out waiting for {what}') from None

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
