"""High-precision reference solutions built with scipy, independent of the core's closed forms."""
from __future__ import annotations

import numpy as np
from scipy.integrate import odeint, solve_ivp

from piezo_ros.core import StageParams

RTOL = 1e-10


def _dz_du(p: StageParams, s: float):
    """Right-hand side of eq 12 divided by du/dt, for a path of direction s."""
    def rhs(_u, z):
        return [p.alpha * p.d - p.beta * s * z[0] - p.gamma * abs(z[0])]
    return rhs


def reference_hysteresis(voltage: np.ndarray, p: StageParams, z0: float = 0.0,
                         u0: float = 0.0) -> np.ndarray:
    """z after each held sample, by integrating dz/du along the sampled voltage path."""
    path = np.concatenate([[u0], np.asarray(voltage, dtype=float)])
    z = np.empty(path.size)
    z[0] = z0
    i = 0
    while i < path.size - 1:
        du = path[i + 1] - path[i]
        if du == 0.0:
            z[i + 1] = z[i]
            i += 1
            continue
        s = np.sign(du)
        j = i + 1
        while j + 1 < path.size and (path[j + 1] - path[j]) * s >= 0.0:
            j += 1
        sol = solve_ivp(_dz_du(p, s), (path[i], path[j]), [z[i]], method='Radau',
                        rtol=RTOL, atol=1e-20, dense_output=True)
        z[i + 1:j + 1] = sol.sol(path[i + 1:j + 1])[0]
        z[j] = sol.y[0, -1]
        i = j
    return z[1:]


def reference_held(voltage: np.ndarray, dt: float, p: StageParams | None = None) -> np.ndarray:
    """Displacement at k dt for voltage[k] held on [k dt, (k+1) dt), from rest.

    The force on each interval is constant; the linear stage is integrated by
    LSODA (stiff BDF, rtol 1e-11) interval by interval, restarting at each jump.
    """
    p = p or StageParams()
    z = reference_hysteresis(voltage, p)
    force = p.k * (p.d * np.asarray(voltage) - z) + p.f_ext
    jac = np.array([[0.0, 1.0], [-p.k / p.m, -p.b / p.m]])
    x = np.empty(len(force))
    state = np.zeros(2)
    for i, f in enumerate(force):
        x[i] = state[0]
        state = odeint(lambda s, _t, f=f: [s[1], (f - p.b * s[1] - p.k * s[0]) / p.m],
                       state, [0.0, dt], Dfun=lambda _s, _t: jac,
                       rtol=RTOL / 10, atol=1e-17, mxstep=100000)[-1]
    return x
