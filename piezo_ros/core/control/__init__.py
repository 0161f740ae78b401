"""Closed-loop positioning, pure library: the exact inverse of the hysteresis, feedforward
through the inverse dynamics, references with known derivatives, PID, and the servo made of
them."""
from __future__ import annotations

from piezo_ros.core.control.feedforward import feedforward, quasi_static
from piezo_ros.core.control.inverse import InverseHysteresis, check_invertible, monotonicity
from piezo_ros.core.control.pid import Pid, PidGains
from piezo_ros.core.control.reference import RoundedTriangle
from piezo_ros.core.control.servo import SensorModel, Servo

__all__ = ['InverseHysteresis', 'Pid', 'PidGains', 'RoundedTriangle', 'SensorModel', 'Servo',
           'check_invertible', 'feedforward', 'monotonicity', 'quasi_static']
