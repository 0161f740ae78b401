"""Helpers shared by the nodes for declaring and validating parameters."""
from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.node import Node
from rclpy.parameter import Parameter

from piezo_ros.core.control.pid import PidGains
from piezo_ros.core.control.servo import COMPENSATOR_FILE, SLEW_NONE_V_PER_S, TARGET_PREDICTION
from piezo_ros.core.model.params import PHYSICAL, ParameterError, StageParams, yaml_float_hint
from piezo_ros.nodes.rclpy_compat import SetParametersService


def destroyed_if_refused(init: Callable[..., None]) -> Callable[..., None]:
    """Wrap a node's __init__ so that a node whose parameters (or anything else) are refused
    destroys itself before the error goes on: left alone in a test's process, its entities
    (the /clock subscription under use_sim_time) stay in the graph and its name taken on
    /rosout until the garbage collector finds it."""
    @functools.wraps(init)
    def wrapped(self: Node, *args: Any, **kwargs: Any) -> None:
        try:
            init(self, *args, **kwargs)
        except BaseException:
            if hasattr(self, 'handle'):  # Node.__init__ made its rcl node
                Node.destroy_node(self)  # not the node's own: it may need what is not made
            raise
    return wrapped


def describe(description: str, low: float | None = None,
             high: float | None = None) -> ParameterDescriptor:
    """A descriptor with a description and, when both bounds are given, a floating-point range."""
    descriptor = ParameterDescriptor(description=description)
    if low is not None and high is not None:
        descriptor.floating_point_range = [FloatingPointRange(from_value=low, to_value=high)]
    return descriptor


PER_JOINT = ' (a number for every joint, or an array with one per joint)'


def per_joint(description: str) -> ParameterDescriptor:
    """A descriptor for a number of every joint or an array of one per joint."""
    return ParameterDescriptor(description=description + PER_JOINT, dynamic_typing=True)


def servo_parameters(scope: str = '') -> tuple[tuple[str, Any, ParameterDescriptor], ...]:
    """The servo law's parameters (core.control.servo.servo_settings reads them), as the
    stage's servo and piezo_controller declare them; scope begins each description."""
    gains, model = PidGains(), StageParams()
    return (
        ('feedforward', True, describe(f'{scope}add the inverse hysteresis of the compensator')),
        ('kp', gains.kp, describe(f'{scope}proportional gain [V/m]')),
        ('ki', gains.ki, describe(f'{scope}integral gain [V/(m s)]')),
        ('kd', gains.kd, describe(f'{scope}derivative gain [V s/m], on the measurement')),
        ('derivative_filter_s', gains.derivative_filter_s,
         describe(f'{scope}time constant of the derivative filter [s]')),
        ('slew_v_per_s', SLEW_NONE_V_PER_S,
         describe(f'{scope}largest output change [V/s]; 1.0e12 = none')),
        (TARGET_PREDICTION[0], TARGET_PREDICTION[1], describe(scope + TARGET_PREDICTION[2])),
        (COMPENSATOR_FILE[0], COMPENSATOR_FILE[1], describe(scope + COMPENSATOR_FILE[2])),
    ) + tuple((f'compensator_{n}', getattr(model, n), per_joint(
        f'{scope}the compensator\'s model of the stage, {n} (Table 1 unless set)'))
        for n in PHYSICAL)


def declare(node: Node, specs: Iterable[tuple[str, Any, ParameterDescriptor]]) -> dict[str, Any]:
    """Declare parameters and return their start-up values by name.

    A parameter whose default is a float stays a double (or double array) whatever YAML
    type a value arrives as: `-p alpha:=1` or `ros2 param set ... alpha 1` send an integer,
    which a dynamically typed parameter would otherwise keep as its type.
    """
    specs = list(specs)
    doubles = {name for name, default, _ in specs if type(default) is float}
    values = {}
    for name, default, descriptor in specs:
        value = node.declare_parameter(name, default, descriptor).value
        if name in doubles and _is_integer(value):
            node.set_parameters([_as_double(Parameter(name, value=value))])
            value = node.get_parameter(name).value
        values[name] = value
    if doubles:
        node.add_pre_set_parameters_callback(
            lambda parameters: [_as_double(p) if p.name in doubles else p for p in parameters])
    return values


