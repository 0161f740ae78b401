"""Start-up: from exec to ready (publishing, or subscribed to record), beside a bare node."""
from __future__ import annotations

import subprocess
import sys
import tempfile
import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from benchmarks.common import QUICK, write_table
from benchmarks.procs import Probe
from piezo_ros.cli.processes import child_env

RUNS = 1 if QUICK else 9  # discovery now and then waits for a later announcement (1-3 s)
TARGET_S = 0.6
# a minimal rclpy node publishing as soon as it can: what any rclpy executable costs
BARE = ('import rclpy\nfrom rclpy.node import Node\nfrom std_msgs.msg import Float64\n'
        'rclpy.init()\nn = Node("bare")\np = n.create_publisher(Float64, "bare", 10)\n'
        'n.create_timer(0.001, lambda: p.publish(Float64(data=1.0)))\nrclpy.spin(n)\n')


def _time_to(argv: list[str], ready) -> float:
    """Seconds from exec to ready() turning true while the probe spins."""
    start = time.monotonic()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=child_env())
    try:
        probe = ready.probe
        probe.spin_until(ready, 30.0, ' '.join(argv[-3:]))
        return time.monotonic() - start
    finally:
        proc.terminate()
        proc.wait(timeout=20)


class _Heard:
    """Ready when the probe has received a message on topic since the last reset."""

    def __init__(self, probe: Probe, topic: str, msg_type) -> None:
        self.probe, self.count = probe, 0
        probe.node.create_subscription(msg_type, topic, self._on, 10)

    def _on(self, _msg) -> None:
        self.count += 1

    def __call__(self) -> bool:
        return self.count > 0


class _Matched:
    """Ready when something subscribes to the probe's publisher (a recorder)."""

    def __init__(self, probe: Probe, topic: str) -> None:
        self.probe = probe
        self.pub = probe.node.create_publisher(Float64, topic, 10)

    def __call__(self) -> bool:
        return self.pub.get_subscription_count() > 0


def main() -> None:
    probe = Probe('startup_probe')
    exe = [sys.executable, '-m']
    cases = {
        'bare rclpy node (baseline)': ([sys.executable, '-c', BARE],
                                       lambda: _Heard(probe, 'bare', Float64)),
        'piezo_stage: first joint_states': (exe + ['piezo_ros.nodes.stage', '--ros-args', '-p',
                                                   'realtime_priority:=0'],
                                            lambda: _Heard(probe, 'joint_states', JointState)),
        'piezo_waveform: first voltage': (exe + ['piezo_ros.nodes.waveform', '--ros-args', '-p',
                                                 'realtime_priority:=0'],
                                          lambda: _Heard(probe, 'voltage', Float64)),
    }
    rows = []
    try:
        for name, (argv, make_ready) in cases.items():
            times = []
            for _ in range(RUNS):
                times.append(_time_to(argv, make_ready()))
            rows.append(_row(name, times))
        times = []
        for i in range(RUNS):
            with tempfile.TemporaryDirectory() as tmp:
                argv = exe + ['piezo_ros.nodes.recorder', '--ros-args', '-p',
                              f'output:={tmp}/bag', '-p', f'topics:=[startup_{i}]']
                times.append(_time_to(argv, _Matched(probe, f'startup_{i}')))
        rows.append(_row('piezo_recorder: subscribed to record', times))
    finally:
        probe.close()
    base = float(rows[0][1])
    for row in rows:
        row.insert(3, f'{float(row[1]) - base:+.3f}')
    write_table('startup', f'Start-up, exec to ready (median and max of {RUNS})',
                ['executable', 'median [s]', 'max [s]', 'median - bare node [s]',
                 f'runs over {TARGET_S:g} s'], rows,
                'Ready: a probe in this process heard the first message, or (recorder) saw '
                'its subscription to the probe\'s topic; discovery included: now and then it '
                'waits for a later announcement, for the bare node too (the max column). '
                f'Target: every executable within {TARGET_S:g} s (median).')


def _row(name: str, times: list[float]) -> list[str]:
    return [name, f'{np.median(times):.3f}', f'{max(times):.3f}',
            f'{sum(t > TARGET_S for t in times)} of {len(times)}']


if __name__ == '__main__':
    main()
