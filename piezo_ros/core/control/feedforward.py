"""Feedforward that inverts the whole stage: the linear dynamics, then the hysteresis.

For a reference r with known derivatives, the quasi-static input that makes the stage
follow it is y = r + (b/k) r' + (m/k) r'' - f_ext / k (eq 11 solved for d u - z); the
exact inverse of the hysteresis turns y into voltages. The voltage of step k is held
over [t_k, t_k + dt) by the stage, so y is taken at the step's middle, t_k + dt/2: held
values then match the continuous force to second order (taking it at t_k would lag the
stage by half a step, about 0.1 % of range at 1 Hz). A one-step discrete inversion
would be exact at the samples but rings at Nyquist (the ZOH's sampling zero is near -1).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from piezo_ros.core.control.inverse import InverseHysteresis
from piezo_ros.core.model.params import StageParams

Reference = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def quasi_static(joints: Sequence[StageParams], r: np.ndarray, v: np.ndarray,
                 a: np.ndarray, dynamics: bool = True) -> np.ndarray:
    """d u - z that makes eq 11 give x = r: r + (b/k) r' + (m/k) r'' - f_ext/k, per joint
    (columns); with dynamics=False only r - f_ext/k (inverse hysteresis alone)."""
    b, k, m, f = (np.array([getattr(p, n) for p in joints]) for n in ('b', 'k', 'm', 'f_ext'))
    y = r - f / k
    if dynamics:
        y = y + (b / k) * v + (m / k) * a
    return y


def feedforward(reference: Reference, times_s: np.ndarray, dt_s: float,
                joints: Sequence[StageParams], dynamics: bool = True) -> np.ndarray:
    """Voltages for steps starting at times_s (samples x joints), each held for dt_s.

    Args:
        reference: t -> (position, velocity, acceleration), arrays broadcast to joints.
        times_s: Start of each step [s].
        dt_s: Step length [s]; the reference is taken at the middle of each step.
        joints: The compensator's model of each joint.
        dynamics: Invert the linear stage too (else the hysteresis only).
    """
    joints = tuple(joints)
    mid = np.asarray(times_s, float) + (0.5 * dt_s if dynamics else 0.0)
    r, v, a = (np.broadcast_to(np.asarray(q, float).reshape(mid.size, -1),
                               (mid.size, len(joints))) for q in reference(mid))
    return InverseHysteresis(joints).path(quasi_static(joints, r, v, a, dynamics))
