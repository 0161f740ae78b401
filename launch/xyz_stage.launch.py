"""A three-joint stage (x, y, z) with an alpha of its own per joint:
`ros2 launch piezo_ros xyz_stage.launch.py`; drive it on voltage_commands (three values)."""
from launch import LaunchDescription
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        Node(package='piezo_ros', executable='piezo_stage', output='screen',
             parameters=[{'joint_names': ['x', 'y', 'z'], 'alpha': [0.30, 0.38, 0.46]}]),
    ])
