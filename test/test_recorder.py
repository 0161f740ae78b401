"""The recorder over real DDS: in-process graphs and as a killed or stopped process."""
from __future__ import annotations

import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from bags import mcap_messages, rosbags_messages
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import graph
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from piezo_ros.core.bag import BagError, BagWriter, read_topic, recover_bag
from piezo_ros.nodes.rclpy_compat import RCLError
from piezo_ros.nodes.recorder import RecorderNode
from piezo_ros.nodes.stage import PiezoStageNode
from piezo_ros.nodes.waveform import WaveformNode

REPO = Path(__file__).resolve().parents[1]
KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


def meta(bag: Path) -> dict:
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def counts_in_metadata(bag: Path) -> dict[str, int]:
    return {t['topic_metadata']['name']: t['message_count']
            for t in meta(bag)['topics_with_message_count']}


def recorder(g, bag: Path, **params) -> RecorderNode:
    overrides = [Parameter('output', value=str(bag))]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return g.add(RecorderNode(context=g.context, parameter_overrides=overrides))


def test_every_node_serves_its_services_under_its_own_name(tmp_path):
    """`ros2 service call /stop` reached the recorder and closed its bag when the user meant
    the waveform: each node's services are private to it."""
    with graph() as g:
        nodes = [g.add(PiezoStageNode(context=g.context)), g.add(WaveformNode(
            context=g.context, parameter_overrides=[Parameter('autostart', value=False)])),
            recorder(g, tmp_path / 'bag')]
        wanted = {'/piezo_stage/reset', '/piezo_waveform/start', '/piezo_waveform/stop',
                  '/piezo_recorder/stop'}

        def triggers() -> dict[str, list[str]]:
            return {n.get_name(): sorted(name for name, types in
                                         n.get_service_names_and_types_by_node(
                                             n.get_name(), '/')
                                         if types == ['std_srvs/srv/Trigger'])
                    for n in nodes}
        g.wait_for(lambda: set(sum(triggers().values(), [])) == wanted, what='the services')
        assert triggers() == {'piezo_stage': ['/piezo_stage/reset'],
                              'piezo_waveform': ['/piezo_waveform/start', '/piezo_waveform/stop'],
                              'piezo_recorder': ['/piezo_recorder/stop']}


def test_records_stage_and_waveform_with_provenance(tmp_path):
    bag = tmp_path / 'run'
    topics = ['voltage', 'joint_states', 'applied_commands', 'displacement', 'waveform_done',
              '/parameter_events']
    with graph() as g:
        rate = [Parameter('rate_hz', value=200.0)]
        stage = g.add(PiezoStageNode(context=g.context, parameter_overrides=rate))
        wave = g.add(WaveformNode(context=g.context, parameter_overrides=rate + [
            Parameter('autostart', value=False), Parameter('cycles', value=1),
            Parameter('frequency_hz', value=2.0)]))
        rec = recorder(g, bag, topics=topics)
        g.wait_for(lambda: rec.recording >= {'/voltage', '/displacement', '/joint_states',
                                             '/applied_commands', '/parameter_events'},
                   what='recorder subscriptions')
        g.wait_for(lambda: rec.provenance == {'piezo_stage', 'piezo_waveform'},
                   what='provenance records')
        probe = g.add(Node('rec_probe', context=g.context))
        heard: list[float] = []  # an independent subscriber, for what the waveform sent
        probe.create_subscription(Float64, 'voltage', lambda m: heard.append(m.data), 1000)
        reports: list[dict[str, str]] = []
        probe.create_subscription(DiagnosticArray, 'diagnostics', lambda m: reports.extend(
            {'message': s.message, **{v.key: v.value for v in s.values}}
            for s in m.status if s.name == '/piezo_recorder'), 10)
        voltage = next(p for p in wave.publishers if p.topic_name == '/voltage')
        g.wait_for(lambda: voltage.get_subscription_count() >= 3,  # stage, recorder, probe
                   what='the waveform matched by its subscribers')
        client = AsyncParameterClient(probe, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=5.0)
        g.wait_future(client.set_parameters([Parameter('alpha', value=0.39)]))
        start = probe.create_client(Trigger, '/piezo_waveform/start')
        assert start.wait_for_service(timeout_sec=5.0)
        g.wait_future(start.call_async(Trigger.Request()))
        g.wait_for(lambda: wave.done, what='one waveform cycle')
        g.wait_for(lambda: rec.received.get('/waveform_done', 0) >= 1
                   and bool(heard) and heard[-1] == 0.0 and rec.received['/voltage'] >= len(heard),
                   what='done signal and the final value')
        rec.close()
        received = rec.received
        g.wait_for(lambda: reports and reports[-1]['message'] == 'closed',
                   what='diagnostics of the closed recording')
        del stage
    assert counts_in_metadata(bag) == received
    assert {k.removesuffix(' written'): int(v) for k, v in reports[-1].items()
            if k.endswith(' written')} == received
    assert {k.removesuffix(' received'): int(v) for k, v in reports[-1].items()
            if k.endswith(' received')} == received
    # 0.5 s at 200 Hz, then the final value: all that was sent, however many ticks the host
    # let the waveform have
    assert received['/voltage'] == len(heard) > 50
    via_rosbags = rosbags_messages(bag)
    assert {t: len(v) for t, v in via_rosbags.items() if t != '/parameter_events'} == {
        t: n for t, n in received.items() if t != '/parameter_events'}
    via_mcap = mcap_messages(bag / 'run_0.mcap')
    assert {t: len(v) for t, v in via_mcap.items()} == received
    events = [m for _, m in via_mcap['/parameter_events'] if m.node == '/piezo_stage']
    assert any(p.name == 'alpha' and p.value.double_value == 0.39
               for e in events for p in e.changed_parameters)
    volts = read_topic(bag, 'voltage')
    assert volts.values.max() == pytest.approx(80.0, abs=2.0) and volts.values[-1] == 0.0
    with open(bag / 'run_0.mcap', 'rb') as f:
        records = {r.name: r.metadata for r in make_reader(f).iter_metadata()}
    assert records['parameters:piezo_stage']['alpha'] == '0.38'  # as at the start
    assert records['parameters:piezo_waveform']['cycles'] == '1'
    assert 'piezo_recorder' in records
    assert meta(bag)['topics_with_message_count'][0]['topic_metadata']['type_description_hash'] \
        .startswith('RIHS01_')


