"""piezo_controller closing the loop over DDS with the stage, launch-free, in lockstep."""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from test_stage_node import P_NS, T0_NS, started

from piezo_ros.core import PiezoStage, StageParams
from piezo_ros.core.control import PidGains, RoundedTriangle
from piezo_ros.core.control.servo import Servo, target_ramp
from piezo_ros.nodes.controller import ControllerNode

GAINS = PidGains(kp=2.5e6, ki=1.8e8)
REFERENCE = RoundedTriangle(40e-6, 4.0, 0.02, offset_m=5e-6)


def controller(g, **overrides) -> ControllerNode:
    params = [Parameter('use_sim_time', value=True), Parameter('kp', value=GAINS.kp),
              Parameter('ki', value=GAINS.ki)]
    params += [Parameter(k, value=v) for k, v in overrides.items()]
    return g.add(ControllerNode(context=g.context, parameter_overrides=params))


def lockstep(g, stage, probe, ctl, steps: int, reference) -> None:
    """Tick by tick: the stage's sample, the controller's command for it, at the stage."""
    position = probe.node.create_publisher(Float64, 'position', 10)
    g.wait_for(lambda: position.get_subscription_count() > 0
               and probe.node.count_subscribers('voltage_commands') > 0
               and probe.node.count_subscribers('joint_states') >= 2, what='the loop')
    for k in range(1, steps + 1):
        engaged, before = ctl.servo is not None, ctl.commands_sent
        probe.tick(T0_NS + k * P_NS)
        if not engaged:  # this sample engages it; it commands from the next
            g.wait_for(lambda: ctl.servo is not None, what='the controller engaging')
            continue
        # the tick applied the last command (stamped before it): what is pending is this one
        g.wait_for(lambda: ctl.commands_sent > before and stage.runner.pending > 0,
                   what=f'the command for tick {k}')
        position.publish(Float64(data=float(reference(k))))
        g.wait_for(lambda: ctl.servo.target[0] == float(reference(k)), what='the target')


def twin(steps: int, reference, prediction: str = 'hold') -> np.ndarray:
    """Offline: the controller's law on the core's stage, each command acting from its
    sample's instant; the target for step k + 1 given after the command of step k (with a
    prediction: at the instant of sample k, taken at the stamp of sample k + 1)."""
    stage = PiezoStage(StageParams(), 1e-3)
    servo = Servo([StageParams()], GAINS, [-30.0], [150.0], 1e-3)
    ramp = target_ramp(prediction, 1)
    x = [stage.x[0]]
    stage.advance()  # the first sample engages the controller; it commands from the next
    x.append(stage.x[0])
    servo.engage(stage.u, stage.x)
    servo.target[:] = stage.x
    for k in range(2, steps + 1):
        stage.advance()
        x.append(stage.x[0])
        stage.apply(servo.step(stage.x) if ramp is None else
                    servo.step_ramped(stage.x, ramp, k * 1_000_000))
        if ramp is not None:
            ramp.set(k * 1_000_000, np.array([reference(k)]), None, servo.target)
        servo.target[:] = reference(k)
    return np.array(x)


def test_the_external_loop_tracks_a_triangle_and_equals_its_offline_twin():
    def reference(k: int) -> float:
        return REFERENCE.sample(np.array([k * 1e-3]))[0][0]

    steps = 500
    with started() as (g, stage, probe):
        ctl = controller(g)
        lockstep(g, stage, probe, ctl, steps, reference)
        x = np.array(probe.states.x())
    want = twin(steps, reference)
    np.testing.assert_allclose(x, want[:len(x)], rtol=0, atol=1e-9 * 40e-6)
    r = np.array([reference(k) for k in range(len(x))])
    error = (x - r)[250:]
    # the static feedforward has no inverse dynamics: the loop takes up the stage's 14 ms lag
    assert np.sqrt(np.mean(error ** 2)) <= 0.05 * 40e-6


