# ROS 2 parameters of the `fake_robot` node (executable `fake_robot_node`): the defaults.
# Use: ros2 run lipm_mpc_ros fake_robot_node --ros-args --params-file <this file>
# Every parameter with its unit and range: `ros2 param describe /fake_robot <name>`.
fake_robot:
  ros__parameters:
    # The robot (TRUE model: the controller may assume another).
    com_height: 0.8                # m
    # Feet: physical, moved only along walking_trajectory, continuously; the support polygon is the
    # soles on the ground (true size). A commanded move faster than max_foot_speed (a teleport), or one
    # that moves a foot on the ground, is a fault (foot_jumps, ERROR) and the foot does not jump.
    foot_length: 0.2               # m
    foot_width: 0.1                # m
    max_foot_speed: 3.0            # m/s
    initial_com_x: 0.0             # m, at rest at start
    initial_com_y: 0.0             # m
    # Integration and measurements.
    integration_period: 0.001      # s, longest exact-integration step (balance checked at each)
    state_period: 0.01             # s, com_state / zmp_measured / true_zmp (not used in lockstep)
    latency: 0.0                   # s, age of each measurement
    position_noise: 0.0            # m
    velocity_noise: 0.0            # m/s
    zmp_noise: 0.0                 # m
    seed: 0
    # Without commands: past command_timeout without a fresh jerk_command the robot balances on its
    # own (DCM feedback), and without a fresh walking_trajectory its feet stay down once on the ground;
    # 0 holds the last jerk and trajectory forever (an unprotected robot).
    command_timeout: 0.05          # s
    balance_dcm_gain: 2.0          # 1/s
    balance_zmp_gain: 50.0         # 1/s
    balance_margin: 0.01           # m
    # Past this distance of the true DCM outside the soles on the ground the robot has fallen: it lies
    # still (commands ignored, ERROR fell for good) until the node restarts.
    fall_distance: 100.0           # m
    # Wall clock: the simulation runs this far behind the node clock, so that a command takes effect at
    # the instant it was sent however late this process gets to it (within the delay); the measurements
    # are stamped with their simulated time (that much older when published).
    simulation_delay: 0.04         # s
    # Lockstep: the robot owns simulated time (/clock) and steps it by lockstep_period once the
    # jerk_command answering its latest com_state (and that tick's walking_trajectory) has arrived.
    # Run both nodes with use_sim_time:=true.
    lockstep: false
    lockstep_period: 0.01          # s, = the mpc node's control_period
    lockstep_timeout: 1.0          # s of wall clock before a step goes on without its command
    lockstep_start: 100.0          # s, simulated time at start
    lockstep_pause_at: 0.0         # s, hold the simulation once its time reaches it (0: never)
    realtime_priority: 50          # SCHED_FIFO priority of the process (every thread) on the wall clock, 0: the normal scheduler
