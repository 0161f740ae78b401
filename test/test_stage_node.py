"""The stage node over real DDS topics, created in-process (no launch)."""
from __future__ import annotations

import math
import subprocess
from contextlib import contextmanager
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile
from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock
from ros_helpers import StateLog, graph
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger
from reference import reference_held
from waves import paper_triangle

from piezo_ros.core import StageParams, replay, simulate
from piezo_ros.core.model.runner import Applied
from piezo_ros.nodes.stage import APPLIED_QOS, PiezoStageNode

REPO = Path(__file__).resolve().parents[1]
T0_NS = 10_000_000_000
P_NS = 1_000_000


class Probe:
    """A test node that commands the stage, drives /clock and records the outputs."""

    def __init__(self, g, node_name: str = 'probe') -> None:
        from rclpy.node import Node
        self.node = g.add(Node(node_name, context=g.context))
        self.g = g
        self.voltage = self.node.create_publisher(Float64, 'voltage', 10)
        self.voltages = self.node.create_publisher(Float64MultiArray, 'voltage_commands', 10)
        self.joint_commands = self.node.create_publisher(JointState, 'joint_commands', 10)
        self.clock = self.node.create_publisher(Clock, '/clock', QoSProfile(depth=10))
        self.states, self.applied = StateLog(), StateLog()
        self.node.create_subscription(JointState, 'joint_states', self.states, 100)
        self.node.create_subscription(JointState, 'applied_commands', self.applied, APPLIED_QOS)
        self.displacement: list[float] = []
        self.node.create_subscription(Float64, 'displacement',
                                      lambda m: self.displacement.append(m.data), 100)

    def connected(self) -> None:
        self.g.wait_for(lambda: self.voltage.get_subscription_count() > 0
                        and self.voltages.get_subscription_count() > 0
                        and self.joint_commands.get_subscription_count() > 0
                        and self.node.count_publishers('joint_states') > 0
                        and self.node.count_publishers('displacement') > 0, what='discovery')

    def tick(self, t_ns: int) -> None:
        """Publish a clock time and wait for the stage's joint_states for it."""
        n = len(self.states)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.clock.publish(msg)
        self.g.wait_for(lambda: len(self.states) > n and len(self.displacement) > n,
                        what=f'stage output at {t_ns} ns')

    def command(self, stage: PiezoStageNode, value: float) -> None:
        """Publish a voltage and wait until the stage has it queued."""
        self.send(stage, self.voltage, Float64(data=value))

    def send(self, stage: PiezoStageNode, pub, msg) -> None:
        """Publish a command and wait until the stage has queued or refused it."""
        def handled() -> int:
            return stage.runner.pending + stage.commands.rejected + sum(stage.counts.values())
        before = handled()
        pub.publish(msg)
        self.g.wait_for(lambda: handled() > before,
                        what='command delivery')


def sim_stage(g, **overrides) -> PiezoStageNode:
    params = [Parameter('use_sim_time', value=True)]
    params += [Parameter(k, value=v) for k, v in overrides.items()]
    return g.add(PiezoStageNode(context=g.context, parameter_overrides=params))


@contextmanager
def started(**overrides):
    """A sim-time stage and a probe, connected, the model started at rest at T0."""
    with graph() as g:
        stage = sim_stage(g, **overrides)
        probe = Probe(g)
        probe.connected()
        probe.tick(T0_NS)
        yield g, stage, probe


def run_sim(u: np.ndarray) -> list[float]:
    with started() as (_g, stage, probe):
        for k, value in enumerate(u):
            probe.command(stage, value)
            probe.tick(T0_NS + (k + 1) * P_NS)
        assert probe.displacement == probe.states.x()
        return probe.states.x()


def test_sim_time_output_equals_offline_model_and_is_bit_identical_twice():
    u = paper_triangle(80.0, 1e-2)[:60] * 1.0  # 0 -> 48 V ramp and beyond, 60 ticks
    first = run_sim(u)
    offline = simulate(np.append(u, 0.0), 1e-3).displacement
    assert first[0] == 0.0
    np.testing.assert_allclose(first[1:], offline[1:len(u) + 1], rtol=0,
                               atol=1e-12 * np.max(np.abs(offline)))
    assert run_sim(u) == first  # bit-identical on a second run