def test_targets_on_a_parabola_give_the_external_loop_its_inverse_dynamics():
    """target_prediction parabola: each sample takes the reference where the parabola
    through the last three is at its stamp, with that slope for the feedforward; the loop
    over DDS equals its offline twin, and lags the triangle far less than held."""
    def reference(k: int) -> float:
        return REFERENCE.sample(np.array([k * 1e-3]))[0][0]

    steps = 500
    with started() as (g, stage, probe):
        ctl = controller(g, target_prediction='parabola')
        lockstep(g, stage, probe, ctl, steps, reference)
        x = np.array(probe.states.x())
    np.testing.assert_allclose(x, twin(steps, reference, 'parabola')[:len(x)], rtol=0,
                               atol=1e-9 * 40e-6)
    r = np.array([reference(k) for k in range(len(x))])
    held = twin(steps, reference)[:len(x)]
    rms = np.sqrt(np.mean((x - r)[250:] ** 2))
    assert rms <= 0.2 * np.sqrt(np.mean((held - r)[250:] ** 2))


def test_stale_feedback_is_detected_and_nothing_is_sent():
    with started() as (g, stage, probe):
        ctl = controller(g, stale_periods=5)
        lockstep(g, stage, probe, ctl, 20, lambda k: 10e-6)
        sent = ctl.commands_sent
        g.executor.remove_node(stage)
        stage.destroy_node()  # the stage is gone; time goes on
        g.nodes.remove(stage)
        for k in range(21, 60):  # 39 ms: past 5 periods and the 10 ms check
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(T0_NS + k * P_NS, 1_000_000_000)
            probe.clock.publish(msg)
            g.wait_for(lambda: ctl.get_clock().now().nanoseconds == T0_NS + k * P_NS,
                       what='the clock')
        g.wait_for(lambda: ctl.stale, timeout_s=5.0, what='stale feedback detected')
        assert ctl.stale_events == 1 and ctl.commands_sent == sent


def test_after_an_outage_the_loop_takes_over_without_a_kick():
    """200 ms without feedback while the reference ramps on: the next sample's error is
    the ramp's 10 um. Integrated over the gap it would have thrown the integrator by
    ki e gap = 360 V, to the voltage limit; the loop takes over from the applied voltages
    instead, as at its first sample, and moves on by what the error asks."""
    from std_msgs.msg import Float64MultiArray

    def reference(k: int) -> float:
        return 5e-6 + 50e-6 * k * 1e-3  # 50 um/s

    sent: list[float] = []
    with started() as (g, stage, probe):
        ctl = controller(g)
        probe.node.create_subscription(Float64MultiArray, 'voltage_commands',
                                       lambda m: sent.append(m.data[0]), 1000)
        lockstep(g, stage, probe, ctl, 200, reference)
        g.wait_for(lambda: len(sent) == ctl.commands_sent, what='the commands')
        before, n0 = sent[-1], len(sent)
        position = probe.node.create_publisher(Float64, 'position', 10)
        for k in (400, *range(401, 420)):  # the first: 200 ms after the last sample
            position.publish(Float64(data=float(reference(k))))
            g.wait_for(lambda: ctl.servo.target[0] == float(reference(k)), what='the target')
            probe.tick(T0_NS + k * P_NS)
            g.wait_for(lambda: ctl._last_stamp_ns == T0_NS + k * P_NS, what=f'sample {k}')
        g.wait_for(lambda: len(sent) == ctl.commands_sent, what='the commands')
        after = sent[n0:]
    kick = GAINS.kp * (reference(420) - reference(200)) * 1.5  # what the error asks, at most
    assert max(after) - before <= kick < 150.0 - before, (before, max(after))
    assert ctl.feedback_gaps == 1 and len(after) == 19  # the first sample takes over


