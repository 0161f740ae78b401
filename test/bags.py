"""Independent bag readers for the tests: rosbags and mcap + mcap-ros2-support."""
from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader


def rosbags_messages(bag: Path) -> dict[str, list]:
    """Every message, decoded with the definitions stored in the bag itself."""
    out: dict[str, list] = {}
    with AnyReader([Path(bag)]) as reader:
        for connection, timestamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (timestamp, reader.deserialize(raw, connection.msgtype)))
    return out


def mcap_messages(path: Path) -> dict[str, list]:
    """Every message of one MCAP file, decoded by mcap-ros2-support from its schema text."""
    out: dict[str, list] = {}
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out
