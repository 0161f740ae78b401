"""Start-up: from exec to ready (publishing, or subscribed to record), beside a bare node."""
from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import QUICK, write_table
from piezo_ros.cli.processes import child_env
from piezo_ros.testing.domains import DomainLease

RUNS = 1 if QUICK else 9
TARGET_S = 0.6
# a minimal rclpy node publishing as soon as it can: what any rclpy executable costs
BARE = ('import rclpy\nfrom rclpy.node import Node\nfrom std_msgs.msg import Float64\n'
        'rclpy.init()\nn = Node("bare")\np = n.create_publisher(Float64, "bare", 10)\n'
        'n.create_timer(0.001, lambda: p.publish(Float64(data=1.0)))\nrclpy.spin(n)\n')


PROBE_PROFILE = Path(__file__).with_name('startup_probe.xml')


def _time_to(argv: list[str], ready: list[str], leases: list[DomainLease]) -> float:
    """Seconds from exec until a probe process (benchmarks/startup_probe.py, arguments
    `ready`) heard the first message or saw the subscription: each run on a DDS domain not
    used before in this table, with a new probe, as a first start on an empty graph (the
    lease is kept in leases).

    The probe announces itself for 4 s after it starts (startup_probe.xml, its process
    only; the executables run with Fast DDS's defaults). With the default 5 announcements
    in its first 0.5 s, an executable that took longer to create its participant than the
    bare node (0.3 s) waited 3.1-3.6 s in about a third of the runs: in LOCALHOST
    discovery the late joiner's own announcements often do not get it found, and the
    probe's next one comes 3 s after the fifth. Two bare rclpy processes do the same (a
    listener started 1 s before a bare publisher heard it after 3.5 s in 2 of 6 tries).
    """
    lease = DomainLease.acquire()
    leases.append(lease)
    env = child_env() | {'ROS_DOMAIN_ID': str(lease.domain_id)}
    probe = subprocess.Popen(
        [sys.executable, '-m', 'benchmarks.startup_probe', *ready], stdout=subprocess.PIPE,
        text=True, env=env | {'FASTRTPS_DEFAULT_PROFILES_FILE': str(PROBE_PROFILE)})
    try:
        if probe.stdout.readline().strip() != 'ready':
            raise RuntimeError(f'the start-up probe did not start (exit {probe.wait()})')
        start = time.monotonic()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                env=env)
        try:
            line = probe.stdout.readline().strip()
            if line in ('timeout', ''):
                raise TimeoutError(f'timed out waiting for {" ".join(argv[-3:])}')
            return float(line) - start
        finally:
            proc.terminate()
            proc.wait(timeout=20)
    finally:
        probe.kill()
        probe.wait()


def main() -> None:
    exe = [sys.executable, '-m']
    cases = {
        'bare rclpy node (baseline)': ([sys.executable, '-c', BARE],
                                       ['heard', 'bare', 'float64']),
        'piezo_stage: first joint_states': (exe + ['piezo_ros.nodes.stage', '--ros-args', '-p',
                                                   'realtime_priority:=0'],
                                            ['heard', 'joint_states', 'joint_states']),
        'piezo_waveform: first voltage': (exe + ['piezo_ros.nodes.waveform', '--ros-args', '-p',
                                                 'realtime_priority:=0'],
                                          ['heard', 'voltage', 'float64']),
    }
    rows, leases = [], []
    try:
        for name, (argv, ready) in cases.items():
            rows.append(_row(name, [_time_to(argv, ready, leases) for _ in range(RUNS)]))
        times = []
        for _ in range(RUNS):
            with tempfile.TemporaryDirectory() as tmp:
                argv = exe + ['piezo_ros.nodes.recorder', '--ros-args', '-p',
                              f'output:={tmp}/bag', '-p', 'topics:=[startup]']
                times.append(_time_to(argv, ['matched', 'startup'], leases))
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
                'Ready: a probe process, started just before, heard the first message, or '
                '(recorder) saw its subscription to the probe\'s topic; discovery included. '
                'Each run on a DDS domain not used before in the table, with a new probe, as a '
                'first start. The probe announces itself every 100 ms for its first 4 s '
                '(benchmarks/startup_probe.xml; Fast DDS\'s default stops after 0.5 s, and a '
                'later joiner then waited up to 3 s for the next announcement in about a '
                'third of the runs, as any rclpy node does in LOCALHOST discovery). '
                f'Target: every executable within {TARGET_S:g} s (median).')


def _row(name: str, times: list[float]) -> list[str]:
    return [name, f'{np.median(times):.3f}', f'{max(times):.3f}',
            f'{sum(t > TARGET_S for t in times)} of {len(times)}']


if __name__ == '__main__':
    main()
