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

from piezo_ros.core.model.trace import joint_major

PATH_BLOCK = 1 << 15  # samples (of whole joints) worked on at once, to stay in cache
SERIES_BELOW = 1e-5  # |c w| under which the series are exact to round-off (and denormal-safe)
SEARCH_EACH_BELOW = 16  # zero crossings in a path found one by one; more by bisection at once


def _relaxation(c: float, w: float) -> float:
    """Return (1 - exp(-c w)) / c, and its limit w at c = 0."""
    x = c * w
    if abs(x) < SERIES_BELOW:
        return w * (1.0 - x / 2.0 + x * x / 6.0)
    return -math.expm1(-x) / c


def crossing(c: float, q: float) -> float:
    """Voltage travel log(1 + c q) / c at which z reaches zero from -q alpha d (q at c = 0)."""
    if c == 0.0:  # also for q = inf (an absurd z), where c q is NaN
        return q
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
        self._fast = bool((self._c_towards > 0.0).all() and (self._c_away > 0.0).all()
                          and np.isfinite(self._y_inf_towards).all()
                          and np.isfinite(self._y_inf_away).all())
        self._minus_c_away, self._minus_c_towards = -self._c_away, -self._c_towards
        self._ones = np.ones(self.alpha_d.shape)  # copysign of an array: cheaper than of 1.0
        self._beta, self._gamma = beta, gamma
        self._one = (float(self.alpha_d.flat[0]), float(beta.flat[0]), float(gamma.flat[0]))
        self._one_fast = tuple(float(a.flat[0]) for a in (
            self._c_towards, self._c_away, self._y_inf_towards, self._y_inf_away))

    def rest(self) -> np.ndarray:
        return np.zeros(self.alpha_d.shape)

    def output(self, state: np.ndarray) -> np.ndarray:
        return state

    def update(self, state: np.ndarray, du: np.ndarray) -> np.ndarray:
        if type(du) is type(state) is np.ndarray and du.shape == state.shape == (1,):
            return np.array([self.update_one(state.item(), du.item())])  # floats: cheaper
        state, du = np.asarray(state, float), np.asarray(du, float)
        if self._fast:
            return self._update_fast(state, du)
        return self._update_series(state, du)

    def update_one(self, z: float, du: float) -> float:
        """`update` of the first joint on floats, in the same arithmetic as the arrays."""
        if not self._fast:
            return hysteresis_update(z, du, *self._one)
        if not (du > 0.0 or du < 0.0):  # held (or NaN): z stays, as in hysteresis_update
            return z
        s, w = math.copysign(1.0, du), abs(du)
        c_towards, c_away, y_inf_towards, y_inf_away = self._one_fast
        y = s * z
        if y < 0.0:
            y_new = y - (y_inf_towards - y) * math.expm1(-c_towards * w)
            if y_new > 0.0:
                w_cross = math.log1p(-y / y_inf_towards) / c_towards
                y_new = -y_inf_away * math.expm1(-c_away * (w - w_cross))
        else:
            y_new = y - (y_inf_away - y) * math.expm1(-c_away * w)
        return s * y_new

    def _update_fast(self, z: np.ndarray, du: np.ndarray) -> np.ndarray:
        s = np.copysign(self._ones, du)  # w = 0 leaves y = s z, and s * y = z, exactly
        y = s * z
        towards = y < 0.0
        moving_towards = np.count_nonzero(towards)  # 3x cheaper than any()
        if moving_towards in (0, towards.size):  # every joint on one branch: no np.where
            if moving_towards:
                decay, y_new = self._minus_c_towards * np.abs(du), self._y_inf_towards - y
            else:
                decay, y_new = self._minus_c_away * np.abs(du), self._y_inf_away - y
        else:
            # chosen, not c_away plus a difference: that would round a tiny beta - gamma to 0
            decay = np.where(towards, self._minus_c_towards, self._minus_c_away)
            decay *= np.abs(du)
            y_new = np.where(towards, self._y_inf_towards, self._y_inf_away)
            y_new -= y
        y_new *= np.expm1(decay, out=decay)
        np.subtract(y, y_new, out=y_new)
        if moving_towards:
            crossed = y_new > 0.0
            if moving_towards < towards.size:
                crossed &= towards
            if np.count_nonzero(crossed):  # on from z = 0 at the other rate, after the travel
                i = np.flatnonzero(crossed)  # indexing raveled views: cheaper than .flat
                ct, ca, y_inf_t, y_inf_a, w = (_spread(a, y.shape).ravel()[i] for a in (
                    self._c_towards, self._c_away, self._y_inf_towards, self._y_inf_away, du))
                w_cross = np.log1p(-y.ravel()[i] / y_inf_t) / ct
                np.put(y_new, i, -y_inf_a * np.expm1(-ca * (np.abs(w) - w_cross)))
        y_new *= s
        return y_new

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

    def path(self, u: np.ndarray, u0: np.ndarray, state0: np.ndarray) -> np.ndarray:
        """Segment by segment: while the voltage keeps its direction (or is held), and z its
        sign, z is one closed form of the voltage, z = z_a - D expm1(R (u - u_a)) + C (u - u_a)
        (C for a decay rate of 0). Only the segments' start states are found in sequence, as
        vectors over the joints; then every sample costs a few passes over memory."""
        rows = joint_major(np.asarray(u, float))
        joints, n = rows.shape
        if n == 0:
            return np.empty((0, joints))
        u0 = _spread(np.asarray(u0, float), (joints,))
        z0 = _spread(np.asarray(state0, float), (joints,))
        flat = rows.reshape(-1)
        start, heading = _segments(rows, u0)
        joint = start // n
        length = np.diff(start, append=flat.size)
        u_before = np.where(start % n > 0, flat[start - 1], u0[joint])
        z_start = self._start_states(joint, flat[start + length - 1] - u_before, z0)
        table = _Segments(self, joint, flat, start, length, u_before, heading, z_start)
        out = np.empty(flat.size)
        width = max(1, PATH_BLOCK // n) * n
        for lo in range(0, flat.size, width):
            table.evaluate(flat, out, lo, min(lo + width, flat.size))
        return out.reshape(joints, n).T

    def _start_states(self, joint: np.ndarray, increment: np.ndarray,
                      z0: np.ndarray) -> np.ndarray:
        """z at the start of each segment (sorted by joint, then sample), from z0.

        The exponentials of every segment, on either branch, are taken at once; what is left
        in sequence adds and multiplies, on floats for one joint and on vectors for many,
        rounded alike: a joint's numbers do not depend on the joints beside it."""
        z_start = np.empty(joint.size)
        if not self._fast:  # a decay rate of 0: the scalar forms, segment by segment
            ad, beta, gamma = (np.broadcast_to(a, z0.shape)[joint].tolist() for a in (
                self.alpha_d, self._beta, self._gamma))
            z = z0.tolist()
            for i, (j, du) in enumerate(zip(joint.tolist(), increment.tolist())):
                z_start[i] = z[j]
                z[j] = hysteresis_update(z[j], du, ad[i], beta[i], gamma[i])
            return z_start
        s, w = np.copysign(1.0, increment), np.abs(increment)  # w = 0 keeps z exactly
        ct, ca, yt, ya = (_spread(a, z0.shape) for a in (
            self._c_towards, self._c_away, self._y_inf_towards, self._y_inf_away))
        e_towards, e_away = np.expm1(-ct[joint] * w), np.expm1(-ca[joint] * w)
        if z0.size == 1:
            z, ct, ca, yt, ya = float(z0[0]), float(ct[0]), float(ca[0]), float(yt[0]), \
                float(ya[0])
            for i, (si, wi, et, ea) in enumerate(zip(s.tolist(), w.tolist(), e_towards.tolist(),
                                                     e_away.tolist())):
                z_start[i] = z
                y = si * z
                if y < 0.0:
                    y_new = y - (yt - y) * et
                    if y_new > 0.0:
                        y_new = -ya * float(np.expm1(-ca * (wi - np.log1p(-y / yt) / ct)))
                else:
                    y_new = y - (ya - y) * ea
                z = si * y_new
            return z_start
        first = np.searchsorted(joint, np.arange(z0.size))
        count = np.diff(first, append=joint.size)
        z = z0.copy()
        for r in range(int(count.max())):
            live = np.flatnonzero(count > r)
            at = first[live] + r
            z_start[at] = z[live]
            y = s[at] * z[live]
            towards = y < 0.0
            y_new = y - (np.where(towards, yt[live], ya[live]) - y) * np.where(
                towards, e_towards[at], e_away[at])
            crossed = np.flatnonzero(towards & (y_new > 0.0))
            if crossed.size:
                k, i = live[crossed], at[crossed]
                y_new[crossed] = -ya[k] * np.expm1(
                    -ca[k] * (w[i] - np.log1p(-y[crossed] / yt[k]) / ct[k]))
            z[live] = s[at] * y_new
        return z_start


def _spread(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """a broadcast to shape; a itself where it has that shape (broadcast_to costs 3 us)."""
    return a if a.shape == shape else np.broadcast_to(a, shape)


def _segments(rows: np.ndarray, u0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where each segment starts (flat index into rows) and its direction (+1, -1, 0 held):
    at each joint's first sample and wherever the sign of the increment changes."""
    joints, n = rows.shape
    flat = rows.reshape(-1)
    width = max(1, PATH_BLOCK // n) * n
    du, up, down = np.empty(width), np.empty(width, bool), np.empty(width, bool)
    sign, new = np.empty(width, np.int8), np.empty(width, bool)
    starts, headings = [], []
    for lo in range(0, flat.size, width):
        e = min(width, flat.size - lo)
        np.subtract(flat[lo + 1:lo + e], flat[lo:lo + e - 1], out=du[1:e])
        du[:e:n] = rows[lo // n:(lo + e) // n, 0] - u0[lo // n:(lo + e) // n]
        np.greater(du[:e], 0.0, out=up[:e])
        np.less(du[:e], 0.0, out=down[:e])
        np.subtract(up[:e].view(np.int8), down[:e].view(np.int8), out=sign[:e])
        np.not_equal(sign[1:e], sign[:e - 1], out=new[1:e])
        new[:e:n] = True
        at = np.flatnonzero(new[:e])
        starts.append(at + lo)
        headings.append(sign[at].astype(float))
    return np.concatenate(starts), np.concatenate(headings)


class _Segments:
    """The closed form of each segment: z = z_a - D expm1(R (u - u_a)) + C (u - u_a)."""

    def __init__(self, model: BoucWen, joint: np.ndarray, flat: np.ndarray, start: np.ndarray,
                 length: np.ndarray, u_a: np.ndarray, s: np.ndarray, z_a: np.ndarray) -> None:
        """The segments of flat (the joints' samples, joint-major) that begin at start, of
        joint, in direction s, from z_a at the voltage u_a before their first sample."""
        joints = int(joint[-1]) + 1  # every joint's first sample starts a segment
        self._alpha_d, self._c_towards, self._c_away = (_spread(a, (joints,)) for a in (
            model.alpha_d, model._c_towards, model._c_away))
        self.start, self.u_a, self.z_a = start, u_a, z_a
        self.joint, self.s = joint, s
        self.towards = s * z_a < 0.0  # z moving towards zero
        self._split_at_zero(flat, length)
        self._coefficients()

    def _coefficients(self) -> None:
        j, s = self.joint, self.s
        c = np.where(self.towards, self._c_towards[j], self._c_away[j])
        with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
            y_inf = self._alpha_d[j] / c
        moving = s != 0.0
        linear = moving & ~np.isfinite(y_inf)  # a decay rate of 0: dz/du = alpha d
        relaxing = moving & ~linear
        self.R = np.where(relaxing, -c * s, 0.0)
        with np.errstate(invalid='ignore'):
            self.D = np.where(relaxing, s * y_inf - self.z_a, 0.0)
        self.C = np.where(linear, self._alpha_d[j], 0.0)

    def _split_at_zero(self, flat: np.ndarray, length: np.ndarray) -> None:
        """Where z reaches zero inside a segment, start a new one there (z = 0, the other
        rate), at the first sample at or past the crossing."""
        j = self.joint
        candidate = np.flatnonzero(self.towards & (self._alpha_d[j] > 0.0))
        jc, s = j[candidate], self.s[candidate]
        with np.errstate(over='ignore'):  # a tiny alpha d: no crossing within reach (inf)
            w_cross = _crossing(self._c_towards[jc], -s * self.z_a[candidate] / self._alpha_d[jc])
        at_zero = self.u_a[candidate] + s * w_cross  # the voltage at which z reaches zero
        crossed = s * flat[self.start[candidate] + length[candidate] - 1] >= s * at_zero
        candidate, s, at_zero = candidate[crossed], s[crossed], at_zero[crossed]
        first = self.start[candidate] + _first_reaching(
            flat, self.start[candidate], length[candidate], s, at_zero)
        # the part after the crossing: from z = 0 at the crossing voltage, moving away
        self.start = np.concatenate([self.start, first])
        self.u_a = np.concatenate([self.u_a, at_zero])
        self.z_a = np.concatenate([self.z_a, np.zeros(candidate.size)])
        self.joint = np.concatenate([self.joint, j[candidate]])
        self.s = np.concatenate([self.s, s])
        self.towards = np.concatenate([self.towards, np.zeros(candidate.size, bool)])
        order = np.argsort(self.start, kind='stable')  # a part of no sample comes first
        for name in ('start', 'u_a', 'z_a', 'joint', 's', 'towards'):
            setattr(self, name, getattr(self, name)[order])
        self.length = np.diff(self.start, append=flat.size)

    def evaluate(self, flat: np.ndarray, out: np.ndarray, lo: int, hi: int) -> None:
        """z of the samples lo:hi (whole joints) into out."""
        a, b = np.searchsorted(self.start, (lo, hi))
        n = self.length[a:b]
        travel = flat[lo:hi] - np.repeat(self.u_a[a:b], n)
        z = np.repeat(self.R[a:b], n)
        z *= travel
        np.expm1(z, out=z)
        z *= np.repeat(self.D[a:b], n)
        np.subtract(np.repeat(self.z_a[a:b], n), z, out=out[lo:hi])
        if np.any(self.C[a:b]):
            travel *= np.repeat(self.C[a:b], n)
            out[lo:hi] += travel


def _first_reaching(flat: np.ndarray, first: np.ndarray, length: np.ndarray, s: np.ndarray,
                    voltage: np.ndarray) -> np.ndarray:
    """In each segment (monotone in direction s), the first sample at or past voltage
    (s u >= s voltage; the last sample is): one search each while they are few, else
    bisection of all at once. Either way the same sample."""
    if first.size <= SEARCH_EACH_BELOW:
        out = np.empty(first.size, np.int64)
        for i, (a, n, si, vi) in enumerate(zip(first.tolist(), length.tolist(), s.tolist(),
                                               voltage.tolist())):
            run = flat[a:a + n]
            out[i] = np.searchsorted(run, vi, 'left') if si > 0.0 else \
                n - np.searchsorted(run[::-1], vi, 'right')
        return out
    lo, hi = np.zeros(first.size, np.int64), length - 1
    while np.any(open_ := lo < hi):  # halves every interval: ends in log2(length) steps
        mid = (lo + hi) // 2
        before = open_ & (s * flat[first + mid] < s * voltage)
        lo = np.where(before, mid + 1, lo)
        hi = np.where(open_ & ~before, mid, hi)
    return lo


def _crossing(c: np.ndarray, q: np.ndarray) -> np.ndarray:
    """`crossing` elementwise: the travel log(1 + c q) / c to z = 0, q at c = 0."""
    with np.errstate(divide='ignore', invalid='ignore'):
        x = c * q  # NaN for c = 0 and q = inf: q is the answer there
        return np.where(c == 0.0, q, np.where(np.abs(x) < SERIES_BELOW,
                                              q * (1.0 - x / 2.0 + x * x / 3.0),
                                              np.log1p(x) / c))
