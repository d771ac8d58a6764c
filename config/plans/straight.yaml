# Footstep plan for lipm_mpc_ros: 10 footsteps straight ahead, 0.2 m each;
#   the last one closes beside the previous one (feet 0.2 m apart).
#
# Format: `steps` lists the footsteps in touchdown order. Each entry gives the
# foot (left/right), the sole centre x, y in m and yaw in rad in the world
# frame, and the touchdown time t in s from the plan's start.
# Timing model: steps[0] (right) and steps[1] (left) are the initial stance,
# t_0 = 0.0 and t_1 = 1.0 (1 s to shift the weight); every later step lands
# 0.8 s after the previous one (0.1 s double support + 0.7 s single support).
# Feet alternate and the right foot swings first. The robot ends standing on
# the last two footsteps.

steps:
  - {foot: right, x: 0.0, y: -0.1, yaw: 0.0, t: 0.0}
  - {foot: left,  x: 0.0, y: 0.1, yaw: 0.0, t: 1.0}
  - {foot: right, x: 0.2, y: -0.1, yaw: 0.0, t: 1.8}
  - {foot: left,  x: 0.4, y: 0.1, yaw: 0.0, t: 2.6}
  - {foot: right, x: 0.6, y: -0.1, yaw: 0.0, t: 3.4}
  - {foot: left,  x: 0.8, y: 0.1, yaw: 0.0, t: 4.2}
  - {foot: right, x: 1.0, y: -0.1, yaw: 0.0, t: 5.0}
  - {foot: left,  x: 1.2, y: 0.1, yaw: 0.0, t: 5.8}
  - {foot: right, x: 1.4, y: -0.1, yaw: 0.0, t: 6.6}
  - {foot: left,  x: 1.6, y: 0.1, yaw: 0.0, t: 7.4}
  - {foot: right, x: 1.8, y: -0.1, yaw: 0.0, t: 8.2}
  - {foot: left,  x: 1.8, y: 0.1, yaw: 0.0, t: 9.0}
