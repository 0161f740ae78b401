"""Faults with the real nodes as processes: flood, restart, a second recorder, a full disk."""
from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from bags import rosbags_messages
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import graph
from std_msgs.msg import Float64

from piezo_ros.core import StageParams, names
from piezo_ros.core.bag import read_joint_states, read_topic, recover_bag
from piezo_ros.nodes.rclpy_compat import RCLError

pytestmark = pytest.mark.faults
REPO = Path(__file__).resolve().parents[1]
KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


def node_process(module: str, *params: str, log: Path, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, '-m', f'piezo_ros.nodes.{module}', '--ros-args',
                             *params], cwd=REPO, stdout=open(log, 'w'),
                            stderr=subprocess.STDOUT, env=os.environ.copy(), **kwargs)


def end(proc: subprocess.Popen, sig: int = signal.SIGINT) -> int:
    """Signal proc and wait for it; one still running after 20 s has its threads' stacks
    printed (gdb, where there is one: what it hung in), then is killed."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            if shutil.which('gdb'):
                # py-bt: Python's frames, where its gdb script is installed beside it
                stacks = subprocess.run(['gdb', '-p', str(proc.pid), '-batch', '-iex',
                                         'set auto-load safe-path /', '-ex',
                                         'thread apply all py-bt', '-ex',
                                         'thread apply all bt'], capture_output=True,
                                        text=True, timeout=60).stdout
                print(f'{proc.args} hung 20 s after signal {sig}:\n{stacks}')
            proc.kill()
            proc.wait()
    return proc.returncode


def rss_kib(pid: int) -> int:
    for line in open(f'/proc/{pid}/status'):
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise AssertionError('no VmRSS')


def recorder_follows(node: Node, topics: list[str]) -> bool:
    return all(any(i.node_name == 'piezo_recorder'
                   for i in node.get_subscriptions_info_by_topic(t)) for t in topics)


def counts(bag: Path) -> dict[str, int]:
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count']
            for t in meta['topics_with_message_count']}


def publish_held_back(g, pub, msg, timeout_s: float = 10.0) -> None:
    """Publish on a KEEP_ALL writer, waiting while its history is full of messages the
    readers have not acknowledged (Fast-DDS refuses the write after its blocking time):
    back-pressure, not loss, so the message is sent again until it goes."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            pub.publish(msg)
            return
        except RCLError:
            if time.monotonic() > deadline:
                raise
            g.executor.spin_once(timeout_sec=0.001)


