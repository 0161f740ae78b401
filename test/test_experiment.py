"""`piezo_experiment` and `piezo_report` as a user runs them: processes, DDS, files."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bags import foxglove_unresolved
from lockstep_bags import record as record_in_lockstep
from mcap.reader import make_reader

from piezo_ros.cli.experiment import ExperimentError, ExperimentRun
from piezo_ros.core import StageParams, replay
from piezo_ros.core.analysis.experiment import load_experiment, timeline
from piezo_ros.core.analysis.report import analyse
from piezo_ros.core.bag import BagWriter, bag_files, read_joint_states
from piezo_ros.core.model.runner import Applied

REPO = Path(__file__).resolve().parents[1]


def read_log_times(bag: Path, topic: str) -> np.ndarray:
    with open(bag_files(bag)[0], 'rb') as stream:
        return np.array([m.log_time for _s, _c, m in make_reader(stream).iter_messages(
            topics=[topic], log_time_order=False)])


def add_topics_of(reader, out: BagWriter) -> None:
    """The topics of the bag an MCAP reader reads, added to out as they were."""
    summary = reader.get_summary()
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        out.add_topic(channel.topic, schema.name, schema.data.decode(),
                      channel.metadata.get('offered_qos_profiles', ''),
                      channel.metadata.get('topic_type_hash', ''))


@pytest.fixture(scope='module')
def one_cycle_bag(tmp_path_factory) -> Path:
    """One 100 V, 1 Hz triangle recorded in lockstep (see lockstep_bags)."""
    return record_in_lockstep(
        tmp_path_factory.mktemp('exp') / 'triangle_100V', {},
        {'shape': 'triangle', 'amplitude': 100.0, 'frequency_hz': 1.0, 'cycles': 1})


@pytest.mark.realtime
def test_piezo_experiment_records_a_cycle_its_replay_equals(tmp_path):
    """piezo_experiment as a user runs it, three processes over DDS in wall time: the bag
    begins at rest and is the model's trajectory of its applied_commands to round-off."""
    out = tmp_path / 'triangle_90V'
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.experiment', '--amplitude',
                           '90', '--cycles', '1', '--out', str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert f'recorded in {out}' in proc.stdout
    check_replay(out, 70e-6, 78e-6)


def test_one_cycle_equals_the_replay_of_its_input_timeline(one_cycle_bag):
    check_replay(one_cycle_bag, 80e-6, 85e-6)


def check_replay(bag: Path, low_m: float, high_m: float) -> None:
    """The recording is the model's trajectory to round-off: the replay of applied_commands
    at the joint_states stamps gives it back; the bag begins at rest before the drive."""
    one_cycle_bag = bag
    e = load_experiment(one_cycle_bag)
    row = analyse(e)
    # the bag begins before the waveform: at rest, ahead of the first command
    applied = read_joint_states(one_cycle_bag, 'applied_commands')
    first_command_ns = applied.stamps_ns[np.flatnonzero(applied.effort[:, 0] != 0.0)[0]]
    states = read_joint_states(one_cycle_bag, 'joint_states')
    assert states.stamps_ns[0] < first_command_ns and states.position[0, 0] == 0.0
    peak = row.offline.peak_displacement_m
    assert low_m < peak < high_m
    # the time origin is the drive's start: the loop's offset at 0 V after cycle 1 and the
    # peak lag are the paper's (about 5.4 um and 14-15 ms), not those of a shifted origin
    assert 5e-6 < row.node.residual_displacement_m < 6e-6 and 0.012 < row.node.peak_lag_s < 0.017
    assert np.max(np.abs(e.recorded.displacement - e.offline.displacement)) <= 1e-12 * peak
    for field in ('peak_displacement_m', 'residual_displacement_m', 'loop_width_m'):
        assert abs(getattr(row.node, field) - getattr(row.offline, field)) <= 1e-12 * peak
    assert row.node.peak_lag_s == row.offline.peak_lag_s


def test_every_schema_the_recorder_wrote_resolves_as_foxglove_looks_it_up(one_cycle_bag):
    with open(bag_files(one_cycle_bag)[0], 'rb') as stream:
        schemas = make_reader(stream).get_summary().schemas.values()
    assert {'sensor_msgs/msg/JointState', 'std_msgs/msg/Float64'} <= {s.name for s in schemas}
    for schema in schemas:
        assert foxglove_unresolved(schema.data.decode()) == [], schema.name


