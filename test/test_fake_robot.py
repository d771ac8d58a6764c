"""The fake robot without ROS (:class:`RobotSimulation`) and its node's lockstep loop, callbacks called directly.

* ``command_timeout``: a command stream that stalls mid weight transfer leaves
  the unprotected robot (``command_timeout`` 0, the last jerk held) outside its
  support polygon, and the protected one (the default) inside it, at rest;
* a cancelled plan keeps the feet: the footstep in progress lands, then the
  robot stands on its last two soles (it never reports ``no plan`` mid-step);
* lockstep: the clock and the measurements of one instant, then nothing until
  the command answering them; a timeout steps on; a pause holds.

The walk is driven by the core's controller, offline (the mpc node's
controller, at its control period, from the robot's exact state).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.ros.fake_robot_node import (
    FakeRobotSettings,
    RobotSimulation,
    balance_jerk,
    clip_into,
)
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.support_polygon import sole

CONTROLLER = ControllerSettings()
PERIOD = CONTROLLER.control_period
PLAN = walking_plan(steps=6)
#: Touchdown whose double support the commands stall in (the weight goes from one foot to the other).
TOUCHDOWN = 4


def walk(sim: RobotSimulation, until: float, controller: WalkingController | None = None) -> WalkingController:
    """Command ``sim`` with the controller every control period from the plan's start until ``until`` (s)."""
    controller = controller or WalkingController(CONTROLLER)
    if controller.plan is None:
        controller.set_plan(PLAN)
    t = sim.robot.time if sim.robot.time is not None else PLAN.steps[0].t
    sim.advance(t)
    while t < until - 1e-9:
        state = sim.robot.state
        solution = controller.step(t, state[0].copy(), state[1].copy(), sim.model.zmp(state))
        sim.command(t, solution.jerk)
        t = round(t + PERIOD, 9)
        sim.advance(t)
    return controller


def simulation(**values) -> RobotSimulation:
    sim = RobotSimulation(dataclasses.replace(FakeRobotSettings(), **values))
    sim.set_plan(PLAN.steps[0].t, PLAN)
    return sim


def stall_mid_weight_transfer(command_timeout: float) -> tuple[RobotSimulation, float]:
    """Walk to mid double support after touchdown :data:`TOUCHDOWN`, then 3 s without a command."""
    sim = simulation(command_timeout=command_timeout)
    t_stall = PLAN.steps[TOUCHDOWN].t + 0.05
    walk(sim, t_stall)
    assert sim.balance.max_violation == 0.0, "the walk itself left the polygon"
    for k in range(1, 301):
        sim.advance(t_stall + k * PERIOD)
    return sim, t_stall


def test_stalled_commands_mid_weight_transfer_keep_the_zmp_in_the_polygon_with_the_timeout() -> None:
    sim, t_stall = stall_mid_weight_transfer(0.05)
    assert sim.balancing
    assert sim.balance.max_violation == 0.0, f"ZMP left the polygon by {sim.balance.max_violation * 1e3:.1f} mm"
    # The feet that were down stay down: the robot stands on the double support it was in, at rest over it.
    polygon = sim.polygon(t_stall + 3.0)
    both = PLAN.steps[TOUCHDOWN - 1], PLAN.steps[TOUCHDOWN]
    for step in both:
        assert polygon.contains(np.array([step.x, step.y]), 1e-9)
    assert np.abs(sim.robot.state[1]).max() < 1e-3
    assert np.linalg.norm(sim.robot.state[0] - polygon.centroid) < 0.01


def test_stalled_commands_without_the_timeout_hold_the_last_jerk_and_fall() -> None:
    sim, _ = stall_mid_weight_transfer(0.0)
    assert not sim.balancing
    assert sim.balance.max_violation > 0.05, sim.balance.max_violation


def test_commands_back_after_the_timeout_give_the_plan_back() -> None:
    sim = simulation()
    t = PLAN.steps[2].t + 0.3  # single support on step 2
    controller = walk(sim, t)
    sim.advance(t + 0.2)
    assert sim.balancing
    walk(sim, PLAN.last_touchdown + 2.0, controller)
    assert not sim.balancing and sim.timeline.plan is PLAN
    assert sim.balance.max_violation < 0.002, sim.balance.max_violation
    assert np.linalg.norm(sim.robot.state[0] - PLAN.final_stance_center) < 0.02


