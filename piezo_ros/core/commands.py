"""Validation of voltage commands, as an amplifier input stage would do it."""
from __future__ import annotations

import enum
import math

from piezo_ros.core.params import validate_voltage_range


class Verdict(enum.Enum):
    """What happened to a command."""

    ACCEPTED = 'accepted'
    CLAMPED = 'clamped'
    REJECTED = 'rejected'


class CommandFilter:
    """Rejects non-finite commands, clamps the rest to [voltage_min, voltage_max], counts both."""

    def __init__(self, voltage_min: float, voltage_max: float) -> None:
        self.set_limits(voltage_min, voltage_max)
        self.rejected = 0
        self.clamped = 0

    def set_limits(self, voltage_min: float, voltage_max: float) -> None:
        """Change the limits.

        Raises:
            ParameterError: If the range is invalid.
        """
        self.voltage_min, self.voltage_max = validate_voltage_range(voltage_min, voltage_max)

    def filter(self, u: float) -> tuple[float | None, Verdict]:
        """Return the voltage to apply (None if rejected) and the verdict."""
        if not math.isfinite(u):
            self.rejected += 1
            return None, Verdict.REJECTED
        if u < self.voltage_min or u > self.voltage_max:
            self.clamped += 1
            return min(max(u, self.voltage_min), self.voltage_max), Verdict.CLAMPED
        return u, Verdict.ACCEPTED