@pytest.mark.realtime
def test_flood_of_commands_keeps_rate_memory_and_records_every_command(tmp_path):
    """10 kHz commands into the 1 kHz stage for 10 s, the commands and the applied ones
    recorded: every command is applied and recorded, and the recording exits 0. The
    commands' publisher is KEEP_ALL (held back by the recorder); applied_commands keeps
    10 000 (a second of the flood) for a reader behind, the margin a loaded host keeps. What
    a KEEP_LAST history overwrites is counted and fails a recording (test_recorder)."""
    bag, rate, seconds = tmp_path / 'flood', 10_000.0, 10.0
    stage = node_process('stage', log=tmp_path / 'stage.log')
    recorder = node_process('recorder', '-p', f'output:={bag}',
                            '-p', 'topics:=[voltage, applied_commands, diagnostics]',
                            log=tmp_path / 'rec.log')
    try:
        with graph() as g:
            node = g.add(Node('flooder', context=g.context))
            diag: list[dict] = []
            node.create_subscription(DiagnosticArray, 'diagnostics', lambda m: diag.extend(
                {kv.key: float(kv.value) for kv in s.values if kv.key != 'scheduling'}
                | {'clock_s': m.header.stamp.sec + m.header.stamp.nanosec * 1e-9}
                for s in m.status if s.name == '/piezo_stage'), 10)  # not the recorder's
            taken: dict[str, str] = {}
            node.create_subscription(DiagnosticArray, 'diagnostics', lambda m: taken.update(
                {kv.key: kv.value for s in m.status if s.name == '/piezo_recorder'
                 for kv in s.values}), 10)
            pub = node.create_publisher(Float64, 'voltage', KEEP_ALL)
            g.wait_for(lambda: recorder_follows(node, ['/voltage', '/applied_commands'])
                       and len(diag) >= 3, timeout_s=30.0, what='stage and recorder')
            before = list(diag)
            n, batch, start = int(rate * seconds), 10, time.perf_counter()
            for i in range(0, n, batch):  # 10 commands every millisecond
                if i == n // 4:  # the queues and histories (applied_commands: 10000) are full
                    rss_start = rss_kib(stage.pid)
                for j in range(i, i + batch):
                    publish_held_back(g, pub, Float64(data=50.0 + 40.0 * np.sin(j * 1e-3)))
                g.executor.spin_once(timeout_sec=0)
                time.sleep(max(0.0, start + (i + batch) / rate - time.perf_counter()))
            assert pub.wait_for_all_acked()
            count = len(diag)
            g.wait_for(lambda: len(diag) >= count + 3, what='diagnostics after the flood')
            after, rss_end = diag[count:], rss_kib(stage.pid)
            # the stage's writer keeps its newest 10000 applied commands until taken

            def last_taken() -> int:
                return int(taken.get(names.last_sequence_key('/applied_commands'), 0))
            try:
                g.wait_for(lambda: last_taken() >= n + 1, timeout_s=120.0,
                           what='the recorder to take the last command')
            except AssertionError as exc:  # say which side stopped short
                raise AssertionError(
                    f'{exc}: the stage published {diag[-1][names.APPLIED_PUBLISHED]:.0f} '
                    f'applied commands, the recorder took them up to sequence {last_taken()}'
                ) from None
    finally:
        end(stage)
        status = end(recorder)
    with open(next(bag.glob('*.mcap')), 'rb') as f:
        lost = json.loads({r.name: r.metadata for r in make_reader(f).iter_metadata()}[
            names.LOSSES_RECORD][names.LOSSES_KEY])
    assert status == 0 and not any(lost.values()), (status, lost)
    # physical time keeps up exactly however many ticks the flood costs (late ticks are
    # caught up): at every tick, before and after, the model is at the last 1 ms grid point
    # at or below the clock reading of that tick
    for m in before + after:
        assert -1e-6 <= m['tick_clock_s'] - m['model_time_s'] < 1e-3 + 1e-6, m
    assert after[-1]['rejected_commands'] == 0 and after[-1]['ticks'] > before[-1]['ticks']
    assert rss_end - rss_start < 5 * 1024  # no growth beyond 5 MiB over the rest of the flood
    recorded = counts(bag)
    assert recorded['/voltage'] == n  # nothing lost by the recorder
    assert after[-1][names.APPLIED_PUBLISHED] == n + 1  # every command applied, and the start
    assert recorded['/applied_commands'] == n + 1 and '/diagnostics' in recorded
    applied = read_joint_states(bag, 'applied_commands')
    assert np.all(np.isfinite(applied.effort)) and np.all(np.diff(applied.stamps_ns) >= 0)


def test_stage_restart_resumes_from_rest_and_recording_continues(tmp_path):
    bag = tmp_path / 'restart'
    recorder = node_process('recorder', '-p', f'output:={bag}', log=tmp_path / 'rec.log')
    stage = node_process('stage', log=tmp_path / 'stage1.log')
    try:
        with graph() as g:
            node = g.add(Node('driver', context=g.context))
            x: list[float] = []
            node.create_subscription(Float64, 'displacement', lambda m: x.append(m.data), 100)
            # KEEP_ALL: after the kill the recorder once took nothing for 0.43 s, and what a
            # depth-10 publisher overwrote meanwhile it rightly counted as lost (exit 1)
            pub = node.create_publisher(Float64, 'voltage', KEEP_ALL)
            x_ss = 0.9 * StageParams().d * 50.0 * 0.5

            def driven() -> bool:
                pub.publish(Float64(data=50.0))
                return bool(x) and x[-1] > x_ss

            g.wait_for(lambda: recorder_follows(node, ['/displacement']), timeout_s=30.0,
                       what='recorder')
            g.wait_for(driven, timeout_s=20.0, what='the first stage moving')
            g.wait_for(lambda: (bag / 'metadata.yaml').is_file()
                       and counts(bag).get('/displacement', 0) > 500, timeout_s=20.0,
                       what='the recorder to have flushed the first stage')
            end(stage, signal.SIGKILL)
            before = len(x)
            stage = node_process('stage', log=tmp_path / 'stage2.log')
            g.wait_for(lambda: 0.0 in x[before:], timeout_s=30.0,
                       what='the second stage, at rest')
            g.wait_for(driven, timeout_s=20.0, what='the second stage moving')
            at_kill = counts(bag)['/displacement']
            g.wait_for(lambda: driven() and counts(bag)['/displacement'] > at_kill + 1500,
                       timeout_s=20.0, what='the recorder to have flushed the second stage')
    finally:
        end(stage)
        assert end(recorder) == 0
    # the live stream showed the new stage at rest (0.0) before it was driven; the bag holds
    # both stages moving, either side of the restart's gap in log time
    recorded = read_topic(bag, 'displacement')
    restart = int(np.argmax(np.diff(recorded.times_ns))) + 1
    assert np.diff(recorded.times_ns)[restart - 1] > 0.2e9
    assert recorded.values[:restart].max() > x_ss
    assert recorded.values[restart:].max() > x_ss and restart + 1000 < recorded.values.size