def test_cancelled_mid_step_the_robot_keeps_its_feet_until_both_are_down() -> None:
    sim = simulation()
    t_cancel = PLAN.steps[3].t + 0.4  # single support on step 3, step 4 swinging
    walk(sim, t_cancel)
    walked = sim.set_plan(t_cancel, None)
    assert walked is not None and len(walked) == 5 and walked.steps[-1] == PLAN.steps[4]
    # In the air until its touchdown: the stance foot alone, then both feet, for good.
    stance, landing = PLAN.steps[3], PLAN.steps[4]
    assert sim.polygon(t_cancel).contains(np.array([stance.x, stance.y]))
    assert not sim.polygon(t_cancel).contains(np.array([landing.x, landing.y]), 0.01)
    final = sim.polygon(landing.t + 5.0)
    assert final.contains(np.array([stance.x, stance.y])) and final.contains(np.array([landing.x, landing.y]))
    assert sim.polygon(landing.t + 5.0) is sim.polygon(landing.t + 50.0) or np.allclose(
        sim.polygon(landing.t + 5.0).vertices, sim.polygon(landing.t + 50.0).vertices)
    # What the mpc node does with it (finish the step in progress, stand): the robot stays inside.
    controller = WalkingController(CONTROLLER)
    controller.set_plan(walked)
    walk(sim, landing.t + 2.0, controller)
    assert sim.balance.max_violation < 0.001, sim.balance.max_violation


def test_cancelled_while_standing_keeps_the_stance() -> None:
    sim = simulation()
    sim.set_plan(PLAN.steps[0].t + 0.2, None)  # the initial stance, before any step
    polygon = sim.polygon(PLAN.steps[0].t + 10.0)
    for step in PLAN.steps[:2]:
        assert polygon.contains(np.array([step.x, step.y]))


def test_no_plan_is_no_polygon_and_a_cancel_without_plan_stays_so() -> None:
    sim = RobotSimulation(FakeRobotSettings())
    sim.advance(1.0)
    assert sim.set_plan(1.0, None) is None and sim.polygon(2.0) is None


def test_balance_law_zmp_wanted_is_inside_and_at_rest_it_commands_nothing() -> None:
    foot = sole(0.0, 0.0, 0.0, 0.2, 0.1)
    assert np.allclose(clip_into(foot, np.array([1.0, 0.0]), 0.01), [0.09, 0.0])
    assert np.allclose(clip_into(foot, np.array([0.02, 0.01]), 0.01), [0.02, 0.01])
    model = FakeRobotSettings().model
    rest = np.zeros((3, 2))
    rest[0] = foot.centroid
    assert np.allclose(balance_jerk(rest, model, foot, np.zeros(2), 2.0, 50.0, 0.01), 0.0)
    moving = rest.copy()
    moving[1] = [0.3, 0.0]  # DCM ahead: the ZMP goes forward, the CoM decelerates
    assert balance_jerk(moving, model, foot, np.zeros(2), 2.0, 50.0, 0.01)[0] < 0.0


def test_a_push_stamped_ahead_waits_for_its_stamp() -> None:
    sim = RobotSimulation(FakeRobotSettings(command_timeout=0.0))
    sim.advance(1.0)
    assert sim.push(1.5, np.array([0.1, 0.0])) == 1.5
    sim.advance(1.4999)
    assert sim.robot.state[1, 0] == 0.0
    sim.advance(1.6)
    assert sim.robot.state[1, 0] == pytest.approx(0.1)
    assert sim.robot.state[0, 0] == pytest.approx(0.1 * 0.1)  # moving from 1.5 s exactly
    assert sim.push(1.0, np.array([0.1, 0.0])) == 1.6  # passed: now


