"""Exact, rate-independent update of the Bouc-Wen hysteresis term (eq 12), per joint.

Along a monotone voltage increment of sign s and length w, y = s z obeys
dy/dw = alpha d - c y, with c = beta - gamma while y < 0 (z moving towards zero)
and c = beta + gamma once y >= 0. Each branch is linear in w, so it has a closed
form; y crosses zero at most once per increment.

`Hysteresis` is what the stage needs of a hysteresis model; `BoucWen` implements it
with these closed forms, elementwise over joints, and `PrandtlIshlinskii` with stop
operators, exact for any increment by their definition.
"""
from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from piezo_ros.core.model.params import ParameterError
from piezo_ros.core.model.trace import joint_major

SERIES_BELOW = 1e-5  # |c w| under which the series are exact to round-off (and denormal-safe)
# joints from which an update is one compiled loop (numba imported then, not at a node's
# start), below which the float form joint by joint is cheaper than numpy's passes
COMPILED_FROM = 64


def crossing(c: float, q: float) -> float:
    """Voltage travel log(1 + c q) / c at which z reaches zero from -q alpha d (q at c = 0)."""
    if c == 0.0:  # also for q = inf (an absurd z), where c q is NaN
        return q
    x = c * q
    if abs(x) < SERIES_BELOW:
        return q * (1.0 - x / 2.0 + x * x / 3.0)
    return math.log1p(x) / c


def relaxed_series(z: float, s: float, x: float, alpha_d: float, w: float) -> float:
    """z after a travel w in direction s (+-1) on one branch where x = c w is below
    SERIES_BELOW (c = 0 included): the relaxation's series, exact to round-off."""
    return z * math.exp(-x) + s * alpha_d * w * (1.0 - x / 2.0 + x * x / 6.0)


def hysteresis_step(alpha_d: float, c_towards: float, c_away: float, y_towards: float,
                    y_away: float, z: float, du: float) -> float:
    """Eq 12 in closed form on floats, one joint: z after the voltage changes by du along a
    monotone path. The one float form of the law (compiled: `kernels.bouc_wen_step`, held
    to it by tests within a few ulp).

    y = s z relaxes towards y_inf = alpha d / c at the rate c, c_towards = beta - gamma
    while z moves towards zero (y_towards its y_inf) and c_away = beta + gamma away from it
    (y_away): y - (y_inf - y) expm1(-c w) over the travel w, its series where c w is tiny
    (c = 0 included, where y_inf is not used). An increment in which z crosses zero goes
    on from z = 0 at the other rate.
    """
    if not (du > 0.0 or du < 0.0):  # held (or NaN): z stays
        return z
    s, w = math.copysign(1.0, du), abs(du)
    y = s * z
    if y < 0.0:
        x = c_towards * w
        y_new = (y - (y_towards - y) * math.expm1(-x) if abs(x) >= SERIES_BELOW
                 else relaxed_series(y, 1.0, x, alpha_d, w))
        if not y_new > 0.0:
            return s * y_new
        w -= crossing(c_towards, -y / alpha_d)
        y = 0.0
    x = c_away * w
    return s * (y - (y_away - y) * math.expm1(-x) if abs(x) >= SERIES_BELOW
                else relaxed_series(y, 1.0, x, alpha_d, w))


def hysteresis_update(z: float, du: float, alpha_d: float, beta: float, gamma: float) -> float:
    """Return z after the voltage changes by du along a monotone path (one joint).

    Args:
        z: Hysteresis term before the increment [m].
        du: Voltage increment [V].
        alpha_d: Product alpha * d [m/V].
        beta: Bouc-Wen beta [1/V].
        gamma: Bouc-Wen gamma [1/V].

    Returns:
        The exact hysteresis term after the increment [m] (`hysteresis_step`).
    """
    c_towards, c_away = beta - gamma, beta + gamma
    return hysteresis_step(alpha_d, c_towards, c_away, _ratio(alpha_d, c_towards),
                           _ratio(alpha_d, c_away), z, du)


