"""`python -m piezo_ros.cli.reference FREQUENCY_HZ SECONDS`: the closed-loop reference on
`position` at 1 kHz from a process of its own, a part of `closed_loop --through-nodes` (not
run alone).

A process of its own so that the process measuring the loop cannot make it late: sent by
that process's timer, a share of the samples came late and the tracking error counted the
reference's lateness as the loop's (docs/benchmarks.md, closed loop). Here a loop sleeps to
each deadline on the system clock (ROS time), as the bench's floor does.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from piezo_ros.core.analysis.closed_loop import REFERENCES

PERIOD_NS = 1_000_000


def main(argv: list[str] | None = None) -> int:
    """Once a subscriber of `position` has acknowledged the start's value, print `ready`;
    on a line from stdin, print the start T0 (system clock, ns; 0.1 s ahead) and send
    REFERENCES[FREQUENCY_HZ] from then for SECONDS. Once all are acknowledged, print how
    many were sent and the longest interval between two sends, T0 the first (ns: how long
    the host kept it from sending). 1 if nothing subscribed and acknowledged within 30 s,
    or stdin closed before the line (the caller starts it early, with the nodes, so that
    discovery is over when it sends)."""
    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    frequency_hz, seconds = sys.argv[1:3] if argv is None else argv
    ref = REFERENCES[float(frequency_hz)]
    rclpy.init()
    try:
        node = Node('closed_loop_reference')
        # keep all until acknowledged: a depth-10 history overwrote values a loaded reader
        # had not acknowledged yet, and they were lost
        position = node.create_publisher(Float64, 'position', QoSProfile(
            history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))
        deadline = time.monotonic() + 30.0
        while position.get_subscription_count() == 0:
            if time.monotonic() > deadline:
                print('reference: nothing subscribed to position in 30 s', file=sys.stderr)
                return 1
            time.sleep(1e-3)  # discovery runs in the middleware's threads
        # matched on this side only: a reader that has not matched this writer yet drops
        # what it sends (one run's loop went unreferenced for 2.7 s). Its acknowledgement
        # of a first value, the start's, says the reader has it
        position.publish(Float64(data=float(ref.sample(np.zeros(1))[0][0])))
        if not position.wait_for_all_acked(Duration(seconds=30.0)):
            print('reference: the subscriber did not acknowledge within 30 s', file=sys.stderr)
            return 1
        print('ready', flush=True)
        if not sys.stdin.readline():
            print('reference: stdin closed before the start', file=sys.stderr)
            return 1
        t0_ns = time.time_ns() + 100_000_000
        end_ns = t0_ns + round(float(seconds) * 1e9)
        print(t0_ns, flush=True)
        due, sent, last, longest = t0_ns, 0, t0_ns, 0
        while due <= end_ns:
            time.sleep(max(0.0, (due - time.time_ns()) * 1e-9))
            now = time.time_ns()
            t_s = (now - t0_ns) * 1e-9
            position.publish(Float64(data=float(ref.sample(np.array([t_s]))[0][0])))
            sent += 1
            longest, last = max(longest, now - last), now
            due += PERIOD_NS * max(1, -(-(now - due) // PERIOD_NS))  # a missed one is skipped
        # the last values may still be in flight: an exit now would drop them
        if not position.wait_for_all_acked(Duration(seconds=30.0)):
            print('reference: the subscriber did not acknowledge all within 30 s',
                  file=sys.stderr)
            return 1
        print(sent, longest, sep='\n', flush=True)
        return 0
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
