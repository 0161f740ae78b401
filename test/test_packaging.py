"""The ROS path: `colcon build` of this package gives what `ros2 run piezo_ros ...` needs."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = ('piezo_stage', 'piezo_waveform', 'piezo_recorder')


def test_package_xml_is_valid_format_3():
    package = parse_package(REPO / 'package.xml')
    package.validate()
    assert package.package_format == 3 and package.name == 'piezo_ros'
    assert package.get_build_type() == 'ament_python'
    names = {d.name for d in package.exec_depends}
    assert {'rclpy', 'std_msgs', 'std_srvs', 'rosgraph_msgs'} <= names


def console_scripts() -> list[str]:
    from importlib.metadata import entry_points
    return sorted(e.name for e in entry_points(group='console_scripts')
                  if e.value.startswith('piezo_ros.'))


def test_ros2_run_finds_every_executable_of_the_venv(monkeypatch):
    """`ros2 run piezo_ros X` in the venv (`source .venv/setup.bash`): ros2cli (ros2pkg's
    get_executable_paths) takes the package's prefix from the ament index and lists the
    executable files under <prefix>/lib/piezo_ros; the pip install puts them in bin/ only,
    so `ros2 pkg executables piezo_ros` listed nothing."""
    from ament_index_python.packages import get_package_prefix
    monkeypatch.setenv('AMENT_PREFIX_PATH', sys.prefix)  # as .venv/setup.bash sets it
    prefix = Path(get_package_prefix('piezo_ros'))
    assert prefix == Path(sys.prefix)
    lib = prefix / 'lib' / 'piezo_ros'
    found = sorted(p.name for p in lib.iterdir() if p.is_file() and os.access(p, os.X_OK))
    assert found == console_scripts() and 'piezo_stage' in found
    setup = (prefix / 'setup.bash').read_text()
    assert 'bin/activate' in setup and f'AMENT_PREFIX_PATH="{prefix}' in setup
    proc = subprocess.run([str(lib / 'piezo_stage'), '--help'], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.startswith('usage: ros2 run piezo_ros '
                                                           'piezo_stage'), proc.stderr


@pytest.mark.skipif(shutil.which('ros2') is None,
                    reason='the ROS 2 command line (ros2cli) is not installed; not on PyPI')
def test_ros2_pkg_executables_lists_them():
    proc = subprocess.run(['ros2', 'pkg', 'executables', 'piezo_ros'], capture_output=True,
                          text=True, timeout=60,
                          env=os.environ | {'AMENT_PREFIX_PATH': sys.prefix})
    assert proc.returncode == 0, proc.stderr
    assert sorted(line.split()[1] for line in proc.stdout.splitlines()) == console_scripts()


@pytest.mark.parametrize('executable, parameter', [
    ('piezo_stage', 'rate_hz'), ('piezo_waveform', 'wait_for_subscribers'),
    ('piezo_recorder', 'flush_interval_s'), ('piezo_controller', 'kp')])
def test_help_prints_usage_and_starts_nothing(executable, parameter):
    """--help started a node (under SCHED_FIFO) instead of printing what it takes."""
    proc = subprocess.run([str(Path(sys.prefix) / 'bin' / executable), '--help'],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0 and proc.stderr == '', proc.stderr
    out = proc.stdout
    assert out.startswith(f'usage: ros2 run piezo_ros {executable}')
    assert 'parameters:' in out and f'\n  {parameter} (default ' in out
    assert 'docs/nodes.md' in out and 'running under SCHED_FIFO' not in out + proc.stderr


# keys of ros/rosdistro's rosdep/python.yaml that package.xml uses (read at rosdistro
# commit 8468e88 of 2026-08-22); a ROS package's name (rclpy, std_msgs, ...) resolves from the
# distribution itself
ROSDEP_KEYS = frozenset({'python3-numpy', 'python3-numba', 'python3-scipy', 'python3-yaml',
                         'python3-matplotlib', 'mcap-ros2-support', 'python3-pytest',
                         'python3-hypothesis', 'python3-flake8', 'python3-rosbags-pip'})
ROS_PACKAGES = frozenset({'rclpy', 'std_msgs', 'sensor_msgs', 'std_srvs', 'rcl_interfaces',
                          'builtin_interfaces', 'rosgraph_msgs', 'diagnostic_msgs',
                          'ament_index_python', 'launch', 'launch_ros'})


def test_every_dependency_is_a_rosdep_key_that_exists():
    """`rosdep install` failed on keys rosdistro has not (python3-mcap-pip, python3-lz4)."""
    package = parse_package(REPO / 'package.xml')
    used = {d.name for d in package.build_depends + package.exec_depends
            + package.test_depends}
    assert used - ROS_PACKAGES <= ROSDEP_KEYS, used - ROS_PACKAGES - ROSDEP_KEYS


def test_colcon_build_installs_executables_config_and_marker(tmp_path):
    colcon = Path(sys.executable).with_name('colcon')
    ws = tmp_path / 'ws'
    (ws / 'src').mkdir(parents=True)
    shutil.copytree(REPO, ws / 'src' / 'piezo_ros',
                    ignore=shutil.ignore_patterns('.venv', '.git', 'runs', '__pycache__'))
    env = os.environ | {'AMENT_PREFIX_PATH': sys.prefix}
    subprocess.run([str(colcon), 'build', '--event-handlers', 'console_direct-'], cwd=ws,
                   env=env, check=True, capture_output=True, timeout=300)
    prefix = ws / 'install' / 'piezo_ros'
    for exe in EXECUTABLES:
        assert (prefix / 'lib' / 'piezo_ros' / exe).is_file()
    assert (prefix / 'share' / 'piezo_ros' / 'config' / 'paper_table1.yaml').is_file()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'piezo_ros').is_file()
    # the installed script runs from the install space (here: rejecting a bad parameter)
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    assert (site / 'piezo_ros' / 'nodes' / 'recorder_fastdds.xml').is_file()
    proc = subprocess.run(
        [sys.executable, str(prefix / 'lib' / 'piezo_ros' / 'piezo_stage'),
         '--ros-args', '-p', 'rate_hz:=0.5'],
        env=env | {'PYTHONPATH': str(site)}, cwd=tmp_path, capture_output=True, text=True,
        timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert 'rate_hz out of range' in proc.stderr + proc.stdout


def test_ros2_control_snippet_is_wired_to_the_stage_topics():
    """The URDF snippet for topic_based_ros2_control: the stage's topics, state interfaces
    position/velocity/effort, an effort (voltage) command, and a threshold that sends."""
    import xml.etree.ElementTree as ET

    from piezo_ros.core import names
    root = ET.parse(REPO / 'config' / 'piezo_ros2_control.urdf.xacro').getroot()
    hardware = root.find('ros2_control/hardware')
    assert hardware.find('plugin').text == 'topic_based_ros2_control/TopicBasedSystem'
    params = {p.get('name'): p.text for p in hardware.findall('param')}
    assert params['joint_commands_topic'] == names.JOINT_COMMANDS
    assert params['joint_states_topic'] == names.JOINT_STATES
    assert float(params['trigger_joint_command_threshold']) < 0.0
    macro = root.find('{http://www.ros.org/wiki/xacro}macro/joint')
    assert [c.get('name') for c in macro.findall('command_interface')] == ['effort']
    assert [s.get('name') for s in macro.findall('state_interface')] == [
        'position', 'velocity', 'effort']


@pytest.mark.parametrize('module', ['stage', 'waveform', 'controller'])
def test_the_device_executables_load_no_bag_writer_numba_scipy_or_matplotlib(module):
    """What each start of a node imports is start-up time: the stage loaded mcap's writer
    (0.1 s) only for an exception class, through nodes/spin.py."""
    code = (f'import sys, piezo_ros.nodes.{module}; print(sorted(m for m in ("mcap", "scipy", '
            '"numba", "matplotlib", "piezo_ros.core.bag.writer") if m in sys.modules))')
    out = subprocess.run([sys.executable, '-c', code], cwd=REPO, capture_output=True,
                         text=True, timeout=60, check=True).stdout
    assert out.strip() == '[]'
