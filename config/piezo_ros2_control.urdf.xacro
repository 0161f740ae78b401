<?xml version="1.0"?>
<!-- The piezo stage as the hardware of a ros2_control graph, through topic_based_ros2_control.

     TopicBasedSystem reads the stage's joint_states (position x [m], velocity [m/s], effort =
     applied voltage [V]) with SensorDataQoS and writes its commands to joint_commands
     (reliable, depth 1) as a sensor_msgs/JointState naming every joint: here an effort
     command interface, which the stage takes as volts (the drive voltage is this actuator's
     effort variable). In servo mode (piezo_stage servo:=true) use a position command
     interface instead: targets in metres.

     trigger_joint_command_threshold is -1: TopicBasedSystem publishes only when the sum of
     |position state| - |position command| exceeds it (1e-5 by default). With an effort
     command the position command stays 0, and micrometre positions never reach 1e-5 m,
     so with the default no command would ever be sent; -1 sends every cycle.

     Joint names must match the stage's joint_names (here x, y, z:
     piezo_stage -ros-args -p "joint_names:=['x', 'y', 'z']"). -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="piezo_stage">
  <xacro:macro name="piezo_joint" params="name">
    <joint name="${name}">
      <command_interface name="effort">
        <param name="min">-30.0</param>
        <param name="max">150.0</param>
      </command_interface>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
      <state_interface name="effort"/>
    </joint>
  </xacro:macro>

  <ros2_control name="piezo_stage" type="system">
    <hardware>
      <plugin>topic_based_ros2_control/TopicBasedSystem</plugin>
      <param name="joint_commands_topic">joint_commands</param>
      <param name="joint_states_topic">joint_states</param>
      <param name="trigger_joint_command_threshold">-1</param>
    </hardware>
    <xacro:piezo_joint name="x"/>
    <xacro:piezo_joint name="y"/>
    <xacro:piezo_joint name="z"/>
  </ros2_control>
</robot>