def test_late_clock_is_caught_up_exactly():
    with started() as (g, stage, probe):
        probe.command(stage, 60.0)
        probe.tick(T0_NS + 25 * P_NS)  # 25 steps in one tick
        expected = simulate(np.full(26, 60.0), 1e-3).displacement[25]
        assert probe.states.x()[-1] == pytest.approx(expected, rel=1e-12)
        assert stage.runner.t_ns == T0_NS + 25 * P_NS


def test_clock_backwards_holds_state():
    with started() as (g, stage, probe):
        probe.command(stage, 50.0)
        probe.tick(T0_NS + 20 * P_NS)
        held = probe.states.x()[-1]
        back = T0_NS - 1_000 * P_NS
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(back, 1_000_000_000)
        probe.clock.publish(msg)  # rcl re-arms the timer one period after a backwards jump
        g.wait_for(lambda: stage.get_clock().now().nanoseconds == back, what='clock reset')
        probe.tick(back + P_NS)
        assert stage.runner.time_jumps_back == 1
        assert probe.states.x()[-1] == held
        probe.tick(back + 2 * P_NS)
        assert probe.states.x()[-1] > held  # resumed from the held state


def test_bad_commands_rejected_or_clamped_and_output_stays_finite():
    with started(voltage_min=-10.0, voltage_max=120.0) as (g, stage, probe):
        probe.command(stage, 40.0)
        probe.tick(T0_NS + P_NS)
        for bad in (math.nan, math.inf, -math.inf):
            probe.voltage.publish(Float64(data=bad))
        g.wait_for(lambda: stage.commands.rejected == 3, what='rejections')
        probe.tick(T0_NS + 2 * P_NS)
        assert probe.states.u()[-1] == 40.0  # last valid command held
        for k, (value, expected) in enumerate(((1e308, 120.0), (-1e308, -10.0))):
            probe.command(stage, value)
            probe.tick(T0_NS + (3 + k) * P_NS)
            assert probe.states.u()[-1] == expected
        assert stage.commands.clamped == 2
        assert all(math.isfinite(v) for rows in (probe.states.position, probe.states.velocity,
                                                 probe.states.effort) for r in rows for v in r)


def test_reset_service_returns_to_rest():
    with started() as (g, stage, probe):
        probe.command(stage, 90.0)
        probe.tick(T0_NS + 30 * P_NS)
        assert probe.states.x()[-1] > 0.0
        client = probe.node.create_client(Trigger, '/piezo_stage/reset')
        assert client.wait_for_service(timeout_sec=5.0)
        response = g.wait_future(client.call_async(Trigger.Request()))
        assert response.success
        probe.tick(T0_NS + 31 * P_NS)
        assert (probe.states.position[-1], probe.states.velocity[-1],
                probe.states.effort[-1]) == ([0.0], [0.0], [0.0])
        assert probe.applied.position[-1] == [0.0]  # the return to rest is on the timeline


def set_params(g, client, **values):
    future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    return g.wait_future(future).results


def test_parameters_set_and_rejected_through_a_parameter_client():
    with graph() as g:
        stage = sim_stage(g)
        probe = Probe(g)
        client = AsyncParameterClient(probe.node, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=5.0)
        [ok] = set_params(g, client, alpha=0.4)
        assert ok.successful and stage.runner.stage.params[0].alpha == 0.4
        for change, reason in (({'m': -1.0}, 'm must be > 0'), ({'b': -2.0}, 'b must be >= 0'),
                               ({'d': math.nan}, 'd must be finite'),
                               ({'voltage_min': 200.0}, 'voltage_min must be < voltage_max'),
                               ({'beta': 0.001}, 'beta must be >= |gamma|')):
            [result] = set_params(g, client, **change)
            assert not result.successful and reason in result.reason, result.reason
        [rate] = set_params(g, client, rate_hz=1e6)
        assert not rate.successful
        [wrong_type] = set_params(g, client, k='stiff')
        assert not wrong_type.successful
        assert stage.runner.stage.params == (StageParams(alpha=0.4),)  # nothing half-applied
        values = g.wait_future(client.get_parameters(['m', 'voltage_min'])).values
        assert [v.double_value for v in values] == [2.17, -30.0]
        assert values[0].type == ParameterType.PARAMETER_DOUBLE


