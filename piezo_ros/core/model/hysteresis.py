"""Exact, rate-independent update of the Bouc-Wen hysteresis term (eq 12), per joint.

Along a monotone voltage increment of sign s and length w, y = s z obeys
dy/dw = alpha d - c y, with c = beta - gamma while y < 0 (z moving towards zero)
and c = beta + gamma once y >= 0. Each branch is linear in w, so it has a closed
form; y crosses zero at most once per increment.

`Hysteresis` is what the stage needs of a hysteresis model; `BoucWen` implements it
with these closed forms, elementwise over joints, so another model (Prandtl-Ishlinskii
play operators, say) can replace it without touching the stage or the nodes.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

PATH_BLOCK = 1 << 16  # elements of (samples x joints) worked on at once, to stay in cache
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
    """Return z after the voltage changes by du along a monotone path (one joint).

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


class Hysteresis(Protocol):
    """A rate-independent hysteresis model of one or many joints.

    The state has one row per joint; `output` is the term z [m] that eq 11 subtracts
    from d u. Arrays broadcast: a state of shape (..., joints) works too.
    """

    def rest(self) -> np.ndarray:
        """The state at rest (0 V, no history)."""

    def update(self, state: np.ndarray, du: np.ndarray) -> np.ndarray:
        """The state after each joint's voltage changes by du along a monotone path."""

    def path(self, u: np.ndarray, u0: np.ndarray, state0: np.ndarray) -> np.ndarray:
        """The state after each sample of u (samples x joints), from (u0, state0)."""

    def output(self, state: np.ndarray) -> np.ndarray:
        """z [m] of each joint in that state."""


