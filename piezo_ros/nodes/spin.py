"""The entry-point pattern of every executable: init, build the node, spin, end quietly."""
from __future__ import annotations

import signal
import sys
from collections.abc import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from piezo_ros.core.bag import BagError
from piezo_ros.core.model.params import ParameterError
from piezo_ros.nodes.realtime import use_fifo

EXECUTORS = ('events', 'single')


def make_executor(node: Node) -> Executor:
    """The executor named by the node's `executor` parameter, if it has one; else events.

    rclpy's EventsExecutor needs about 60 % of the CPU of the SingleThreadedExecutor per
    timer tick and holds 2-5 kHz where the other falls behind (see benchmarks/).
    """
    kind = node.get_parameter('executor').value if node.has_parameter('executor') else 'events'
    return EventsExecutor() if kind == 'events' else SingleThreadedExecutor()


def schedule(node: Node) -> None:
    """Put the process under SCHED_FIFO if the node has a `realtime_priority` above 0.

    Without the privilege the node runs on with normal scheduling and says so.
    """
    priority = (node.get_parameter('realtime_priority').value
                if node.has_parameter('realtime_priority') else 0)
    if not priority:
        return
    try:
        use_fifo(priority)
    except PermissionError as exc:
        node.get_logger().warning(
            f'could not run under SCHED_FIFO priority {priority} ({exc.strerror}); running '
            'with normal scheduling, so ticks are late when the machine is busy. Allow it '
            'with CAP_SYS_NICE or an rtprio limit (limits.conf), or set realtime_priority:=0')
    else:
        node.get_logger().info(f'running under SCHED_FIFO priority {priority}')


def run(name: str, factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """Spin the node made by factory until SIGINT, SIGTERM, an external shutdown or, for a
    node with a `finished` future, its completion; then destroy it and shut down.

    A signal stops the loop but not the context: callbacks already queued still run and
    the node is destroyed while it can still take messages, so nothing in flight is lost.
    Invalid start-up parameters (or a refused bag path) end the process with status 2
    and one log line.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    node = None
    try:
        try:
            node = factory()
        except (ParameterError, ParameterException) as exc:
            rclpy.logging.get_logger(name).fatal(f'invalid parameters: {exc}')
            sys.exit(2)
        except BagError as exc:
            rclpy.logging.get_logger(name).fatal(f'cannot record: {exc}')
            sys.exit(2)
        schedule(node)
        executor = make_executor(node)
        executor.add_node(node)
        finished = getattr(node, 'finished', None)
        # a spin_once loop: EventsExecutor.spin() of Jazzy's rclpy 7.1 neither services
        # timers reliably nor returns on shutdown
        while not stop and node.context.ok() and not (finished and finished.done()):
            executor.spin_once(timeout_sec=0.1)
        if stop:
            executor.spin_once(timeout_sec=0.0)  # what was already taken gets its callback
    except ExternalShutdownException:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
