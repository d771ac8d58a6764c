"""``realtime_priority``: a node's process under SCHED_FIFO, every thread of it (:mod:`lipm_mpc_ros.ros.scheduling`).

Where the machine refuses the real-time policy (no root, no CAP_SYS_NICE, no
rtprio limit) the node must say so and run on; where it allows it, every
thread of the process runs under SCHED_FIFO at the priority asked, and a
parameter change puts them back under the normal scheduler.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from lipm_mpc_ros.ros.scheduling import MAX_PRIORITY, set_realtime_priority, thread_policies
from ros_harness import FAKE_ROBOT_NAME

pytestmark = pytest.mark.ros


def realtime_allowed() -> bool:
    """Whether a process of this machine may take SCHED_FIFO (tried in a child, which then exits)."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


def test_priorities_outside_the_range_are_refused() -> None:
    for priority in (-1, MAX_PRIORITY + 1):
        with pytest.raises(ValueError, match="realtime_priority"):
            set_realtime_priority(priority)


def test_the_policy_of_this_process_threads_is_read() -> None:
    policies = thread_policies(os.getpid())
    assert os.getpid() in policies
    assert policies[os.getpid()] == (os.SCHED_OTHER, 0)  # pytest runs under the normal scheduler


def test_a_node_started_with_realtime_priority_runs_every_thread_under_sched_fifo(ros) -> None:
    robot = ros.start_fake_robot({"realtime_priority": 50})
    client = ros.node.parameter_client(FAKE_ROBOT_NAME, timeout=30.0)
    assert client.get(["realtime_priority"]) == {"realtime_priority": 50}
    if not realtime_allowed():
        ros.wait_for(lambda: "realtime_priority 50 refused" in robot.output(), 10.0, "the refusal said")
        assert robot.alive()
        return
    ros.wait_for(lambda: "SCHED_FIFO priority 50" in robot.output(), 10.0, "the policy said")
    policies = thread_policies(robot.pid)
    assert len(policies) > 1 and set(policies.values()) == {(os.SCHED_FIFO, 50)}, policies
    assert client.set("realtime_priority", 0).successful
    ros.wait_for(lambda: set(thread_policies(robot.pid).values()) == {(os.SCHED_OTHER, 0)}, 10.0,
                 "every thread back under the normal scheduler")
    assert not client.set("realtime_priority", 99).successful  # beyond the range: refused by its descriptor


def test_by_default_a_wall_clock_node_runs_at_priority_50_and_a_simulated_time_one_under_the_normal_scheduler(
        ros) -> None:
    """The default (50, ros2_control's) on the wall clock; a node on simulated time (the fake robot's lockstep, an
    mpc node with use_sim_time) keeps the normal scheduler: its loop waits on the simulator."""
    wall = ros.start_fake_robot({"lockstep": False})
    ros.wait_for(lambda: "realtime_priority 50" in wall.output(), 15.0, "the wall-clock robot's policy said")
    if realtime_allowed():
        assert "SCHED_FIFO priority 50" in wall.output()
        assert set(thread_policies(wall.pid).values()) == {(os.SCHED_FIFO, 50)}
    else:
        assert "realtime_priority 50 refused" in wall.output()
    wall.stop()
    simulated = ros.start_fake_robot({"lockstep": True})
    mpc = ros.start_mpc({"use_sim_time": True})
    for proc in (simulated, mpc):
        ros.wait_for(lambda: "realtime_priority 50 not applied: on simulated time" in proc.output(), 15.0,
                     f"{proc.name}: the priority not applied")
        assert set(thread_policies(proc.pid).values()) == {(os.SCHED_OTHER, 0)}, proc.name
