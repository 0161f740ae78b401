"""Collect a topic in the lockstep into numpy arrays, by the messages' own stamps."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy


@dataclass(frozen=True)
class JointStates:
    """A JointState topic as arrays: stamps [s] and (messages, joints) of each field
    (NaN where a message left a field empty)."""

    names: tuple[str, ...]
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True)
class Series:
    """A single-number topic (std_msgs/Float64, say) by the simulated time of arrival [s]."""

    t: np.ndarray
    data: np.ndarray


class Collector:
    """Every message of one topic from its creation on (reliable, deep history)."""

    def __init__(self, sim, node, topic: str, msg_type, depth: int) -> None:
        self._sim, self.topic, self.msg_type = sim, topic, msg_type
        self.messages: list = []
        self._arrivals: list[float] = []
        self.subscription = node.create_subscription(
            msg_type, topic, self._on_message,
            QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))

    def _on_message(self, msg) -> None:
        self.messages.append(msg)
        self._arrivals.append(self._sim.time_s)

    def __len__(self) -> int:
        return len(self.messages)

    def joint_states(self) -> JointStates:
        """The collected sensor_msgs/JointState messages as arrays."""
        if not self.messages:
            return JointStates((), *(np.empty((0, 0)) for _ in range(4)))
        names = tuple(self.messages[0].name)
        n = len(names)

        def field(name: str) -> np.ndarray:
            return np.array([np.asarray(getattr(m, name), float) if len(getattr(m, name)) == n
                             else np.full(n, np.nan) for m in self.messages]).reshape(-1, n)

        t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                      for m in self.messages])
        return JointStates(names, t, field('position'), field('velocity'), field('effort'))

    def series(self) -> Series:
        """The collected messages' `data` by arrival time (for std_msgs numbers)."""
        return Series(np.array(self._arrivals), np.array([m.data for m in self.messages],
                                                         dtype=float))
