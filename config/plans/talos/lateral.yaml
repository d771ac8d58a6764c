# Footstep plan for the PAL TALOS (config/robots/talos.yaml): 6 footsteps sideways to the right: the midline moves 0.05 m to the right each
#   step (the feet 0.15-0.25 m apart); the last one closes
#
# Format and timing model as config/plans/straight.yaml: steps[0] (right) and steps[1] (left) are the
# initial stance, t_0 = 0.0 and t_1 = 1.0 (1 s to shift the weight); every later step lands 0.8 s after
# the previous one (0.1 s double support + 0.7 s single support); the robot ends standing on the last
# two footsteps. Sized for TALOS (1.75 m, legs about 0.85 m, soles 0.21 x 0.124 m): feet 0.15-0.25 m apart. Walk it with
#   simulate --robot talos --plan config/plans/talos/lateral.yaml

steps:
  - {foot: right, x: 0, y: -0.1, yaw: 0, t: 0}
  - {foot: left,  x: 0, y: 0.1, yaw: 0, t: 1}
  - {foot: right, x: 0, y: -0.15, yaw: 0, t: 1.8}
  - {foot: left,  x: 0, y: 0, yaw: 0, t: 2.6}
  - {foot: right, x: 0, y: -0.25, yaw: 0, t: 3.4}
  - {foot: left,  x: 0, y: -0.1, yaw: 0, t: 4.2}
  - {foot: right, x: 0, y: -0.35, yaw: 0, t: 5}
  - {foot: left,  x: 0, y: -0.15, yaw: 0, t: 5.8}
