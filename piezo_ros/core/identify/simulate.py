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
between known instants its response on the grid is the state recurrence of its exact
hold, in compiled code (`kernels`): an event between grid points contributes through
Gamma(h) = A^-1 (exp(A h) - I) B for the time h it acts before the next grid point.

With a linear hold, z is exact at the samples and at mid-step, and the force between
samples is the parabola through them (the ramp and the bow are closed-form responses
too). z is exponential in u within a step, so what remains is of order (c du)^3 of a
step's change of z: 1e-10 of range for the paper's triangles at 2 kHz.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from piezo_ros.core.model.discretize import zoh
from piezo_ros.core.model.params import PRANDTL_ISHLINSKII, ParameterError, StageParams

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
    from piezo_ros.core.model import kernels  # numba: offline paths only

    block = np.zeros((5, 5))
    block[:2, :2] = np.array([[0.0, 1.0], [-p.k / p.m, -p.b / p.m]]) * dt
    block[1, 2] = dt / p.m
    block[2, 3] = block[3, 4] = 1.0
    e = kernels.expm(block)  # columns 2, 3, 4: the integrals against 1, s and s^2 / 2
    return e[:2, 2], e[:2, 3], 4.0 * e[:2, 3] - 8.0 * e[:2, 4]


def displacement(p: StageParams, excitation: Excitation) -> np.ndarray:
    """The model's displacement [m] at each sample of the excitation."""
    if isinstance(excitation, Sampled):
        return _sampled(p, excitation)
    return _events(p, excitation)


def _sampled(p: StageParams, e: Sampled) -> np.ndarray:
    from piezo_ros.core.model import kernels  # numba: offline paths only

    u = np.ascontiguousarray(e.voltage, float)
    x = np.empty(u.size)
    if u.size == 0:
        return x
    linear = e.hold == 'linear'
    z, z_mid = hysteresis_samples(p, u, linear)
    c = np.array(zoh(p.m, p.b, p.k, e.dt_s))
    if linear:
        held, ramp, bump = _polynomial_holds(p, e.dt_s)
    else:
        held, ramp, bump = c[4:], np.zeros(2), np.zeros(2)
    kernels.sampled_response(u, z, z_mid, p.k * p.d, p.k * p.d_quadratic, p.k, p.f_ext, c[:4],
                             held, ramp, bump, linear, x)
    if p.creep_gains:
        kernels.creep_samples(u, np.array(p.creep_gains), np.array(p.creep_time_constants_s),
                              e.dt_s, linear, x)
    if p.sensor_offset:
        x += p.sensor_offset
    return x


def hysteresis_samples(p: StageParams, u: np.ndarray,
                       linear: bool) -> tuple[np.ndarray, np.ndarray]:
    """z at each sample of u (reached from 0 V at rest) and, linear, at each mid-step."""
    from piezo_ros.core.model import kernels  # numba: offline paths only

    z, z_mid = np.empty(u.size), np.empty(max(u.size - 1, 0) if linear else 0)
    if p.hysteresis == PRANDTL_ISHLINSKII:
        kernels.stops_samples(u, np.array(p.pi_thresholds), np.array(p.pi_weights), linear,
                              z, z_mid)
    else:
        kernels.bouc_wen_samples(u, p.alpha * p.d, p.beta - p.gamma, p.beta + p.gamma, linear,
                                 z, z_mid)
    return z, z_mid


def _events(p: StageParams, e: Events) -> np.ndarray:
    from piezo_ros.core.model import kernels  # numba: offline paths only

    if not p.classical:
        raise ParameterError('voltages applied at recorded instants (a bag) are simulated '
                             'for the classical model only; fit a CSV recording for the '
                             'other models')
    dt = e.dt_s
    steps_before = int(np.ceil((e.sample_t0_s - e.t_s[0]) / dt - 1e-9))
    origin = e.sample_t0_s - steps_before * dt  # a grid point at or before the rest
    n = steps_before + int(e.samples[-1]) + 1
    x = np.empty(n)
    kernels.events_response(np.ascontiguousarray((e.t_s - origin) / dt),
                            np.ascontiguousarray(e.voltage, float), dt, p.m, p.b, p.k,
                            p.k * p.d, p.f_ext, p.alpha * p.d, p.beta - p.gamma,
                            p.beta + p.gamma, x)
    return x[steps_before + np.asarray(e.samples)]
