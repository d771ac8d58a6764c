# ROS 2 parameters of the `lipm_mpc` node (executable `mpc_node`).
# Use: ros2 run lipm_mpc_ros mpc_node --ros-args --params-file <this file>
lipm_mpc:
  ros__parameters: {}
  # filled in by the core engineer
