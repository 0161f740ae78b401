"""The waveform node: publishes a drive voltage computed from elapsed clock time."""
from __future__ import annotations

import time
from dataclasses import fields
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from piezo_ros.core import names
from piezo_ros.core.model.params import (RATE_HZ_MAX, RATE_HZ_MIN, ParameterError,
                                         validate_rate)
from piezo_ros.core.signals.waveforms import SHAPES, Waveform
from piezo_ros.nodes.params import (AtomicParameterService, declare, describe,
                                    destroyed_if_refused, guard)
from piezo_ros.nodes.params import usage as params_usage
from piezo_ros.nodes.realtime import PARAMETER as REALTIME
from piezo_ros.nodes.spin import run

_W = Waveform()
SHAPE_FIELDS = tuple(f.name for f in fields(Waveform))
PARAMETERS = (
    ('shape', _W.shape, describe(f'one of {", ".join(SHAPES)}')),
    ('amplitude', _W.amplitude, describe('span above offset [V]')),
    ('offset', _W.offset, describe('value the waveform starts from [V]')),
    ('frequency_hz', _W.frequency_hz, describe('repetition (chirp: start) frequency [Hz], > 0')),
    ('cycles', _W.cycles, describe('periods to play, 0 = endless')),
    ('symmetry', _W.symmetry, describe('fraction of the period rising (square: high), in (0, 1)')),
    ('phase', _W.phase, describe('phase advance [rad]')),
    ('chirp_end_hz', _W.chirp_end_hz, describe('chirp frequency at the end of a sweep [Hz]')),
    ('sweep_s', _W.sweep_s, describe('duration of one chirp sweep [s]')),
    ('levels', list(_W.levels), describe('voltages of the steps sequence [V]')),
    ('dwell_s', _W.dwell_s, describe('time on each step level [s]')),
    ('rate_hz', 1000.0, describe('publish rate [Hz]', RATE_HZ_MIN, RATE_HZ_MAX)),
    ('autostart', True, describe('start playing at start-up')),
    ('wait_for_subscribers', 1, describe('play from t = 0 once voltage has this many matched '
                                         'subscriptions (as ros2 topic pub -w); 0 = at once')),
    ('exit_when_done', False, describe('end the process after the last cycle')),
)
WAIT_MAX = 1000
WAIT_LOG_S = 3.0  # how often a waiting waveform says so
# A publisher counts a subscription as matched when it has discovered the reader; the reader
# takes samples only once it has discovered the writer in turn, which no API of rclpy shows,
# and a volatile reader never gets what was sent before: the waveform plays once the count
# has held this long [s], a margin over the lag seen on a busy host.
MATCH_SETTLE_S = 0.5
DONE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _check(values: dict[str, Any]) -> tuple[Waveform, float]:
    """Validate a full parameter set; raises ParameterError with the reason."""
    shape = {n: values[n] for n in SHAPE_FIELDS} | {'levels': tuple(values['levels'])}
    if not 0 <= values['wait_for_subscribers'] <= WAIT_MAX:
        raise ParameterError(f'wait_for_subscribers must be from 0 to {WAIT_MAX}, got '
                             f"{values['wait_for_subscribers']}")
    return Waveform(**shape), validate_rate(values['rate_hz'])