def test_bad_feedback_is_refused_and_the_loop_goes_on():
    """joint_states samples the loop cannot use, from another publisher between the stage's:
    a NaN position, a position missing, bytes that are no JointState; and usable ones of
    another stage's joints or out of order, counted apart (before, ignored without a word).
    Each is counted and dropped; before, the NaN went into the servo's state and its next
    step raised in the callback (the inverse did not converge), which stopped the node."""
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    sent: list[float] = []
    with started() as (g, stage, probe):
        ctl = controller(g)
        probe.node.create_subscription(Float64MultiArray, 'voltage_commands',
                                       lambda m: sent.append(m.data[0]), 1000)
        lockstep(g, stage, probe, ctl, 30, lambda k: 20e-6)
        # best effort: the controller hears them, the probe's reliable log does not
        bad = probe.node.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
        raw = probe.node.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
        feedback = next(s for s in ctl.subscriptions if s.topic_name == '/joint_states')
        g.wait_for(lambda: bad.get_subscription_count() >= 1 and raw.get_subscription_count()
                   >= 1 and feedback.get_publisher_count() >= 3, what='the bad publishers')
        stamp_ns = T0_NS + 30 * P_NS + 1
        for position in ([float('nan')], []):
            msg = JointState(name=list(stage.get_parameter('joint_names').value),
                             position=position, velocity=[0.0], effort=[1.0])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            bad.publish(msg)
            stamp_ns += 1
        raw.publish(b'\x00\x01\x00\x00\x07')  # the type's name, not its layout
        g.wait_for(lambda: ctl.bad_feedback == 3, what='three refused samples')
        # usable, but not this loop's: another stage's joints, and a sample out of order
        for names, at_ns in ((['other'], stamp_ns), (stage.get_parameter('joint_names').value,
                                                     T0_NS + 29 * P_NS)):
            msg = JointState(name=list(names), position=[1e-6], velocity=[0.0], effort=[1.0])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(at_ns, 1_000_000_000)
            bad.publish(msg)
        g.wait_for(lambda: ctl.foreign_feedback == 2, what='two samples ignored')
        before = ctl.commands_sent
        for k in range(31, 61):
            probe.tick(T0_NS + k * P_NS)
        g.wait_for(lambda: ctl.commands_sent == before + 30 and len(sent) == ctl.commands_sent,
                   what='the commands after them')
        x = np.array(probe.states.x())
    assert np.all(np.isfinite(sent)) and (ctl.bad_feedback, ctl.foreign_feedback) == (3, 2)
    # the loop as if they had not been sent
    np.testing.assert_allclose(x, twin(60, lambda k: 20e-6)[:len(x)], rtol=0, atol=1e-9 * 20e-6)


