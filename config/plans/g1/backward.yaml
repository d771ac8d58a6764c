# Footstep plan for the Unitree G1 (config/robots/g1.yaml): 8 footsteps backwards, 0.1 m each; the last one closes beside the previous one.
#
# Format and timing model as config/plans/straight.yaml: steps[0] (right) and steps[1] (left) are the
# initial stance, t_0 = 0.0 and t_1 = 1.0 (1 s to shift the weight); every later step lands 0.8 s after
# the previous one (0.1 s double support + 0.7 s single support); the robot ends standing on the last
# two footsteps. Sized for G1: steps up to 0.15 m, feet 0.2 m apart. Walk it with
#   simulate --robot g1 --plan config/plans/g1/backward.yaml

steps:
  - {foot: right, x: 0.0, y: -0.1, yaw: 0.0, t: 0.0}
  - {foot: left,  x: 0.0, y: 0.1, yaw: 0.0, t: 1.0}
  - {foot: right, x: -0.1, y: -0.1, yaw: 0.0, t: 1.8}
  - {foot: left,  x: -0.2, y: 0.1, yaw: 0.0, t: 2.6}
  - {foot: right, x: -0.3, y: -0.1, yaw: 0.0, t: 3.4}
  - {foot: left,  x: -0.4, y: 0.1, yaw: 0.0, t: 4.2}
  - {foot: right, x: -0.5, y: -0.1, yaw: 0.0, t: 5.0}
  - {foot: left,  x: -0.6, y: 0.1, yaw: 0.0, t: 5.8}
  - {foot: right, x: -0.7, y: -0.1, yaw: 0.0, t: 6.6}
  - {foot: left,  x: -0.7, y: 0.1, yaw: 0.0, t: 7.4}
