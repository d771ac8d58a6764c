# ROS 2 parameters of the `footstep_plan_publisher` node (executable `footstep_plan_publisher`).
# Use: ros2 run lipm_mpc_ros footstep_plan_publisher --ros-args --params-file <this file>
footstep_plan_publisher:
  ros__parameters: {}
  # filled in by the core engineer