def _is_integer(value: Any) -> bool:
    """An integer, or a non-empty array of them (not a bool)."""
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        values = list(value)
        return bool(values) and all(_is_integer(v) for v in values)
    return isinstance(value, int) and not isinstance(value, bool)


def _as_double(parameter: Parameter) -> Parameter:
    """An integer (array) parameter as a double (array) one; any other as it is."""
    if parameter.type_ is Parameter.Type.INTEGER:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    if parameter.type_ is Parameter.Type.INTEGER_ARRAY:
        return Parameter(parameter.name, Parameter.Type.DOUBLE_ARRAY,
                         [float(v) for v in parameter.value])
    return parameter


def guard(node: Node, names: Iterable[str],
          check: Callable[[dict[str, Any]], object]) -> None:
    """Reject parameter sets for which check(all current values with the changes) raises.

    The reason `ros2 param set` shows is the ParameterError's message.
    """
    watched = set(names)

    def on_set(parameters: list[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters if p.name in watched}
        if not changes:
            return SetParametersResult(successful=True)
        values = {n: node.get_parameter(n).value for n in watched} | changes
        try:
            check(values)
        except ParameterError as exc:
            node.get_logger().warning(f'rejected parameter change {changes}: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)


class AtomicParameterService(SetParametersService):
    """rclpy's parameter services, except that a SetParameters request is applied all or
    nothing: rclpy applies its parameters one by one, so `ros2 param load` or a client
    setting [beta, gamma] could leave half of a change applied, or refuse a valid pair
    whose first half alone is invalid. Each result then carries the request's outcome."""

    def set_parameters(self, request, response):
        node = self.node()
        parameters = [Parameter.from_parameter_msg(p) for p in request.parameters]
        try:
            hint = next(filter(None, (_string_for_a_double(node, p) for p in parameters)), None)
            result = SetParametersResult(successful=False, reason=hint) if hint else \
                node.set_parameters_atomically(parameters)
        except ParameterNotDeclaredException as exc:
            result = SetParametersResult(successful=False, reason=str(exc))
        response.results = [result] * len(request.parameters)
        return response


def _string_for_a_double(node: Node, parameter: Parameter) -> str | None:
    """The YAML 1.1 hint for a number sent as a string to a double parameter, else None
    (rclpy's own reason would only name the types)."""
    if parameter.type_ is not Parameter.Type.STRING or not node.has_parameter(parameter.name):
        return None
    if node.get_parameter(parameter.name).type_ not in (Parameter.Type.DOUBLE,
                                                        Parameter.Type.DOUBLE_ARRAY):
        return None
    return yaml_float_hint(parameter.name, parameter.value)


def usage(executable: str, summary: str, specs: Iterable[tuple[str, Any, ParameterDescriptor]],
          interfaces: Iterable[str]) -> str:
    """What `ros2 run piezo_ros <executable> --help` prints: the parameters with their
    defaults and descriptions, the topics and services, and where the reference is."""
    lines = [f'usage: ros2 run piezo_ros {executable} [--ros-args -p NAME:=VALUE ... '
             '--params-file FILE -r __ns:=/NAMESPACE]', '', summary, '', 'parameters:']
    lines += [f'  {name} (default {default!r}): {descriptor.description}'
              for name, default, descriptor in specs]
    lines += ['', 'topics and services (relative: they follow the namespace):']
    lines += [f'  {line}' for line in interfaces]
    lines += ['', 'reference: docs/nodes.md in the piezo_ros sources', '']
    return '\n'.join(lines)
