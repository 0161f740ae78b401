"""Read a bag's numeric topics back as numpy arrays (times, values)."""
from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader

from piezo_ros.core.bag.errors import BagError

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
        return yaml.safe_load(path.read_text())['rosbag2_bagfile_information']
    except (OSError, KeyError, TypeError, yaml.YAMLError) as exc:
        raise BagError(f'{path} is not a readable rosbag2 metadata file: {exc}') from exc


def bag_files(bag: str | Path) -> list[Path]:
    """The MCAP files of a bag, in split order (from metadata.yaml, else by index)."""
    bag = Path(bag)
    if (bag / 'metadata.yaml').is_file():
        return [bag / p for p in read_metadata(bag)['relative_file_paths']]
    files = sorted(bag.glob('*.mcap'), key=lambda p: int(re.findall(r'(\d+)\.mcap$', p.name)[0]
                                                         if re.search(r'\d+\.mcap$', p.name)
                                                         else -1))
    if not files:
        raise BagError(f'{bag} holds no .mcap files')
    return files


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
    for path in bag_files(bag):
        try:
            with open(path, 'rb') as stream:
                for schema, channel, message in make_reader(stream).iter_messages(topics=[name]):
                    found = True
                    fmt = _NUMERIC.get(schema.name)
                    if fmt is None:
                        raise BagError(f'{name} in {bag} is {schema.name}, not a single number')
                    endian = '<' if message.data[1] == 1 else '>'
                    times.append(message.log_time)
                    values.append(struct.unpack_from(endian + fmt, message.data, 4)[0])
                    del channel
        except (McapError, struct.error, OSError) as exc:
            raise BagError(f'{path} cannot be read ({exc}); try recover_bag') from exc
    if not found:
        raise BagError(f'no messages on {name} in {bag}')
    order = np.argsort(np.asarray(times, dtype=np.int64), kind='stable')
    return TopicData(name, np.asarray(times, dtype=np.int64)[order],
                     np.asarray(values, dtype=float)[order])
