"""Bad inputs to the mpc node: it stays alive, keeps commanding finite jerks and says why.

Plans, a cancel, non-finite states, standing without a plan and a good plan
after bad ones are checked in closed loop with the fake robot, in lockstep
(simulated time owned by the robot, both nodes on ``use_sim_time``: what the
node answers does not depend on the load; a bad plan comes with the
simulation paused, at one instant). A stale state is checked in lockstep too, the robot's states held back
by the test's relay; a missing state on the mpc node alone (wall clock: it
never gets a state, whatever the load).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from ros_harness import (
    ERROR,
    MPC_NAME,
    MPC_STATUS,
    OK,
    ROBOT_STATUS,
    WARN,
    check_jerks_finite,
    confirm_plan_link,
    format_figures,
    jerk_xyz,
    pause_at,
    plan_message,
    plan_steps,
    position_xy,
    publish_walk,
    raw_path,
    resume,
    start_walk_nodes,
    wait_plan_status,
    wait_until_ros_time,
    walk_figures,
)
from test_integration_faults import StateRelay, hold_states_back
from test_integration_faults import start_nodes as start_relayed_nodes

from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.settings import ControllerSettings

pytestmark = pytest.mark.ros

DEFAULTS = ControllerSettings()
PERIOD = DEFAULTS.control_period


def start_mpc_alone(ros, params=None):
    """The mpc node alone, without any com_state."""
    jerk = ros.node.record_jerk()
    diagnostics = ros.node.record_diagnostics()
    mpc = ros.start_mpc(params)
    ros.wait_for(lambda: len(jerk) > 0, 15.0, "first jerk_command")
    ros.wait_for(lambda: diagnostics.of(MPC_STATUS), 5.0, "mpc diagnostics")
    return mpc, jerk, diagnostics


def start_standing(ros, params=None):
    """The mpc node with the fake robot standing at the origin, in lockstep (simulated time, both on
    ``use_sim_time``): the node's answers do not depend on the load. Returns (mpc, jerk, diagnostics, setup)."""
    setup = start_walk_nodes(ros, params)
    return setup.mpc, setup.jerk, setup.diagnostics, setup


def publish_and_expect_walking(ros, diagnostics, plan, delay: float = 0.5):
    """Publish ``plan`` (relative times) to start ``delay`` s from now; wait until the mpc node walks it."""
    ros.node.wait_for_subscribers(ros.node.plan_publisher, 1, processes=ros.processes)
    t = time.monotonic()
    ros.node.publish_plan(plan_message(plan, ros.node.now() + delay))
    return wait_plan_status(
        ros, diagnostics, lambda s: s.value("plan_status") == "walking" and s.value("plan_steps") == str(len(plan)),
        t, timeout=8.0, message=f"plan of {len(plan)} steps accepted")  # a late reader match takes 1-3 s


def assert_alive_and_finite(ros, mpc, jerk, seconds: float = 0.3):
    count = len(jerk)
    ros.wait_for(lambda: len(jerk) >= count + int(seconds / PERIOD * 0.5), seconds + 20.0, "jerk_command keeps coming")
    assert mpc.alive(), mpc.tail()
    check_jerks_finite(jerk)


def rejected(status) -> bool:
    return (status.value("plan_status") or "").startswith("rejected")


# ---------------------------------------------------------------- bad plans
def _too_many(now: float):
    plan = walking_plan(steps=9998, single_support_duration=0.2)  # 10,000 poses > max_plan_steps = 1000
    return raw_path(plan_steps(plan.shifted(now + 0.5)))


def _stamps_not_increasing(now: float):
    steps = plan_steps(walking_plan(steps=4).shifted(now + 0.5))
    foot, x, y, yaw, _ = steps[3]
    steps[3] = (foot, x, y, yaw, steps[2][4])  # same touchdown time as the previous step
    return raw_path(steps)


def _stamps_decreasing(now: float):
    steps = plan_steps(walking_plan(steps=4).shifted(now + 0.5))
    foot, x, y, yaw, _ = steps[4]
    steps[4] = (foot, x, y, yaw, steps[3][4] - 0.3)
    return raw_path(steps)


