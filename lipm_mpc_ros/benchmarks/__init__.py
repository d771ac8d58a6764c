"""Benchmarks of the walking MPC, behind the ``bench`` console script (:mod:`lipm_mpc_ros.cli.bench`).

ROS-free unless stated:

* :mod:`.walks` — the closed-loop walk of each scenario (S1-S3), per-tick time
  of the MPC, the closed-form law and preview control in one run;
* :mod:`.peers` — qpmpc (proxqp, daqp), a warm daqp ``Model`` loop and cvxpy on
  the same problem and the same ticks, checked against the MPC's plan;
* :mod:`.scaling` — median per-tick time against N at 1.6 s of horizon;
* :mod:`.push` — the largest survivable push per controller against the
  capturability limit (:mod:`lipm_mpc_ros.capturability`): ``bench push``;
* :mod:`.realtime` — both nodes as processes (ROS): control rate, deadline
  misses, ``com_state`` → ``jerk_command`` latency: ``bench realtime``;
* :mod:`.soak` — both nodes as processes (ROS) for a given time, RSS growth and
  solve-time drift: ``bench soak --duration 600``.
"""
