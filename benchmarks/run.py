"""`make bench`: every benchmark, tables printed and written under runs/bench."""
from __future__ import annotations

from benchmarks import (bench_control, bench_identify, bench_lockstep, bench_model,
                        bench_nodes, bench_recorder, bench_startup)
from benchmarks.common import OUT


def main() -> None:
    bench_model.accuracy()
    bench_model.step_cost()
    bench_model.joints()
    bench_nodes.main()
    bench_recorder.main()
    bench_startup.main()
    bench_control.main()
    bench_identify.main()
    bench_lockstep.main()
    names = ('model_accuracy', 'step_cost', 'joints_model', 'node_timing', 'joints', 'latency',
             'flood', 'recorder', 'crash_window', 'startup', 'closed_loop', 'identification',
             'lockstep')
    (OUT / 'README.md').write_text('# Benchmark results\n\n' + '\n'.join(
        (OUT / f'{n}.md').read_text() for n in names))
    print(f'tables written to {OUT}/')


if __name__ == '__main__':
    main()
