"""The stage's servo mode over DDS under sim time, against its offline twin."""
from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from test_stage_node import P_NS, T0_NS, set_params, started

from piezo_ros.core import PiezoStage, StageParams
from piezo_ros.core.control import PidGains
from piezo_ros.core.control.servo import SensorModel, Servo
from piezo_ros.core.control.targets import target_fault

GAINS = PidGains(kp=2.5e6, ki=1.8e8)  # not the defaults: ignoring the parameters fails
SENSOR = SensorModel(noise_rms_m=2e-9, resolution_m=1e-10, bandwidth_hz=2000.0, seed=7)
SERVO_PARAMS = dict(servo=True, kp=GAINS.kp, ki=GAINS.ki, sensor_noise_rms_m=2e-9,
                    sensor_resolution_m=1e-10, sensor_bandwidth_hz=2000.0, sensor_seed=7,
                    compensator_alpha=0.41)


def twin(targets: dict[int, float], steps: int, every: int = 1,
         ramp: bool = False, parabola: bool = False) -> np.ndarray:
    """The offline twin: the same servo on the core's stage, both stepping every
    (1 ms / every), x taken each ms; a target given after the control step of the tick it
    was sent after (it acts from the next servo step). ramp: between targets, the last
    continued along the slope from the one before, for at most their interval, the servo
    given its value and, while it moves, its slope as the velocity; parabola: along the
    Lagrange parabola through the last three instead, where their intervals are within
    1.5x of each other."""
    dt = 1e-3 / every
    h_ns = 1_000_000 // every
    stage = PiezoStage(StageParams(), dt)
    servo = Servo([StageParams(alpha=0.41)], GAINS, [-30.0], [150.0], dt, True, SENSOR)
    servo.engage(stage.u, stage.x)
    x = [stage.x[0]]
    last, last_ns, slope, span_ns = None, 0, 0.0, 0
    given: list[tuple[int, float]] = []  # (t [ns], target) of the last three
    for k in range(1, steps + 1):
        for j in range(1, every + 1):
            stage.advance()
            if ramp and last is not None:
                since = (k - 1) * 1_000_000 + j * h_ns - last_ns
                moving = 0 <= since <= span_ns
                t = last_ns + max(min(since, span_ns), 0)
                (t2, r2), (t1, r1), (t0, r0) = ([(0, 0.0)] * 3 + given)[-3:]
                if parabola and len(given) == 3 and max(t1 - t2, t0 - t1) <= 1.5 * min(
                        t1 - t2, t0 - t1):
                    value = (r2 * (t - t1) * (t - t0) / ((t2 - t1) * (t2 - t0))
                             + r1 * (t - t2) * (t - t0) / ((t1 - t2) * (t1 - t0))
                             + r0 * (t - t2) * (t - t1) / ((t0 - t2) * (t0 - t1)))
                    velocity = 1e9 * (r2 * (2 * t - t1 - t0) / ((t2 - t1) * (t2 - t0))
                                      + r1 * (2 * t - t2 - t0) / ((t1 - t2) * (t1 - t0))
                                      + r0 * (2 * t - t2 - t1) / ((t0 - t2) * (t0 - t1)))
                else:
                    value, velocity = last + slope * (t - last_ns), slope * 1e9
                servo.target[:] = value
                stage.apply(servo.step(stage.x, velocity=np.array([velocity * moving])))
                continue
            stage.apply(servo.step(stage.x))
        x.append(stage.x[0])
        if k in targets:
            servo.target[:] = targets[k]
            if last is not None:
                span_ns = k * 1_000_000 - last_ns
                slope = (targets[k] - last) / span_ns
            last, last_ns = targets[k], k * 1_000_000
            given = (given + [(last_ns, last)])[-3:]
    return np.array(x)


def run_servo(targets: dict[int, float], steps: int, **overrides):
    with started(**(SERVO_PARAMS | overrides)) as (g, stage, probe):
        position = probe.node.create_publisher(Float64, 'position', 10)
        g.wait_for(lambda: position.get_subscription_count() > 0, what='position matched')
        for k in range(1, steps + 1):
            probe.tick(T0_NS + k * P_NS)
            if k in targets:
                before = stage.runner.pending
                position.publish(Float64(data=targets[k]))
                g.wait_for(lambda: stage.runner.pending > before, what='the target')
        return probe.states, stage


