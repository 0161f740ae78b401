"""The stage node: voltages in, one stamped joint_states message out per tick."""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from piezo_ros.core import names
from piezo_ros.core.cdr import (UNDECODABLE, JointStateDecoder, JointStateEncoder,
                                decode_float64, decode_float64_multi_array)
from piezo_ros.core.control.pid import PidGains
from piezo_ros.core.control.servo import (SensorModel, Servo, check_compensator,
                                          servo_settings, target_ramp)
from piezo_ros.core.control.targets import target_fault
from piezo_ros.core.model.commands import CommandFilter, Filtered, Verdict
from piezo_ros.core.model.params import (RATE_HZ_MAX, RATE_HZ_MIN, VOLTAGE_MAX_V,
                                         VOLTAGE_MIN_V, ParameterError,
                                         StageParams, check_finite_model, joint_limits,
                                         joint_params, validate_joint_names, validate_rate)
from piezo_ros.core.model.runner import StageRunner
from piezo_ros.core.model.stage import PiezoStage
from piezo_ros.nodes.diagnostics import OK, WARN, diagnostics_publisher, publish_status
from piezo_ros.nodes.intake import queued
from piezo_ros.nodes.params import (AtomicParameterService, declare, describe,
                                    destroyed_if_refused, guard, per_joint, servo_parameters)
from piezo_ros.nodes.params import usage as params_usage
from piezo_ros.nodes.realtime import PARAMETER as REALTIME, scheduling
from piezo_ros.nodes.rclpy_compat import now_ns, serialized_publish
from piezo_ros.nodes.spin import EXECUTORS, run

_DEFAULTS = StageParams()
SERVO_RATE_HZ_MAX = 50000.0  # a piezo controller's servo cycle: 20 us


def _elements(description: str, shared: str | None = None) -> ParameterDescriptor:
    joints = (f' (one list for every joint, or one after another per joint, as many each as '
              f'{shared})' if shared else ' (shared by the joints)')
    return ParameterDescriptor(description=description + joints, dynamic_typing=True)


PARAMETERS = (
    ('rate_hz', 1000.0, describe('model step and publish rate [Hz]', RATE_HZ_MIN, RATE_HZ_MAX)),
    ('m', _DEFAULTS.m, per_joint('moving mass [kg], > 0')),
    ('b', _DEFAULTS.b, per_joint('damping [N s/m], >= 0')),
    ('k', _DEFAULTS.k, per_joint('stiffness [N/m], > 0')),
    ('d', _DEFAULTS.d, per_joint('piezoelectric constant [m/V], > 0')),
    ('alpha', _DEFAULTS.alpha, per_joint('Bouc-Wen alpha, >= 0')),
    ('beta', _DEFAULTS.beta, per_joint('Bouc-Wen beta [1/V], >= |gamma|')),
    ('gamma', _DEFAULTS.gamma, per_joint('Bouc-Wen gamma [1/V], |gamma| <= beta')),
    ('f_ext', _DEFAULTS.f_ext, per_joint('external force on the stage [N]')),
    ('d_quadratic', _DEFAULTS.d_quadratic, per_joint(
        'quadratic input term [m/V^2]: the force is k (d u + d_quadratic u^2 - z) + f_ext')),
    ('sensor_offset', _DEFAULTS.sensor_offset, per_joint(
        'the position sensor\'s zero [m], added to the published position')),
    ('creep_time_constants_s', [], _elements(
        'time constant of each creep element [s], > 0; [] = no creep')),
    ('creep_gains', [], _elements(
        'gain of each creep element [m/V]: c\' = (g u - c) / tau, c added to the position',
        'creep_time_constants_s')),
    ('hysteresis', _DEFAULTS.hysteresis, describe(
        'hysteresis model: bouc_wen (alpha, beta, gamma) or prandtl_ishlinskii (pi_*)')),
    ('pi_thresholds', [], _elements(
        'prandtl_ishlinskii: threshold of each stop operator [V], > 0, increasing')),
    ('pi_weights', [], _elements(
        'prandtl_ishlinskii: weight of each stop [m/V], >= 0, summing to less than d',
        'pi_thresholds')),
    ('voltage_min', VOLTAGE_MIN_V, per_joint('lowest voltage the amplifier applies [V]')),
    ('voltage_max', VOLTAGE_MAX_V, per_joint('highest voltage the amplifier applies [V]')),
)
SERVO = (
    ('servo', False, describe('close the loop on the position sensor: targets from position '
                              'and joint_commands position [m]; voltage commands refused')),
    ('servo_rate_hz', 0.0, describe(
        'servo: the rate the servo, the sensor and the model run at [Hz], a whole multiple of '
        f'rate_hz up to {SERVO_RATE_HZ_MAX:g}; 0.0 = rate_hz (joint_states keep rate_hz)',
        0.0, SERVO_RATE_HZ_MAX)),
    ('sensor_noise_rms_m', 0.0, describe('white noise on the sensor reading [m], 0 = none')),
    ('sensor_resolution_m', 0.0, describe('sensor quantisation step [m], 0 = none')),
    ('sensor_bandwidth_hz', 0.0, describe('sensor first-order bandwidth [Hz], 0 = none')),
    ('sensor_seed', 0, describe('seed of the sensor noise')),
) + servo_parameters('servo: ')
OUTPUTS = (names.JOINT_STATES, names.APPLIED_COMMANDS, names.DISPLACEMENT, names.HYSTERESIS,
           names.APPLIED_VOLTAGE)