def test_existing_output_refused_and_left_intact(tmp_path):
    bag = tmp_path / 'taken'
    bag.mkdir()
    (bag / 'metadata.yaml').write_text('precious')
    with graph() as g:
        with pytest.raises(BagError, match='exists already, not overwriting'):
            RecorderNode(context=g.context,
                         parameter_overrides=[Parameter('output', value=str(bag))])
    assert (bag / 'metadata.yaml').read_text() == 'precious'
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.nodes.recorder', '--ros-args',
                           '-p', f'output:={bag}'], capture_output=True, text=True, timeout=60,
                          cwd=REPO)
    assert proc.returncode == 2 and 'exists already, not overwriting' in proc.stderr
    blocked = tmp_path / 'file'
    blocked.write_text('')
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.nodes.recorder', '--ros-args',
                           '-p', f'output:={blocked}/bag'], capture_output=True, text=True,
                          timeout=60, cwd=REPO)
    assert proc.returncode == 2 and 'cannot create bag directory' in proc.stderr


def test_split_by_size_loses_nothing(tmp_path):
    bag = tmp_path / 'split'
    n = 3000
    with graph() as g:
        rec = recorder(g, bag, topics=['numbers'], max_bag_size_bytes=16_000)
        node = g.add(Node('numbers_pub', context=g.context))
        pub = node.create_publisher(Float64, 'numbers', KEEP_ALL)
        g.wait_for(lambda: pub.get_subscription_count() > 0 and '/numbers' in rec.recording,
                   what='recorder')
        for i in range(n):
            pub.publish(Float64(data=float(i)))
        g.wait_for(lambda: rec.received.get('/numbers') == n, what=f'{n} messages')
        rec.close()
    files = sorted(bag.glob('*.mcap'))
    assert len(files) >= 2
    assert [m.data for _, m in rosbags_messages(bag)['/numbers']] == [float(i) for i in range(n)]


