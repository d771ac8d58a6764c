"""Everyday operations mid-walk at topic level (issue 19): replans, parameter changes, lifecycle, resets, resends.

Both nodes run as processes on the lockstep clock (the fake robot owns
simulated time); each test reuses one pair of nodes for its operations and
pauses the simulation at the instants where it acts (:func:`pause_at`), so
what happens does not depend on the machine's load. The walks are judged from
the robot's true state as the fake robot reports it against its PHYSICAL feet
(they move only along the mpc node's ``walking_trajectory``, contract 2 of
issue 19): its true ZMP never more than 1 mm outside the soles on the ground
(``max_zmp_violation_m``), no foot jump (``foot_jumps``), no foot faster than
``swing_max_speed`` (``max_foot_speed_mps``), the CoM at rest over the final
stance of the plan the node says it walks (``adapted_footstep_plan``).

* Fall 1, replans while a foot is in the air: at plan time 2.2 of
  ``config/plans/straight.yaml`` (left foot in the air, landing at 2.6) the
  rest of the walk from [stance foot, swing foot's landing]; at 4.6 (right
  foot in the air) a continuation that turns. The swing in progress is kept.
* Fall 2, parameter changes with adapted footsteps on the ground: the push of
  ``test_integration_stepping.py`` caught by stepping, then ``zmp_margin``
  0.010 → 0.011 at 6.1 s and ``step_adjustment`` → false at 6.9 s.
* Fall 3, deactivate then activate mid-walk: for 0.03 s at plan time 1.3
  (the walk is continued), for 0.3 s at 2.2 (the robot's own balance held it:
  the node stops the walk on the feet that are down and takes the rest up,
  shifted, once the swing foot has landed).
* Fall 4, the fake robot restarted mid-walk (its clock back to 100 s, the
  robot at rest at the origin) and later restarted with the clock going on
  but the robot elsewhere than the node's estimate: the node ends the plan
  and starts afresh each time; a new walk then completes.
* Plans: one that reaches the node before its first state is held and
  admitted at the first state (shifted: its first lift-off was 2.5 s in the
  past); 40 resends of it are no-ops; a 999-pose plan does not delay a tick.
* A ``footstep_plan`` publisher with an incompatible QoS is reported.

Two cases run in-process instead (the mpc node's callbacks called on a clock
set by hand, an exact LIPM robot: ``test_node_inputs.Loop``): a rejected plan
resent stays reported, counted once; ``use_sim_time`` switched mid-walk.

While the mpc node is inactive no command answers the robot's states: the
test lowers the robot's ``lockstep_timeout`` meanwhile, so that the
simulation steps on without them (:data:`UNANSWERED_STEP` s of wall clock a
step), and puts it back before the node commands again.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Vector3Stamped
from lifecycle_msgs.msg import Transition
from nav_msgs.msg import Path as PathMsg
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import (
    ERROR,
    MPC_STATUS,
    OK,
    PLAN_QOS,
    ROBOT_STATUS,
    WARN,
    WORLD,
    Lifecycle,
    WalkSetup,
    allocate_domain,
    check_jerks_finite,
    format_figures,
    level_of,
    lockstep_params,
    pause_at,
    plan_message,
    position_xy,
    publish_walk,
    resume,
    robot_client,
    set_stamp,
    stamp_figures,
    start_walk_nodes,
    wait_nodes_ready,
    wait_plan_status,
    wait_until_ros_time,
    walk_figures,
)
from test_integration_faults import restart_process, turning_continuation
from test_node_inputs import T0, Loop, completes, walk

from lipm_mpc_ros.footsteps import FootstepPlan, load_plan, walking_plan
from lipm_mpc_ros.ros.fake_robot_node import FakeRobotSettings
from lipm_mpc_ros.ros.messages import path_to_plan
from lipm_mpc_ros.settings import ControllerSettings

pytestmark = pytest.mark.ros

STRAIGHT = Path(__file__).resolve().parents[1] / "config" / "plans" / "straight.yaml"
DEFAULTS = ControllerSettings()
PERIOD = DEFAULTS.control_period
#: Largest distance (m) of the true ZMP outside the soles on the ground in a walk that survived.
VIOLATION_TOLERANCE = 1e-3
#: Plan times (s) of the straight walk with a foot in the air: the left foot lands at 2.6, the right one at 5.0.
LEFT_SWING, RIGHT_SWING = 2.2, 4.6
#: Heading change per footstep of the turning continuation, rad.
TURN = 0.15
#: The push of the stepping test (CoM velocity change, m/s, at plan time s) and when parameters change (s).
PUSH, PUSH_TIME = (0.0, 0.35), 5.45
MARGIN_AT, STEPPING_OFF_AT = 6.1, 6.9
#: Wall-clock time a lockstep step waits for its command while the mpc node is inactive, s.
UNANSWERED_STEP = 0.02
#: The fake robot's own lockstep_timeout (put back once the node commands again), s.
LOCKSTEP_TIMEOUT = FakeRobotSettings().lockstep_timeout
#: Simulated time a walk is watched after its last touchdown, s.
SETTLE = 2.0


# ------------------------------------------------------------------- helpers
def straight_plan() -> FootstepPlan:
    return load_plan(STRAIGHT)


def mpc_number(status, key: str, default: float = math.nan) -> float:
    return float(status.value(key, default))


def reinitialized_since(count: int, reason: str):
    """Predicate of an mpc status: the node re-initialized more than ``count`` times since start, the latest
    for ``reason`` (the count and reason stay in the status, unlike the WARN, which an earlier rejection of an
    equal level can hide for its 1 s of wall time)."""
    return lambda s: mpc_number(s, "reinitializations", 0) > count and reason in s.value("last_reinitialization", "")


def adapted_recorder(ros):
    return ros.node.record("adapted_footstep_plan", PathMsg, PLAN_QOS)


def walked(recorder) -> FootstepPlan | None:
    """The plan the mpc node last said it walks (``adapted_footstep_plan``; None: none)."""
    last = recorder.last()
    return None if last is None else path_to_plan(last, WORLD, "left", "right", 100000)


def take_plan(ros, setup: WalkSetup, adapted, plan: FootstepPlan) -> object:
    """Publish ``plan`` (absolute times) and wait until the mpc node walks it (a new ``adapted_footstep_plan``)
    or rejects it; its status then."""
    told = len(adapted)
    wall = time.monotonic()
    ros.node.publish_plan(plan_message(plan, 0.0))
    ros.wait_for(lambda: len(adapted) > told or any("rejected" in s.message
                                                    for s in setup.diagnostics.of(MPC_STATUS, wall)),
                 30.0, "the mpc node took the plan")
    return wait_plan_status(ros, setup.diagnostics, lambda s: True, time.monotonic(), timeout=30.0)


def finish(ros, setup: WalkSetup, plan: FootstepPlan, title: str, since: float) -> dict:
    """Wait until :data:`SETTLE` s after ``plan``'s last touchdown; the walk's figures from plan time ``since``."""
    t_end = plan.last_touchdown + SETTLE
    wait_until_ros_time(ros, t_end)
    figures = walk_figures(setup, plan, since, t_end, PERIOD)
    robot = setup.diagnostics.latest(ROBOT_STATUS)
    figures.update({key: robot.value(key) for key in ("foot_jumps", "max_foot_speed_mps", "feet_in_contact")})
    figures["plan_status_end"] = setup.diagnostics.latest(MPC_STATUS).value("plan_status")
    print(format_figures(title, figures))
    return figures


def check_physical(setup: WalkSetup, figures: dict, since: float) -> None:
    """The robot stayed up on its physical feet from ROS time ``since`` and stands at rest at the walk's end."""
    assert setup.mpc.alive() and setup.robot.alive(), setup.mpc.tail() + setup.robot.tail()
    check_jerks_finite(setup.jerk)
    robot = setup.diagnostics.latest(ROBOT_STATUS)
    assert "foot_jumps" in robot.values, ("the fake robot reports no foot_jumps: its feet are not physical yet "
                                          "(helper B, contract 2 of issue 19)")
    errors = [s for s in setup.diagnostics.of(ROBOT_STATUS) if s.level == ERROR and s.stamp >= since]
    assert not errors, sorted({s.message for s in errors})[:3]
    assert figures["max_zmp_violation_m"] <= VIOLATION_TOLERANCE, figures
    assert int(robot.value("foot_jumps")) == 0, figures
    assert robot.number("max_foot_speed_mps") <= DEFAULTS.swing_max_speed + 1e-6, figures
    assert figures["final_com_error_m"] < 0.02, figures["final_com"]
    assert figures["final_speed_mps"] < 0.01, figures


