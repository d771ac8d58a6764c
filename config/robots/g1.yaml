# Robot preset of the Unitree G1 (29 DoF, 33.3 kg) for `simulate --robot g1` (lipm_mpc_ros.body).
# The model: example-robot-data's URDF, read from the installed wheel (no network); the free joint, the
# servos, the box soles and the floor are added at load time (lipm_mpc_ros/body/model.py).
# Lengths in m, angles in rad, gains in N·m/rad and N·m·s/rad, armature in kg·m².
name: g1
model:
  urdf: g1_description/urdf/g1_29dof_rev_1_0.urdf   # in example-robot-data's robots/ folder
  base: pelvis
  torso: torso_link
  feet: {left: left_ankle_roll_link, right: right_ankle_roll_link}
sole:
  # The footprint of the foot's mesh (left_ankle_roll_link.STL: x -0.066..0.142, y ±0.038, bottom at
  # z = -0.0354 in the ankle-roll link's frame), as one box per foot.
  length: 0.208
  width: 0.075
  thickness: 0.01
  center: [0.038, 0.0, -0.0354]
  friction: 1.0
cop_region:
  # Where the ankles can hold the CoP under the body's weight (lipm_mpc_ros/body/preset.py CopRegion; the
  # model checks these edges, lipm_mpc_ros/body/model.py actuated_cop_region). A CoP d ahead of the ankle
  # pitch axis (x = 0 here) needs m g d of torque; the URDF limits the ankle pitch to 35 N·m and 32.66 kg
  # stand on it (33.34 kg less the ankle and foot links): d ≤ 35 / (32.66 · 9.81) = 0.1092 m, short of the
  # toe (0.142). Behind, the heel (-0.066) comes first; sideways the roll limit (35 N·m, 0.109 m) exceeds the
  # sole's half width. The controller plans its ZMP in this box (foot_length 0.1752, foot_width 0.075, the
  # footstep at its centre, x = 0.0216); MuJoCo's contact box is the whole sole above.
  pitch_joint: left_ankle_pitch_joint
  roll_joint: left_ankle_roll_joint
  x: [-0.066, 0.1092]
  y: [-0.0375, 0.0375]
step_reach:
  # Where the stepping MPC may put a footstep: from the previous one (StepReach) and from the CoM at its touchdown
  # (com_reach_rows). What the legs reach (lipm_mpc_ros/body/reach.py leg_reach, checked by the model): the
  # hip-to-sole chain within its URDF joint limits less 0.1 rad each (the stabilizer's max_foot_tilt), the pelvis
  # upright at the walk's CoM height, both soles flat: 0.4546 m forward or back, 0.4380 m between the soles,
  # 0.2165 m forward or back of the CoM and 0.2190 m out to the side (the ankle roll's 0.262 - 0.1 rad limits it).
  step_reach_length: 0.454
  max_step_width: 0.438
  com_reach_length: 0.216
  com_reach_width: 0.219
stance:
  com_height: 0.66       # CoM above the floor (straight legs: 0.70); the knees stay bent
  foot_spacing: 0.2      # between the sole centres (the hips are 0.237 m apart)
  posture:               # the IK's posture target (joints not named: 0)
    left_hip_pitch_joint: -0.25
    right_hip_pitch_joint: -0.25
    left_knee_joint: 0.5
    right_knee_joint: 0.5
    left_ankle_pitch_joint: -0.25
    right_ankle_pitch_joint: -0.25
    left_shoulder_roll_joint: 0.2
    right_shoulder_roll_joint: -0.2
    left_elbow_joint: 0.9
    right_elbow_joint: 0.9
