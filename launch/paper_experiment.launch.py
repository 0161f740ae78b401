"""One of the paper's triangles through stage, recorder and waveform, ending when the
waveform is done (the recorder closes its bag on the shutdown):
`ros2 launch piezo_ros paper_experiment.launch.py amplitude:=100 cycles:=5 output:=runs/t100`.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    waveform = Node(
        package='piezo_ros', executable='piezo_waveform', output='screen',
        parameters=[{'shape': 'triangle',
                     'amplitude': ParameterValue(LaunchConfiguration('amplitude'),
                                                 value_type=float),
                     'frequency_hz': 1.0,
                     'cycles': ParameterValue(LaunchConfiguration('cycles'), value_type=int),
                     'wait_for_subscribers': 2,  # the stage and the recorder
                     'exit_when_done': True}])
    return LaunchDescription([
        DeclareLaunchArgument('amplitude', default_value='100.0',
                              description="the triangle's peak [V]: the paper's 80, 90 or 100"),
        DeclareLaunchArgument('cycles', default_value='5', description='periods of 1 s'),
        DeclareLaunchArgument('output', default_value='',
                              description='bag directory to create (empty: runs/piezo_<time>)'),
        Node(package='piezo_ros', executable='piezo_stage', output='screen'),
        Node(package='piezo_ros', executable='piezo_recorder', output='screen',
             parameters=[{'output': LaunchConfiguration('output')}]),
        waveform,
        RegisterEventHandler(OnProcessExit(target_action=waveform, on_exit=[
            EmitEvent(event=Shutdown(reason='the waveform is done'))])),
    ])