def jerk_peak(setup: WalkSetup, t_from: float, t_to: float) -> float:
    """Largest |jerk_command| (m/s³) stamped in [t_from, t_to] (ROS time)."""
    values = [math.hypot(m.x, m.y) for m in setup.jerk.snapshot()[0] if t_from <= m.stamp <= t_to]
    return max(values, default=0.0)


def inactive_between(ros, setup: WalkSetup, lifecycle: Lifecycle, t_from: float, t_to: float):
    """Deactivate the mpc node at simulated ``t_from``, activate it at ``t_to`` (the simulation paused at both);
    the first mpc status that tells what the activation did."""
    pause_at(ros, setup.diagnostics, t_from, exact=True)
    assert lifecycle.set(Transition.TRANSITION_DEACTIVATE)
    client = robot_client(ros)
    assert client.set("lockstep_timeout", UNANSWERED_STEP).successful
    pause_at(ros, setup.diagnostics, t_to, exact=True)
    assert client.set("lockstep_timeout", LOCKSTEP_TIMEOUT).successful
    wall = time.monotonic()
    assert lifecycle.set(Transition.TRANSITION_ACTIVATE)
    return wait_plan_status(ros, setup.diagnostics, lambda s: "activated after" in s.message, wall, timeout=30.0,
                            message="the mpc node says what its activation did")


