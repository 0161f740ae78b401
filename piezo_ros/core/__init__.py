"""Pure-Python core of piezo_ros: no rclpy import anywhere below this package.

One folder per concern: `model/` (the stage), `signals/` (waveforms), `bag/`,
`analysis/`; `names` holds the node and topic names every tool uses.
"""
from __future__ import annotations

from piezo_ros.core.model.hysteresis import BoucWen, Hysteresis, hysteresis_update
from piezo_ros.core.model.params import (ParameterError, StageParams, joint_params,
                                         validate_rate, validate_voltage_range)
from piezo_ros.core.model.replay import replay
from piezo_ros.core.model.stage import PiezoStage, SimulationResult, StageState, simulate

__all__ = [
    'BoucWen',
    'Hysteresis',
    'ParameterError',
    'PiezoStage',
    'SimulationResult',
    'StageParams',
    'StageState',
    'hysteresis_update',
    'joint_params',
    'replay',
    'simulate',
    'validate_rate',
    'validate_voltage_range',
]
