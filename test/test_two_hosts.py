"""Stage and waveform on two hosts: network namespaces joined by a veth pair."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from piezo_ros.core.analysis.experiment import load_experiment
from piezo_ros.core.analysis.report import analyse

pytestmark = pytest.mark.faults
REPO = Path(__file__).resolve().parents[1]


def ip(*args: str) -> None:
    subprocess.run(['ip', *args], check=True, capture_output=True, text=True)


@pytest.fixture
def hosts():
    """Two namespaces, 10.213.7.1 and .2, with multicast routed over the veth."""
    if os.geteuid() != 0 or shutil.which('ip') is None:
        pytest.skip('needs root and iproute2 (ip netns) to make two hosts')
    tag = str(os.getpid())
    names = [f'pz_a{tag}', f'pz_b{tag}']
    try:
        for name in names:
            ip('netns', 'add', name)
        ip('link', 'add', f'pza{tag}', 'type', 'veth', 'peer', 'name', f'pzb{tag}')
        for name, dev, addr in zip(names, (f'pza{tag}', f'pzb{tag}'),
                                   ('10.213.7.1/24', '10.213.7.2/24')):
            ip('link', 'set', dev, 'netns', name)
            ip('-n', name, 'addr', 'add', addr, 'dev', dev)
            ip('-n', name, 'link', 'set', dev, 'up')
            ip('-n', name, 'link', 'set', 'lo', 'up')
            ip('-n', name, 'route', 'add', '224.0.0.0/4', 'dev', dev)
    except subprocess.CalledProcessError as exc:
        for name in names:
            subprocess.run(['ip', 'netns', 'del', name], capture_output=True)
        pytest.skip(f'cannot make network namespaces here: {exc.stderr.strip()}')
    yield names
    for name in names:
        subprocess.run(['ip', 'netns', 'del', name], capture_output=True)


def on_host(host: str, log: Path, *command: str) -> subprocess.Popen:
    env = os.environ | {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    return subprocess.Popen(['ip', 'netns', 'exec', host, sys.executable, *command], cwd=REPO,
                            env=env, stdout=open(log, 'w'), stderr=subprocess.STDOUT)


def wait(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out waiting for {what}')
        time.sleep(0.05)  # polling files and processes of other hosts; no DDS in this process


def topics_in(bag: Path) -> set[str]:
    try:
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    except (OSError, TypeError, KeyError):
        return set()
    return {t['topic_metadata']['name'] for t in meta['topics_with_message_count']}


# asked again while neither the response nor voltage came (Fast-DDS can drop a first response)
START = ('import rclpy, sys\nfrom std_msgs.msg import Float64\nfrom std_srvs.srv import Trigger\n'
         'rclpy.init()\nn = rclpy.create_node("starter")\n'
         'c = n.create_client(Trigger, "piezo_waveform/start")\n'
         'seen = []\nn.create_subscription(Float64, "voltage", seen.append, 10)\n'
         'assert c.wait_for_service(timeout_sec=30)\n'
         'for _ in range(5):\n'
         '    f = c.call_async(Trigger.Request())\n'
         '    for _ in range(200):\n'
         '        rclpy.spin_once(n, timeout_sec=0.01)\n'
         '        if f.done() or seen:\n'
         '            sys.exit(0 if seen or f.result().success else 1)\n'
         'sys.exit(1)\n')


def test_stage_and_waveform_on_two_hosts_match_the_offline_model(hosts, tmp_path):
    host_a, host_b = hosts
    bag = tmp_path / 'two_hosts'
    procs = [on_host(host_a, tmp_path / 'rec.log', '-m', 'piezo_ros.nodes.recorder',
                     '--ros-args', '-p', f'output:={bag}'),
             on_host(host_a, tmp_path / 'stage.log', '-m', 'piezo_ros.nodes.stage')]
    wave = on_host(host_b, tmp_path / 'wave.log', '-m', 'piezo_ros.nodes.waveform',
                   '--ros-args', '-p', 'amplitude:=100.0', '-p', 'frequency_hz:=1.0',
                   '-p', 'cycles:=1', '-p', 'autostart:=false', '-p', 'exit_when_done:=true')
    try:
        wait(lambda: {'/voltage', '/joint_states', '/applied_commands'} <= topics_in(bag), 60.0,
             'the recorder on host A to follow the waveform on host B')
        starter = on_host(host_b, tmp_path / 'start.log', '-c', START)
        assert starter.wait(timeout=60) == 0, (tmp_path / 'start.log').read_text()
        assert wave.wait(timeout=60) == 0, (tmp_path / 'wave.log').read_text()
        done = time.monotonic() + 0.3
        wait(lambda: time.monotonic() > done, 1.0, 'the tail')
    finally:
        for proc in procs + [wave]:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in procs + [wave]:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
    e = load_experiment(bag)  # parameters of both nodes came over the veth too
    row = analyse(e)
    peak = row.offline.peak_displacement_m
    assert 80e-6 < peak < 85e-6
    # the recording is the exact replay of the input timeline the stage saw
    assert np.max(np.abs(e.recorded.displacement - e.offline.displacement)) <= 1e-12 * peak
    for field in ('peak_displacement_m', 'residual_displacement_m', 'loop_width_m'):
        assert abs(getattr(row.node, field) - getattr(row.offline, field)) <= 1e-12 * peak
