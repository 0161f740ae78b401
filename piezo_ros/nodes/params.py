"""Helpers shared by the nodes for declaring and validating parameters."""
from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_service import ParameterService

from piezo_ros.core.model.params import ParameterError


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


def declare(node: Node, specs: Iterable[tuple[str, Any, ParameterDescriptor]]) -> dict[str, Any]:
    """Declare parameters and return their start-up values by name."""
    return {name: node.declare_parameter(name, default, descriptor).value
            for name, default, descriptor in specs}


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


class AtomicParameterService(ParameterService):
    """rclpy's parameter services, except that a SetParameters request is applied all or
    nothing: rclpy applies its parameters one by one, so `ros2 param load` or a client
    setting [beta, gamma] could leave half of a change applied, or refuse a valid pair
    whose first half alone is invalid. Each result then carries the request's outcome."""

    def _set_parameters_callback(self, request, response):
        node = self._get_node()
        try:
            result = node.set_parameters_atomically(
                [Parameter.from_parameter_msg(p) for p in request.parameters])
        except ParameterNotDeclaredException as exc:
            result = SetParametersResult(successful=False, reason=str(exc))
        response.results = [result] * len(request.parameters)
        return response