# what the stage refuses or sets aside itself, in diagnostics beside the command filter's
STAGE_COUNTS = ('bad_targets', 'ignored_targets', 'voltages_in_servo_mode')
DEFAULT_OUTPUTS = [names.JOINT_STATES, names.APPLIED_COMMANDS, names.DISPLACEMENT]
READ_ONLY = (
    ('joint_names', ['piezo'], ParameterDescriptor(
        description='one actuator per name, in the order of every array', read_only=True)),
    ('outputs', DEFAULT_OUTPUTS, ParameterDescriptor(
        description=f'topics to publish, of {", ".join(OUTPUTS)}; joint_states and the '
        'Float64 ones each tick', read_only=True)),
    ('executor', 'events', ParameterDescriptor(
        description='executor of the process: events (rclpy EventsExecutor) or single',
        read_only=True)),
)
# commands queued while the executor is held up (a 10 kHz flood meeting a 100 ms host
# stall): each is applied, none dropped by the reader's history
COMMAND_DEPTH = 1000
# the per-tick outputs keep up to a tenth of a second at 1 kHz for a reliable reader that
# falls behind (a recorder waiting for its disk), within about 8 MiB; rclpy's usual 10 is
# 10 ms. Deeper costs ticks (a reliable writer's history is worked on each publish; see
# docs/benchmarks.md). What a reader misses beyond it, the recorder counts.
STATE_HISTORY_BYTES, STATE_DEPTH_MAX = 8 << 20, 100


