"""The piezo stage of eqs 11-12 for one or many joints: per step for the node, and whole
traces offline."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike

from piezo_ros.core.model.discretize import JointZoh, Zoh
from piezo_ros.core.model.hysteresis import (COMPILED_FROM, BoucWen, Hysteresis,
                                             PrandtlIshlinskii)
from piezo_ros.core.model.params import PRANDTL_ISHLINSKII, ParameterError, StageParams, finite
from piezo_ros.core.model.trace import joint_major

Joints = StageParams | Sequence[StageParams]
_TABLE1 = (StageParams(),)  # frozen: one for every stage that takes the defaults


def as_joints(params: Joints | None) -> tuple[StageParams, ...]:
    """One StageParams per joint (a single one means one joint)."""
    if params is None:
        return _TABLE1
    if isinstance(params, StageParams):
        return (params,)
    joints = tuple(params)
    if not joints or not all(isinstance(p, StageParams) for p in joints):
        raise ParameterError('need at least one StageParams, one per joint')
    return joints


def bouc_wen(joints: Sequence[StageParams]) -> BoucWen:
    """The Bouc-Wen hysteresis of these joints."""
    return BoucWen([p.alpha * p.d for p in joints], [p.beta for p in joints],
                   [p.gamma for p in joints])


def hysteresis_of(joints: Sequence[StageParams]) -> Hysteresis:
    """The hysteresis model of these joints (one model for all of them).

    Raises:
        ParameterError: If the joints name different models, or Prandtl-Ishlinskii
            thresholds that differ.
    """
    models = {p.hysteresis for p in joints}
    if len(models) > 1:
        raise ParameterError(f'one hysteresis model per stage, got {", ".join(sorted(models))}')
    if models != {PRANDTL_ISHLINSKII}:
        return bouc_wen(joints)
    if len({p.pi_thresholds for p in joints}) > 1:
        raise ParameterError('the joints of a stage share their pi_thresholds')
    return PrandtlIshlinskii(joints[0].pi_thresholds, [p.pi_weights for p in joints])


class Creep:
    """First-order creep elements of each joint, added to the measured position:
    c_i' = (g_i u - c_i) / tau_i, exact for a held voltage (and for one linear in time).

    Attributes:
        gains: g (joints x elements) [m/V].
        time_constants_s: tau (joints x elements) [s] (1 s where a joint has fewer).
    """

    def __init__(self, joints: Sequence[StageParams]) -> None:
        count = max(len(p.creep_gains) for p in joints)
        self.gains = np.zeros((len(joints), count))
        self.time_constants_s = np.ones((len(joints), count))
        for j, p in enumerate(joints):
            self.gains[j, :len(p.creep_gains)] = p.creep_gains
            self.time_constants_s[j, :len(p.creep_gains)] = p.creep_time_constants_s
        self._gains_one = self.gains[0].tolist()
        # the decay over the last duration advanced by (and its first row's, as floats)
        self._decay: tuple[float, np.ndarray, list[float]] = (math.nan, self.gains, [])

    def rest(self) -> np.ndarray:
        return np.zeros(self.gains.shape)

    def advance(self, c: np.ndarray, u: np.ndarray, duration_s: float) -> None:
        """c, in place, after duration_s with u held: c -> g u + (c - g u) exp(-h / tau)."""
        if self._decay[0] != duration_s:
            decay = np.exp(-duration_s / self.time_constants_s)
            self._decay = (duration_s, decay, decay[0].tolist())
        if c.shape[0] == 1:  # one joint: the same arithmetic on floats (cheaper on a row)
            row, v = c[0], float(u[0])
            for i, (g, a) in enumerate(zip(self._gains_one, self._decay[2])):
                target = g * v
                row[i] = (row[i] - target) * a + target
            return
        target = self.gains * u[:, None]
        c -= target
        c *= self._decay[1]
        c += target

    def rate(self, c: np.ndarray, u: np.ndarray) -> np.ndarray:
        """dc/dt summed over the elements [m/s]."""
        return ((self.gains * u[:, None] - c) / self.time_constants_s).sum(axis=1)


@dataclass(frozen=True, eq=False)
class StageState:
    """Per joint: displacement x [m], velocity v [m/s], the hysteresis state z (z [m] for
    Bouc-Wen, the stops (joints x stops) [V] for Prandtl-Ishlinskii), held voltage u [V],
    and the creep elements (joints x elements) [m], None at rest."""

    x: np.ndarray
    v: np.ndarray
    z: np.ndarray
    u: np.ndarray
    creep: np.ndarray | None = None

    @classmethod
    def rest(cls, joints: int = 1) -> StageState:
        """x = v = z = 0 and 0 V on every joint."""
        return cls(*(np.zeros(joints) for _ in range(4)))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, StageState) and all(
            np.array_equal(getattr(self, f), getattr(other, f)) for f in 'xvzu') and (
            np.array_equal(*(np.zeros(0) if s.creep is None or not s.creep.any() else s.creep
                             for s in (self, other))))


class PiezoStage:
    """The joints driven by held voltages, advanced exactly in whole steps of dt.

    The voltages applied by `apply` act from that instant on: z jumps exactly
    (hysteresis is rate independent) and the force k (d u - z) + f_ext is held
    while `advance` moves [x, v] by the exact zero-order-hold solution. Every
    operation works on all joints at once. x, v, z and u are the stage's own arrays, which
    a step may change in place: copy what you keep (or take `state`).
    """

    def __init__(self, params: Joints | None = None, dt: float = 1e-3,
                 state: StageState | None = None) -> None:
        self._dt = _check_dt(dt)
        self.configure(params=as_joints(params))
        self.set_state(state or StageState.rest(self.joints))

    @property
    def params(self) -> tuple[StageParams, ...]:
        """Physical parameters, one per joint."""
        return self._params

    @property
    def joints(self) -> int:
        """Number of joints."""
        return len(self._params)

    @property
    def hysteresis(self) -> Hysteresis:
        """The hysteresis model of the joints."""
        return self._hysteresis

    @property
    def dt(self) -> float:
        """Step length [s]."""
        return self._dt

    @property
    def state(self) -> StageState:
        """Current state (copies)."""
        return StageState(self.x.copy(), self.v.copy(), self.z.copy(), self.u.copy(),
                          self.creep.copy() if self.creep.size else None)

    def set_state(self, state: StageState) -> None:
        """Replace the state (for example to restore a checkpoint).

        Raises:
            ParameterError: If its hysteresis or creep state has another shape than the
                model's (a state at rest fits any model).
        """
        rows = np.empty((4, self.joints))  # filled row by row: cheaper than broadcast_to
        for row, f in zip((0, 1, 3), 'xvu'):
            rows[row] = getattr(state, f)
        z = self._fitted('hysteresis', state.z, self._hysteresis.rest())
        creep = self._fitted('creep', state.creep, np.zeros((self.joints, self._elements)))
        self._set_xv(rows[:3])
        self.u, self.z, self.creep = rows[3], z, creep

    def _fitted(self, what: str, given: np.ndarray | None, rest: np.ndarray) -> np.ndarray:
        """given as the model's state, copied; rest where it is None or zero (at rest)."""
        if given is None:
            return rest
        given = np.array(given, float)
        if given.shape == rest.shape or given.ndim == 0 or (given.ndim == rest.ndim == 1
                                                            and given.size == 1):
            return np.broadcast_to(given, rest.shape).copy()
        if not given.any():
            return rest
        raise ParameterError(f'a {what} state of shape {given.shape} for a model of '
                             f'{rest.shape}')

    @property
    def at_rest(self) -> bool:
        """x = v = 0, 0 V, and the hysteresis and creep at rest on every joint."""
        return not (self.x.any() or self.v.any() or self.u.any() or self.z.any()
                    or self.creep.any())

    @property
    def position(self) -> np.ndarray:
        """The measured position of each joint [m]: x, plus the creep and the sensor offset
        where the model has them (x itself where not)."""
        if self._plain_output:
            return self.x
        if self._one:  # the same sums on floats
            position = self.x.item() + self._offset.item()
            if self._creep_model is not None:
                position += sum(self.creep[0].tolist())
            return np.array([position])
        position = self.x + self._offset
        if self._creep_model is not None:
            position += self.creep.sum(axis=1)
        return position

    @property
    def rate(self) -> np.ndarray:
        """d position / dt of each joint [m/s] (v itself where the model has no creep)."""
        if self._creep_model is None:
            return self.v
        return self.v + self._creep_model.rate(self.creep, self.u)

    @property
    def hysteresis_output(self) -> np.ndarray:
        """The hysteresis term z of each joint [m]."""
        return self._hysteresis.output(self.z)

    def _set_xv(self, s: np.ndarray) -> None:
        """x and v as the first two rows of s, the force's room the third, so that a step
        of shared mechanics is one matrix product (a numpy call costs more than the
        arithmetic of 1000 joints)."""
        self._xvf = s
        self.x, self.v = s[0], s[1]

    def reset(self) -> None:
        """Return to rest: x = v = 0, u = 0, the hysteresis and creep at rest on every joint."""
        self.set_state(StageState.rest(self.joints))

    def configure(self, params: Joints | None = None, dt: float | None = None) -> None:
        """Change parameters (as many joints as before) and/or step length, keeping the
        state (a change of hysteresis model or of creep elements starts those at rest)."""
        if params is not None:
            joints = as_joints(params)
            if hasattr(self, '_params') and len(joints) != self.joints:
                raise ParameterError(f'{len(joints)} joint(s) given for a stage of {self.joints}')
            hysteresis = hysteresis_of(joints)
            m, b, k, d, f, q, offset = np.array(  # one pass over the joints
                [(p.m, p.b, p.k, p.d, p.f_ext, p.d_quadratic, p.sensor_offset)
                 for p in joints]).T
            self._params = joints
            self._kd, self._k, self._f, self._kq = k * d, k, f, k * q
            self._has_f, self._has_q = bool(self._f.any()), bool(self._kq.any())
            bouc_wen_model = isinstance(hysteresis, BoucWen)
            self._one = len(joints) == 1  # on floats (`_move_one`)
            self._kd1, self._k1, self._f1, self._kq1 = (
                float(a[0]) for a in (self._kd, self._k, self._f, self._kq))
            self._zohs = JointZoh(m, b, k)
            previous, self._hysteresis = getattr(self, '_hysteresis', None), hysteresis
            if previous is not None and previous.rest().shape != hysteresis.rest().shape:
                self.z = hysteresis.rest()
            self._update_one = hysteresis.update_one if bouc_wen_model else None
            self._stops_one = len(joints) == 1 and not bouc_wen_model  # one joint of stops
            self._creep_model = Creep(joints) if any(p.creep_gains for p in joints) else None
            self._elements = 0 if self._creep_model is None else self._creep_model.gains.shape[1]
            if hasattr(self, 'creep') and self.creep.shape != (len(joints), self._elements):
                self.creep = np.zeros((len(joints), self._elements))
            self._offset = offset
            self._plain_output = self._creep_model is None and not offset.any()
            self._kernels = (_kernels() if len(joints) >= COMPILED_FROM and bouc_wen_model
                             else None)
            # weights of a sum of the voltages that is finite exactly when each is: it cannot
            # overflow, nor leave the normal range above 2e-37 V
            self._finiteness_probe = np.full(len(joints), 2.0 ** -900)
        self._dt = self._dt if dt is None else _check_dt(dt)
        self._by: tuple[float, Zoh | None] = (math.nan, None)  # advance_by's last
        self._zoh = self._zohs.at(self._dt)
        self._step_matrix = _step_matrix(self._zoh)
        self._table = _table(self._zoh, self.joints)

    def apply(self, u: ArrayLike) -> None:
        """Apply voltages u [V] (one per joint, or one for all) from now on; z follows exactly.

        Raises:
            ParameterError: If a voltage is NaN or infinite (the state stays as it was: one
                NaN would make x NaN for good).
        """
        if self._one:
            value = _one_value(u)
            if value is not None:  # one joint: the closed form on floats, in place (cheaper)
                self._apply_one(finite(value, 'voltages'))
                return
        u = np.array(u, float, ndmin=1)  # a copy: the caller's array stays the caller's
        if u.shape != self.u.shape:  # one for all (np.full: cheaper than broadcast_to)
            u = np.full(self.u.shape, u[0]) if u.shape == (1,) else \
                np.broadcast_to(u, self.u.shape).copy()
        if not math.isfinite(np.dot(u, self._finiteness_probe)):  # cheaper than isfinite().all()
            bad = np.flatnonzero(~np.isfinite(u))
            raise ParameterError(f'voltages must be finite: {u[bad[0]]} at index {bad[0]} '
                                 f'({bad.size} such)')
        if self._kernels is not None:
            h = self._hysteresis
            self._kernels.bouc_wen_update(self.z, u - self.u, h.alpha_d, h.c_towards, h.c_away,
                                          h.y_towards, h.y_away)
        else:
            self.z = self._hysteresis.update(self.z, u - self.u)
        self.u = u

    def advance(self, steps: int = 1) -> None:
        """Advance by steps * dt with the voltages held (exact for any count).

        Raises:
            ParameterError: If steps is not a whole number >= 0 (the state stays).
        """
        if steps == 1:
            self._advance(self._zoh, self._dt)
        elif isinstance(steps, (int, np.integer)) and steps > 1:
            self.advance_by(self._dt * steps)
        elif steps != 0:
            raise ParameterError(f'steps must be a whole number >= 0, got {steps!r}')

    def advance_by(self, duration_s: float) -> None:
        """Advance by any duration [s] with the voltages held.

        Raises:
            ParameterError: If duration_s is not a finite number >= 0 (the state stays).
        """
        if 0.0 < duration_s < math.inf:
            if duration_s != self._by[0]:  # a servo's substeps repeat one duration
                self._by = (duration_s, self._zohs.at(duration_s))
            self._advance(self._by[1], duration_s)
        elif duration_s != 0.0:
            raise ParameterError(f'duration_s must be a finite number of seconds >= 0, got '
                                 f'{duration_s!r}')

    def _apply_one(self, u: float) -> float:
        """`apply` of one joint on floats; returns the new hysteresis output."""
        z = self._move_one(u)
        self.u[0] = u
        return z

    def _move_one(self, u: float) -> float:
        """One joint's hysteresis state moved, in place, from the held voltage to u, on
        floats (eq 12's closed form, or each stop moved and clipped); returns its output."""
        du = u - self.u.item()
        if not self._stops_one:
            z = self._update_one(self.z.item(), du)
            self.z[0] = z
            return z
        row = self.z[0]
        row[:] = moved = self._hysteresis.moved_one(row.tolist(), du)
        return self._hysteresis.output_one(moved)

    def _output_one(self) -> float:
        """One joint's hysteresis output z [m], on floats."""
        if not self._stops_one:
            return self.z.item()
        return self._hysteresis.output_one(self.z[0].tolist())

    def _advance_one(self, c: Zoh, u: float, z: float) -> None:
        """`advance` of one joint on floats, with u and z as they are held."""
        p00, p01, p10, p11, g0, g1 = c
        x, v = self.x.item(), self.v.item()
        f = self._kd1 * u - self._k1 * z + self._f1
        if self._has_q:
            f += self._kq1 * u * u
        self.x[0] = p00 * x + p01 * v + g0 * f
        self.v[0] = p10 * x + p11 * v + g1 * f

    def _advance(self, c: Zoh, duration_s: float) -> None:
        if self._creep_model is not None:
            self._creep_model.advance(self.creep, self.u, duration_s)
        if self._one:  # one joint: plain floats, cheaper than numpy on 1-element arrays
            self._advance_one(c, self.u.item(), self._output_one())
            return
        if self._kernels is not None:
            self._kernels.held_step(self.x, self.v, self.u, self.z, self._kd, self._kq,
                                    self._k, self._f,
                                    self._table if c is self._zoh else _table(c, self.joints))
            return
        s, after = self._xvf, np.empty(self._xvf.shape)  # after[2]: room for k z, then the next f
        f = np.multiply(self._kd, self.u, out=s[2])
        f -= np.multiply(self._k, self._hysteresis.output(self.z), out=after[2])
        if self._has_f:
            f += self._f
        if self._has_q:
            f += self._kq * self.u * self.u
        if isinstance(c.p00, float):  # shared: [x, v] = [Phi | Gamma] [x, v, f]
            np.dot(self._step_matrix if c is self._zoh else _step_matrix(c), s,
                   out=after[:2])  # dot: cheaper than matmul here
        else:  # coefficients per joint
            np.add(c.p00 * self.x + c.p01 * self.v, c.g0 * f, out=after[0])
            np.add(c.p10 * self.x + c.p11 * self.v, c.g1 * f, out=after[1])
        self._set_xv(after)

    def trace(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, its rate and z at each sample of u (samples x joints), each sample held
        for dt, from the current state (which stays as it is), in compiled code
        (`kernels`)."""
        from piezo_ros.core.model import kernels  # numba: offline paths only

        u_rows = np.ascontiguousarray(joint_major(u))
        x, v, z = (np.empty(u_rows.shape) for _ in range(3))
        h = self._hysteresis
        start = (self.u.copy(), self.z.copy(), self.x.copy(), self.v.copy())
        if isinstance(h, BoucWen):
            kernels.bouc_wen_trace(u_rows, *start, h.alpha_d, h.c_towards, h.c_away,
                                   self._kd, self._kq, self._k, self._f, self._table, x, v, z)
        else:
            kernels.stops_trace(u_rows, *start, h.thresholds,
                                np.ascontiguousarray(np.broadcast_to(h.weights, start[1].shape)),
                                self._kd, self._kq, self._k, self._f, self._table, x, v, z)
        if self._creep_model is not None:
            creep, rate = np.empty(u_rows.shape), np.empty(u_rows.shape)
            tau = self._creep_model.time_constants_s
            kernels.creep_trace(u_rows, self.creep.copy(), self._creep_model.gains,
                                np.exp(-self._dt / tau), 1.0 / tau, creep, rate)
            x += creep
            v += rate
        if not self._plain_output:
            x += self._offset[:, None]
        return x.T, v.T, z.T

    def step(self, u: ArrayLike) -> np.ndarray:
        """Apply u, advance one step, and return the new displacements [m] (raises as
        `apply`)."""
        if self._one:
            value = _one_value(u)
            if value is not None:  # one joint: both on floats, u and z not read back
                z = self._move_one(finite(value, 'voltages'))
                self.u[0] = value
                if self._creep_model is not None:
                    self._creep_model.advance(self.creep, self.u, self._dt)
                self._advance_one(self._zoh, value, z)
                return self.position
        self.apply(u)
        self._advance(self._zoh, self._dt)
        return self.position


@dataclass(frozen=True)
class SimulationResult:
    """Offline trace: sample k is the state at time[k] with voltage[k] just applied.

    The arrays have the voltage's shape: (samples,) for one joint, (samples, joints).
    """

    time: np.ndarray
    voltage: np.ndarray
    displacement: np.ndarray
    velocity: np.ndarray
    hysteresis: np.ndarray


def simulate(voltage: ArrayLike, dt: float, params: Joints | None = None,
             initial: StageState | None = None) -> SimulationResult:
    """Simulate a sampled voltage trace, each sample held for dt.

    Gives the numbers of stepping a PiezoStage with `apply` then `advance`, to round-off,
    in compiled loops.

    Args:
        voltage: Voltage samples [V]: (samples,) drives every joint alike, (samples, joints)
            one column per joint; voltage[k] is applied at k dt and held.
        dt: Sample period [s].
        params: Stage parameters, one per joint (Table 1, one joint, by default).
        initial: State before the first sample (rest by default).

    Returns:
        Time, voltage, displacement, velocity and hysteresis arrays, sample k at
        time k dt (displacement before the step that voltage[k] drives).

    Raises:
        ParameterError: If dt is not a positive finite number, a voltage is not finite or
            the shapes do not fit.
    """
    u_arr = np.asarray(voltage, dtype=float)
    if u_arr.ndim not in (1, 2):
        raise ParameterError(f'voltage must be (samples,) or (samples, joints), got shape '
                             f'{u_arr.shape}')
    if not np.all(np.isfinite(u_arr)):
        raise ParameterError('voltage contains non-finite samples')
    stage = PiezoStage(params, _check_dt(dt), initial)
    n = stage.joints
    u2 = u_arr.reshape(u_arr.shape[0], -1)
    if u2.shape[1] not in (1, n):
        raise ParameterError(f'voltage has {u2.shape[1]} columns for {n} joints')
    if u2.shape[1] != n:
        u2 = np.broadcast_to(u2, (u2.shape[0], n))
    x, v, z = stage.trace(u2)  # x: the measured position
    shape = u_arr.shape if n == 1 and u_arr.ndim == 1 else u2.shape
    time = np.arange(u2.shape[0], dtype=float)
    time *= dt
    return SimulationResult(time, np.array(u2).reshape(shape),
                            x.reshape(shape), v.reshape(shape), z.reshape(shape))


def _kernels():
    """The compiled kernels of a stage of many joints, imported and loaded (or compiled)
    here, at its configuration: numba's import and the kernels' first calls are paid by
    such a stage's start, not by its first tick."""
    from piezo_ros.core.model import kernels
    one = np.ones(1)
    kernels.bouc_wen_update(np.zeros(1), one, one, one, one, one, one)
    kernels.held_step(np.zeros(1), np.zeros(1), one, one, one, one, one, one,
                      np.ones((1, 6)))
    return kernels


def _table(c: Zoh, joints: int) -> np.ndarray:
    """(Phi, Gamma) of each joint as rows, from coefficients shared or per joint."""
    table = np.empty((joints, 6))
    table[:] = np.array(c).T
    return table


def _step_matrix(c: Zoh) -> np.ndarray | None:
    """[Phi | Gamma] of coefficients shared by all joints; else None."""
    if not isinstance(c.p00, float):
        return None
    return np.array([[c.p00, c.p01, c.g0], [c.p10, c.p11, c.g1]])


def _one_value(u: ArrayLike) -> float | None:
    """u as a float when it is one number (a float, or a numpy array or scalar of one
    element), else None."""
    if type(u) is float:
        return u
    if isinstance(u, (np.ndarray, np.floating)) and u.size == 1:
        return float(u.item())
    return None


def _check_dt(dt: float) -> float:
    if not (np.isfinite(dt) and dt > 0.0):
        raise ParameterError(f'dt must be a positive finite number of seconds, got {dt}')
    return float(dt)