class RecorderProcess:
    """`piezo_recorder` as a subprocess, fed by a KEEP_ALL reliable publisher in the test."""

    def __init__(self, g, bag: Path, *params: str, qos: QoSProfile = KEEP_ALL) -> None:
        args = [sys.executable, '-m', 'piezo_ros.nodes.recorder', '--ros-args', '-p',
                f'output:={bag}', '-p', 'topics:=[flood]', *params]
        self.proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env=os.environ.copy())
        self.node = g.add(Node('flood_pub', context=g.context))
        self.pub = self.node.create_publisher(Float64, 'flood', qos)
        self.status: dict[str, str] = {}
        self.node.create_subscription(DiagnosticArray, 'diagnostics', lambda m: self.status.update(
            {kv.key: kv.value for s in m.status if s.name == '/piezo_recorder'
             for kv in s.values}), 10)
        self.g = g

    def wait_subscribed(self) -> None:
        """Until the recorder's reader has matched the publisher: the publisher's own count
        comes first, and what it sends before the reader's side is dropped, uncounted."""
        def up() -> bool:
            assert self.proc.poll() is None, self.proc.stdout.read()
            return self.pub.get_subscription_count() > 0 and int(
                self.status.get('/flood publishers', 0)) > 0
        self.g.wait_for(up, timeout_s=30.0, what='recorder process, its reader matched')

    def publish(self, n: int, rate_hz: float | None = None) -> int:
        """Publish 0 .. n-1; where the recorder holds the publisher back (a full KEEP_ALL
        history times out), publish the same value again. Returns those retries."""
        start, retries = time.perf_counter(), 0
        for i in range(n):
            if rate_hz:
                while time.perf_counter() - start < i / rate_hz:
                    pass
            while True:
                try:
                    self.pub.publish(Float64(data=float(i)))
                    break
                except RCLError:
                    retries += 1
        assert self.pub.wait_for_all_acked()
        return retries

    def stop(self, sig: int) -> str:
        self.proc.send_signal(sig)
        out, _ = self.proc.communicate(timeout=30)
        return out

    def kill_if_running(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def record(self, n: int, sig: int = signal.SIGINT) -> str:
        """Once the recorder has subscribed, publish 0 .. n-1 and stop it with sig: its
        output. It is killed if it is still running after that, whatever happened."""
        try:
            self.wait_subscribed()
            self.publish(n)
            return self.stop(sig)
        finally:
            self.kill_if_running()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGQUIT])
def test_signal_gives_a_complete_bag(tmp_path, sig):
    bag = tmp_path / 'stopped'
    with graph() as g:
        rec = RecorderProcess(g, bag)
        out = rec.record(2000, sig)
    assert rec.proc.returncode == 0, out
    assert 'messages per topic: /flood: 2000' in out
    assert counts_in_metadata(bag) == {'/flood': 2000}
    assert [m.data for _, m in rosbags_messages(bag)['/flood']] == [float(i) for i in range(2000)]


def test_a_reliable_topic_is_not_thinned_when_the_publisher_outruns_the_recorder(tmp_path):
    """As fast as a publisher can, into a recorder with a small queue: a reliable reader
    that keeps only the last 100 would drop the oldest unread whenever the recorder waits
    for its writer, and nothing would say so. It keeps all: the publisher is held back."""
    bag, n = tmp_path / 'outrun', 40_000
    with graph() as g:
        rec = RecorderProcess(g, bag, '-p', 'qos_depth:=100')
        out = rec.record(n)
    assert rec.proc.returncode == 0, out
    assert [m.data for _, m in rosbags_messages(bag)['/flood']] == [float(i) for i in range(n)]


def test_what_a_keep_last_publisher_overwrote_is_counted_and_fails_the_recording(tmp_path):
    """A reliable KEEP_LAST publisher (depth 10, rclpy's usual) as fast as it can: its
    history overwrites what the recorder has not taken yet, and DDS tells no reader: the
    gaps in the writer's sequence numbers are counted exactly, logged, kept in the bag's
    metadata, and the exit status is 1."""
    bag, n = tmp_path / 'overwritten', 40_000
    with graph() as g:
        rec = RecorderProcess(g, bag, qos=QoSProfile(depth=10))
        out = rec.record(n)  # publish waits until the last ten are acknowledged
    values = [m.data for _, m in rosbags_messages(bag)['/flood']]
    lost = n - len(values)
    assert lost > 0, 'the publisher never outran the recorder: nothing tested'
    assert values == sorted(values) and values[-1] == n - 1 and len(set(values)) == len(values)
    assert rec.proc.returncode == 1, out
    assert f"sent but never received, by the gaps in each publisher's sequence numbers: " \
        f"{{'/flood': {lost}}}" in out
    with open(next(bag.glob('*.mcap')), 'rb') as f:
        records = {r.name: r.metadata for r in make_reader(f).iter_metadata()}
    assert records['piezo_recorder_losses'] == {
        'sent_but_never_received': f'{{"/flood": {lost}}}', 'not_counted_for_a_while': '[]'}


