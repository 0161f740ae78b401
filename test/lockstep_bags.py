"""Experiment bags made in lockstep: what piezo_experiment records (stage, waveform and
recorder, the rest before the drive, the settling after it, the nodes' parameters), made in
the test's process under simulated time, so that no load on the machine changes a sample.
The tests that analyse a bag use these; piezo_experiment itself is tested as processes."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from piezo_ros.cli.experiment import TOPICS
from piezo_ros.core import names
from piezo_ros.core.analysis.experiment import TAIL_S

REST_S = 0.05  # recorded at rest before the waveform starts


def record(out: Path, stage: dict[str, Any], waveform: dict[str, Any],
           rate_hz: float = 1000.0, stage_file: Path | None = None) -> Path:
    """Record the waveform driving the stage into the bag directory `out` (created).

    stage: the stage's parameters; stage_file: a --params-file it starts from instead (as
    `piezo_stage --ros-args --params-file` reads it)."""
    from rclpy.parameter import Parameter

    from piezo_ros.nodes.stage import PiezoStageNode
    from piezo_ros.testing.sim import Sim

    out.parent.mkdir(parents=True, exist_ok=True)
    sim = Sim(out.parent)
    try:
        if stage_file is None:
            sim.stage(rate_hz=rate_hz, **stage)
        else:
            sim.add(PiezoStageNode(cli_args=['--ros-args', '--params-file', str(stage_file)],
                                   parameter_overrides=[Parameter('use_sim_time', value=True),
                                                        Parameter('rate_hz', value=rate_hz)]))
        recorder = sim.recorder(list(TOPICS), name=out.name)
        sim.advance(REST_S)
        wave = sim.waveform(**{'rate_hz': rate_hz, **waveform})
        duration_s = wave.waveform.duration_s
        sim.run_until(lambda: wave.done, duration_s + 1.0, 'the waveform to finish')
        sim.advance(round(TAIL_S * rate_hz) / rate_hz)
        sim.run_until(lambda: recorder.provenance == {names.STAGE_NODE, names.WAVEFORM_NODE},
                      1.0, 'the parameters of the stage and the waveform in the bag')
        sim.close_recorders()
        assert recorder.exit_status == 0 and not any(recorder.lost.values()), recorder.lost
    finally:
        sim.close()
    return out
