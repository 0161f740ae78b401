"""The stage node: voltage in, displacement out, at a fixed timer rate."""
from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from piezo_ros.core.model.commands import CommandFilter, Verdict
from piezo_ros.core.model.stage import PiezoStage
from piezo_ros.core.model.params import (RATE_HZ_MAX, RATE_HZ_MIN, ParameterError, StageParams,
                                   validate_rate)
from piezo_ros.core.model.runner import StageRunner
from piezo_ros.nodes.intake import queued
from piezo_ros.nodes.params import declare, describe, guard
from piezo_ros.nodes.realtime import PARAMETER as REALTIME, scheduling
from piezo_ros.nodes.spin import EXECUTORS, run

_DEFAULTS = StageParams()
PHYSICAL = ('m', 'b', 'k', 'd', 'alpha', 'beta', 'gamma', 'f_ext')
PARAMETERS = (
    ('rate_hz', 1000.0, describe('model step and publish rate [Hz]', RATE_HZ_MIN, RATE_HZ_MAX)),
    ('m', _DEFAULTS.m, describe('moving mass [kg], > 0')),
    ('b', _DEFAULTS.b, describe('damping [N s/m], >= 0')),
    ('k', _DEFAULTS.k, describe('stiffness [N/m], > 0')),
    ('d', _DEFAULTS.d, describe('piezoelectric constant [m/V], > 0')),
    ('alpha', _DEFAULTS.alpha, describe('Bouc-Wen alpha, >= 0')),
    ('beta', _DEFAULTS.beta, describe('Bouc-Wen beta [1/V], >= |gamma|')),
    ('gamma', _DEFAULTS.gamma, describe('Bouc-Wen gamma [1/V], |gamma| <= beta')),
    ('f_ext', _DEFAULTS.f_ext, describe('external force on the stage [N]')),
    ('voltage_min', -30.0, describe('lowest voltage the amplifier applies [V]')),
    ('voltage_max', 150.0, describe('highest voltage the amplifier applies [V]')),
)
EXECUTOR = ('executor', 'events', ParameterDescriptor(
    description='executor of the process: events (rclpy EventsExecutor) or single',
    read_only=True))


def _check(values: dict[str, Any]) -> tuple[StageParams, float, CommandFilter]:
    """Validate a full parameter set; raises ParameterError with the reason."""
    params = StageParams(**{n: values[n] for n in PHYSICAL})
    limits = CommandFilter(values['voltage_min'], values['voltage_max'])
    return params, validate_rate(values['rate_hz']), limits


