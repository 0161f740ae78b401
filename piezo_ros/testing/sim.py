"""`Sim`: the virtual stage and a user's own nodes in deterministic lockstep, in-process.

One rclpy context (the default one, so that any node class works unchanged) on a DDS
domain of the test's own, one executor, and a simulated clock that this object sets on
every node (and publishes on /clock for anything else that listens). `advance` steps the
clock by whole periods; after each step it runs every callback that became ready (the
due timers, and every message published in response, hop after hop) until none is left.
Only then does the next step begin, so a run depends on simulated time alone: the same
test gives the same messages on any machine load.

Messages cross DDS: in one process Fast DDS hands a message to each reliable reader's
history as it is published, and the reader's event joins the executor's queue then. The
executor is rclpy's EventsExecutor (its queue is in order, and it runs about twice as fast
as the SingleThreadedExecutor). A step is over when the queue has been run until it is
empty and no timer of any node is due.
"""
from __future__ import annotations

import ctypes
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from builtin_interfaces.msg import Time as TimeMsg
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rclpy.time_source import TimeSource
from rosgraph_msgs.msg import Clock

from piezo_ros.core.cdr import clock
from piezo_ros.nodes.rclpy_compat import take_clock
from piezo_ros.testing.collect import Collector
from piezo_ros.testing.domains import DomainLease

DISCOVERY_TIMEOUT_S = 20.0  # wall time for nodes of one process to find each other
SETTLE_TIMEOUT_S = 30.0  # wall time one step may take before the sim gives up
WATCH_PERIOD_S = 0.5  # wall time between the checks of that, also while the queue runs
TIMER_SLACK_NS = 1  # of the thread that steps, while the sim runs (see _timer_slack)
PR_SET_TIMERSLACK, PR_GET_TIMERSLACK = 29, 30  # linux/prctl.h
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
MAX_SECONDS = 9.2e9  # of simulated time: ROS time is int64 nanoseconds


class LockstepError(AssertionError):
    """The simulation could not hold its lockstep, or a condition was not reached."""