def _unknown_foot(now: float):
    steps = plan_steps(walking_plan(steps=4).shifted(now + 0.5))
    steps[3] = ("left_foot",) + steps[3][1:]
    return raw_path(steps)


def _wrong_frame(now: float):
    return raw_path(plan_steps(walking_plan(steps=4).shifted(now + 0.5)), frame="map")


def _too_far(now: float):
    steps = plan_steps(walking_plan(steps=4).shifted(now + 0.5))
    foot, x, y, yaw, t = steps[3]
    steps[3] = (foot, x + 1.0, y, yaw, t)  # about 1 m from the previous step > max_step_length = 0.6 m
    return raw_path(steps)


def _nan_position(now: float):
    steps = plan_steps(walking_plan(steps=4).shifted(now + 0.5))
    foot, x, y, yaw, t = steps[3]
    steps[3] = (foot, math.nan, y, yaw, t)
    return raw_path(steps)


def _zero_quaternion(now: float):
    steps = plan_steps(walking_plan(steps=4).shifted(now + 0.5))
    foot, x, y, yaw, t = steps[3]
    steps[3] = (foot, x, y, (0.0, 0.0, 0.0, 0.0), t)
    return raw_path(steps)


def _feet_not_alternating(now: float):
    steps = plan_steps(walking_plan(steps=4).shifted(now + 0.5))
    steps[3] = (steps[2][0],) + steps[3][1:]
    return raw_path(steps)


#: (id, builder(now) → Path, words one of which the reason must contain)
BAD_PLANS = [
    ("too_many_steps", _too_many, ("max_plan_steps", "10000", "steps")),
    ("stamps_equal", _stamps_not_increasing, ("increas", "stamp", "time", ".t")),
    ("stamps_decreasing", _stamps_decreasing, ("increas", "stamp", "time", ".t")),
    ("unknown_foot_id", _unknown_foot, ("foot",)),
    ("wrong_frame", _wrong_frame, ("frame",)),
    ("step_too_far", _too_far, ("max_step_length",)),
    ("nan_position", _nan_position, ("finite", "nan")),
    ("zero_quaternion", _zero_quaternion, ("quaternion", "orientation", "norm")),
    ("feet_not_alternating", _feet_not_alternating, ("alternat",)),
]


@pytest.mark.parametrize("builder, words", [b[1:] for b in BAD_PLANS], ids=[b[0] for b in BAD_PLANS])
def test_bad_plan_rejected_previous_plan_stays(ros, builder, words):
    mpc, jerk, diagnostics, _ = start_standing(ros)
    plan = walking_plan(steps=4)
    confirm_plan_link(ros, diagnostics, plan)
    publish_and_expect_walking(ros, diagnostics, plan, delay=5.0)
    held = pause_at(ros, diagnostics, ros.node.now())  # the bad plan comes at this instant, in the initial stance

    t_bad = time.monotonic()
    ros.node.publish_plan(builder(held))
    status = wait_plan_status(ros, diagnostics, rejected, t_bad, timeout=10.0, message="plan_status rejected")
    resume(ros)
    reason = status.value("plan_status")
    print(f"{status.level=} {status.message=!r} plan_status={reason!r}")
    assert status.level >= WARN, f"rejection reported at level {status.level}"
    assert any(w in reason.lower() for w in words), f"reason {reason!r} names none of {words}"
    # The previous plan stays.
    assert status.value("plan_steps") == str(len(plan))
    assert_alive_and_finite(ros, mpc, jerk)
    detail = reason.split(":", 1)[-1].strip()
    log = mpc.output()
    assert "reject" in log.lower() or detail[:20] in log, "no warning logged"