def _ratio(a: float, c: float) -> float:
    """a / c, inf at c = 0 (where the series take over)."""
    return a / c if c else math.inf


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

    Per increment, y = s z relaxes towards y_inf = alpha d / c (`hysteresis_step`): joint
    by joint on floats below COMPILED_FROM joints (`update_one`: the first joint), in one
    compiled loop (`kernels.bouc_wen_update`) from there.

    Attributes:
        alpha_d: alpha d of each joint [m/V].
        c_towards: beta - gamma, the decay rate while z moves towards zero [1/V].
        c_away: beta + gamma, the decay rate while z moves away from zero [1/V].
        y_towards, y_away: alpha d over each (inf where it is 0).
    """

    def __init__(self, alpha_d: Sequence[float], beta: Sequence[float],
                 gamma: Sequence[float]) -> None:
        self.alpha_d = np.asarray(alpha_d, dtype=float)
        beta, gamma = np.asarray(beta, float), np.asarray(gamma, float)
        self.c_towards, self.c_away = beta - gamma, beta + gamma
        with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
            self.y_towards = self.alpha_d / self.c_towards
            self.y_away = self.alpha_d / self.c_away
        # each joint's law on floats, z and du to come (a partial: cheaper than a method);
        # update_one(z, du) the first joint's
        self._steps = [functools.partial(hysteresis_step, *law) for law in zip(*(
            np.ravel(a).tolist() for a in (self.alpha_d, self.c_towards, self.c_away,
                                           self.y_towards, self.y_away)))]
        self.update_one = self._steps[0]

    def rest(self) -> np.ndarray:
        return np.zeros(self.alpha_d.shape)

    def output(self, state: np.ndarray) -> np.ndarray:
        return state

    def update(self, state: np.ndarray, du: np.ndarray) -> np.ndarray:
        if type(du) is type(state) is np.ndarray and du.shape == state.shape == (1,):
            return np.array([self.update_one(state.item(), du.item())])
        state, du = np.asarray(state, float), np.asarray(du, float)
        if state.shape == du.shape == self.alpha_d.shape == (len(self._steps),) and \
                state.size < COMPILED_FROM:  # a joint each, as the stage steps: floats
            pairs = zip(self._steps, state.tolist(), du.tolist())
            return np.array([step(z, w) for step, z, w in pairs])
        shape = np.broadcast_shapes(state.shape, du.shape, self.alpha_d.shape)
        z, du, *law = (np.ascontiguousarray(np.broadcast_to(a, shape), float).ravel()
                       for a in (state, du, self.alpha_d, self.c_towards, self.c_away,
                                 self.y_towards, self.y_away))
        if z.size >= COMPILED_FROM:  # one compiled call, where floats would loop
            from piezo_ros.core.model import kernels  # numba: only for so many joints

            z = z.copy()
            kernels.bouc_wen_update(z, du, *law)
            return z.reshape(shape)
        out = np.array([hysteresis_step(*values) for values in zip(
            *(a.tolist() for a in law), z.tolist(), du.tolist())])
        return out.reshape(shape)

    def path(self, u: np.ndarray, u0: np.ndarray, state0: np.ndarray) -> np.ndarray:
        """Sample by sample, joint by joint, in compiled code (`kernels.bouc_wen_path`)."""
        from piezo_ros.core.model import kernels  # numba: offline paths only

        rows = joint_major(np.asarray(u, float))
        joints = rows.shape[0]
        out = np.empty(rows.shape)
        kernels.bouc_wen_path(rows, *(np.ascontiguousarray(_spread(np.asarray(a, float), (
            joints,))) for a in (u0, state0, self.alpha_d, self.c_towards, self.c_away)), out)
        return out.T


class PrandtlIshlinskii:
    """Weighted stop operators: z = sum_i w_i E_i, each E_i = clip(E_i + du, -r_i, r_i).

    d u - z is then the Prandtl-Ishlinskii operator of play operators F_r = u - E_r: weight
    d - sum(w) at threshold 0 and w_i at r_i. The state has one stop per threshold and
    joint (joints x stops); thresholds are shared by the joints, weights per joint.

    Attributes:
        thresholds: r_i [V], increasing, > 0.
        weights: w_i of each joint (joints x stops) [m/V].
    """

    def __init__(self, thresholds: Sequence[float], weights: np.ndarray) -> None:
        self.thresholds = np.asarray(thresholds, float)
        self.weights = np.atleast_2d(np.asarray(weights, float))
        self._thresholds = self.thresholds.tolist()  # the first joint's, on floats
        self._weights = self.weights[0].tolist()

    def moved_one(self, stops: list[float], du: float) -> list[float]:
        """The first joint's stops after the voltage changes by du, on floats (as
        `update`)."""
        return [min(max(e + du, -r), r) for e, r in zip(stops, self._thresholds)]

    def output_one(self, stops: list[float]) -> float:
        """z of the first joint with these stops, on floats (as `output`)."""
        return math.fsum(w * e for w, e in zip(self._weights, stops))

    def rest(self) -> np.ndarray:
        return np.zeros(self.weights.shape)

    def output(self, state: np.ndarray) -> np.ndarray:
        return np.einsum('...i,...i->...', state, self.weights)

    def update(self, state: np.ndarray, du: np.ndarray) -> np.ndarray:
        moved = np.asarray(state, float) + np.asarray(du, float)[..., None]
        return np.clip(moved, -self.thresholds, self.thresholds, out=moved)

    def path(self, u: np.ndarray, u0: np.ndarray, state0: np.ndarray) -> np.ndarray:
        """The stops after each sample (samples x joints x stops), sample by sample."""
        u = np.asarray(u, float).reshape(len(u), -1)
        out = np.empty((len(u),) + self.weights.shape)
        state, before = np.asarray(state0, float), np.asarray(u0, float)
        for i, ui in enumerate(u):
            state = out[i] = self.update(state, ui - before)
            before = ui
        return out


def pi_inverse(thresholds: Sequence[float], weights: Sequence[float],
               d: float) -> tuple[np.ndarray, float, np.ndarray]:
    """The inverse of one joint's map y = d u - sum w_i E_{r_i}[u], again in that form:
    u = d_inv y - sum w'_j E_{s_j}[y], in closed form (the inverse of a
    Prandtl-Ishlinskii operator with play weights a_0 = d - sum(w) > 0 and a_i = w_i is
    one with thresholds s_j = sum_{i<=j} a_i (r_j - r_i) and play weights 1 / a_0 and
    -a_j / (A_j A_{j-1}), A_j = sum_{i<=j} a_i).

    Returns:
        (s, d_inv, w'): thresholds [m], the inverse's d [V/m] and stop weights [V/m]
        (negative: the inverse's loops turn the other way).
    """
    r = np.asarray(thresholds, float)
    a = np.concatenate([[d - math.fsum(weights)], np.asarray(weights, float)])
    if not a[0] > 0.0:
        raise ParameterError(f'a Prandtl-Ishlinskii operator whose play of threshold 0 weighs '
                             f'{a[0]:g} (d - sum(w)) is flat after each reversal: it has no '
                             'inverse')
    total = np.cumsum(a)  # A_0 .. A_n
    r0 = np.concatenate([[0.0], r])
    s = np.array([float(np.dot(a[:j + 1], r[j] - r0[:j + 1])) for j in range(r.size)])
    play = -a[1:] / (total[1:] * total[:-1])
    d_inv = 1.0 / a[0] + float(np.sum(play))
    return s, d_inv, play


def _spread(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """a broadcast to shape; a itself where it has that shape (broadcast_to costs more
    than a tick's arithmetic)."""
    return a if a.shape == shape else np.broadcast_to(a, shape)
