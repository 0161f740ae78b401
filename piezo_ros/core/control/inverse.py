"""Exact inverse of the Bouc-Wen hysteresis, and the feedforward that inverts the whole stage.

Along a monotone voltage path the quasi-static output y(u) = d u - z(u) has slope
d - dz/du, and with |z| within its bound alpha d / (beta + gamma) the slope lies in
[d (1 - 2 alpha beta / (beta + gamma)), d] (by eq 12, dz/du = alpha d - beta s z - gamma |z|
lies in [0, 2 alpha beta d / (beta + gamma)] there). So where
2 alpha beta / (beta + gamma) < 1 each step's voltage is the unique root of a strictly
increasing scalar function that the slope bounds bracket; a Newton step safeguarded by
bisection finds it to round-off, joint by joint and vectorised over joints.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from piezo_ros.core.model.params import ParameterError, StageParams, finite
from piezo_ros.core.model.stage import bouc_wen

MAX_ITERATIONS = 200  # bisection alone halves the bracket 200 times: far past round-off


def monotonicity(p: StageParams) -> float:
    """2 alpha beta / (beta + gamma): the inverse exists and is unique where it is < 1."""
    c = p.beta + p.gamma
    return 0.0 if p.alpha == 0.0 else (2.0 * p.alpha * p.beta / c if c > 0.0 else np.inf)


def check_invertible(joints: Sequence[StageParams]) -> None:
    """Refuse a compensator whose hysteresis map is not strictly increasing.

    Raises:
        ParameterError: Naming the joint and the value of 2 alpha beta / (beta + gamma).
    """
    for i, p in enumerate(joints):
        value = monotonicity(p)
        if not value < 1.0:
            raise ParameterError(
                f'joint {i}: 2 alpha beta / (beta + gamma) = {value:.4g} >= 1, so d u - z(u) '
                'is not strictly increasing and has no unique inverse; lower alpha or beta')


class InverseHysteresis:
    """Voltage after voltage, the input that makes d u - z(u) follow a desired path exactly.

    It keeps its own copy of the hysteresis state (the compensator's model, which may
    differ from the plant's), so call `step` once per applied voltage, in order.
    """

    def __init__(self, joints: Sequence[StageParams], tolerance: float = 1e-14) -> None:
        joints = tuple(joints)
        check_invertible(joints)
        self._model = bouc_wen(joints)
        self._d = np.array([p.d for p in joints])
        self._beta = np.array([p.beta for p in joints])
        self._gamma = np.array([p.gamma for p in joints])
        self._ad = np.array([p.alpha * p.d for p in joints])
        self._slope_min = self._d * (1.0 - np.array([monotonicity(p) for p in joints]))
        self._tolerance = tolerance  # relative to 1 + |u|: a few ulps, round-off
        self._one = (joints[0].d, joints[0].alpha * joints[0].d, joints[0].beta,
                     joints[0].gamma, float(self._slope_min[0])) if len(joints) == 1 else None
        self.u = np.zeros(len(joints))
        self.z = np.zeros(len(joints))
        self.iterations = 0  # the most any step took so far

    def reset(self, u: np.ndarray | None = None, z: np.ndarray | None = None) -> None:
        """Start again from voltages u and hysteresis z (rest by default)."""
        self.u = np.zeros_like(self.u) if u is None else np.array(u, float)
        self.z = np.zeros_like(self.z) if z is None else np.array(z, float)

    def output(self, u: np.ndarray) -> np.ndarray:
        """d u - z(u) if the voltage went from the current one to u."""
        u = np.asarray(u, float)
        if self._one is not None and u.size == 1:  # one joint: floats, as in solve
            return np.array([self.output_one(u.item())])
        return self._d * u - self._model.update(self.z, u - self.u)

    def output_one(self, u: float) -> float:
        """`output` of a one-joint inverse, on floats."""
        return self._one[0] * u - self._model.update_one(self.z.item(), u - self.u.item())

    def solve(self, y: np.ndarray) -> np.ndarray:
        """The voltages that would bring d u - z(u) to y [m] from the current state.

        Raises:
            ParameterError: If a target is NaN or infinite.
            ArithmeticError: If a root was not found to tolerance (never for valid input:
                the bracket is guaranteed and bisection converges).
        """
        y = self._per_joint(y)
        if self._one is not None:  # one joint: the same steps on floats, cheaper
            return np.array([self.solve_one(float(y[0]))])
        gap = y - (self._d * self.u - self.z)  # g(u_prev) = -gap; g increases with slope s
        # the root lies between u + gap / d and u + gap / s_min (same side as gap)
        near, far = self.u + gap / self._d, self.u + gap / self._slope_min
        lo, hi = np.minimum(near, far), np.maximum(near, far)
        u = near.copy()
        for i in range(1, MAX_ITERATIONS + 1):
            g = self.output(u) - y
            lo = np.where(g < 0.0, u, lo)
            hi = np.where(g > 0.0, u, hi)
            # Newton on g' = d - dz/du, dz/du = alpha d - beta s z - gamma |z| at the new z
            z_new = self._model.update(self.z, u - self.u)
            s = np.sign(u - self.u)
            slope = self._d - (self._ad - self._beta * s * z_new - self._gamma * np.abs(z_new))
            newton = u - g / np.where(slope > 0.0, slope, self._d)
            inside = (newton > lo) & (newton < hi)
            root = g == 0.0  # exactly there: keep it
            nxt = np.where(root, u, np.where(inside, newton, 0.5 * (lo + hi)))
            done = root | (np.abs(nxt - u) <= self._tolerance * (1.0 + np.abs(u)))
            u = nxt
            if np.all(done):
                break
        else:
            raise ArithmeticError(f'the inverse did not converge in {MAX_ITERATIONS} '
                                  f'iterations (residual {np.max(np.abs(g)):.3g} m)')
        self.iterations = max(self.iterations, i)
        return u

    def solve_one(self, y: float) -> float:
        """`solve` for a one-joint inverse, step for step on floats (with the arrays' closed
        form, as the stage's one-joint update)."""
        d, ad, beta, gamma, slope_min = self._one
        finite(y, "the inverse's targets")
        u_prev, z_prev = self.u.item(), self.z.item()
        gap = y - (d * u_prev - z_prev)
        near, far = u_prev + gap / d, u_prev + gap / slope_min
        lo, hi = min(near, far), max(near, far)
        u = near
        for i in range(1, MAX_ITERATIONS + 1):
            z_new = self._model.update_one(z_prev, u - u_prev)
            g = (d * u - z_new) - y
            if g == 0.0:  # exactly there: keep it
                self.iterations = max(self.iterations, i)
                return u
            if g < 0.0:
                lo = u
            else:
                hi = u
            s = math.copysign(1.0, u - u_prev) if u != u_prev else 0.0
            slope = d - (ad - beta * s * z_new - gamma * abs(z_new))
            newton = u - g / (slope if slope > 0.0 else d)
            nxt = newton if lo < newton < hi else 0.5 * (lo + hi)
            if abs(nxt - u) <= self._tolerance * (1.0 + abs(u)):
                self.iterations = max(self.iterations, i)
                return nxt
            u = nxt
        raise ArithmeticError(f'the inverse did not converge in {MAX_ITERATIONS} '
                              f'iterations (residual {abs(g):.3g} m)')

    def apply(self, u: np.ndarray) -> None:
        """Move the compensator's state with the voltages actually applied."""
        u = self._per_joint(u)
        if self._one is not None:
            self.apply_one(u.item())
            return
        self.z = self._model.update(self.z, u - self.u)
        self.u = u.copy()

    def apply_one(self, u: float) -> None:
        """`apply` for a one-joint inverse, on floats (its arrays written in place)."""
        du = finite(u, "the inverse's voltages") - self.u.item()
        self.z[0] = self._model.update_one(self.z.item(), du)
        self.u[0] = u

    def _per_joint(self, values) -> np.ndarray:
        """values as one per joint (one for all is spread, only then: broadcast_to costs
        more than the arithmetic of a tick)."""
        values = np.asarray(values, float)
        if not (math.isfinite(values.item()) if values.size == 1 else np.isfinite(values).all()):
            raise ParameterError(f"the inverse's values must be finite, got {values.tolist()}")
        return values if values.shape == self.u.shape else np.broadcast_to(values, self.u.shape)

    def step(self, y: np.ndarray) -> np.ndarray:
        """`solve` for y and `apply` the result: the inverse's own path."""
        u = self.solve(y)
        self.apply(u)
        return u.copy()

    def path(self, y: np.ndarray) -> np.ndarray:
        """The voltages for each sample of y (samples x joints, or samples), from the
        current state."""
        y = np.asarray(y, float)
        out = np.empty(y.shape if y.ndim == 2 else (y.size, self.u.size))
        for k, row in enumerate(y.reshape(y.shape[0], -1)):
            out[k] = self.step(row)
        return out if y.ndim == 2 else out[:, 0] if self.u.size == 1 else out
