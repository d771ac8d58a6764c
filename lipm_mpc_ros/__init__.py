"""lipm_mpc_ros: online walking-pattern generation and control for a biped.

The package is split in two layers:

* a ROS-free core (numpy, proxsuite) that reads top-down: :mod:`model` (the
  linear inverted pendulum) → :mod:`footsteps`, :mod:`support_polygon`,
  :mod:`timeline` (what the feet do and where the ZMP may go) →
  :mod:`horizon`, :mod:`mpc`, :mod:`riccati`, :mod:`preview` (the controllers)
  → :mod:`simulation` (a closed loop without ROS);
* thin ``rclpy`` adapters: :mod:`mpc_node`, :mod:`fake_robot_node`,
  :mod:`footstep_plan_publisher`, sharing :mod:`ros_messages` and
  :mod:`ros_parameters`.

Frames and units are SI throughout: metres, seconds, radians, world frame.
"""
