"""Benchmarks of the walking MPC (run as modules, ROS-free unless stated).

* :mod:`.push` — the largest survivable push per controller against the
  capturability limit (:mod:`lipm_mpc_ros.capturability`), by bisection on the
  closed-loop simulator: ``python -m lipm_mpc_ros.benchmarks.push [--json]``;
* :mod:`.soak` — both nodes as processes for a given time, RSS growth and
  solve-time drift: ``python -m lipm_mpc_ros.benchmarks.soak --duration 600``.
"""
