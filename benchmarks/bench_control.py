"""Closed-loop tracking: every mode offline, and the in-device servo and piezo_controller
through processes at 1 kHz on wall time, beside their offline twins; controller CPU and
feedback-to-command latency."""
from __future__ import annotations

import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from benchmarks.common import write_table
from benchmarks.procs import Probe, cpu_seconds, start, stop
from piezo_ros.core.analysis.closed_loop import MODES, REFERENCES, SPAN_M, experiments

SECONDS = 4.0


def through_nodes(host: str) -> dict:
    """1 Hz reference sent at 1 kHz by this process; the stage alone in servo mode, or the
    stage driven by piezo_controller. Tracking from the stamped joint_states."""
    ref = REFERENCES[1.0]
    procs = [start('piezo_ros.nodes.stage', '-p', f'servo:={host == "servo"}')]
    if host == 'controller':
        procs.append(start('piezo_ros.nodes.controller'))
    probe = Probe(f'control_probe_{host}', message_info=True)
    states: list[tuple[int, float, int]] = []
    commands: list[int] = []
    try:
        node = probe.node
        node.create_subscription(JointState, 'joint_states', lambda m, info: states.append((
            m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.position[0],
            info['source_timestamp'])), 1000)
        node.create_subscription(Float64MultiArray, 'voltage_commands',
                                 lambda _m, info: commands.append(info['source_timestamp']),
                                 1000)
        position = node.create_publisher(Float64, 'position', 10)
        probe.spin_until(lambda: len(states) > 10 and position.get_subscription_count() > 0,
                         30.0, f'the {host} loop')
        t0 = node.get_clock().now().nanoseconds
        cpu0 = cpu_seconds(procs[-1].pid)

        def send() -> None:
            t = (node.get_clock().now().nanoseconds - t0) * 1e-9
            position.publish(Float64(data=float(ref.sample(np.array([t]))[0][0])))

        node.create_timer(1e-3, send)
        first = len(states)
        probe.spin_for(SECONDS)
        cpu = (cpu_seconds(procs[-1].pid) - cpu0) / SECONDS
    finally:
        probe.close()
        for p in procs:
            stop(p)
    stamps = np.array([s[0] for s in states[first:]])
    x = np.array([s[1] for s in states[first:]])
    t = (stamps - t0) * 1e-9
    keep = t >= 1.0
    e = x[keep] - ref.sample(t[keep])[0]
    out = {'rms': 100.0 * np.sqrt(np.mean(e ** 2)) / SPAN_M,
           'max': 100.0 * np.max(np.abs(e)) / SPAN_M, 'cpu': cpu}
    if commands:
        sources = np.array([s[2] for s in states])
        cmd = np.array(commands)
        i = np.searchsorted(sources, cmd) - 1  # the sample each command answers
        lat = (cmd[i >= 0] - sources[i[i >= 0]]) * 1e-6
        out['p50'], out['p99'] = np.percentile(lat, 50), np.percentile(lat, 99)
    return out


def main() -> None:
    runs = experiments()
    rows = []
    for mode in MODES:
        row = [mode, 'offline']
        for f in REFERENCES:
            for c in ('nominal', 'mismatched'):
                r = next(x for x in runs
                         if (x.mode, x.frequency_hz, x.compensator) == (mode, f, c))
                row.append(f'{r.rms_percent():.3g} / {r.max_percent():.3g}')
        rows.append(row + ['', '', ''])
    twin = next(x for x in runs if (x.mode, x.frequency_hz, x.compensator) == (
        MODES[-1], 1.0, 'nominal')).rms_percent()
    for host in ('servo', 'controller'):
        r = through_nodes(host)
        rows.append([MODES[-1], f'{host} over DDS, 1 kHz, wall time',
                     f'{r["rms"]:.3g} / {r["max"]:.3g} ({r["rms"] / twin:.2f}x the twin)',
                     '', '', '', f'{r["cpu"]:.2f}',
                     f'{r.get("p50", float("nan")):.3f}', f'{r.get("p99", float("nan")):.3f}'])
        time.sleep(1.0)  # the processes gone before the next
    write_table('closed_loop', 'Closed-loop tracking of a 0 -> 60 µm triangle, RMS / max '
                'error in % of the range',
                ['mode', 'host', '1 Hz nominal', '1 Hz mismatched', '10 Hz nominal',
                 '10 Hz mismatched', 'CPU of the last process [cores]',
                 'feedback to command p50 [ms]', 'p99 [ms]'], rows,
                'Offline: the core\'s stage at 1 kHz. Through the nodes: the reference sent at '
                '1 kHz by the benchmark process, the error from the stamped joint_states after '
                'the first second; latency from the source timestamp of a joint_states sample '
                'to that of the voltage_commands answering it. Targets: nominal feedforward '
                '<= 0.01 %; mismatched feedforward + PID <= 0.5 % (1 Hz), <= 2 % (10 Hz); the '
                'controller over DDS within 2x its offline twin at 1 Hz.')


if __name__ == '__main__':
    main()
