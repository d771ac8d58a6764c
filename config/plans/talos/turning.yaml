# Footstep plan for the PAL TALOS (config/robots/talos.yaml): 8 footsteps along a left-turning arc: the heading grows by 0.15 rad and the
#   midline advances 0.15 m along it each step; the last one closes beside the previous one
#
# Format and timing model as config/plans/straight.yaml: steps[0] (right) and steps[1] (left) are the
# initial stance, t_0 = 0.0 and t_1 = 1.0 (1 s to shift the weight); every later step lands 0.8 s after
# the previous one (0.1 s double support + 0.7 s single support); the robot ends standing on the last
# two footsteps. Sized for TALOS (1.75 m, legs about 0.85 m, soles 0.21 x 0.124 m): steps up to 0.2 m, feet 0.2 m apart. Walk it with
#   simulate --robot talos --plan config/plans/talos/turning.yaml

steps:
  - {foot: right, x: 0, y: -0.1, yaw: 0, t: 0}
  - {foot: left,  x: 0, y: 0.1, yaw: 0, t: 1}
  - {foot: right, x: 0.163259, y: -0.076461, yaw: 0.15, t: 1.8}
  - {foot: left,  x: 0.262064, y: 0.162277, yaw: 0.3, t: 2.6}
  - {foot: right, x: 0.47018, y: 0.041944, yaw: 0.45, t: 3.4}
  - {foot: left,  x: 0.494019, y: 0.299219, yaw: 0.6, t: 4.2}
  - {foot: right, x: 0.728401, y: 0.245762, yaw: 0.75, t: 5}
  - {foot: left,  x: 0.675146, y: 0.498591, yaw: 0.9, t: 5.8}
  - {foot: right, x: 0.914856, y: 0.516786, yaw: 1.05, t: 6.6}
  - {foot: left,  x: 0.741372, y: 0.6163, yaw: 1.05, t: 7.4}
