"""Whole sampled traces at numpy speed, with the same exact maths as the per-step model."""
from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from piezo_ros.core.discretize import Zoh
from piezo_ros.core.hysteresis import SERIES_BELOW, crossing, hysteresis_update

_SCALAR_BELOW = 16  # mean samples per monotone run under which a plain loop is faster


def _relaxation(c: float, w: np.ndarray) -> np.ndarray:
    """(1 - exp(-c w)) / c elementwise, by its series where c w is tiny (as hysteresis.py)."""
    if c == 0.0:
        return w
    x = c * w
    out = -np.expm1(-x) / c
    small = np.abs(x) < SERIES_BELOW
    if small.any():
        xs = x[small]
        out[small] = w[small] * (1.0 - xs / 2.0 + xs * xs / 6.0)
    return out


def hysteresis_path(u: np.ndarray, u0: float, z0: float, alpha_d: float, beta: float,
                    gamma: float) -> np.ndarray:
    """z after each sample of u, starting from (u0, z0); the closed form run by run.

    Along a run of increments of one sign the update composes exactly, so z follows
    from the accumulated voltage travel of the run.
    """
    du = np.diff(np.concatenate([[u0], u]))
    s = np.sign(du)
    moving = np.flatnonzero(s)
    if moving.size == 0:
        return np.full(u.size, z0)
    turns = np.flatnonzero(np.diff(s[moving]))
    starts = np.concatenate([[moving[0]], moving[turns + 1]])
    if u.size / starts.size < _SCALAR_BELOW:
        z, zi = np.empty(u.size), z0
        for i, step in enumerate(du.tolist()):
            zi = hysteresis_update(zi, step, alpha_d, beta, gamma)
            z[i] = zi
        return z
    z = np.empty(u.size)
    z[:starts[0]] = z0
    ends = np.append(starts[1:], u.size)
    zi = z0
    ct, ca = beta - gamma, beta + gamma
    for a, b in zip(starts.tolist(), ends.tolist()):
        sign = float(s[a])
        w = np.cumsum(np.abs(du[a:b]))
        y0 = sign * zi
        if y0 >= 0.0:
            y = y0 * np.exp(-ca * w) + alpha_d * _relaxation(ca, w)
        else:
            w_cross = crossing(ct, -y0 / alpha_d) if alpha_d > 0.0 else np.inf
            before = y0 * np.exp(-ct * w) + alpha_d * _relaxation(ct, w)
            after = alpha_d * _relaxation(ca, np.maximum(w - w_cross, 0.0))
            y = np.where(w < w_cross, before, after)
        z[a:b] = sign * y
        zi = float(z[b - 1])
    return z


def linear_response(force: np.ndarray, c: Zoh, x0: float,
                    v0: float) -> tuple[np.ndarray, np.ndarray]:
    """x_k, v_k of s_{k+1} = Phi s_k + Gamma F_k from s_0 = (x0, v0): two 2nd-order filters."""
    n = force.size
    x, v = np.empty(n), np.empty(n)
    if n == 0:
        return x, v
    x[0], v[0] = x0, v0
    if n == 1:
        return x, v
    x[1] = c.p00 * x0 + c.p01 * v0 + c.g0 * force[0]
    v[1] = c.p10 * x0 + c.p11 * v0 + c.g1 * force[0]
    a1, a2 = -(c.p00 + c.p11), c.p00 * c.p11 - c.p01 * c.p10
    for out, b in ((x, (c.g0, c.p01 * c.g1 - c.p11 * c.g0)),
                   (v, (c.g1, c.p10 * c.g0 - c.p00 * c.g1))):
        if n > 2:
            # the filter's state after out[0], out[1] with force[0] in (transposed direct form)
            zi = np.array([b[1] * force[0] - a1 * out[1] - a2 * out[0], -a2 * out[1]])
            out[2:], _ = lfilter(b, (1.0, a1, a2), force[1:n - 1], zi=zi)
    return x, v