def state_depth(joints: int) -> int:
    """The history depth of joint_states (and the scalar outputs) for this many joints."""
    return max(10, min(STATE_DEPTH_MAX, STATE_HISTORY_BYTES // (64 + 40 * joints)))


# every applied command, and late joiners (a recorder) still get the start: the replay
# of a recording begins at a return to rest
APPLIED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


@dataclass(frozen=True)
class Config:
    """A checked parameter set of the stage."""

    params: tuple[StageParams, ...]
    rate_hz: float
    limits: tuple[list[float], list[float]]
    servo: bool
    feedforward: bool
    gains: PidGains
    sensor: SensorModel
    compensator: tuple[StageParams, ...]
    servo_every: int = 1  # servo steps per tick
    prediction: str = 'hold'  # targets between those given: servo.TARGET_PREDICTIONS


def servo_every(servo_rate_hz: float, rate_hz: float) -> int:
    """Servo steps per tick of a servo at servo_rate_hz (0: rate_hz).

    Raises:
        ParameterError: If it is not a whole multiple of rate_hz, within SERVO_RATE_HZ_MAX,
            of whole nanoseconds.
    """
    if servo_rate_hz == 0.0:
        return 1
    every = round(servo_rate_hz / rate_hz) if math.isfinite(servo_rate_hz) else 0
    if not (rate_hz <= servo_rate_hz <= SERVO_RATE_HZ_MAX and every >= 1
            and abs(every * rate_hz - servo_rate_hz) <= 1e-9 * servo_rate_hz
            and _period_ns(rate_hz) % every == 0):
        raise ParameterError(f'servo_rate_hz must be 0.0 or a whole multiple of rate_hz '
                             f'({rate_hz:g} Hz) up to {SERVO_RATE_HZ_MAX:g} Hz, of a whole '
                             f'number of nanoseconds, got {servo_rate_hz}')
    return every


def _check(values: dict[str, Any], joint_names: list[str]) -> Config:
    """Validate a full parameter set; raises ParameterError with the reason."""
    params, rate_hz = joint_params(values, joint_names), validate_rate(values['rate_hz'])
    limits = joint_limits(values, len(joint_names))
    check_finite_model(params, joint_names, *limits, 1.0 / rate_hz)
    compensator, gains = servo_settings(values, joint_names)
    every = servo_every(values['servo_rate_hz'], rate_hz)
    check_compensator(compensator, 1.0 / rate_hz / every, *limits)
    sensor = SensorModel(values['sensor_noise_rms_m'], values['sensor_resolution_m'],
                         values['sensor_bandwidth_hz'], values['sensor_seed'])
    return Config(params, rate_hz, limits, bool(values['servo']), bool(values['feedforward']),
                  gains, sensor, compensator, every, values['target_prediction'])


class PiezoStageNode(Node):
    """The simulated stage: one stamped joint_states message per tick for all joints."""

    @destroyed_if_refused
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(names.STAGE_NODE, start_parameter_services=False, **kwargs)
        AtomicParameterService(self)
        fixed = declare(self, READ_ONLY)
        self._joints = validate_joint_names(fixed['joint_names'])
        if fixed['executor'] not in EXECUTORS:
            raise ParameterError(f'executor must be one of {", ".join(EXECUTORS)}')
        unknown = set(fixed['outputs']) - set(OUTPUTS)
        if unknown:
            raise ParameterError(f'outputs: unknown {sorted(unknown)}; choose from {OUTPUTS}')
        declare(self, [REALTIME])
        config = _check(declare(self, PARAMETERS + SERVO), self._joints)
        rate_hz = config.rate_hz
        self._filter = CommandFilter(self._joints, *config.limits)
        # the stage's own refusals, beside the filter's counts of voltage commands
        self.counts: Counter[str] = Counter()
        self._runner = StageRunner(PiezoStage(config.params), _period_ns(rate_hz))
        self._index = {name: i for i, name in enumerate(self._joints)}
        out = set(fixed['outputs'])
        depth = state_depth(len(self._joints))
        self._pub_states = self._publisher(out, JointState, names.JOINT_STATES, depth)
        self._pub_applied = self._publisher(out, JointState, names.APPLIED_COMMANDS, APPLIED_QOS)
        self._scalar_pubs = [(p, field) for p, field in (
            (self._publisher(out, Float64, names.DISPLACEMENT, STATE_DEPTH_MAX), 'position'),
            (self._publisher(out, Float64, names.HYSTERESIS, STATE_DEPTH_MAX),
             'hysteresis_output'),
            (self._publisher(out, Float64, names.APPLIED_VOLTAGE, STATE_DEPTH_MAX), 'u'))
            if p is not None]
        # serialized here: rclpy's conversion of a JointState costs more than the tick
        self._encoder = JointStateEncoder(self._joints)
        self._no_values, self._zeros = np.empty(0), np.zeros(len(self._joints))
        self._pub_diag = diagnostics_publisher(self)
        # taken as bytes and decoded here: half of rclpy's conversion, and bytes that are no
        # message are refused and counted (rclpy drops them without a word)
        self._decode_joint_commands = JointStateDecoder()
        self._subs = [self.create_subscription(msg_type, topic, callback, COMMAND_DEPTH, raw=True)
                      for msg_type, topic, callback in (
                          (Float64, names.VOLTAGE, self._on_voltage),
                          (Float64MultiArray, names.VOLTAGE_COMMANDS, self._on_voltage_commands),
                          (JointState, names.JOINT_COMMANDS, self._on_joint_commands))]
        self._position_sub = None  # `position` is listened to in servo mode only
        self.create_service(Trigger, names.private(names.RESET), self._on_reset)
        guard(self, [name for name, _, _ in PARAMETERS + SERVO],
              lambda v: _check(v, self._joints))
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._ticks = self._late_ticks = self._samples = self._applied_published = 0
        self._published_ns: int | None = None
        self._tick_clock_ns = 0  # the clock when the last tick read it
        self._external_ticks = False  # see tick_externally
        self._timer = self._start_timer(rate_hz)
        self._configure_servo(config)
        self.create_timer(1.0, self._publish_diagnostics)

    def _publisher(self, wanted: set[str], msg_type, topic: str, qos):
        return self.create_publisher(msg_type, topic, qos) if topic in wanted else None

    @property
    def commands(self) -> CommandFilter:
        """Validation of commands, with its counts of rejected and clamped ones."""
        return self._filter

    @property
    def runner(self) -> StageRunner:
        """The clock-driven model, for inspection."""
        return self._runner

    def _start_timer(self, rate_hz: float):
        """The rclpy timer of the ticks, or None while the executable's loop ticks the node
        (see `tick_externally`)."""
        now = self.get_clock().now().nanoseconds
        if self._runner.t_ns is None and now > 0:
            self._runner.start(now)
        if self._external_ticks:
            return None
        return self.create_timer(1.0 / rate_hz, self.tick)

    def _restart_timer(self) -> None:
        """The ticks' timer anew, at the model's step, on the node's current clock."""
        if self._timer is not None:
            self.destroy_timer(self._timer)
        self._timer = self._start_timer(1e9 / self._runner.period_ns)

    def tick_externally(self) -> bool:
        """Let the caller's loop call `tick` when `until_tick_s` says, instead of an rclpy
        timer; refused under sim time, where the timer follows /clock.

        rclpy's EventsExecutor runs timers in a thread of its own that hands each expiry to
        the executor thread, which costs more CPU per tick than waiting in spin_once for the
        next step (docs/benchmarks.md).
        """
        if self.get_parameter('use_sim_time').value:
            return False
        self.destroy_timer(self._timer)
        self._timer, self._external_ticks = None, True
        return True

    @property
    def tick_period_s(self) -> float:
        """The model's step [s]."""
        return self._runner.period_ns * 1e-9

    def until_tick_s(self) -> float | None:
        """Seconds until the model's next step falls due on the node's clock (<= 0: due),
        while the caller ticks the node; else None. Counted on the model's own grid, so
        the ticks keep their phase to it whatever the monotonic clock does."""
        if not self._external_ticks or self._runner.t_ns is None:
            return None
        now = now_ns(self.get_clock())
        return (self._runner.t_ns + self._runner.period_ns - now) * 1e-9

    def tick(self) -> None:
        """Advance the model to the clock and publish the new sample (the timer's callback,
        or called by the executable's loop)."""
        self._tick_clock_ns = now_ns(self.get_clock())
        jumps, before_ns = self._runner.servo_jumps, self._runner.t_ns
        result = self._runner.advance_to(self._tick_clock_ns)
        if result.jumped_back:
            self.get_logger().warning(
                'clock went backwards: holding the state and restarting time at '
                f'{self._runner.t_ns * 1e-9:.6f} s')
        if self._runner.servo_jumps != jumps:
            self.get_logger().warning(
                f'clock jumped {(self._runner.t_ns - before_ns) * 1e-9:.6g} s ahead: the servo '
                'sat it out with its voltages held, and took over again at '
                f'{self._runner.t_ns * 1e-9:.6f} s')
        self._ticks += 1
        self._late_ticks += result.steps > 1
        self._publish_applied()
        if self._runner.t_ns == self._published_ns:
            return  # a tick early on the grid: no new sample, stamps strictly increase
        self._published_ns = self._runner.t_ns
        self._samples += 1
        stage = self._runner.stage
        if self._pub_states is not None:
            self._pub_states.publish(self._encoder.encode(self._runner.t_ns, stage.position,
                                                          stage.rate, stage.u))
        for pub, field in self._scalar_pubs:
            if pub.get_subscription_count():  # volatile: unheard, it is gone; asking is cheaper
                pub.publish(Float64(data=float(getattr(stage, field)[0])))

    def _publish_applied(self) -> None:
        applied = self._runner.take_applied()
        if self._pub_applied is None or not applied:
            return
        encode, zeros, no_values = self._encoder.encode, self._zeros, self._no_values
        with serialized_publish(self._pub_applied) as publish:
            for event in applied:
                # effort: the voltages from the stamp on; a return to rest also carries the
                # state set then (zero), which marks it on the timeline (runner.rest_marks)
                state = zeros if event.rest else no_values
                publish(encode(event.t_ns, state, state, event.voltage))
                self._applied_published += 1

    def _on_voltage(self, data: bytes) -> None:
        self._intake(self._subs[0], data, decode_float64,
                     lambda value, now: self._command(self._filter.every_joint(value), now))

    def _on_voltage_commands(self, data: bytes) -> None:
        self._intake(self._subs[1], data, decode_float64_multi_array,
                     lambda values, now: self._command(self._filter.per_joint(values), now))

    def _on_joint_commands(self, data: bytes) -> None:
        self._intake(self._subs[2], data, self._decode_joint_commands, self._joint_command)

    def _intake(self, sub, data: bytes, decode: Callable[[bytes], Any],
                handle: Callable[[Any, int], None]) -> None:
        """Decode and handle the message taken and every one already waiting on sub (a
        burst of commands in one wake-up), all at this arrival instant."""
        now = self.get_clock().now().nanoseconds
        for raw in (data, *queued(sub)):
            try:
                message = decode(raw)
            except UNDECODABLE:
                self._command(self._filter.undecodable(sub.topic_name), now)
            else:
                handle(message, now)

    def _joint_command(self, message: tuple, now: int) -> None:
        _, joint_names, (position, _, effort) = message
        if len(position) and not len(effort):  # a target, for a servo
            if self._runner.servo is not None:
                self._target(joint_names, position, now)
            else:  # meant for a controller node in the graph: not a voltage command
                self.counts['ignored_targets'] += 1
        else:
            self._command(self._filter.by_name(joint_names, effort), now)

    def _on_position(self, data: bytes) -> None:
        self._intake(self._position_sub, data, decode_float64, lambda value, now: self._target(
            self._joints, np.full(len(self._joints), value), now))

    def _target(self, joint_names, position: np.ndarray, now_ns: int) -> None:
        """A position target [m] by joint name, in servo mode."""
        reason = ('position targets need servo:=true' if self._runner.servo is None
                  else target_fault(joint_names, position, self._index))
        if reason:
            self.counts['bad_targets'] += 1
            self.get_logger().warning(f'rejected target: {reason}', throttle_duration_sec=1.0)
            return
        joints = np.array([self._index[n] for n in joint_names], dtype=int)
        self._runner.target(now_ns, position, joints)

    def _command(self, filtered: Filtered, now_ns: int) -> None:
        if filtered.verdict is not Verdict.REJECTED and self._runner.servo is not None:
            self.counts['voltages_in_servo_mode'] += 1
            self.get_logger().warning('rejected a voltage command: the servo is on (servo:=false '
                                      'for voltages, or send position targets)',
                                      throttle_duration_sec=1.0)
            return
        if filtered.verdict is Verdict.REJECTED:
            self.get_logger().warning(
                f'rejected command: {filtered.reason} ({self._filter.rejected} rejected so '
                'far); holding the last valid voltages', throttle_duration_sec=1.0)
            return
        if filtered.verdict is Verdict.CLAMPED:
            self.get_logger().warning(f'{filtered.reason} ({self._filter.clamped} so far)',
                                      throttle_duration_sec=1.0)
        self._runner.command(now_ns, filtered.voltage, filtered.joints)

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._runner.reset()
        self.get_logger().info('stage reset to rest (x = v = z = 0, u = 0 V)')
        response.success, response.message = True, 'stage at rest, 0 V applied'
        return response

    def _on_parameters_set(self, parameters: list[Parameter]) -> None:
        changed = {p.name for p in parameters}
        values = {n: self.get_parameter(n).value for n, _, _ in PARAMETERS + SERVO}
        config = _check(values, self._joints)
        self._filter.set_limits(*config.limits)
        self._runner.reconfigure(config.params, self._filter.voltage_min,
                                 self._filter.voltage_max)
        if 'rate_hz' in changed and _period_ns(config.rate_hz) != self._runner.period_ns:
            self._runner.set_period(_period_ns(config.rate_hz),
                                    self.get_clock().now().nanoseconds)
            self._restart_timer()
        if 'use_sim_time' in changed:
            # a timer keeps the next call it had on the old clock (far ahead of a fresh sim
            # time, or long past): a new one on the new clock; sim time needs a timer
            self._external_ticks &= not self.get_parameter('use_sim_time').value
            self._restart_timer()
        if changed & {n for n, _, _ in SERVO} or 'rate_hz' in changed or changed & {
                'voltage_min', 'voltage_max'}:
            self._configure_servo(config)
        if changed & set(values):
            shown = {n: values[n] for n in sorted(changed & set(values))}
            self.get_logger().info(f'parameters now {shown}')

    def _configure_servo(self, config: Config) -> None:
        """Open or close the loop, or rebuild the servo with new settings, bumpless: a new
        servo takes over the held voltages and keeps the target."""
        if not config.servo:
            if self._runner.servo is not None:
                self.get_logger().info('servo off: the last voltages stay applied')
            self._runner.engage(None)
            if self._position_sub is not None:
                self.destroy_subscription(self._position_sub)
                self._position_sub = None
            return
        if self._position_sub is None:
            self._position_sub = self.create_subscription(Float64, names.POSITION,
                                                          self._on_position, COMMAND_DEPTH,
                                                          raw=True)
        old = self._runner.servo
        servo = Servo(config.compensator, config.gains, self._filter.voltage_min,
                      self._filter.voltage_max,
                      self._runner.period_ns // config.servo_every * 1e-9,
                      config.feedforward, config.sensor)
        servo.target[:] = old.target if old is not None else self._runner.stage.position
        self._runner.engage(servo, config.servo_every,
                            target_ramp(config.prediction, len(self._joints)))
        if old is None:
            self.get_logger().info('servo on: holding the present position until a target '
                                   'comes')

    def _publish_diagnostics(self) -> None:
        r, f = self._runner, self._filter
        u = r.stage.u
        values = {'joints': len(self._joints), 'ticks': self._ticks,
                  names.SAMPLES: self._samples, names.APPLIED_PUBLISHED: self._applied_published,
                  'late_ticks': self._late_ticks,
                  'rejected_commands': f.rejected + self.counts['voltages_in_servo_mode'],
                  'clamped_commands': f.clamped,
                  **{f'rejected_{k}': n for k, n in sorted(f.counts.items()) if k != 'clamped'},
                  **{k: self.counts[k] for k in STAGE_COUNTS},
                  'time_jumps_back': r.time_jumps_back, 'servo_jumps': r.servo_jumps,
                  'model_time_s': (r.t_ns or 0) * 1e-9,
                  'tick_clock_s': self._tick_clock_ns * 1e-9,
                  'servo': int(r.servo is not None),
                  'targets_clamped': r.servo.targets_clamped if r.servo is not None else 0,
                  'applied_voltage_v': float(u[0]), 'applied_voltage_min_v': float(u.min()),
                  'applied_voltage_max_v': float(u.max()), 'scheduling': scheduling()}
        ok = not (values['rejected_commands'] or f.clamped or self.counts['bad_targets'])
        publish_status(self, self._pub_diag, OK if ok else WARN,
                       'ok' if ok else 'commands or targets rejected, or commands clamped',
                       'piezo_stage (simulated)', values)


def _period_ns(rate_hz: float) -> int:
    return round(1e9 / rate_hz)


def usage() -> str:
    """`piezo_stage --help`."""
    return params_usage(
        names.STAGE_NODE, 'The simulated piezo stage (Bouc-Wen, exact at any step): voltages '
        'in, one stamped joint_states message out per tick.',
        READ_ONLY + (REALTIME,) + PARAMETERS + SERVO,
        [f'{names.VOLTAGE} (std_msgs/Float64, in): volts for every joint',
         f'{names.VOLTAGE_COMMANDS} (std_msgs/Float64MultiArray, in): volts, one per joint',
         f'{names.JOINT_COMMANDS} (sensor_msgs/JointState, in): effort = volts by name; '
         'servo: position targets [m]',
         f'{names.POSITION} (std_msgs/Float64, in, servo:=true): target [m], every joint',
         f'{names.JOINT_STATES} (sensor_msgs/JointState, out): x [m], v [m/s], effort [V]',
         f'{names.APPLIED_COMMANDS} (sensor_msgs/JointState, out): each applied command',
         f'{names.DISPLACEMENT} (std_msgs/Float64, out): the first joint\'s x [m]',
         f'{names.DIAGNOSTICS} (diagnostic_msgs/DiagnosticArray, out): counts, once a second',
         f'~/{names.RESET} (std_srvs/Trigger): back to rest'])


def main(args: list[str] | None = None) -> None:
    """Entry point of `piezo_stage`."""
    run(names.STAGE_NODE, PiezoStageNode, args, usage=usage)


if __name__ == '__main__':
    main()
