"""The entry-point pattern of every executable: init, build the node, spin, end quietly."""
from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

from piezo_ros.core.params import ParameterError


def run(name: str, factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """Spin the node made by factory until Ctrl-C, SIGTERM or an external shutdown.

    Invalid start-up parameters end the process with status 2 and one log line.
    """
    rclpy.init(args=args)
    try:
        try:
            node = factory()
        except (ParameterError, ParameterException) as exc:
            rclpy.logging.get_logger(name).fatal(f'invalid parameters: {exc}')
            sys.exit(2)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():
            raise
        # a signal shut the context down while a callback was publishing: a normal end
    finally:
        rclpy.try_shutdown()