def test_huge_plan_keeps_the_control_period(ros):
    """A plan of 10,000 poses (over max_plan_steps) is refused without stopping the control loop.

    The spec: such a plan "is rejected before converting anything", and the node
    publishes every control period. rclpy converts the whole message to Python
    before the callback runs, so the length check alone does not achieve it.
    """
    # zmp_reference carries the node's tick time. In lockstep a node busy converting would pause simulated
    # time, not open a gap in it: what is checked is that no tick is lost to the huge plan (the wall-clock
    # cost is printed, not asserted: it depends on the load; the length check before any conversion is
    # tested in-process, test_node_callbacks.py).
    ticks = ros.node.record_zmp_reference()
    mpc, _, diagnostics, _ = start_standing(ros)
    confirm_plan_link(ros, diagnostics, walking_plan(steps=4))
    publish_and_expect_walking(ros, diagnostics, walking_plan(steps=4), delay=5.0)
    msg = _too_many(ros.node.now())
    t, ros_t = time.monotonic(), ros.node.now()
    ros.node.publish_plan(msg)
    wait_plan_status(ros, diagnostics, rejected, t, timeout=20.0, message="the huge plan rejected")
    wall = time.monotonic() - t
    wait_until_ros_time(ros, ros_t + 1.2)
    stamps = np.array(sorted({m.stamp for m in ticks.stamped_since(ros_t - 0.2)}))
    gaps = np.diff(stamps)
    print(f"huge plan: rejected, reported {wall:.3f} s (wall) after its publication; max zmp_reference (tick)"
          f" stamp gap {gaps.max() * 1e3:.0f} ms (simulated) at {stamps[gaps.argmax()] - ros_t:+.3f} s")
    assert mpc.alive()
    assert gaps.max() < 1.5 * PERIOD, f"no tick for {gaps.max() * 1e3:.0f} ms of simulated time"


def test_empty_plan_cancels_and_stands(ros):
    """Cancelled mid-step: the mpc node finishes the step in progress and stands; the robot keeps its feet."""
    mpc, jerk, diagnostics, setup = start_standing(ros)
    plan = walking_plan(steps=4)
    absolute = publish_walk(ros, plan, delay=0.5, diagnostics=diagnostics)
    t_cancel = pause_at(ros, diagnostics, absolute.steps[2].t + 0.4, exact=True)  # step 3 swinging
    t = time.monotonic()
    ros.node.publish_plan(raw_path([]))
    status = wait_plan_status(ros, diagnostics, lambda s: s.level == WARN and cancelled(s), t, timeout=10.0,
                              message="WARN and plan_status cancelled after an empty plan")
    resume(ros)
    print(f"empty plan at plan time {t_cancel - absolute.steps[0].t:.2f} s: {status.message=!r} values={status.values}")
    wait_until_ros_time(ros, absolute.steps[3].t + 3.0)
    assert_alive_and_finite(ros, mpc, jerk)
    robot = [s for s in diagnostics.of(ROBOT_STATUS) if s.stamp >= t_cancel]
    assert robot and not [s for s in robot if s.level == ERROR], sorted({s.message for s in robot if s.level == ERROR})
    # Its feet moved only as commanded: the step in progress landed, both feet stayed on the ground.
    last = diagnostics.latest(ROBOT_STATUS)
    assert (last.value("feet_in_contact"), last.value("foot_jumps")) == ("left,right", "0"), last.values
    assert cancelled(diagnostics.latest(MPC_STATUS))
    # Standing on the last two soles: between the stance foot and the one that was swinging.
    com = position_xy(setup.com.last())
    middle = (np.array([absolute.steps[2].x, absolute.steps[2].y]) + np.array([absolute.steps[3].x,
                                                                                absolute.steps[3].y])) / 2.0
    assert np.linalg.norm(com - middle) < 0.02, (com, middle)


def cancelled(status) -> bool:
    return (status.value("plan_status") or "").startswith(("cancelled", "none"))


# --------------------------------------------------------------- bad state
def test_stale_state_goes_open_loop_then_resumes(ros):
    """The robot standing, its state stream held back 0.5 s (lockstep: the test's relay holds the states, the
    simulation goes on): ERROR ``stale state`` on open loop, commands all the while; back: closed loop, no ERROR.
    (The same mid-walk, judged from the walk: ``test_integration_faults``.)"""
    relay = StateRelay(ros)
    setup = start_relayed_nodes(ros, relay=True)
    ros.wait_for(lambda: (s := setup.diagnostics.latest(MPC_STATUS)) and s.level != ERROR, 30.0,
                 "no ERROR with a fresh state")
    t_gap = pause_at(ros, setup.diagnostics, ros.node.now() + 0.5)
    _, during, t_back, wall_back = hold_states_back(ros, setup, relay, t_gap)
    print(f"state held back from {t_gap:.3f} s to {t_back:.3f} s ({relay.held} messages);"
          f" during: {sorted({(s.level, s.message.split(':')[0], s.value('control')) for s in during})}")
    assert all(s.level == ERROR and "stale" in s.message and "open loop" in s.message for s in during), \
        sorted({s.message for s in during})
    assert all(s.value("control") == "open loop" for s in during), sorted({s.value("control") for s in during})
    commands = [m for m in setup.jerk.snapshot()[0] if t_gap <= m.stamp < t_back]
    assert commands, "no jerk_command while the state was held back"
    ok = wait_plan_status(ros, setup.diagnostics, lambda s: s.level != ERROR, wall_back, timeout=30.0,
                          message="no ERROR once the state is back")
    assert ok.value("control") == "closed loop", ok.values
    assert_alive_and_finite(ros, setup.mpc, setup.jerk)