def test_the_servo_under_sim_time_equals_its_offline_twin():
    targets = {1: 20e-6, 150: 35e-6, 151: 36e-6, 152: 37e-6, 250: 5e-6}
    states, stage = run_servo(targets, 350)
    x = np.array(states.position)[:, 0]
    want = twin(targets, 350)
    assert np.max(np.abs(x - want)) <= 1e-9 * 37e-6
    assert abs(x[-1] - 5e-6) <= 0.01 * 5e-6  # and it tracks
    assert stage.runner.servo.compensator[0].alpha == 0.41


def test_a_servo_at_its_own_rate_equals_its_offline_twin():
    """servo_rate_hz 20 kHz under a 1 kHz rate_hz: the servo, its sensor and the model step
    20 times per tick, joint_states stay at 1 kHz, and equal the twin stepping at 20 kHz."""
    targets = {1: 20e-6, 60: 35e-6, 61: 36e-6, 120: 5e-6}
    states, stage = run_servo(targets, 160, servo_rate_hz=20000.0)
    x = np.array(states.position)[:, 0]
    assert x.size == 161  # one sample per ms
    want = twin(targets, 160, every=20)
    assert np.max(np.abs(x - want)) <= 1e-9 * 37e-6
    assert np.max(np.abs(x - twin(targets, 160))) > 1e-3 * 37e-6  # not the 1 kHz servo
    assert stage.runner.servo_period_ns == 50_000


@pytest.mark.parametrize('every', [1, 20])
def test_a_servo_follows_ramped_targets_as_its_offline_twin(every):
    """target_prediction ramp at 1 and 20 kHz: targets sent each ms along a ramp are
    followed between them, the feedforward given their slope; the node equals the twin
    continuing each target along its slope."""
    targets = {k: 2e-6 + 0.2e-6 * k for k in range(1, 80)} | {120: 5e-6}
    states, _ = run_servo(targets, 150, servo_rate_hz=1000.0 * every,
                          target_prediction='ramp')
    x = np.array(states.position)[:, 0]
    want = twin(targets, 150, every=every, ramp=True)
    assert np.max(np.abs(x - want)) <= 1e-9 * 20e-6
    assert np.max(np.abs(x - twin(targets, 150, every=every))) > 1e-3 * 20e-6  # not held


@pytest.mark.parametrize('every', [1, 20])
def test_a_servo_follows_targets_on_a_parabola_as_its_offline_twin(every):
    """target_prediction parabola at 1 and 20 kHz: targets sent each ms along a curve are
    continued along the parabola through the last three, its slope the feedforward's
    velocity, and after the 40 ms pause along the slope; the node equals the twin's
    Lagrange parabola, not the ramp."""
    targets = {k: 2e-6 + 20e-6 * np.sin(np.pi * k / 40) ** 2 for k in range(1, 80)} | {
        120: 5e-6, 121: 5.5e-6}
    states, _ = run_servo(targets, 150, servo_rate_hz=1000.0 * every,
                          target_prediction='parabola')
    x = np.array(states.position)[:, 0]
    assert np.max(np.abs(x - twin(targets, 150, every, True, True))) <= 1e-9 * 20e-6
    assert np.max(np.abs(x - twin(targets, 150, every, True))) > 1e-3 * 20e-6  # not a ramp


def test_a_real_stage_s_twin_with_its_own_compensator_equals_its_offline_twin(tmp_path):
    """The plant a creeping Prandtl-Ishlinskii model, the compensator its parameter file,
    the servo at 20 kHz with ramped targets: under sim time through DDS, what the offline
    servo and stage give, to 1e-9 of the range."""
    from piezo_ros.core.control.servo import TargetRamp
    from piezo_ros.core.identify.report import params_yaml
    plant = StageParams(d=1.0e-6, d_quadratic=-2e-10, sensor_offset=3e-7,
                        creep_gains=(5e-8,), creep_time_constants_s=(0.05,),
                        hysteresis='prandtl_ishlinskii', pi_thresholds=(4.0, 15.0, 33.0),
                        pi_weights=(1.0e-7, 2.0e-7, 5.0e-8))
    path = tmp_path / 'fit.yaml'
    path.write_text(params_yaml([plant], None, ['a recording']))
    overrides = dict(servo=True, servo_rate_hz=20000.0, target_prediction='ramp',
                     compensator_params_file=str(path), d=plant.d,
                     d_quadratic=plant.d_quadratic, sensor_offset=plant.sensor_offset,
                     creep_gains=list(plant.creep_gains),
                     creep_time_constants_s=list(plant.creep_time_constants_s),
                     hysteresis=plant.hysteresis, pi_thresholds=list(plant.pi_thresholds),
                     pi_weights=list(plant.pi_weights))
    targets = {k: 1e-6 + 10e-6 * np.sin(np.pi * k / 100) ** 2 for k in range(1, 120)}
    states, stage = run_servo(targets, 130, **overrides)
    assert stage.runner.stage.params == (plant,) and stage.runner.servo.compensator == (plant,)
    # the twin: the same servo and stage stepping at 20 kHz, targets ramped as the runner does
    every, h_ns = 20, 50_000
    twin_stage = PiezoStage(plant, 5e-5)
    servo = Servo([plant], GAINS, [-30.0], [150.0], 5e-5, True, SENSOR)  # run_servo's
    servo.target[:] = twin_stage.position
    servo.engage(twin_stage.u, twin_stage.position)
    ramp, x = TargetRamp(1), [twin_stage.position[0]]
    for k in range(1, 131):
        for j in range(1, every + 1):
            twin_stage.advance()
            twin_stage.apply(servo.step_ramped(twin_stage.position, ramp,
                                               ((k - 1) * every + j) * h_ns))
        x.append(twin_stage.position[0])
        if k in targets:
            ramp.set(k * every * h_ns, np.array([targets[k]]), None, servo.target)
            servo.target[:] = targets[k]
    got = np.array(states.position)[:, 0]
    assert np.max(np.abs(got - np.array(x))) <= 1e-9 * 10e-6
    assert np.ptp(got) > 5e-6  # it moved: the targets were followed


