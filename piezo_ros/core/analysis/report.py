"""Figures and a results table for recorded experiments."""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from piezo_ros.core.analysis import figures
from piezo_ros.core.analysis.metrics import LoopMetrics, loop_metrics
from piezo_ros.core.analysis.experiment import Experiment

# (column title, LoopMetrics field, scale to the table's unit, unit)
QUANTITIES = (
    ('peak displacement', 'peak_displacement_m', 1e6, 'µm'),
    ('settled displacement at 0 V after cycle 1', 'residual_displacement_m', 1e6, 'µm'),
    ('loop width at mid voltage', 'loop_width_m', 1e6, 'µm'),
    ('peak lag', 'peak_lag_s', 1e3, 'ms'),
)


@dataclass(frozen=True)
class Row:
    """Metrics of one experiment: as recorded through the nodes and as simulated offline."""

    name: str
    amplitude_v: float
    node: LoopMetrics
    offline: LoopMetrics


def analyse(experiment: Experiment) -> Row:
    """Metrics of the recording and of its offline twin."""
    w = experiment.waveform
    return Row(experiment.name, w.amplitude, loop_metrics(experiment.recorded, w),
               loop_metrics(experiment.offline, w))


def write_report(experiments: list[Experiment], out: Path) -> tuple[list[Row], list[Path]]:
    """Write per-experiment figures, a loops overlay, results.md and results.csv into out."""
    out.mkdir(parents=True, exist_ok=True)
    rows, written = [], []
    for e in experiments:
        offline = e.offline
        written += [figures.time_figure(e.name, e.recorded, offline, out / f'{e.name}_time.png'),
                    figures.loop_figure(e.name, e.recorded, offline, out / f'{e.name}_loop.png'),
                    figures.cycle_figure(e.name, e.recorded, e.waveform.period_s,
                                         out / f'{e.name}_cycle.png')]
        rows.append(analyse(e))
    if len(experiments) > 1:
        written.append(figures.loops_overlay({e.name: e.recorded for e in experiments},
                                             out / 'loops.png'))
    (out / 'results.md').write_text(markdown_table(rows))
    with open(out / 'results.csv', 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(['experiment', 'amplitude_V'] + [
            f'{field}_{kind}' for _, field, _, _ in QUANTITIES
            for kind in ('node', 'replay', 'difference')])
        for r in rows:
            w.writerow([r.name, r.amplitude_v] + [
                v for _, field, _, _ in QUANTITIES for v in _triple(r, field)])
    return rows, written + [out / 'results.md', out / 'results.csv']


def _triple(row: Row, field: str) -> tuple[float, float, float]:
    node, offline = getattr(row.node, field), getattr(row.offline, field)
    return node, offline, node - offline


def markdown_table(rows: list[Row]) -> str:
    """One row per experiment: each quantity through the nodes / offline / difference."""
    head = ['experiment', 'amplitude [V]'] + [
        f'{title} [{unit}] node / replay / diff' for title, _, _, unit in QUANTITIES]
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for r in rows:
        cells = [r.name, f'{r.amplitude_v:g}']
        for _, field, scale, _ in QUANTITIES:
            node, offline, diff = (v * scale for v in _triple(r, field))
            cells.append(f'{node:.3f} / {offline:.3f} / {diff:+.3f}')
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'
