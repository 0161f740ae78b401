"""Test isolation: a DDS domain of this session's own, discovery on localhost only."""
from __future__ import annotations

import os

# Set before rclpy is imported anywhere, and inherited by node subprocesses.
os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 200)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('AMENT_PREFIX_PATH', os.environ.get('VIRTUAL_ENV', ''))
