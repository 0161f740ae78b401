"""The piezo stage of eqs 11-12: a per-step model for the node and an offline trace API."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from piezo_ros.core.discretize import Zoh, zoh
from piezo_ros.core.hysteresis import hysteresis_update
from piezo_ros.core.params import ParameterError, StageParams
from piezo_ros.core.trace import hysteresis_path, linear_response


@dataclass(frozen=True)
class StageState:
    """Stage state: displacement x [m], velocity v [m/s], hysteresis z [m], held voltage u [V]."""

    x: float = 0.0
    v: float = 0.0
    z: float = 0.0
    u: float = 0.0


class PiezoStage:
    """The stage driven by a held voltage, advanced exactly in whole steps of dt.

    The voltage applied by `apply` acts from that instant on: z jumps exactly
    (hysteresis is rate independent) and the force k (d u - z) + f_ext is held
    while `advance` moves [x, v] by the exact zero-order-hold solution.
    """

    def __init__(self, params: StageParams | None = None, dt: float = 1e-3,
                 state: StageState | None = None) -> None:
        self._params = params or StageParams()
        self._dt = _check_dt(dt)
        self._zoh = zoh(self._params.m, self._params.b, self._params.k, self._dt)
        self.set_state(state or StageState())

    @property
    def params(self) -> StageParams:
        """Current physical parameters."""
        return self._params

    @property
    def dt(self) -> float:
        """Step length [s]."""
        return self._dt

    @property
    def state(self) -> StageState:
        """Current state."""
        return StageState(self.x, self.v, self.z, self.u)

    def set_state(self, state: StageState) -> None:
        """Replace the state (for example to restore a checkpoint)."""
        self.x, self.v, self.z, self.u = state.x, state.v, state.z, state.u

    def reset(self) -> None:
        """Return to rest: x = v = z = 0 and u = 0."""
        self.set_state(StageState())

    def configure(self, params: StageParams | None = None, dt: float | None = None) -> None:
        """Change parameters and/or step length, keeping the state."""
        self._params = params or self._params
        self._dt = self._dt if dt is None else _check_dt(dt)
        self._zoh = zoh(self._params.m, self._params.b, self._params.k, self._dt)

    def apply(self, u: float) -> None:
        """Apply voltage u [V] from now on (z follows exactly)."""
        p = self._params
        self.z = hysteresis_update(self.z, u - self.u, p.alpha * p.d, p.beta, p.gamma)
        self.u = u

    def advance(self, steps: int = 1) -> None:
        """Advance by steps * dt with the current voltage held (exact for any count)."""
        if steps == 1:
            self._advance(self._zoh)
        elif steps > 1:
            self.advance_by(self._dt * steps)

    def advance_by(self, duration_s: float) -> None:
        """Advance by any duration [s] with the current voltage held."""
        if duration_s > 0.0:
            p = self._params
            self._advance(zoh(p.m, p.b, p.k, duration_s))

    def _advance(self, c: Zoh) -> None:
        p = self._params
        f = p.k * (p.d * self.u - self.z) + p.f_ext
        self.x, self.v = (c.p00 * self.x + c.p01 * self.v + c.g0 * f,
                          c.p10 * self.x + c.p11 * self.v + c.g1 * f)

    def step(self, u: float) -> float:
        """Apply u, advance one step, and return the new displacement [m]."""
        self.apply(u)
        self.advance()
        return self.x


@dataclass(frozen=True)
class SimulationResult:
    """Offline trace: sample k is the state at time[k] with voltage[k] just applied."""

    time: np.ndarray
    voltage: np.ndarray
    displacement: np.ndarray
    velocity: np.ndarray
    hysteresis: np.ndarray


def simulate(voltage: ArrayLike, dt: float, params: StageParams | None = None,
             initial: StageState | None = None) -> SimulationResult:
    """Simulate a sampled voltage trace, each sample held for dt.

    Gives the numbers of stepping a PiezoStage with `apply` then `advance`, to round-off,
    at numpy speed.

    Args:
        voltage: Voltage samples [V]; voltage[k] is applied at k dt and held.
        dt: Sample period [s].
        params: Stage parameters (Table 1 by default).
        initial: State before the first sample (rest by default).

    Returns:
        Time, voltage, displacement, velocity and hysteresis arrays, sample k at
        time k dt (displacement before the step that voltage[k] drives).

    Raises:
        ParameterError: If dt is not a positive finite number or a voltage is not finite.
    """
    u_arr = np.asarray(voltage, dtype=float)
    if u_arr.ndim != 1:
        raise ParameterError(f'voltage must be one-dimensional, got shape {u_arr.shape}')
    if not np.all(np.isfinite(u_arr)):
        raise ParameterError('voltage contains non-finite samples')
    p = params or StageParams()
    c = zoh(p.m, p.b, p.k, _check_dt(dt))
    s0 = initial or StageState()
    z = hysteresis_path(u_arr, s0.u, s0.z, p.alpha * p.d, p.beta, p.gamma)
    x, v = linear_response(p.k * (p.d * u_arr - z) + p.f_ext, c, s0.x, s0.v)
    return SimulationResult(np.arange(u_arr.size) * dt, u_arr.copy(), x, v, z)


def _check_dt(dt: float) -> float:
    if not (np.isfinite(dt) and dt > 0.0):
        raise ParameterError(f'dt must be a positive finite number of seconds, got {dt}')
    return float(dt)