# ------------------------------------------------------------------ lockstep node
@pytest.fixture
def lockstep_robot(monkeypatch):
    """A lockstep fake robot node in a private context (no executor: callbacks called directly)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from rclpy.publisher import Publisher

    from lipm_mpc_ros.ros.fake_robot_node import FakeRobotNode

    sent: dict[str, list] = {"/clock": [], "/com_state": [], "/zmp_measured": []}

    def publish(publisher, msg) -> None:
        if publisher.topic_name in sent:
            sent[publisher.topic_name].append(_copy(msg))

    monkeypatch.setattr(Publisher, "publish", publish)
    context = Context()
    rclpy.init(context=context, domain_id=231)
    node = FakeRobotNode(context=context, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("lockstep_timeout", value=0.05)])
    yield node, sent
    node.destroy_node()
    rclpy.shutdown(context=context)


def _copy(msg):
    from rclpy.serialization import deserialize_message, serialize_message

    return deserialize_message(serialize_message(msg), type(msg))


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def answer(node, state_msg, jerk=(0.0, 0.0)):
    from geometry_msgs.msg import Vector3Stamped

    msg = Vector3Stamped()
    msg.header.frame_id, msg.header.stamp = "odom", state_msg.header.stamp
    msg.vector.x, msg.vector.y = jerk
    node.on_jerk(msg)


def test_lockstep_steps_once_per_answer_and_times_out_otherwise(lockstep_robot) -> None:
    import time

    from geometry_msgs.msg import Vector3Stamped
    from rclpy.parameter import Parameter

    node, sent = lockstep_robot
    start = FakeRobotSettings().lockstep_start
    assert _seconds(sent["/clock"][-1].clock) == start and len(sent["/com_state"]) == 1
    # A command that does not answer the latest state: held, no step.
    other = Vector3Stamped()
    other.header.frame_id = "odom"
    other.header.stamp.sec = 1
    node.on_jerk(other)
    assert len(sent["/com_state"]) == 1
    for k in range(1, 4):
        answer(node, sent["/com_state"][-1])
        assert len(sent["/com_state"]) == k + 1
        assert _seconds(sent["/clock"][-1].clock) == pytest.approx(start + k * PERIOD, abs=1e-9)
        assert _seconds(sent["/com_state"][-1].header.stamp) == pytest.approx(start + k * PERIOD, abs=1e-9)
    # Nothing answers: before lockstep_timeout of wall time, no step; after it, one step (counted), then any
    # command steps. (The wait is set back rather than slept through: no wall-clock race in the test.)
    node.lockstep.waiting_since = time.monotonic() + 3600.0
    node.on_lockstep_poll()
    assert len(sent["/com_state"]) == 4
    node.lockstep.waiting_since = time.monotonic() - 1.0
    node.on_lockstep_poll()
    assert len(sent["/com_state"]) == 5 and node.lockstep.timeouts == 1
    node.on_jerk(other)
    assert len(sent["/com_state"]) == 6
    answer(node, sent["/com_state"][-1])  # an answer again: strict from here
    node.on_jerk(other)
    assert len(sent["/com_state"]) == 7
    conditions, values = node.report(None)
    assert values["lockstep_timeouts"] == 1 and float(values["sim_time_s"]) == node.lockstep.time and any(c is not None and "lockstep" in c.message for c in conditions)
    # Paused at the current time: the answer is kept, the step waits for the pause to be lifted.
    now = node.lockstep.time
    assert node.set_parameters([Parameter("lockstep_pause_at", value=now)])[0].successful
    answer(node, sent["/com_state"][-1], (1.0, 0.0))
    answer(node, sent["/com_state"][-1], (5.0, 0.0))  # a second answer to the same state: ignored
    node.lockstep.waiting_since = time.monotonic() - 1.0  # paused: no timeout however long it waits
    node.on_lockstep_poll()
    assert len(sent["/com_state"]) == 7 and node.lockstep.timeouts == 1
    assert node.report(None)[1]["clock"] == "lockstep paused"
    assert node.set_parameters([Parameter("lockstep_pause_at", value=0.0)])[0].successful
    assert len(sent["/com_state"]) == 8 and node.robot.jerk.tolist() == [1.0, 0.0]
    assert not node.set_parameters([Parameter("lockstep", value=False)])[0].successful


# ------------------------------------------------------------------ the feet follow the plan walked
def test_keep_landed_puts_landed_footsteps_back_and_moves_the_others() -> None:
    """A later plan cannot move a footstep that is on the ground; footsteps still to land go where it says."""
    from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, keep_landed

    t_now = PLAN.steps[4].t + 0.3  # step 4 has landed, step 5 is in the air
    moved = FootstepPlan(tuple(Footstep(s.foot, s.x + 0.05, s.y - 0.02, s.yaw, s.t) for s in PLAN.steps))
    kept = keep_landed(moved, PLAN, t_now)
    for i, (k, old, new) in enumerate(zip(kept.steps, PLAN.steps, moved.steps)):
        expected = old if old.t <= t_now else new
        assert (k.x, k.y, k.yaw, k.t, k.foot) == (expected.x, expected.y, expected.yaw, expected.t, expected.foot), i
    # A plan with other touchdown times is another plan: nothing of it is put back.
    other = moved.shifted(0.5)
    assert keep_landed(other, PLAN, t_now) is other


def test_the_true_polygon_follows_a_footstep_moved_mid_swing() -> None:
    """The robot's foot lands where the plan says at touchdown: a footstep moved mid-swing moves the true sole."""
    from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, keep_landed

    sim = simulation()
    swing = 5
    t_mid = PLAN.steps[swing].t - 0.3
    sim.advance(t_mid)
    steps = list(PLAN.steps)
    s = steps[swing]
    steps[swing] = Footstep(s.foot, s.x + 0.1, s.y + 0.05, s.yaw, s.t)
    sim.set_plan(t_mid, keep_landed(FootstepPlan(tuple(steps)), sim.plan, t_mid))
    after = s.t + CONTROLLER.double_support_duration + 0.05  # single support on the moved sole
    polygon = sim.polygon(after)
    assert polygon.contains(np.array([s.x + 0.1, s.y + 0.05]))
    assert not polygon.contains(np.array([s.x, s.y - 0.04]))
