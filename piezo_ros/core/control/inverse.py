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
from collections.abc import Callable, Sequence

import numpy as np

from piezo_ros.core.model.hysteresis import BoucWen
from piezo_ros.core.model.params import ParameterError, StageParams, finite
from piezo_ros.core.model.stage import bouc_wen

MAX_ITERATIONS = 200  # bisection alone halves the bracket 200 times: far past round-off


def bouc_wen_root(update: Callable[[float, float], float], u_prev: float, z_prev: float,
                  target: float, linear: float, quadratic: float, alpha_d: float,
                  c_towards: float, c_away: float, slope_min: float, slope_max: float,
                  tolerance: float) -> tuple[float, int]:
    """The voltage u with linear u + quadratic u^2 - z(u) = target, z(u) = update(z_prev,
    u - u_prev) (eq 12 from the present state), and the iterations it took.

    The map's slope, linear + 2 quadratic u - dz/du with dz/du = alpha d - c s z at the new
    z (c by the branch: c_towards while s z < 0), lies in [slope_min, slope_max] along the
    increment, which brackets the root. Newton from the tangent at u_prev, bisected where a
    step would leave the bracket, until a step is within tolerance (1 + |u|) or the
    residual is 0.

    Raises:
        ArithmeticError: If that takes more than MAX_ITERATIONS (never for valid input).
    """
    gap = target - (linear * u_prev + quadratic * u_prev * u_prev - z_prev)
    near, far = u_prev + gap / slope_max, u_prev + gap / slope_min
    lo, hi = min(near, far), max(near, far)
    y_branch = z_prev if gap > 0.0 else -z_prev if gap < 0.0 else 0.0  # s z
    slope = linear + 2.0 * quadratic * u_prev - (
        alpha_d - (c_towards if y_branch < 0.0 else c_away) * y_branch)
    u = min(max(u_prev + gap / slope, lo), hi) if slope > 0.0 else near
    for i in range(1, MAX_ITERATIONS + 1):
        z_new = update(z_prev, u - u_prev)
        g = (linear * u + quadratic * u * u - z_new) - target
        if g == 0.0:  # exactly there: keep it
            return u, i
        if g < 0.0:
            lo = u
        else:
            hi = u
        y_branch = z_new if u > u_prev else -z_new if u < u_prev else 0.0
        slope = linear + 2.0 * quadratic * u - (
            alpha_d - (c_towards if y_branch < 0.0 else c_away) * y_branch)
        close = tolerance * (1.0 + abs(u))
        if slope > 0.0:
            newton = u - g / slope
            if abs(newton - u) <= close:  # on the map's own slope: the root is that close
                return newton, i
        else:  # round-off: a step as the steepest slope would take it
            newton = u - g / slope_max
        nxt = newton if lo < newton < hi else 0.5 * (lo + hi)
        if abs(nxt - u) <= close:
            return nxt, i
        u = nxt
    raise ArithmeticError(f'the inverse did not converge in {MAX_ITERATIONS} iterations '
                          f'(residual {abs(g):.3g} m)')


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
        first = joints[0]
        self._one = (first.d, first.alpha * first.d, first.beta - first.gamma,
                     first.beta + first.gamma, float(self._slope_min[0])) \
            if len(joints) == 1 else None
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

    def reaches_one(self, y: float, voltage_min: float, voltage_max: float) -> bool:
        """Whether d u - z(u) of a one-joint inverse surely takes the value y for a voltage
        in [voltage_min, voltage_max] from here: by its slope bound from the current voltage
        (no hysteresis update), with a margin far above round-off; False: not sure."""
        u = self.u.item()
        if not voltage_min <= u <= voltage_max:
            return False
        d, slope = self._one[0], self._one[4]
        here = d * u - self.z.item()
        margin = 1e-9 * slope * (voltage_max - voltage_min)
        return here - slope * (u - voltage_min) + margin <= y <= \
            here + slope * (voltage_max - u) - margin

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
        # from the tangent at u_prev on the branch the gap goes along, inside the bracket
        slope = self._d - (self._ad - self._beta * np.sign(gap) * self.z
                           - self._gamma * np.abs(self.z))
        u = np.where(slope > 0.0, np.minimum(np.maximum(
            self.u + gap / np.where(slope > 0.0, slope, self._d), lo), hi), near)
        for i in range(1, MAX_ITERATIONS + 1):
            g = self.output(u) - y
            lo = np.where(g < 0.0, u, lo)
            hi = np.where(g > 0.0, u, hi)
            # Newton on g' = d - dz/du, dz/du = alpha d - beta s z - gamma |z| at the new z
            z_new = self._model.update(self.z, u - self.u)
            s = np.sign(u - self.u)
            slope = self._d - (self._ad - self._beta * s * z_new - self._gamma * np.abs(z_new))
            newton = u - g / np.where(slope > 0.0, slope, self._d)
            close = self._tolerance * (1.0 + np.abs(u))
            near_root = (slope > 0.0) & (np.abs(newton - u) <= close)  # as bouc_wen_root
            inside = (newton > lo) & (newton < hi)
            root = g == 0.0  # exactly there: keep it
            nxt = np.where(root, u, np.where(near_root | inside, newton, 0.5 * (lo + hi)))
            done = root | near_root | (np.abs(nxt - u) <= close)
            u = nxt
            if np.all(done):
                break
        else:
            raise ArithmeticError(f'the inverse did not converge in {MAX_ITERATIONS} '
                                  f'iterations (residual {np.max(np.abs(g)):.3g} m)')
        self.iterations = max(self.iterations, i)
        return u

    def solve_one(self, y: float) -> float:
        """`solve` for a one-joint inverse on floats (`bouc_wen_root`, with the arrays'
        closed form of eq 12, as the stage's one-joint update)."""
        d, alpha_d, c_towards, c_away, slope_min = self._one
        u, i = bouc_wen_root(self._model.update_one, self.u.item(), self.z.item(),
                             finite(y, "the inverse's targets"), d, 0.0, alpha_d, c_towards,
                             c_away, slope_min, d, self._tolerance)
        self.iterations = max(self.iterations, i)
        return u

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


