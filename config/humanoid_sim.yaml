# ROS 2 parameters of the `humanoid_sim` node (executable `humanoid_sim_node`, issue 23) and of the mpc
# node that walks it: the G1 body in MuJoCo (docs/humanoid_node.md). One file for both nodes:
#   ros2 run lipm_mpc_ros humanoid_sim_node --ros-args --params-file <this file>
#   ros2 run lipm_mpc_ros mpc_node --ros-args --params-file <this file>
# Every parameter with its unit and range: `ros2 param describe /humanoid_sim <name>`.
humanoid_sim:
  ros__parameters:
    use_sim_time: true             # the node owns /clock (lockstep); its own clock follows it
    robot: g1                      # config/robots/<name>.yaml (g1, talos) or a preset YAML; chosen at start
    initial_com_x: 0.0             # m, centre of the stance the body stands in at start
    initial_com_y: 0.0             # m
    # Measurements on com_state / zmp_measured: the whole-body CoM and velocity, the CoP of the contact forces.
    latency: 0.0                   # s, age of each measurement (stamped with its measurement time)
    position_noise: 0.0            # m
    velocity_noise: 0.0            # m/s
    zmp_noise: 0.0                 # m
    seed: 0
    # Without commands: past command_timeout of simulated time without a fresh jerk_command the body
    # balances on its own (DCM feedback on its reference pendulum, around it the stabilizer and the IK),
    # and without a fresh walking_trajectory its feet stay down once on the ground.
    command_timeout: 0.05          # s (0: hold the last jerk and trajectory forever)
    balance_dcm_gain: 2.0          # 1/s
    balance_zmp_gain: 50.0         # 1/s
    balance_margin: 0.01           # m
    # Lockstep (always): /clock steps by lockstep_period once the jerk_command answering the latest
    # com_state (and that tick's walking_trajectory) has arrived.
    lockstep_period: 0.01          # s, = the mpc node's control_period
    lockstep_timeout: 1.0          # s of wall clock before a step goes on without its command
    lockstep_start: 100.0          # s, simulated time at start
    lockstep_pause_at: 0.0         # s, hold the simulation once its time reaches it (0: never)
    video: ""                      # MP4 path of the body's video (empty: none; MUJOCO_GL=egl headless)

# The mpc node with the G1's controller settings (config/robots/g1.yaml: its sole, CoM height and controller
# section; humanoid_sim_node.mpc_parameters("g1") gives the same).
lipm_mpc:
  ros__parameters:
    use_sim_time: true
    solver_time_budget: 1.0        # s: lockstep does not stop the wall clock; a loaded machine must not change the walk
    com_height: 0.66
    foot_length: 0.1752
    foot_width: 0.075
    zmp_margin: 0.015
    swing_height: 0.04
    reference_blend: 5.0           # 1/s: the mpc node plans from its own reference pulled towards com_state
    dcm_handover: 1.0              # the DCM error the soles cannot hold goes to that reference at once
    weight_footstep: 0.1           # 1/m²: a footstep moves more readily than the planned ZMP leaves its reference
    step_reach_length: 0.454       # m: where the legs can put a footstep (config/robots/g1.yaml step_reach)
    max_step_width: 0.438          # m
    com_reach_length: 0.216        # m
    com_reach_width: 0.219         # m