class Sim:
    """The simulated world of one test: create nodes from it, add your own, advance time.

    Attributes:
        period_s: The lockstep's step [s]; the first stage's 1 / rate_hz, else 1 ms.
        domain_id: The test's own ROS_DOMAIN_ID.
        tmp_path: Where `recorder` writes bags.
    """

    def __init__(self, tmp_path: Path, period_s: float | None = None) -> None:
        self.tmp_path = Path(tmp_path)
        self._lease = DomainLease.acquire()
        self.domain_id = self._lease.domain_id
        self._env = {k: os.environ.get(k) for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE',)}
        self._slack_ns = _timer_slack(TIMER_SLACK_NS)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        if rclpy.ok():
            self._release()
            raise LockstepError('rclpy is initialised already: the sim fixture owns the '
                                'default context of its test; do not call rclpy.init()')
        try:
            rclpy.init(domain_id=self.domain_id)
            self.executor = EventsExecutor()
            self._nodes: list[Node] = []
            self._own = Node('piezo_sim', start_parameter_services=False, enable_rosout=False)
            self._clock_pub = self._own.create_publisher(Clock, '/clock', RELIABLE)
            self._never = Future()  # done only by _watch: spinning until it is runs the queue
            self._deadline = math.inf  # of the step under way (monotonic)
            self._own.create_timer(WATCH_PERIOD_S, self._watch)
            self.executor.add_node(self._own)
        except BaseException:
            rclpy.try_shutdown()
            self._release()
            raise
        self._ns = 0
        self._period_ns = None if period_s is None else _to_ns(period_s, 'period_s')
        self._matched: set[tuple[int, ...]] = set()
        self._sources: list[TimeSource] = []  # the nodes' (_take_clocks)
        self._recorders: list[Node] = []

    # --- time ------------------------------------------------------------------------

    @property
    def period_s(self) -> float:
        return (self._period_ns or 1_000_000) * 1e-9

    @property
    def node(self) -> Node:
        """The sim's own node, for a test's publishers and subscriptions."""
        return self._own

    @property
    def time_s(self) -> float:
        """The simulated time now [s]."""
        return self._ns * 1e-9

    def advance(self, seconds: float) -> None:
        """Step simulated time by `seconds` (a whole number of periods), in lockstep."""
        period = self._period_ns or 1_000_000
        steps = _to_ns(seconds, 'seconds') / period
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(f'advance({seconds}) is not a whole number of {period * 1e-9} s '
                             'periods')
        for k in range(round(steps)):
            self._step(between=k == 0)

    def step(self) -> None:
        """One period: set the clocks, then run everything it sets off to quiescence."""
        self._step(between=True)

    def _step(self, between: bool) -> None:
        """between: the test may have run since the last step."""
        self._connect()
        self._deadline = time.monotonic() + SETTLE_TIMEOUT_S
        try:
            if between:  # what it did (messages, entities, parameters) is handled at the
                # time it did it, before the clock moves; else the last step left the queue
                # empty
                self._run_queue()
            self._ns += self._period_ns or 1_000_000
            if self._clock_pub.get_subscription_count():  # anything else that listens
                self._clock_pub.publish(clock(self._ns))  # bytes: half a message's cost
            tick = Clock(clock=TimeMsg(sec=self._ns // 1_000_000_000,
                                       nanosec=self._ns % 1_000_000_000))
            for source in self._sources:
                source.clock_callback(tick)
            self._run_step()
        finally:  # also when a callback raised: the watch is for the step under way only
            self._deadline = math.inf
            if self._never.done():
                self._never = Future()

    def run_until(self, predicate: Callable[[], bool], timeout_s: float,
                  what: str = 'the condition') -> float:
        """Step until predicate() holds; the simulated time it took [s].

        Raises:
            LockstepError: If timeout_s of simulated time pass first.
        """
        start = self._ns
        limit = start + _to_ns(timeout_s, 'timeout_s')
        while not predicate():
            if self._ns >= limit:
                raise LockstepError(f'{what} was not reached within {timeout_s:g} s of '
                                    f'simulated time (t = {self.time_s:.6f} s)')
            self.step()
        return (self._ns - start) * 1e-9

    # --- nodes ---------------------------------------------------------------------

    def add(self, node: Node) -> Node:
        """Run a node of any class in the lockstep: it is switched to sim time."""
        if node.context is not self._own.context:
            raise LockstepError(f'node {node.get_name()} belongs to another rclpy context: '
                                'create it without context= inside the test')
        if not node.has_parameter('use_sim_time'):
            node.declare_parameter('use_sim_time', True)
        node.set_parameters([Parameter('use_sim_time', value=True)])
        self.executor.add_node(node)
        self._nodes.append(node)
        self._matched.clear()
        return node

    def _make(self, factory, parameters: dict[str, Any]) -> Node:
        overrides = [Parameter('use_sim_time', value=True)] + [
            Parameter(k, value=v) for k, v in parameters.items()]
        return self.add(factory(parameter_overrides=overrides))

    def stage(self, **parameters: Any) -> Node:
        """A piezo_stage node; the first one sets the lockstep's period to its 1 / rate_hz."""
        from piezo_ros.nodes.stage import PiezoStageNode

        node = self._make(PiezoStageNode, parameters)
        if self._period_ns is None:
            rate = node.get_parameter('rate_hz').value
            self._period_ns = _to_ns(1.0 / rate, 'period')
        return node

    def waveform(self, **parameters: Any) -> Node:
        """A piezo_waveform node (it starts when its start service is called, or autostart).

        It plays without waiting for subscribers (wait_for_subscribers 0, unless given): the
        lockstep has matched every publisher and subscription both ways before it steps."""
        from piezo_ros.nodes.waveform import WaveformNode

        return self._make(WaveformNode, {'wait_for_subscribers': 0, **parameters})

    def controller(self, **parameters: Any) -> Node:
        """A piezo_controller node."""
        from piezo_ros.nodes.controller import ControllerNode

        return self._make(ControllerNode, parameters)

    def recorder(self, topics: list[str], name: str = 'bag', **parameters: Any) -> Node:
        """A piezo_recorder node writing tmp_path / name; closed when the test ends (or by
        `close_recorders`), so a failing test leaves its bag to look at."""
        from piezo_ros.nodes.recorder import RecorderNode

        node = self._make(RecorderNode, {'output': str(self.tmp_path / name),
                                         'topics': list(topics), **parameters})
        self._recorders.append(node)
        return node

    def close_recorders(self) -> None:
        """Close every recorder's bag (it is complete on disk after this)."""
        for node in self._recorders:
            node.close()
        self._recorders.clear()

    # --- helpers -------------------------------------------------------------------

    def collect(self, topic: str, msg_type=None, depth: int = 100_000) -> Collector:
        """Every message of a topic from now on, as numpy arrays (see Collector)."""
        from sensor_msgs.msg import JointState

        collector = Collector(self, self._own, topic, msg_type or JointState, depth)
        self._matched.clear()
        return collector

    def wait_for_match(self, entity, count: int = 1,
                       timeout_s: float = DISCOVERY_TIMEOUT_S) -> None:
        """Spin (in wall time, simulated time stands still) until a publisher has `count`
        subscriptions, or a subscription `count` publishers."""
        counter = (entity.get_subscription_count if hasattr(entity, 'get_subscription_count')
                   else entity.get_publisher_count)
        self._wait(lambda: counter() >= count, timeout_s,
                   f'{entity.topic_name} to match {count} endpoint(s)')

    def _connect(self) -> None:
        """Before the first step after a change: the nodes' clocks taken over, and every
        publisher of the sim's nodes matched to every subscription of theirs on its topic
        (discovery takes wall time)."""
        self._take_clocks()
        nodes = [self._own] + self._nodes
        key = tuple(id(n) for n in nodes) + tuple(
            len(list(n.subscriptions)) + len(list(n.publishers)) for n in nodes)
        if key in self._matched:
            return
        wanted: dict[str, int] = {}
        for node in nodes:
            for sub in node.subscriptions:
                wanted[sub.topic_name] = wanted.get(sub.topic_name, 0) + 1
        offered: dict[str, int] = {}
        for node in nodes:
            for pub in node.publishers:
                offered[pub.topic_name] = offered.get(pub.topic_name, 0) + 1
        # both ends: a reader that has not matched a writer yet drops its messages
        for node in nodes:
            for pub in node.publishers:
                self._wait(lambda p=pub: p.get_subscription_count() >= wanted.get(
                    p.topic_name, 0), DISCOVERY_TIMEOUT_S,
                    f'the subscriptions of {pub.topic_name} to match')
            for sub in node.subscriptions:
                self._wait(lambda s=sub: s.get_publisher_count() >= offered.get(
                    s.topic_name, 0), DISCOVERY_TIMEOUT_S,
                    f'the publishers of {sub.topic_name} to match')
        self._matched = {key}

    def _take_clocks(self) -> None:
        """Each node's time source gets the step from the sim directly, not from /clock.

        Its /clock subscription is best effort, which Fast DDS does not hand over as it is
        published: each step would wait for two deliveries, and a late one could set a
        clock back. The sim calls the callback rclpy's TimeSource has for /clock instead
        (time_source.py), so the node's clocks, their jump callbacks and timers see what
        a /clock message would give them. A time source that subscribes again (use_sim_time
        set anew) is taken over again before the next step.
        """
        self._sources = []
        for node in self._nodes:
            source = take_clock(node)
            if source.ros_time_is_active:
                self._sources.append(source)

    def _wait(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise LockstepError(f'timed out after {timeout_s:g} s (wall) waiting for {what}')
            self.executor.spin_once(timeout_sec=0.005)

    def _run_step(self) -> None:
        """Run the queue until it is empty with no timer due. A timer on the nodes' clocks
        is queued by the clock's jump; one on another clock (steady, system) comes from the
        executor's delay thread: wait for it."""
        timers = [t for n in self._nodes for t in n.timers]
        while True:
            self._run_queue()
            if not any(t.is_ready() for t in timers):
                return
            self.executor.spin_once(timeout_sec=0.001)
            self._check()

    def _run_queue(self) -> None:
        """Everything queued, and what it publishes in turn, hop after hop: with a zero
        timeout the EventsExecutor runs its queue until it is empty."""
        self.executor.spin_until_future_complete(self._never, timeout_sec=0.0)
        self._check()

    def _watch(self) -> None:
        """Stop a queue that keeps running past the step's deadline (a callback that keeps
        publishing to itself would otherwise hold `_step` for ever)."""
        if time.monotonic() > self._deadline and not self._never.done():
            self._never.set_result(None)

    def _check(self) -> None:
        if time.monotonic() > self._deadline:
            raise LockstepError(f'one step did not settle within {SETTLE_TIMEOUT_S:g} s of '
                                f'wall time (t = {self.time_s:.6f} s): a callback that '
                                'keeps publishing to itself?')

    # --- teardown ------------------------------------------------------------------

    def close(self) -> None:
        """Close the bags, destroy every node and the context, free the domain."""
        try:
            for node in self._recorders:
                try:
                    node.close()
                except Exception:  # the test's own failure is the one to report
                    pass
            for node in self._nodes + [self._own]:
                self.executor.remove_node(node)
                node.destroy_node()
            self.executor.shutdown()
        finally:
            rclpy.try_shutdown()
            self._release()

    def _release(self) -> None:
        _timer_slack(self._slack_ns)
        for k, v in self._env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        self._lease.release()


def _timer_slack(ns: int) -> int:
    """Set this thread's timer slack (Linux); the one it had.

    The executor's spin with a zero timeout ends in a timed wait on a condition variable,
    and the kernel may extend any timed wait by the thread's slack (50 us by default), which
    then dominates an empty spin. A step spins two or three times."""
    libc = ctypes.CDLL(None)
    old = libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
    libc.prctl(PR_SET_TIMERSLACK, ns, 0, 0, 0)
    return old


def _to_ns(seconds: float, what: str) -> int:
    """Whole nanoseconds, 1 ns to the 292 years of ROS time's int64."""
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not (
            0.5e-9 <= seconds <= MAX_SECONDS):
        raise ValueError(f'{what} must be a number of seconds from 1e-09 to {MAX_SECONDS:g}, '
                         f'got {seconds!r}')
    return int(round(seconds * 1e9))


__all__ = ['LockstepError', 'Sim']
