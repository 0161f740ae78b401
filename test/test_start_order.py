"""The executables started by hand, in any order, lose nothing of an experiment.

About real time (marker `realtime`): discovery between processes takes wall time. The
guarantees asserted: a waveform that waits for its subscribers is applied and recorded from
its first sample whatever the start order, and the stage hears a publisher that joins
later within a second (Fast DDS's own announcement period, 3 s, is what it gave before).
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from bags import rosbags_messages

pytestmark = pytest.mark.realtime

REPO = Path(__file__).resolve().parents[1]
OFFSET_V = 5.0  # the waveform's first sample, unlike the 0 V of rest
NODES = {
    'stage': ['piezo_ros.nodes.stage', '-p', 'rate_hz:=500.0', '-p', 'realtime_priority:=0'],
    'recorder': ['piezo_ros.nodes.recorder'],
    'waveform': ['piezo_ros.nodes.waveform', '-p', f'offset:={OFFSET_V}', '-p', 'amplitude:=60.0',
                 '-p', 'frequency_hz:=2.0', '-p', 'cycles:=1', '-p', 'rate_hz:=500.0',
                 '-p', 'wait_for_subscribers:=2', '-p', 'exit_when_done:=true',
                 '-p', 'realtime_priority:=0'],
}


def start(name: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, '-m', NODES[name][0], '--ros-args', *NODES[name][1:],
                             *extra], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def stop(proc: subprocess.Popen, timeout_s: float = 30.0) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out


@pytest.mark.parametrize('order', [('stage', 'recorder', 'waveform'),
                                   ('waveform', 'stage', 'recorder'),
                                   ('recorder', 'waveform', 'stage')])
def test_any_start_order_applies_and_records_the_waveform_from_its_first_sample(
        tmp_path, order):
    bag = tmp_path / 'bag'
    procs: dict[str, subprocess.Popen] = {}
    try:
        for i, name in enumerate(order):
            if i:
                time.sleep(1.0)  # by hand: one after the other, not all at once
            procs[name] = start(name, *(['-p', f'output:={bag}'] if name == 'recorder' else []))
        out = {'waveform': procs['waveform'].communicate(timeout=60)[0]}
        assert procs['waveform'].returncode == 0, out['waveform']
    finally:
        for name in ('recorder', 'stage', 'waveform'):
            if name in procs:
                out[name] = stop(procs[name])
    assert procs['recorder'].returncode == 0, out['recorder']
    messages = rosbags_messages(bag)
    voltage = [m.data for _, m in messages['/voltage']]
    # from the first sample to the final value; the recorder's exit 0 says it counted no
    # message lost between (the waveform samples its function on its timer's ticks)
    assert voltage[0] == voltage[-1] == OFFSET_V and max(voltage) > OFFSET_V + 50.0, voltage[:3]
    applied = [m for _, m in messages['/applied_commands'] if not len(m.position)]
    # every sample applied, the first one first: the voltages as the waveform sent them
    np.testing.assert_array_equal([m.effort[0] for m in applied], voltage)


TALKER = """
import time
started_ns = time.time_ns()
import rclpy
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node('late_talker')
pub = node.create_publisher(Float64, 'voltage', 100)
print(started_ns, flush=True)
for k in range(3000):  # 3 s at 1 kHz, without waiting for anyone (ros2 topic pub)
    pub.publish(Float64(data=7.0))
    time.sleep(1e-3)
"""


def test_the_stage_hears_a_publisher_that_joins_later_within_a_second():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from ros_helpers import StateLog, graph
    from sensor_msgs.msg import JointState
    stage = start('stage')
    try:
        with graph() as g:
            node = g.add(__import__('rclpy').node.Node('applied_probe', context=g.context))
            applied = StateLog()
            node.create_subscription(JointState, 'applied_commands', applied, QoSProfile(
                depth=10000, reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL))
            g.wait_for(lambda: len(applied) > 0, timeout_s=30.0, what='the stage at rest')
            time.sleep(1.0)  # the stage settled in its graph before the talker comes
            talker = subprocess.run([sys.executable, '-c', TALKER], capture_output=True,
                                    text=True, timeout=60)
            assert talker.returncode == 0, talker.stderr
            started_ns = int(talker.stdout.split()[0])
            g.wait_for(lambda: 7.0 in applied.u(), timeout_s=5.0, what='the talker applied')
            first_ns = applied.stamps[applied.u().index(7.0)]
    finally:
        stop(stage)
    assert (first_ns - started_ns) * 1e-9 < 1.0
