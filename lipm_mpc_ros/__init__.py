"""lipm_mpc_ros: online walking-pattern generation and control for a biped.

The package is split in two layers, and the folder shows which is which:

* the ROS-free core, at the top level of the package (numpy, scipy,
  proxsuite; never rclpy), reading top-down: :mod:`model` (the linear
  inverted pendulum) → :mod:`footsteps`, :mod:`support_polygon`,
  :mod:`timeline` (what the feet do and where the ZMP may go) →
  :mod:`horizon`, :mod:`mpc`, :mod:`qp_solvers`, :mod:`riccati`,
  :mod:`preview` (the controllers) → :mod:`controller`,
  :mod:`state_prediction` → :mod:`simulation` (a closed loop without ROS);
* :mod:`lipm_mpc_ros.ros`: the thin ``rclpy`` adapters (the three nodes, the
  demo, and the message, parameter, diagnostics and runtime helpers they
  share). They import the core; the core never imports them
  (``test/test_layout.py`` checks it).

:mod:`lipm_mpc_ros.cli` (``simulate``, ``bench``) and
:mod:`lipm_mpc_ros.benchmarks` sit on top of both; ``simulate`` needs only the
core.

Frames and units are SI throughout: metres, seconds, radians, world frame.
"""
