"""Pure-Python core of piezo_ros: no rclpy import anywhere below this package."""
from __future__ import annotations

from piezo_ros.core.hysteresis import hysteresis_update
from piezo_ros.core.model import PiezoStage, SimulationResult, StageState, simulate
from piezo_ros.core.params import (ParameterError, StageParams, validate_rate,
                                   validate_voltage_range)

__all__ = [
    'ParameterError',
    'PiezoStage',
    'SimulationResult',
    'StageParams',
    'StageState',
    'hysteresis_update',
    'simulate',
    'validate_rate',
    'validate_voltage_range',
]
