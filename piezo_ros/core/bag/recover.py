"""Recovering a killed or damaged recording: every chunk whose CRC holds, into a new bag."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema

from piezo_ros.core.bag.reader import intact_records, source_files
from piezo_ros.core.bag.writer import BagWriter


@dataclass
class Recovery:
    """What recovery kept and left out.

    Attributes:
        counts: Messages recovered per topic.
        skipped: One line per chunk left out (file, offset, why).
        cut: The files whose end was cut (no summary: a killed writer's last file).
    """

    counts: dict[str, int] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    cut: list[str] = field(default_factory=list)


def recover_bag(src: str | Path, dst: str | Path, compression: str = 'zstd') -> Recovery:
    """Copy every message of every intact chunk of src into a new, indexed bag at dst.

    The source is only read, never changed, and checked before dst is created. Each
    chunk's CRC is checked: a damaged chunk (a flipped byte, a broken zstd frame) is
    skipped and reported, and reading goes on with the next record; a cut end ends
    the file. A garbage or missing metadata.yaml does not matter: the .mcap files are
    found by name.

    Raises:
        BagError: If src is missing, holds no MCAP file or is not one, or dst exists.
    """
    files = source_files(src)
    out = Recovery()
    with BagWriter(dst, compression=compression) as writer:
        for path in files:
            _copy_file(path, writer, out)
        out.counts = writer.counts
    return out


def _copy_file(path: Path, writer: BagWriter, out: Recovery) -> None:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for record, _end in intact_records(path, out.skipped, out.cut):
        _copy(record, schemas, channels, writer)


def _copy(record, schemas: dict[int, Schema], channels: dict[int, Channel],
          out: BagWriter) -> None:
    if isinstance(record, Schema):
        schemas[record.id] = record
    elif isinstance(record, Channel):
        channels[record.id] = record
        schema = schemas.get(record.schema_id)
        out.add_topic(record.topic, schema.name if schema else '',
                      schema.data.decode() if schema else '',
                      record.metadata.get('offered_qos_profiles', ''),
                      record.metadata.get('topic_type_hash', ''))
    elif isinstance(record, Message):
        channel = channels.get(record.channel_id)
        if channel is not None:
            out.write(channel.topic, record.data, record.log_time, record.publish_time)
    elif isinstance(record, Metadata) and record.name != 'rosbag2':
        out.add_metadata(record.name, record.metadata)
