"""The stage's displacement over a whole recording, exact and fast enough to fit.

Two ways an input can be held between what was recorded:

- `Events`: voltages applied at exact instants and held (a zero-order hold at arbitrary
  times), as the stage's `applied_commands` record them. The displacement is taken on a
  uniform grid of sample instants.
- `Sampled`: a continuous voltage sampled on a uniform grid, linear between samples
  (hold 'linear') or held (hold 'zoh').

The hysteresis term z depends on the voltage path only (rate independence), so it is
exact at every instant the voltage is known, whatever the times. The linear stage
m x'' + b x' + k x = F is linear time invariant, so with the force held (or linear)
between known instants its response on the grid is a second-order recursion, computed
by two `lfilter` calls: an event between grid points contributes through
Gamma(h) = A^-1 (exp(A h) - I) B for the time h it acts before the next grid point.

With a linear hold, z is exact at the samples and at mid-step, and the force between
samples is the parabola through them (the ramp and the bow are closed-form responses
too). z is exponential in u within a step, so what remains is of order (c du)^3 of a
step's change of z: 1e-10 of range for the paper's triangles at 2 kHz.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from piezo_ros.core.model.discretize import gammas, zoh
from piezo_ros.core.model.hysteresis import BoucWen
from piezo_ros.core.model.params import ParameterError, StageParams

HOLDS = ('linear', 'zoh')


@dataclass(frozen=True)
class Events:
    """Voltages applied at instants from a rest state (x = v = z = 0, 0 V), each held.

    Attributes:
        t_s: Instants of the applied voltages [s], non-decreasing; the first is the rest.
        voltage: The voltage applied at each instant [V].
        sample_t0_s: The first sample instant [s] (at or after t_s[0]).
        dt_s: The sample period [s].
        samples: Grid index of each sample, increasing (a grid may have gaps).
    """

    t_s: np.ndarray
    voltage: np.ndarray
    sample_t0_s: float
    dt_s: float
    samples: np.ndarray


@dataclass(frozen=True)
class Sampled:
    """A voltage sampled every dt_s, from rest at its first value (reached from 0 V).

    Attributes:
        voltage: The samples [V].
        dt_s: The sample period [s].
        hold: 'linear' (a continuous drive, linear between samples) or 'zoh' (held; the
            sample k displacement is taken before voltage k acts).
    """

    voltage: np.ndarray
    dt_s: float
    hold: str = 'linear'

    def __post_init__(self) -> None:
        if self.hold not in HOLDS:
            raise ParameterError(f'input hold must be one of {", ".join(HOLDS)}, got '
                                 f'{self.hold!r}')


Excitation = Events | Sampled


def _polynomial_holds(p: StageParams, dt: float) -> tuple[np.ndarray, ...]:
    """The state's response over dt to a held unit force, to a ramp 0 -> 1 and to a bump
    4 s (1 - s) (s = t / dt), from one matrix exponential of the stage augmented with the
    powers of s."""
    from scipy.linalg import expm

    block = np.zeros((5, 5))
    block[:2, :2] = np.array([[0.0, 1.0], [-p.k / p.m, -p.b / p.m]]) * dt
    block[1, 2] = dt / p.m
    block[2, 3] = block[3, 4] = 1.0
    e = expm(block)  # columns 2, 3, 4: the integrals against 1, s and s^2 / 2
    return e[:2, 2], e[:2, 3], 4.0 * e[:2, 3] - 8.0 * e[:2, 4]


def _respond(p: StageParams, dt: float, w0: np.ndarray, w1: np.ndarray) -> np.ndarray:
    """x_n of s_{n+1} = Phi s_n + (w0_n, w1_n) from s_0 = 0, at n = 0 .. len(w0)."""
    from scipy.signal import lfilter

    c = zoh(p.m, p.b, p.k, dt)
    a = (1.0, -(c.p00 + c.p11), c.p00 * c.p11 - c.p01 * c.p10)
    x = np.zeros(w0.size + 1)
    x[1:] = lfilter((1.0, -c.p11), a, w0) + lfilter((0.0, c.p01), a, w1)
    return x


def _hysteresis(p: StageParams, u: np.ndarray) -> np.ndarray:
    """z after each voltage of a path from 0 V at rest."""
    return BoucWen([p.alpha * p.d], [p.beta], [p.gamma]).path(u.reshape(-1, 1), 0.0, 0.0)[:, 0]


def displacement(p: StageParams, excitation: Excitation) -> np.ndarray:
    """The model's displacement [m] at each sample of the excitation."""
    if isinstance(excitation, Sampled):
        return _sampled(p, excitation)
    return _events(p, excitation)


def _sampled(p: StageParams, e: Sampled) -> np.ndarray:
    u = np.asarray(e.voltage, float)
    model = BoucWen([p.alpha * p.d], [p.beta], [p.gamma])
    z = model.path(u.reshape(-1, 1), 0.0, 0.0)
    force = p.k * (p.d * u - z[:, 0]) + p.f_ext
    g = force - force[0]  # from the equilibrium under the first sample's force
    if e.hold == 'zoh':
        g0, g1 = gammas(p.m, p.b, p.k, np.array([e.dt_s]))
        w0, w1 = g0[0] * g[:-1], g1[0] * g[:-1]
    else:
        held, ramp, bump = _polynomial_holds(p, e.dt_s)
        # z is exponential in u within a step: its bow from the chord, through z exactly
        # at mid-step, as a parabola (what remains is of order (c du)^3)
        mid = model.update(z[:-1], 0.5 * np.diff(u).reshape(-1, 1))[:, 0]
        bow = -p.k * (mid - 0.5 * (z[:-1, 0] + z[1:, 0]))
        w0 = (held[0] - ramp[0]) * g[:-1] + ramp[0] * g[1:] + bump[0] * bow
        w1 = (held[1] - ramp[1]) * g[:-1] + ramp[1] * g[1:] + bump[1] * bow
    return force[0] / p.k + _respond(p, e.dt_s, w0, w1)


def _events(p: StageParams, e: Events) -> np.ndarray:
    u = np.asarray(e.voltage, float)
    force = p.k * (p.d * u - _hysteresis(p, u)) + p.f_ext
    jumps = np.diff(force, prepend=0.0)  # the rest state is at zero force before its event
    dt = e.dt_s
    steps_before = int(np.ceil((e.sample_t0_s - e.t_s[0]) / dt - 1e-9))
    origin = e.sample_t0_s - steps_before * dt  # a grid point at or before the rest
    n = steps_before + int(e.samples[-1]) + 1
    position = (e.t_s - origin) / dt
    # an event at a grid instant acts after that sample: it starts the step there
    step = np.floor(position + 1e-9).astype(np.int64)
    keep = step < n - 1
    step, h = step[keep], (step[keep] + 1 - position[keep]) * dt
    g0, g1 = gammas(p.m, p.b, p.k, np.append(np.clip(h, 0.0, dt), dt))
    # the force held from the steps before, over a whole step, and each jump for its part
    held = np.concatenate([[0.0], np.cumsum(np.bincount(step, jumps[keep], n - 1))[:-1]])
    w0 = g0[-1] * held + np.bincount(step, g0[:-1] * jumps[keep], n - 1)
    w1 = g1[-1] * held + np.bincount(step, g1[:-1] * jumps[keep], n - 1)
    return _respond(p, dt, w0, w1)[steps_before + np.asarray(e.samples)]
