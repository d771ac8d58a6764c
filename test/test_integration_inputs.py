"""The mpc node's inputs at topic level (nodes as processes, lockstep clock): no ZMP at all, late and misplaced plans.

The callback-level versions, with every timing case, are in
``test/test_node_inputs.py``. Here the fake robot runs in lockstep; for the
plan cases its feet follow the plan the mpc node walks (its ``footstep_plan``
remapped to the mpc node's latched ``adapted_footstep_plan``: the plan as adapted,
shifted when it came late), as a robot's step sequencer would.
"""

from __future__ import annotations

import time

import pytest
from ros_harness import (
    check_every_state_answered,
    MPC_STATUS,
    ROBOT_STATUS,
    WalkSetup,
    check_jerks_finite,
    confirm_plan_link,
    format_figures,
    lockstep_params,
    plan_message,
    publish_walk,
    start_walk_nodes,
    wait_nodes_ready,
    wait_plan_status,
    wait_until_ros_time,
    walk_figures,
)

from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.settings import ControllerSettings

pytestmark = pytest.mark.ros

SETTINGS = ControllerSettings()
FEET_FOLLOW_THE_MPC = ["-r", "footstep_plan:=adapted_footstep_plan"]


def start_nodes_feet_following_the_mpc(ros) -> WalkSetup:
    """:func:`start_walk_nodes` with the robot's feet on ``adapted_footstep_plan`` (the test's plan has one subscriber)."""
    node = ros.node
    setup = WalkSetup(mpc=None, robot=None, jerk=node.record_jerk(), com=node.record_com_state(),  # type: ignore
                      true_zmp=None, diagnostics=node.record_diagnostics(), lockstep=True)
    mpc_params, robot_params = lockstep_params(None, None)
    node.use_sim_time()
    setup.robot = ros.start_fake_robot(robot_params, FEET_FOLLOW_THE_MPC)
    setup.mpc = ros.start_mpc(mpc_params)
    wait_nodes_ready(ros, setup, 30.0, plan_subscribers=1)
    return setup


def check(setup, figures: dict) -> None:
    assert setup.mpc.alive() and setup.robot.alive()
    check_jerks_finite(setup.jerk)
    assert figures["robot_errors"] == 0, f"fake robot reported ERROR: {figures['robot_error_messages']}"
    assert figures["max_zmp_violation_m"] <= 0.001, figures
    assert figures["foot_jumps"] == 0, figures  # no foot teleported (the robot's physical feet)
    assert figures["final_com_error_m"] < 0.02, figures["final_com"]


def test_a_walk_without_zmp_measured_completes_on_the_observer(ros):
    """The robot publishes no ZMP (its zmp_measured goes nowhere): the acceleration comes from the observer."""
    setup = start_walk_nodes(ros, robot_args=["-r", "zmp_measured:=zmp_nowhere"])
    absolute = publish_walk(ros, walking_plan(steps=6), delay=0.5, diagnostics=setup.diagnostics)
    t_end = absolute.last_touchdown + 3.0
    wait_until_ros_time(ros, t_end)
    figures = walk_figures(setup, absolute, absolute.steps[0].t, t_end, SETTINGS.control_period)
    last = setup.diagnostics.latest(MPC_STATUS)
    print(format_figures("walk without zmp_measured", figures))
    check(setup, figures)
    assert last.value("acceleration_source") == "observer" and last.value("plan_status") == "finished"
    check_every_state_answered(figures)  # every state ticked on arrival: none waited for a ZMP


def test_a_late_plan_is_shifted_and_walked(ros):
    """A plan delivered 1 s after its first lift-off, the robot standing in its initial stance."""
    setup = start_nodes_feet_following_the_mpc(ros)
    plan = walking_plan(steps=4)
    confirm_plan_link(ros, setup.diagnostics, plan)
    lift_off = plan.steps[1].t + SETTINGS.double_support_duration
    t0 = ros.node.now() - 1.0 - lift_off
    wall = time.monotonic()
    ros.node.publish_plan(plan_message(plan, t0))
    status = wait_plan_status(ros, setup.diagnostics, lambda s: s.message.startswith("plan came late"), wall,
                              timeout=30.0, message="WARN plan came late: shifted")
    shift = float(status.message.split("shifted by ")[1].split(" s")[0])
    assert shift >= 1.0 + SETTINGS.min_lift_off_lead - 0.05, status.message
    absolute = plan.shifted(t0 + shift)
    t_end = absolute.last_touchdown + 3.0
    wait_until_ros_time(ros, t_end)
    figures = walk_figures(setup, absolute, absolute.steps[0].t, t_end, SETTINGS.control_period)
    print(format_figures(f"plan 1 s late, shifted by {shift:.3f} s", figures))
    check(setup, figures)
    assert setup.diagnostics.latest(MPC_STATUS).value("plan_status") == "finished"


def test_a_plan_at_the_wrong_place_after_a_walk_is_rejected(ros):
    """After a walk that ended at x = 0.6 m, a plan from x = 0: rejected, the robot stays standing."""
    setup = start_nodes_feet_following_the_mpc(ros)
    absolute = publish_walk(ros, walking_plan(steps=4), delay=0.5, diagnostics=setup.diagnostics)
    wait_until_ros_time(ros, absolute.last_touchdown + 1.0)
    wall = time.monotonic()
    ros.node.publish_plan(plan_message(walking_plan(steps=4), ros.node.now() + 0.5))
    status = wait_plan_status(ros, setup.diagnostics, lambda s: s.value("plan_status", "").startswith("rejected"),
                              wall, timeout=30.0, message="plan_status rejected")
    assert "initial stance: the right foot is 0.600 m from" in status.value("plan_status"), status.values
    t_end = absolute.last_touchdown + 4.0
    wait_until_ros_time(ros, t_end)
    figures = walk_figures(setup, absolute, absolute.steps[0].t, t_end, SETTINGS.control_period)
    print(format_figures("plan at the wrong place after a walk", figures))
    check(setup, figures)
    assert setup.diagnostics.latest(MPC_STATUS).value("plan_status") == "finished"  # the present again
    robot = setup.diagnostics.latest(ROBOT_STATUS)  # the feet stayed where the walk put them
    assert (robot.value("feet_in_contact"), robot.value("foot_jumps")) == ("left,right", "0"), robot.values