def test_a_publisher_restarted_or_joined_is_not_a_loss(tmp_path):
    """A new publisher numbers from 1 again, and two publishers interleave their numbers:
    neither may count as a loss. While a topic has several publishers its losses are not
    counted, and the log says so."""
    bag = tmp_path / 'writers'
    with graph() as g:
        rec = RecorderProcess(g, bag)
        try:
            rec.wait_subscribed()
            rec.publish(500)
            rec.node.destroy_publisher(rec.pub)  # a restart: a new writer, numbers from 1
            rec.pub = rec.node.create_publisher(Float64, 'flood', KEEP_ALL)
            g.wait_for(lambda: rec.pub.get_subscription_count() > 0, 30.0, 'the new writer')
            rec.publish(300)
            second = rec.node.create_publisher(Float64, 'flood', KEEP_ALL)
            g.wait_for(lambda: second.get_subscription_count() > 0, 30.0, 'a second writer')
            for i in range(100):
                rec.pub.publish(Float64(data=float(1000 + i)))
                second.publish(Float64(data=float(2000 + i)))
            assert rec.pub.wait_for_all_acked() and second.wait_for_all_acked()
            out = rec.stop(signal.SIGINT)
        finally:
            rec.kill_if_running()
    assert rec.proc.returncode == 0, out
    assert counts_in_metadata(bag) == {'/flood': 1000}
    assert "losses not counted on ['/flood'] while it had several publishers" in out


HELD_IN_DDS = """
import sys
from piezo_ros.nodes.fastdds import RECORDER, use_profile
if sys.argv[1] == 'bounded':
    use_profile(RECORDER)
import rclpy
from std_msgs.msg import Float64
from piezo_ros.nodes.rclpy_compat import RCLError, take
from test_recorder import KEEP_ALL
rclpy.init()
node = rclpy.create_node('held_in_dds')
sub = node.create_subscription(Float64, 'held', lambda m: None, KEEP_ALL, raw=True)
pub = node.create_publisher(Float64, 'held', KEEP_ALL)
while pub.get_subscription_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.01)
sent = 0
try:  # until the reader is full and then the publisher's own history
    while sent < 100_000:
        pub.publish(Float64(data=float(sent)))
        sent += 1
except RCLError:
    pass
taken = 0
while take(sub) is not None:
    taken += 1
print(sent, taken)
"""


def test_the_recorder_executable_bounds_what_waits_in_its_dds_readers():
    """What a reader holds untaken is lost at a kill: the executable keeps it to 1000
    messages a topic (Fast DDS's default: 5000), and the publisher is held back after."""
    def held(how: str) -> list[int]:
        proc = subprocess.run([sys.executable, '-c', HELD_IN_DDS, how], cwd=REPO,
                              capture_output=True, text=True, timeout=60,
                              env=os.environ | {'PYTHONPATH': f'{REPO}:{REPO / "test"}'})
        assert proc.returncode == 0, proc.stderr
        return [int(v) for v in proc.stdout.split()]
    sent, taken = held('bounded')
    assert taken == 1000 and sent > taken
    assert held('default')[1] == 5000


def test_a_profiles_file_of_the_users_own_is_left_alone():
    from piezo_ros.nodes.fastdds import RECORDER, use_profile
    for env in ({'FASTRTPS_DEFAULT_PROFILES_FILE': 'mine.xml'},
                {'FASTDDS_DEFAULT_PROFILES_FILE': 'mine.xml'},
                {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}):
        before = dict(env)
        assert not use_profile(RECORDER, env)
        assert env == before
    env = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_dynamic_cpp'}
    assert use_profile(RECORDER, env)
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(RECORDER)


