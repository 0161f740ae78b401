"""Write rosbag2 bags in MCAP storage: chunked, compressed, indexed, split without loss."""
from __future__ import annotations

import os
from pathlib import Path
from types import TracebackType

import yaml
from mcap.records import Channel, Message
from mcap.writer import CompressionType, Writer

from piezo_ros.core.bag.errors import BagError
from piezo_ros.core.bag.metadata import ROS_DISTRO, BagInfo, FileInfo, TopicInfo
from piezo_ros.core.bag.reader import intact_records

COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
               'none': CompressionType.NONE}
LIBRARY = 'piezo_ros'


class BagWriter:
    """A rosbag2 MCAP bag directory being written.

    Messages are written synchronously into the current chunk; a chunk is closed
    when it reaches chunk_size_bytes or on `flush` (BackgroundWriter flushes by age, so
    that a killed process loses at most its flush interval). Splitting starts the next
    file before the
    message that would overflow the current one: none is lost or duplicated.

    Args:
        path: Bag directory; must not exist.
        compression: 'zstd', 'lz4' or 'none' (per chunk).
        chunk_size_bytes: Close a chunk once it holds this many bytes.
        max_bag_size_bytes: Split when a file reaches this size (0 = never).
        max_bag_duration_s: Split when a file spans this long in log time (0 = never).
    """

    def __init__(self, path: str | Path, compression: str = 'zstd',
                 chunk_size_bytes: int = 1 << 20, max_bag_size_bytes: int = 0,
                 max_bag_duration_s: float = 0.0) -> None:
        if compression not in COMPRESSION:
            raise BagError(f'compression must be one of {", ".join(COMPRESSION)}, '
                           f'got {compression!r}')
        if chunk_size_bytes <= 0:
            raise BagError('chunk_size_bytes must be > 0')
        if max_bag_size_bytes < 0 or max_bag_duration_s < 0:
            raise BagError('max_bag_size_bytes and max_bag_duration_s must be >= 0')
        self.path = Path(path)
        self._compression = COMPRESSION[compression]
        self._chunk_size = int(chunk_size_bytes)
        self._max_size = int(max_bag_size_bytes)
        self._max_duration_ns = int(max_bag_duration_s * 1e9)
        self._info = BagInfo()
        self._defs: dict[str, str] = {}
        self._metadata: list[tuple[str, dict[str, str]]] = []
        self._writer: Writer | None = None
        self._stream = None
        self._channels: dict[str, int] = {}
        self._pending_bytes = 0
        self._closed = False

    def __enter__(self) -> BagWriter:
        """Open on entering a with block."""
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        """Close on leaving, whatever happened: what was written stays readable."""
        self.close()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return {name: t.message_count for name, t in self._info.topics.items()}

    @property
    def files(self) -> list[Path]:
        """The storage files so far."""
        return [self.path / f.path for f in self._info.files]

    def open(self) -> None:
        """Create the bag directory and its first file.

        Raises:
            BagError: If the path exists already or cannot be created.
        """
        if self.path.exists():
            raise BagError(f'{self.path} exists already, not overwriting')
        try:
            self.path.mkdir(parents=True)
        except OSError as exc:
            raise BagError(f'cannot create bag directory {self.path}: {exc.strerror}') from exc
        self._start_file()

    def add_topic(self, name: str, msgtype: str, definition: str,
                  offered_qos_profiles: str = '', type_hash: str = '') -> None:
        """Register a topic before writing to it.

        Args:
            name: Fully qualified topic name.
            msgtype: 'pkg/msg/Type'.
            definition: ros2msg schema text (see message_definition).
            offered_qos_profiles: rosbag2 QoS YAML of the publishers.
            type_hash: 'RIHS01_...' type description hash, if known.
        """
        if name in self._info.topics:
            return
        self._info.topics[name] = TopicInfo(name, msgtype, offered_qos_profiles, type_hash)
        self._defs[name] = definition
        self._register(name)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Add a metadata record (to this file and to every later split)."""
        record = (name, {str(k): str(v) for k, v in data.items()})
        self._metadata.append(record)
        self._require_open().add_metadata(*record)

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Write one serialized (CDR) message.

        Raises:
            BagError: If the topic was not added or the bag is closed.
        """
        writer = self._require_open()
        if topic not in self._channels:
            raise BagError(f'topic {topic} was not added to {self.path}')
        current = self._info.files[-1]
        if self._should_split(current, log_time_ns, len(data)):
            self._finish_file()
            self._start_file()
            writer, current = self._writer, self._info.files[-1]
        t = self._info.topics[topic]
        writer.add_message(self._channels[topic], log_time=log_time_ns, data=data,
                           publish_time=log_time_ns if publish_time_ns is None
                           else publish_time_ns, sequence=t.message_count)
        t.message_count += 1
        if current.message_count == 0:
            current.start_ns = current.end_ns = log_time_ns
        current.start_ns = min(current.start_ns, log_time_ns)
        current.end_ns = max(current.end_ns, log_time_ns)
        current.message_count += 1
        self._pending_bytes += len(data) + 31
        if self._pending_bytes >= self._chunk_size:
            self.flush()

    @property
    def pending(self) -> bool:
        """Whether the open chunk holds messages not written out yet."""
        return self._pending_bytes > 0

    def flush(self) -> None:
        """Close the open chunk, write it out and update metadata.yaml."""
        self._require_open().flush()
        self._pending_bytes = 0
        self._info.write(self.path)

    def close(self) -> None:
        """Finish the last file (summary and indexes) and write metadata.yaml; idempotent
        (and nothing more after `salvage`)."""
        if self._closed or self._writer is None:
            self._closed = True
            return
        self._closed = True
        self._finish_file()
        self._info.write(self.path)

    def salvage(self) -> None:
        """After a failed write to the disk (a full disk): make metadata.yaml say what is
        on disk, and stop. The last file is cut after its last intact record (which also
        frees the space of the partial chunk) and every file is recounted from its intact
        chunks; the bag is then as a kill would leave it, but described truly."""
        self._closed = True
        try:
            self._stream.close()
        except OSError:
            pass  # the buffered tail could not go out either: it is not on disk
        for info in self._info.files:
            info.message_count, info.start_ns, info.end_ns = 0, 0, 0
        for topic in self._info.topics.values():
            topic.message_count = 0
        for info in self._info.files:
            path = self.path / info.path
            channels: dict[int, str] = {}
            end = 0
            for record, offset in intact_records(path, [], []):
                end = offset
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message) and record.channel_id in channels:
                    topic = self._info.topics.get(channels[record.channel_id])
                    if topic is not None:
                        topic.message_count += 1
                    if not info.message_count:
                        info.start_ns = info.end_ns = record.log_time
                    info.start_ns = min(info.start_ns, record.log_time)
                    info.end_ns = max(info.end_ns, record.log_time)
                    info.message_count += 1
            if info is self._info.files[-1]:
                os.truncate(path, end)
        self._info.write(self.path, in_place_if_full=True)

    def _require_open(self) -> Writer:
        if self._writer is None or self._closed:
            raise BagError(f'bag {self.path} is not open')
        return self._writer

    def _should_split(self, current: FileInfo, log_time_ns: int, size: int) -> bool:
        if not current.message_count:
            return False
        if self._max_size and self._stream.tell() + self._pending_bytes + size > self._max_size:
            return True
        return bool(self._max_duration_ns
                    and log_time_ns - current.start_ns >= self._max_duration_ns)

    def _start_file(self) -> None:
        name = f'{self.path.name}_{len(self._info.files)}.mcap'
        try:
            self._stream = open(self.path / name, 'xb')
        except OSError as exc:
            raise BagError(f'cannot create {self.path / name}: {exc.strerror}') from exc
        self._info.files.append(FileInfo(name))
        self._writer = Writer(self._stream, chunk_size=1 << 62, compression=self._compression)
        self._writer.start(profile='ros2', library=LIBRARY)
        self._channels = {}
        for topic in self._info.topics:
            self._register(topic)
        for record in self._metadata:
            self._writer.add_metadata(*record)
        self._pending_bytes = 0
        self._info.write(self.path)

    def _register(self, topic: str) -> None:
        t = self._info.topics[topic]
        schema = self._require_open().register_schema(
            name=t.type, encoding='ros2msg', data=self._defs[topic].encode())
        metadata = {'offered_qos_profiles': t.offered_qos_profiles}
        if t.type_description_hash:
            metadata['topic_type_hash'] = t.type_description_hash
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=schema, metadata=metadata)

    def _finish_file(self) -> None:
        self._writer.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
            self._info.as_dict(), sort_keys=False),
                                              'ROS_DISTRO': ROS_DISTRO})
        self._writer.finish()
        self._stream.close()
        self._pending_bytes = 0
