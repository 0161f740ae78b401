"""The lockstep of `piezo_ros.testing` in this process: what simulated time means."""
from __future__ import annotations

import time

import numpy as np
import pytest
from std_msgs.msg import Float64


def test_the_lockstep_holds_whatever_the_wall_clock(sim):
    """Simulated time only moves with advance: stamps are the steps, however long a step
    took in wall time."""
    sim.stage(rate_hz=2000.0)
    states = sim.collect('joint_states')
    sim.advance(0.005)
    time.sleep(0.05)  # wall time passes; simulated time does not
    sim.advance(0.005)
    t = states.joint_states().t
    assert sim.period_s == 0.0005
    # the stage starts at its first tick, the first step (0.5 ms), and samples each step
    assert len(t) == 20 and abs(t[0] - 0.0005) < 1e-12 and abs(t[-1] - 0.01) < 1e-12
    assert max(abs(t[1:] - t[:-1] - 0.0005)) < 1e-12


@pytest.mark.parametrize('seconds', [1e308, 1e-12, float('nan'), -0.001, True, '0.001'])
def test_a_duration_that_is_no_time_is_refused_and_time_stays(sim, seconds):
    """1e308 s overflowed into a bare OverflowError, 1e-12 s advanced nothing without a
    word, and True passed as 1 s."""
    sim.stage(rate_hz=1000.0)
    sim.advance(0.002)
    for call in (sim.advance, lambda s: sim.run_until(lambda: False, s)):
        with pytest.raises(ValueError, match='must be a number of seconds from 1e-09 to'):
            call(seconds)
    assert sim.time_s == 0.002


def test_a_chain_of_hops_completes_within_each_step(sim):
    """The stage's sample, a controller's command and the stage applying it: all within the
    step that sample belongs to, so the command's applied instant is the sample's."""
    sim.stage(rate_hz=1000.0)
    sim.controller()
    applied = sim.collect('applied_commands')
    position = sim.node.create_publisher(Float64, 'position', 10)
    sim.advance(0.002)
    position.publish(Float64(data=10e-6))
    sim.advance(0.02)
    a = applied.joint_states()
    moves = a.t[np.isnan(a.position[:, 0])]
    assert len(moves) >= 19
    # each command answers the sample stamped at its own instant, on the 1 ms grid
    assert np.allclose(moves * 1e3, np.round(moves * 1e3), atol=1e-9)


def test_the_waveform_drives_the_stage_exactly_on_the_steps(sim):
    """sim.waveform at the stage's rate: the stage's recording equals the offline model
    driven by the waveform's samples, and the model assertion holds it to 1e-9 of range."""
    from piezo_ros.core import StageParams
    from piezo_ros.testing import assert_tracks_model

    sim.stage(rate_hz=1000.0, alpha=0.3)
    sim.waveform(shape='triangle', amplitude=60.0, frequency_hz=5.0, cycles=1, rate_hz=1000.0)
    states, applied = sim.collect('joint_states'), sim.collect('applied_commands')
    sim.advance(0.25)
    s = states.joint_states()
    assert np.max(s.effort) == pytest.approx(60.0, abs=0.5)
    worst = assert_tracks_model(states, applied, StageParams(alpha=0.3), 1e-9)
    assert worst <= 1e-9
    with pytest.raises(AssertionError, match='leave the offline model by'):
        assert_tracks_model(states, applied, StageParams(alpha=0.31), 0.1)


def test_a_second_sim_while_one_runs_is_refused_and_leaves_the_first_alone(sim, tmp_path):
    from piezo_ros.testing.sim import LockstepError, Sim

    with pytest.raises(LockstepError, match='initialised already'):
        Sim(tmp_path)
    stage = sim.stage()
    states = sim.collect('joint_states')
    sim.advance(0.003)  # the first one still runs
    assert len(states) == 3 and stage.context.ok(), states.joint_states().t


