"""The `piezo_stage` executable as a separate process, over DDS, on wall time."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from rclpy.node import Node
from ros_helpers import graph
from std_msgs.msg import Float64

from piezo_ros.core import StageParams

REPO = Path(__file__).resolve().parents[1]


def stage_command() -> list[str]:
    exe = Path(sys.executable).with_name('piezo_stage')
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'piezo_ros.nodes.stage']


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_process_settles_to_the_static_gain_and_stops_cleanly(sig):
    proc = subprocess.Popen(stage_command(), cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=os.environ.copy())
    try:
        with graph() as g:
            node = g.add(Node('stage_probe', context=g.context))
            last = {}
            for topic in ('displacement', 'hysteresis', 'applied_voltage'):
                node.create_subscription(
                    Float64, topic, lambda m, topic=topic: last.__setitem__(topic, m.data), 10)
            pub = node.create_publisher(Float64, 'voltage', 10)

            def up() -> bool:
                assert proc.poll() is None, proc.stdout.read()
                return pub.get_subscription_count() > 0 and 'displacement' in last

            g.wait_for(up, timeout_s=30.0, what='the stage process')
            d = StageParams().d

            def settled() -> bool:
                pub.publish(Float64(data=50.0))
                return (last.get('applied_voltage') == 50.0 and abs(
                    last['displacement'] - (d * 50.0 - last['hysteresis'])) < 1e-4 * d * 50.0)

            g.wait_for(settled, timeout_s=20.0, what='a settled displacement')
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert 'Traceback' not in out
