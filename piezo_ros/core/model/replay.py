"""Exact replay of a recorded input timeline: the model's state at any instants."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from piezo_ros.core.model.params import ParameterError
from piezo_ros.core.model.runner import Applied
from piezo_ros.core.model.stage import Joints, PiezoStage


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
    instants, whatever the steps.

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
    stage = PiezoStage(params)
    n = stage.joints
    out = {k: np.empty((times_ns.size, n)) for k in ('x', 'v', 'z', 'u')}
    t, e = events[0].t_ns, 0
    for i, sample in enumerate(times_ns.tolist()):
        # what is stamped at a sample's instant acts after it, as in StageRunner
        while e < len(events) and events[e].t_ns < sample:
            stage.advance_by((events[e].t_ns - t) * 1e-9)
            t = events[e].t_ns
            if events[e].rest:
                stage.reset()
            stage.apply(events[e].voltage)
            e += 1
        stage.advance_by((sample - t) * 1e-9)
        t = sample
        for k in out:
            out[k][i] = getattr(stage, k)
    return Replayed(times_ns, out['x'], out['v'], out['z'], out['u'])
