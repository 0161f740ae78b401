"""Recover the readable part of a bag whose writer was killed (no summary, a cut chunk)."""
from __future__ import annotations

import struct
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from piezo_ros.core.bag.reader import bag_files
from piezo_ros.core.bag.writer import BagWriter


def recover_bag(src: str | Path, dst: str | Path, compression: str = 'zstd') -> dict[str, int]:
    """Copy every message of every complete chunk of src into a new, indexed bag at dst.

    The source is only read, never changed. Records are read in file order up to
    the first damaged or missing byte; the messages of chunks before it are kept.

    Returns:
        Messages recovered per topic.

    Raises:
        BagError: If dst exists or src has no MCAP files.
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with BagWriter(dst, compression=compression) as out:
        for path in bag_files(src) if Path(src).is_dir() else [Path(src)]:
            if not path.is_file():
                continue
            with open(path, 'rb') as stream:
                try:
                    for record in StreamReader(stream, emit_chunks=False).records:
                        _copy(record, schemas, channels, out)
                except (McapError, EOFError, ValueError, OSError, struct.error):
                    pass  # the cut end of a killed writer's (or a full disk's) last file
            schemas.clear()
            channels.clear()
        return out.counts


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
