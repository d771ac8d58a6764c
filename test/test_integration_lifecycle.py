"""The mpc node as a managed node, driven through its lifecycle services (nodes as processes, lockstep clock).

With ``autostart:=false`` the node comes up unconfigured; the test node calls
``/lipm_mpc/change_state`` (what ``ros2 lifecycle set`` calls) and
``/lipm_mpc/get_state``: no ``jerk_command`` before ``activate``, commands
after it, none after ``deactivate``, again after a second ``activate``, and
the walk published then completes. A configure with an invalid parameter
file fails with its reason and leaves the node unconfigured.
"""

from __future__ import annotations

import time

import pytest
from lifecycle_msgs.msg import Transition
from ros_harness import (
    check_every_state_answered,
    ERROR,
    MPC_STATUS,
    ROBOT_STATUS,
    Lifecycle,
    WalkSetup,
    check_jerks_finite,
    format_figures,
    lockstep_params,
    publish_walk,
    wait_until_ros_time,
    walk_figures,
)

from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.settings import ControllerSettings

pytestmark = pytest.mark.ros

SETTINGS = ControllerSettings()
#: Wall-clock time the test watches a topic stay silent, in s (the lockstep robot steps once per
#: lockstep_timeout, 1 s, while no command answers it).
QUIET = 2.5


def mpc_statuses_since(setup: WalkSetup, wall: float):
    return setup.diagnostics.of(MPC_STATUS, wall)


def wait_lifecycle_value(ros, setup: WalkSetup, value: str, wall: float) -> None:
    ros.wait_for(lambda: any(s.value("lifecycle") == value for s in mpc_statuses_since(setup, wall)), 30.0,
                 f"diagnostics lifecycle {value}")


def stays_silent(ros, setup: WalkSetup, seconds: float = QUIET) -> int:
    """Wait ``seconds`` of wall clock; the number of jerk_command received meanwhile."""
    before = len(setup.jerk)
    time.sleep(seconds)
    assert setup.mpc.alive(), setup.mpc.tail()
    return len(setup.jerk) - before


def test_the_lifecycle_services_gate_the_commands_and_the_walk_completes(ros):
    node = ros.node
    setup = WalkSetup(mpc=None, robot=None, jerk=node.record_jerk(), com=node.record_com_state(),  # type: ignore
                      true_zmp=None, diagnostics=node.record_diagnostics(), lockstep=True)
    mpc_params, robot_params = lockstep_params({"autostart": False}, None)
    node.use_sim_time()
    setup.robot = ros.start_fake_robot(robot_params)
    setup.mpc = ros.start_mpc(mpc_params)
    lifecycle = Lifecycle(ros)
    ros.wait_for(lambda: len(setup.com) > 0 and node.now() > 0.0, 30.0, "the robot's states and clock")
    wall = time.monotonic()
    wait_lifecycle_value(ros, setup, "unconfigured", wall)
    assert lifecycle.state() == "unconfigured"
    assert "configure" in lifecycle.available()
    assert stays_silent(ros, setup) == 0 and len(setup.jerk) == 0

    assert lifecycle.set(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == "inactive"
    wall = time.monotonic()
    wait_lifecycle_value(ros, setup, "inactive", wall)
    inactive = [s for s in mpc_statuses_since(setup, wall) if s.value("lifecycle") == "inactive"]
    assert inactive[-1].message.startswith("inactive"), inactive[-1].message
    assert stays_silent(ros, setup) == 0 and len(setup.jerk) == 0, "commands before activate"

    assert lifecycle.set(Transition.TRANSITION_ACTIVATE)
    assert lifecycle.state() == "active"
    ros.wait_for(lambda: len(setup.jerk) >= 50, 30.0, "jerk_command after activate")
    ros.node.wait_for_subscribers(ros.node.plan_publisher, 1, 30.0, processes=ros.processes)  # the mpc node's

    assert lifecycle.set(Transition.TRANSITION_DEACTIVATE)
    assert lifecycle.state() == "inactive"
    time.sleep(0.5)  # the commands already on their way
    assert stays_silent(ros, setup) == 0, "commands after deactivate"
    wall = time.monotonic()
    wait_lifecycle_value(ros, setup, "inactive", wall)
    # Parameters keep working while inactive.
    assert ros.node.parameter_client().set("zmp_margin", 0.012).successful

    assert lifecycle.set(Transition.TRANSITION_ACTIVATE)
    count = len(setup.jerk)
    ros.wait_for(lambda: len(setup.jerk) >= count + 50, 30.0, "jerk_command after the second activate")
    assert set(lifecycle.available()) >= {"deactivate", "shutdown"}

    absolute = publish_walk(ros, walking_plan(steps=4), delay=0.5, diagnostics=setup.diagnostics)
    t_end = absolute.last_touchdown + 2.5
    wait_until_ros_time(ros, t_end)
    figures = walk_figures(setup, absolute, absolute.steps[0].t, t_end, SETTINGS.control_period)
    print(format_figures("walk after configure, activate, deactivate, activate", figures))
    assert setup.mpc.alive() and setup.robot.alive()
    check_jerks_finite(setup.jerk)
    robot_errors = [s for s in setup.diagnostics.of(ROBOT_STATUS) if s.level == ERROR and s.stamp >= absolute.steps[0].t]
    assert not robot_errors, robot_errors[0].message
    assert figures["max_zmp_violation_m"] <= 0.001, figures
    assert figures["foot_jumps"] == 0, figures  # no foot teleported (the robot's physical feet)
    assert figures["final_com_error_m"] < 0.02, figures["final_com"]
    check_every_state_answered(figures)
    last = setup.diagnostics.latest(MPC_STATUS)
    assert last.value("plan_status") == "finished" and last.value("lifecycle") == "active"
    assert setup.mpc.stop() == 0, setup.mpc.tail()


def test_a_configure_with_an_invalid_parameter_file_fails_with_its_reason(ros, tmp_path):
    params = tmp_path / "invalid.yaml"
    params.write_text("lipm_mpc:\n  ros__parameters:\n    autostart: false\n    sampling_period: 0.005\n")
    diagnostics = ros.node.record_diagnostics()
    mpc = ros.start_mpc(None, ["--params-file", str(params)])
    lifecycle = Lifecycle(ros)
    assert lifecycle.state() == "unconfigured"
    wall = time.monotonic()
    assert not lifecycle.set(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == "unconfigured"
    status = ros.wait_for(lambda: next((s for s in diagnostics.of(MPC_STATUS, wall)
                                        if s.message.startswith("unconfigured: configure failed")), None),
                          30.0, "the configure failure on the diagnostics")
    assert status.level == ERROR and "control_period" in status.message and "sampling_period" in status.message
    ros.wait_for(lambda: "configure failed: control_period" in mpc.output(), 10.0, "the reason in the log")
    assert mpc.alive(), mpc.tail()
    # Fixed by a parameter set while unconfigured, it configures.
    assert ros.node.parameter_client().set("sampling_period", 0.1).successful
    assert lifecycle.set(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == "inactive"
    assert mpc.stop() == 0, mpc.tail()
