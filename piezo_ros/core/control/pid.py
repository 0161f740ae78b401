"""PID for a nanopositioner, vectorised over joints.

Derivative on the measurement (a step of the target gives no kick), filtered by a first
order lag; the output clamped to the voltage limits and, optionally, slew-rate limited;
the integrator frozen while the output is held at a limit in the direction the error
pushes (conditional integration), so it does not wind up; `track` makes a switch from
another source of voltage bumpless.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from piezo_ros.core.model.params import ParameterError


@dataclass(frozen=True)
class PidGains:
    """Gains in SI units: the output is volts, the error metres. The defaults suit Table 1
    at 1 kHz: 3 V per µm, and an integral zero at ki / kp = 73 rad/s on the stage's slow
    pole; a 20 µm step overshoots about 4 % and settles to 0.01 % in about 110 ms.

    Attributes:
        kp: Proportional gain [V/m].
        ki: Integral gain [V/(m s)].
        kd: Derivative gain [V s/m].
        derivative_filter_s: Time constant of the derivative's first-order filter [s].
        slew_v_per_s: Largest change of the output per second [V/s]; inf = none.
    """

    kp: float = 3.0e6
    ki: float = 2.2e8
    kd: float = 0.0
    derivative_filter_s: float = 1e-3
    slew_v_per_s: float = math.inf

    def __post_init__(self) -> None:
        for name in ('kp', 'ki', 'kd', 'derivative_filter_s'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and 0.0 <= value <= 1e15):
                raise ParameterError(f'{name} must be a finite number in [0, 1e15], got '
                                     f'{value!r}')
        if not (self.slew_v_per_s > 0.0) or math.isnan(self.slew_v_per_s):
            raise ParameterError(f'slew_v_per_s must be > 0 (inf: none), got '
                                 f'{self.slew_v_per_s}')


class Pid:
    """One PID per joint; `update` once per control period."""

    def __init__(self, gains: PidGains, voltage_min: np.ndarray, voltage_max: np.ndarray) -> None:
        self.gains = gains
        self.voltage_min = np.asarray(voltage_min, float)
        self.voltage_max = np.asarray(voltage_max, float)
        n = self.voltage_min.size
        self.integral = np.zeros(n)  # the integrator's contribution [V]
        self._derivative = np.zeros(n)
        self._last_measurement: np.ndarray | None = None
        self.u = np.zeros(n)
        self.saturated = np.zeros(n, bool)
        self._one = n == 1
        # one joint's constants as floats: its limits, and whether it slews
        self._limits_one = (self.voltage_min.item(), self.voltage_max.item(),
                            math.isfinite(gains.slew_v_per_s)) if n == 1 else None

    def track(self, u: np.ndarray, feedforward: np.ndarray | float = 0.0,
              error: np.ndarray | float = 0.0) -> None:
        """Make the next output continue from u (bumpless switch): the integrator takes
        up what the feedforward and the proportional part do not give."""
        self.u = np.array(np.broadcast_to(u, self.u.shape), float)
        self.integral = self.u - feedforward - self.gains.kp * np.asarray(error, float)
        self._derivative[:] = 0.0
        self._last_measurement = None

    def update(self, target: np.ndarray, measurement: np.ndarray, dt_s: float,
               feedforward: np.ndarray | float = 0.0) -> np.ndarray:
        """The voltages for the next period (few numpy calls: on one joint, each costs more
        than its arithmetic).

        Raises:
            ParameterError: If dt_s is not a positive finite period, or a target, measurement
                or feedforward is NaN or infinite; nothing changes (it would stay in the
                integrator for good).
        """
        if self._one:
            return np.array([self.update_one(_as_float(target), _as_float(measurement), dt_s,
                                             _as_float(feedforward))])
        g = self.gains
        _check_period(dt_s)
        error = np.asarray(target, float) - measurement
        derivative = self._derivative
        if self._last_measurement is not None and g.kd:
            rate = -(measurement - self._last_measurement) / dt_s
            alpha = dt_s / (g.derivative_filter_s + dt_s)
            derivative = derivative + alpha * (g.kd * rate - derivative)
        candidate = self.integral + g.ki * error * dt_s
        raw = g.kp * error
        raw += feedforward
        raw += candidate
        if g.kd:
            raw += derivative
        if not np.isfinite(raw).all():  # every input is in it (0 * NaN is NaN)
            raise ParameterError(_NOT_FINITE)
        self._derivative = derivative
        self._last_measurement = np.array(measurement, float)
        # np.minimum of np.maximum: cheaper than np.clip
        u = np.minimum(np.maximum(raw, self.voltage_min), self.voltage_max)
        if math.isfinite(g.slew_v_per_s):
            step = g.slew_v_per_s * dt_s
            u = np.minimum(np.maximum(u, self.u - step), self.u + step)
        # integrate only where the output is free to follow, or the error pulls it back:
        # held where a limit cut the output on the side the error pushes it (a product
        # that underflows to 0 integrates less than 1e-290 V)
        held = (raw - u) * error > 0.0
        self.integral = np.where(held, self.integral, candidate)
        self.saturated = u != raw
        self.u = u
        return u.copy()

    def update_one(self, target: float, measurement: float, dt_s: float,
                   feedforward: float = 0.0) -> float:
        """`update` of a one-joint PID on floats: the same arithmetic in the same order, so
        the same voltage to the bit, at a fraction of the cost (the state stays in its
        arrays, written in place). Raises as `update`."""
        g = self.gains
        if not (dt_s > 0.0 and dt_s < math.inf):  # _check_period's test, inline
            _check_period(dt_s)
        error = target - measurement
        last = self._last_measurement
        derivative = self._derivative.item()
        if last is not None and g.kd:
            rate = -(measurement - last.item()) / dt_s
            alpha = dt_s / (g.derivative_filter_s + dt_s)
            derivative = derivative + alpha * (g.kd * rate - derivative)
        candidate = self.integral.item() + g.ki * error * dt_s
        raw = g.kp * error
        raw += feedforward
        raw += candidate
        if g.kd:
            raw += derivative
        if not math.isfinite(raw):
            raise ParameterError(_NOT_FINITE)
        self._derivative[0] = derivative
        if last is None:
            self._last_measurement = np.array([measurement])
        else:
            last[0] = measurement
        voltage_min, voltage_max, slews = self._limits_one
        u = min(max(raw, voltage_min), voltage_max)
        if slews:
            step = g.slew_v_per_s * dt_s
            previous = self.u.item()
            u = min(max(u, previous - step), previous + step)
        if not (raw - u) * error > 0.0:  # held at a limit the error pushes against
            self.integral[0] = candidate
        self.saturated[0] = u != raw
        self.u[0] = u
        return u


_NOT_FINITE = 'the PID needs a finite target, measurement and feedforward'


def _check_period(dt_s: float) -> None:
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        raise ParameterError(f'dt_s must be a positive finite period, got {dt_s}')


def _as_float(value: np.ndarray | float) -> float:
    """One number (a float, or an array of one element) as a float."""
    return value if type(value) is float else float(np.asarray(value).item())
