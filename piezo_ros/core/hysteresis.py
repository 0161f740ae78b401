"""Exact, rate-independent update of the Bouc-Wen hysteresis term (eq 12).

Along a monotone voltage increment of sign s and length w, y = s z obeys
dy/dw = alpha d - c y, with c = beta - gamma while y < 0 (z moving towards zero)
and c = beta + gamma once y >= 0. Each branch is linear in w, so it has a closed
form; y crosses zero at most once per increment.
"""
from __future__ import annotations

import math


SERIES_BELOW = 1e-5  # |c w| under which the series are exact to round-off (and denormal-safe)


def _relaxation(c: float, w: float) -> float:
    """Return (1 - exp(-c w)) / c, and its limit w at c = 0."""
    x = c * w
    if abs(x) < SERIES_BELOW:
        return w * (1.0 - x / 2.0 + x * x / 6.0)
    return -math.expm1(-x) / c


def crossing(c: float, q: float) -> float:
    """Voltage travel log(1 + c q) / c at which z reaches zero from -q alpha d (q at c = 0)."""
    x = c * q
    if abs(x) < SERIES_BELOW:
        return q * (1.0 - x / 2.0 + x * x / 3.0)
    return math.log1p(x) / c


def hysteresis_update(z: float, du: float, alpha_d: float, beta: float, gamma: float) -> float:
    """Return z after the voltage changes by du along a monotone path.

    Args:
        z: Hysteresis term before the increment [m].
        du: Voltage increment [V].
        alpha_d: Product alpha * d [m/V].
        beta: Bouc-Wen beta [1/V].
        gamma: Bouc-Wen gamma [1/V].

    Returns:
        The exact hysteresis term after the increment [m].
    """
    if du > 0.0:
        s, w = 1.0, du
    elif du < 0.0:
        s, w = -1.0, -du
    else:
        return z
    y = s * z
    if y < 0.0:
        c = beta - gamma
        w_cross = crossing(c, -y / alpha_d) if alpha_d > 0.0 else math.inf
        if w < w_cross:
            return s * (y * math.exp(-c * w) + alpha_d * _relaxation(c, w))
        w -= w_cross
        y = 0.0
    c = beta + gamma
    return s * (y * math.exp(-c * w) + alpha_d * _relaxation(c, w))
