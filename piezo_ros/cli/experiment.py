"""`piezo_experiment`: one triangle experiment through the real nodes, as separate processes."""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from piezo_ros.cli.processes import Terminated, child_env, raise_on_termination, stop
from piezo_ros.core import names
from piezo_ros.core.analysis.experiment import TAIL_S
from piezo_ros.core.model.params import (VOLTAGE_MAX_V, VOLTAGE_MIN_V, ParameterError,
                                         validate_rate)
from piezo_ros.core.paramfile import node_parameters
from piezo_ros.core.signals.waveforms import Waveform
from piezo_ros.nodes.services import call_again_until
from piezo_ros.nodes.waveform import DONE_QOS

TOPICS = (names.VOLTAGE, names.JOINT_STATES, names.APPLIED_COMMANDS, names.WAVEFORM_DONE)
# the stage's topics, which the bag must hold from before the waveform starts
STAGE_TOPICS = (names.JOINT_STATES, names.APPLIED_COMMANDS)


class ExperimentError(RuntimeError):
    """The experiment could not be run; the message says which step failed."""


class ExperimentRun:
    """Starts recorder, stage and waveform, plays the waveform, closes the bag."""

    def __init__(self, out: Path, amplitude: float, frequency_hz: float, cycles: int,
                 rate_hz: float, log_dir: Path, stage_params: tuple[str, ...] = (),
                 waveform_file: Path | None = None, duration_s: float = 0.0) -> None:
        if out.exists():
            raise ExperimentError(f'{out} exists already, not overwriting')
        self.out, self.log_dir = out, log_dir
        # a file's parameters yield to -p overrides: pass the triangle's only without one
        shape = (['--params-file', str(waveform_file)] if waveform_file else
                 ['-p', 'shape:=triangle', '-p', f'amplitude:={float(amplitude)}',
                  '-p', f'frequency_hz:={float(frequency_hz)}', '-p', f'cycles:={cycles}'])
        self.nodes = {
            'recorder': ['piezo_ros.nodes.recorder', '-p', f'output:={out}',
                         '-p', f'topics:=[{",".join(TOPICS)}]'],
            'stage': ['piezo_ros.nodes.stage', '-p', f'rate_hz:={rate_hz}', *stage_params],
            'waveform': ['piezo_ros.nodes.waveform', *shape,
                         '-p', f'rate_hz:={rate_hz}', '-p', 'autostart:=false',
                         '-p', 'exit_when_done:=true'],
        }
        self.procs: dict[str, subprocess.Popen] = {}
        self.timeout_s = 30.0 + (duration_s or cycles / frequency_hz)
        self.recorded_timeout_s = 30.0

    def run(self) -> Path:
        """Run it and return the bag directory."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        context = Context()
        rclpy.init(context=context)
        try:
            node = Node('piezo_experiment', context=context)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            self._executor = executor
            return self._run(node)
        finally:
            self._stop_all()
            rclpy.try_shutdown(context=context)

    def _run(self, node: Node) -> Path:
        for name, (module, *params) in self.nodes.items():
            with open(self.log_dir / f'{self.out.name}_{name}.log', 'w') as log:
                self.procs[name] = subprocess.Popen(  # the child keeps its own copy of the file
                    [sys.executable, '-m', module, '--ros-args', *params],
                    stdout=log, stderr=subprocess.STDOUT, env=child_env())
        start = node.create_client(Trigger, names.service_of(names.WAVEFORM_NODE, names.START))
        stop = node.create_client(Trigger, names.service_of(names.RECORDER_NODE, names.STOP))
        done: list[bool] = []
        node.create_subscription(Bool, names.WAVEFORM_DONE, lambda m: done.append(m.data),
                                 DONE_QOS)
        playing: list[bool] = []
        voltage = node.create_subscription(Float64, names.VOLTAGE,
                                           lambda _m: playing.append(True), 10)

        recorded: set[str] = set()  # topics the recorder has received a message on
        recorder: dict[str, str] = {}  # its last diagnostics
        stage: list[dict[str, str]] = []  # the stage's, in order

        def on_diagnostics(msg: DiagnosticArray) -> None:
            for status in msg.status:
                values = {v.key: v.value for v in status.values}
                if status.name == f'/{names.RECORDER_NODE}':
                    recorder.update(values)
                    recorded.update(k.removesuffix(names.RECEIVED_SUFFIX)
                                    for k, v in values.items()
                                    if k.endswith(names.RECEIVED_SUFFIX) and v != '0')
                elif status.name == f'/{names.STAGE_NODE}':
                    stage.append(values)

        node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diagnostics, 10)

        def recorder_ready() -> bool:
            infos = (node.get_subscriptions_info_by_topic(node.resolve_topic_name(t))
                     for t in TOPICS)
            return all(any(i.node_name == names.RECORDER_NODE for i in info) for info in infos)

        # a subscription in the graph is not yet matched by the stage's publishers: wait
        # until the recorder has heard the stage, so the bag begins before the waveform does
        stage_topics = {node.resolve_topic_name(t) for t in STAGE_TOPICS}
        self._wait(lambda: start.service_is_ready() and stop.service_is_ready()
                   and recorder_ready() and stage_topics <= recorded
                   and voltage.get_publisher_count() > 0,
                   'the nodes to start and the recorder to hear the stage')
        self._call(start, 'start the waveform', took_effect=lambda: bool(playing))
        self._wait(lambda: done and done[-1], 'the waveform to finish', self.timeout_s)
        tail_end = time.monotonic() + TAIL_S  # record the stage settling after the last cycle
        self._wait(lambda: time.monotonic() >= tail_end, 'the tail')
        self._wait_recorded(stage, recorder, node)
        self._call(stop, 'close the bag', took_effect=lambda: self.procs['recorder'].poll() == 0,
                   may_end=('waveform', 'recorder'))
        for name in ('recorder', 'waveform'):
            if self.procs[name].wait(timeout=20) != 0:
                raise ExperimentError(f'{name} exited with {self.procs[name].returncode}; '
                                      f'see {self.log_dir}')
        return self.out

    def _wait_recorded(self, stage: list[dict[str, str]], recorder: dict[str, str],
                       node: Node) -> None:
        """Until the recorder has taken every sample and applied command the stage had
        published at the end, by their sequence numbers. On a loaded host the recorder can
        be seconds behind, with the rest still held by the stage's DDS writers: closing the
        bag then would lose them (a bag once kept 1001 of about 2400 applied commands)."""
        seen = len(stage)
        self._wait(lambda: len(stage) > seen, 'the stage\'s diagnostics after the tail')
        want = {node.resolve_topic_name(names.JOINT_STATES): int(stage[-1][names.SAMPLES]),
                node.resolve_topic_name(names.APPLIED_COMMANDS):
                    int(stage[-1][names.APPLIED_PUBLISHED])}

        def behind() -> dict[str, str]:
            return {t: f'{recorder.get(names.last_sequence_key(t), "none")} of {n}'
                    for t, n in want.items()
                    if int(recorder.get(names.last_sequence_key(t), 0)) < n}
        try:
            self._wait(lambda: not behind(), 'the recorder to take what the stage published',
                       self.recorded_timeout_s)
        except ExperimentError:
            raise ExperimentError(f'the recorder did not get all the stage published within '
                                  f'{self.recorded_timeout_s:g} s (the last sequence number '
                                  f'taken of the stage\'s): {behind()}; see {self.log_dir}'
                                  ) from None

    def _wait(self, condition: Callable[[], bool], what: str, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise ExperimentError(f'timed out after {timeout_s:g} s waiting for {what}')
            self._spin(what)

    def _spin(self, what: str, may_end: tuple[str, ...] = ('waveform',)) -> None:
        """Spin once; raise if a node process other than those in may_end (with 0) ended."""
        for name, proc in self.procs.items():
            if proc.poll() is not None and not (name in may_end and proc.returncode == 0):
                raise ExperimentError(f'{name} exited ({proc.returncode}) while waiting '
                                      f'for {what}{self._last_words(name)}; see '
                                      f'{self.log_dir}')
        self._executor.spin_once(timeout_sec=0.01)

    def _last_words(self, name: str) -> str:
        """': ' and the last line a node process wrote to its log (its reason, when it
        refused to start), without rclpy's level, stamp and name; '' if it wrote none."""
        try:
            lines = (self.log_dir / f'{self.out.name}_{name}.log').read_text().splitlines()
        except OSError:
            return ''
        last = next((line for line in reversed(lines) if line.strip()), '')
        return ': ' + re.sub(r'^\[\w+\] \[[\d.]+\] \[[^]]*\]: ', '', last) if last else ''

    def _call(self, client, what: str, took_effect: Callable[[], bool],
              may_end: tuple[str, ...] = ('waveform',)) -> None:
        """Call a Trigger service of a node process (asked again while unanswered)."""
        try:
            response = call_again_until(client, Trigger.Request(),
                                        lambda: self._spin(what, may_end), took_effect)
        except TimeoutError:
            raise ExperimentError(f'timed out after 30 s waiting for the node to {what}') from None
        if response is not None and not response.success:
            raise ExperimentError(f'could not {what}: {response.message}')

    def _stop_all(self) -> None:
        stop(*self.procs.values(), timeout_s=10.0)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split(':', 1)[1].strip())
    parser.add_argument('--amplitude', type=float, default=80.0, help='triangle peak [V]')
    parser.add_argument('--frequency-hz', type=float, default=1.0)
    parser.add_argument('--cycles', type=int, default=5)
    parser.add_argument('--rate-hz', type=float, default=1000.0, help='stage and waveform rate')
    parser.add_argument('--out', type=Path, required=True, help='bag directory to create')
    parser.add_argument('--log-dir', type=Path, help='node logs (default: OUT/../logs)')
    parser.add_argument('--joint-names', nargs='+', metavar='NAME',
                        help='joints of the stage, all driven by the same voltage')
    parser.add_argument('--alpha', nargs='+', type=float, help='alpha of each joint')
    parser.add_argument('--params-file', type=Path,
                        help="the stage's parameters (a piezo_stage --params-file, such as "
                             "piezo_identify writes)")
    parser.add_argument('--waveform-params', type=Path,
                        help='a piezo_waveform --params-file instead of the triangle '
                             '(config/identify_steps.yaml, say)')
    args = parser.parse_args(argv)
    try:  # the nodes would refuse these too, but only after the processes started
        wave = (_waveform_file(args.waveform_params) if args.waveform_params else
                Waveform(amplitude=args.amplitude, frequency_hz=args.frequency_hz,
                         cycles=args.cycles))
        validate_rate(args.rate_hz)
        if wave.cycles < 1:
            raise ParameterError(f'cycles must be >= 1, got {wave.cycles}')
        if args.params_file and not args.params_file.is_file():
            raise ParameterError(f'--params-file {args.params_file}: no such file')
        _check_within_limits(wave, args.params_file)
    except ParameterError as exc:
        parser.error(str(exc))  # one line, exit status 2
    stage: list[str] = ['--params-file', str(args.params_file)] if args.params_file else []
    if args.joint_names:  # quoted, so that y or no stay strings (ROS parameters are YAML)
        stage += ['-p', 'joint_names:=[' + ', '.join(f"'{n}'" for n in args.joint_names) + ']']
    if args.alpha:
        stage += ['-p', 'alpha:=[' + ', '.join(repr(a) for a in args.alpha) + ']']
    raise_on_termination()
    try:
        bag = ExperimentRun(args.out, args.amplitude, args.frequency_hz, args.cycles,
                            args.rate_hz, args.log_dir or args.out.parent / 'logs',
                            tuple(stage), args.waveform_params, wave.duration_s).run()
    except ExperimentError as exc:
        print(f'piezo_experiment: {exc}', file=sys.stderr)
        return 1
    except Terminated as exc:
        print(f'piezo_experiment: {exc}; its nodes were stopped, and what was recorded is '
              f'closed in {args.out}', file=sys.stderr)
        return 128 + exc.signum
    print(f'piezo_experiment: {wave.shape}, {wave.duration_s:g} s recorded in {bag}')
    return 0