def test_no_state_at_start_is_stale(ros):
    mpc, jerk, diagnostics = start_mpc_alone(ros)
    t = time.monotonic()
    status = wait_plan_status(ros, diagnostics, lambda s: s.level == ERROR and "stale" in s.message.lower(), t - 5,
                              message="ERROR stale state without any com_state")
    ros.wait_for(lambda: len(jerk) > 20, 10.0, "jerks")
    assert all(np.all(jerk_xyz(m) == 0.0) for m in jerk.snapshot()[0])
    assert status.value("plan_status") == "none"
    assert_alive_and_finite(ros, mpc, jerk)


@pytest.mark.parametrize("com, velocity", [
    ((math.nan, 0.0), (0.0, 0.0)),
    ((0.0, math.inf), (0.0, 0.0)),
    ((0.0, 0.0), (-math.inf, math.nan)),
], ids=["nan_position", "inf_position", "inf_nan_velocity"])
def test_non_finite_state_rejected(ros, com, velocity):
    mpc, jerk, diagnostics, _ = start_standing(ros)  # the good states: the robot's, in lockstep (never stale)
    source = ros.node.state_source()
    source.pause()  # only the injected ones
    source.wait_matched(MPC_NAME, processes=ros.processes)  # else the injected states may be lost
    ros.wait_for(lambda: (s := diagnostics.latest(MPC_STATUS)) and s.level != ERROR, 10.0, "no ERROR with a fresh state")
    before = int(diagnostics.latest(MPC_STATUS).value("rejected_messages"))
    t = time.monotonic()
    source.inject(10, com, velocity)  # beside the good 100 Hz stream
    # (com_state is best effort, depth 1: under load some of the 10 are lost before the node takes them)
    status = wait_plan_status(ros, diagnostics, lambda s: int(s.value("rejected_messages")) >= before + 1, t,
                              timeout=20.0, message="more rejected messages")
    warned = [s for s in diagnostics.of(MPC_STATUS, t) if s.level >= WARN]
    print(f"non-finite state: rejected_messages {before} → {status.value('rejected_messages')};"
          f" WARN messages {sorted({s.message for s in warned})}")
    assert warned, "no WARN for non-finite com_state"
    assert any(w in s.text() for s in warned for w in ("finite", "nan", "inf", "com_state", "rejected")), \
        "the WARN does not say why"
    assert not [s for s in diagnostics.of(MPC_STATUS, t) if s.level == ERROR], "good state kept coming: no ERROR"
    assert_alive_and_finite(ros, mpc, jerk)
    assert np.abs(np.array([jerk_xyz(m) for m in jerk.since(t)])).max() < 1.0, "at rest: small jerks"


