# ROS 2 parameters of the `fake_robot` node (executable `fake_robot_node`).
# Use: ros2 run lipm_mpc_ros fake_robot_node --ros-args --params-file <this file>
fake_robot:
  ros__parameters: {}
  # filled in by the core engineer
