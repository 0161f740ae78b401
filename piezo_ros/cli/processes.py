"""Node executables as child processes, for the tools that run experiments and the bench."""
from __future__ import annotations

import os
import signal
import subprocess
import sys


def start(module: str, *params: str) -> subprocess.Popen:
    """A node module as a process (`python -m module --ros-args params`), output discarded."""
    return subprocess.Popen([sys.executable, '-m', module, '--ros-args', *params],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=os.environ.copy())


def stop(proc: subprocess.Popen) -> None:
    """SIGINT, then SIGKILL after 15 s."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far."""
    fields = open(f'/proc/{pid}/stat').read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
