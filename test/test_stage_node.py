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
from rosgraph_msgs.msg import Clock
from ros_helpers import graph
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from waves import paper_triangle

from piezo_ros.core import StageParams, simulate
from piezo_ros.nodes.stage import PiezoStageNode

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
        self.clock = self.node.create_publisher(Clock, '/clock', QoSProfile(depth=10))
        self.out = {'displacement': [], 'hysteresis': [], 'applied_voltage': []}
        for topic, values in self.out.items():
            self.node.create_subscription(
                Float64, topic, lambda msg, values=values: values.append(msg.data), 100)

    def connected(self) -> None:
        self.g.wait_for(lambda: self.voltage.get_subscription_count() > 0
                        and all(self.node.count_publishers(t) > 0 for t in self.out),
                        what='discovery')

    def tick(self, t_ns: int) -> None:
        """Publish a clock time and wait for the stage's displacement for it."""
        n = len(self.out['displacement'])
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.clock.publish(msg)
        self.g.wait_for(lambda: len(self.out['displacement']) > n and all(
            len(v) == len(self.out['displacement']) for v in self.out.values()),
            what=f'stage output at {t_ns} ns')

    def command(self, stage: PiezoStageNode, value: float) -> None:
        """Publish a voltage and wait until the stage has it queued."""
        before = stage.runner.pending
        self.voltage.publish(Float64(data=value))
        self.g.wait_for(lambda: stage.runner.pending > before, what='command delivery')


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
        return probe.out['displacement']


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
        assert probe.out['displacement'][-1] == pytest.approx(expected, rel=1e-12)
        assert stage.runner.t_ns == T0_NS + 25 * P_NS


def test_clock_backwards_holds_state():
    with started() as (g, stage, probe):
        probe.command(stage, 50.0)
        probe.tick(T0_NS + 20 * P_NS)
        held = probe.out['displacement'][-1]
        back = T0_NS - 1_000 * P_NS
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(back, 1_000_000_000)
        probe.clock.publish(msg)  # rcl re-arms the timer one period after a backwards jump
        g.wait_for(lambda: stage.get_clock().now().nanoseconds == back, what='clock reset')
        probe.tick(back + P_NS)
        assert stage.runner.time_jumps_back == 1
        assert probe.out['displacement'][-1] == held
        probe.tick(back + 2 * P_NS)
        assert probe.out['displacement'][-1] > held  # resumed from the held state


def test_bad_commands_rejected_or_clamped_and_output_stays_finite():
    with started(voltage_min=-10.0, voltage_max=120.0) as (g, stage, probe):
        probe.command(stage, 40.0)
        probe.tick(T0_NS + P_NS)
        for bad in (math.nan, math.inf, -math.inf):
            probe.voltage.publish(Float64(data=bad))
        g.wait_for(lambda: stage.commands.rejected == 3, what='rejections')
        probe.tick(T0_NS + 2 * P_NS)
        assert probe.out['applied_voltage'][-1] == 40.0  # last valid command held
        for k, (value, expected) in enumerate(((1e308, 120.0), (-1e308, -10.0))):
            probe.command(stage, value)
            probe.tick(T0_NS + (3 + k) * P_NS)
            assert probe.out['applied_voltage'][-1] == expected
        assert stage.commands.clamped == 2
        assert all(math.isfinite(v) for vs in probe.out.values() for v in vs)


def test_reset_service_returns_to_rest():
    with started() as (g, stage, probe):
        probe.command(stage, 90.0)
        probe.tick(T0_NS + 30 * P_NS)
        assert probe.out['displacement'][-1] > 0.0
        client = probe.node.create_client(Trigger, 'reset')
        assert client.wait_for_service(timeout_sec=5.0)
        response = g.wait_future(client.call_async(Trigger.Request()))
        assert response.success
        probe.tick(T0_NS + 31 * P_NS)
        assert [v[-1] for v in probe.out.values()] == [0.0, 0.0, 0.0]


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
        assert ok.successful and stage.runner.stage.params.alpha == 0.4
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
        assert stage.runner.stage.params == StageParams(alpha=0.4)  # nothing half-applied
        values = g.wait_future(client.get_parameters(['m', 'voltage_min'])).values
        assert [v.double_value for v in values] == [2.17, -30.0]
        assert values[0].type == ParameterType.PARAMETER_DOUBLE


def test_live_change_takes_effect_on_next_tick_and_keeps_state():
    with started() as (g, stage, probe):
        client = AsyncParameterClient(probe.node, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=5.0)
        probe.command(stage, 50.0)
        probe.tick(T0_NS + 400 * P_NS)  # settled
        settled = probe.out['displacement'][-1]
        before = stage.runner.stage.state
        results = set_params(g, client, d=2 * StageParams().d, rate_hz=2000.0)
        assert all(r.successful for r in results)
        assert stage.runner.stage.state.x == before.x  # state kept across the change
        assert stage.runner.period_ns == 500_000
        probe.tick(T0_NS + 800 * P_NS)
        # z is unchanged by the new d until the voltage moves, so x -> 2 d u - z
        assert probe.out['displacement'][-1] == pytest.approx(
            2 * StageParams().d * 50.0 - before.z, rel=1e-6)
        assert probe.out['displacement'][-1] > 1.9 * settled


def test_params_file_is_loaded():
    config = REPO / 'config' / 'paper_table1.yaml'
    with graph(['--ros-args', '--params-file', str(config)]) as g:
        stage = g.add(PiezoStageNode(context=g.context))
        assert stage.runner.stage.params == StageParams()
        assert stage.get_parameter('rate_hz').value == 1000.0


def test_invalid_startup_parameters_exit_with_a_clear_message():
    proc = subprocess.run(
        [sys.executable, '-m', 'piezo_ros.nodes.stage', '--ros-args', '-p', 'm:=-1.0'],
        cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert 'invalid parameters: m must be > 0' in proc.stderr + proc.stdout
    assert 'Traceback' not in proc.stderr


def test_paused_clock_freezes_the_stage():
    with started() as (g, stage, probe):
        probe.command(stage, 70.0)
        probe.tick(T0_NS + P_NS)
        n = len(probe.out['displacement'])
        deadline = time.monotonic() + 0.5  # a wall-clock pause of /clock: nothing may happen
        while time.monotonic() < deadline:
            g.executor.spin_once(timeout_sec=0.01)
        assert len(probe.out['displacement']) == n
        assert stage.runner.t_ns == T0_NS + P_NS
        probe.tick(T0_NS + 2 * P_NS)
        expected = simulate(np.full(3, 70.0), 1e-3).displacement
        np.testing.assert_allclose(probe.out['displacement'][-2:], expected[1:3], rtol=1e-12)
