"""Position references with known derivatives, for inverse dynamics.

The triangle's corners are rounded so that its acceleration is finite and continuous:
within corner_s of each corner the acceleration is a parabola, -(3 a / 2 tau)(1 - s^2)
for s in [-1, 1] (a the ramp slope, tau = corner_s), which turns the slope from +a to -a
and is zero at both ends. The reference is C2 and exact in closed form.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from piezo_ros.core.model.params import ParameterError


@dataclass(frozen=True)
class RoundedTriangle:
    """offset -> offset + span -> offset at frequency_hz, corners rounded over corner_s.

    Attributes:
        span_m: Height of the triangle [m].
        frequency_hz: Repetition frequency [Hz].
        corner_s: Half-width of each rounding [s]; at most a quarter period.
        offset_m: Lowest value [m] (of the sharp triangle).
    """

    span_m: float = 60e-6
    frequency_hz: float = 1.0
    corner_s: float = 0.02
    offset_m: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.span_m) and np.isfinite(self.offset_m)):
            raise ParameterError('span_m and offset_m must be finite')
        if not 0.0 < self.frequency_hz <= 1e4:
            raise ParameterError(f'frequency_hz must be in (0, 1e4], got {self.frequency_hz}')
        if not 0.0 < self.corner_s <= 0.25 / self.frequency_hz:
            raise ParameterError(f'corner_s must be in (0, a quarter period], got '
                                 f'{self.corner_s}')

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position [m], velocity [m/s] and acceleration [m/s^2] at times t [s]."""
        t = np.asarray(t, float)
        period = 1.0 / self.frequency_hz
        a = 2.0 * self.span_m / period  # ramp slope
        tau = self.corner_s
        phase = np.mod(t, period)
        # distance to the nearest corner (at 0 / period: bottom, at period / 2: top)
        top = np.abs(phase - period / 2.0) < period / 4.0
        centre = np.where(top, period / 2.0, np.where(phase < period / 2.0, 0.0, period))
        sign = np.where(top, 1.0, -1.0)  # slope turns from +a to -a at the top
        # the sharp triangle, and its rounding near the corner
        sharp = np.where(phase < period / 2.0, a * phase, a * (period - phase))
        slope = np.where(phase < period / 2.0, a, -a)
        s = (t - np.floor(t / period) * period - centre) / tau
        near = np.abs(s) < 1.0
        sc = np.clip(s, -1.0, 1.0)
        # with u = s + 1 in [0, 2]: v(u) = +a - (3a/2)(u - (u^3 - 3u^2 + 3u)/3), a turn of 2a
        u = sc + 1.0
        turned = 1.5 * (u - (sc ** 3 + 1.0) / 3.0)  # integral of (1 - s^2) from -1
        v_round = sign * (a - a * turned)
        # position: integrate v over [-1, s]: a (s + 1) - a * 1.5 ((u^2)/2 - P(s)) with
        # P(s) = integral of (s^3 + 1)/3 = (s^4/4 + s) / 3 + 1/4
        big_p = (sc ** 4 / 4.0 + sc) / 3.0 + 0.25
        moved = a * tau * (u - 1.5 * (u ** 2 / 2.0 - big_p))
        start = sign * (-a * tau)  # sharp value at s = -1 relative to the corner's value
        corner_value = np.where(top, self.span_m, 0.0)
        x_round = corner_value + start + sign * moved
        acc_round = -sign * 1.5 * a / tau * (1.0 - sc ** 2)
        x = np.where(near, x_round, sharp) + self.offset_m
        v = np.where(near, v_round, slope)
        acc = np.where(near, acc_round, 0.0)
        return x, v, acc