def test_sigkill_leaves_readable_chunks_and_recovers(tmp_path):
    bag = tmp_path / 'killed'
    with graph() as g:
        rec = RecorderProcess(g, bag, '-p', 'flush_interval_s:=0.2')
        try:
            rec.wait_subscribed()
            rec.publish(1000)
            g.wait_for(lambda: meta(bag)['message_count'] == 1000, what='a flush of all 1000')
            rec.publish(50)  # into the open chunk: what a kill may lose
            rec.proc.kill()
            rec.proc.wait()
        finally:
            rec.kill_if_running()
    assert rec.proc.returncode == -signal.SIGKILL
    counts = recover_bag(bag, tmp_path / 'recovered').counts
    assert 1000 <= counts['/flood'] <= 1050
    cli = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.bag_recover', str(bag),
                          str(tmp_path / 'again')], capture_output=True, text=True, cwd=REPO)
    assert cli.returncode == 0 and f"/flood: {counts['/flood']} messages" in cli.stdout
    values = [m.data for _, m in rosbags_messages(tmp_path / 'recovered')['/flood']]
    assert values[:1000] == [float(i) for i in range(1000)]


def test_flood_10khz_for_5s_recorded_without_loss(tmp_path):
    bag = tmp_path / 'flood'
    n = 50_000
    with graph() as g:
        rec = RecorderProcess(g, bag)
        try:
            rec.wait_subscribed()
            rec.publish(n, rate_hz=10_000.0)
            out = rec.stop(signal.SIGINT)
        finally:
            rec.kill_if_running()
    assert f'/flood: {n}' in out, out
    assert counts_in_metadata(bag) == {'/flood': n}
    data = read_topic(bag, 'flood')
    assert data.values.tolist() == [float(i) for i in range(n)]


@pytest.mark.realtime
def test_all_topics_follows_new_topics_and_stop_service_closes(tmp_path, capfd):
    """About real time: a topic that appears is followed within two discovery periods
    (0.1 s) of the graph showing it, and the closing log says when."""
    bag = tmp_path / 'all'
    with graph() as g:
        rec = recorder(g, bag, all_topics=True)
        node = g.add(Node('late_pub', context=g.context))
        pub = node.create_publisher(Float64, 'appears_later', KEEP_ALL)
        g.wait_for(lambda: rec.count_publishers('/appears_later') > 0, what='the graph')
        shown = time.monotonic()
        g.wait_for(lambda: '/appears_later' in rec.recording, what='the new topic followed')
        assert time.monotonic() - shown <= 0.2
        for i in range(10):
            pub.publish(Float64(data=float(i)))
        g.wait_for(lambda: rec.received['/appears_later'] == 10, what='10 messages')
        stop = node.create_client(Trigger, '/piezo_recorder/stop')
        assert stop.wait_for_service(timeout_sec=5.0)
        response = g.wait_future(stop.call_async(Trigger.Request()))
        assert response.success and rec.finished.done()
    assert read_topic(bag, 'appears_later').values.tolist() == [float(i) for i in range(10)]
    assert '/rosout' in counts_in_metadata(bag)
    assert re.search(r'subscribed after the start: .*/appears_later at \d+\.\d\d s',
                     capfd.readouterr().err)


def test_duration_ends_the_recording(tmp_path):
    bag = tmp_path / 'timed'
    with graph() as g:
        rec = recorder(g, bag, duration_s=0.3)
        g.wait_for(rec.finished.done, what='duration_s to pass')
    assert (bag / 'metadata.yaml').is_file() and (bag / 'timed_0.mcap').is_file()
    with open(bag / 'timed_0.mcap', 'rb') as f:
        assert make_reader(f).get_summary() is not None  # closed properly, with a summary


@pytest.mark.parametrize('params, reason', [
    (['topics:=[voltage, "bad name!"]'], 'topics:'), (['duration_s:=-1.0'], 'duration_s'),
    (['compression:=gzip'], 'compression must be one of')])
def test_bad_startup_parameters_are_refused_before_the_bag_exists(tmp_path, params, reason):
    bag = tmp_path / 'never'
    args = [sys.executable, '-m', 'piezo_ros.nodes.recorder', '--ros-args', '-p',
            f'output:={bag}']
    for p in params:
        args += ['-p', p]
    proc = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and reason in proc.stderr, proc.stderr
    assert 'Traceback' not in proc.stderr and not bag.exists()


class BrokenWriter(BagWriter):
    """A BagWriter that fails with an unexpected exception (not OSError) at message 500."""

    def write(self, topic, data, log_time_ns, publish_time_ns=None) -> None:
        if sum(self.counts.values()) == 500:
            raise TypeError('an unexpected bug')
        super().write(topic, data, log_time_ns, publish_time_ns)


