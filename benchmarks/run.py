"""`make bench`: every benchmark, tables printed and written under runs/bench."""
from __future__ import annotations

import time

from benchmarks import (bench_control, bench_identify, bench_late_joiner, bench_lockstep,
                        bench_model, bench_nodes, bench_recorder, bench_startup)
from benchmarks.common import OUT


def main() -> None:
    started = time.monotonic()
    # each part's wall time is printed: the bench is to stay under 10 minutes
    for part in (bench_model.accuracy, bench_model.step_cost, bench_model.compile_cost,
                 bench_model.joints, bench_nodes.main, bench_recorder.main, bench_startup.main,
                 bench_late_joiner.main, bench_control.main,
                 bench_identify.main, bench_lockstep.main):
        begun = time.monotonic()
        part()
        print(f'[{part.__module__}.{part.__name__}: {time.monotonic() - begun:.0f} s]\n')
    names = ('model_accuracy', 'step_cost', 'kernels_compile', 'joints_model', 'node_timing',
             'joints', 'latency', 'flood', 'recorder', 'crash_window', 'startup', 'late_joiner',
             'closed_loop', 'identification_simulator', 'identification', 'identify_real',
             'lockstep')
    (OUT / 'README.md').write_text('# Benchmark results\n\n' + '\n'.join(
        (OUT / f'{n}.md').read_text() for n in names))
    print(f'tables written to {OUT}/ in {time.monotonic() - started:.0f} s')


if __name__ == '__main__':
    main()
