"""Exact zero-order-hold discretisation of the linear stage m x'' + b x' + k x = F."""
from __future__ import annotations

from typing import NamedTuple

import math

import numpy as np


class Zoh(NamedTuple):
    """x_{n+1} = Phi x_n + Gamma F_n for the state [x, v] and a force held over dt."""

    p00: float
    p01: float
    p10: float
    p11: float
    g0: float
    g1: float


def zoh(m: float, b: float, k: float, dt: float) -> Zoh:
    """Return Phi = exp(A dt) and Gamma = int_0^dt exp(A s) ds B for the stage, in closed form.

    With s = -b / 2m and q^2 = s^2 - k/m (the poles are s +- q),
    exp(A t) = e^{st} [cosh(qt) I + sinh(qt)/q (A - sI)], with cos and sin for q^2 < 0
    (underdamped) and the limit t for q = 0 (critical). Gamma = A^-1 (Phi - I) B.
    """
    s = -b / (2.0 * m)
    q2 = s * s - k / m
    e = math.exp(s * dt)
    if q2 > 0.0:
        q = math.sqrt(q2)
        if q * dt < 20.0:
            c, sh = e * math.cosh(q * dt), e * math.sinh(q * dt) / q
        else:  # far apart poles over a long step: avoid overflow of cosh/sinh
            e1, e2 = math.exp((s + q) * dt), math.exp((s - q) * dt)
            c, sh = 0.5 * (e1 + e2), 0.5 * (e1 - e2) / q
    elif q2 < 0.0:
        w = math.sqrt(-q2)
        c, sh = e * math.cos(w * dt), e * math.sin(w * dt) / w
    else:
        c, sh = e, e * dt
    return Zoh(c - s * sh, sh, -k / m * sh, c + s * sh, (1.0 - c + s * sh) / k, sh / m)


class JointZoh:
    """The ZOH coefficients of many joints, computed once per distinct (m, b, k).

    Joints usually share their mechanics, so a partial step (a command between grid
    points) costs one closed form, not one per joint.
    """

    def __init__(self, m: np.ndarray, b: np.ndarray, k: np.ndarray) -> None:
        mbk = np.array((m, b, k), float).T
        if len(mbk) == 1 or (mbk == mbk[0]).all():  # the usual case, without np.unique's sort
            self.groups, self._inverse = mbk[:1], np.zeros(len(mbk), np.int64)
            return
        self.groups, self._inverse = np.unique(mbk, axis=0, return_inverse=True)
        self._inverse = self._inverse.reshape(-1)

    def at(self, dt: float) -> Zoh:
        """The coefficients for a step of dt [s]: floats for one group, else per joint."""
        if len(self.groups) == 1:
            return zoh(*self.groups[0].tolist(), dt)
        table = np.array([zoh(*g.tolist(), dt) for g in self.groups])
        return Zoh(*table[self._inverse].T)
