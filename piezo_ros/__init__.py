"""piezo_ros: a Bouc-Wen piezoelectric stack stage as a ROS 2 device."""
