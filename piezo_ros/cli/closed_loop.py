"""`python -m piezo_ros.cli.closed_loop --out DIR`: the closed-loop experiments, offline and,
with --through-nodes, through the stage's servo and piezo_controller as processes at 1 kHz;
a table of tracking errors and figures.

A user runs it to see what each compensator and loop gives before building their own: with
--twin on their identified stage (a `piezo_identify` file) against the paper's model, the
table `make demo` shows for the shared real stage; `make demo` and `make bench` run it too.
"""
from __future__ import annotations

import argparse
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from piezo_ros.cli.processes import (Terminated, cpu_seconds, raise_on_termination, start,
                                     stop)
from piezo_ros.core.analysis import figures
from piezo_ros.core.analysis.closed_loop import (MISMATCHED, MODES, REFERENCES, SPAN_M,
                                                 experiments, longest_silence_s,
                                                 markdown_table, twin_table)
from piezo_ros.core.analysis.metrics import rms_percent
from piezo_ros.core.model.params import PHYSICAL, ParameterError, StageParams
from piezo_ros.core.paramfile import compensator_joints

SECONDS = 4.0  # of the 1 kHz reference through the nodes; the first period is not counted


def compensator_arguments(compensator: StageParams) -> list[str]:
    """The ROS arguments that give a node this classical compensator."""
    return [p for name in PHYSICAL for p in ('-p', f'compensator_{name}:='
                                             f'{float(getattr(compensator, name))!r}')]


