# Footstep plan for lipm_mpc_ros: 6 footsteps sideways to the right: the
#   midline moves -0.1 m in y each step, feet 0.1 m either side of it; the
#   last one closes.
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
  - {foot: right, x: 0.0, y: -0.2, yaw: 0.0, t: 1.8}
  - {foot: left,  x: 0.0, y: -0.1, yaw: 0.0, t: 2.6}
  - {foot: right, x: 0.0, y: -0.4, yaw: 0.0, t: 3.4}
  - {foot: left,  x: 0.0, y: -0.3, yaw: 0.0, t: 4.2}
  - {foot: right, x: 0.0, y: -0.6, yaw: 0.0, t: 5.0}
  - {foot: left,  x: 0.0, y: -0.4, yaw: 0.0, t: 5.8}
