"""The launch files: what they name exists, and (where launch_ros is) they run.

launch and launch_ros are not on PyPI, so the always-run test reads each file's Node
actions from its syntax: the executables against setup.py's entry points, the parameters
against what each node declares when it is created here."""
from __future__ import annotations

import ast
import importlib
import importlib.util
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest
import yaml
from rclpy.parameter import Parameter
from ros_helpers import graph

REPO = Path(__file__).resolve().parents[1]
LAUNCH = sorted((REPO / 'launch').glob('*.launch.py'))
NODE_CLASSES = {'piezo_stage': ('piezo_ros.nodes.stage', 'PiezoStageNode'),
                'piezo_waveform': ('piezo_ros.nodes.waveform', 'WaveformNode'),
                'piezo_recorder': ('piezo_ros.nodes.recorder', 'RecorderNode'),
                'piezo_controller': ('piezo_ros.nodes.controller', 'ControllerNode')}


def launched_nodes(path: Path) -> list[tuple[str, set[str]]]:
    """(executable, parameter names given in dicts) of each Node(...) call in the file."""
    out = []
    for call in ast.walk(ast.parse(path.read_text(), str(path))):
        if not (isinstance(call, ast.Call) and getattr(call.func, 'id', '') == 'Node'):
            continue
        kw = {k.arg: k.value for k in call.keywords}
        assert ast.literal_eval(kw['package']) == 'piezo_ros', path.name
        names: set[str] = set()
        for item in getattr(kw.get('parameters'), 'elts', []):
            if isinstance(item, ast.Dict):
                names |= {ast.literal_eval(k) for k in item.keys}
        out.append((ast.literal_eval(kw['executable']), names))
    return out


def declared_parameters(executable: str, tmp_path: Path) -> set[str]:
    module, cls = NODE_CLASSES[executable]
    with graph() as g:
        extra = [Parameter('output', value=str(tmp_path / 'bag'))] \
            if executable == 'piezo_recorder' else []
        node_class = getattr(importlib.import_module(module), cls)
        node = g.add(node_class(context=g.context, parameter_overrides=extra))
        declared = {p for p in node._parameters}
        if hasattr(node, 'close'):
            node.close()
    return declared


def test_there_are_the_four_launch_files_and_they_compile():
    assert [p.name for p in LAUNCH] == ['closed_loop.launch.py', 'paper_experiment.launch.py',
                                        'stage.launch.py', 'xyz_stage.launch.py']
    for path in LAUNCH:
        compile(path.read_text(), str(path), 'exec')
        assert 'def generate_launch_description()' in path.read_text()


@pytest.mark.parametrize('path', LAUNCH, ids=lambda p: p.name)
def test_a_launch_file_names_only_executables_and_parameters_that_exist(path, tmp_path):
    scripts = {e.name: e.value for e in entry_points(group='console_scripts')}
    nodes = launched_nodes(path)
    assert nodes, path.name
    for executable, params in nodes:
        assert executable in scripts, executable
        module, _ = NODE_CLASSES[executable]
        assert scripts[executable] == f'{module}:main'
        unknown = params - declared_parameters(executable, tmp_path)
        assert not unknown, f'{path.name}: {executable} declares no {sorted(unknown)}'


def test_the_launch_files_and_their_default_params_file_are_installed():
    share = Path(sys.prefix) / 'share' / 'piezo_ros'
    assert sorted(p.name for p in (share / 'launch').glob('*.launch.py')) == [
        p.name for p in LAUNCH]
    table1 = yaml.safe_load((share / 'config' / 'paper_table1.yaml').read_text())
    assert table1['/**']['ros__parameters']['alpha'] == 0.38


NO_LAUNCH_ROS = pytest.mark.skipif(
    importlib.util.find_spec('launch_ros') is None,
    reason='launch_ros is not installed (it is not on PyPI; a ROS install has it)')
# `ros2 launch FILE ARGS...` in a process of its own (signals in its main thread)
RUN = """
import sys
from launch import LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
service = LaunchService()
service.include_launch_description(IncludeLaunchDescription(
    PythonLaunchDescriptionSource(sys.argv[1]),
    launch_arguments=[a.split(':=', 1) for a in sys.argv[2:]]))
sys.exit(service.run())
"""


def launch(path: Path, *arguments: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, '-c', RUN, str(path), *arguments],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@NO_LAUNCH_ROS
def test_the_paper_experiment_runs_under_ros2_launch_and_closes_its_bag(tmp_path):
    """As `ros2 launch piezo_ros paper_experiment.launch.py amplitude:=80.0 cycles:=1`: it
    ends by itself when the waveform is done, with the bag closed."""
    bag = tmp_path / 'bag'
    proc = launch(REPO / 'launch' / 'paper_experiment.launch.py', 'amplitude:=80.0',
                  'cycles:=1', f'output:={bag}')
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out[-2000:]
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts['/voltage'] > 900 and counts['/joint_states'] > 900


@NO_LAUNCH_ROS
@pytest.mark.parametrize('name, arguments, joints', [
    ('stage.launch.py', ['rate_hz:=500.0'], ['piezo']),
    ('xyz_stage.launch.py', [], ['x', 'y', 'z']),
    ('closed_loop.launch.py', [], ['piezo'])])
def test_a_stage_launch_file_brings_up_the_stage_until_interrupted(name, arguments, joints):
    import signal

    from sensor_msgs.msg import JointState
    proc = launch(REPO / 'launch' / name, *arguments)
    try:
        with graph() as g:
            node = g.add(importlib.import_module('rclpy.node').Node('launch_probe',
                                                                    context=g.context))
            heard: list[list[str]] = []
            node.create_subscription(JointState, 'joint_states',
                                     lambda m: heard.append(list(m.name)), 10)
            g.wait_for(lambda: bool(heard), timeout_s=30.0, what=f'{name}: joint_states')
            assert heard[-1] == joints
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out[-2000:]
