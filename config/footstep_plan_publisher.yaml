# ROS 2 parameters of the `footstep_plan_publisher` node (executable `footstep_plan_publisher`), at their defaults.
# Use: ros2 run lipm_mpc_ros footstep_plan_publisher --ros-args --params-file <this file>
# Units in brackets; names are the fields of PlanPublisherSettings (lipm_mpc_ros/ros/footstep_plan_publisher.py).
# Keyed `/**/footstep_plan_publisher`: applies in any namespace (e.g. `-r __ns:=/r1`).
/**/footstep_plan_publisher:
  ros__parameters:
    # Frame of the plan, and the foot names of its poses.
    world_frame: odom
    left_foot_id: left
    right_foot_id: right
    # Footstep plan YAML file (times from the plan's start); empty: a regular walk from the parameters below.
    plan_file: ""
    # Footsteps after the initial stance (the last one closes the feet).
    steps: 10
    # [m] Distance each footstep lands ahead of the previous one.
    step_length: 0.2
    # [m] Distance between the feet.
    step_width: 0.2
    # [rad] Heading change per footstep (positive: left).
    turn_per_step: 0.0
    # [m] Sideways displacement per footstep (positive: left).
    lateral_step: 0.0
    # [s] Duration of each single support.
    single_support_duration: 0.7
    # [s] Duration of each double support.
    double_support_duration: 0.1
    # [s] Time t_1 of the initial stance, to shift the weight.
    initial_stance_duration: 1.0
    # [m] x, y of the initial stance's midpoint (used until a com_state tells where the robot is, see start_from_robot).
    start_x: 0.0
    start_y: 0.0
    # [rad] Heading of the initial stance.
    start_yaw: 0.0
    # [s] Time from publication to the plan's start (its t = 0); room for discovery and latched delivery (measured 1.3-2.1 s).
    start_delay: 2.0
    # Start the regular walk under the robot's CoM (from com_state) once one has been received, instead of at start_x, start_y.
    start_from_robot: true
