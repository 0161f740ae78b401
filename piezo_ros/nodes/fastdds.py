"""The Fast DDS profiles of the node executables, unless the user gives one of their own.

Every participant announces itself every 0.1 s (Fast DDS's default is 3 s): a participant
that joins later, a `ros2 topic pub` or a user's controller, sends its first announcements
at once, and where the host loses or races them it is discovered only at one of the others'
next announcements or at its own, 3 s later; meanwhile what it publishes reaches nobody.
Fast DDS reads the file once, when the process's first participant is created.
"""
from __future__ import annotations

import os
from pathlib import Path

NODES = Path(__file__).with_name('fastdds_nodes.xml')
# the same participant, and readers that hold at most 1000 messages each (see recorder.py)
RECORDER = Path(__file__).with_name('recorder_fastdds.xml')
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def use_profile(path: Path, environ=os.environ) -> bool:
    """Have Fast DDS read the profiles file at path in this process, unless the middleware is
    another or the user set a profiles file of their own; returns whether it will."""
    fastdds = environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp').startswith('rmw_fastrtps')
    if not fastdds or any(environ.get(k) for k in PROFILE_VARIABLES):
        return False
    environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(path)
    return True
