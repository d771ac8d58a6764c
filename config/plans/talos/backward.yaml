# Footstep plan for the PAL TALOS (config/robots/talos.yaml): 8 footsteps backwards, 0.12 m each; the last one closes beside the previous one
#
# Format and timing model as config/plans/straight.yaml: steps[0] (right) and steps[1] (left) are the
# initial stance, t_0 = 0.0 and t_1 = 1.0 (1 s to shift the weight); every later step lands 0.8 s after
# the previous one (0.1 s double support + 0.7 s single support); the robot ends standing on the last
# two footsteps. Sized for TALOS (1.75 m, legs about 0.85 m, soles 0.21 x 0.124 m): steps of 0.12 m back, feet 0.2 m apart. Walk it with
#   simulate --robot talos --plan config/plans/talos/backward.yaml

steps:
  - {foot: right, x: 0, y: -0.1, yaw: 0, t: 0}
  - {foot: left,  x: 0, y: 0.1, yaw: 0, t: 1}
  - {foot: right, x: -0.12, y: -0.1, yaw: 0, t: 1.8}
  - {foot: left,  x: -0.24, y: 0.1, yaw: 0, t: 2.6}
  - {foot: right, x: -0.36, y: -0.1, yaw: 0, t: 3.4}
  - {foot: left,  x: -0.48, y: 0.1, yaw: 0, t: 4.2}
  - {foot: right, x: -0.6, y: -0.1, yaw: 0, t: 5}
  - {foot: left,  x: -0.72, y: 0.1, yaw: 0, t: 5.8}
  - {foot: right, x: -0.84, y: -0.1, yaw: 0, t: 6.6}
  - {foot: left,  x: -0.84, y: 0.1, yaw: 0, t: 7.4}