def test_numbers_stay_doubles_whatever_their_yaml_type_and_a_string_is_explained():
    """`ros2 param set /piezo_stage alpha 1` sends an integer, `... b 1e308` the string
    '1e308' (YAML 1.1): the first is stored as the double it means, the second refused with
    how to write it."""
    with graph() as g:
        stage = sim_stage(g, alpha=1, k=[250000])  # integers at start-up too
        probe = Probe(g)
        client = AsyncParameterClient(probe.node, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=5.0)
        [alpha, k] = g.wait_future(client.get_parameters(['alpha', 'k'])).values
        assert (alpha.type, alpha.double_value) == (ParameterType.PARAMETER_DOUBLE, 1.0)
        assert (k.type, list(k.double_array_value)) == (
            ParameterType.PARAMETER_DOUBLE_ARRAY, [250000.0])
        results = set_params(g, client, alpha=0, rate_hz=500, kp=3)
        assert all(r.successful for r in results), results
        values = g.wait_future(client.get_parameters(['alpha', 'rate_hz', 'kp'])).values
        assert [(v.type, v.double_value) for v in values] == [
            (ParameterType.PARAMETER_DOUBLE, 0.0), (ParameterType.PARAMETER_DOUBLE, 500.0),
            (ParameterType.PARAMETER_DOUBLE, 3.0)]
        assert stage.runner.period_ns == 2_000_000
        for name in ('b', 'rate_hz'):
            [refused] = set_params(g, client, **{name: '1e308'})
            assert not refused.successful
            assert refused.reason == (f"{name} arrived as the string '1e308': ROS reads "
                                      'parameters as YAML 1.1, where a float needs a dot '
                                      '(write 1.0e+308)')
        assert stage.get_parameter('b').value == StageParams().b


def test_live_change_takes_effect_on_next_tick_and_keeps_state():
    with started() as (g, stage, probe):
        client = AsyncParameterClient(probe.node, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=5.0)
        probe.command(stage, 50.0)
        probe.tick(T0_NS + 400 * P_NS)  # settled
        settled = probe.states.x()[-1]
        before = stage.runner.stage.state
        results = set_params(g, client, d=2 * StageParams().d, rate_hz=2000.0)
        assert all(r.successful for r in results)
        assert stage.runner.stage.state.x == before.x  # state kept across the change
        assert stage.runner.period_ns == 500_000
        probe.tick(T0_NS + 800 * P_NS)
        # z is unchanged by the new d until the voltage moves, so x -> 2 d u - z
        assert probe.states.x()[-1] == pytest.approx(
            2 * StageParams().d * 50.0 - before.z, rel=1e-6)
        assert probe.states.x()[-1] > 1.9 * settled


@pytest.mark.parametrize('shipped', ['paper_table1.yaml', 'fitted'])
def test_a_shipped_or_fitted_params_file_reaches_a_stage_in_any_namespace(tmp_path, shipped):
    """config/ files and piezo_identify's output use the /** wildcard, as reusable ROS
    parameter files do: keyed `piezo_stage:`, a stage started in /left kept its defaults
    without a word."""
    from piezo_ros.core.identify.report import params_yaml
    if shipped == 'fitted':
        class Fitted:
            params = StageParams(alpha=0.2, k=2.5e5)
        path = tmp_path / 'fitted.yaml'
        path.write_text(params_yaml([Fitted()], None, ['a recording']))
    else:
        path = tmp_path / shipped
        path.write_text((REPO / 'config' / shipped).read_text().replace('0.38', '0.2'))
    with graph(['--ros-args', '-r', '__ns:=/left', '--params-file', str(path)]) as g:
        stage = g.add(PiezoStageNode(context=g.context))
        assert stage.get_namespace() == '/left'
        assert stage.runner.stage.params[0].alpha == 0.2