def test_second_recorder_on_the_same_path_is_refused_and_the_first_bag_intact(tmp_path):
    bag = tmp_path / 'shared'
    first = node_process('recorder', '-p', f'output:={bag}', '-p', 'topics:=[numbers]',
                         log=tmp_path / 'first.log')
    try:
        with graph() as g:
            node = g.add(Node('numbers', context=g.context))
            pub = node.create_publisher(Float64, 'numbers', KEEP_ALL)
            g.wait_for(lambda: recorder_follows(node, ['/numbers']), timeout_s=30.0,
                       what='the first recorder')
            second = subprocess.run([sys.executable, '-m', 'piezo_ros.nodes.recorder',
                                     '--ros-args', '-p', f'output:={bag}'], cwd=REPO,
                                    capture_output=True, text=True, timeout=60)
            for i in range(500):
                pub.publish(Float64(data=float(i)))
            assert pub.wait_for_all_acked()
    finally:
        assert end(first) == 0
    assert second.returncode == 2 and 'exists already, not overwriting' in second.stderr
    assert [m.data for _, m in rosbags_messages(bag)['/numbers']] == [float(i) for i in range(500)]


def _limit_file_size() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))


def fill_until_exit(g, recorder: subprocess.Popen, most: int) -> None:
    """Publish numbers to the recorder as fast as possible until it exits (or `most`)."""
    node = g.add(Node('filler', context=g.context))
    pub = node.create_publisher(Float64, 'numbers', 1000)
    g.wait_for(lambda: recorder_follows(node, ['/numbers']), timeout_s=30.0, what='the recorder')
    i = 0
    while recorder.poll() is None and i < most:
        pub.publish(Float64(data=float(i)))
        i += 1
        if i % 500 == 0:
            g.executor.spin_once(timeout_sec=0.005)
    g.wait_for(lambda: recorder.poll() is not None, timeout_s=30.0, what='its exit')


def test_full_disk_gives_a_clear_error_and_a_readable_bag(tmp_path):
    bag, log = tmp_path / 'full', tmp_path / 'rec.log'
    recorder = node_process('recorder', '-p', f'output:={bag}', '-p', 'topics:=[numbers]',
                            '-p', 'flush_interval_s:=0.1', '-p', 'compression:=none', log=log,
                            preexec_fn=_limit_file_size)
    try:
        with graph() as g:
            fill_until_exit(g, recorder, 200_000)
    finally:
        status = end(recorder)
    text = log.read_text()
    assert status == 1, text[-2000:]
    assert counts(bag) == recover_bag(bag, tmp_path / 'again').counts  # metadata is true
    assert 'failed' in text and ('File too large' in text or 'No space' in text), text[-2000:]
    recovered = recover_bag(bag, tmp_path / 'recovered').counts
    values = [m.data for _, m in rosbags_messages(tmp_path / 'recovered')['/numbers']]
    assert recovered['/numbers'] == len(values) > 0  # the chunks written before the error
    # a readable prefix, in order (the flat-out publisher itself may drop samples)
    assert all(b > a for a, b in zip(values, values[1:]))


@pytest.fixture
def small_disk(tmp_path):
    """A real 2 MiB filesystem (tmpfs), unmounted afterwards."""
    mount = tmp_path / 'disk'
    mount.mkdir()
    proc = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=2m', 'tmpfs', str(mount)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here (needs root): {proc.stderr.strip()}')
    try:
        yield mount
    finally:
        subprocess.run(['umount', '-l', str(mount)], check=False)


def test_a_really_full_disk_exits_non_zero_and_metadata_says_what_is_on_it(
        tmp_path, small_disk):
    bag, log = small_disk / 'full', tmp_path / 'rec.log'
    recorder = node_process('recorder', '-p', f'output:={bag}', '-p', 'topics:=[numbers]',
                            '-p', 'flush_interval_s:=0.1', '-p', 'compression:=none', log=log)
    try:
        with graph() as g:
            fill_until_exit(g, recorder, 400_000)
    finally:
        status = end(recorder)
    text = log.read_text()
    assert status == 1, text[-2000:]
    assert 'No space left on device' in text, text[-2000:]
    on_disk = recover_bag(bag, tmp_path / 'recovered').counts
    assert counts(bag) == on_disk and on_disk['/numbers'] > 1000  # metadata agrees with disk
    values = [m.data for _, m in rosbags_messages(tmp_path / 'recovered')['/numbers']]
    assert all(b > a for a, b in zip(values, values[1:]))
