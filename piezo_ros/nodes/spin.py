"""The entry-point pattern of every executable: init, build the node, spin, end quietly."""
from __future__ import annotations

import ctypes
import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, runtime_checkable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from piezo_ros.core import names
from piezo_ros.core.bag import BagError
from piezo_ros.core.model.params import ParameterError
from piezo_ros.nodes import fastdds
from piezo_ros.nodes.rclpy_compat import RCLError
from piezo_ros.nodes.realtime import use_fifo

EXECUTORS = ('events', 'single')


def make_executor(node: Node) -> Executor:
    """The executor named by the node's `executor` parameter, if it has one; else events.

    rclpy's EventsExecutor needs less CPU per timer tick than the SingleThreadedExecutor
    and holds rates where the other falls behind (docs/benchmarks.md).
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


@runtime_checkable
class Finishing(Protocol):
    """A node that ends its process itself: `finished` completes when it is done, and
    `exit_status` says whether the job succeeded (0) or not."""

    finished: Future
    exit_status: int


@runtime_checkable
class Ticking(Protocol):
    """A node whose periodic work the executable's loop may drive itself:
    `tick_externally` hands it over (False: the node keeps its own timer), `until_tick_s`
    gives the seconds to the next tick (None while the node's timer ticks)."""

    tick_period_s: float

    def tick_externally(self) -> bool: ...

    def until_tick_s(self) -> float | None: ...

    def tick(self) -> None: ...


def _final_sleep_s(period_s: float, executor: Executor) -> float:
    """The last stretch before a tick that the loop sleeps instead of waiting in the executor.

    A tick reached through the executor's spin_once comes later than one slept for, the
    more so through the SingleThreadedExecutor (a wait set built in Python each time), so
    the last stretch is slept: 100 us (300 us for the SingleThreadedExecutor), at most a
    tenth (three tenths) of the period. The executor keeps the rest of the period for
    callbacks.
    """
    if isinstance(executor, SingleThreadedExecutor):
        return min(3e-4, 0.3 * period_s)
    return min(1e-4, 0.1 * period_s)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
PR_SET_PDEATHSIG = 1  # linux/prctl.h


# the signal a node process gets when the tool that started it ends (cli/processes.py), a
# signal of its own: the kernel sends it again as each of the parent's threads ends, and
# none of those may count as a user's second request
PARENT_DEATH_SIGNAL = signal.SIGUSR1


def end_with_parent() -> bool:
    """Have PARENT_DEATH_SIGNAL sent to this process when the one named in PIEZO_PARENT_PID
    ends, if it is the parent (cli/processes.py sets it); returns whether it is asked for.

    A SIGKILL of piezo_experiment then stops its nodes the orderly way, and the recorder
    closes its bag, where they went on running on the domain. Asked for here, in the child:
    the parent's hook for it (preexec_fn) is unsafe in a process with threads, as rclpy's."""
    parent = os.environ.pop(names.PARENT_PID_ENV, '')  # not for what this one starts
    if not parent.isdigit():
        return False
    ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, PARENT_DEATH_SIGNAL)
    if os.getppid() != int(parent):  # it ended before the request took hold
        os.kill(os.getpid(), PARENT_DEATH_SIGNAL)
    return True


class StopRequests:
    """The requests to stop a process has had: each stop signal is one, the parent's death
    one at most and only while nothing else asked (the kernel repeats it, and it follows a
    tool's own orderly stop of its nodes). A second request calls on_repeated."""

    def __init__(self, on_repeated: Callable[[], None] | None = None) -> None:
        self.signals: list[int] = []
        self._on_repeated = on_repeated

    def __bool__(self) -> bool:
        return bool(self.signals)

    def on_signal(self, signum: int, _frame=None) -> None:
        """A stop signal (SIGINT, SIGTERM, SIGHUP, SIGQUIT)."""
        self.signals.append(signum)
        if len(self.signals) > 1 and self._on_repeated is not None:
            self._on_repeated()

    def on_parent_death(self, signum: int, _frame=None) -> None:
        """PARENT_DEATH_SIGNAL: a request only if none came before."""
        if not self.signals:
            self.signals.append(signum)


