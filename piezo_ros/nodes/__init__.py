"""Thin ROS 2 nodes over piezo_ros.core."""
