"""The waveform node over real DDS (in-process and as a process)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from ros_helpers import fifo_allowed, graph
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from piezo_ros.core.signals.waveforms import Waveform
from piezo_ros.nodes.waveform import DONE_QOS, WaveformNode

REPO = Path(__file__).resolve().parents[1]
T0_NS = 3_000_000_000
P_NS = 10_000_000


class Listener:
    def __init__(self, g) -> None:
        self.g = g
        self.node = g.add(Node('listener', context=g.context))
        self.values: list[float] = []
        self.node.create_subscription(Float64, 'voltage', lambda m: self.values.append(m.data),
                                      100)
        self.clock = self.node.create_publisher(Clock, '/clock', 10)

    def tick(self, t_ns: int, expect_sample: bool = True) -> None:
        n = len(self.values)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.clock.publish(msg)
        if expect_sample:
            self.g.wait_for(lambda: len(self.values) > n, what=f'sample at {t_ns}')


def sim_waveform(g, **overrides) -> WaveformNode:
    params = [Parameter('use_sim_time', value=True), Parameter('rate_hz', value=100.0)]
    params += [Parameter(k, value=v) for k, v in overrides.items()]
    return g.add(WaveformNode(context=g.context, parameter_overrides=params))


def test_samples_match_the_function_and_cycles_end_the_run():
    with graph() as g:
        node = sim_waveform(g, amplitude=90.0, frequency_hz=2.0, cycles=2, symmetry=0.4)
        listener = Listener(g)
        g.wait_for(lambda: node.ready, what='discovery')
        n = 100  # 1 s = two 0.5 s cycles
        for k in range(n):
            listener.tick(T0_NS + k * P_NS)
        listener.tick(T0_NS + n * P_NS)  # the end: the final value once more
        g.wait_for(lambda: node.done, what='done')
        expected = Waveform(amplitude=90.0, frequency_hz=2.0, cycles=2,
                            symmetry=0.4).sample(np.arange(n + 1) * 0.01)
        np.testing.assert_allclose(listener.values, expected, rtol=0, atol=1e-12)
        assert listener.values[-1] == 0.0
        count = len(listener.values)
        listener.tick(T0_NS + (n + 5) * P_NS, expect_sample=False)
        late = g.add(Node('late_subscriber', context=g.context))
        done = []
        late.create_subscription(Bool, 'waveform_done', lambda m: done.append(m.data), DONE_QOS)
        g.wait_for(lambda: done == [True], what='latched completion for a late subscriber')
        assert len(listener.values) == count  # nothing after the end


def test_it_waits_for_its_subscribers_and_then_plays_from_the_start(capfd):
    """A waveform started before its readers had matched played into the void: with
    wait_for_subscribers it plays from t = 0 once that many have matched, and says it waits."""
    with graph() as g:
        node = sim_waveform(g, amplitude=70.0, frequency_hz=5.0, cycles=1,
                            wait_for_subscribers=2)
        first = Listener(g)
        g.wait_for(lambda: node.matched_subscribers == 1, what='the first subscriber')
        for k in range(5):  # time passes; nothing is played to one reader
            first.tick(T0_NS + k * P_NS, expect_sample=False)
            g.wait_for(lambda: node.get_clock().now().nanoseconds == T0_NS + k * P_NS,
                       what='the clock')
            g.executor.spin_once(timeout_sec=0.02)
        assert first.values == [] and not node.done
        second = g.add(Node('second_listener', context=g.context))
        heard: list[float] = []
        second.create_subscription(Float64, 'voltage', lambda m: heard.append(m.data), 100)
        g.wait_for(lambda: node.ready, what='the second subscriber, settled')
        start = T0_NS + 10 * P_NS
        for k in range(21):  # one 0.2 s cycle, then the final value
            first.tick(start + k * P_NS)
        g.wait_for(lambda: len(heard) == 21, what='the cycle on the second reader')
        expected = Waveform(amplitude=70.0, frequency_hz=5.0, cycles=1).sample(
            np.arange(21) * 0.01)
        np.testing.assert_allclose(first.values, expected, rtol=0, atol=1e-12)
        assert heard == first.values and node.done
    log = capfd.readouterr().err
    assert 'waiting for 2 subscriber(s) of /voltage (1 matched) before playing' in log
    assert '2 subscriber(s) matched after' in log


def test_stop_and_start_services():
    with graph() as g:
        node = sim_waveform(g, autostart=False)
        listener = Listener(g)
        client_start = listener.node.create_client(Trigger, '/piezo_waveform/start')
        client_stop = listener.node.create_client(Trigger, '/piezo_waveform/stop')
        assert client_start.wait_for_service(timeout_sec=5.0)
        listener.tick(T0_NS, expect_sample=False)
        g.wait_for(lambda: node.get_clock().now().nanoseconds == T0_NS, what='clock')
        assert listener.values == []
        g.wait_for(lambda: node.ready, what='the listener matched, settled')
        assert g.wait_future(client_start.call_async(Trigger.Request())).success
        for k in range(1, 6):
            listener.tick(T0_NS + k * P_NS)
        assert listener.values[0] == 0.0 and listener.values[4] > 0.0
        assert g.wait_future(client_stop.call_async(Trigger.Request())).success
        listener.tick(T0_NS + 6 * P_NS, expect_sample=False)
        g.wait_for(lambda: node.get_clock().now().nanoseconds == T0_NS + 6 * P_NS,
                   what='clock')
        assert len(listener.values) == 5


def test_wall_time_samples_within_one_period():
    with graph(executor='single') as g:
        g.add(WaveformNode(context=g.context, parameter_overrides=[
            Parameter('amplitude', value=100.0), Parameter('rate_hz', value=200.0)]))
        node = g.add(Node('timed_listener', context=g.context))
        received: list[tuple[float, float]] = []
        # each sample at the instant it was published (the DDS source timestamp, on the
        # system clock that wall-time ROS time is), not when this executor got round to it
        node.create_subscription(Float64, 'voltage', lambda m, info: received.append(
            (info['source_timestamp'] * 1e-9, m.data)), 100)
        g.wait_for(lambda: len(received) >= 300, what='300 samples')
    t = np.array([r[0] for r in received])
    v = np.array([r[1] for r in received])
    w = Waveform(amplitude=100.0)
    # the generator started before the first sample arrived (up to a period, 1 s, of the
    # waveform earlier: the listener may match late); find that start from the data, coarse
    # then fine

    def typical(start: float) -> float:
        return float(np.percentile(np.abs(w.sample(t - start) - v), 95))

    coarse = min(t[0] - np.linspace(0.0, 1.0, 1001), key=typical)
    start = min(coarse + np.linspace(-1e-3, 1e-3, 2001), key=typical)
    error = np.abs(w.sample(t - start) - v)
    slope = 2 * 100.0 * 1.0  # V/s
    # a sample is computed from the clock and published straight after: its value is the
    # function at its timestamp to well within a period (5 ms), unless the host held the
    # thread up in between (rarely, and by a few periods at most)
    assert np.percentile(error, 95) <= slope * 0.5e-3 and error.max() <= slope * 20e-3


def test_bad_parameters_rejected_at_run_time():
    with graph() as g:
        node = sim_waveform(g)
        probe = g.add(Node('param_probe', context=g.context))
        client = AsyncParameterClient(probe, 'piezo_waveform')
        assert client.wait_for_services(timeout_sec=5.0)
        for name, value, reason in (('frequency_hz', 0.0, 'frequency_hz must be > 0'),
                                    ('symmetry', 1.5, 'symmetry must be in (0, 1)'),
                                    ('shape', 'zigzag', 'shape must be one of'),
                                    ('amplitude', float('nan'), 'amplitude must be a finite'),
                                    ('levels', [1.0, float('inf')], 'levels must be a finite'),
                                    ('amplitude', 1e308, 'amplitude must be within'),
                                    ('dwell_s', 5e-324, 'dwell_s must be in')):
            [result] = g.wait_future(client.set_parameters([Parameter(name, value=value)])).results
            assert not result.successful and reason in result.reason, result.reason
        [ok] = g.wait_future(client.set_parameters([Parameter('shape', value='sine')])).results
        assert ok.successful and node.waveform.shape == 'sine'
        assert node.waveform.with_values(shape='triangle') == Waveform()


def run_waveform(*ros_args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'piezo_ros.nodes.waveform', '--ros-args',
                           *ros_args], cwd=REPO, capture_output=True, text=True, timeout=timeout)


def test_bad_startup_parameters_and_file_exit_with_a_clear_message(tmp_path):
    proc = run_waveform('-p', 'symmetry:=1.5')
    assert proc.returncode == 2 and 'symmetry must be in (0, 1)' in proc.stderr
    bad = tmp_path / 'bad.yaml'
    bad.write_text('piezo_waveform:\n  ros__parameters:\n    shape: zigzag\n')
    proc = run_waveform('--params-file', str(bad))
    assert proc.returncode == 2 and 'shape must be one of' in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_exit_when_done_ends_the_process_after_the_final_value():
    with graph() as g:
        node = g.add(Node('exit_listener', context=g.context))
        values: list[float] = []
        sub = node.create_subscription(Float64, 'voltage', lambda m: values.append(m.data), 1000)
        proc = subprocess.Popen([sys.executable, '-m', 'piezo_ros.nodes.waveform', '--ros-args',
                                 '--params-file', str(REPO / 'config' / 'triangle_80V_1Hz.yaml'),
                                 '-p', 'cycles:=4', '-p', 'frequency_hz:=4.0',
                                 '-p', 'exit_when_done:=true', '-p', 'autostart:=false'],
                                cwd=REPO, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            start = node.create_client(Trigger, '/piezo_waveform/start')
            g.wait_for(lambda: start.service_is_ready() and sub.get_publisher_count() > 0,
                       timeout_s=30.0, what='the waveform process, matched')
            response = g.call(start, Trigger.Request(), took_effect=lambda: bool(values))
            assert response is None or response.success
            g.wait_for(lambda: proc.poll() is not None, timeout_s=30.0, what='process exit')
            g.wait_for(lambda: values and values[-1] == 0.0, what='final value')
        finally:
            if proc.poll() is None:
                proc.kill()
        out = proc.stdout.read()
        assert proc.returncode == 0, out
        assert 'done after 4 cycle(s)' in out
        assert ('running under SCHED_FIFO priority 50' if fifo_allowed()
                else 'could not run under SCHED_FIFO priority 50') in out
        # the publisher side of a new match can lag the subscriber's by a fraction of a second,
        # so only the later of the four 0.25 s cycles are sure to arrive whole
        assert max(values) > 79.0 and len(values) > 250