def test_a_servo_rate_that_is_not_a_multiple_of_the_rate_is_refused():
    from piezo_ros.core.model.params import ParameterError
    from piezo_ros.nodes.stage import servo_every
    assert servo_every(0.0, 1000.0) == 1 and servo_every(20000.0, 1000.0) == 20
    for bad in (1500.0, 60000.0, 500.0, float('nan')):
        with pytest.raises(ParameterError, match='whole multiple of rate_hz'):
            servo_every(bad, 1000.0)
    with pytest.raises(ParameterError, match='whole number of nanoseconds'):
        servo_every(6000.0, 3000.0)  # 333 333 ns / 2


def test_a_held_target_settles_within_a_hundredth_of_a_percent():
    states, _ = run_servo({1: 25e-6}, 300, sensor_noise_rms_m=0.0, sensor_resolution_m=0.0,
                          sensor_bandwidth_hz=0.0)
    x = np.array(states.position)[:, 0]
    assert np.all(np.abs(x[200:] - 25e-6) <= 1e-4 * 25e-6)


def test_a_ramp_through_the_nodes_is_tracked():
    ramp = {k: 10e-6 + 40e-6 * k / 400 for k in range(1, 401)}
    states, _ = run_servo(ramp, 400, sensor_noise_rms_m=0.0, sensor_resolution_m=0.0,
                          sensor_bandwidth_hz=0.0)
    x = np.array(states.position)[:, 0]
    k = np.arange(len(x))
    lag_free = 10e-6 + 40e-6 * k / 400
    assert np.max(np.abs(x[200:] - lag_free[200:])) <= 0.02 * 40e-6


def test_switching_the_servo_on_and_off_is_bumpless():
    with started() as (g, stage, probe):
        client = AsyncParameterClient(probe.node, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=5.0)
        probe.command(stage, 50.0)
        for k in range(1, 201):
            probe.tick(T0_NS + k * P_NS)
        assert [r.successful for r in set_params(g, client, servo=True)] == [True]
        for k in range(201, 221):
            probe.tick(T0_NS + k * P_NS)
        u = np.array(probe.states.effort)[:, 0]
        assert np.max(np.abs(u[200:] - 50.0)) < 0.5  # no jump when the loop closes
        assert [r.successful for r in set_params(g, client, servo=False)] == [True]
        held = stage.runner.stage.u[0]
        probe.tick(T0_NS + 230 * P_NS)
        assert probe.states.effort[-1][0] == held  # and none when it opens