def robot_restart_params(**overrides) -> dict:
    """The fake robot's parameters in lockstep (its clock starts at ``lockstep_start``, default 100 s)."""
    return {**lockstep_params(None, None)[1], **overrides}


def standing_still(setup: WalkSetup, since_wall: float, point: np.ndarray) -> float:
    """Largest distance (m) of the CoM from ``point`` in the states received since ``since_wall``; the CoM ends
    at rest."""
    states = setup.com.since(since_wall)
    assert states, "no com_state"
    worst = max(float(np.linalg.norm(position_xy(s) - point)) for s in states)
    last = states[-1]
    assert math.hypot(last.vx, last.vy) < 0.01, last
    return worst


# --------------------------------------------------------------------- tests
def test_replans_while_a_foot_is_in_the_air_keep_the_swing(ros):
    """Fall 1: the foot in the air lands where and when the new plan says; the ZMP stays on the stance sole."""
    setup = start_walk_nodes(ros, record_true_zmp=True)
    adapted = adapted_recorder(ros)
    absolute = publish_walk(ros, straight_plan(), delay=0.5, diagnostics=setup.diagnostics)
    t0 = absolute.steps[0].t
    pause_at(ros, setup.diagnostics, t0 + LEFT_SWING, exact=True)
    rest = FootstepPlan(absolute.steps[2:])  # [stance foot, the left foot's landing at 2.6, the rest]
    straight_status = take_plan(ros, setup, adapted, rest)
    pause_at(ros, setup.diagnostics, t0 + RIGHT_SWING, exact=True)
    turning = turning_continuation(absolute, stance=6, turn=TURN, steps=6)  # from [left 4.2, right landing 5.0]
    turning_status = take_plan(ros, setup, adapted, turning)
    resume(ros)
    print(f"replanned at {LEFT_SWING} s: {straight_status.level} {straight_status.message!r};"
          f" at {RIGHT_SWING} s: {turning_status.level} {turning_status.message!r}")
    figures = finish(ros, setup, turning, "replanned mid-swing: straight at 2.2 s, turning at 4.6 s", t0)
    walked_plan = walked(adapted)
    assert "rejected" not in straight_status.message and "rejected" not in turning_status.message
    assert walked_plan is not None and walked_plan.steps[-1].yaw == pytest.approx(5 * TURN), "the turn was not walked"
    np.testing.assert_allclose(walked_plan.final_stance_center, turning.final_stance_center, atol=1e-6)
    check_physical(setup, figures, t0)
    assert figures["plan_status_end"] == "finished"


