"""One experiment's data: the recorded trace, the waveform that drove it, its exact replay."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from piezo_ros.core import names
from piezo_ros.core.analysis.metrics import Trace
from piezo_ros.core.bag import BagError, JointStates, read_joint_states
from piezo_ros.core.bag.reader import metadata_records
from piezo_ros.core.model.params import ParameterError, StageParams, joint_params
from piezo_ros.core.model.replay import replay
from piezo_ros.core.model.runner import Applied, applied_timeline
from piezo_ros.core.signals.waveforms import Waveform

TAIL_S = 0.2  # time recorded after the last cycle, for the stage to settle


@dataclass(frozen=True)
class Experiment:
    """A recorded run of one joint, what it was run with, and its input timeline.

    Attributes:
        name: Bag name (with the joint's where the stage had several).
        recorded: x and the applied voltage from each joint_states message, time from the
            waveform's first sample; settled from z recomputed on the applied path.
        offline: The exact replay of `applied_commands` at the same stamps.
    """

    name: str
    recorded: Trace
    offline: Trace
    waveform: Waveform
    params: StageParams
    rate_hz: float


def settled(p: StageParams, u: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Where the stage comes to rest under each held voltage: d u - z + f_ext / k [m]."""
    return p.d * u - z + p.f_ext / p.k


def provenance(bag: str | Path) -> dict[str, dict]:
    """Parameters of the recorded nodes, from the bag's 'parameters:<node>' metadata records.

    Raises:
        BagError: If a file cannot be read (a killed recording: recover it first).
    """
    out: dict[str, dict] = {}
    first = None  # the first file that has them holds them all
    for index, name, values in metadata_records(bag):
        if first is not None and index > first:
            break
        if name.startswith('parameters:'):
            first = index
            out[name.split(':', 1)[1]] = {k: json.loads(v) for k, v in values.items()}
    return out


def timeline(applied: JointStates) -> list[Applied]:
    """The stage's input timeline from its applied_commands (position marks a rest)."""
    return applied_timeline(applied.stamps_ns, applied.effort, applied.position)


def load_experiments(bag: str | Path) -> list[Experiment]:
    """Read a bag made by piezo_experiment (or any bag with the stage's joint_states,
    applied_commands and the provenance of piezo_stage and piezo_waveform): one
    Experiment per joint.

    Raises:
        BagError: If a topic or the provenance is missing, or the timeline cannot be replayed.
    """
    bag = Path(bag)
    nodes = provenance(bag)
    missing = {names.STAGE_NODE, names.WAVEFORM_NODE} - set(nodes)
    if missing:
        raise BagError(f'{bag} has no parameters of {", ".join(sorted(missing))}')
    waveform = Waveform.from_parameters(nodes[names.WAVEFORM_NODE])
    stage = nodes[names.STAGE_NODE]
    states = read_joint_states(bag, names.JOINT_STATES)
    applied = read_joint_states(bag, names.APPLIED_COMMANDS)
    lost = {t.topic: t.lost for t in (states, applied) if t.lost}
    if lost:  # the replay needs every command, and the numbers every sample
        raise BagError(f'{bag}: the recorder counted messages sent and never received: '
                       f'{lost}; record the experiment again (on a less loaded host)')
    events = timeline(applied)
    try:
        params = joint_params(stage, list(states.names))
        twin = replay(params, events, states.stamps_ns)
    except ParameterError as exc:
        raise BagError(f'{bag}: {exc}') from exc
    moves = [e.t_ns for e in events if not e.rest]
    if not moves:
        raise BagError(f'{bag}: the stage applied no command')
    keep = states.stamps_ns >= moves[0]
    t = (states.stamps_ns[keep] - moves[0]) * 1e-9
    out = []
    for j, joint in enumerate(states.names):
        p, z = params[j], twin.hysteresis[keep, j]
        u = states.effort[keep, j]
        name = bag.name if len(states.names) == 1 else f'{bag.name}_{joint}'
        out.append(Experiment(
            name, Trace(t, u, states.position[keep, j], settled(p, u, z)),
            Trace(t, twin.voltage[keep, j], twin.displacement[keep, j],
                  settled(p, twin.voltage[keep, j], z)),
            waveform, p, float(stage['rate_hz'])))
    return out


def load_experiment(bag: str | Path) -> Experiment:
    """The first joint's Experiment of a bag (see load_experiments)."""
    return load_experiments(bag)[0]
