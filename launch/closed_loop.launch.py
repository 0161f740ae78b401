"""The open-loop stage and piezo_controller closing the loop on joint_states:
`ros2 launch piezo_ros closed_loop.launch.py`, then send position targets [m], e.g.
`ros2 topic pub -w 1 --once position std_msgs/msg/Float64 "{data: 2.0e-05}"`."""
from launch import LaunchDescription
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        Node(package='piezo_ros', executable='piezo_stage', output='screen'),
        Node(package='piezo_ros', executable='piezo_controller', output='screen',
             parameters=[{'feedforward': True}]),
    ])
