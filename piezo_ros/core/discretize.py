"""Exact zero-order-hold discretisation of the linear stage m x'' + b x' + k x = F."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import expm


class Zoh(NamedTuple):
    """x_{n+1} = Phi x_n + Gamma F_n for the state [x, v] and a force held over dt."""

    p00: float
    p01: float
    p10: float
    p11: float
    g0: float
    g1: float


def zoh(m: float, b: float, k: float, dt: float) -> Zoh:
    """Return Phi = exp(A dt) and Gamma = int_0^dt exp(A s) ds B for the stage.

    Computed from the exponential of the augmented matrix [[A, B], [0, 0]] dt,
    which needs no inverse of A and is exact to round-off for any dt.
    """
    aug = np.array([[0.0, 1.0, 0.0],
                    [-k / m, -b / m, 1.0 / m],
                    [0.0, 0.0, 0.0]]) * dt
    e = expm(aug)
    return Zoh(float(e[0, 0]), float(e[0, 1]), float(e[1, 0]), float(e[1, 1]),
               float(e[0, 2]), float(e[1, 2]))


def compose(first: Zoh, then: Zoh) -> Zoh:
    """The map of `first` followed by `then` (both with the same held force)."""
    a, b = first, then
    return Zoh(b.p00 * a.p00 + b.p01 * a.p10, b.p00 * a.p01 + b.p01 * a.p11,
               b.p10 * a.p00 + b.p11 * a.p10, b.p10 * a.p01 + b.p11 * a.p11,
               b.p00 * a.g0 + b.p01 * a.g1 + b.g0, b.p10 * a.g0 + b.p11 * a.g1 + b.g1)


def power(step: Zoh, n: int) -> Zoh:
    """n steps of a held force in one map, by binary powering (O(log n), no expm)."""
    result, base = None, step
    while n:
        if n & 1:
            result = base if result is None else compose(result, base)
        n >>= 1
        if n:
            base = compose(base, base)
    if result is None:
        raise ValueError('power needs n >= 1')
    return result
