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
from piezo_ros.testing.domains import DomainLease

RUNS = 1 if QUICK else 9
TARGET_S = 0.6
# a minimal rclpy node publishing as soon as it can: what any rclpy executable costs
BARE = ('import rclpy\nfrom rclpy.node import Node\nfrom std_msgs.msg import Float64\n'
        'rclpy.init()\nn = Node("bare")\np = n.create_publisher(Float64, "bare", 10)\n'
        'n.create_timer(0.001, lambda: p.publish(Float64(data=1.0)))\nrclpy.spin(n)\n')


def _time_to(argv: list[str], make_ready, leases: list[DomainLease]) -> float:
    """Seconds from exec to ready() turning true while a probe spins: each run on a DDS
    domain not used before in this table, with a new probe, as a first start on an empty
    graph (the lease is kept in leases). With one probe for all the runs on one domain,
    half of them waited 2-3 s for a later announcement (the probe heard the new participant
    late, also after the last one had left cleanly), and so did whole rows with a new probe
    on a domain reused from run to run. On a new domain each time, such a wait still comes
    now and then (the max column), not in most runs."""
    lease = DomainLease.acquire()
    leases.append(lease)
    probe = Probe('startup_probe', domain_id=lease.domain_id)
    try:
        ready = make_ready(probe)
        env = child_env() | {'ROS_DOMAIN_ID': str(lease.domain_id)}
        start = time.monotonic()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                env=env)
        try:
            probe.spin_until(ready, 30.0, ' '.join(argv[-3:]))
            return time.monotonic() - start
        finally:
            proc.terminate()
            proc.wait(timeout=20)
    finally:
        probe.close()


class _Heard:
    """Ready when the probe has received a message on topic."""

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
    exe = [sys.executable, '-m']
    cases = {
        'bare rclpy node (baseline)': ([sys.executable, '-c', BARE],
                                       lambda probe: _Heard(probe, 'bare', Float64)),
        'piezo_stage: first joint_states': (exe + ['piezo_ros.nodes.stage', '--ros-args', '-p',
                                                   'realtime_priority:=0'],
                                            lambda probe: _Heard(probe, 'joint_states',
                                                                 JointState)),
        'piezo_waveform: first voltage': (exe + ['piezo_ros.nodes.waveform', '--ros-args', '-p',
                                                 'realtime_priority:=0'],
                                          lambda probe: _Heard(probe, 'voltage', Float64)),
    }
    rows, leases = [], []
    try:
        for name, (argv, make_ready) in cases.items():
            rows.append(_row(name, [_time_to(argv, make_ready, leases) for _ in range(RUNS)]))
        times = []
        for _ in range(RUNS):
            with tempfile.TemporaryDirectory() as tmp:
                argv = exe + ['piezo_ros.nodes.recorder', '--ros-args', '-p',
                              f'output:={tmp}/bag', '-p', 'topics:=[startup]']
                times.append(_time_to(argv, lambda probe: _Matched(probe, 'startup'), leases))
        rows.append(_row('piezo_recorder: subscribed to record', times))
    finally:
        for lease in leases:
            lease.release()
    base = float(rows[0][1])
    for row in rows:
        row.insert(3, f'{float(row[1]) - base:+.3f}')
    write_table('startup', f'Start-up, exec to ready (median and max of {RUNS})',
                ['executable', 'median [s]', 'max [s]', 'median - bare node [s]',
                 f'runs over {TARGET_S:g} s'], rows,
                'Ready: a probe in this process heard the first message, or (recorder) saw '
                'its subscription to the probe\'s topic; discovery included. Each run on a DDS '
                'domain not used before in the table, with a new probe, as a first start. '
                f'Target: every executable within {TARGET_S:g} s (median).')


def _row(name: str, times: list[float]) -> list[str]:
    return [name, f'{np.median(times):.3f}', f'{max(times):.3f}',
            f'{sum(t > TARGET_S for t in times)} of {len(times)}']


if __name__ == '__main__':
    main()
