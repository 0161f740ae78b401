"""One experiment's data: the recorded trace, the waveform that drove it, its offline twin."""
from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from piezo_ros.core.analysis.metrics import Trace
from piezo_ros.core.bag import BagError, TopicData, bag_files, read_topic
from piezo_ros.core.model.stage import simulate
from piezo_ros.core.model.params import StageParams
from piezo_ros.core.signals.waveforms import Waveform

TAIL_S = 0.2  # simulated time after the last cycle, as the experiment records


@dataclass(frozen=True)
class Experiment:
    """A recorded run and what it was run with."""

    name: str
    recorded: Trace
    waveform: Waveform
    params: StageParams
    rate_hz: float

    def offline(self) -> Trace:
        """The core's offline simulation of the same waveform at the stage's rate, from rest."""
        dt = 1.0 / self.rate_hz
        n = int(round((self.waveform.duration_s + TAIL_S) / dt)) + 1
        t = np.arange(n) * dt
        res = simulate(self.waveform.sample(t), dt, self.params)
        return Trace(t, res.voltage, res.displacement, settled(self.params, res.voltage,
                                                               res.hysteresis))


def settled(p: StageParams, u: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Where the stage comes to rest under each held voltage: d u - z + f_ext / k [m]."""
    return p.d * u - z + p.f_ext / p.k


def _nearest(data: TopicData, times_ns: np.ndarray) -> np.ndarray:
    """Values of data at its samples nearest in time to times_ns."""
    i = np.clip(np.searchsorted(data.times_ns, times_ns), 1, data.times_ns.size - 1)
    i -= (times_ns - data.times_ns[i - 1]) < (data.times_ns[i] - times_ns)
    return data.values[i]


def provenance(bag: str | Path) -> dict[str, dict]:
    """Parameters of the recorded nodes, from the bag's 'parameters:<node>' metadata records."""
    out: dict[str, dict] = {}
    for path in bag_files(bag):
        with open(path, 'rb') as stream:
            for record in make_reader(stream).iter_metadata():
                if record.name.startswith('parameters:'):
                    out[record.name.split(':', 1)[1]] = {
                        k: json.loads(v) for k, v in record.metadata.items()}
        if out:
            break
    return out


def load_experiment(bag: str | Path) -> Experiment:
    """Read a bag made by piezo_experiment (or any bag with the stage's topics and provenance).

    Raises:
        BagError: If a topic or the provenance of piezo_stage and piezo_waveform is missing.
    """
    bag = Path(bag)
    nodes = provenance(bag)
    missing = {'piezo_stage', 'piezo_waveform'} - set(nodes)
    if missing:
        raise BagError(f'{bag} has no parameters of {", ".join(sorted(missing))}')
    wave_fields = {f.name for f in fields(Waveform)}
    waveform = Waveform(**{k: (tuple(v) if k == 'levels' else v)
                           for k, v in nodes['piezo_waveform'].items() if k in wave_fields})
    stage = nodes['piezo_stage']
    params = StageParams(**{f.name: stage[f.name] for f in fields(StageParams)})
    t0 = read_topic(bag, 'voltage').times_ns[0]
    x = read_topic(bag, 'displacement')
    # each tick publishes displacement, hysteresis, applied_voltage: pair by receive time
    u = _nearest(read_topic(bag, 'applied_voltage'), x.times_ns)
    z = _nearest(read_topic(bag, 'hysteresis'), x.times_ns)
    keep = x.times_ns >= t0
    recorded = Trace((x.times_ns[keep] - t0) * 1e-9, u[keep], x.values[keep],
                     settled(params, u, z)[keep])
    return Experiment(bag.name, recorded, waveform, params, float(stage['rate_hz']))