def test_parameter_changes_with_adapted_footsteps_on_the_ground_keep_the_walk(ros):
    """Fall 2: a solver rebuild keeps the footsteps stepping moved, the feet, the estimate and the timing."""
    setup = start_walk_nodes(ros, {"step_adjustment": True}, record_true_zmp=True)
    adapted = adapted_recorder(ros)
    ros.node.wait_for_subscribers(ros.node.publisher("push", Vector3Stamped), 1, 30.0, processes=ros.processes)
    absolute = publish_walk(ros, straight_plan(), delay=0.5, diagnostics=setup.diagnostics)
    t0 = absolute.steps[0].t
    pause_at(ros, setup.diagnostics, t0 + PUSH_TIME - 0.5)
    ros.node.publish_push(*PUSH, at=t0 + PUSH_TIME)
    ros.wait_for(lambda: "pushed" in setup.robot.output(), 30.0, "the robot got the push (for its stamp)")
    client = ros.node.parameter_client()
    pause_at(ros, setup.diagnostics, t0 + MARGIN_AT, exact=True)
    moved = walked(adapted)
    move = max(float(np.linalg.norm(a.position - p.position)) for a, p in zip(moved.steps, absolute.steps))
    result = client.set("zmp_margin", 0.011)
    assert result.successful, result.reason
    pause_at(ros, setup.diagnostics, t0 + STEPPING_OFF_AT, exact=True)
    result = client.set("step_adjustment", False)
    assert result.successful, result.reason
    resume(ros)
    last = walked(adapted)
    final = FootstepPlan(absolute.steps) if last is None else last
    figures = finish(ros, setup, final, f"pushed, caught by stepping (footstep moved {move:.3f} m), zmp_margin 0.011"
                                        f" at {MARGIN_AT} s, step_adjustment false at {STEPPING_OFF_AT} s", t0)
    assert move > 0.05, f"stepping moved no footstep ({move:.4f} m): the case is not the issue's"
    assert [(s.foot, round(s.t, 6)) for s in final.steps] == [(s.foot, round(s.t, 6)) for s in absolute.steps]
    check_physical(setup, figures, t0)
    assert figures["plan_status_end"] == "finished"


def test_deactivate_then_activate_mid_walk(ros):
    """Fall 3: inactive, the robot's own balance holds it on the feet that are down; active again, the node
    continues the walk when the robot can still walk it, else stands on those feet and takes the rest up shifted."""
    setup = start_walk_nodes(ros, record_true_zmp=True)
    adapted = adapted_recorder(ros)
    lifecycle = Lifecycle(ros)
    absolute = publish_walk(ros, straight_plan(), delay=0.5, diagnostics=setup.diagnostics)
    t0 = absolute.steps[0].t
    short = inactive_between(ros, setup, lifecycle, t0 + 1.3, t0 + 1.33)
    long = inactive_between(ros, setup, lifecycle, t0 + LEFT_SWING, t0 + LEFT_SWING + 0.3)
    wall = time.monotonic()
    resume(ros)
    taken_up = wait_plan_status(ros, setup.diagnostics, lambda s: "shifted by" in s.message, wall, timeout=60.0,
                                message="the rest of the walk taken up, shifted")
    print(f"inactive 0.03 s at 1.3 s: {short.level} {short.message!r}; 0.3 s at {LEFT_SWING} s:"
          f" {long.level} {long.message!r}; then {taken_up.level} {taken_up.message!r}")
    final = walked(adapted)
    figures = finish(ros, setup, final, "deactivated 0.03 s at 1.3 s, 0.3 s at 2.2 s", t0)
    figures["jerk_peak_after_activation"] = jerk_peak(setup, t0 + LEFT_SWING + 0.3, t0 + LEFT_SWING + 0.6)
    print(format_figures("deactivate/activate", {k: figures[k] for k in ("jerk_peak_after_activation",)}))
    assert "continued" in short.message, short.message
    assert "stopped" in long.message and "standing" in long.message, long.message
    where = [(s.foot, round(s.x, 6), round(s.y, 6)) for s in final.steps]
    assert where == [(s.foot, round(s.x, 6), round(s.y, 6)) for s in absolute.steps][-len(where):], \
        "the rest of the walk is the plan's"
    assert final.last_touchdown > absolute.last_touchdown + 0.3, "the rest of the walk was not shifted"
    check_physical(setup, figures, t0)
    assert figures["plan_status_end"] == "finished"


