# Footstep plan for the PAL TALOS (config/robots/talos.yaml): 4 footsteps of 0.2 m forward, then a closing step (the robot stops)
#
# Format and timing model as config/plans/straight.yaml: steps[0] (right) and steps[1] (left) are the
# initial stance, t_0 = 0.0 and t_1 = 1.0 (1 s to shift the weight); every later step lands 0.8 s after
# the previous one (0.1 s double support + 0.7 s single support); the robot ends standing on the last
# two footsteps. Sized for TALOS (1.75 m, legs about 0.85 m, soles 0.21 x 0.124 m): steps of 0.2 m, feet 0.2 m apart. Walk it with
#   simulate --robot talos --plan config/plans/talos/walk_and_stop.yaml

steps:
  - {foot: right, x: 0, y: -0.1, yaw: 0, t: 0}
  - {foot: left,  x: 0, y: 0.1, yaw: 0, t: 1}
  - {foot: right, x: 0.2, y: -0.1, yaw: 0, t: 1.8}
  - {foot: left,  x: 0.4, y: 0.1, yaw: 0, t: 2.6}
  - {foot: right, x: 0.6, y: -0.1, yaw: 0, t: 3.4}
  - {foot: left,  x: 0.8, y: 0.1, yaw: 0, t: 4.2}
  - {foot: right, x: 0.8, y: -0.1, yaw: 0, t: 5}
