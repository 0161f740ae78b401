"""The machine's floor for a periodic task: a bare Python loop sleeping to each deadline.

Run as a process (`python -m benchmarks.sleep_loop RATE_HZ PRIORITY SECONDS`), it prints
the fraction of deadlines it woke up for (missed ones are skipped, as an rcl timer does)
and its period p50, p99 and max in ms, like the stage rows of bench_nodes.
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np


def main() -> None:
    rate_hz, priority, seconds = float(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    if priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    period = round(1e9 / rate_hz)
    start = time.monotonic_ns()
    k, wakes = 1, []
    while k * period <= seconds * 1e9:
        delay = start + k * period - time.monotonic_ns()
        if delay > 0:
            time.sleep(delay * 1e-9)
        now = time.monotonic_ns()
        wakes.append(now)
        k = (now - start) // period + 1
    p = np.diff(wakes) * 1e-6
    print(json.dumps({'fraction': len(wakes) / (seconds * rate_hz),
                      'p50': float(np.percentile(p, 50)), 'p99': float(np.percentile(p, 99)),
                      'max': float(p.max())}))


if __name__ == '__main__':
    main()
