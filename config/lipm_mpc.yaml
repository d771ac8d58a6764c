# ROS 2 parameters of the `lipm_mpc` node (executable `mpc_node`), at their defaults.
# Use: ros2 run lipm_mpc_ros mpc_node --ros-args --params-file <this file>
# The offline simulator reads the same file: simulate --plan PLAN.yaml --params <this file>
#
# Every field of lipm_mpc_ros.settings.ControllerSettings is listed with its
# default value (test/test_cli_simulate.py checks that loading this file gives
# ControllerSettings()); units in brackets. Floating-point parameters are
# always written with a decimal point so that ROS types them as doubles.
# Keyed `/**/lipm_mpc`: applies to a node named lipm_mpc in any namespace (e.g.
# `-r __ns:=/r1` for a second robot); a key `lipm_mpc:` would apply to /lipm_mpc only.
/**/lipm_mpc:
  ros__parameters:
    # Frames and feet.
    # Frame of the footstep plan, the CoM state and the commands.
    world_frame: odom
    # Foot names of the footstep plan messages for the left and right foot.
    left_foot_id: left
    right_foot_id: right
    # --- Timing and model.
    # [s] Period of the control loop: one MPC solve and command per tick. Range [0.0005, 0.1].
    control_period: 0.01
    # [s] Sampling period T of the MPC horizon (must be >= control_period). Range [0.001, 0.5].
    sampling_period: 0.1
    # Number N of MPC samples over the horizon. Range [1, 400].
    horizon_steps: 16
    # [m] Height h of the CoM in the controller's LIPM. Range [0.05, 5].
    com_height: 0.8
    # [m/s^2] Gravity g. Range [0.1, 30].
    gravity: 9.81
    # --- Feet and plan.
    # [m] Sole length (along the foot's yaw). Range [0.01, 1].
    foot_length: 0.2
    # [m] Sole width. Range [0.01, 1].
    foot_width: 0.1
    # [m] Safety margin kept between the planned ZMP and the edges of the support polygon whenever it can be kept. Range [0, 0.2].
    zmp_margin: 0.01
    # [m] Margin the MPC gives zmp_margin up to when keeping it is infeasible (a push); min(zmp_margin_min, zmp_margin) is used. Range [0, 0.2].
    zmp_margin_min: 0.002
    # [s] Duration of each double support after a touchdown. Range [0, 5].
    double_support_duration: 0.1
    # Longest footstep plan accepted. Range [2, 100000].
    max_plan_steps: 1000
    # [m] Largest distance accepted between consecutive footsteps. Range [0.01, 10].
    max_step_length: 0.6
    # --- Cost.
    # [1/m^2] Weight Q of the ZMP tracking error (per sample). Range [0, 1e+09].
    weight_zmp: 1.0
    # [s^2/m^2] Weight of the CoM velocity tracking error (per sample). Range [0, 1e+09].
    weight_com_velocity: 0.001
    # [1/m^2] Weight of the CoM position tracking error (per sample). Range [0, 1e+09].
    weight_com_position: 0.0
    # [s^6/m^2] Weight R of the CoM jerk (per sample). Range [1e-12, 1e+09].
    weight_jerk: 1.0e-06
    # [1/m^2] Weight P of the final DCM error to its reference (stability). Range [0, 1e+12].
    weight_terminal_dcm: 100.0
    # [1/m^2] Weight of the ZMP constraint violation (soft constraints keep the QP feasible). Range [1, 1e+12].
    weight_zmp_slack: 1000000.0
    # --- Bounds (0 disables).
    # [m/s^3] Bound on |jerk| per axis; 0 disables. Range [0, 1e+06].
    jerk_limit: 0.0
    # [m/s] Bound on |CoM velocity| per axis over the horizon; 0 disables. Range [0, 100].
    com_velocity_limit: 0.0
    # [m/s^2] Bound on |CoM acceleration| per axis over the horizon; 0 disables. Range [0, 1000].
    com_acceleration_limit: 0.0
    # --- Method and solver.
    # Controller: proxqp (constrained MPC), riccati (unconstrained DP), preview (Kajita 2003). One of: proxqp, riccati, preview.
    method: proxqp
    # QP solver of the proxqp method: proxqp (ProxQP, warm-started) or daqp (exact active set, optional package). One of: proxqp, daqp.
    solver: proxqp
    # Iteration budget of one QP solve. Range [1, 100000].
    solver_max_iterations: 200
    # Absolute accuracy of the QP solver (scaled problem). Range [1e-13, 0.01].
    solver_eps_abs: 1.0e-09
    # [s] Wall-time budget of one QP solve; past it the solve stops and a fallback is used. Range [1e-05, 60].
    solver_time_budget: 0.005
    # Preview control: weight Q_e of the integrated ZMP error. Range [1e-12, 1e+12].
    preview_weight_error: 1.0
    # Preview control: weight R of the jerk increment. Range [1e-15, 1e+12].
    preview_weight_input: 1.0e-06
    # --- Inputs.
    # [s] Age past which the CoM state is stale: the node goes on open loop on its own prediction. Range [0.001, 10].
    state_timeout: 0.1
    # [s] How long the walk goes on open loop on the node's own prediction once the state is stale (older than state_timeout); past it the walk stops at the footstep in progress (0: at once). Range [0, 10].
    max_open_loop: 1.0
    # [m] Largest distance between a com_state's position and the node's prediction for its time: a state farther (a simulator reset, a robot carried elsewhere) ends the plan and re-initializes the node (estimate, plan, solver warm start, feet); 0: never. A CoM moves millimetres between two states 10 ms apart, centimetres from the prediction through max_open_loop of dead reckoning. Range [0, 100].
    max_prediction_error: 0.1
    # [s] Longest time between two of the node's own ticks: after a longer gap (its process stalled, its executor held up) the robot went without commands (its own balance took over, its feet stayed down), so the walk is handled as after a deactivation: cut after the footstep in progress at the last tick, then re-checked against the robot at the first fresh state (continued, or stopped and the rest taken up); 0: never. Range [0, 10].
    max_tick_gap: 0.1
    # [s] Once the walk stopped for a lost state (max_open_loop) and its last touchdown is this far past (at once without a plan), the node stops commanding on dead reckoning: no jerk_command until a state comes back, so that the robot's own balance holds it; 0: command on dead reckoning forever. Range [0, 100].
    release_after: 1.0
    # SCHED_FIFO priority of the node's process, every thread of it, so that its loop runs ahead of other load on the machine (a robot's control computer runs it so: ros2_control asks 50 by default); 0: the normal scheduler. On the wall clock only: under simulated time (use_sim_time, the fake robot's lockstep) the process keeps the normal scheduler, its loop waits on the simulator. Needs root, CAP_SYS_NICE or an rtprio limit; refused: a warning and the normal scheduler. Range [0, 98].
    realtime_priority: 50
    # [s] Age past which a measured ZMP is no longer used to estimate the CoM acceleration. Range [0, 10].
    zmp_timeout: 0.05
    # [s] Largest stamp difference at which a measured ZMP counts as measured with a CoM state (the same instant); farther apart it is brought to the state's time through the commanded jerks. Range [0, 1].
    zmp_pairing_tolerance: 0.006
    # [s] Time constant of the CoM acceleration observer used without a measured ZMP: an acceleration error decays as exp(-t / acceleration_time_constant). Range [0.001, 10].
    acceleration_time_constant: 0.05
    # [s] Latency assumed at the start of a measurement stamped at its arrival (a zero stamp on com_state or zmp_measured; every measurement of simulate's robot): it is taken as measured this long before it arrived and predicted to the tick through the jerks commanded since. Below state_timeout. Range [0, 0.5].
    measurement_delay: 0.0
    # Identify the latency of measurements stamped at their arrival online, from measurement_delay on, within [0, max_measurement_delay]: the latency at which the measured CoM velocities follow the commanded jerks (lipm_mpc_ros.measurement_latency).
    estimate_measurement_delay: true
    # [s] Largest latency estimate_measurement_delay identifies; from measurement_delay to below state_timeout. Range [0, 0.5].
    max_measurement_delay: 0.08
    # [1/s] The MPC plans from its own reference pendulum (the state it planned from at the previous tick, advanced by its jerk), pulled towards the estimated CoM position and velocity by 1 - exp(-reference_blend dt) each tick, the acceleration staying the reference's (lipm_walking_controller's pattern generator; a body's stabilizer closes the fast loop on the measured DCM). 0: off, the MPC plans from the estimated state itself (the LIPM robot). A humanoid body: 5 (G1 walks from about 0, the MPC open loop on its reference, to 20, and falls from 50 on: the servos' lag closes through the MPC). Range [0, 1000].
    reference_blend: 0.0
    # With reference_blend and step_adjustment on: share of the DCM error the support polygon cannot hold (the estimated DCM minus the reference's, its component along the stance soles' heading beyond the room from the reference's ZMP to the polygon plus dcm_handover_deadband: the part that grows whatever the ZMP does) moved into the reference at once instead of through reference_blend: the reference's velocity moves by omega x it, so the stepping MPC sees a push in the tick it comes (G1's forward limit with stepping 0.458 -> 0.518 m/s). 0: off. Range [0, 1].
    dcm_handover: 0.0
    # The same as dcm_handover, across the stance soles' heading (0: off; G1 keeps it off: its early sideways catch step then left the stance leg beyond its reach). Range [0, 1].
    dcm_handover_lateral: 0.0
    # [m] DCM error left to the body's stabilizer beyond the support polygon's room (the polygon the MPC plans in, zmp_margin not taken off) before dcm_handover hands the rest over. A measured figure, not a geometric one: the stabilizer's desired ZMP stays inside that polygon too, and the real sole reaches past it (G1's toe is 33 mm past its cop_region). G1's forward limit with stepping (weight_footstep 20): 0 -> 0.418, 0.02 -> 0.518, 0.035 -> 0.458 m/s (0: the footsteps ran away on every mm of error once the reference's ZMP sat on the polygon's edge). Range [0, 0.5].
    dcm_handover_deadband: 0.02
    # --- Plan checks.
    # [m] Largest distance accepted between a new plan's initial stance and the feet the robot stands on (standing without a plan: between the stance's midpoint and the CoM). Range [0, 100].
    max_stance_offset: 0.05
    # What to do with a plan whose first lift-off is less than min_lift_off_lead ahead: shift it in time (only while the robot stands in its initial stance) or reject it. One of: shift, reject.
    late_plan: shift
    # [s] Least time from a plan's arrival to its first lift-off (the weight shift needs it). Range [0, 10].
    min_lift_off_lead: 0.5
    # --- Swing feet.
    # [m] Apex height of the swing-foot trajectories above the ground (0: the feet shuffle). Range [0, 0.5].
    swing_height: 0.05
    # [m/s] Horizontal speed above which a swing replanned for a moved footstep is reported (it is applied anyway). Range [0.01, 100].
    swing_max_speed: 2.0
    # --- Reactive stepping (lipm_mpc_ros.stepping_mpc).
    # Let the MPC move the (x, y) positions of the next footsteps to catch a push (method proxqp).
    step_adjustment: false
    # [s] A footstep touching down sooner than this from now no longer moves. Range [0, 10].
    step_adjustment_lock: 0.1
    # [m] Largest forward/backward distance of an adjusted footstep from the previous one, in the previous one's yaw frame. Range [0, 5].
    step_reach_length: 0.4
    # [m] Smallest sideways distance of an adjusted footstep from the previous one, towards its own side (no crossing). Range [0, 5].
    min_step_width: 0.12
    # [m] Largest sideways distance of an adjusted footstep from the previous one. Range [0, 5].
    max_step_width: 0.45
    # [m] Half-side of the box around its planned position (in its yaw frame) an adjusted footstep stays in. Range [0, 5].
    step_adjustment_range: 0.3
    # [m] Largest forward/backward distance of an adjusted footstep from the CoM at its touchdown (as the last tick planned it), in the footstep's yaw frame: the leg's reach (0: no limit). Range [0, 5].
    com_reach_length: 0.0
    # [m] Largest sideways distance of an adjusted footstep from the CoM at its touchdown (as the last tick planned it), towards its own side: the leg's reach (0: no limit). Range [0, 5].
    com_reach_width: 0.0
    # [1/m^2] Weight of an adjusted footstep's squared distance to its planned position. Range [1e-06, 1e+12].
    weight_footstep: 20.0
    # --- Walking on a velocity command (lipm_mpc_ros.velocity_command).
    # [m/s] Largest forward velocity command (linear x > 0, heading frame); beyond: clamped and counted. Range [0, 2].
    cmd_vel_max_forward: 0.35
    # [m/s] Largest backward velocity command (linear x < 0, heading frame); beyond: clamped and counted. Range [0, 2].
    cmd_vel_max_backward: 0.15
    # [m/s] Largest sideways velocity command (|linear y|, heading frame); beyond: clamped and counted. Range [0, 2].
    cmd_vel_max_lateral: 0.12
    # [rad/s] Largest turning command (|angular z|); beyond: clamped and counted. Range [0, 5].
    cmd_vel_max_yaw_rate: 0.5
    # [m/s^2] Rate limit of the forward command walked. Range [0.01, 100].
    cmd_vel_acceleration_x: 0.5
    # [m/s^2] Rate limit of the sideways command walked. Range [0.01, 100].
    cmd_vel_acceleration_y: 0.5
    # [rad/s^2] Rate limit of the turning command walked. Range [0.01, 100].
    cmd_vel_acceleration_yaw: 1.0
    # [s] Age past which the latest velocity command counts as zero (the robot stops on two feet). Range [0.01, 100].
    cmd_vel_timeout: 0.5
    # [s] Nominal step duration of a velocity walk: touchdown to touchdown (single support + double_support_duration; at least double_support_duration + 0.1 s is used). Range [0.2, 5].
    cmd_vel_step_duration: 0.8
    # [m] Nominal sideways distance between the soles' centres of a velocity walk (within [min_step_width, max_step_width] is used). Range [0.05, 2].
    cmd_vel_step_width: 0.2
    # [m] Largest forward/backward distance of a generated footstep from the previous one, in its yaw frame (and at most step_reach_length with step_adjustment). Range [0.01, 2].
    cmd_vel_max_step_length: 0.35
    # [rad] Largest turn of a generated footstep from the previous one. Range [0, 1.5].
    cmd_vel_max_step_yaw: 0.4
    # The mpc node's cmd_vel carries geometry_msgs/TwistStamped instead of geometry_msgs/Twist (as Nav2's enable_stamped_cmd_vel); read when the node is configured.
    cmd_vel_stamped: false