def test_a_fitted_real_stage_file_runs_on_the_stage_as_offline(tmp_path):
    """piezo_identify's file of a real stage's model (Bouc-Wen with creep, a quadratic term
    and a sensor offset; and Prandtl-Ishlinskii stops) loaded by a sim-time stage: its
    joint_states, across DDS, are the offline model's to round-off of the range."""
    from piezo_ros.core.identify.report import params_yaml
    creeping = StageParams(alpha=0.5, beta=0.01, gamma=0.004, d_quadratic=2e-10,
                           sensor_offset=-1.2e-6, creep_gains=(4e-8, 1e-7),
                           creep_time_constants_s=(0.005, 0.05))
    plays = StageParams(d=1.1e-6, sensor_offset=3e-7, creep_gains=(5e-8,),
                        creep_time_constants_s=(0.01,), hysteresis='prandtl_ishlinskii',
                        pi_thresholds=(3.0, 12.0, 30.0), pi_weights=(1e-7, 2e-7, 1e-7))
    u = np.concatenate([np.linspace(0.0, 90.0, 25), np.linspace(90.0, 20.0, 15)])
    for p in (creeping, plays):
        path = tmp_path / f'{p.hysteresis}.yaml'
        path.write_text(params_yaml([p], None, ['a recording']))
        args = ['--ros-args', '--params-file', str(path), '-p', 'use_sim_time:=true']
        with graph(args) as g:
            stage = g.add(PiezoStageNode(context=g.context))
            assert stage.runner.stage.params == (p,)
            probe = Probe(g)
            probe.connected()
            probe.tick(T0_NS)
            for k, value in enumerate(u):
                probe.command(stage, value)
                probe.tick(T0_NS + (k + 1) * P_NS)
            offline = simulate(np.append(u, 0.0), 1e-3, p).displacement
            published = np.array(probe.states.x())
            scale = np.ptp(offline)
            assert np.max(np.abs(published - offline)) <= 1e-12 * scale
            assert published[0] == pytest.approx(p.sensor_offset, abs=1e-15)


def test_params_file_is_loaded(tmp_path):
    """A file of non-default values, per-joint arrays included: ignoring it fails."""
    config = tmp_path / 'stage.yaml'
    config.write_text("piezo_stage:\n  ros__parameters:\n    joint_names: ['x', 'y']\n"
                      "    rate_hz: 2500.0\n    alpha: [0.36, 0.41]\n    k: 2.5e+5\n"
                      "    voltage_max: [100.0, 120.0]\n")
    with graph(['--ros-args', '--params-file', str(config)]) as g:
        stage = g.add(PiezoStageNode(context=g.context))
        assert stage.runner.stage.params == (StageParams(alpha=0.36, k=2.5e5),
                                             StageParams(alpha=0.41, k=2.5e5))
        assert stage.runner.period_ns == 400_000
        assert stage.commands.voltage_max.tolist() == [100.0, 120.0]
        assert stage.commands.joint_names == ('x', 'y')


