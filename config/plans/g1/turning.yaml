# Footstep plan for the Unitree G1 (config/robots/g1.yaml): 8 footsteps along a left-turning arc: the heading grows by 0.15 rad and the midline advances
#   0.12 m along it each step; the last one closes beside the previous one.
#
# Format and timing model as config/plans/straight.yaml: steps[0] (right) and steps[1] (left) are the
# initial stance, t_0 = 0.0 and t_1 = 1.0 (1 s to shift the weight); every later step lands 0.8 s after
# the previous one (0.1 s double support + 0.7 s single support); the robot ends standing on the last
# two footsteps. Sized for G1: steps up to 0.15 m, feet 0.2 m apart. Walk it with
#   simulate --robot g1 --plan config/plans/g1/turning.yaml

steps:
  - {foot: right, x: 0.0, y: -0.1, yaw: 0.0, t: 0.0}
  - {foot: left,  x: 0.0, y: 0.1, yaw: 0.0, t: 1.0}
  - {foot: right, x: 0.133596, y: -0.080945, yaw: 0.15, t: 1.8}
  - {foot: left,  x: 0.203741, y: 0.148929, yaw: 0.3, t: 2.6}
  - {foot: right, x: 0.384843, y: 0.015546, yaw: 0.45, t: 3.4}
  - {foot: left,  x: 0.383923, y: 0.255882, yaw: 0.6, t: 4.2}
  - {foot: right, x: 0.596353, y: 0.181976, yaw: 0.75, t: 5.0}
  - {foot: left,  x: 0.52445, y: 0.411305, yaw: 0.9, t: 5.8}
  - {foot: right, x: 0.749234, y: 0.403478, yaw: 1.05, t: 6.6}
  - {foot: left,  x: 0.575749, y: 0.502992, yaw: 1.05, t: 7.4}