HELP_FLAGS = ('-h', '--help')


def wants_help(args: list[str] | None) -> bool:
    """Whether the command line (before any --ros-args) asks for -h or --help."""
    args = sys.argv[1:] if args is None else args
    own = args[:args.index('--ros-args')] if '--ros-args' in args else args
    return any(a in HELP_FLAGS for a in own)


def run(name: str, factory: Callable[[], Node], args: list[str] | None = None,
        on_repeated_signal: Callable[[Node], None] | None = None,
        profile: Path = fastdds.NODES, usage: Callable[[], str] | None = None) -> None:
    """Spin the node made by factory until SIGINT, SIGTERM, SIGHUP, SIGQUIT, an external
    shutdown or, for a Finishing node, its completion; then destroy it and shut down.

    A signal stops the loop but not the context: callbacks already queued still run and
    the node is destroyed while it can still take messages, so nothing in flight is lost.
    A second signal calls on_repeated_signal(node) (the recorder stops waiting for its
    backlog). A Ticking node is ticked by this loop where it agrees. Invalid start-up
    parameters, a malformed parameters file or a refused bag path end the process with
    status 2 and one log line; a Finishing node's exit_status is the process's. Fast DDS
    reads `profile` (see nodes/fastdds.py) unless the user set a profiles file. With -h or
    --help it prints usage() and exits 0, starting nothing.
    """
    if usage is not None and wants_help(args):
        print(usage())
        return
    node: Node | None = None

    def repeated() -> None:
        if on_repeated_signal is not None and node is not None:
            on_repeated_signal(node)

    stop = StopRequests(repeated)
    for sig in STOP_SIGNALS:
        signal.signal(sig, stop.on_signal)
    signal.signal(PARENT_DEATH_SIGNAL, stop.on_parent_death)
    end_with_parent()
    fastdds.use_profile(profile)  # before rclpy.init creates the participant
    status = 0
    try:
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            node = factory()
        except (ParameterError, ParameterException) as exc:
            rclpy.logging.get_logger(name).fatal(f'invalid parameters: {exc}')
            sys.exit(2)
        except BagError as exc:
            rclpy.logging.get_logger(name).fatal(f'cannot record: {exc}')
            sys.exit(2)
        except RCLError as exc:  # rcl refuses the arguments: a malformed --params-file
            reason = str(exc).splitlines()[0]
            rclpy.logging.get_logger(name).fatal(f'invalid arguments: {reason}')
            sys.exit(2)
        schedule(node)
        executor = make_executor(node)
        executor.add_node(node)
        finishing = isinstance(node, Finishing)
        ticking = isinstance(node, Ticking) and node.tick_externally()
        # a spin_once loop: EventsExecutor.spin() of Jazzy's rclpy 7.1 neither services
        # timers reliably nor returns on shutdown
        while not stop and node.context.ok() and not (finishing and node.finished.done()):
            wait_s = node.until_tick_s() if ticking else None
            if wait_s is None:
                executor.spin_once(timeout_sec=0.1)
            elif wait_s <= 0.0:
                node.tick()
            else:  # callbacks meanwhile; the last stretch slept (see _final_sleep_s)
                final_s = _final_sleep_s(node.tick_period_s, executor)
                if wait_s <= final_s:
                    time.sleep(wait_s)
                else:
                    executor.spin_once(timeout_sec=min(wait_s - final_s, 0.1))
        if stop:
            executor.spin_once(timeout_sec=0.0)  # what was already taken gets its callback
    except ExternalShutdownException:
        pass
    finally:
        if node is not None:
            node.destroy_node()
            status = node.exit_status if isinstance(node, Finishing) else 0
        rclpy.try_shutdown()
    if status:
        sys.exit(status)