def test_a_restarted_fake_robot_ends_the_walk_and_the_node_starts_afresh(ros):
    """Fall 4: a clock that jumps back, then a state far from the estimate: the node ends the plan and
    re-initializes; the robot stands where it is; a new walk completes."""
    setup = start_walk_nodes(ros, robot_params={"initial_com_x": 0.6}, record_true_zmp=True)
    first = publish_walk(ros, walking_plan(steps=2, start=(0.6, 0.0, 0.0)), delay=0.5, diagnostics=setup.diagnostics)
    paused = pause_at(ros, setup.diagnostics, first.steps[0].t + 1.5)  # the right foot in the air
    wall = time.monotonic()
    setup.robot = restart_process(ros, setup.robot, robot_restart_params())  # clock back to 100 s, CoM at the origin
    reset = wait_plan_status(ros, setup.diagnostics, reinitialized_since(0, "the clock jumped back"), wall,
                             timeout=60.0, message="the mpc node re-initialized after the clock jumped back")
    wait_until_ros_time(ros, ros.node.now() + 2.0)
    drift = standing_still(setup, wall, np.zeros(2))
    status = setup.diagnostics.latest(MPC_STATUS)
    print(f"robot restarted at {paused:.2f} s (clock back to 100 s): {reset.level} {reset.message!r};"
          f" CoM within {drift * 1e3:.1f} mm of the origin; then plan_status={status.value('plan_status')}")
    assert drift < 0.005
    assert status.value("plan_status") == "none" and status.value("plan_steps") == "0", status.values

    second = publish_walk(ros, walking_plan(steps=2), delay=0.5, diagnostics=setup.diagnostics)
    figures = finish(ros, setup, second, "walk after the restart", second.steps[0].t)
    check_physical(setup, figures, second.steps[0].t)

    # Restarted again with the clock going on, the robot at the origin: 0.2 m from where the node expects it.
    stopped = pause_at(ros, setup.diagnostics, ros.node.now())
    wall = time.monotonic()
    resets = int(mpc_number(setup.diagnostics.latest(MPC_STATUS), "reinitializations"))
    setup.robot = restart_process(ros, setup.robot, robot_restart_params(lockstep_start=stopped + PERIOD))
    moved = wait_plan_status(ros, setup.diagnostics, reinitialized_since(resets, "from its prediction"), wall,
                             timeout=60.0, message="the mpc node re-initialized on a state far from its estimate")
    wait_until_ros_time(ros, stopped + 1.5)
    drift = standing_still(setup, wall, np.zeros(2))
    print(f"robot restarted at {stopped:.2f} s at the origin: {moved.level} {moved.message!r};"
          f" CoM within {drift * 1e3:.1f} mm of the origin")
    assert drift < 0.005
    assert setup.mpc.alive(), setup.mpc.tail()


