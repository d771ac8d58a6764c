"""Closed-loop walks over ROS: fake robot and MPC node processes, a footstep plan from the test.

The fake robot integrates the commanded jerk and judges balance against its
true support polygon; the test records what goes over the wire and checks
the walk ends standing on the final stance, never outside the support polygon,
with a jerk command every control period. The robot runs in lockstep (it owns
simulated time, both nodes on ``use_sim_time``): the verdict does not depend on
the machine's load, and the control period is counted in simulated time.
"""

from __future__ import annotations

import time

import pytest
from ros_harness import (
    check_every_state_answered,
    ERROR,
    MPC_STATUS,
    ROBOT_STATUS,
    check_jerks_finite,
    format_figures,
    publish_walk,
    start_walk_nodes,
    wait_plan_status,
    wait_until_ros_time,
    walk_figures,
)

from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.settings import ControllerSettings

pytestmark = pytest.mark.ros

CONTROL_PERIOD = ControllerSettings().control_period


def walk_and_check(ros, plan, title: str) -> dict:
    setup = start_walk_nodes(ros)
    wall_start = time.monotonic()
    absolute = publish_walk(ros, plan, delay=0.5, diagnostics=setup.diagnostics)
    t_start = absolute.steps[0].t
    wait_plan_status(ros, setup.diagnostics, lambda s: s.value("plan_status") == "walking", time.monotonic(),
                     timeout=30.0, message="plan_status walking")
    t_end = absolute.last_touchdown + 3.0
    wait_until_ros_time(ros, t_end)
    figures = walk_figures(setup, absolute, t_start, t_end, CONTROL_PERIOD)
    figures["wall_s"] = round(time.monotonic() - wall_start, 2)
    figures["touchdowns"] = len(plan) - 2
    figures["plan_status_end"] = setup.diagnostics.latest(MPC_STATUS).value("plan_status")
    print(format_figures(title, figures))

    assert setup.mpc.alive() and setup.robot.alive()
    check_jerks_finite(setup.jerk)
    assert figures["robot_errors"] == 0, f"fake robot reported ERROR: {figures['robot_error_messages']}"
    assert figures["max_zmp_violation_m"] <= 0.001
    assert figures["foot_jumps"] == 0, figures  # no foot teleported (the robot's physical feet)
    assert figures["final_com_error_m"] < 0.02, figures["final_com"]
    assert figures["plan_status_end"] == "finished"
    # A jerk command answering every state, one a control period of simulated time, each tick triggered by
    # its state's arrival, none by the watchdog (on simulated time, it never fires while the states come
    # every period).
    check_every_state_answered(figures)
    # SIGTERM → clean shutdown with exit code 0 (spec).
    assert setup.mpc.stop() == 0, setup.mpc.tail()
    assert setup.robot.stop() == 0, setup.robot.tail()
    return figures


def test_straight_walk_reaches_final_stance(ros):
    plan = walking_plan()  # 10 steps straight ahead
    assert len(plan) == 12
    walk_and_check(ros, plan, "straight walk, 10 steps")
    robot = ros.node.record_diagnostics().of(ROBOT_STATUS)
    assert robot and all(s.level != ERROR for s in robot)


def test_turning_walk_completes(ros):
    plan = walking_plan(steps=8, turn_per_step=0.2)
    walk_and_check(ros, plan, "turning walk, 8 steps, 0.2 rad/step")
