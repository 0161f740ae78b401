"""Node executables as child processes, for the tools that run experiments and the bench."""
from __future__ import annotations

import os
import signal
import subprocess
import sys

from piezo_ros.core import names


class Terminated(Exception):
    """This process was asked to end (SIGTERM or SIGHUP)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f'terminated by {signal.Signals(signum).name}')


def raise_on_termination() -> None:
    """Make SIGTERM and SIGHUP raise Terminated in the main thread, so that `finally` stops
    the node processes this one started: by default they end this process alone, and its
    nodes went on running on the domain (a stage left so doubled a later run's samples)."""
    def handler(signum: int, _frame) -> None:
        raise Terminated(signum)
    for signum in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, handler)


def child_env() -> dict[str, str]:
    """This environment, with this process named as the parent a node ends with (see
    nodes/spin.end_with_parent): a SIGKILL of this one then stops them too."""
    return {**os.environ, names.PARENT_PID_ENV: str(os.getpid())}


def start(module: str, *params: str) -> subprocess.Popen:
    """A node module as a process (`python -m module --ros-args params`), output discarded;
    it ends when this process does."""
    return subprocess.Popen([sys.executable, '-m', module, '--ros-args', *params],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=child_env())


def stop(*procs: subprocess.Popen, timeout_s: float = 15.0) -> None:
    """SIGINT to every process still running, then SIGKILL to each that has not ended
    timeout_s later (all asked first: they stop side by side, not one after another)."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for proc in procs:
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far."""
    fields = open(f'/proc/{pid}/stat').read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
