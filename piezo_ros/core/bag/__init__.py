"""rosbag2-compatible MCAP bags: writing, reading numbers back, recovering killed bags."""
from __future__ import annotations

from piezo_ros.core.bag.background import BackgroundWriter
from piezo_ros.core.bag.errors import BagError
from piezo_ros.core.bag.msgdefs import message_definition
from piezo_ros.core.bag.reader import (JointStates, TopicData, bag_files, read_joint_states,
                                       read_metadata, read_topic)
from piezo_ros.core.bag.recover import recover_bag
from piezo_ros.core.bag.writer import BagWriter

__all__ = ['BackgroundWriter', 'BagError', 'BagWriter', 'JointStates', 'TopicData', 'bag_files',
           'message_definition', 'read_joint_states', 'read_metadata', 'read_topic',
           'recover_bag']