def through_nodes(host: str, frequency_hz: float, compensator: StageParams) -> dict:
    """The reference sent at 1 kHz on `position` (by a process of its own) to the stage in
    servo mode (host 'servo') or to piezo_controller driving the stage (host 'controller');
    tracking error from the stamped joint_states, the controller's CPU, the latency from a
    sample to the command answering it, and the longest with no stage sample, controller
    command or reference value."""
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from piezo_ros.core.cdr import decode_joint_state
    from piezo_ros.nodes.rclpy_compat import wants_info, with_info

    ref = REFERENCES[frequency_hz]
    comp = compensator_arguments(compensator)
    procs = [start('piezo_ros.nodes.stage', '-p', f'servo:={host == "servo"}',
                   *(comp if host == 'servo' else []))]
    if host == 'controller':
        procs.append(start('piezo_ros.nodes.controller', *comp))
    measured = procs[-1]  # the controller, or the stage in servo mode
    # the reference from a process of its own (see cli/reference.py), started with the
    # nodes so that every process has found every other before the counted window
    reference = subprocess.Popen([sys.executable, '-m', 'piezo_ros.cli.reference',
                                  repr(frequency_hz), repr(SECONDS)],
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    procs.append(reference)
    context = Context()
    rclpy.init(context=context)
    received: list[tuple[bytes, int]] = []  # joint_states, decoded afterwards
    commands: list[int] = []
    try:
        node = Node(f'closed_loop_{host}', context=context)
        # the lightest taker (raw messages, the EventsExecutor): it shares two cores with
        # the stage, the controller and the reference
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        wants_info(node.create_subscription(JointState, 'joint_states', with_info(
            lambda data, info: received.append((data, info['source_timestamp']))), 1000,
            raw=True))
        wants_info(node.create_subscription(Float64MultiArray, 'voltage_commands', with_info(
            lambda _data, info: commands.append(info['source_timestamp'])), 1000, raw=True))
        applied: list[bytes] = []  # what the stage applied: its start, then the commands
        node.create_subscription(JointState, 'applied_commands', applied.append, 1000,
                                 raw=True)
        # the loop closed and heard here: the stage's samples and what it applied, the
        # controller's commands (host 'controller'), and the reference's start acknowledged.
        # A publisher a peer has not matched yet loses what it sends: one run's controller
        # went unheard for 2.7 s, and its error counted 45 % RMS
        deadline = time.monotonic() + 30.0
        ready = False
        while not (ready and len(received) > 10 and len(applied) >= 3 and (
                host == 'servo' or len(commands) >= 3)):
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                raise RuntimeError(f'the {host} loop did not start')
            executor.spin_once(timeout_sec=0.01)
            if not ready and select.select([reference.stdout], [], [], 0.0)[0]:
                ready = reference.stdout.readline() == 'ready\n'
                if not ready:
                    raise RuntimeError(f'the reference for the {host} loop did not start')
        reference.stdin.write('go\n')
        reference.stdin.flush()
        line = reference.stdout.readline()
        if not line:
            raise RuntimeError(f'the reference for the {host} loop did not start')
        t0 = int(line)
        while node.get_clock().now().nanoseconds < t0:
            executor.spin_once(timeout_sec=0.01)
        cpu0 = cpu_seconds(measured.pid)
        while reference.poll() is None:
            executor.spin_once(timeout_sec=0.01)
        if reference.returncode != 0:
            raise RuntimeError(f'the reference for the {host} loop ended with '
                               f'{reference.returncode}')
        reference.stdout.readline()  # how many it sent
        reference_silent_s = int(reference.stdout.readline()) * 1e-9
        cpu = (cpu_seconds(measured.pid) - cpu0) / SECONDS
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        stop(*procs)
    states = [(stamp, arrays[0][0], source) for (stamp, _names, arrays), source in (
        (decode_joint_state(data), source) for data, source in received)]
    first = next(i for i, s in enumerate(states) if s[0] >= t0)
    t = (np.array([s[0] for s in states[first:]]) - t0) * 1e-9
    x = np.array([s[1] for s in states[first:]])
    keep = (t >= 1.0 / frequency_hz) & (t < SECONDS)  # while the reference was sent
    e = x[keep] - ref.sample(t[keep])[0]
    # the host's part: the longest with no sample from the stage, no command from the
    # controller or no value sent by the reference (a loop cannot act while the host keeps
    # one of its processes from running)
    heard = [t] + ([(np.array(commands, dtype=np.int64) - t0) * 1e-9]
                   if host == 'controller' else [])
    silent_ms = 1e3 * max(longest_silence_s(1.0 / frequency_hz, SECONDS, *heard),
                          reference_silent_s)
    out = {'rms': rms_percent(e, SPAN_M),
           'max': 100.0 * float(np.max(np.abs(e))) / SPAN_M, 'cpu': cpu,
           'silent_ms': silent_ms, 'time_s': t, 'x': x}
    if commands:
        sources, cmd = np.array([s[2] for s in states]), np.array(commands)
        i = np.searchsorted(sources, cmd) - 1  # the sample each command answers
        lat = (cmd[i >= 0] - sources[i[i >= 0]]) * 1e-6
        out['p50_ms'], out['p99_ms'] = np.percentile(lat, 50), np.percentile(lat, 99)
    return out


def nodes_table(offline, frequency: float) -> str:
    """The servo law through the nodes beside its offline twin."""
    lines = ['| host | compensator | RMS / max [%] | offline twin RMS [%] | ratio | '
             'longest silence [ms] |', '|---|---|---|---|---|---|']
    for host in ('servo', 'controller'):
        for name, comp in (('nominal', StageParams()), ('mismatched', MISMATCHED)):
            r = through_nodes(host, frequency, comp)
            twin = next(x for x in offline if (x.mode, x.frequency_hz, x.compensator) == (
                MODES[-1].label, frequency, name)).rms_percent()
            lines.append(f'| {host} over DDS, 1 kHz, wall time | {name} | {r["rms"]:.3g} / '
                         f'{r["max"]:.3g} | {twin:.3g} | {r["rms"] / twin:.2f} | '
                         f'{r["silent_ms"]:.0f} |')
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split(':', 1)[1].strip())
    parser.add_argument('--out', type=Path, required=True, help='directory to write into')
    parser.add_argument('--through-nodes', action='store_true',
                        help='also run the servo law through the nodes as processes (1 Hz)')
    parser.add_argument('--twin', nargs=2, type=Path, metavar=('IDENTIFIED', 'CLASSICAL'),
                        help='instead: track on the twin of a real stage (a piezo_identify '
                             'file) with its own and a classical (--model bouc_wen) '
                             'compensator; writes twin.md')
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.twin:
        try:
            (plant,), (classical,) = (compensator_joints(path, ['piezo']) for path in args.twin)
        except ParameterError as exc:
            print(f'closed_loop: {exc}', file=sys.stderr)
            return 2
        table = twin_table(plant, classical)
        (args.out / 'twin.md').write_text(table)
        print(table)
        print(f'wrote {args.out / "twin.md"}')
        return 0
    runs = experiments()
    table = markdown_table(runs)
    if args.through_nodes:
        raise_on_termination()
        try:
            table += '\nThe same law through the nodes, 1 Hz:\n\n' + nodes_table(runs, 1.0)
        except RuntimeError as exc:
            print(f'closed_loop: {exc}', file=sys.stderr)
            return 1
        except Terminated as exc:
            print(f'closed_loop: {exc}; its nodes were stopped', file=sys.stderr)
            return 128 + exc.signum
    (args.out / 'closed_loop.md').write_text(table)
    written = [figures.tracking_error_figure(runs, 1.0, 'mismatched',
                                             args.out / 'closed_loop_error_1Hz.png'),
               figures.tracking_figure(runs, 10.0, 'mismatched',
                                       args.out / 'closed_loop_tracking_10Hz.png')]
    print(table)
    print('wrote ' + ', '.join(map(str, written + [args.out / 'closed_loop.md'])))
    return 0


if __name__ == '__main__':
    sys.exit(main())