class StuckDisk(BagWriter):
    """A BagWriter whose flushes never return while `stuck` is set."""

    stuck = threading.Event()
    entered = threading.Event()

    def flush(self) -> None:
        self.entered.set()
        while self.stuck.is_set():
            time.sleep(0.01)
        super().flush()


def test_an_unexpected_error_in_the_writing_thread_is_reported_and_counted(
        tmp_path, monkeypatch):
    monkeypatch.setattr('piezo_ros.nodes.recorder.BagWriter', BrokenWriter)
    bag = tmp_path / 'broken'
    with graph() as g:
        rec = recorder(g, bag, topics=['numbers'])
        node = g.add(Node('numbers', context=g.context))
        pub = node.create_publisher(Float64, 'numbers', KEEP_ALL)
        g.wait_for(lambda: '/numbers' in rec.recording and pub.get_subscription_count() > 0,
                   what='the recorder')
        for i in range(2000):
            pub.publish(Float64(data=float(i)))
        g.wait_for(lambda: rec.received.get('/numbers') == 2000, what='2000 messages')
        rec.close()
    assert rec.exit_status == 1
    assert rec.finished.result() == {'/numbers': 500}  # what was written, not received
    assert counts_in_metadata(bag) == {'/numbers': 500}
    values = [m.data for _, m in rosbags_messages(bag)['/numbers']]
    assert values == [float(i) for i in range(500)]


def stuck_recorder(g, bag: Path, close_timeout_s: float) -> RecorderNode:
    """A recorder that has taken 100 messages and whose writing thread is stuck in a flush."""
    rec = recorder(g, bag, topics=['numbers'], close_timeout_s=close_timeout_s,
                   flush_interval_s=0.05)
    node = g.add(Node('numbers', context=g.context))
    pub = node.create_publisher(Float64, 'numbers', KEEP_ALL)
    g.wait_for(lambda: '/numbers' in rec.recording and pub.get_subscription_count() > 0,
               what='the recorder')
    for i in range(100):
        pub.publish(Float64(data=float(i)))
    g.wait_for(lambda: rec.received.get('/numbers') == 100, what='100 messages')
    g.wait_for(StuckDisk.entered.is_set, what='the writing thread stuck in a flush')
    return rec


@pytest.mark.parametrize('how', ['timeout', 'second signal'])
def test_close_waits_for_a_stuck_disk_only_so_long(tmp_path, monkeypatch, how):
    monkeypatch.setattr('piezo_ros.nodes.recorder.BagWriter', StuckDisk)
    StuckDisk.stuck.set()
    StuckDisk.entered.clear()
    try:
        with graph() as g:
            rec = stuck_recorder(g, tmp_path / 'stuck', 0.5 if how == 'timeout' else 600.0)
            if how == 'second signal':
                threading.Timer(0.3, rec.abandon).start()  # what spin.run does on it
            start = time.monotonic()
            rec.close()
            assert time.monotonic() - start < 5.0
    finally:
        StuckDisk.stuck.clear()
    assert rec.exit_status == 1


class SlowDisk(BagWriter):
    """Writes about 5000 messages/s at most: slower than an 8 kHz producer."""

    def write(self, *args, **kwargs) -> None:
        time.sleep(2e-4)
        super().write(*args, **kwargs)


@pytest.mark.realtime
def test_a_kill_under_a_load_that_outruns_the_writer_loses_at_most_the_flush_interval(
        tmp_path):
    """A SIGKILL's view of the bag: the directory copied as it is, after 3 s of 8 kHz into a
    writer that cannot keep up, log time = receive time as the recorder stamps it (after
    waiting for room). The copy
    holds every message but those of the last flush interval (0.5 s), give or take the
    time a flush takes."""
    from piezo_ros.core.bag import BackgroundWriter, message_definition
    writer = SlowDisk(tmp_path / 'slow')
    writer.open()
    bag = BackgroundWriter(writer, flush_interval_s=0.5)
    bag.add_topic('/numbers', 'std_msgs/msg/Float64', message_definition('std_msgs/msg/Float64'))
    start, sent = time.monotonic(), []
    while time.monotonic() - start < 3.0:
        for _ in range(8):  # 8 per millisecond
            bag.make_room()  # as the recorder does before it stamps a message
            sent.append(time.monotonic_ns())
            bag.write('/numbers', b'\x00\x01\x00\x00' + struct.pack('<d', float(len(sent) - 1)),
                      sent[-1])
        time.sleep(1e-3)
    killed_ns = time.monotonic_ns()
    snapshot = tmp_path / 'snapshot'
    snapshot.mkdir()
    for f in (tmp_path / 'slow').iterdir():  # the writer's thread goes on meanwhile
        try:
            shutil.copy2(f, snapshot / f.name)
        except FileNotFoundError:  # a metadata .tmp renamed away since: as a kill after it
            pass
    bag.close()
    recovered = rosbags_messages(recover_bag(snapshot, tmp_path / 'recovered') and
                                 tmp_path / 'recovered')['/numbers']
    assert counts_in_metadata(snapshot)['/numbers'] <= len(recovered)  # metadata is true
    assert [m.data for _, m in recovered] == [float(i) for i in range(len(recovered))]
    # what is missing came in within the last flush interval (0.5 s; nothing missing: the
    # first message not kept is none, as if sent at the kill)
    first_missing_ns = sent[len(recovered)] if len(recovered) < len(sent) else killed_ns
    assert killed_ns - first_missing_ns <= (0.5 + 0.1) * 1e9
    assert bag.waited_s > 0.3  # the producer was held back, the backlog did not grow


