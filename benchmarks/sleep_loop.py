"""The machine's floor for a periodic task: a bare Python loop sleeping to each deadline.

Run as a process (`python -m benchmarks.sleep_loop RATE_HZ PRIORITY SECONDS`), it prints
`ready` once started, reads the instant its window opens [monotonic ns] from stdin, then
prints the fraction of deadlines it woke up for (missed ones are skipped, as an rcl timer
does) and its period p50, p99 and max in ms, like the stage rows of bench_nodes. The caller's
window opens at the same instant: the interpreter's start-up comes before both.
"""
from __future__ import annotations

import json
import os
import sys
import time


def main() -> None:
    rate_hz, priority, seconds = float(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    if priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    period = round(1e9 / rate_hz)
    print('ready', flush=True)
    start = int(sys.stdin.readline())
    if time.monotonic_ns() > start:
        sys.exit(f'sleep_loop: told of its window {(time.monotonic_ns() - start) * 1e-9:.3f} s '
                 'after it opened')
    k, wakes = 1, []
    while k * period <= seconds * 1e9:
        delay = start + k * period - time.monotonic_ns()
        if delay > 0:
            time.sleep(delay * 1e-9)
        now = time.monotonic_ns()
        wakes.append(now)
        k = (now - start) // period + 1
    p = sorted((b - a) * 1e-6 for a, b in zip(wakes, wakes[1:]))
    print(json.dumps({'fraction': len(wakes) / (seconds * rate_hz), 'p50': _percentile(p, 50),
                      'p99': _percentile(p, 99), 'max': p[-1]}))


def _percentile(ordered: list[float], q: float) -> float:
    """numpy's default (linear) percentile of sorted values. Not numpy: its import took 0.1
    to 0.2 s of a core, which the stage, still being measured, lost ticks to."""
    at = q / 100 * (len(ordered) - 1)
    low = int(at)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (at - low)


if __name__ == '__main__':
    main()
