"""Read a bag's numeric topics back as numpy arrays (times, values)."""
from __future__ import annotations

import json
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk

from piezo_ros.core import names
from piezo_ros.core.bag.errors import BagError
from piezo_ros.core.cdr import JointStateDecoder

# single-number std_msgs types: struct format of the value after the 4-byte CDR header
_NUMERIC = {'std_msgs/msg/Float64': 'd', 'std_msgs/msg/Float32': 'f', 'std_msgs/msg/Int64': 'q',
            'std_msgs/msg/Int32': 'i', 'std_msgs/msg/UInt64': 'Q', 'std_msgs/msg/UInt32': 'I',
            'std_msgs/msg/Int16': 'h', 'std_msgs/msg/UInt16': 'H', 'std_msgs/msg/Int8': 'b',
            'std_msgs/msg/UInt8': 'B', 'std_msgs/msg/Bool': '?'}


@dataclass(frozen=True)
class TopicData:
    """A topic's messages: log times [ns] and values, in log-time order."""

    topic: str
    times_ns: np.ndarray
    values: np.ndarray

    @property
    def times_s(self) -> np.ndarray:
        """Log times relative to the first message [s]."""
        return (self.times_ns - self.times_ns[0]) * 1e-9 if self.times_ns.size else self.times_ns


def read_metadata(bag: str | Path) -> dict:
    """The rosbag2_bagfile_information of a bag directory.

    Raises:
        BagError: If metadata.yaml is missing or not a rosbag2 file.
    """
    path = Path(bag) / 'metadata.yaml'
    try:
        info = yaml.safe_load(path.read_text())['rosbag2_bagfile_information']
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError) as exc:
        raise BagError(f'{path} is not a readable rosbag2 metadata file: {exc}') from exc
    if not isinstance(info, dict):
        raise BagError(f'{path} is not a readable rosbag2 metadata file')
    return info


def bag_files(bag: str | Path) -> list[Path]:
    """The MCAP files of a bag, in split order (from metadata.yaml, else by index).

    Raises:
        BagError: If metadata.yaml is damaged or names a file outside the bag directory,
            or there are no .mcap files.
    """
    bag = Path(bag)
    if (bag / 'metadata.yaml').is_file():
        paths = read_metadata(bag).get('relative_file_paths')
        if not isinstance(paths, list) or not all(isinstance(p, str) for p in paths):
            raise BagError(f'{bag / "metadata.yaml"} has no list of relative_file_paths')
        files = [bag / p for p in paths]
        outside = [p for p in paths if Path(p).is_absolute() or (bag / p).resolve().parent
                   != bag.resolve()]
        if outside:
            raise BagError(f'{bag / "metadata.yaml"} names files outside {bag}: {outside}')
        return files
    files = sorted(bag.glob('*.mcap'), key=lambda p: int(re.findall(r'(\d+)\.mcap$', p.name)[0]
                                                         if re.search(r'\d+\.mcap$', p.name)
                                                         else -1))
    if not files:
        raise BagError(f'{bag} holds no .mcap files')
    return files


def source_files(src: str | Path) -> list[Path]:
    """The MCAP files to recover from src (a bag directory or one .mcap file), found by
    name when metadata.yaml is damaged; empty files (killed before the first byte) left
    out.

    Raises:
        BagError: If src does not exist, or no file in it starts like an MCAP file.
    """
    src = Path(src)
    if not src.exists():
        raise BagError(f'{src} does not exist')
    if src.is_dir():
        try:
            candidates = bag_files(src)
        except BagError:
            candidates = sorted(src.glob('*.mcap'))
    else:
        candidates = [src]
    files = [p for p in candidates if p.is_file() and p.stat().st_size > 0]
    bad = [p for p in files if _magic(p) != MAGIC]
    if bad and src.is_file():
        raise BagError(f'{src} is not an MCAP file')
    files = [p for p in files if p not in bad]
    if not files:
        raise BagError(f'{src} holds no MCAP file to recover' + (
            f' ({", ".join(p.name for p in bad)}: not MCAP, not even its first bytes)'
            if bad else ''))
    return files


MAGIC = b'\x89MCAP0\r\n'


def unreadable(path: Path, exc: Exception) -> BagError:
    """The error for a bag file that cannot be read: where recovery can keep what is
    intact, say how; a file that is not MCAP at all has nothing to recover."""
    try:
        mcap = _magic(path) == MAGIC
    except OSError:
        mcap = False
    if not mcap:
        return BagError(f'{path} is not an MCAP file (not even its first bytes): nothing in it '
                        'to read or recover')
    return BagError(f'{path} cannot be read ({type(exc).__name__}: {exc}); run '
                    f'piezo_bag_recover {path.parent} <new bag> to keep what is intact')


def _magic(path: Path) -> bytes:
    with open(path, 'rb') as f:
        return f.read(len(MAGIC))


@dataclass(frozen=True)
class JointStates:
    """A sensor_msgs/JointState topic: header stamps [ns] and one row per message.

    Attributes:
        lost: Messages of the topic the recorder counted as sent and never received (the
            bag lacks them; see `recorder_losses`).
        names: Joint names (of the first message; every message must have the same).
        stamps_ns: header.stamp of each message, in log-time order.
        position, velocity, effort: (messages, joints); a message with an empty field has
            NaN there (applied_commands carries position only on a return to rest).
    """

    topic: str
    names: tuple[str, ...]
    stamps_ns: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    lost: int = 0


