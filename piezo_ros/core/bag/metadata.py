"""rosbag2 metadata.yaml (version 8, as Jazzy writes it), assembled in one place."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

VERSION = 8
ROS_DISTRO = 'jazzy'


@dataclass
class TopicInfo:
    """A recorded topic: name, type, QoS (rosbag2 YAML string), type hash and message count."""

    name: str
    type: str
    offered_qos_profiles: str = ''
    type_description_hash: str = ''
    message_count: int = 0


@dataclass
class FileInfo:
    """One storage file of the bag."""

    path: str
    start_ns: int = 0
    end_ns: int = 0
    message_count: int = 0


@dataclass
class BagInfo:
    """Everything metadata.yaml says about a bag."""

    topics: dict[str, TopicInfo] = field(default_factory=dict)
    files: list[FileInfo] = field(default_factory=list)
    compression_format: str = ''
    custom_data: dict[str, str] = field(default_factory=dict)

    def as_yaml(self) -> str:
        """The metadata.yaml text."""
        return yaml.safe_dump({'rosbag2_bagfile_information': self.as_dict()}, sort_keys=False)

    def as_dict(self) -> dict:
        """The contents of rosbag2_bagfile_information."""
        counted = [f for f in self.files if f.message_count]
        start = min((f.start_ns for f in counted), default=0)
        end = max((f.end_ns for f in counted), default=0)
        return {
            'version': VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': end - start},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(t.message_count for t in self.topics.values()),
            'topics_with_message_count': [
                {'topic_metadata': {'name': t.name, 'type': t.type,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': t.offered_qos_profiles,
                                    'type_description_hash': t.type_description_hash},
                 'message_count': t.message_count} for t in self.topics.values()],
            # chunk compression inside MCAP is storage-level, which rosbag2 records as none here
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f.path for f in self.files],
            'files': [{'path': f.path,
                       'starting_time': {'nanoseconds_since_epoch': f.start_ns},
                       'duration': {'nanoseconds': f.end_ns - f.start_ns},
                       'message_count': f.message_count} for f in self.files],
            'custom_data': self.custom_data or None,
            'ros_distro': ROS_DISTRO,
        }

    def write(self, directory: Path, in_place_if_full: bool = False) -> None:
        """Write metadata.yaml atomically (a reader never sees half a file).

        Args:
            directory: The bag directory.
            in_place_if_full: Where the disk has no room for a second copy, overwrite the
                file in place (its blocks are reused) rather than fail.
        """
        tmp = directory / 'metadata.yaml.tmp'
        text = self.as_yaml()
        try:
            tmp.write_text(text)
            os.replace(tmp, directory / 'metadata.yaml')
        except OSError:
            tmp.unlink(missing_ok=True)
            if not in_place_if_full:
                raise
            with open(directory / 'metadata.yaml', 'r+' if (directory / 'metadata.yaml')
                      .exists() else 'w') as f:
                f.write(text)
                f.truncate()


def qos_yaml(profiles: list[dict]) -> str:
    """rosbag2's offered_qos_profiles string for a list of QoS dicts."""
    return yaml.safe_dump(profiles, sort_keys=False).strip() if profiles else ''
