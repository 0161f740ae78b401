"""Stage timing across processes over DDS: rate, period jitter, model time, latency."""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from benchmarks.common import write_table
from benchmarks.procs import Probe, cpu_seconds, start, stop

WINDOW_S = 10.0


def stage_timing(rate_hz: float, executor: str) -> list:
    proc = start('piezo_ros.nodes.stage', '-p', f'rate_hz:={rate_hz}', '-p',
                 f'executor:={executor}')
    probe = Probe('timing_probe')
    arrivals: list[int] = []
    diag: list[dict] = []
    try:
        probe.node.create_subscription(Float64, 'displacement', lambda _m: arrivals.append(
            time.monotonic_ns()), 1000)
        probe.node.create_subscription(DiagnosticArray, 'diagnostics', lambda m: diag.append(
            {kv.key: kv.value for kv in m.status[0].values} | {
                'stamp': m.header.stamp.sec + m.header.stamp.nanosec * 1e-9}), 10)
        probe.spin_until(lambda: len(arrivals) > 10 and len(diag) > 1, 30.0, 'the stage')
        first = dict(diag[-1])
        t_start = time.monotonic_ns()
        cpu0 = cpu_seconds(proc.pid)
        probe.spin_for(WINDOW_S)
        t_end = time.monotonic_ns()
        cpu = (cpu_seconds(proc.pid) - cpu0) / WINDOW_S
        n = len(diag)
        probe.spin_until(lambda: len(diag) > n, 5.0, 'a diagnostics message')
        last = diag[-1]
    finally:
        probe.close()
        stop(proc)
    inside = np.asarray([t for t in arrivals if t_start <= t < t_end])
    periods = np.diff(inside) * 1e-6
    clock_s = last['stamp'] - first['stamp']
    drift_ms = (float(last['model_time_s']) - float(first['model_time_s']) - clock_s) * 1e3
    late = int(last['late_ticks']) - int(first['late_ticks'])
    return [f'{rate_hz:g}', executor, inside.size, f'{inside.size / (WINDOW_S * rate_hz):.4f}',
            f'{np.percentile(periods, 50):.3f}', f'{np.percentile(periods, 99):.3f}',
            f'{periods.max():.2f}', late, f'{clock_s:.2f}', f'{drift_ms:+.3f}', f'{cpu:.2f}']


def latency(n: int = 200) -> list:
    proc = start('piezo_ros.nodes.stage', '-p', 'rate_hz:=1000.0')
    probe = Probe('latency_probe')
    state = {'x': 0.0, 't': 0}
    try:
        def on_x(msg: Float64) -> None:
            state['x'], state['t'] = msg.data, time.monotonic_ns()
        probe.node.create_subscription(Float64, 'displacement', on_x, 10)
        pub = probe.node.create_publisher(Float64, 'voltage', 10)
        reset = probe.node.create_client(Trigger, 'reset')
        probe.spin_until(lambda: reset.service_is_ready() and pub.get_subscription_count(),
                         30.0, 'the stage')
        samples = []
        for _ in range(n):
            future = reset.call_async(Trigger.Request())
            probe.spin_until(future.done, 5.0, 'reset')
            probe.spin_until(lambda: state['x'] == 0.0, 5.0, 'rest')
            t0 = time.monotonic_ns()
            pub.publish(Float64(data=50.0))
            probe.spin_until(lambda: state['x'] > 0.0, 5.0, 'a response')
            samples.append((state['t'] - t0) * 1e-6)
            pub.publish(Float64(data=0.0))
    finally:
        probe.close()
        stop(proc)
    s = np.asarray(samples)
    return [n, f'{np.percentile(s, 50):.3f}', f'{np.percentile(s, 99):.3f}', f'{s.max():.2f}']


def main() -> None:
    rows = [stage_timing(rate, ex) for rate in (1000.0, 2000.0, 5000.0)
            for ex in ('events', 'single')]
    write_table('node_timing', f'Stage timing over DDS, {WINDOW_S:g} s per row',
                ['rate [Hz]', 'executor', 'messages', 'fraction of ticks', 'period p50 [ms]',
                 'period p99 [ms]', 'period max [ms]', 'late ticks (caught up)',
                 'clock span [s]', 'model time - clock [ms]', 'stage CPU [cores]'], rows,
                'Messages and periods: displacement arrivals in another process within the '
                'window. Model time - clock: model time advanced minus clock time passed '
                'between two diagnostics messages about 10 s apart (within one period '
                'when physical time keeps up). Targets at 1 kHz: >= 0.999 of ticks, '
                'p99 <= 1.3 ms.')
    write_table('latency', 'Voltage command to first displacement reflecting it (1 kHz)',
                ['probes', 'p50 [ms]', 'p99 [ms]', 'max [ms]'], [latency()],
                'The stage applies a command at the next step boundary and the displacement '
                'moves one step later (zero-order hold): 1-2 periods by design. '
                'Target p99 <= 2 ms.')


if __name__ == '__main__':
    main()