def metadata_records(bag: str | Path) -> Iterator[tuple[int, str, dict[str, str]]]:
    """Each MCAP metadata record of a bag: (index of its file, name, key-value pairs), in
    split order.

    Raises:
        BagError: If a file cannot be read (a killed recording's last file has no summary:
            recover it first).
    """
    for index, path in enumerate(bag_files(bag)):
        try:
            with open(path, 'rb') as stream:
                records = [(r.name, dict(r.metadata)) for r in make_reader(
                    stream, validate_crcs=True).iter_metadata()]
        except Exception as exc:  # McapError, a cut file, a damaged record ...
            raise unreadable(path, exc) from exc
        yield from ((index, name, values) for name, values in records)


def recorder_losses(bag: str | Path) -> dict[str, int]:
    """Per topic, the messages piezo_recorder counted as sent by their publisher and never
    received (its `piezo_recorder_losses` metadata record, written on close); {} for a bag
    without that record.

    Raises:
        BagError: If a file cannot be read.
    """
    losses: dict[str, int] = {}
    for _, name, values in metadata_records(bag):
        if name == names.LOSSES_RECORD:
            losses.update(json.loads(values[names.LOSSES_KEY]))
    return losses


def read_joint_states(bag: str | Path, topic: str = 'joint_states') -> JointStates:
    """Stamps and arrays of a sensor_msgs/JointState topic.

    Raises:
        BagError: If the topic is absent, not a JointState, or its joints change.
    """
    name = topic if topic.startswith('/') else '/' + topic
    rows: list[tuple[int, int, list[np.ndarray]]] = []
    joints: list[str] | None = None
    decode = JointStateDecoder()
    for schema, message in _messages(bag, name):
        if schema.name != 'sensor_msgs/msg/JointState':
            raise BagError(f'{name} in {bag} is {schema.name}, not sensor_msgs/msg/JointState')
        stamp, names, arrays = decode(message.data)
        if joints is None:
            joints = names
        elif names != joints:
            raise BagError(f'{name} in {bag} changes its joints from {joints} to {names}')
        rows.append((message.log_time, stamp, arrays))
    if joints is None:
        raise BagError(f'no messages on {name} in {bag}')
    rows.sort(key=lambda r: r[0])
    n = len(joints)
    fields = [np.array([a[i] if a[i].size == n else np.full(n, np.nan) for _, _, a in rows])
              .reshape(len(rows), n) for i in range(3)]
    return JointStates(name, tuple(joints), np.array([r[1] for r in rows], dtype=np.int64),
                       *fields, lost=recorder_losses(bag).get(name, 0))


def _messages(bag: str | Path, topic: str):
    """(schema, message) of one topic over the bag's files, with read errors as BagError."""
    for path in bag_files(bag):
        try:
            with open(path, 'rb') as stream:
                for schema, _channel, message in make_reader(
                        stream, validate_crcs=True).iter_messages(topics=[topic]):
                    yield schema, message
        except Exception as exc:  # McapError, a CRC mismatch, ZstdError, a cut file ...
            raise unreadable(path, exc) from exc


def read_topic(bag: str | Path, topic: str) -> TopicData:
    """Times and values of a single-number std_msgs topic (Float64, Int32, Bool, ...).

    Args:
        bag: Bag directory.
        topic: Topic name; a relative name matches the root namespace ('displacement').

    Raises:
        BagError: If the topic is absent or not a single-number type.
    """
    name = topic if topic.startswith('/') else '/' + topic
    times: list[int] = []
    values: list[float] = []
    found = False
    for schema, message in _messages(bag, name):
        found = True
        fmt = _NUMERIC.get(schema.name)
        if fmt is None:
            raise BagError(f'{name} in {bag} is {schema.name}, not a single number')
        endian = '<' if message.data[1] == 1 else '>'
        times.append(message.log_time)
        values.append(struct.unpack_from(endian + fmt, message.data, 4)[0])
    if not found:
        raise BagError(f'no messages on {name} in {bag}')
    order = np.argsort(np.asarray(times, dtype=np.int64), kind='stable')
    return TopicData(name, np.asarray(times, dtype=np.int64)[order],
                     np.asarray(values, dtype=float)[order])


def intact_records(path: Path, skipped: list[str], cut: list[str]):
    """(record, end offset) of each record of path that can be trusted, the records of each
    chunk whose CRC holds included; a line for each damaged chunk goes into skipped, one for
    a cut end into cut."""
    with open(path, 'rb') as stream:
        records = StreamReader(stream, emit_chunks=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            # the cut end of a killed writer's file: McapError, EOFError, struct.error ...
            except Exception as exc:
                cut.append(f'{path.name}: ends at byte {stream.tell()} ({exc})')
                return
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception as exc:  # CRC, zstd (ZstdError) or lz4: this chunk only
                    skipped.append(f'{path.name}: chunk of {record.message_start_time}-'
                                   f'{record.message_end_time} ns skipped '
                                   f'({type(exc).__name__}: {exc})')
                    continue
                for r in inner:
                    yield r, stream.tell()
            else:
                yield record, stream.tell()