servos:
  # First match wins. The IK's joint references are tracked stiffly: under the body's weight the legs deflect
  # a few mrad (kp 2000 gave 8 mrad at the stance hip, a 1 cm CoM error, and the walk fell); the torque is
  # clipped to each joint's URDF effort limit (hips 88/139, knees 139, ankles 35, waist 88/35, shoulders and
  # elbows 25, wrists 25/5 N·m). kd damps the body's modes (the references carry their velocities, so it
  # adds no lag). Armature: the reflected rotor inertia's order of magnitude for these actuators; it also
  # keeps the light links' servo modes slow enough for the 1 ms time step.
  - {joints: "hip_(pitch|yaw)_joint", kp: 5000.0, kd: 80.0, armature: 0.01}
  - {joints: "hip_roll_joint|knee_joint", kp: 5000.0, kd: 80.0, armature: 0.025}
  - {joints: "ankle_(pitch|roll)_joint", kp: 8000.0, kd: 80.0, armature: 0.0072}
  - {joints: "waist_", kp: 2000.0, kd: 50.0, armature: 0.0072}
  - {joints: "shoulder_|elbow_", kp: 300.0, kd: 10.0, armature: 0.0036}
  - {joints: "wrist_", kp: 50.0, kd: 2.0, armature: 0.0036}
simulation:
  timestep: 0.001        # MuJoCo's step; the controller ticks every control_period (10 ms)
  contact_time_constant: 0.002   # the soles' contact softness (MuJoCo solref, s); at least 2 time steps
controller:              # ControllerSettings of a robot this size (foot size and com_height come from above)
  swing_height: 0.04
  zmp_margin: 0.015
  reference_blend: 5.0   # 1/s: the MPC plans from its own reference pulled towards the measured body (issue 23)
  # With stepping, the DCM error the soles cannot hold (beyond the polygon's room and dcm_handover_deadband, 0.02 m)
  # goes to the MPC's reference at once, along the soles' heading (forward limit with stepping 0.458 -> 0.518 m/s).
  # Not across it: the early sideways catch step then left the stance leg beyond its reach (0.325 -> 0.225 m/s).
  dcm_handover: 1.0
  # With stepping, a footstep moves more readily than the planned ZMP leaves its reference: at the package's 20 /m²
  # the stepping QP caught a push by holding the planned ZMP on the polygon's edge (the ankle's limit: the body's
  # stabilizer then has no room left) and moving the swinging footstep little (G1 turning, 0.45 m/s forward: 17 mm,
  # then the next one 0.38 m, and a fall). With stepping, by weight (20, 5, 1, 0.5, 0.1 /m²): G1 turning forward
  # 0.424, 0.425, 0.497, 0.508, 0.528 m/s (docs/humanoid_body.md, session 11).
  weight_footstep: 0.1
stabilizer:              # StabilizerSettings (lipm_mpc_ros/body/stabilizer.py): the defaults are G1's, and
  # a descending swing foot stays clear of the floor until it is over its footstep, moved or not (a footstep moved
  # late by a push is reached in the air: 0.19 -> 0.33 m/s lateral with stepping). It used to make the outward push
  # of test/test_body_walk.py fall, on a closing step beyond the leg's reach: step_reach's com_reach keeps it in.
  landing_clearance: 0.5
  # A landed foot's swing offset (swing_tracking: the IK's sole minus the real one, low-passed while it swings) goes
  # in height within 0.1 s, not swing_release's 0.2: the floor now sets the sole's height, and an offset left above
  # it holds the landed sole off its load. Walking backward pushed 0.49 m/s against the walk, G1's catch step, turned
  # round at speed, landed with its target 5 mm up: the sole bore 0 N for 60 ms of its double support, the CoP
  # stayed on the old stance and the DCM ran 6 cm sideways (a fall). Horizontally it keeps 0.2 s (released within
  # 0.05 s there too, fixed footsteps pushed 0.42 m/s forward fell); 0.05 in height lost the 0.5 m/s forward push of
  # walk_and_stop at weight_footstep 20. Backward with stepping: docs/humanoid_body.md, session 12.
  swing_release_height: 0.1
whole_body: {}           # WholeBodySettings (lipm_mpc_ros/body/whole_body.py)