def test_a_best_effort_publisher_is_recorded(tmp_path):
    from rclpy.qos import qos_profile_sensor_data
    bag = tmp_path / 'sensor'
    with graph() as g:
        rec = recorder(g, bag, topics=['sensor'])
        node = g.add(Node('sensor', context=g.context))
        pub = node.create_publisher(Float64, 'sensor', qos_profile_sensor_data)
        g.wait_for(lambda: '/sensor' in rec.recording and pub.get_subscription_count() > 0,
                   what='the recorder matching a best-effort publisher')
        for i in range(200):
            pub.publish(Float64(data=float(i)))
            g.executor.spin_once(timeout_sec=0.0)
        g.wait_for(lambda: rec.received.get('/sensor', 0) == 200, what='200 messages')
        rec.close()
    values = [m.data for _, m in rosbags_messages(bag)['/sensor']]
    assert values == [float(i) for i in range(200)]
    assert 'reliability: 2' in meta(bag)['topics_with_message_count'][0]['topic_metadata'][
        'offered_qos_profiles']  # offered best effort, as recorded


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_a_best_effort_publisher_joining_a_reliable_recording_is_recorded(tmp_path, executor):
    """Both publishers' messages, each once (rosbag2 #830 / #802 record only the first's):
    the reliable one's are heard by both readers from the second's arrival on. Repeated
    payloads, and the same payload from both at once, are distinct messages and stay."""
    from rclpy.qos import qos_profile_sensor_data
    bag = tmp_path / 'mixed'
    with graph(executor=executor) as g:
        rec = recorder(g, bag, topics=['mixed'])
        node = g.add(Node('mixed', context=g.context))
        reliable = node.create_publisher(Float64, 'mixed', KEEP_ALL)
        g.wait_for(lambda: '/mixed' in rec.recording and reliable.get_subscription_count(),
                   what='a reliable recording')
        sent = {'reliable': [float(i) for i in range(20)], 'best effort': []}
        for value in sent['reliable']:
            reliable.publish(Float64(data=value))
        sensor = node.create_publisher(Float64, 'mixed', qos_profile_sensor_data)
        g.wait_for(lambda: '/mixed' in rec.mixed and sensor.get_subscription_count() == 1
                   and reliable.get_subscription_count() == 2,
                   what='the best-effort publisher matched by a second reader')
        for i in range(300):
            for pub, who, value in ((reliable, 'reliable', 1000.0 + i % 7),
                                    (sensor, 'best effort', 1000.0 + i % 5)):
                pub.publish(Float64(data=value))
                sent[who].append(value)
            g.executor.spin_once(timeout_sec=0.0)
        total = sum(len(v) for v in sent.values())
        g.wait_for(lambda: rec.received.get('/mixed', 0) >= total
                   and rec.mixed['/mixed'] >= 300, what=f'{total} messages')
        rec.close()
    assert rec.exit_status == 0 and rec.received['/mixed'] == total
    assert rec.mixed['/mixed'] == 300  # the reliable publisher's, each heard twice
    recorded = [m.data for _, m in rosbags_messages(bag)['/mixed']]
    assert sorted(recorded) == sorted(sent['reliable'] + sent['best effort'])
    assert recorded[:20] == sent['reliable'][:20]