class WaveformNode(Node):
    """Plays a Waveform on `voltage`; signals `waveform_done` (latched) after the last cycle."""

    @destroyed_if_refused
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(names.WAVEFORM_NODE, start_parameter_services=False, **kwargs)
        AtomicParameterService(self)
        values = declare(self, PARAMETERS)
        declare(self, [REALTIME])
        self._waveform, rate_hz = _check(values)
        # a tenth of a second at 1 kHz for a reliable reader behind (a recorder): see
        # nodes/stage.py
        self._pub = self.create_publisher(Float64, names.VOLTAGE, 100)
        self._pub_done = self.create_publisher(Bool, names.WAVEFORM_DONE, DONE_QOS)
        self.create_service(Trigger, names.private(names.START), self._on_start)
        self.create_service(Trigger, names.private(names.STOP), self._on_stop)
        guard(self, [name for name, _, _ in PARAMETERS], _check)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._start_ns: int | None = None
        self._waiting_since: float | None = None  # steady clock [s], while waiting
        self._waiting_logged = 0.0
        self._matched_at: float | None = None  # steady clock [s] the wanted count came at
        self.finished = Future()  # completed after the last cycle when exit_when_done is set
        self.exit_status = 0
        self._playing, self._finished = bool(values['autostart']), False
        self._pub_done.publish(Bool(data=False))
        self._timer = self.create_timer(1.0 / rate_hz, self._on_tick)

    @property
    def waveform(self) -> Waveform:
        """The waveform being played."""
        return self._waveform

    @property
    def matched_subscribers(self) -> int:
        """Subscriptions matched by the voltage publisher."""
        return self._pub.get_subscription_count()

    @property
    def done(self) -> bool:
        """True once the last cycle has been played."""
        return self._finished

    def _on_tick(self) -> None:
        # the match's settling counts while the waveform idles too
        settled = self._settled() if self._start_ns is None else True
        if not self._playing:
            return
        now = self.get_clock().now().nanoseconds
        if now == 0:
            return  # sim time without a /clock yet
        if self._start_ns is None:
            if not self._announce_wait(settled):
                return
            self._start_ns = now
        elapsed = (now - self._start_ns) * 1e-9
        w = self._waveform
        if elapsed >= w.duration_s:
            self._finish()
            return
        self._pub.publish(Float64(data=w.value(elapsed)))

    @property
    def ready(self) -> bool:
        """Whether it would play now: wait_for_subscribers matched for MATCH_SETTLE_S."""
        return self._settled()

    def _settled(self) -> bool:
        wanted = self.get_parameter('wait_for_subscribers').value
        if self.matched_subscribers < max(wanted, 1):
            self._matched_at = None
            return wanted == 0
        now = time.monotonic()
        if self._matched_at is None:
            self._matched_at = now
        return wanted == 0 or now - self._matched_at >= MATCH_SETTLE_S

    def _announce_wait(self, settled: bool) -> bool:
        """Returns settled; says every few seconds that it waits, and for how long (on the
        steady clock: sim time may stand still)."""
        wanted = self.get_parameter('wait_for_subscribers').value
        matched = self.matched_subscribers
        if settled:
            if self._waiting_since is not None:
                waited = time.monotonic() - self._waiting_since
                self.get_logger().info(f'{matched} subscriber(s) matched after {waited:.1f} s: '
                                       'playing from t = 0')
                self._waiting_since = None
            return True
        now = time.monotonic()
        if matched >= wanted:
            return False  # matched, settling
        if self._waiting_since is None:
            self._waiting_since = self._waiting_logged = now
            self.get_logger().info(f'waiting for {wanted} subscriber(s) of '
                                   f'{self._pub.topic_name} ({matched} matched) before playing')
        elif now - self._waiting_logged >= WAIT_LOG_S:
            self._waiting_logged = now
            self.get_logger().info(
                f'still waiting for {wanted} subscriber(s) of {self._pub.topic_name} '
                f'({matched} matched) after {now - self._waiting_since:.0f} s')
        return False

    def _finish(self) -> None:
        w = self._waveform
        self._pub.publish(Float64(data=w.final_value))
        self._playing, self._finished = False, True
        self._pub_done.publish(Bool(data=True))
        self.get_logger().info(
            f'{w.shape} done after {w.cycles} cycle(s), holding {w.final_value} V')
        if self.get_parameter('exit_when_done').value:
            for pub in (self._pub, self._pub_done):
                pub.wait_for_all_acked(Duration(seconds=2.0))
            self.finished.set_result(True)

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._start_ns, self._playing, self._finished = None, True, False
        self._pub_done.publish(Bool(data=False))
        response.success, response.message = True, f'playing {self._waveform.shape} from t = 0'
        return response

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._playing = False
        response.success, response.message = True, 'stopped; the last value is held downstream'
        return response

    def _on_parameters_set(self, parameters: list[Parameter]) -> None:
        values = {n: self.get_parameter(n).value for n, _, _ in PARAMETERS}
        self._waveform, rate_hz = _check(values)
        if 'rate_hz' in {p.name for p in parameters}:
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / rate_hz, self._on_tick)


def usage() -> str:
    """`piezo_waveform --help`."""
    return params_usage(
        names.WAVEFORM_NODE, 'Plays a drive voltage (triangle, sine, square, chirp, steps) '
        'computed from elapsed clock time.', PARAMETERS + (REALTIME,),
        [f'{names.VOLTAGE} (std_msgs/Float64, out): the drive [V]',
         f'{names.WAVEFORM_DONE} (std_msgs/Bool, out, latched): true after the last cycle',
         f'~/{names.START} (std_srvs/Trigger): play from t = 0',
         f'~/{names.STOP} (std_srvs/Trigger): stop playing'])


def main(args: list[str] | None = None) -> None:
    """Entry point of `piezo_waveform`."""
    run(names.WAVEFORM_NODE, WaveformNode, args, usage=usage)


if __name__ == '__main__':
    main()