def test_plans_before_the_first_state_resent_and_long(ros):
    """A plan that comes before any state is held and admitted at the first one; resent, it is a no-op; a plan of
    999 poses does not delay a tick (every state answered by its own command, no lockstep timeout)."""
    node = ros.node
    setup = WalkSetup(mpc=None, robot=None, jerk=node.record_jerk(), com=node.record_com_state(),  # type: ignore
                      true_zmp=node.record_true_zmp(), diagnostics=node.record_diagnostics(), lockstep=True)
    adapted = adapted_recorder(ros)
    mpc_params, robot_params = lockstep_params(None, None)
    node.use_sim_time()
    setup.mpc = ros.start_mpc(mpc_params)
    ros.wait_for(lambda: setup.diagnostics.of(MPC_STATUS), 30.0, "the mpc node's status")
    node.wait_for_subscribers(node.plan_publisher, 1, 30.0, processes=ros.processes)
    start = FakeRobotSettings().lockstep_start
    plan = walking_plan(steps=4)
    late = 2.5  # the first lift-off, 2.5 s before the robot's clock starts
    t0 = start - late - (plan.steps[1].t + DEFAULTS.double_support_duration)
    message = plan_message(plan, t0)
    wall = time.monotonic()
    node.publish_plan(message)
    held = wait_plan_status(ros, setup.diagnostics, lambda s: s.value("plan_status", "").startswith("pending"), wall,
                            timeout=30.0, message="the plan held until the first state")
    time.sleep(0.5)
    assert walked(adapted) is None, "a plan was walked before any state"
    setup.robot = ros.start_fake_robot(robot_params)
    wait_nodes_ready(ros, setup, 30.0)
    shifted = wait_plan_status(ros, setup.diagnostics, lambda s: "shifted by" in s.message, wall, timeout=30.0,
                               message="the held plan admitted at the first state, shifted")
    shift = float(shifted.message.split("shifted by ")[1].split(" s")[0])
    print(f"plan before the first state: {held.value('plan_status')!r}; at the first state: {shifted.message!r}")
    # Lifting off min_lift_off_lead after the first state the node took: that state is the robot's first, or a
    # few steps later when a loaded machine made the node miss the first ones (the robot steps on then).
    assert late + DEFAULTS.min_lift_off_lead - 0.02 <= shift <= late + DEFAULTS.min_lift_off_lead + 0.5, shift
    absolute = plan.shifted(t0 + shift)
    taken = walked(adapted)
    accepted = mpc_number(setup.diagnostics.latest(MPC_STATUS), "plans_accepted")
    rejected = int(setup.diagnostics.latest(MPC_STATUS).value("rejected_messages"))
    plans_told = len(adapted)
    for k in range(40):  # a 20 Hz republisher, half of the resends stamped anew
        if k % 2:
            set_stamp(message.header.stamp, node.now())
        node.publish_plan(message)
        time.sleep(0.05)
    figures = finish(ros, setup, absolute, f"plan before the first state, shifted by {shift:.3f} s, resent 40 times",
                     absolute.steps[0].t)
    last = setup.diagnostics.latest(MPC_STATUS)
    resent = mpc_number(last, "plans_resent")
    print(f"resends: plans_resent={resent}, plans_accepted={last.value('plans_accepted')},"
          f" rejected_messages={last.value('rejected_messages')}")
    assert taken is not None and [s.t for s in taken.steps] == pytest.approx([s.t for s in absolute.steps], abs=1e-6)
    assert 0 < resent <= 40 and mpc_number(last, "plans_accepted") == accepted
    assert int(last.value("rejected_messages")) == rejected and len(adapted) == plans_told, "a resend changed the walk"
    check_physical(setup, figures, absolute.steps[0].t)

    # 999 poses (within max_plan_steps), from where the robot stands; resent; then cancelled.
    long_plan = walking_plan(steps=997, start=(float(absolute.final_stance_center[0]), 0.0, 0.0))
    t_long = node.now() + 1.0
    timeouts_before = int(setup.diagnostics.latest(ROBOT_STATUS).value("lockstep_timeouts"))
    wall = time.monotonic()
    node.publish_plan(plan_message(long_plan, t_long))
    wait_plan_status(ros, setup.diagnostics, lambda s: s.value("plan_steps") == str(len(long_plan)), wall,
                     timeout=30.0, message="the 999-pose plan taken")
    for _ in range(10):
        node.publish_plan(plan_message(long_plan, t_long))
        time.sleep(0.05)
    wait_until_ros_time(ros, t_long + 3.0)
    robot_then = setup.diagnostics.latest(ROBOT_STATUS)  # before the cancel
    node.publish_plan(PathMsg(header=message.header))  # cancel: stand after the footstep in progress
    wait_until_ros_time(ros, t_long + 3.0 + 2.5)
    stamps = [m.stamp for m in setup.jerk.snapshot()[0] if t_long - 1.0 <= m.stamp <= t_long + 3.0]
    ticks = stamp_figures(stamps, t_long - 1.0, t_long + 3.0, PERIOD)
    ticks["repeated_stamps"] = len(stamps) - len({round(t, 9) for t in stamps})
    ticks["lockstep_timeouts"] = int(robot_then.value("lockstep_timeouts")) - timeouts_before
    last = setup.diagnostics.latest(MPC_STATUS)
    print(format_figures("999-pose plan, 4 s of it, resent 10 times", ticks)
          + f"; then {last.value('plan_status')!r}")
    # Counted by the robot (a burst the test's recorder lost under load is no missed tick: ratio and max_gap_s
    # are printed): no step without the command answering its state; none of them a watchdog tick.
    assert ticks["lockstep_timeouts"] == 0 and ticks["repeated_stamps"] == 0, ticks
    assert last.value("plan_status").startswith("cancelled"), last.values
    assert int(last.value("rejected_messages")) == rejected
    robot = setup.diagnostics.latest(ROBOT_STATUS)
    assert robot.number("max_zmp_violation_m") <= VIOLATION_TOLERANCE and int(robot.value("foot_jumps")) == 0