def test_a_compensator_from_a_parameter_file_is_switched_in_bumpless(tmp_path):
    """compensator_params_file at run time: a missing file, a file without the stage's
    joint, a model with no inverse are refused in one line and change nothing; an
    identified model's file takes over without a jump of the voltage."""
    from piezo_ros.core.identify.report import params_yaml
    fitted = StageParams(d=1.0e-6, creep_gains=(4e-8,), creep_time_constants_s=(0.05,),
                         hysteresis='prandtl_ishlinskii', pi_thresholds=(4.0, 20.0),
                         pi_weights=(1e-7, 2e-7))
    good, other, flat = tmp_path / 'fit.yaml', tmp_path / 'xy.yaml', tmp_path / 'flat.yaml'
    good.write_text(params_yaml([fitted], None, ['a recording']))
    other.write_text(params_yaml([fitted, fitted], ['x', 'y'], ['a recording']))
    flat.write_text(params_yaml([fitted.with_values(pi_weights=(5e-7, 5e-7))], None, ['r']))
    with started(**SERVO_PARAMS) as (g, stage, probe):
        client = AsyncParameterClient(probe.node, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=5.0)
        position = probe.node.create_publisher(Float64, 'position', 10)
        g.wait_for(lambda: position.get_subscription_count() > 0, what='position matched')
        position.publish(Float64(data=15e-6))
        g.wait_for(lambda: stage.runner.pending > 0, what='the target')
        for k in range(1, 151):
            probe.tick(T0_NS + k * P_NS)
        before = stage.runner.servo.compensator
        for path, reason in ((tmp_path / 'missing.yaml', 'not a parameter file'),
                             (other, "no joint 'piezo'"), (flat, 'no unique inverse')):
            [result] = set_params(g, client, compensator_params_file=str(path))
            assert not result.successful and reason in result.reason, result.reason
            assert len(result.reason.splitlines()) == 1
            assert stage.runner.servo.compensator is before
        [result] = set_params(g, client, compensator_params_file=str(good))
        assert result.successful, result.reason
        assert stage.runner.servo.compensator == (fitted,)
        for k in range(151, 171):
            probe.tick(T0_NS + k * P_NS)
        u = np.array(probe.states.effort)[:, 0]
        assert np.max(np.abs(np.diff(u[145:160]))) < 0.05  # the new model takes over smoothly


def test_out_of_reach_targets_are_clamped_and_flagged_and_bad_ones_refused():
    with started(**SERVO_PARAMS) as (g, stage, probe):
        position = probe.node.create_publisher(Float64, 'position', 10)
        g.wait_for(lambda: position.get_subscription_count() > 0, what='position matched')
        probe.send(stage, position, Float64(data=400e-6))  # beyond what 150 V gives
        for k in range(1, 600):
            probe.tick(T0_NS + k * P_NS)
        assert stage.runner.servo.targets_clamped > 0
        assert probe.states.effort[-1][0] >= 149.0  # at the limit, give or take the noise
        assert abs(stage.runner.servo.pid.integral[0]) <= 180.0  # no wind-up
        for bad in (math.nan, math.inf, 2.0):
            probe.send(stage, position, Float64(data=bad))
        probe.send(stage, probe.joint_commands, JointState(name=['nope'], position=[1e-6]))
        probe.send(stage, probe.voltage, Float64(data=10.0))  # a voltage: refused in servo mode
        assert stage.counts['bad_targets'] == 4
        assert stage.counts['voltages_in_servo_mode'] == 1
        client = AsyncParameterClient(probe.node, 'piezo_stage')
        assert client.wait_for_services(timeout_sec=5.0)
        for change, reason in (({'kp': math.nan}, 'kp must be a finite'),
                               ({'compensator_alpha': 1.5, 'compensator_gamma': 0.0},
                                'has no unique inverse')):
            [result] = set_params(g, client, **change)[:1]
            assert not result.successful and reason in result.reason, result.reason


@pytest.mark.parametrize('names, position, reason', [
    (['x'], [1e-6, 2e-6], '1 names but 2 positions'),
    (['x', 'y'], [1e-6, math.nan], 'non-finite'),
    (['x', 'w'], [1e-6, 2e-6], "unknown joint(s) ['w']"),
    (['y'], [-1.5], 'beyond 1 m'),
])
def test_a_target_is_refused_whole_with_its_reason(names, position, reason):
    """One rule for the stage's servo and the controller node: length, finiteness, names,
    the stroke; a good target passes."""
    assert reason in target_fault(names, np.array(position), {'x', 'y'})
    assert target_fault(['y', 'x'], np.array([-0.99, 2e-6]), {'x', 'y'}) == ''


def test_without_the_servo_position_targets_are_not_taken():
    """They are for a controller node in the graph: the stage does not listen to position,
    and counts position-only joint_commands as ignored, not as bad voltage commands."""
    with started() as (g, stage, probe):
        assert probe.node.count_subscribers('position') == 0
        probe.joint_commands.publish(JointState(name=['piezo'], position=[1e-6]))
        g.wait_for(lambda: stage.counts['ignored_targets'] == 1, what='ignored')
        assert stage.commands.rejected == 0 and stage.runner.pending == 0