@pytest.mark.parametrize('change', ['alpha', 'b', 'd', 'lost', 'reordered'])
def test_the_replay_comparison_fails_on_a_small_error(one_cycle_bag, change):
    """What the comparison above holds to: a 2 % parameter error or one lost or reordered
    command is far outside it."""
    states = read_joint_states(one_cycle_bag, 'joint_states')
    events = timeline(read_joint_states(one_cycle_bag, 'applied_commands'))
    params = StageParams()
    if change in ('alpha', 'b', 'd'):
        params = params.with_values(**{change: getattr(params, change) * 1.02})
    else:  # a command that changed the voltage, whatever the run recorded around it
        i = next(i for i in range(len(events) // 3, len(events) - 1)
                 if not events[i].rest and not events[i + 1].rest
                 and np.any(events[i].voltage != events[i - 1].voltage)
                 and np.any(events[i].voltage != events[i + 1].voltage))
        if change == 'lost':
            del events[i]
        else:
            events[i], events[i + 1] = (Applied(events[i].t_ns, events[i + 1].voltage),
                                        Applied(events[i + 1].t_ns, events[i].voltage))
    x = replay(params, events, states.stamps_ns).displacement[:, 0]
    assert np.max(np.abs(x - states.position[:, 0])) > 1e-9 * np.max(states.position)


def test_report_writes_figures_and_tables(one_cycle_bag, tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.report', str(one_cycle_bag),
                           '--out', str(tmp_path / 'report')], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = tmp_path / 'report'
    for suffix in ('time', 'loop', 'cycle'):
        png = (report / f'triangle_100V_{suffix}.png').read_bytes()
        assert png.startswith(b'\x89PNG') and len(png) > 10_000
    rows = list(csv.DictReader(open(report / 'results.csv')))
    assert [r['experiment'] for r in rows] == ['triangle_100V']
    assert float(rows[0]['peak_displacement_m_node']) > 80e-6
    assert 'peak displacement' in proc.stdout  # the table is printed


def test_existing_output_is_refused(one_cycle_bag):
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.experiment', '--out',
                           str(one_cycle_bag)], cwd=REPO, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 1 and 'exists already, not overwriting' in proc.stderr


def test_a_node_that_refuses_to_start_is_named_with_its_reason(tmp_path):
    """The stage's own one-line reason, not only 'see logs'."""
    out = tmp_path / 'refused'
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.experiment', '--joint-names',
                           'x', 'x', '--out', str(out)], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('piezo_experiment: stage exited (2) while')
    assert ": invalid parameters: joint_names must be distinct, got ['x', 'x']; see " in lines[0]


def test_report_of_a_bag_without_provenance_says_so(tmp_path):
    from piezo_ros.core.bag import BagWriter
    with BagWriter(tmp_path / 'bare'):
        pass
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.report', str(tmp_path / 'bare'),
                           '--out', str(tmp_path / 'r')], cwd=REPO, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 1 and 'has no parameters of piezo_stage' in proc.stderr


def test_a_recorder_stall_changes_no_number(one_cycle_bag, tmp_path):
    """What a stalled recorder does to a bag: messages received in bursts, topic after topic,
    with log times bunched and out of step with the samples. Pairing by log time mixed ticks
    then; with x and u in one stamped message and the timeline in applied_commands, every
    number is the same."""
    stalled = tmp_path / 'stalled'
    with BagWriter(stalled) as out, open(bag_files(one_cycle_bag)[0], 'rb') as stream:
        reader = make_reader(stream)
        add_topics_of(reader, out)
        for record in reader.iter_metadata():
            out.add_metadata(record.name, record.metadata)
        skew = {'/joint_states': 0, '/applied_commands': 29_000_000}
        for _schema, channel, message in reader.iter_messages():
            window_end = message.log_time - message.log_time % 30_000_000 + 30_000_000
            out.write(channel.topic, message.data, window_end + skew.get(channel.topic, 5))
    states = read_joint_states(stalled, 'joint_states')
    applied = read_joint_states(stalled, 'applied_commands')
    log = {t: read_log_times(stalled, t) for t in ('/joint_states', '/applied_commands')}
    # the stall did reorder: some commands are logged after samples taken later than them
    first_after = np.searchsorted(states.stamps_ns, applied.stamps_ns)
    inside = first_after < states.stamps_ns.size
    assert np.any(log['/applied_commands'][inside]
                  > log['/joint_states'][first_after[inside]])
    original, after = load_experiment(one_cycle_bag), load_experiment(stalled)
    for trace in ('recorded', 'offline'):
        for field in ('time', 'voltage', 'displacement', 'settled'):
            np.testing.assert_array_equal(getattr(getattr(after, trace), field),
                                          getattr(getattr(original, trace), field))
    a, b = analyse(after), analyse(original)
    assert (a.node, a.offline) == (b.node, b.offline)


