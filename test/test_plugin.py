"""The pytest plugin `piezo_ros.testing`, as a user meets it: sample test files run by
pytest itself (pytester, in subprocesses), lockstep determinism, clean teardown, isolation."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy  # noqa: F401  imported before pytester's snapshot of sys.modules, never again
import pytest

from bags import rosbags_messages

pytest_plugins = ['pytester']
REPO = Path(__file__).resolve().parents[1]
EXAMPLE = (REPO / 'examples' / 'test_pi_controller.py').read_text()


@pytest.fixture
def user(pytester, monkeypatch):
    """pytester running the repository's code (the plugin comes by its entry point)."""
    monkeypatch.setenv('PYTHONPATH', str(REPO))
    return pytester


def test_the_readme_controller_example_passes(user):
    user.makepyfile(test_user=EXAMPLE)
    result = user.runpytest_subprocess('-q')
    result.assert_outcomes(passed=1)


def test_the_explicit_opt_in_works_without_the_entry_point(user):
    user.makeconftest("pytest_plugins = ['piezo_ros.testing']")
    user.makepyfile(test_user=EXAMPLE)
    result = user.runpytest_subprocess('-q', '-p', 'no:piezo_ros')
    result.assert_outcomes(passed=1)


def test_a_wrong_controller_fails_with_a_clear_message(user):
    user.makepyfile(test_user=EXAMPLE.replace('ki: float = 3e8', 'ki: float = 0.0') + '''

def test_waiting_for_what_never_comes(sim):
    sim.stage()
    sim.run_until(lambda: False, timeout_s=0.02, what='the stage to reach 20 um')
''')
    result = user.runpytest_subprocess('-q')
    result.assert_outcomes(failed=2)
    result.stdout.fnmatch_lines([
        '*AssertionError: x = *um after 50 ms*',
        '*LockstepError: the stage to reach 20 um was not reached within 0.02 s of simulated '
        'time (t = 0.020000 s)*'])


RECORDED = '''
import os
import numpy as np
from std_msgs.msg import Float64MultiArray

def test_recorded(sim):
    sim.stage(rate_hz=1000.0, joint_names=['x', 'y'], alpha=[0.3, 0.45])
    sim.controller(joint_names=['x', 'y'])
    sim.recorder(['joint_states', 'voltage_commands', 'applied_commands'],
                 name=os.environ['BAG_OUT'])
    targets = sim.node.create_publisher(Float64MultiArray, 'ignored', 10)
    from sensor_msgs.msg import JointState
    refs = sim.node.create_publisher(JointState, 'joint_commands', 10)
    sim.advance(0.005)
    refs.publish(JointState(name=['x', 'y'], position=[15e-6, 25e-6]))
    sim.advance(0.3)
    sim.close_recorders()
'''


def _hog() -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(2)]


def test_two_runs_record_bit_identical_messages_even_under_load(user, tmp_path):
    """A stage and a controller closing the loop over DDS, recorded: the second run, with
    both cores kept busy by other processes, gives the same bytes."""
    user.makepyfile(test_user=RECORDED)
    bags = []
    for run in ('quiet', 'loaded'):
        bag = tmp_path / run
        os.environ['BAG_OUT'] = str(bag)
        hogs = _hog() if run == 'loaded' else []
        try:
            result = user.runpytest_subprocess('-q')
        finally:
            for h in hogs:
                h.kill()
                h.wait()
        result.assert_outcomes(passed=1)
        bags.append(rosbags_messages(bag))
    del os.environ['BAG_OUT']
    quiet, loaded = bags
    assert len(quiet['/joint_states']) == 305  # one per step: nothing skipped or doubled
    assert len(quiet['/voltage_commands']) >= 300
    for topic in quiet:
        assert [(t, _fields(m)) for t, m in quiet[topic]] == \
            [(t, _fields(m)) for t, m in loaded[topic]], topic


def _fields(msg) -> tuple:
    """A decoded message's values (rosbags messages compare by identity)."""
    out = []
    for name in getattr(msg, '__dataclass_fields__', {}):
        value = getattr(msg, name)
        out.append(_fields(value) if hasattr(value, '__dataclass_fields__') else
                   tuple(value.tolist()) if hasattr(value, 'tolist') else
                   tuple(value) if isinstance(value, list) else value)
    return tuple(out)


def test_a_test_that_raises_mid_run_leaves_nothing_behind(user):
    user.makepyfile(test_user='''
import fcntl, os
import rclpy
from piezo_ros.testing.domains import LOCKS
seen = {}

def test_a_raises(sim):
    sim.stage()
    sim.controller()
    sim.advance(0.01)
    seen['domain'] = sim.domain_id
    raise RuntimeError('mid-run')

def test_b_nothing_left():
    assert not rclpy.ok()
    fd = os.open(LOCKS / f"{seen['domain']}.lock", os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # raises if still held
    os.close(fd)

def test_c_starts_clean(sim):
    sim.stage()
    sim.advance(0.01)
    assert sorted(sim.node.get_node_names()) == ['piezo_sim', 'piezo_stage']
''')
    result = user.runpytest_subprocess('-q')
    result.assert_outcomes(passed=2, failed=1)
    result.stdout.fnmatch_lines(['*RuntimeError: mid-run*'])


PARALLEL = '''
import os, time
from pathlib import Path

def test_alone(sim):
    sim.stage()
    me, other = Path(os.environ['SYNC']) / os.environ['WHO'], os.environ['OTHER']
    me.write_text(str(sim.domain_id))
    deadline = time.monotonic() + 60
    while not (me.parent / other).exists():  # both are running now
        assert time.monotonic() < deadline, 'the other run did not start'
        time.sleep(0.01)
    for _ in range(20):
        sim.advance(0.01)
        time.sleep(0.01)  # wall time for the other's discovery traffic to arrive
        assert sorted(sim.node.get_node_names()) == ['piezo_sim', 'piezo_stage']
        assert sim.node.count_publishers('/clock') == 1  # its own sim's alone
    (me.parent / (os.environ['WHO'] + '.done')).write_text('')
    while not (me.parent / (other + '.done')).exists():
        assert time.monotonic() < deadline
        time.sleep(0.01)
'''


def test_parallel_test_processes_do_not_hear_each_other(user, tmp_path):
    """Two pytest processes at once, each with a stage: each sees only its own nodes."""
    path = user.makepyfile(test_parallel=PARALLEL)
    procs = []
    for who, other in (('a', 'b'), ('b', 'a')):
        env = {**os.environ, 'SYNC': str(tmp_path), 'WHO': who, 'OTHER': other,
               'PYTHONPATH': str(REPO)}
        procs.append(subprocess.Popen([sys.executable, '-m', 'pytest', '-q', '-p',
                                       'no:cacheprovider', str(path)], cwd=user.path, env=env,
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True))
    outputs = [p.communicate(timeout=120)[0] for p in procs]
    for p, out in zip(procs, outputs):
        assert p.returncode == 0, out
    assert (tmp_path / 'a').read_text() != (tmp_path / 'b').read_text()


def test_importing_the_plugin_imports_no_rclpy():
    """It loads in every pytest run of the environment: it must cost nothing there."""
    code = 'import sys, piezo_ros.testing; print("rclpy" in sys.modules)'
    out = subprocess.run([sys.executable, '-c', code], cwd=REPO, capture_output=True,
                         text=True, timeout=60, check=True).stdout
    assert out.strip() == 'False'
