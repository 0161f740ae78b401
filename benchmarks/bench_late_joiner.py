"""Late joiner: a publisher that starts after the stage, the recorder and a bare rclpy
listener, and sends at once without waiting (`ros2 topic pub`): how long from its exec until
each of them has its first message, in the same run."""
from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from benchmarks.common import QUICK, write_table
from piezo_ros.cli.processes import child_env
from piezo_ros.testing.domains import DomainLease

RUNS = 3 if QUICK else 20
MARGIN_S = 0.1  # target: the stage and the recorder within the bare listener + this
# a bare listener: the wall time [ns] of its first message on voltage
LISTENER = ('import time, rclpy\nfrom std_msgs.msg import Float64\nrclpy.init()\n'
            'n = rclpy.create_node("bare_listener")\nfirst = []\n'
            'n.create_subscription(Float64, "voltage", lambda m: first.append(time.time_ns())'
            ' if not first else None, 100)\nprint("ready", flush=True)\n'
            'end = time.monotonic() + 30\n'
            'while not first and time.monotonic() < end:\n'
            '    rclpy.spin_once(n, timeout_sec=0.01)\n'
            'print(first[0] if first else "timeout", flush=True)\n')
# the late publisher: prints the wall time [ns] of its exec, then sends 7 V at 1 kHz for 4 s
TALKER = ('import time\nt0 = time.time_ns()\nimport rclpy\nfrom std_msgs.msg import Float64\n'
          'rclpy.init()\nn = rclpy.create_node("late_talker")\n'
          'p = n.create_publisher(Float64, "voltage", 100)\nprint(t0, flush=True)\n'
          'for _ in range(4000):\n    p.publish(Float64(data=7.0))\n    time.sleep(1e-3)\n')
# the stage's first applied command at 7 V: its stamp [ns] is the instant it arrived
APPLIED = ('import rclpy\nfrom rclpy.qos import QoSProfile, DurabilityPolicy, '
           'ReliabilityPolicy\nfrom sensor_msgs.msg import JointState\nrclpy.init()\n'
           'n = rclpy.create_node("applied_probe")\nfirst, rest = [], []\n'
           'def on(m):\n    rest.append(1)\n'
           '    if not first and m.effort[0] == 7.0:\n'
           '        first.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)\n'
           'n.create_subscription(JointState, "applied_commands", on, QoSProfile(depth=10000, '
           'reliability=ReliabilityPolicy.RELIABLE,\n'
           '    durability=DurabilityPolicy.TRANSIENT_LOCAL))\n'
           'while not rest:\n    rclpy.spin_once(n, timeout_sec=0.01)\n'
           'print("ready", flush=True)\n'
           'while not first:\n    rclpy.spin_once(n, timeout_sec=0.01)\n'
           'print(first[0], flush=True)\n')


def _one_run(lease: DomainLease, tmp: Path) -> tuple[float, float, float]:
    env = child_env() | {'ROS_DOMAIN_ID': str(lease.domain_id)}
    bag = tmp / 'bag'
    procs = [subprocess.Popen([sys.executable, '-m', 'piezo_ros.nodes.stage', '--ros-args',
                               '-p', 'realtime_priority:=0'], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
             subprocess.Popen([sys.executable, '-m', 'piezo_ros.nodes.recorder', '--ros-args',
                               '-p', f'output:={bag}', '-p', 'topics:=[voltage]'], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        probes = [subprocess.Popen([sys.executable, '-c', code], env=env, text=True,
                                   stdout=subprocess.PIPE) for code in (LISTENER, APPLIED)]
        procs += probes
        for probe in probes:  # the listener up, the stage at rest
            if probe.stdout.readline().strip() != 'ready':
                raise RuntimeError('a late-joiner probe did not start')
        time.sleep(1.0)  # the graph settled before the publisher comes
        talker = subprocess.run([sys.executable, '-c', TALKER], env=env, text=True,
                                capture_output=True, timeout=60)
        started = int(talker.stdout.split()[0])
        listener, stage = (int(p.stdout.readline()) for p in probes)
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.wait(timeout=30)
    with open(next(bag.glob('*.mcap')), 'rb') as stream:
        recorded = min(m.log_time for _s, _c, m in make_reader(stream).iter_messages(
            topics=['/voltage']))
    return tuple((t - started) * 1e-9 for t in (listener, stage, recorded))


def main() -> None:
    times = []
    for _ in range(RUNS):
        lease = DomainLease.acquire()
        try:
            with tempfile.TemporaryDirectory() as tmp:
                times.append(_one_run(lease, Path(tmp)))
        finally:
            lease.release()
    times = np.array(times)
    rows = []
    for i, name in enumerate(('bare rclpy listener (baseline)', 'piezo_stage: first applied',
                              'piezo_recorder: first recorded')):
        over = np.sum(times[:, i] > times[:, 0] + MARGIN_S) if i else '-'
        rows.append([name, f'{np.median(times[:, i]):.3f}', f'{np.max(times[:, i]):.3f}',
                     f'{np.median(times[:, i] - times[:, 0]):+.3f}', over])
    write_table('late_joiner', f'Late joiner: exec of a publisher to its first message '
                f'taken (median and max of {RUNS})',
                ['taken by', 'median [s]', 'max [s]', 'median - bare listener [s]',
                 f'runs later than the bare listener + {MARGIN_S:g} s'], rows,
                'Each run on a DDS domain of its own: the stage, the recorder (topics '
                '[voltage]) and a bare rclpy listener start first; 1 s after the stage is '
                'at rest, a bare publisher starts and sends 7 V at 1 kHz without waiting. '
                'Times from its exec (wall clock): the listener\'s first message, the stamp '
                'of the stage\'s first applied 7 V, the recorder\'s first log time. '
                f'Target: the stage and the recorder within the bare listener + {MARGIN_S:g} s '
                '(no run later).')


if __name__ == '__main__':
    main()