class BoucWen:
    """Eq 12 in closed form, elementwise over joints (alpha d, beta, gamma per joint).

    Per increment, y = s z relaxes towards y_inf = alpha d / c:
    y + (y_inf - y) (1 - exp(-c w)), one expm1 per joint, exact to round-off and exactly
    y where w = 0. The rare increment in which z crosses zero is redone in two parts.
    Joints with a decay rate of 0 (beta = |gamma|) take the series forms of
    `hysteresis_update` instead.
    """

    def __init__(self, alpha_d: Sequence[float], beta: Sequence[float],
                 gamma: Sequence[float]) -> None:
        self.alpha_d = np.asarray(alpha_d, dtype=float)
        beta, gamma = np.asarray(beta, float), np.asarray(gamma, float)
        self._c_towards, self._c_away = beta - gamma, beta + gamma
        with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
            self._y_inf_towards = self.alpha_d / self._c_towards
            self._y_inf_away = self.alpha_d / self._c_away
        self._fast = bool(np.all(self._c_towards > 0.0) and np.all(self._c_away > 0.0)
                          and np.all(np.isfinite(self._y_inf_towards))
                          and np.all(np.isfinite(self._y_inf_away)))
        self._minus_c_away, self._minus_c_towards = -self._c_away, -self._c_towards
        self._beta, self._gamma = beta, gamma
        self._one = (float(self.alpha_d.flat[0]), float(beta.flat[0]), float(gamma.flat[0]))

    def rest(self) -> np.ndarray:
        return np.zeros(self.alpha_d.shape)

    def output(self, state: np.ndarray) -> np.ndarray:
        return state

    def update(self, state: np.ndarray, du: np.ndarray) -> np.ndarray:
        state, du = np.asarray(state, float), np.asarray(du, float)
        if state.shape == du.shape == (1,):  # one joint: plain floats are 7x faster
            return np.array([hysteresis_update(float(state[0]), float(du[0]), *self._one)])
        if self._fast:
            return self._update_fast(state, du)
        return self._update_series(state, du)

    def _update_fast(self, z: np.ndarray, du: np.ndarray) -> np.ndarray:
        s = np.copysign(1.0, du)  # w = 0 leaves y = s z, and s * y = z, exactly
        y = s * z
        towards = y < 0.0
        # chosen, not c_away plus a difference: that would round a tiny beta - gamma to 0
        decay = np.where(towards, self._minus_c_towards, self._minus_c_away)
        decay *= np.abs(du)
        y_new = np.where(towards, self._y_inf_towards, self._y_inf_away)
        y_new -= y
        y_new *= np.expm1(decay, out=decay)
        np.subtract(y, y_new, out=y_new)
        crossed = towards & (y_new > 0.0)
        if crossed.any():  # on from z = 0 at the other rate, after the travel to get there
            i = np.flatnonzero(crossed)
            ct, ca, y_inf_t, y_inf_a, w = (np.broadcast_to(a, y.shape).flat[i] for a in (
                self._c_towards, self._c_away, self._y_inf_towards, self._y_inf_away, du))
            w_cross = np.log1p(-y.flat[i] / y_inf_t) / ct
            y_new.flat[i] = -y_inf_a * np.expm1(-ca * (np.abs(w) - w_cross))
        return s * y_new

    def _update_series(self, z: np.ndarray, du: np.ndarray) -> np.ndarray:
        """The scalar closed form, joint by joint: exact for any decay rates, slow."""
        shape = np.broadcast_shapes(z.shape, du.shape)
        z, du = np.broadcast_to(z, shape), np.broadcast_to(du, shape)
        ad, beta, gamma = (np.broadcast_to(a, shape) for a in (
            self.alpha_d, self._beta, self._gamma))
        out = np.empty(shape)
        for i in np.ndindex(shape):
            out[i] = hysteresis_update(float(z[i]), float(du[i]), float(ad[i]),
                                       float(beta[i]), float(gamma[i]))
        return out

    def select(self, joints: slice) -> BoucWen:
        """The model of some of the joints."""
        return BoucWen(self.alpha_d[joints], self._beta[joints], self._gamma[joints])

    def path(self, u: np.ndarray, u0: np.ndarray, state0: np.ndarray) -> np.ndarray:
        """Run by run: within a run of increments of one sign the closed form composes, so z
        at each sample follows from the run's start and the travel since; only the runs'
        end values are found in sequence. Blocks of joints keep the work in cache."""
        u = np.asarray(u, float)
        n, joints = u.shape
        u0 = np.broadcast_to(np.asarray(u0, float), (joints,))
        z0 = np.broadcast_to(np.asarray(state0, float), (joints,))
        out = np.empty((n, joints))
        width = max(1, PATH_BLOCK // max(n, 1))
        for j in range(0, joints, width):
            cols = slice(j, j + width)
            model = self if width >= joints else self.select(cols)
            out[:, cols] = model._path(u[:, cols], u0[cols], z0[cols])
        return out

    def _path(self, u: np.ndarray, u0: np.ndarray, z0: np.ndarray) -> np.ndarray:
        n, joints = u.shape
        if n == 0:
            return np.empty((0, joints))
        du = np.diff(u, axis=0, prepend=u0.reshape(1, -1))
        rows = np.arange(n)[:, None]
        moves = du != 0.0
        # the sign of the run each sample belongs to: the last nonzero increment's
        last_move = np.maximum.accumulate(moves * rows, axis=0)
        heading = np.sign(np.take_along_axis(du, last_move, axis=0))
        starts = np.empty((n, joints), bool)
        starts[0] = moves[0]
        np.not_equal(heading[1:], heading[:-1], out=starts[1:])
        step = np.abs(du)
        travel = np.cumsum(step, axis=0)
        run_start = np.maximum.accumulate(starts * rows, axis=0)
        w = travel - np.take_along_axis(travel - step, run_start, axis=0)
        # z at each run's start, run after run (vectors over the joints)
        col, row = np.nonzero(starts.T)
        rank = np.arange(col.size) - np.searchsorted(col, np.arange(joints))[col]
        runs = int(rank.max()) + 1 if col.size else 0
        ends = np.where(np.append(col[1:] == col[:-1], False), np.append(row[1:], n) - 1, n - 1)
        increments = np.zeros((joints, max(runs, 1)))
        increments[col, rank] = heading[row, col] * w[ends, col]
        at_start = np.empty((joints, max(runs, 1)))
        z = z0
        for r in range(runs):
            at_start[:, r] = z
            z = self.update(z, increments[:, r])
        z_run = np.broadcast_to(z0, (n, joints)).copy()
        z_run[row, col] = at_start[col, rank]
        z_run = np.take_along_axis(z_run, run_start, axis=0)  # rows before a move: z0
        return self.update(z_run, heading * w)
