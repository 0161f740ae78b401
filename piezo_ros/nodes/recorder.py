"""The recorder node: serialized messages from DDS into a rosbag2 MCAP bag."""
from __future__ import annotations

import importlib
import itertools
import json
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration, Infinite
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from std_srvs.srv import Trigger

from piezo_ros.core import names
from piezo_ros.core.bag import BackgroundWriter, BagError, BagWriter, message_definition
from piezo_ros.core.bag.copies import CopyFilter, sample_key
from piezo_ros.core.bag.metadata import qos_yaml
from piezo_ros.core.bag.sequence import Losses
from piezo_ros.core.model.params import ParameterError
from piezo_ros.nodes import fastdds
from piezo_ros.nodes.diagnostics import ERROR, OK, diagnostics_publisher, publish_status
from piezo_ros.nodes.intake import queued_with_info
from piezo_ros.nodes.rclpy_compat import wants_info, with_info
from piezo_ros.nodes.params import declare, destroyed_if_refused
from piezo_ros.nodes.params import usage as params_usage
from piezo_ros.nodes.spin import run

DEFAULT_TOPICS = [names.VOLTAGE, names.VOLTAGE_COMMANDS, names.JOINT_COMMANDS, names.JOINT_STATES,
                  names.APPLIED_COMMANDS, names.DISPLACEMENT, names.WAVEFORM_DONE]


def _ro(description: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=True)


PARAMETERS = (
    ('output', '', _ro('bag directory to create; empty: runs/piezo_<date>-<time>')),
    ('topics', DEFAULT_TOPICS, _ro('topics to record (relative names follow the namespace)')),
    ('all_topics', False, _ro('record every topic, following new ones as they appear')),
    ('duration_s', 0.0, _ro('stop after this long [s]; 0 = until stopped')),
    ('max_bag_size_bytes', 0, _ro('split to a new file at this size; 0 = never')),
    ('max_bag_duration_s', 0.0, _ro('split to a new file after this long [s]; 0 = never')),
    ('compression', 'zstd', _ro('chunk compression: zstd, lz4 or none')),
    ('flush_interval_s', 0.5, _ro('the most a kill may lose [s]: what came in within it '
                                  'may not be on disk yet')),
    ('qos_depth', 10000, _ro('queue of a best-effort reader; 0 = keep all (reliable '
                             'topics are read keep-all: a publisher waits, nothing drops)')),
    ('provenance_nodes', [names.STAGE_NODE, names.WAVEFORM_NODE],
     _ro('nodes whose parameters go into the bag as metadata')),
    ('discovery_period_s', 0.1, _ro('how often to look for the topics to record [s]')),
    ('close_timeout_s', 10.0, _ro('on close, how long to wait for the writing of a backlog '
                                  '[s]; a second SIGINT stops waiting')),
)
INFINITE = {'sec': 9223372036, 'nsec': 854775807}


