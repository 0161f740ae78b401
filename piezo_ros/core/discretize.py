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
