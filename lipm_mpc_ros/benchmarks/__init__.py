"""Benchmarks of the walking MPC: peers side by side, scaling in N, a real-time loop at topic level.

One module per concern:

* :mod:`.walks` — the scenarios (S1-S3), the plan, timed closed-loop walks;
* :mod:`.peers` — the controllers timed against ours, each solving the same
  problem (the closed-form law, qpmpc, a daqp ``Model`` loop, cvxpy, preview);
* :mod:`.scaling` — per-tick time against N at a fixed horizon length;
* :mod:`.realtime` — both nodes as processes, rate, deadline misses, latency.

The ``bench`` command (:mod:`lipm_mpc_ros.cli.bench`) runs them and prints a
table or one JSON object. Peers are optional (``pip install .[bench]``); a
missing one is reported as ``null``.
"""
