"""rosbag2-compatible MCAP bags: writing, reading numbers back, recovering killed bags.

The names below are imported on first use (PEP 562): a node that only needs BagError (every
executable, through nodes/spin.py) does not load the mcap writer, 0.1 s of its start-up.
"""
from __future__ import annotations

from importlib import import_module

_MODULE_OF = {'BackgroundWriter': 'background', 'BagError': 'errors', 'BagWriter': 'writer',
              'JointStates': 'reader', 'TopicData': 'reader', 'bag_files': 'reader',
              'message_definition': 'msgdefs', 'read_joint_states': 'reader',
              'read_metadata': 'reader', 'read_topic': 'reader', 'recover_bag': 'recover',
              'unreadable': 'reader'}
__all__ = sorted(_MODULE_OF)


def __getattr__(name: str):
    if name not in _MODULE_OF:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(import_module(f'{__name__}.{_MODULE_OF[name]}'), name)
    globals()[name] = value  # found directly from now on
    return value
