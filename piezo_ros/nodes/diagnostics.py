"""The one status a node publishes on `diagnostics` each second, sent as serialized bytes
(see piezo_ros.core.cdr.diagnostic_array: 0.6 of the cost of the message)."""
from __future__ import annotations

from collections.abc import Mapping

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.publisher import Publisher

from piezo_ros.core import names
from piezo_ros.core.cdr import diagnostic_array

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels
QOS_DEPTH = 10


def diagnostics_publisher(node: Node) -> Publisher:
    """The node's publisher of DiagnosticArray on `diagnostics`."""
    return node.create_publisher(DiagnosticArray, names.DIAGNOSTICS, QOS_DEPTH)


def publish_status(node: Node, publisher: Publisher, level: int, message: str,
                   hardware_id: str, values: Mapping[str, object]) -> None:
    """One DiagnosticArray stamped now on the node's clock, with the node's status named
    by its fully qualified name; values are sent as str()."""
    publisher.publish(diagnostic_array(node.get_clock().now().nanoseconds, level,
                                       node.get_fully_qualified_name(), message, hardware_id,
                                       values))
