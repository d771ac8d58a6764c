# Footstep plan for lipm_mpc_ros: 8 footsteps along a left-turning arc: the
#   heading grows by 0.15 rad and the midline advances 0.2 m along it each
#   step; the last one closes beside the previous one.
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
  - {foot: right, x: 0.212698, y: -0.068989, yaw: 0.15, t: 1.8}
  - {foot: left,  x: 0.359269, y: 0.184525, yaw: 0.3, t: 2.6}
  - {foot: right, x: 0.612407, y: 0.08594, yaw: 0.45, t: 3.4}
  - {foot: left,  x: 0.677514, y: 0.371447, yaw: 0.6, t: 4.2}
  - {foot: right, x: 0.94848, y: 0.352072, yaw: 0.75, t: 5.0}
  - {foot: left,  x: 0.926305, y: 0.644067, yaw: 0.9, t: 5.8}
  - {foot: right, x: 1.190894, y: 0.705634, yaw: 1.05, t: 6.6}
  - {foot: left,  x: 1.01741, y: 0.805148, yaw: 1.05, t: 7.4}
