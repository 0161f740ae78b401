"""Exact replay of a recorded input timeline: the model's state at any instants."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from piezo_ros.core.model.params import PHYSICAL, ParameterError
from piezo_ros.core.model.runner import Applied
from piezo_ros.core.model.stage import Joints, PiezoStage, as_joints


@dataclass(frozen=True)
class Replayed:
    """The state at each requested instant (samples x joints)."""

    t_ns: np.ndarray
    displacement: np.ndarray
    velocity: np.ndarray
    hysteresis: np.ndarray
    voltage: np.ndarray


def replay(params: Joints, applied: Sequence[Applied], times_ns: np.ndarray) -> Replayed:
    """Run the model through the applied voltages at their instants, from the first return
    to rest, and take its state at times_ns (before what is stamped at the same instant).

    The stage publishes both (`applied_commands`, `joint_states`), so the replay of a
    recording equals what the stage published to round-off: the model is exact between
    instants, whatever the steps. The same closed forms, in compiled code
    (`kernels.replay`).

    Raises:
        ParameterError: If no event sets the state to rest before the first instant asked
            for, or the timeline goes back in time.
    """
    events = list(applied)
    times_ns = np.asarray(times_ns, dtype=np.int64)
    rests = [i for i, e in enumerate(events) if e.rest]
    if not rests or (times_ns.size and events[rests[0]].t_ns > times_ns[0]):
        raise ParameterError('the timeline has no return to rest (stage start or reset) '
                             'before the first sample: it cannot be replayed exactly')
    events = events[rests[0]:]
    if any(b.t_ns < a.t_ns for a, b in zip(events, events[1:])) or np.any(np.diff(times_ns) < 0):
        raise ParameterError('the timeline goes back in time (a clock jump): replay each '
                             'part on its own')
    joints = as_joints(params)
    if not all(p.classical for p in joints):
        return _stepped(joints, events, times_ns)
    from piezo_ros.core.model import kernels  # numba: offline paths only

    n = len(joints)
    event_u = np.empty((len(events), n))
    for i, event in enumerate(events):
        event_u[i] = event.voltage  # one value for all joints, or one each
    m, b, k, d, alpha, beta, gamma, f_ext = (np.array([getattr(p, name) for p in joints])
                                             for name in PHYSICAL)
    out = [np.empty((times_ns.size, n)) for _ in range(4)]
    kernels.replay(np.array([e.t_ns for e in events], np.int64), event_u,
                   np.array([e.rest for e in events]), np.ascontiguousarray(times_ns),
                   m, b, k, k * d, f_ext, alpha * d, beta - gamma, beta + gamma, *out)
    return Replayed(times_ns, *out)


def _stepped(joints, events: list[Applied], times_ns: np.ndarray) -> Replayed:
    """The replay of the real stage's models: the stage itself, moved from instant to
    instant (its closed forms are exact for any step), so the two cannot differ."""
    stage = PiezoStage(joints)
    out = [np.empty((times_ns.size, stage.joints)) for _ in range(4)]
    t, e = int(events[0].t_ns), 0
    for i, stop in enumerate(times_ns.tolist()):
        while e < len(events) and events[e].t_ns < stop:
            stage.advance_by((events[e].t_ns - t) * 1e-9)
            t = int(events[e].t_ns)
            if events[e].rest:
                stage.reset()
            stage.apply(np.broadcast_to(events[e].voltage, (stage.joints,)))
            e += 1
        stage.advance_by((stop - t) * 1e-9)
        t = stop
        for row, value in zip(out, (stage.position, stage.rate, stage.hysteresis_output,
                                    stage.u)):
            row[i] = value
    return Replayed(times_ns, *out)