def test_wait_for_match_both_ways_and_its_timeout(sim):
    from rclpy.node import Node
    from piezo_ros.testing.sim import LockstepError

    listener = sim.add(Node('listener'))
    sub = listener.create_subscription(Float64, 'level', lambda _m: None, 10)
    pub = sim.node.create_publisher(Float64, 'level', 10)
    sim.wait_for_match(pub, 1)
    sim.wait_for_match(sub, 1)
    assert pub.get_subscription_count() == 1 and sub.get_publisher_count() == 1
    lonely = sim.node.create_publisher(Float64, 'nobody_listens', 10)
    with pytest.raises(LockstepError, match='nobody_listens to match 1 endpoint'):
        sim.wait_for_match(lonely, 1, timeout_s=0.2)


def test_a_callback_that_keeps_publishing_to_itself_is_stopped_with_a_reason(sim, monkeypatch):
    """A step runs the executor's queue until it is empty; a callback answering its own
    topic keeps it full. The sim stops it at the step's wall-time limit with a reason
    instead of spinning for ever."""
    from rclpy.node import Node

    import piezo_ros.testing.sim as sim_module
    from piezo_ros.testing.sim import LockstepError

    monkeypatch.setattr(sim_module, 'SETTLE_TIMEOUT_S', 1.0)
    echo = sim.add(Node('echo'))
    pub = echo.create_publisher(Float64, 'ping', 10)
    echo.create_subscription(Float64, 'ping', pub.publish, 10)
    sim.advance(0.001)
    pub.publish(Float64(data=1.0))
    with pytest.raises(LockstepError, match='did not settle within 1 s'):
        sim.advance(0.001)


def test_the_sim_sets_the_clocks_and_publishes_clock_to_your_listeners(sim):
    """The nodes' time sources get each step from the sim directly, also after
    use_sim_time is set anew (their /clock subscription is taken over again); a node of
    yours that subscribes to /clock still hears every step within it."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.time import Time
    from rosgraph_msgs.msg import Clock

    stage = sim.stage(rate_hz=2000.0)
    states = sim.collect('joint_states')
    listener = sim.add(Node('listener'))
    heard = []
    listener.create_subscription(
        Clock, '/clock', lambda m: heard.append(Time.from_msg(m.clock).nanoseconds), 100)
    sim.advance(0.0025)
    stage.set_parameters([Parameter('use_sim_time', value=False)])
    stage.set_parameters([Parameter('use_sim_time', value=True)])  # subscribes again
    sim.advance(0.0025)
    assert heard == [500_000 * k for k in range(1, 11)]
    assert listener.get_clock().now().nanoseconds == stage.get_clock().now().nanoseconds
    assert stage.get_clock().now().nanoseconds == 5_000_000
    assert '/clock' not in [s.topic_name for s in stage.subscriptions]
    assert np.allclose(states.joint_states().t, np.arange(1, 11) * 5e-4, rtol=0, atol=1e-12)


def test_what_the_test_does_between_steps_happens_before_the_clock_moves(sim):
    """A command sent between steps takes effect at the time it was sent, and a timer made
    between steps (the stage's, anew on each use_sim_time set) fires once a step: made
    while the clock moved, the executor would take it in and dispatch it twice."""
    from rclpy.parameter import Parameter

    stage = sim.stage(rate_hz=1000.0)
    states, applied = sim.collect('joint_states'), sim.collect('applied_commands')
    volts = sim.node.create_publisher(Float64, 'voltage', 10)
    sim.advance(0.003)
    for k in range(5):
        stage.set_parameters([Parameter('use_sim_time', value=True)])  # a new tick timer
        volts.publish(Float64(data=10.0 + k))
        sim.advance(0.002)
    assert np.allclose(states.joint_states().t, np.arange(1, 14) * 1e-3, rtol=0, atol=1e-12)
    a = applied.joint_states()
    moved = a.effort[:, 0] >= 10.0
    assert np.allclose(a.t[moved], [0.003, 0.005, 0.007, 0.009, 0.011], rtol=0, atol=1e-12)
    assert np.array_equal(a.effort[moved, 0], 10.0 + np.arange(5))
