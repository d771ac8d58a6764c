# Robot preset of the PAL Robotics TALOS (reduced model: 32 actuated joints, 90 kg, 1.75 m) for
# `simulate --robot talos` (lipm_mpc_ros.body). The model: example-robot-data's talos_reduced.urdf, read from
# the installed wheel (no network); the free joint, the servos, the box soles and the floor are added at load
# time (lipm_mpc_ros/body/model.py). Lengths in m, angles in rad, gains in N·m/rad and N·m·s/rad, armature
# in kg·m².
name: talos
model:
  urdf: talos_data/robots/talos_reduced.urdf   # in example-robot-data's robots/ folder
  base: base_link
  torso: torso_2_link
  feet: {left: leg_left_6_link, right: leg_right_6_link}
sole:
  # The footprint of the foot's mesh (ankle_X_lo_res.stl: x -0.110..0.099, y ±0.062 at its bottom,
  # z = -0.107 in the ankle-roll link's frame: the URDF's sole frame), as one box per foot.
  length: 0.21
  width: 0.124
  thickness: 0.01
  center: [-0.005, 0.0, -0.1074]
  friction: 1.0
cop_region:
  # Where the ankles can hold the CoP under the body's weight (lipm_mpc_ros/body/preset.py CopRegion; the
  # model checks these edges, lipm_mpc_ros/body/model.py actuated_cop_region): the ankle pitch (160 N·m) holds
  # it within 160 / (87.42 kg · 9.81) = 0.187 m of its axis, the roll (100 N·m) within 0.115 m: both beyond
  # the sole's edges, so the controller plans on the whole sole.
  pitch_joint: leg_left_5_joint
  roll_joint: leg_left_6_joint
  x: [-0.11, 0.1]
  y: [-0.062, 0.062]
step_reach:
  # Where the stepping MPC may put a footstep (as config/robots/g1.yaml; lipm_mpc_ros/body/reach.py, checked by the
  # model): 0.6870 m forward or back, 0.7252 m between the soles, 0.3118 m forward or back of the CoM and 0.3626 m
  # out to the side, with 0.1 rad of each leg joint's range kept for the stabilizer's foot tilt.
  step_reach_length: 0.687
  max_step_width: 0.725
  com_reach_length: 0.311
  com_reach_width: 0.362
stance:
  com_height: 0.85       # CoM above the floor; the knees stay bent
  foot_spacing: 0.2      # between the sole centres (the hips are 0.17 m apart)
  posture:               # the IK's posture target (joints not named: 0)
    leg_left_3_joint: -0.35
    leg_right_3_joint: -0.35
    leg_left_4_joint: 0.7
    leg_right_4_joint: 0.7
    leg_left_5_joint: -0.35
    leg_right_5_joint: -0.35
    arm_left_2_joint: 0.2
    arm_right_2_joint: -0.2
    arm_left_4_joint: -0.6
    arm_right_4_joint: -0.6
servos:
  # First match wins. Scaled from G1's (33 kg) to a 90 kg body: the legs' stiffness about 40 × m g h (the
  # servos then deflect a few mrad under the body's weight); the torque is clipped to each joint's URDF
  # effort limit (hips 100/160, knees 300, ankles 160/100, torso 78 N·m, arms 3-45 N·m).
  - {joints: "leg_.*_[123]_joint", kp: 20000.0, kd: 300.0, armature: 0.05}
  - {joints: "leg_.*_4_joint", kp: 20000.0, kd: 300.0, armature: 0.05}
  - {joints: "leg_.*_[56]_joint", kp: 30000.0, kd: 300.0, armature: 0.05}
  - {joints: "torso_", kp: 10000.0, kd: 200.0, armature: 0.05}
  - {joints: "arm_.*_[1234]_joint", kp: 1000.0, kd: 30.0, armature: 0.02}
  - {joints: "arm_|head_", kp: 100.0, kd: 5.0, armature: 0.01}
  - {joints: "gripper_", kp: 20.0, kd: 1.0, armature: 0.005}
simulation:
  timestep: 0.001        # MuJoCo's step; the controller ticks every control_period (10 ms)
  contact_time_constant: 0.002   # the soles' contact softness (MuJoCo solref, s); at least 2 time steps
controller:              # ControllerSettings of a robot this size (foot size and com_height come from above)
  swing_height: 0.05
  zmp_margin: 0.015
  reference_blend: 5.0   # 1/s: the MPC plans from its own reference pulled towards the measured body (issue 23)
  # With stepping, the DCM error the soles cannot hold goes to the MPC's reference at once (as G1's), along the
  # soles' heading and across it. TALOS plans on its whole sole (cop_region above), so the stabilizer has almost
  # no room past the MPC's polygon: a deadband of 7.5 mm, not G1's 20 (G1's toe is 33 mm past its cop_region).
  # Lateral limit with stepping by deadband (bench humanoid): 0 -> 0.328, 0.005 -> 0.410, 0.0075 -> 0.427,
  # 0.01 -> 0.377, 0.02 -> 0.328 m/s (0.295 without the handover); forward 0.485 -> 0.612 m/s
  # (docs/humanoid_body.md has the table).
  dcm_handover: 1.0
  dcm_handover_lateral: 1.0
  dcm_handover_deadband: 0.0075
  # A footstep moves more readily than the planned ZMP leaves its reference (as G1's, whose preset says why): with
  # stepping on the turning plan, forward 0.503 -> 0.612 and lateral 0.344 -> 0.447 m/s against the package's 20 /m².
  weight_footstep: 0.1
stabilizer:              # StabilizerSettings (lipm_mpc_ros/body/stabilizer.py), for TALOS's stiffer servos:
  ankle_admittance: 0.001        # x the ankles' 30000 N·m/rad: 30 rad/s (G1's 0.002 made 60: the CoP rang to the edge)
  force_difference_gain: 3.0e-5  # the legs are stiffer than G1's: fewer mm per N
  # As G1's: a descending swing foot stays clear of the floor until it is over its footstep. Without it, on the
  # backward plan pushed 0.43 m/s along x (against the walk), the catch step moved +0.19 m 0.2 s before touchdown,
  # the sole touched the floor 8 cm short and the controller planned on a sole that was not there: a fall. With it,
  # backward along x with stepping 0.391 -> 0.586 m/s; the other plans' limits within one bisection step
  # (docs/humanoid_body.md, session 11).
  landing_clearance: 0.5
whole_body: {}           # WholeBodySettings (lipm_mpc_ros/body/whole_body.py)