def test_report_of_a_killed_bag_says_to_recover_it(one_cycle_bag, tmp_path):
    killed = tmp_path / 'killed'
    killed.mkdir()
    data = (one_cycle_bag / f'{one_cycle_bag.name}_0.mcap').read_bytes()
    (killed / 'killed_0.mcap').write_bytes(data[:len(data) * 2 // 3])  # no summary, cut chunk
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.report', str(killed), '--out',
                           str(tmp_path / 'report')], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1 and 'Traceback' not in proc.stderr
    assert 'run piezo_bag_recover' in proc.stderr, proc.stderr
    recovered = tmp_path / 'recovered'
    subprocess.run([sys.executable, '-m', 'piezo_ros.cli.bag_recover', str(killed),
                    str(recovered)], check=True, capture_output=True)
    kept = load_experiment(recovered)  # what was kept is a bag the analysis reads
    # a part of the recording: where the cut falls in it depends on how long the bag ran at
    # rest before the drive began (discovery), so it is held to the whole, not to the cycle
    assert 0.3 < kept.recorded.time[-1] < load_experiment(one_cycle_bag).recorded.time[-1]
    # the timeline is whole up to its last command kept: the recorder may have taken a
    # sample before a command stamped earlier (two topics, two readers), and the cut fell
    # between them
    applied = read_joint_states(recovered, 'applied_commands')
    moves_ns = applied.stamps_ns[np.isnan(applied.position[:, 0])]
    whole = kept.recorded.time <= (moves_ns[-1] - moves_ns[0]) * 1e-9
    assert np.mean(whole) > 0.5
    peak = np.max(kept.recorded.displacement)
    assert np.max(np.abs(kept.recorded.displacement - kept.offline.displacement)[whole]) \
        <= 1e-12 * peak


def test_the_parent_s_death_is_one_request_to_stop_and_never_a_second():
    """The kernel sends the parent-death signal again as each of the parent's threads ends,
    and after a tool's own orderly stop of its nodes: taken as a second request, the
    recorder gave up its backlog and left a bag without its footer. A user's second signal
    is a second request."""
    import signal

    from piezo_ros.nodes.spin import PARENT_DEATH_SIGNAL, StopRequests
    repeats: list[bool] = []
    killed = StopRequests(lambda: repeats.append(True))
    for _ in range(3):  # one for each thread of the parent
        killed.on_parent_death(PARENT_DEATH_SIGNAL)
    assert killed.signals == [PARENT_DEATH_SIGNAL] and not repeats
    stopped = StopRequests(lambda: repeats.append(True))  # the tool's SIGINT, then its end
    stopped.on_signal(signal.SIGINT)
    stopped.on_parent_death(PARENT_DEATH_SIGNAL)
    assert stopped.signals == [signal.SIGINT] and not repeats
    user = StopRequests(lambda: repeats.append(True))
    user.on_signal(signal.SIGINT)
    user.on_signal(signal.SIGINT)
    assert repeats == [True]
    assert not StopRequests()  # no request yet


def test_a_child_gets_the_parent_death_signal_of_its_own_while_the_parent_s_threads_end(
        tmp_path):
    """The handover itself: the parent's main thread (which started the child) ends while
    another of its threads runs, then that one: the child, set up as the node executables
    are (end_with_parent), gets PARENT_DEATH_SIGNAL, not a stop signal, and its requests
    count one."""
    import subprocess
    import sys
    import time

    result = tmp_path / 'result'
    child = (
        'import os, signal, sys, time\n'
        'from piezo_ros.nodes.spin import (PARENT_DEATH_SIGNAL, STOP_SIGNALS, StopRequests,\n'
        '                                  end_with_parent)\n'
        'stop = StopRequests(lambda: sys.exit(3))\n'
        'got = []\n'
        'def death(signum, frame):\n'
        '    got.append(signum)\n'
        '    stop.on_parent_death(signum, frame)\n'
        'for sig in STOP_SIGNALS:\n'
        '    signal.signal(sig, stop.on_signal)\n'
        'signal.signal(PARENT_DEATH_SIGNAL, death)\n'
        'assert end_with_parent()\n'
        'open(sys.argv[1] + ".ready", "w").close()\n'
        'end = time.monotonic() + 20\n'
        'while os.getppid() == int(os.environ.get("PARENT", "0")) or not got:\n'
        '    if time.monotonic() > end: break\n'
        '    time.sleep(0.001)\n'
        'time.sleep(0.2)  # any repeat\n'
        'open(sys.argv[1], "w").write(f"{set(got) == {PARENT_DEATH_SIGNAL}} {stop.signals}")\n')
    parent = (
        'import ctypes, os, subprocess, sys, threading, time\n'
        'threading.Thread(target=time.sleep, args=(1.0,)).start()  # keeps the process\n'
        f'subprocess.Popen([sys.executable, "-c", {child!r}, {str(result)!r}],\n'
        '                 env=os.environ | {"PIEZO_PARENT_PID": str(os.getpid()),\n'
        '                                   "PARENT": str(os.getpid())})\n'
        'end = time.monotonic() + 20\n'
        f'while not os.path.exists({str(result)!r} + ".ready") and time.monotonic() < end:\n'
        '    time.sleep(0.001)\n'
        'ctypes.CDLL(None).pthread_exit(None)  # the main thread alone ends\n')
    proc = subprocess.Popen([sys.executable, '-c', parent], cwd=REPO)
    deadline = time.monotonic() + 30
    while not result.exists() or not result.read_text():
        assert time.monotonic() < deadline, 'no result from the child'
        time.sleep(0.01)
    assert proc.wait(timeout=30) == 0
    from piezo_ros.nodes.spin import PARENT_DEATH_SIGNAL
    assert result.read_text() == f'True [{int(PARENT_DEATH_SIGNAL)}]'


@pytest.mark.parametrize('signum', ['SIGTERM', 'SIGKILL'])
def test_a_terminated_experiment_stops_its_nodes_and_closes_the_bag(tmp_path, signum):
    """SIGTERM (as `kill` or a CI timeout sends) to piezo_experiment: it stops the three
    node processes and says so, and the bag reads back. SIGKILL: the nodes end with it (the
    kernel sends them the parent-death signal), and the recorder closes the bag."""
    import os
    import signal
    import time

    from bags import rosbags_messages

    out = tmp_path / 'terminated'
    proc = subprocess.Popen([sys.executable, '-m', 'piezo_ros.cli.experiment', '--cycles',
                             '100', '--out', str(out)], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    children: list[int] = []

    def running(pid: int) -> bool:  # not ended (a zombie has ended: its parent is gone)
        try:
            return open(f'/proc/{pid}/stat').read().rsplit(')', 1)[1].split()[0] != 'Z'
        except FileNotFoundError:
            return False

    try:
        deadline = time.monotonic() + 60
        # all three started, and the recorder has flushed samples (it does every 0.5 s)
        while len(children) < 3 or sum(f.stat().st_size for f in out.glob('*.mcap')) < 8192:
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            children = [int(c) for c in open(f'/proc/{proc.pid}/task/{proc.pid}/children')
                        .read().split()]
            time.sleep(0.05)
        sig = signal.Signals[signum]
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
        if sig == signal.SIGTERM:
            assert proc.returncode == 128 + signal.SIGTERM, err
            assert 'terminated by SIGTERM; its nodes were stopped' in err
            assert not [c for c in children if running(c)]
        else:
            assert proc.returncode == -signal.SIGKILL
            deadline = time.monotonic() + 30
            while [c for c in children if running(c)]:  # they stop on their own signal
                assert time.monotonic() < deadline, 'the nodes outlived a killed experiment'
                time.sleep(0.05)
        assert len(rosbags_messages(out)['/joint_states']) > 10  # closed: it reads back
    finally:
        for pid in children:  # what the old code left behind
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if proc.poll() is None:
            proc.kill()


class _Lagging(ExperimentRun):
    """An experiment whose recorder reports its progress one message per spin, up to
    `reaches`: the bookkeeping of `_wait_recorded` without the processes."""

    def __init__(self, tmp_path: Path, reaches: int) -> None:
        super().__init__(tmp_path / 'bag', 80.0, 1.0, 1, 1000.0, tmp_path / 'logs')
        self.stage: list[dict[str, str]] = []
        self.recorder: dict[str, str] = {}
        self.spins, self.reaches = 0, reaches

    def _spin(self, what: str, may_end: tuple[str, ...] = ('waveform',)) -> None:
        self.spins += 1
        if self.spins == 3:  # the stage's diagnostics after the tail
            self.stage.append({'samples': '5200', 'applied_published': '4001'})
        taken = min(self.spins * 1000, self.reaches)
        self.recorder.update({'/joint_states last sequence number': str(taken),
                              '/applied_commands last sequence number': str(min(taken, 4001))})


class _Names:
    @staticmethod
    def resolve_topic_name(topic: str) -> str:
        return '/' + topic


def test_the_bag_is_closed_only_once_the_recorder_has_what_the_stage_published(tmp_path):
    """Closing while the recorder is behind lost what the stage's writers still held (a bag
    kept 1001 of about 2400 applied commands, and the experiment said it succeeded)."""
    run = _Lagging(tmp_path, reaches=5200)
    run._wait_recorded(run.stage, run.recorder, _Names())
    assert run.spins == 6  # 5200 samples: the sixth report reaches them
    stuck = _Lagging(tmp_path, reaches=3000)
    stuck.recorded_timeout_s = 0.2
    with pytest.raises(ExperimentError, match=r"the recorder did not get all the stage "
                       r"published within 0.2 s .*'/joint_states': '3000 of 5200', "
                       r"'/applied_commands': '3000 of 4001'"):
        stuck._wait_recorded(stuck.stage, stuck.recorder, _Names())


def test_a_bag_missing_what_the_recorder_counted_lost_is_refused_or_flagged(
        one_cycle_bag, tmp_path):
    """The recorder's count of what never arrived reaches the readers: the report refuses a
    bag whose timeline or samples have holes (its replay and numbers would be wrong without
    a word), and identification says so and falls back to the voltages in joint_states."""
    from piezo_ros.core.bag import BagError
    from piezo_ros.core.identify.data import read_bag

    with open(bag_files(one_cycle_bag)[0], 'rb') as stream:
        records = {r.name: r.metadata for r in make_reader(stream).iter_metadata()}
    # the experiment's own bag: counted, and nothing lost
    assert {k: v for k, v in json.loads(
        records['piezo_recorder_losses']['sent_but_never_received']).items() if v} == {}
    holed, dropped = tmp_path / 'holed', {'/joint_states': 0, '/applied_commands': 0}
    with BagWriter(holed) as out, open(bag_files(one_cycle_bag)[0], 'rb') as stream:
        reader = make_reader(stream)
        add_topics_of(reader, out)
        seen = dict.fromkeys(dropped, 0)
        for _schema, channel, message in reader.iter_messages():
            topic = channel.topic
            if topic in seen:
                seen[topic] += 1
                if 100 <= seen[topic] < 100 + (7 if topic == '/joint_states' else 3):
                    dropped[topic] += 1  # what a KEEP_LAST history overwrote
                    continue
            out.write(topic, message.data, message.log_time)
        for record in reader.iter_metadata():
            out.add_metadata(record.name, record.metadata if record.name !=
                             'piezo_recorder_losses' else {
                                 'sent_but_never_received': json.dumps(dropped),
                                 'not_counted_for_a_while': '[]'})
    states = read_joint_states(holed, 'joint_states')
    assert (states.lost, read_joint_states(holed, 'applied_commands').lost) == (7, 3)
    with pytest.raises(BagError, match=r"the recorder counted messages sent and never "
                       r"received: \{'/joint_states': 7, '/applied_commands': 3\}"):
        load_experiment(holed)
    warnings: list[str] = []
    (record,) = read_bag(holed, warn=warnings.append)
    assert 'counted 7 joint_states samples sent and never received' in warnings[0]
    assert 'applied_commands cannot be replayed exactly: the recorder counted 3' in warnings[1]
    assert record.displacement.size == states.stamps_ns.size