def test_joint_commands_carry_position_targets_by_name_in_servo_mode():
    with started(joint_names=['x', 'y'], **SERVO_PARAMS) as (g, stage, probe):
        probe.send(stage, probe.joint_commands, JointState(name=['y'], position=[12e-6]))
        for k in range(1, 300):
            probe.tick(T0_NS + k * P_NS)
        x = probe.states.position[-1]
        assert abs(x[0]) < 1e-8 and abs(x[1] - 12e-6) <= 0.01 * 12e-6


def test_a_clock_jump_ahead_is_sat_out_by_the_servo_and_reported():
    """/clock jumping an hour ahead under servo control: the stage answers at once with its
    sample at the new time (the servo sat the jump out, warned and counted), and the loop
    holds its target from there, without stepping the servo through the hour."""
    from piezo_ros.core.model.runner import SERVO_CATCH_UP_STEPS

    hour_ns = 3600 * 1_000_000_000
    with started(**SERVO_PARAMS) as (g, stage, probe):
        probe.send(stage, probe.joint_commands, JointState(name=['piezo'], position=[15e-6]))
        for k in range(1, 200):
            probe.tick(T0_NS + k * P_NS)
        assert stage.runner.servo_jumps == 0
        probe.tick(T0_NS + 199 * P_NS + hour_ns)
        assert stage.runner.servo_jumps == 1 and hour_ns // P_NS > SERVO_CATCH_UP_STEPS
        stamp = probe.states.stamps[-1]
        assert stamp == T0_NS + 199 * P_NS + hour_ns
        for k in range(200, 260):
            probe.tick(T0_NS + k * P_NS + hour_ns)
        assert abs(probe.states.x()[-1] - 15e-6) <= 1e-3 * 15e-6


@pytest.mark.parametrize('every, tuned', [(1, False), (20, False), (20, True)],
                         ids=['1 kHz', '20 kHz', '20 kHz, tuned'])
def test_the_real_stage_s_twin_tracks_its_10_hz_triangle_through_the_nodes_as_offline(
        tmp_path, every, tuned):
    """The demo's rows of the in-device servo on the real stage's twin, under sim time
    through DDS: the twin as the plant, its parameter file as the compensator, the default
    PID (or the one tuned for the rate, as parameters), targets on a parabola, the 10 Hz
    rounded triangle sent on `position` after each tick. The joint_states equal the demo's
    offline run (twin_tracking) to 1e-9 of the span, and track it within 0.5 % RMS."""
    from test_compensation import REAL_TWIN

    from piezo_ros.core.analysis.closed_loop import (TUNED_GAINS, TWIN_SPAN_M, TwinMode,
                                                     twin_tracking)
    from piezo_ros.core.analysis.metrics import rms_percent
    from piezo_ros.core.identify.report import params_yaml
    path = tmp_path / 'twin.yaml'
    path.write_text(params_yaml([REAL_TWIN], None, ['a recording']))
    gains = TUNED_GAINS[every] if tuned else PidGains()
    offline = twin_tracking(REAL_TWIN, StageParams(), 10.0, TwinMode(
        'servo', 'identified', True, every, 'parabola', gains), periods=2)
    overrides = dict(kp=gains.kp, ki=gains.ki, kd=gains.kd,
                     derivative_filter_s=gains.derivative_filter_s,
                     servo=True, servo_rate_hz=1000.0 * every, target_prediction='parabola',
                     compensator_params_file=str(path), voltage_min=-150.0, voltage_max=150.0,
                     k=REAL_TWIN.k, d=REAL_TWIN.d, alpha=REAL_TWIN.alpha, beta=REAL_TWIN.beta,
                     gamma=REAL_TWIN.gamma, d_quadratic=REAL_TWIN.d_quadratic,
                     sensor_offset=REAL_TWIN.sensor_offset,
                     creep_gains=list(REAL_TWIN.creep_gains),
                     creep_time_constants_s=list(REAL_TWIN.creep_time_constants_s))
    with started(**overrides) as (g, stage, probe):
        assert stage.runner.stage.params == (REAL_TWIN,)
        position = probe.node.create_publisher(Float64, 'position', 10)
        g.wait_for(lambda: position.get_subscription_count() > 0, what='position matched')
        for k, target in enumerate(offline.reference_m):
            if k:
                probe.tick(T0_NS + k * P_NS)
            before = stage.runner.pending
            position.publish(Float64(data=float(target)))
            g.wait_for(lambda: stage.runner.pending > before, what='the target')
        x = np.array(probe.states.position)[:, 0]
    assert np.max(np.abs(x - offline.displacement_m)) <= 1e-9 * TWIN_SPAN_M
    assert rms_percent(offline.error_m[offline.time_s >= 0.1], TWIN_SPAN_M) <= 0.5