def qos_dict(qos: QoSProfile) -> dict[str, Any]:
    """A QoS profile as rosbag2 writes it into offered_qos_profiles (numeric policies)."""
    def duration(d: Duration) -> dict[str, int]:
        if d.nanoseconds <= 0 or d.nanoseconds >= Infinite.nanoseconds:
            return dict(INFINITE)  # 0 is the default, which for these policies is infinite
        sec, nsec = divmod(d.nanoseconds, 1_000_000_000)
        return {'sec': sec, 'nsec': nsec}
    return {'history': int(qos.history), 'depth': qos.depth,
            'reliability': int(qos.reliability), 'durability': int(qos.durability),
            'deadline': duration(qos.deadline), 'lifespan': duration(qos.lifespan),
            'liveliness': int(qos.liveliness),
            'liveliness_lease_duration': duration(qos.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': qos.avoid_ros_namespace_conventions}


def _message_class(msgtype: str):
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


class RecorderNode(Node):
    """Records topics as received serialized bytes, log time = receive time on the node clock."""

    @destroyed_if_refused
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(names.RECORDER_NODE, **kwargs)
        self._p = declare(self, PARAMETERS)
        output = self._p['output'] or time.strftime('runs/piezo_%Y_%m_%d-%H_%M_%S')
        self.finished = Future()
        self.exit_status = 0
        self._abandon = threading.Event()
        # everything checked before the bag directory exists, so a refusal leaves nothing
        try:
            self._wanted = {self.resolve_topic_name(t) for t in self._p['topics']}
        except (ValueError, RuntimeError) as exc:  # rclpy's invalid-name errors
            raise ParameterError(f'topics: {exc}') from None
        for name in ('duration_s', 'max_bag_duration_s', 'close_timeout_s'):
            if not 0.0 <= self._p[name] < float('inf'):
                raise ParameterError(f'{name} must be >= 0 and finite, got {self._p[name]}')
        if self._p['qos_depth'] < 0 or self._p['discovery_period_s'] <= 0.0:
            raise ParameterError('qos_depth must be >= 0 and discovery_period_s > 0')
        writer = BagWriter(
            Path(output), compression=self._p['compression'],
            max_bag_size_bytes=self._p['max_bag_size_bytes'],
            max_bag_duration_s=self._p['max_bag_duration_s'])
        writer.open()  # BagError (existing path, ...) ends start-up with its message
        self._writer = BackgroundWriter(writer, self._p['flush_interval_s'])
        self._subs: dict[str, Any] = {}
        self._reliable: set[str] = set()  # topics subscribed reliably
        # ... that a best-effort publisher joined later: a second, best-effort reader each
        self._second: dict[str, Any] = {}
        self._copies: dict[str, CopyFilter] = {}
        self._skipped: set[str] = set()
        self._received: dict[str, int] = {}
        self._losses = Losses(lambda topic: [tuple(p.endpoint_gid) for p in
                                             self.get_publishers_info_by_topic(topic)],
                              self.get_logger().info)
        self._param_clients = {name: AsyncParameterClient(self, name)
                               for name in self._p['provenance_nodes']}
        self._provenance_pending: set[str] = set(self._param_clients)
        self._provenance_stored: set[str] = set()
        self._writer.add_metadata('piezo_recorder', {
            'host': socket.gethostname(), 'started_ns': str(self.get_clock().now().nanoseconds),
            'parameters': json.dumps(self._p)})
        self.create_service(Trigger, names.private(names.STOP), self._on_stop)
        self._pub_diag = diagnostics_publisher(self)
        self._started_s = time.monotonic()
        self._late: dict[str, float] = {}  # topic: seconds after the start it was subscribed
        self._discovered_once = False
        self._discover()
        self._discovered_once = True
        # rclpy exposes no graph event: the local graph cache is read at this period
        self.create_timer(self._p['discovery_period_s'], self._discover)
        self.create_timer(0.1, self._check_writing)
        self.create_timer(1.0, self._publish_diagnostics)
        if self._p['duration_s'] > 0.0:
            self._stop_timer = self.create_timer(self._p['duration_s'], self.close)
        self.get_logger().info(f'recording to {self._writer.path}')

    @property
    def bag_path(self) -> Path:
        """The bag directory."""
        return self._writer.path

    @property
    def received(self) -> dict[str, int]:
        """Messages received per topic (all written, unless writing failed)."""
        return dict(self._received)

    @property
    def provenance(self) -> set[str]:
        """Nodes whose parameters are in the bag."""
        return set(self._provenance_stored)

    @property
    def lost(self) -> dict[str, int]:
        """Per topic, messages its publisher sent that never came (gaps in its sequence
        numbers): overwritten by a KEEP_LAST publisher's history, or dropped best effort."""
        return self._losses.lost

    @property
    def uncounted(self) -> set[str]:
        """Topics whose losses were not counted for a while: they had several publishers."""
        return self._losses.uncounted

    @property
    def mixed(self) -> dict[str, int]:
        """Topics read by a reliable and a best-effort reader (a best-effort publisher
        joined a reliable recording), with the copies heard twice and recorded once."""
        return {t: f.refused for t, f in self._copies.items()}

    @property
    def recording(self) -> set[str]:
        """Topics subscribed to so far."""
        return set(self._subs)

    def close(self) -> None:
        """Finish the bag, log the counts written per topic and complete `finished`;
        idempotent. Waits for a backlog at most close_timeout_s, or until `abandon`; a
        recording that lost anything sets exit_status 1."""
        if self.finished.done():
            return
        for topic, sub in (*self._subs.items(), *self._second.items()):
            self._write_queued(topic, sub, None)
        self._writer.add_metadata(names.LOSSES_RECORD, {
            names.LOSSES_KEY: json.dumps(self.lost),
            'not_counted_for_a_while': json.dumps(sorted(self.uncounted))})
        closed = False
        deadline = time.monotonic() + self._p['close_timeout_s']
        try:
            while not closed and not self._abandon.is_set() and time.monotonic() < deadline:
                closed = self._writer.close(timeout_s=0.1)  # slices: signals get through
        except Exception as exc:  # finishing the last file failed (a full disk)
            self.get_logger().error(f'closing {self._writer.path} failed: {exc}')
            closed, self.exit_status = True, 1
        if not closed:
            self.exit_status = 1
            self.get_logger().error(
                f'gave up waiting for {self._writer.backlog} queued operations; '
                f'{self._writer.path} holds what was flushed: run piezo_bag_recover on it')
        self._report_error()
        written = self._writer.written
        counts = ', '.join(f'{t}: {written.get(t, 0)}' for t in sorted(self._received)) or 'none'
        self.get_logger().info(f'closed {self._writer.path}; messages per topic: {counts}')
        if self._copies:
            self.get_logger().info(f'read by two readers, heard twice and recorded once: '
                                   f'{self.mixed}')
        lost = {t: n - written.get(t, 0) for t, n in self._received.items()
                if n != written.get(t, 0)}
        if lost:
            self.exit_status = 1
            self.get_logger().error(f'received but not written: {lost}')
        never_came = {t: n for t, n in self.lost.items() if n}
        if never_came:
            self.exit_status = 1
            self.get_logger().error(
                f'sent but never received, by the gaps in each publisher\'s sequence numbers: '
                f'{never_came} (a KEEP_LAST publisher overwrote what the recorder had not '
                'taken yet, or a best-effort one dropped it); the bag lacks them')
        if self._late:
            self.get_logger().info('subscribed after the start: ' + ', '.join(
                f'{t} at {s:.2f} s' for t, s in sorted(self._late.items(), key=lambda i: i[1])))
        if self.uncounted:
            self.get_logger().info(f'losses not counted on {sorted(self.uncounted)} while it '
                                   'had several publishers: the message info names none')
        if self._writer.waited_s > 0.0:
            self.get_logger().warning(
                f'the disk was slower than the messages: receiving waited '
                f'{self._writer.waited_s:.2f} s in all for the writing to catch up')
        self.finished.set_result(written)

    def abandon(self) -> None:
        """Stop waiting for a backlog on close (a second SIGINT)."""
        self._abandon.set()

    def destroy_node(self) -> None:
        """Close the bag first: a shutdown by signal or by the caller keeps the recording."""
        self.close()
        super().destroy_node()

    def _discover(self) -> None:
        if self.finished.done():
            return
        for topic, types in self.get_topic_names_and_types():
            wanted = topic in self._wanted or (self._p['all_topics'] and '/_' not in topic)
            if wanted and topic not in self._subs and topic not in self._skipped:
                self._subscribe(topic, types[0])
            elif self._losses.paused(topic):
                self._losses.resume(topic)
            if topic in self._reliable and topic not in self._second and any(
                    p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                    for p in self.get_publishers_info_by_topic(topic)):
                self._add_best_effort_reader(topic)
        for name in list(self._provenance_pending):
            if self._param_clients[name].services_are_ready():
                self._provenance_pending.discard(name)
                self._request_parameters(name)

    def _subscribe(self, topic: str, msgtype: str) -> None:
        publishers = self.get_publishers_info_by_topic(topic)
        if not publishers:
            return
        try:
            msg_class = _message_class(msgtype)
            definition = message_definition(msgtype)
        except (ImportError, AttributeError, ValueError, BagError) as exc:
            self._skipped.add(topic)
            self.get_logger().warning(f'not recording {topic} ({msgtype}): {exc}')
            return
        offered = [p.qos_profile for p in publishers]
        depth = self._p['qos_depth']
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        # a reliable reader keeps all, so a backlog holds the publisher back rather than
        # drops its oldest unread messages; its DDS queue is bounded (see main)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST if depth > 0 and not reliable
            else HistoryPolicy.KEEP_ALL,
            depth=max(depth, 1),
            reliability=ReliabilityPolicy.RELIABLE if reliable
            else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if all(
                q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
            else DurabilityPolicy.VOLATILE)
        self._writer.add_topic(topic, msgtype, definition,
                               qos_yaml([qos_dict(q) for q in offered]),
                               str(publishers[0].topic_type_hash))
        self._received[topic] = 0
        self._losses.track(topic)
        self._subs[topic] = self._reader(topic, msg_class, qos)
        if qos.reliability == ReliabilityPolicy.RELIABLE:
            self._reliable.add(topic)
        if self._discovered_once:
            self._late[topic] = time.monotonic() - self._started_s
        self.get_logger().info(f'recording {topic} ({msgtype})')

    def _reader(self, topic: str, msg_class, qos: QoSProfile):
        def on_message(data: bytes, info: dict) -> None:
            self._on_message(topic, sub, data, info)  # sub: assigned before any message

        sub = wants_info(self.create_subscription(msg_class, topic, with_info(on_message), qos,
                                                  raw=True))
        return sub

    def _add_best_effort_reader(self, topic: str) -> None:
        """A reliable reader cannot match a best-effort publisher: read the topic best effort
        too, and record the first copy of each message (see core/bag/copies.py)."""
        first = self._subs[topic]
        qos = QoSProfile(history=first.qos_profile.history, depth=first.qos_profile.depth,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
        self._copies[topic] = CopyFilter()
        self._second[topic] = self._reader(topic, first.msg_type, qos)
        self.get_logger().info(
            f'a best-effort publisher joined {topic}, recorded reliably so far: reading it '
            'best effort too, each message recorded once')

    def _on_message(self, topic: str, sub, data: bytes, info: dict) -> None:
        if not self.finished.done():
            self._write_queued(topic, sub, (data, info))

    def _write_queued(self, topic: str, sub, taken: tuple[bytes, dict] | None) -> None:
        """Queue the message taken and every message already waiting on sub for writing."""
        clock, writer = self.get_clock(), self._writer
        copies = self._copies.get(topic)
        for data, info in itertools.chain((taken,) if taken else (), queued_with_info(sub)):
            if copies is not None and not copies.admit(id(sub), sample_key(info, data)):
                continue
            writer.make_room()  # a slow disk holds the executor back here, before the stamp
            self._writer.write(topic, data, clock.now().nanoseconds)
            self._received[topic] += 1
            self._losses.note(topic, info['publication_sequence_number'])
            if self._received[topic] == 1:  # who waits for a recording to begin hears it now
                self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        """Per topic, messages received and written; the writer's backlog and error."""
        error, written = self._writer.error, self._writer.written
        values = {'queued_operations': self._writer.backlog,
                  'receiving_waited_s': round(self._writer.waited_s, 3),
                  **{names.received_key(t): n for t, n in sorted(self._received.items())},
                  **{names.publishers_key(t): s.get_publisher_count()
                     for t, s in sorted(self._subs.items())},
                  **{f'{t} written': written.get(t, 0) for t in sorted(self._received)},
                  **{f'{t} heard twice': n for t, n in sorted(self.mixed.items())},
                  **{f'{t} lost': n for t, n in sorted(self.lost.items())},
                  **{names.last_sequence_key(t): n for t, n in sorted(self._losses.last.items())}}
        closed = self.finished.done()
        publish_status(self, self._pub_diag, ERROR if error is not None else OK,
                       f'writing failed: {error}' if error is not None else
                       'closed' if closed else 'recording', str(self._writer.path), values)

    def _check_writing(self) -> None:
        if not self.finished.done() and self._writer.error is not None:
            self.close()

    def _report_error(self) -> None:
        error = self._writer.error
        if error is not None:
            self.exit_status = 1
            notes = ''.join(f' ({n})' for n in getattr(error, '__notes__', []))
            self.get_logger().error(
                f'writing to {self._writer.path} failed: {type(error).__name__}: {error}'
                f'{notes}; the recording stopped there, the bag keeps what came before and '
                f'metadata.yaml counts it ({self._writer.discarded} later messages not '
                'written)')

    def _request_parameters(self, name: str) -> None:
        client = self._param_clients[name]

        def got_names(future: Future) -> None:
            names = future.result().result.names
            client.get_parameters(names).add_done_callback(
                lambda f: self._store_parameters(name, names, f))

        client.list_parameters().add_done_callback(got_names)

    def _store_parameters(self, name: str, names: list[str], future: Future) -> None:
        if self.finished.done():
            return
        values = {n: json.dumps(parameter_value_to_python(v))
                  for n, v in zip(names, future.result().values)}
        self._writer.add_metadata(f'parameters:{name}', values)
        self._provenance_stored.add(name)
        self.get_logger().info(f'stored the {len(values)} parameters of {name}')

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.close()
        response.success = True
        response.message = f'closed {self._writer.path}: {sum(self._received.values())} messages'
        return response


def usage() -> str:
    """`piezo_recorder --help`."""
    return params_usage(
        names.RECORDER_NODE, 'Records topics into an MCAP bag that rosbag2, rosbags and '
        'Foxglove read, counting what was sent and never received.', PARAMETERS,
        ['the topics of `topics` (or every topic, all_topics:=true), raw, as published',
         f'{names.DIAGNOSTICS} (diagnostic_msgs/DiagnosticArray, out): counts per topic',
         f'~/{names.STOP} (std_srvs/Trigger): close the bag'])


def main(args: list[str] | None = None) -> None:
    """Entry point of `piezo_recorder`."""
    # while the writing thread compresses and indexes a chunk, the executor thread waits for
    # the GIL up to the switch interval before it can stamp a message: a tenth of the default
    sys.setswitchinterval(5e-4)
    run(names.RECORDER_NODE, RecorderNode, args, on_repeated_signal=RecorderNode.abandon,
        profile=fastdds.RECORDER, usage=usage)


if __name__ == '__main__':
    main()
