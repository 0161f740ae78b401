"""The `piezo_stage` executable as a separate process, over DDS, on wall time."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from ros_helpers import fifo_allowed, graph
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from piezo_ros.core import StageParams

REPO = Path(__file__).resolve().parents[1]


def stage_command() -> list[str]:
    exe = Path(sys.executable).with_name('piezo_stage')
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'piezo_ros.nodes.stage']


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_process_settles_to_the_static_gain_and_stops_cleanly(sig):
    outputs = ['--ros-args', '-p', 'outputs:=[displacement, hysteresis, applied_voltage]']
    proc = subprocess.Popen(stage_command() + outputs, cwd=REPO, stdout=subprocess.PIPE,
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
                return (last.get('applied_voltage') == 50.0 and 'hysteresis' in last and abs(
                    last['displacement'] - (d * 50.0 - last['hysteresis'])) < 1e-4 * d * 50.0)

            g.wait_for(settled, timeout_s=20.0, what='a settled displacement')
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert 'Traceback' not in out


def policies(pid: int) -> set[tuple[int, int]]:
    """(policy, priority) of every thread of a process."""
    out = set()
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            out.add((os.sched_getscheduler(int(tid)), os.sched_getparam(int(tid)).sched_priority))
        except ProcessLookupError:
            pass
    return out


def run_until_publishing(command: list[str]) -> tuple[set[tuple[int, int]], str, int, str]:
    """Start a stage, wait for its displacement and diagnostics over DDS, note its threads'
    scheduling and the one it reports, stop it."""
    proc = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=os.environ.copy())
    try:
        with graph() as g:
            node = g.add(Node('scheduling_probe', context=g.context))
            x: list[float] = []
            node.create_subscription(Float64, 'displacement', lambda m: x.append(m.data), 10)
            reported: list[str] = []
            node.create_subscription(DiagnosticArray, 'diagnostics', lambda m: reported.extend(
                kv.value for s in m.status if s.name == '/piezo_stage'
                for kv in s.values if kv.key == 'scheduling'), 10)
            g.wait_for(lambda: len(x) > 10 and reported, timeout_s=30.0,
                       what='the stage publishing')
            seen = policies(proc.pid)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    return seen, reported[-1], proc.returncode, out


@pytest.mark.skipif(not fifo_allowed(), reason='SCHED_FIFO is not allowed here (no CAP_SYS_NICE '
                    'or rtprio limit); the fallback is tested below')
def test_stage_runs_every_thread_under_fifo_by_default_and_normally_on_request():
    seen, reported, rc, out = run_until_publishing(stage_command())
    assert rc == 0 and seen == {(os.SCHED_FIFO, 50)}, out
    assert 'running under SCHED_FIFO priority 50' in out and reported == 'SCHED_FIFO 50'
    seen, reported, rc, out = run_until_publishing(
        stage_command() + ['--ros-args', '-p', 'realtime_priority:=0'])
    assert rc == 0 and {policy for policy, _ in seen} == {os.SCHED_OTHER}, out
    assert 'SCHED_FIFO' not in out and reported == 'normal'


def test_stage_without_the_privilege_warns_and_runs_with_normal_scheduling():
    # without CAP_SYS_NICE (and with root's default rtprio limit of 0) SCHED_FIFO is refused
    drop = ['setpriv', '--bounding-set', '-sys_nice'] if fifo_allowed() else []
    seen, reported, rc, out = run_until_publishing(drop + stage_command())
    assert rc == 0 and {policy for policy, _ in seen} == {os.SCHED_OTHER}, out
    assert reported == 'normal'
    assert 'could not run under SCHED_FIFO priority 50 (Operation not permitted)' in out


@pytest.mark.parametrize('value, reason', [('150', 'out of range'), ('5.0', "expecting type")])
def test_invalid_realtime_priority_exits_with_a_clear_message(value, reason):
    proc = subprocess.run(stage_command() + ['--ros-args', '-p', f'realtime_priority:={value}'],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and 'realtime_priority' in proc.stderr
    assert reason in proc.stderr, proc.stderr


@pytest.mark.parametrize('module', ['stage', 'waveform', 'recorder', 'controller'])
@pytest.mark.parametrize('content', ['piezo_stage:\n  ros__parameters:\n    m: [1.0\n  x: : :\n',
                                     None])
def test_a_malformed_or_missing_params_file_exits_with_one_line(tmp_path, module, content):
    path = tmp_path / 'params.yaml'
    if content is not None:
        path.write_text(content)
    proc = subprocess.run([sys.executable, '-m', f'piezo_ros.nodes.{module}', '--ros-args',
                           '--params-file', str(path), '-p', f'output:={tmp_path / "bag"}'],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr
    fatal = [line for line in proc.stderr.splitlines() if 'FATAL' in line]
    assert len(fatal) == 1 and "Couldn't parse params file" in fatal[0]
    assert not (tmp_path / 'bag').exists()


@pytest.mark.parametrize('args, reason', [(['--frequency-hz', '0'], 'frequency_hz must be > 0'),
                                          (['--amplitude', '1.0e+308'], 'amplitude must be'),
                                          (['--cycles', '0'], 'cycles must be >= 1'),
                                          (['--rate-hz', '1e6'], 'rate_hz must be in'),
                                          (['--amplitude', '200'], "the waveform spans [0, 200] "
                                           "V, beyond the stage's voltage limits [-30, 150] V"),
                                          (['--amplitude', '-40'], 'spans [-40, 0] V'),
                                          (['--amplitude', '80', '--params-file', 'LIMITS'],
                                           "beyond the stage's voltage limits [-10, 60] V"),
                                          (['--params-file', 'BROKEN'], 'not a ROS parameter'),
                                          (['--waveform-params', 'BROKEN'],
                                           'not a piezo_waveform parameter file (ParserError'),
                                          (['--waveform-params', 'HIGH'], 'spans [0, 200] V')])
def test_piezo_experiment_refuses_bad_arguments_in_one_line(tmp_path, args, reason):
    """Before any node starts; a waveform the amplifier would clip too (per-joint limits
    from a parameter file, the narrowest counting)."""
    (tmp_path / 'LIMITS').write_text('/**:\n  ros__parameters:\n    voltage_min: -10.0\n'
                                     'piezo_stage:\n  ros__parameters:\n'
                                     '    joint_names: [a, b]\n    voltage_max: [150.0, 60.0]\n')
    (tmp_path / 'BROKEN').write_text('piezo_stage:\n  ros__parameters: [\n')
    (tmp_path / 'HIGH').write_text('piezo_waveform:\n  ros__parameters:\n    shape: steps\n'
                                   '    levels: [0.0, 200.0]\n    cycles: 1\n')
    args = [str(tmp_path / a) if a in ('LIMITS', 'BROKEN', 'HIGH') else a for a in args]
    proc = subprocess.run([sys.executable, '-m', 'piezo_ros.cli.experiment', *args, '--out',
                           str(tmp_path / 'x')], cwd=REPO, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and reason in proc.stderr.splitlines()[-1], proc.stderr
    assert 'Traceback' not in proc.stderr and not (tmp_path / 'x').exists()


def test_the_executable_ticks_on_the_model_grid_through_rate_and_sim_time_changes():
    """The executable's loop ticks the stage itself (not an rclpy timer, see
    PiezoStageNode.tick_externally): each sample on the model's grid, a new rate_hz from the
    next step, and use_sim_time set at run time hands the ticks back to /clock (before,
    the old timer kept its next call on the wall clock, and the stage stopped)."""
    proc = subprocess.Popen(stage_command() + [
        '--ros-args', '-p', 'rate_hz:=500.0', '-p', 'outputs:=[joint_states]', '-p',
        'realtime_priority:=0'], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, env=os.environ.copy())
    try:
        with graph() as g:
            node = g.add(Node('tick_probe', context=g.context))
            stamps: list[int] = []
            node.create_subscription(JointState, 'joint_states', lambda m: stamps.append(
                m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec), 1000)
            client = AsyncParameterClient(node, 'piezo_stage')

            def alive(condition):
                def check() -> bool:
                    assert proc.poll() is None, proc.stdout.read()
                    return condition()
                return check

            g.wait_for(alive(lambda: len(stamps) > 100 and client.services_are_ready()),
                       timeout_s=30.0, what='the stage process')
            periods = {b - a for a, b in zip(stamps[1:], stamps[2:])}
            assert periods and all(p % 2_000_000 == 0 for p in periods), periods
            assert min(periods) == 2_000_000
            results = g.wait_future(client.set_parameters([Parameter('rate_hz', value=250.0)]))
            assert results.results[0].successful
            first = len(stamps)
            g.wait_for(alive(lambda: len(stamps) > first + 50), what='ticks at 250 Hz')
            later = {b - a for a, b in zip(stamps[first + 2:], stamps[first + 3:])}
            assert all(p % 4_000_000 == 0 for p in later) and min(later) == 4_000_000, later
            clock = node.create_publisher(Clock, '/clock', 10)
            results = g.wait_future(client.set_parameters([Parameter('use_sim_time', value=True)]))
            assert results.results[0].successful
            g.wait_for(alive(lambda: clock.get_subscription_count() > 0),
                       what='the stage subscribed to /clock')
            sim_ns = [1_000_000_000_000 + k * 4_000_000 for k in range(40)]
            seen = len(stamps)
            for before, t_ns in zip([None] + sim_ns, sim_ns):
                msg = Clock()
                msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
                clock.publish(msg)
                if before is not None:  # a timer on sim time may fire at the next /clock
                    g.wait_for(alive(lambda: len(stamps) > seen and stamps[-1] >= before),
                               what=f'a sample stamped at the sim time {before} ns')
            after = stamps[seen:]  # on the /clock steps, strictly increasing, keeping up
            assert set(after) <= set(sim_ns) and after == sorted(set(after)), after
            assert after[-1] >= sim_ns[-2]
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
