"""The controller node: the servo's law in its own process, closing the loop over DDS."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from piezo_ros.core import names
from piezo_ros.core.cdr import UNDECODABLE, JointStateDecoder, decode_float64, float64_multi_array
from piezo_ros.core.control.servo import (Servo, TargetRamp, check_compensator, servo_settings,
                                          target_ramp)
from piezo_ros.core.control.targets import target_fault
from piezo_ros.core.model.params import (VOLTAGE_MAX_V, VOLTAGE_MIN_V,
                                         ParameterError, joint_limits)
from piezo_ros.nodes.diagnostics import OK, WARN, diagnostics_publisher, publish_status
from piezo_ros.nodes.params import (AtomicParameterService, declare, describe,
                                    destroyed_if_refused, guard, servo_parameters)
from piezo_ros.nodes.params import usage as params_usage
from piezo_ros.nodes.spin import run

# the servo's nominal period (the stage's default rate): the PID takes each sample's own
# interval from the stamps; a creep compensator advances by it between samples
PERIOD_S = 1e-3
PARAMETERS = (
    ('voltage_min', VOLTAGE_MIN_V, describe('lowest voltage to command [V], as the stage\'s')),
    ('voltage_max', VOLTAGE_MAX_V, describe('highest voltage to command [V], as the stage\'s')),
    ('stale_periods', 10, describe('feedback missing this many periods is stale')),
) + servo_parameters()


def _check(values: dict[str, Any], joint_names: list[str]):
    """Validate a full parameter set; raises ParameterError with the reason."""
    compensator, gains = servo_settings(values, joint_names)
    limits = joint_limits(values, len(joint_names))
    check_compensator(compensator, PERIOD_S, *limits)
    if not 1 <= values['stale_periods'] <= 10**6:
        raise ParameterError(f'stale_periods must be in [1, 1e6], got {values["stale_periods"]}')
    return compensator, gains, limits


class ControllerNode(Node):
    """Acts on every joint_states sample: the voltages for the next one, on voltage_commands.

    It runs on each feedback message (sample-synchronous, as a DSP servo does), so its period
    is the stage's and its derivatives use the samples' stamps, not receive times. Until the
    first sample it sends nothing; the first takes over the applied voltages without a jump
    and holds that position until a reference comes. Feedback missing for stale_periods
    periods is reported (log, diagnostics); the stage then holds the last voltages.
    """

    @destroyed_if_refused
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(names.CONTROLLER_NODE, start_parameter_services=False, **kwargs)
        AtomicParameterService(self)
        self._joints: list[str] = []  # those of the first feedback
        self._decode = JointStateDecoder()  # the feedback's layout, read once
        # refused at start-up, not at feedback; the joints are the feedback's, so until it
        # comes a per-joint compensator is checked for as many joints as its arrays give
        values = declare(self, PARAMETERS)
        _check(values, _placeholder_joints(values))
        guard(self, [n for n, _, _ in PARAMETERS],
              lambda v: _check(v, self._joints or _placeholder_joints(v)))
        self.add_post_set_parameters_callback(lambda _p: self._rebuild())
        self._servo: Servo | None = None
        self._ramp: TargetRamp | None = None  # target_prediction's, with the servo
        self._last_stamp_ns: int | None = None
        self._period_s = 0.0
        self._last_seen_ns = 0
        self.stale = False
        self.stale_events = 0
        self.feedback_gaps = 0  # samples after an outage, where the loop took over anew
        self.commands_sent = 0
        self._pub = self.create_publisher(Float64MultiArray, names.VOLTAGE_COMMANDS, 10)
        self._pub_diag = diagnostics_publisher(self)
        self.bad_feedback = 0  # samples refused: undecodable, or positions unfit to use
        self.foreign_feedback = 0  # samples ignored: other joints, or out of order
        # raw, decoded here: a third of the cost of rclpy's conversion, at every sample
        self.create_subscription(JointState, names.JOINT_STATES, self._on_feedback,
                                 qos_profile_sensor_data, raw=True)
        self.bad_targets = 0  # targets refused: undecodable, unknown joints, not finite
        self._decode_targets = JointStateDecoder()
        self.create_subscription(JointState, names.JOINT_COMMANDS, self._on_targets, 10,
                                 raw=True)
        self.create_subscription(Float64, names.POSITION, self._on_position, 10, raw=True)
        self.create_timer(0.01, self._check_stale)
        self.create_timer(1.0, self._publish_diagnostics)

    @property
    def servo(self) -> Servo | None:
        """The control law, once the first feedback came."""
        return self._servo

    def _rebuild(self) -> None:
        """New settings: a new servo that takes over where the old one was (bumpless)."""
        if self._servo is None:
            return
        old = self._servo
        self._servo, self._ramp = self._make(self._joints)
        self._servo.target[:] = old.target
        self._servo.engage(old.pid.u, old.reading)

    def _make(self, joints: list[str]) -> tuple[Servo, TargetRamp | None]:
        values = {n: self.get_parameter(n).value for n, _, _ in PARAMETERS}
        compensator, gains, (low, high) = _check(values, joints)
        return (Servo(compensator, gains, np.array(low), np.array(high), PERIOD_S,
                      bool(values['feedforward'])),
                target_ramp(values['target_prediction'], len(joints)))

    def _on_feedback(self, data: bytes) -> None:
        try:
            stamp, joints, (x, _, effort) = self._decode(data)
        except UNDECODABLE:
            self._refuse('undecodable bytes')
            return
        if self._servo is not None and (joints != self._joints or stamp <= self._last_stamp_ns):
            # not this loop's: another stage's joints, or a sample out of order
            self.foreign_feedback += 1
            self.get_logger().warning(
                'ignored a joint_states sample: ' + (
                    f'joints {joints}, not {self._joints}' if joints != self._joints else
                    'stamped no later than the last one used') +
                f' ({self.foreign_feedback} so far)', throttle_duration_sec=1.0)
            return
        reason = _unfit(joints, x, 'position')
        engaging = self._servo is None or (self._period_s and (
            stamp - self._last_stamp_ns) * 1e-9 > self.get_parameter(
                'stale_periods').value * self._period_s)
        if not reason and engaging:  # the voltages applied: where the loop takes over
            reason = _unfit(joints, effort, 'effort')
        if reason:
            self._refuse(reason)
            return
        self._last_seen_ns = self.get_clock().now().nanoseconds
        if self._servo is None:
            try:
                self._servo, self._ramp = self._make(joints)
            except ParameterError as exc:  # a per-joint compensator for other joints
                self._refuse(f'the compensator does not fit joints {joints}: {exc}')
                return
            self._joints = joints
            self._servo.target[:] = x
            self._servo.engage(effort, x)
            self._last_stamp_ns = stamp
            return
        gap_s = (stamp - self._last_stamp_ns) * 1e-9
        self._last_stamp_ns = stamp
        if self.stale:
            self.stale = False
            self.get_logger().info('feedback is back')
        if engaging:
            # after an outage the loop takes over again from the applied voltages, as at
            # its first sample: integrated over the gap at the error it ends with, the
            # integrator would jump by ki e gap, to the voltage limit after a long gap
            self.feedback_gaps += 1
            self._servo.engage(effort, x)
            return
        self._period_s = gap_s
        # a ramp's targets are taken at the sample's instant (they came on this clock)
        u = self._servo.step(x, gap_s) if self._ramp is None else \
            self._servo.step_ramped(x, self._ramp, stamp, gap_s)
        self._pub.publish(float64_multi_array(u))  # bytes: half the cost of the message
        self.commands_sent += 1

    def _refuse(self, reason: str) -> None:
        self.bad_feedback += 1
        self.get_logger().warning(f'refused a joint_states sample: {reason} '
                                  f'({self.bad_feedback} so far)', throttle_duration_sec=1.0)

    def _on_targets(self, data: bytes) -> None:
        try:
            _, joint_names, (position, _, _) = self._decode_targets(data)
        except UNDECODABLE:
            self._refuse_target('undecodable joint_commands bytes')
            return
        if self._servo is None or not len(position):
            return
        index = {n: i for i, n in enumerate(self._joints)}
        reason = target_fault(joint_names, position, index)
        if reason:
            self._refuse_target(f'targets {list(joint_names)}: {reason}')
            return
        self._retarget(position, np.array([index[n] for n in joint_names]))

    def _on_position(self, data: bytes) -> None:
        try:
            value = decode_float64(data)
        except UNDECODABLE:
            self._refuse_target('undecodable position bytes')
            return
        if self._servo is not None:
            reason = target_fault(self._joints, np.full(len(self._joints), value), self._joints)
            if reason:
                self._refuse_target(f'position: {reason}')
            else:
                self._retarget(np.array([value]), None)

    def _retarget(self, values: np.ndarray, joints: np.ndarray | None) -> None:
        """New targets for every joint (or those indexed by joints), now; a ramp is
        continued from them."""
        if self._ramp is not None:
            self._ramp.set(self.get_clock().now().nanoseconds, values, joints,
                           self._servo.target)
        self._servo.target[slice(None) if joints is None else joints] = values

    def _refuse_target(self, reason: str) -> None:
        self.bad_targets += 1
        self.get_logger().warning(f'rejected {reason} ({self.bad_targets} so far)',
                                  throttle_duration_sec=1.0)

    def _check_stale(self) -> None:
        if self._servo is None or self.stale or not self._period_s:
            return
        silent_s = (self.get_clock().now().nanoseconds - self._last_seen_ns) * 1e-9
        if silent_s > self.get_parameter('stale_periods').value * self._period_s:
            self.stale = True
            self.stale_events += 1
            self.get_logger().warning(
                f'no usable joint_states for {silent_s * 1e3:.1f} ms: feedback is stale, sending '
                'nothing (the stage holds the last voltages)')

    def _publish_diagnostics(self) -> None:
        values = {'stale': int(self.stale), 'stale_events': self.stale_events,
                  'feedback_gaps': self.feedback_gaps, 'bad_feedback': self.bad_feedback,
                  'bad_targets': self.bad_targets,
                  'foreign_feedback': self.foreign_feedback,
                  'commands_sent': self.commands_sent, 'period_s': self._period_s,
                  'targets_clamped': self._servo.targets_clamped if self._servo else 0}
        publish_status(self, self._pub_diag, WARN if self.stale else OK,
                       'feedback stale' if self.stale else 'ok', 'piezo_controller', values)


def _placeholder_joints(values: dict[str, Any]) -> list[str]:
    """Names for as many joints as the longest compensator_* array gives (one if none)."""
    lengths = [np.size(v) for n, v in values.items()
               if n.startswith('compensator_') and not isinstance(v, str)]
    return [f'joint{i}' for i in range(max(lengths, default=1))]


def _unfit(joints: list[str], values: np.ndarray, field: str) -> str:
    """Why values cannot serve as one number per joint, or ''."""
    if not joints:
        return 'no joint names'
    if values.size != len(joints):
        return f'{values.size} {field} value(s) for {len(joints)} joint(s)'
    if not (math.isfinite(values.item()) if values.size == 1 else np.isfinite(values).all()):
        return f'a non-finite {field}'  # (one joint: a float's check, cheaper than numpy's)
    return ''


def usage() -> str:
    """`piezo_controller --help`."""
    return params_usage(
        names.CONTROLLER_NODE, 'A position controller for the stage: inverse hysteresis '
        'feedforward and PID on joint_states, voltages out.', PARAMETERS,
        [f'{names.JOINT_STATES} (sensor_msgs/JointState, in): the stage\'s feedback',
         f'{names.JOINT_COMMANDS} (sensor_msgs/JointState, in): position targets [m] by name',
         f'{names.POSITION} (std_msgs/Float64, in): target [m], every joint',
         f'{names.VOLTAGE_COMMANDS} (std_msgs/Float64MultiArray, out): volts, one per joint',
         f'{names.DIAGNOSTICS} (diagnostic_msgs/DiagnosticArray, out)'])


def main(args: list[str] | None = None) -> None:
    """Entry point of `piezo_controller`."""
    run(names.CONTROLLER_NODE, ControllerNode, args, usage=usage)


if __name__ == '__main__':
    main()