def test_invalid_startup_parameters_exit_with_a_clear_message():
    proc = subprocess.run(
        [sys.executable, '-m', 'piezo_ros.nodes.stage', '--ros-args', '-p', 'm:=-1.0'],
        cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "invalid parameters: joint 'piezo': m must be > 0" in proc.stderr + proc.stdout
    assert 'Traceback' not in proc.stderr


def test_a_node_refused_at_construction_leaves_nothing_in_the_graph():
    """In a test's process: a node left half made keeps its /clock subscription (and its
    name on /rosout) until the garbage collector finds it, for each of the four nodes."""
    from rclpy.node import Node

    from piezo_ros.core import ParameterError
    from piezo_ros.nodes.controller import ControllerNode
    from piezo_ros.nodes.recorder import RecorderNode
    from piezo_ros.nodes.waveform import WaveformNode

    with graph() as g:
        probe = g.add(Node('probe', context=g.context))
        for cls, bad in ((PiezoStageNode, Parameter('alpha', value=[0.3, 0.4])),
                         (ControllerNode, Parameter('stale_periods', value=0)),
                         (WaveformNode, Parameter('amplitude', value=math.nan)),
                         (RecorderNode, Parameter('topics', value=['a b']))):
            with pytest.raises(ParameterError):
                cls(context=g.context,
                    parameter_overrides=[Parameter('use_sim_time', value=True), bad])
            left = [i.node_name for i in probe.get_subscriptions_info_by_topic('/clock')]
            assert left == [], cls.__name__


def test_paused_clock_freezes_the_stage():
    with started() as (g, stage, probe):
        probe.command(stage, 70.0)
        probe.tick(T0_NS + P_NS)
        n = len(probe.states)
        deadline = time.monotonic() + 0.5  # a wall-clock pause of /clock: nothing may happen
        while time.monotonic() < deadline:
            g.executor.spin_once(timeout_sec=0.01)
        assert len(probe.states) == n
        assert stage.runner.t_ns == T0_NS + P_NS
        probe.tick(T0_NS + 2 * P_NS)
        expected = simulate(np.full(3, 70.0), 1e-3).displacement
        np.testing.assert_allclose(probe.states.x()[-2:], expected[1:3], rtol=1e-12)


XYZ = ['x', 'y', 'z']
ALPHAS = [0.36, 0.38, 0.40]


def xyz_voltages(n: int) -> np.ndarray:
    """Different voltages per joint, with reversals and a step."""
    k = np.arange(n)
    return np.stack([paper_triangle(80.0, 1e-2)[:n], 30.0 + 20.0 * np.sin(k / 5.0),
                     np.where(k < n // 2, 90.0, 10.0)], axis=1)


def run_xyz(u: np.ndarray) -> StateLog:
    with started(joint_names=XYZ, alpha=ALPHAS) as (_g, stage, probe):
        for k, row in enumerate(u):
            probe.send(stage, probe.voltages, Float64MultiArray(data=row.tolist()))
            probe.tick(T0_NS + (k + 1) * P_NS)
        return probe.states


def test_three_joints_match_three_single_joint_references_and_rerun_bit_identically():
    u = xyz_voltages(40)
    states = run_xyz(u)
    assert states.names[-1] == XYZ
    assert states.stamps == [T0_NS + k * P_NS for k in range(len(u) + 1)]  # model time
    x = np.array(states.position)
    for j, alpha in enumerate(ALPHAS):
        ref = reference_held(np.append(u[:, j], 0.0), 1e-3, StageParams(alpha=alpha))
        np.testing.assert_allclose(x[1:, j], ref[1:len(u) + 1], rtol=0,
                                   atol=1e-9 * np.max(np.abs(ref)))
    np.testing.assert_array_equal(np.array(states.effort)[1:], u)
    again = run_xyz(u)
    assert (again.stamps, again.position, again.velocity, again.effort) == (
        states.stamps, states.position, states.velocity, states.effort)


def test_commands_refused_whole_keep_every_joint_s_voltage():
    with started(joint_names=XYZ) as (g, stage, probe):
        probe.send(stage, probe.voltages, Float64MultiArray(data=[10.0, 20.0, 30.0]))
        probe.tick(T0_NS + P_NS)
        bad = [(probe.voltages, Float64MultiArray(data=[1.0, 2.0]), 'wrong_length'),
               (probe.voltages, Float64MultiArray(data=[1.0, math.nan, 3.0]), 'non_finite'),
               (probe.joint_commands, JointState(name=['x', 'w'], effort=[1.0, 2.0]),
                'unknown_joint'),
               (probe.joint_commands, JointState(name=['x', 'y'], effort=[1.0]), 'wrong_length'),
               (probe.joint_commands, JointState(name=['z'], effort=[math.inf]), 'non_finite')]
        for pub, msg, _kind in bad:
            probe.send(stage, pub, msg)
        probe.tick(T0_NS + 2 * P_NS)
        assert probe.states.effort[-1] == [10.0, 20.0, 30.0]
        assert dict(stage.commands.counts) == {'wrong_length': 2, 'non_finite': 2,
                                               'unknown_joint': 1}
        probe.send(stage, probe.joint_commands, JointState(name=['y'], effort=[55.0]))
        probe.tick(T0_NS + 3 * P_NS)
        assert probe.states.effort[-1] == [10.0, 55.0, 30.0]  # the joints not named keep theirs


HEADER = b'\x00\x01\x00\x00'
JUNK = (HEADER,  # and nothing
        HEADER + b'\xff' * 12,  # counts of 4 billion
        HEADER + bytes(8) + b'\x03\x00\x00\x00\xff\xfe\x00')  # a string that is not UTF-8


def test_bytes_that_are_no_message_are_refused_counted_and_survived():
    """rclpy publishes whatever bytes it is given (Fast DDS refuses only more than a
    fixed-size type can hold): each command topic refuses such bytes whole, counts them, and
    the stage ticks on with the last voltages."""
    with started(joint_names=XYZ) as (g, stage, probe):
        probe.send(stage, probe.voltages, Float64MultiArray(data=[10.0, 20.0, 30.0]))
        probe.tick(T0_NS + P_NS)
        sent = [(probe.voltage, junk) for junk in (HEADER, HEADER + bytes(4))] + [
            (pub, junk) for pub in (probe.voltages, probe.joint_commands) for junk in JUNK]
        for pub, junk in sent:
            probe.send(stage, pub, junk)
        probe.tick(T0_NS + 2 * P_NS)
        assert probe.states.effort[-1] == [10.0, 20.0, 30.0]
        assert dict(stage.commands.counts) == {'undecodable': len(sent)}
        probe.send(stage, probe.voltages, Float64MultiArray(data=[1.0, 2.0, 3.0]))
        probe.tick(T0_NS + 3 * P_NS)
        assert probe.states.effort[-1] == [1.0, 2.0, 3.0]


def test_per_joint_parameters_set_checked_as_a_whole_naming_the_joint():
    with graph() as g:
        stage = sim_stage(g, joint_names=XYZ)
        probe = Probe(g)
        client = AsyncParameterClient(probe.node, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=5.0)
        [ok] = set_params(g, client, alpha=ALPHAS)
        assert ok.successful
        assert [p.alpha for p in stage.runner.stage.params] == ALPHAS
        for change, reason in (({'alpha': [0.3, 0.4]}, 'alpha has 2 values for 3 joint(s)'),
                               ({'beta': [0.04, 0.04, 0.001]},
                                "joint 'z': beta must be >= |gamma|"),
                               ({'voltage_max': [100.0, -50.0, 100.0]},
                                'voltage_min must be < voltage_max'),
                               ({'m': 'heavy'}, 'm must be a number or 3 numbers')):
            [result] = set_params(g, client, **change)
            assert not result.successful and reason in result.reason, result.reason
        assert [p.alpha for p in stage.runner.stage.params] == ALPHAS  # nothing half-applied
        assert stage.runner.stage.params[2].beta == StageParams().beta


def applied_events(log: StateLog) -> list[Applied]:
    return [Applied(t, np.array(u), rest=bool(x)) for t, u, x in
            zip(log.stamps, log.effort, log.position)]


def test_replay_of_applied_commands_reproduces_joint_states_with_commands_between_ticks():
    with started(joint_names=XYZ, alpha=ALPHAS) as (g, stage, probe):
        u = xyz_voltages(30)
        for k, row in enumerate(u):
            mid = T0_NS + k * P_NS + 370_000  # the clock moves on, no tick is due: off the grid
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(mid, 1_000_000_000)
            probe.clock.publish(msg)
            g.wait_for(lambda: stage.get_clock().now().nanoseconds == mid, what='clock')
            probe.send(stage, probe.voltages, Float64MultiArray(data=row.tolist()))
            probe.tick(T0_NS + (k + 1) * P_NS)
        g.wait_for(lambda: len(probe.applied) == len(u) + 1, what='applied commands')
    assert probe.applied.stamps[1:] == [T0_NS + k * P_NS + 370_000 for k in range(len(u))]
    x = np.array(probe.states.position)
    replayed = replay([StageParams(alpha=a) for a in ALPHAS], applied_events(probe.applied),
                      np.array(probe.states.stamps))
    np.testing.assert_allclose(replayed.displacement, x, rtol=0, atol=1e-13 * np.max(np.abs(x)))
    np.testing.assert_array_equal(replayed.voltage, np.array(probe.states.effort))
    grid = simulate(u, 1e-3, [StageParams(alpha=a) for a in ALPHAS]).displacement
    assert np.max(np.abs(grid[1:] - x[1:len(u)])) > 1e-3 * np.max(np.abs(x))  # 0.37 ms matter


def test_only_joint_states_when_asked():
    with graph() as g:
        sim_stage(g, outputs=['joint_states'], joint_names=XYZ)
        probe = Probe(g)
        g.wait_for(lambda: probe.node.count_publishers('joint_states') > 0, what='discovery')
        probe.clock.publish(Clock(clock=Time(sec=10)))
        g.wait_for(lambda: len(probe.states) >= 1, what='joint states')
        probe.clock.publish(Clock(clock=Time(sec=10, nanosec=1_000_000)))
        g.wait_for(lambda: len(probe.states) >= 2, what='joint states')
        assert probe.node.count_publishers('displacement') == 0
        assert probe.node.count_publishers('applied_commands') == 0
        assert probe.displacement == []


def test_wall_time_stamps_are_model_time_on_the_grid():
    with graph() as g:
        stage = g.add(PiezoStageNode(context=g.context, parameter_overrides=[
            Parameter('rate_hz', value=500.0), Parameter('joint_names', value=XYZ)]))
        probe = Probe(g)
        g.wait_for(lambda: len(probe.states) >= 50, what='50 joint states')
        stamps = np.array(probe.states.stamps)
        assert np.all(np.diff(stamps) > 0)
        assert np.all((stamps - stamps[0]) % 2_000_000 == 0)  # whole steps of the 2 ms grid
        assert stamps[-1] <= stage.runner.t_ns <= stage.get_clock().now().nanoseconds


def test_a_topic_based_ros2_control_bridge_drives_the_stage():
    """The bridge's part as topic_based_system.cpp plays it: commands reliable with depth 1
    (rclcpp::QoS(1)), states with SensorDataQoS (best effort), every joint named, effort only."""
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    with started(joint_names=XYZ) as (g, stage, _probe):
        bridge = g.add(Node('topic_based_ros2_control_piezo', context=g.context))
        commands = bridge.create_publisher(JointState, 'joint_commands', QoSProfile(depth=1))
        seen = StateLog()
        bridge.create_subscription(JointState, 'joint_states', seen, qos_profile_sensor_data)
        g.wait_for(lambda: commands.get_subscription_count() > 0
                   and bridge.count_publishers('joint_states') > 0, what='the bridge matching')
        clock = _probe.clock
        for k in range(1, 6):
            msg = JointState(name=XYZ, effort=[10.0 * k, 20.0, 5.0])
            msg.header.stamp = bridge.get_clock().now().to_msg()
            before = stage.runner.pending
            commands.publish(msg)
            g.wait_for(lambda: stage.runner.pending > before, what='the command')
            t = T0_NS + k * P_NS
            clock.publish(Clock(clock=Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)))
            g.wait_for(lambda: seen.stamps and seen.stamps[-1] == t, what=f'the state at {t}')
            assert seen.effort[-1] == [10.0 * k, 20.0, 5.0]
            assert seen.names[-1] == XYZ and len(seen.velocity[-1]) == 3
        assert seen.position[-1][0] > 0.0


def test_finite_but_absurd_parameters_are_refused_and_the_model_stays_finite():
    with started() as (g, stage, probe):
        client = AsyncParameterClient(probe.node, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=5.0)
        for change in ({'b': 1.0e308}, {'m': 1e-310}, {'alpha': 1.0e308},
                       {'k': 1.0e308, 'm': 1e-5}):
            results = set_params(g, client, **change)
            assert not any(r.successful for r in results), change
            assert 'would overflow' in results[0].reason, results[0].reason
        assert stage.runner.stage.params == (StageParams(),)
        probe.command(stage, 150.0)
        for k in range(1, 4):
            probe.tick(T0_NS + k * 200 * P_NS)
        assert all(math.isfinite(v) for v in probe.states.position[-1] + probe.states.velocity[-1])


def test_a_set_parameters_request_is_applied_all_or_nothing():
    """rclpy applies a SetParameters request parameter by parameter; the stage applies it
    whole: an invalid part refuses all of it, and a pair valid only together is accepted."""
    with graph() as g:
        stage = sim_stage(g)
        probe = Probe(g)
        client = AsyncParameterClient(probe.node, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=5.0)
        results = set_params(g, client, alpha=0.4, beta=0.001)  # beta < |gamma|: invalid
        assert [r.successful for r in results] == [False, False]
        assert stage.runner.stage.params == (StageParams(),)
        assert stage.get_parameter('alpha').value == 0.38
        results = set_params(g, client, beta=0.01, gamma=0.005)  # beta alone would be refused
        assert [r.successful for r in results] == [True, True]
        assert stage.runner.stage.params == (StageParams(beta=0.01, gamma=0.005),)


def test_use_sim_time_set_at_run_time_hands_the_ticks_to_clock():
    """A stage started on wall time follows /clock once use_sim_time is set (its old timer
    kept the next call on the wall clock, far ahead of sim time, and never fired)."""
    with graph() as g:
        stage = g.add(PiezoStageNode(context=g.context))
        probe = Probe(g)
        probe.connected()
        g.wait_for(lambda: len(probe.states) > 5, what='wall-time samples')
        assert stage.set_parameters([Parameter('use_sim_time', value=True)])[0].successful
        for k in range(1, 30):
            probe.tick(T0_NS + k * P_NS)
        assert probe.states.stamps[-1] == T0_NS + 29 * P_NS
