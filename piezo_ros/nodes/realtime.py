"""Real-time scheduling of a node's process: SCHED_FIFO for all its threads, where allowed.

The `realtime_priority` parameter takes effect in the executables (nodes/spin.py); a node
built in-process leaves the scheduling of its host process alone.
"""
from __future__ import annotations

import os
import threading

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor

PRIORITY_MAX = 99  # Linux SCHED_FIFO priorities are 1 to 99
PARAMETER = ('realtime_priority', 50, ParameterDescriptor(
    description='SCHED_FIFO priority of the process (1-99), 0 for normal scheduling; falls '
                'back to normal scheduling, with a warning, where not allowed',
    read_only=True, integer_range=[IntegerRange(from_value=0, to_value=PRIORITY_MAX, step=1)]))


def use_fifo(priority: int) -> None:
    """Run every thread of this process under SCHED_FIFO at priority; threads it starts
    later inherit it. Raises PermissionError without CAP_SYS_NICE or a high enough
    RLIMIT_RTPRIO (then nothing has changed: the calling thread is tried first).
    """
    param = os.sched_param(priority)
    os.sched_setscheduler(0, os.SCHED_FIFO, param)
    done = {threading.get_native_id()}
    while todo := {int(t) for t in os.listdir('/proc/self/task')} - done:
        for tid in todo:  # again until none is left: a thread may start one meanwhile
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            except ProcessLookupError:  # the thread ended meanwhile
                pass
        done |= todo


def scheduling() -> str:
    """The calling thread's scheduling, for diagnostics: 'SCHED_FIFO <priority>' or 'normal'."""
    if os.sched_getscheduler(0) == os.SCHED_FIFO:
        return f'SCHED_FIFO {os.sched_getparam(0).sched_priority}'
    return 'normal'