class PiezoStageNode(Node):
    """Publishes displacement, hysteresis and applied voltage of the simulated stage each tick."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('piezo_stage', **kwargs)
        params, rate_hz, self._filter = _check(declare(self, PARAMETERS))
        if declare(self, [EXECUTOR, REALTIME])['executor'] not in EXECUTORS:
            raise ParameterError(f'executor must be one of {", ".join(EXECUTORS)}')
        self._runner = StageRunner(PiezoStage(params, 1.0 / rate_hz), _period_ns(rate_hz))
        self._pub_x = self.create_publisher(Float64, 'displacement', 10)
        self._pub_z = self.create_publisher(Float64, 'hysteresis', 10)
        self._pub_u = self.create_publisher(Float64, 'applied_voltage', 10)
        self._pub_diag = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self._sub = self.create_subscription(Float64, 'voltage', self._on_voltage, 10)
        self.create_service(Trigger, 'reset', self._on_reset)
        guard(self, [name for name, _, _ in PARAMETERS], _check)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._ticks = self._late_ticks = 0
        self._timer = self._start_timer(rate_hz)
        self.create_timer(1.0, self._publish_diagnostics)

    @property
    def commands(self) -> CommandFilter:
        """Validation of commands, with its counts of rejected and clamped ones."""
        return self._filter

    @property
    def runner(self) -> StageRunner:
        """The clock-driven model, for inspection."""
        return self._runner

    def _start_timer(self, rate_hz: float):
        now = self.get_clock().now().nanoseconds
        if self._runner.t_ns is None and now > 0:
            self._runner.start(now)
        return self.create_timer(1.0 / rate_hz, self._on_tick)

    def _on_tick(self) -> None:
        result = self._runner.advance_to(self.get_clock().now().nanoseconds)
        if result.jumped_back:
            self.get_logger().warning(
                'clock went backwards: holding the state and restarting time at '
                f'{self._runner.t_ns * 1e-9:.6f} s')
        self._ticks += 1
        self._late_ticks += result.steps > 1
        stage = self._runner.stage
        self._pub_x.publish(Float64(data=stage.x))
        self._pub_z.publish(Float64(data=stage.z))
        self._pub_u.publish(Float64(data=stage.u))

    def _on_voltage(self, msg: Float64) -> None:
        now = self.get_clock().now().nanoseconds
        self._command(msg.data, now)
        for more in queued(self._sub):  # a burst of commands in one wake-up
            self._command(more.data, now)

    def _command(self, value: float, now_ns: int) -> None:
        u, verdict = self._filter.filter(value)
        if verdict is Verdict.REJECTED:
            self.get_logger().warning(
                f'rejected non-finite voltage command {value} '
                f'({self._filter.rejected} so far); holding the last valid one',
                throttle_duration_sec=1.0)
            return
        if verdict is Verdict.CLAMPED:
            self.get_logger().warning(
                f'clamped voltage command {value} V to {u} V '
                f'({self._filter.clamped} so far)', throttle_duration_sec=1.0)
        self._runner.command(now_ns, u)

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._runner.clear()
        self._runner.stage.reset()
        self.get_logger().info('stage reset to rest (x = v = z = 0, u = 0 V)')
        response.success, response.message = True, 'stage at rest, 0 V applied'
        return response

    def _on_parameters_set(self, parameters: list[Parameter]) -> None:
        names = {p.name for p in parameters}
        values = {n: self.get_parameter(n).value for n, _, _ in PARAMETERS}
        params, rate_hz, new_filter = _check(values)
        self._filter.set_limits(new_filter.voltage_min, new_filter.voltage_max)
        low, high, held = new_filter.voltage_min, new_filter.voltage_max, self._runner.stage.u
        if not low <= held <= high:
            self._runner.stage.apply(min(max(held, low), high))
        self._runner.stage.configure(params=params)
        if 'rate_hz' in names and _period_ns(rate_hz) != self._runner.period_ns:
            self._runner.set_period(_period_ns(rate_hz), self.get_clock().now().nanoseconds)
            self.destroy_timer(self._timer)
            self._timer = self._start_timer(rate_hz)
        if names & set(values):
            self.get_logger().info(f'parameters now {sorted(names & set(values))} -> '
                                   f'{ {n: values[n] for n in sorted(names & set(values))} }')

    def _publish_diagnostics(self) -> None:
        r, f = self._runner, self._filter
        values = {'ticks': self._ticks, 'late_ticks': self._late_ticks,
                  'rejected_commands': f.rejected, 'clamped_commands': f.clamped,
                  'time_jumps_back': r.time_jumps_back,
                  'model_time_s': (r.t_ns or 0) * 1e-9, 'applied_voltage_v': r.stage.u,
                  'scheduling': scheduling()}
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if not (f.rejected or f.clamped) else DiagnosticStatus.WARN,
            name=self.get_fully_qualified_name(), hardware_id='piezo_stage (simulated)',
            message='ok' if not (f.rejected or f.clamped) else 'commands rejected or clamped',
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._pub_diag.publish(array)


def _period_ns(rate_hz: float) -> int:
    return round(1e9 / rate_hz)


def main(args: list[str] | None = None) -> None:
    """Entry point of `piezo_stage`."""
    run('piezo_stage', PiezoStageNode, args)


if __name__ == '__main__':
    main()