def _check_within_limits(wave: Waveform, params_file: Path | None) -> None:
    """Refuse a waveform the stage's amplifier would clip: the recording would hold the
    clipped voltages, not the experiment asked for.

    Raises:
        ParameterError: If the waveform leaves [voltage_min, voltage_max] of any joint, or
            the parameter file is not one.
    """
    low, high = VOLTAGE_MIN_V, VOLTAGE_MAX_V
    if params_file is not None:
        import yaml

        try:
            values = node_parameters(yaml.safe_load(params_file.read_text()),
                                     names.STAGE_NODE)
            low = max(np.atleast_1d(values.get('voltage_min', low)).astype(float))
            high = min(np.atleast_1d(values.get('voltage_max', high)).astype(float))
        except (OSError, yaml.YAMLError, AttributeError, TypeError, ValueError) as exc:
            raise ParameterError(f'--params-file {params_file}: not a ROS parameter file '
                                 f'({_one_line(exc)})') from None
    lowest, highest = wave.span_v
    if lowest < low or highest > high:
        raise ParameterError(
            f'the waveform spans [{lowest:g}, {highest:g}] V, beyond the stage\'s voltage '
            f'limits [{low:g}, {high:g}] V, which would clip it; set voltage_min and '
            'voltage_max in --params-file')


def _one_line(exc: Exception) -> str:
    """The exception as one line (YAML's errors point at the text over several)."""
    return f'{type(exc).__name__}: ' + ' '.join(str(exc).split())


def _waveform_file(path: Path) -> Waveform:
    """The waveform a piezo_waveform --params-file describes (checked before any start).

    Raises:
        ParameterError: If the file is missing, not such a file, or its values are invalid.
    """
    import yaml

    try:
        values = node_parameters(yaml.safe_load(path.read_text()), names.WAVEFORM_NODE)
        if not values:
            raise KeyError(f'no parameters for {names.WAVEFORM_NODE} or /**')
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise ParameterError(f'--waveform-params {path}: not a piezo_waveform parameter '
                             f'file ({_one_line(exc)})') from None
    return Waveform.from_parameters(values)


if __name__ == '__main__':
    sys.exit(main())
