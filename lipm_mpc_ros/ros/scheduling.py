"""Real-time scheduling of a node's process: SCHED_FIFO for every thread, as a robot's control computer runs it.

A control loop that shares a machine with other work (a whole-body
controller, perception, a test suite) is late whenever the scheduler gives
the core to someone else: on this package's 2-core test machines a loaded
scheduler kept the mpc node without a tick for up to 1.6 s. Robot stacks run
their loops under the real-time policy for this (ros2_control's
``controller_manager`` asks SCHED_FIFO at priority 50 for its thread and
warns when refused). ``realtime_priority`` does the same for a whole node
process: every thread of it (the executor's, the DDS middleware's), set when
the node starts and whenever the parameter changes; threads created later
inherit the policy of the thread that creates them.

It applies on the wall clock only (by default 50, as ros2_control's default):
a node on simulated time (``use_sim_time``, or a simulator owning the clock:
the fake robot's lockstep, the humanoid node) waits on the simulator's clock,
and a real-time priority would only take the cores from the simulator and
the test harness.

It needs the right to: root, ``CAP_SYS_NICE``, or an ``rtprio`` limit
(``ulimit -r``, ``/etc/security/limits.conf``). Refused, the node warns once
and runs under the normal scheduler. The kernel's real-time throttling
(``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) keeps a runaway
real-time process from locking the machine up.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ..settings import setting

#: Largest priority accepted (99 is left to the kernel's own threads, as is usual).
MAX_PRIORITY: int = 98


@dataclass(frozen=True)
class SchedulingSettings:
    """How the node's process is scheduled (names are the ROS parameter names)."""

    realtime_priority: int = setting(
        50, "SCHED_FIFO priority of the node's process, every thread of it, so that its loop runs ahead of other "
        "load on the machine (a robot's control computer runs it so: ros2_control asks 50 by default); 0: the "
        "normal scheduler. On the wall clock only: under simulated time (use_sim_time, the fake robot's lockstep) "
        "the process keeps the normal scheduler, its loop waits on the simulator. Needs root, CAP_SYS_NICE or an "
        "rtprio limit; refused: a warning and the normal scheduler", "", 0, MAX_PRIORITY)


def set_realtime_priority(priority: int) -> int:
    """Put every thread of this process under SCHED_FIFO at ``priority`` (0: back to the normal scheduler).

    Returns:
        How many threads were set.

    Raises:
        ValueError: if ``priority`` is outside ``0..MAX_PRIORITY``.
        PermissionError: if the process may not use that policy.
    """
    if not 0 <= priority <= MAX_PRIORITY:
        raise ValueError(f"realtime_priority must be in 0..{MAX_PRIORITY}, got {priority}")
    policy = os.SCHED_FIFO if priority > 0 else os.SCHED_OTHER
    param = os.sched_param(priority)
    done = 0
    for tid in sorted(int(name) for name in os.listdir("/proc/self/task")):
        try:
            os.sched_setscheduler(tid, policy, param)
        except ProcessLookupError:
            continue  # the thread ended meanwhile
        done += 1
    return done


def thread_policies(pid: int) -> dict[int, tuple[int, int]]:
    """The (policy, real-time priority) of each thread of process ``pid`` (Linux ``/proc``), by thread id."""
    policies = {}
    for name in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{name}/stat") as stat:
                fields = stat.read().rsplit(")", 1)[1].split()
        except FileNotFoundError:
            continue
        # After the command: state is field 3, rt_priority field 40 and policy field 41 (proc(5)).
        policies[int(name)] = (int(fields[38]), int(fields[37]))
    return policies
