"""Test isolation: a DDS domain of this session's own, discovery on localhost only."""
from __future__ import annotations

import os

from piezo_ros.testing.domains import DomainLease

# Held for the session, from the same locks as the sim fixture's domains: a sample user
# session that pytester starts, or a parallel run, never lands on this one. Set before
# rclpy is imported anywhere, and inherited by node subprocesses.
SESSION_DOMAIN = DomainLease.acquire()
os.environ['ROS_DOMAIN_ID'] = str(SESSION_DOMAIN.domain_id)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('AMENT_PREFIX_PATH', os.environ.get('VIRTUAL_ENV', ''))
