"""Closed-loop tracking: every mode offline, and the in-device servo and piezo_controller
through processes at 1 kHz on wall time, beside their offline twins; controller CPU and
feedback-to-command latency."""
from __future__ import annotations

from benchmarks.common import write_table
from piezo_ros.cli.closed_loop import through_nodes
from piezo_ros.core.analysis.closed_loop import MISMATCHED, MODES, REFERENCES, experiments
from piezo_ros.core.model.params import StageParams


def main() -> None:
    runs = experiments()
    rows = []
    for mode in MODES:
        row = [mode.label, 'offline']
        for f in REFERENCES:
            for c in ('nominal', 'mismatched'):
                r = next(x for x in runs
                         if (x.mode, x.frequency_hz, x.compensator) == (mode.label, f, c))
                row.append(f'{r.rms_percent():.3g} / {r.max_percent():.3g}')
        rows.append(row + ['', '', '', ''])
    for host in ('servo', 'controller'):
        cells, extra = [], []
        for f in REFERENCES:
            for name, comp in (('nominal', StageParams()), ('mismatched', MISMATCHED)):
                twin = next(x for x in runs if (x.mode, x.frequency_hz, x.compensator) == (
                    MODES[-1].label, f, name)).rms_percent()
                r = through_nodes(host, f, comp)
                cells.append(f'{r["rms"]:.3g} / {r["max"]:.3g} ({r["rms"] / twin:.2f}x the '
                             'twin)')
                extra.append((f'{r["cpu"]:.2f}', f'{r.get("p50_ms", float("nan")):.3f}',
                              f'{r.get("p99_ms", float("nan")):.3f}', f'{r["silent_ms"]:.0f}'))
        rows.append([MODES[-1].label, f'{host} over DDS, 1 kHz, wall time', *cells,
                     *(' / '.join(column) for column in zip(*extra))])
    write_table('closed_loop', 'Closed-loop tracking of a 0 -> 60 µm triangle, RMS / max '
                'error in % of the range',
                ['mode', 'host', '1 Hz nominal', '1 Hz mismatched', '10 Hz nominal',
                 '10 Hz mismatched', 'CPU of the last process [cores]',
                 'feedback to command p50 [ms]', 'p99 [ms]', 'longest silence [ms]'],
                rows,
                'Offline: the core\'s stage at 1 kHz. Through the nodes: each compensator at '
                'each frequency, a run of its own (the last four columns: one value per run, '
                'in the order of the columns before); the reference sent at '
                '1 kHz by a process of its own (piezo_ros.cli.reference), the error from the '
                'stamped joint_states from the first period to the last reference sent; the '
                'feedback taken raw on an EventsExecutor; latency from the source timestamp of '
                'a joint_states sample '
                'to that of the voltage_commands answering it; longest silence: the longest '
                'with no stage sample or controller command received, or no reference sent '
                '(the host kept a process from running: the loop cannot act then). '
                'Targets: nominal feedforward <= 0.01 %; mismatched feedforward + PID '
                '<= 0.5 % (1 Hz), <= 2 % (10 Hz); the controller over DDS within 2x its '
                'offline twin at 1 Hz.')


if __name__ == '__main__':
    main()