def test_bad_gains_or_compensator_exit_with_a_reason():
    import subprocess
    import sys
    for args, reason in ((['-p', 'kp:=.nan'], 'kp must be a finite'),
                         (['-p', 'compensator_alpha:=1.5', '-p', 'compensator_gamma:=0.0'],
                          'no unique inverse'),
                         (['-p', 'target_prediction:=cubic'],
                          "target_prediction must be one of hold, ramp, parabola, got 'cubic'")):
        proc = subprocess.run([sys.executable, '-m', 'piezo_ros.nodes.controller', '--ros-args',
                               *args], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2 and reason in proc.stderr, proc.stderr


@pytest.mark.realtime
def test_the_bench_reference_process_sends_its_triangle_on_time(tmp_path):
    """`cli/reference.py`, the reference of the closed-loop rows through the nodes: once a
    subscriber has acknowledged the start's value and it is told to, it names its start,
    then sends the triangle at 1 kHz from there, each value that of its send time; it
    loses none while its reader stalls, and reports how long it was kept from sending."""
    import os
    import subprocess
    import sys
    import time

    from ros_helpers import graph

    from piezo_ros.core.analysis.closed_loop import REFERENCES
    from piezo_ros.nodes.rclpy_compat import wants_info, with_info
    from rclpy.node import Node
    got: list[tuple[float, int]] = []
    with graph() as g:
        node = g.add(Node('reference_probe', context=g.context))
        wants_info(node.create_subscription(Float64, 'position', with_info(
            lambda m, info: got.append((m.data, info['source_timestamp']))), 5000))
        proc = subprocess.Popen([sys.executable, '-m', 'piezo_ros.cli.reference', '1.0', '1.5'],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        # ready once the start's value is acknowledged; it starts when told to, so that a
        # caller can start it early and let discovery end first
        assert proc.stdout.readline() == 'ready\n'
        g.wait_for(lambda: len(got) == 1, what="the start's value")
        go_ns = time.time_ns()
        proc.stdin.write('go\n')
        proc.stdin.flush()
        t0_ns = int(proc.stdout.readline())
        assert t0_ns >= go_ns + 100_000_000  # 0.1 s ahead of the line that started it
        # the reference kept from sending for 0.3 s, then its reader stalled for 0.6 s, as
        # a loaded host does: a depth-10 history overwrote what that reader had not
        # acknowledged, and values were lost
        stall = subprocess.Popen(['sh', '-c', f'sleep 0.2; kill -STOP {proc.pid}; sleep 0.3; '
                                  f'kill -CONT {proc.pid}; sleep 0.2; kill -STOP {os.getpid()}; '
                                  f'sleep 0.6; kill -CONT {os.getpid()}'])
        sent, longest_ns = int(proc.stdout.readline()), int(proc.stdout.readline())  # at its end
        assert stall.wait(timeout=10) == 0
        g.wait_for(lambda: len(got) == sent + 1, what='all it sent')
    assert proc.wait(timeout=10) == 0
    # first the start's value, acknowledged before T0 (so the reader had matched)
    assert got[0][0] == REFERENCES[1.0].sample(np.zeros(1))[0][0] and got[0][1] < t0_ns
    values, sources = np.array([v for v, _ in got[1:]]), np.array([s for _, s in got[1:]])
    # from T0 on, one a period at most (a missed period is skipped, not sent in a burst)
    assert sources[0] >= t0_ns and 0 < sent <= 1501
    # the longest silence it reports is the one its reader saw (it sends just after it reads
    # the clock), here the 0.3 s it was stopped
    assert abs(longest_ns - np.diff(np.r_[t0_ns, sources]).max()) < 5e6 and longest_ns > 2.5e8
    # each value is the triangle's at an instant after the previous send and before its own
    t_s = (sources - t0_ns) * 1e-9
    grid = np.linspace(np.r_[0.0, t_s[:-1]], t_s, 65)  # 65 instants across each interval
    r = REFERENCES[1.0].sample(grid.ravel())[0].reshape(grid.shape)
    step = np.max(np.abs(np.diff(r, axis=0)), axis=0)  # the grid's resolution
    assert np.all((values >= r.min(axis=0) - step) & (values <= r.max(axis=0) + step))
    assert np.ptp(values) > 50e-6


def test_targets_that_cannot_be_used_are_refused_and_counted():
    """Bytes that are no message, a non-finite position or one beyond a stage's stroke (as
    the stage's own servo refuses it), an unknown joint: each refused,
    counted (`bad_targets` in diagnostics) and logged; the target stays."""
    from sensor_msgs.msg import JointState
    from test_stage_node import HEADER, JUNK

    with started() as (g, stage, probe):
        ctl = controller(g)
        position = probe.node.create_publisher(Float64, 'position', 10)
        g.wait_for(lambda: position.get_subscription_count() > 0
                   and probe.joint_commands.get_subscription_count() >= 2, what='the targets')
        probe.tick(T0_NS + P_NS)
        g.wait_for(lambda: ctl.servo is not None, what='the controller engaging')
        position.publish(Float64(data=12e-6))
        g.wait_for(lambda: ctl.servo.target[0] == 12e-6, what='a target')
        bad = [(position, HEADER), (position, HEADER + bytes(4)),
               (position, Float64(data=float('nan'))), (position, Float64(data=1e308)),
               (probe.joint_commands, JointState(name=['piezo'], position=[-2.0])),
               (probe.joint_commands, JointState(name=['other'], position=[1e-6]))]
        bad += [(probe.joint_commands, junk) for junk in JUNK]
        for pub, msg in bad:
            pub.publish(msg)
        g.wait_for(lambda: ctl.bad_targets == len(bad), what='the refusals')
        assert ctl.servo.target[0] == 12e-6


def test_the_controller_and_the_stage_s_servo_declare_one_servo_law():
    """The same parameters, defaults and types in both, and a per-joint compensator (an
    array, one value per joint) taken by the controller as by the stage."""
    from piezo_ros.nodes.controller import PARAMETERS
    from piezo_ros.nodes.stage import SERVO
    stage_law = {n: (v, d.dynamic_typing) for n, v, d in SERVO}
    law = {n: (v, d.dynamic_typing) for n, v, d in PARAMETERS if n in stage_law}
    assert len(law) == 16 and all(stage_law[n] == law[n] for n in law)
    d = [1.0e-6, 1.3e-6]
    with started(joint_names=['x', 'y']) as (g, stage, probe):
        ctl = controller(g, compensator_d=d)
        other = g.add(ControllerNode(context=g.context, parameter_overrides=[
            Parameter('use_sim_time', value=True), Parameter('compensator_d', value=d * 2)]))
        for k in range(1, 50):
            if ctl.servo is not None and other.bad_feedback:
                break
            probe.tick(T0_NS + k * P_NS)
        assert [p.d for p in ctl.servo.compensator] == d
        # four values for the stage's two joints: the feedback is refused, nothing sent
        assert other.servo is None and other.commands_sent == 0