# ------------------------------------------------------- closed loop checks
def test_no_plan_robot_stands(ros):
    start = (0.3, -0.2)
    setup = start_walk_nodes(ros, robot_params={"initial_com_x": start[0], "initial_com_y": start[1]})
    t0 = ros.node.now()
    wait_until_ros_time(ros, t0 + 3.0)  # 3 s standing (simulated: lockstep)
    coms = np.array([position_xy(m) for m in setup.com.stamped_since(t0)])
    drift = float(np.linalg.norm(coms - start, axis=1).max())
    status = setup.diagnostics.latest(MPC_STATUS)
    robot = setup.diagnostics.latest(ROBOT_STATUS)
    print(f"no plan: CoM drift {drift * 1000:.2f} mm over {len(coms)} samples; mpc {status.level} {status.message!r}"
          f" plan_status={status.value('plan_status')}; robot {robot.level} {robot.message!r}")
    assert drift < 0.01
    assert status.value("plan_status") == "none"
    # Without a plan the mpc node commands no feet (no walking_trajectory): the robot's physical feet stay
    # unknown, it stands as it started and says so, never an ERROR, no foot moved.
    assert robot.level == OK and "no walking_trajectory" in robot.message.lower(), robot.message
    assert (robot.value("feet_in_contact"), robot.value("foot_jumps")) == ("unknown", "0"), robot.values
    robot_errors = [s for s in setup.diagnostics.of(ROBOT_STATUS) if s.level >= ERROR]
    assert not robot_errors, sorted({s.message for s in robot_errors})
    check_jerks_finite(setup.jerk)
    assert setup.mpc.alive() and setup.robot.alive()


def test_bad_plans_then_good_plan_walks(ros):
    setup = start_walk_nodes(ros)
    com0 = position_xy(setup.com.last())
    confirm_plan_link(ros, setup.diagnostics, walking_plan(steps=4))
    t_bad_start, ros_bad_start = time.monotonic(), ros.node.now()
    published = {}
    # All of them, the 10,000-pose plan too: the fake robot does not read plans (its feet follow
    # walking_trajectory only), the mpc node refuses that one before converting it.
    for name, builder, words in BAD_PLANS:
        t = time.monotonic()
        published[name] = round(t - t_bad_start, 2)
        # Far ahead: in lockstep simulated time runs as fast as the nodes answer; a plan wrongly taken
        # would then only start walking long after the test has seen it rejected and moved on.
        ros.node.publish_plan(builder(ros.node.now() + 60.0))
        status = wait_plan_status(
            ros, setup.diagnostics,
            lambda s: rejected(s) and any(w in s.value("plan_status").lower() for w in words), t,
            message=f"{name} rejected")
        assert status.level >= WARN
    ros.node.publish_plan(raw_path([]))
    coms = np.array([position_xy(m) for m in setup.com.snapshot()[0]])
    assert float(np.linalg.norm(coms - com0, axis=1).max()) < 0.01, "moved while refusing plans"
    # The fake robot kept publishing its state through the bad plans, one a step of simulated time (lockstep:
    # a stall of either process pauses the simulation, it does not open a gap in it).
    bad_phase = np.array(sorted({m.stamp for m in setup.com.stamped_since(ros_bad_start)}))
    assert len(bad_phase) > 1, f"{len(bad_phase)} com_state during the bad plans"
    state_gap = float(np.diff(bad_phase).max())
    stale = [s for s in setup.diagnostics.of(MPC_STATUS, t_bad_start) if "stale" in s.message]
    print(f"bad plans: {time.monotonic() - t_bad_start:.2f} s, com_state max gap {state_gap * 1e3:.0f} ms,"
          f" mpc stale reports {len(stale)} at {[round(s.receipt - t_bad_start, 2) for s in stale]}"
          f" (published at {published})")
    assert state_gap < 1.5 * PERIOD, f"fake robot stopped publishing com_state for {state_gap:.2f} s"
    assert not stale

    plan = walking_plan(steps=4)
    absolute = publish_walk(ros, plan, delay=0.5, diagnostics=setup.diagnostics)
    t_start = time.monotonic()
    wait_plan_status(ros, setup.diagnostics, lambda s: s.value("plan_status") == "walking", t_start, timeout=30.0)
    wait_until_ros_time(ros, absolute.last_touchdown + 3.0)
    figures = walk_figures(setup, absolute, absolute.steps[0].t, absolute.last_touchdown + 3.0, PERIOD)
    print(format_figures("good plan after bad ones", figures))
    check_jerks_finite(setup.jerk)
    assert figures["robot_errors"] == 0, figures["robot_error_messages"]
    assert figures["max_zmp_violation_m"] <= 0.001
    assert figures["foot_jumps"] == 0, figures  # no foot teleported (the robot's physical feet)
    assert figures["final_com_error_m"] < 0.02, figures["final_com"]
    assert setup.diagnostics.latest(MPC_STATUS).value("plan_status") == "finished"
    assert setup.mpc.alive() and setup.robot.alive()