class InverseModel:
    """The inverse of any model the stage runs (Prandtl-Ishlinskii stops, a quadratic term,
    creep, a sensor offset; Bouc-Wen too), voltage after voltage: each step's voltage is the
    root of y(u) = d u + d_quadratic u^2 - z(u) + sum c_i(u) + sensor_offset, with z after
    the increment to u and each creep element after a step of dt_s with u held (c ->
    a c + g (1 - a) u). y increases with u between slope bounds over the voltage range, which
    bracket the root; regula falsi (Illinois) finds it to round-off, or ArithmeticError
    (one joint on floats, `solve_one`: Newton for Bouc-Wen, piece by piece for stops).

    The same interface as InverseHysteresis, which stays the classical model's (cheaper).
    """

    def __init__(self, joints: Sequence[StageParams], dt_s: float, voltage_min: np.ndarray,
                 voltage_max: np.ndarray, tolerance: float = 1e-14) -> None:
        from piezo_ros.core.model.stage import Creep, hysteresis_of

        joints = tuple(joints)
        self._h = hysteresis_of(joints)
        self._d = np.array([p.d for p in joints])
        self._q = np.array([p.d_quadratic for p in joints])
        self._offset = np.array([p.sensor_offset for p in joints])
        self._creep = Creep(joints) if any(p.creep_gains for p in joints) else None
        lo = np.broadcast_to(np.asarray(voltage_min, float), self._d.shape)
        hi = np.broadcast_to(np.asarray(voltage_max, float), self._d.shape)
        u_peak = np.maximum(np.abs(lo), np.abs(hi))
        creep_slope = np.zeros(self._d.shape)
        self._dt_s = dt_s
        if self._creep is not None:
            share = -np.expm1(-dt_s / self._creep.time_constants_s)
            creep_slope = (self._creep.gains * share).sum(axis=1)
        # y's slope along an increment: at least base - rise |z| (eq 12: dz/du <= alpha d +
        # (beta - gamma) |z| where z moves towards zero, <= alpha d away from it; a stop's
        # slope is 0 or 1), at most the top
        self._base = np.empty(self._d.shape)
        self._rise = np.zeros(self._d.shape)
        self._top = np.empty(self._d.shape)
        for j, p in enumerate(joints):
            quadratic = 2.0 * abs(p.d_quadratic) * u_peak[j]
            if p.hysteresis == 'prandtl_ishlinskii':
                low, reach = p.d - math.fsum(p.pi_weights), 0.0
            else:
                low = p.d * (1.0 - p.alpha)
                self._rise[j] = max(p.beta - p.gamma, 0.0)
                # |z| grows only away from zero, over at most the range's travel
                reach = min(p.hysteresis_bound, p.alpha * p.d * 2.0 * u_peak[j])
            self._base[j] = low - quadratic + min(creep_slope[j], 0.0)
            self._top[j] = p.d + quadratic + max(creep_slope[j], 0.0)
            worst = self._base[j] - self._rise[j] * reach
            if not worst > 0.0:
                raise ParameterError(
                    f'joint {j}: the model is not strictly increasing in the voltage over '
                    f'[{lo[j]:g}, {hi[j]:g}] V (its slope may fall to {worst:.3g} m/V), so it '
                    'has no unique inverse')
        self._tolerance = tolerance
        self.iterations = 0
        # one joint: on floats (_one for Bouc-Wen, _stops for the stops). Over a step with
        # u held the creep elements add sum(c a) + u sum(g (1 - a)) (a = exp(-dt_s / tau)):
        # linear in u
        self._one = self._stops = None
        self._decay = None if self._creep is None else \
            np.exp(-dt_s / self._creep.time_constants_s[0])
        creep_gain = 0.0 if self._creep is None else \
            float(np.dot(self._creep.gains[0], 1.0 - self._decay))
        h = self._h
        if len(joints) == 1 and isinstance(h, BoucWen):
            self._one = (float(self._d[0]), float(self._q[0]), float(self._offset[0]),
                         creep_gain, float(self._base[0]), float(self._rise[0]),
                         float(self._top[0]), float(h.alpha_d[0]), float(h.c_towards[0]),
                         float(h.c_away[0]))
        elif len(joints) == 1:
            self._stops = (float(self._d[0]) + creep_gain, float(self._q[0]),
                           float(self._offset[0]), h.thresholds.tolist(), h.weights[0].tolist())
        self.reset()

    def reset(self, u: np.ndarray | None = None, z: np.ndarray | None = None) -> None:
        """Start again from rest (the hysteresis and creep at rest), at voltages u."""
        self.u = np.zeros(self._d.shape) if u is None else np.array(u, float)
        self.z = self._h.rest() if z is None else np.array(z, float)
        self.c = None if self._creep is None else self._creep.rest()
        self._held()

    def _held(self) -> None:
        """What the creep elements keep of their state over a step, sum(c a), for the
        one-joint path (0 without creep)."""
        self._creep_held = 0.0 if self.c is None or (self._one is None and self._stops is None) \
            else float(np.dot(self.c[0], self._decay))

    def output(self, u: np.ndarray) -> np.ndarray:
        """y if the voltage went from the current one to u (and were held for a step)."""
        u = np.broadcast_to(np.asarray(u, float), self._d.shape)
        y = self._d * u + self._q * u * u - self._h.output(self._h.update(self.z, u - self.u))
        y += self._offset
        if self.c is not None:
            after = self.c.copy()
            self._creep.advance(after, u, self._dt_s)
            y += after.sum(axis=1)
        return y

    def solve(self, y: np.ndarray) -> np.ndarray:
        """The voltages that bring y(u) to y [m] from the current state.

        Raises:
            ParameterError: If a target is NaN or infinite.
            ArithmeticError: If a root was not found to tolerance.
        """
        y = np.asarray(y, float)
        if not np.isfinite(y).all():
            raise ParameterError(f"the inverse's targets must be finite, got {y.tolist()}")
        if (self._one is not None or self._stops is not None) and y.size == 1:
            return np.array([self.solve_one(y.item())])
        y = np.broadcast_to(y, self._d.shape)
        gap = y - self.output(self.u)
        slope_min = self._base - self._rise * np.abs(self._h.output(self.z))
        a, b = self.u + gap / self._top, self.u + gap / slope_min
        fa, fb = self.output(a) - y, self.output(b) - y
        side = np.zeros(self._d.shape)  # Illinois: which end was kept last, to halve it
        u = a.copy()
        for i in range(1, MAX_ITERATIONS + 1):
            denominator = fb - fa
            secant = b - fb * (b - a) / np.where(denominator != 0.0, denominator, 1.0)
            u = np.where(fa == 0.0, a, np.where(fb == 0.0, b, np.where(
                denominator != 0.0, secant, 0.5 * (a + b))))
            done = (fa == 0.0) | (fb == 0.0) | (
                np.abs(b - a) <= self._tolerance * (1.0 + np.abs(u)))
            if np.all(done):
                break
            f = self.output(u) - y
            same = np.sign(f) == np.sign(fb)  # the root lies between a and u
            fa_new = np.where(same, np.where(side == 1.0, 0.5 * fa, fa), fb)
            a_new = np.where(same, a, b)
            side = np.where(same, 1.0, -1.0)
            a, fa, b, fb = a_new, fa_new, u, f
        else:
            raise ArithmeticError(f'the inverse did not converge in {MAX_ITERATIONS} '
                                  f'iterations (bracket {np.max(np.abs(b - a)):.3g} V)')
        self.iterations = max(self.iterations, i)
        return u

    def apply(self, u: np.ndarray) -> None:
        """Move the compensator's state with the voltages applied (and held for a step)."""
        u = np.broadcast_to(np.asarray(u, float), self._d.shape)
        if not np.isfinite(u).all():
            raise ParameterError(f"the inverse's values must be finite, got {u.tolist()}")
        self.z = self._h.update(self.z, u - self.u)
        if self.c is not None:
            self._creep.advance(self.c, u, self._dt_s)
        self.u = np.array(u)
        self._held()

    def output_one(self, u: float) -> float:
        """`output` of one joint, on floats."""
        if self._stops is not None:
            linear, q, offset = self._stops[:3]
            z = self._h.output_one(self._h.moved_one(self.z[0].tolist(), u - self.u.item()))
            return linear * u + q * u * u - z + offset + self._creep_held
        if self._one is None:
            return float(self.output(np.array([u]))[0])
        d, q, offset, creep_gain, *_ = self._one
        z = self._h.update_one(self.z.item(), u - self.u.item())
        return d * u + q * u * u - z + offset + (self._creep_held + creep_gain * u)

    def reaches_one(self, y: float, voltage_min: float, voltage_max: float) -> bool:
        """Whether y of one Bouc-Wen joint surely takes the value y for a voltage in
        [voltage_min, voltage_max] from here: by the slope bound the solve brackets with
        (base - rise |z| along any increment), with a margin far above round-off; False:
        not sure (and for other models)."""
        if self._one is None:
            return False
        u = self.u.item()
        if not voltage_min <= u <= voltage_max:
            return False
        base, rise = self._one[4:6]
        here = self.output_one(u)
        slope = base - rise * abs(self.z.item())
        margin = 1e-9 * slope * (voltage_max - voltage_min)
        return here - slope * (u - voltage_min) + margin <= y <= \
            here + slope * (voltage_max - u) - margin

    def solve_one(self, y: float) -> float:
        """`solve` of one joint on floats. Bouc-Wen: Newton on y(u), whose slope is d +
        2 d_quadratic u + the creep's gain - dz/du (eq 12: alpha d - c s z at the new z, c
        by the branch), bracketed by the slope bounds and bisected where a step would
        leave the bracket; to round-off, or ArithmeticError. Stops: `_solve_stops`."""
        if self._stops is not None:
            return self._solve_stops(y)
        if self._one is None:
            return float(self.solve(np.array([y]))[0])
        d, q, offset, creep_gain, base, rise, top, alpha_d, c_towards, c_away = self._one
        z_prev = self.z.item()
        # what d u + q u^2 + creep_gain u - z is to be
        held = finite(y, "the inverse's targets") - offset - self._creep_held
        u, i = bouc_wen_root(self._h.update_one, self.u.item(), z_prev, held, d + creep_gain, q,
                             alpha_d, c_towards, c_away, base - rise * abs(z_prev), top,
                             self._tolerance)
        self.iterations = max(self.iterations, i)
        return u

    def _solve_stops(self, y: float) -> float:
        """`solve` of one joint of stops, on floats and exact: along the increment each stop
        moves with u until it saturates, so y is a quadratic in u between those voltages;
        the root is on the first piece where y passes the target, in closed form."""
        linear, q, offset, thresholds, weights = self._stops
        held = finite(y, "the inverse's targets") - offset - self._creep_held
        u = self.u.item()
        stops = self.z[0].tolist()
        g = linear * u + q * u * u - self._h.output_one(stops) - held
        if g == 0.0:
            return u
        sign = 1.0 if g < 0.0 else -1.0  # the way u goes: y increases with u
        # each stop's travel to its end that way, and its weight: it moves until then
        ends = sorted((r - sign * e, w) for e, r, w in zip(stops, thresholds, weights))
        moving = math.fsum(weights)  # the weight of the stops still moving
        travelled, pieces = 0.0, 0
        for end, w in [*ends, (math.inf, 0.0)]:
            if end <= travelled:  # at its end already (or with the one before)
                moving -= w
                continue
            pieces += 1
            # on this piece g(u + sign t) = g + slope t + q t^2, slope = g'(u) along sign
            slope = sign * (linear + 2.0 * q * u - moving)
            length = end - travelled
            after = g + slope * length + q * length * length
            if end == math.inf or (after >= 0.0 if sign > 0.0 else after <= 0.0):
                # the smaller root of q t^2 + slope t + g (a stable form; linear at q = 0)
                root = math.sqrt(max(slope * slope - 4.0 * q * g, 0.0))
                t = -2.0 * g / (slope + math.copysign(root, slope))
                self.iterations = max(self.iterations, pieces)
                return u + sign * min(max(t, 0.0), length)
            u += sign * length
            g = after
            travelled = end
            moving -= w
        raise ArithmeticError('the inverse found no root')  # the last piece never ends

    def apply_one(self, u: float) -> None:
        """`apply` of one joint, on floats (its arrays written in place)."""
        if self._one is None and self._stops is None:
            self.apply(np.array([u]))
            return
        du = finite(u, "the inverse's voltages") - self.u.item()
        if self._stops is not None:
            self.z[0] = self._h.moved_one(self.z[0].tolist(), du)
        else:
            self.z[0] = self._h.update_one(self.z.item(), du)
        if self.c is not None:
            self._creep.advance(self.c, np.array([u]), self._dt_s)
        self.u[0] = u
        self._held()

    def step(self, y: np.ndarray) -> np.ndarray:
        """`solve` for y and `apply` the result."""
        u = self.solve(y)
        self.apply(u)
        return u.copy()

    def path(self, y: np.ndarray) -> np.ndarray:
        """The voltages for each sample of y (samples x joints, or samples)."""
        y = np.asarray(y, float)
        out = np.empty(y.shape if y.ndim == 2 else (y.size, self.u.size))
        for k, row in enumerate(y.reshape(y.shape[0], -1)):
            out[k] = self.step(row)
        return out if y.ndim == 2 else out[:, 0] if self.u.size == 1 else out


def inverse_of(joints: Sequence[StageParams], dt_s: float, voltage_min: np.ndarray,
               voltage_max: np.ndarray) -> InverseHysteresis | InverseModel:
    """The compensator's inverse: the classical one for the paper's model, else the
    general one.

    Raises:
        ParameterError: If the model has no unique inverse.
    """
    joints = tuple(joints)
    if all(p.classical for p in joints):
        return InverseHysteresis(joints)
    return InverseModel(joints, dt_s, voltage_min, voltage_max)