def test_an_incompatible_footstep_plan_publisher_is_reported(ros):
    """A volatile or best-effort publisher never matches the latched plan topic: the status names the topic, the
    publisher and the policy (WARN), until that publisher is gone. (The robot standing, in lockstep: its state
    never goes stale, whatever the load, so nothing worse than the WARN shows.)"""
    setup = start_walk_nodes(ros)
    diagnostics, mpc = setup.diagnostics, setup.mpc
    ros.wait_for(lambda: any(s.level == OK for s in diagnostics.of(MPC_STATUS)), 30.0, "the mpc node standing, OK")
    graph = ros.node.node
    for policy, qos in (
            ("durability", QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                      durability=DurabilityPolicy.VOLATILE)),
            ("reliability", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                                       durability=DurabilityPolicy.TRANSIENT_LOCAL))):
        publisher = graph.create_publisher(PathMsg, "footstep_plan", qos)
        wall = time.monotonic()
        status = wait_plan_status(ros, diagnostics, lambda s: policy in s.value("footstep_plan_qos", ""), wall,
                                  timeout=30.0, message=f"the {policy} mismatch reported")
        report = status.value("footstep_plan_qos")
        print(f"{policy}: {status.level} {status.message!r}; footstep_plan_qos={report!r}")
        assert report.startswith("footstep_plan: incompatible QoS of /integration_test")
        assert (status.level, status.message) == (WARN, report)
        graph.destroy_publisher(publisher)
        wall = time.monotonic()
        wait_plan_status(ros, diagnostics, lambda s: s.value("footstep_plan_qos") == "ok", wall, timeout=30.0,
                         message="the mismatch cleared once the publisher is gone")
    assert mpc.alive(), mpc.tail()


# ------------------------------------------------------------ in-process
@pytest.fixture
def loops(request, monkeypatch):
    """rclpy's default context on a private domain for :class:`test_node_inputs.Loop`; the loops made, closed."""
    lease = allocate_domain(request.node.nodeid)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain_id))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init()
    made: list[Loop] = []
    try:
        yield made
    finally:
        for loop in made:
            loop.close()
        rclpy.shutdown()
        lease.release()


def test_a_rejected_plan_resent_stays_reported_and_counts_once(loops):
    """A republisher of a plan the node rejects: one rejection (WARN, logged once), reported as long as it is
    resent, then the walk again; the walk never changes."""
    plan = walk()
    loop = Loop(plan)
    loops.append(loop)
    loop.run(plan.steps[2].t)
    elsewhere = walk(delay=loop.t - T0 + 0.5, start=(1.0, 0.0, 0.0))  # its stance 1 m from the robot's
    for _ in range(20):  # 2 s at 10 Hz
        loop.send_plan(elsewhere)
        loop.run(loop.t + 0.1)
    values = loop.values()
    assert (values["rejected_messages"], values["plans_resent"], values["plans_accepted"]) == ("1", "19", "1")
    assert values["plan_status"].startswith("rejected: steps[0]"), values  # 2 s after the rejection: resent
    loop.run(loop.t + 1.5)
    assert loop.values()["plan_status"] == "walking"
    loop.run(plan.last_touchdown + 2.0)
    completes(loop, plan)


def test_use_sim_time_switched_mid_walk_ends_the_walk(loops):
    """The clock changes (ROS time deactivated): the plan's times mean nothing on it, the node re-initializes."""
    plan = walk()
    loop = Loop(plan)
    loops.append(loop)
    loop.run(plan.steps[3].t)
    assert loop.node.controller.plan is not None and loop.node.estimator.has_state
    assert loop.node.set_parameters([Parameter("use_sim_time", value=False)])[0].successful
    conditions, values = loop.node.report(time.time())  # (the status shows "stale state" until a state comes)
    notes = [c.message for c in conditions if c is not None and level_of(c.level) == WARN]
    assert any(n.startswith("the clock changed (use_sim_time: ROS time deactivated): walk ended, re-initialized")
               for n in notes), notes
    assert (values["reinitializations"], values["last_reinitialization"]) == (
        1, "the clock changed (use_sim_time: ROS time deactivated)")
    assert loop.node.controller.plan is None and not loop.node.estimator.has_state and not loop.node.feet.has_feet
