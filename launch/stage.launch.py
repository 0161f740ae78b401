"""The stage alone: `ros2 launch piezo_ros stage.launch.py [params_file:=...] [rate_hz:=...]`."""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file', description='a piezo_stage parameter file (piezo_identify writes one)',
            default_value=PathJoinSubstitution([FindPackageShare('piezo_ros'), 'config',
                                                'paper_table1.yaml'])),
        DeclareLaunchArgument('rate_hz', default_value='1000.0',
                              description='model step and publish rate [Hz]'),
        Node(package='piezo_ros', executable='piezo_stage', output='screen',
             parameters=[LaunchConfiguration('params_file'),
                         {'rate_hz': ParameterValue(LaunchConfiguration('rate_hz'),
                                                    value_type=float)}]),
    ])
