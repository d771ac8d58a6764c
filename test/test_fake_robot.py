"""The fake robot without ROS (:class:`RobotSimulation`) and its node's callbacks and lockstep loop, called directly.

The walk is driven by the core's controller, offline, as the mpc node drives
the robot: at each control period the jerk, and the feet as
``walking_trajectory`` carries them (the controller's
:class:`~lipm_mpc_ros.swing_foot.FeetTrajectory` of the plan walked, at the
next tick and the horizon's samples). The robot's feet are physical: they
move only along those commands, and its balance is judged against the soles
on the ground.

* a normal walk: no foot fault, feet slower than ``swing_max_speed``, the
  ZMP on the soles on the ground (single support: one sole);
* a plan taken mid-swing as a new stance (issue 19 case 1): the swinging
  foot is told to jump 0.24 m in one tick; the robot reports the jump, and
  the foot gets there at the speed limit;
* ``command_timeout``: a command stream that stalls mid weight transfer
  leaves the unprotected robot (``command_timeout`` 0, the last jerk held)
  outside its support polygon, and the protected one (the default) inside
  it, at rest, its feet down; commands that stop mid-step let the foot in
  the air land along the last trajectory, then the feet stay;
* the node: the trajectory reader reads what rclpy reads; ``true_feet``,
  ``true_support_polygon`` and the status values; lockstep: the clock and
  the measurements of one instant, then nothing until the command (and,
  once trajectories stream, the trajectory) answering them; a timeout steps
  on, then the mpc node's watchdog ticks step it, each with its trajectory;
  a pause holds.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
import pytest

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import FEET, Footstep, FootstepPlan, load_plan, walking_plan
from lipm_mpc_ros.physical_feet import CONTACT_HEIGHT
from lipm_mpc_ros.ros.fake_robot_node import (
    FakeRobotSettings,
    RobotSimulation,
    WalkingTrajectoryReader,
    balance_jerk,
    clip_into,
)
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.state_prediction import stopping_plan
from lipm_mpc_ros.support_polygon import sole
from lipm_mpc_ros.swing_foot import FeetTrajectory

CONTROLLER = ControllerSettings()
PERIOD = CONTROLLER.control_period
PLAN = walking_plan(steps=6)
L, W = FakeRobotSettings().foot_length, FakeRobotSettings().foot_width
#: Touchdown whose double support the commands stall in (the weight goes from one foot to the other).
TOUCHDOWN = 4


@dataclasses.dataclass
class Driver:
    """The mpc node's side, offline: its controller and its feet's references."""

    controller: WalkingController
    feet: FeetTrajectory

    @classmethod
    def of(cls, plan: FootstepPlan = PLAN) -> Driver:
        controller = WalkingController(CONTROLLER)
        controller.set_plan(plan)
        return cls(controller, FeetTrajectory.from_settings(CONTROLLER))

    def tick(self, sim: RobotSimulation, t: float) -> None:
        """One control period at ``t``: the jerk, then the feet as walking_trajectory sends them."""
        state = sim.robot.state
        solution = self.controller.step(t, state[0].copy(), state[1].copy(), sim.model.zmp(state))
        sim.command(t, solution.jerk)
        self.feet.update(t, self.controller.adapted_plan)
        times = np.concatenate([[t + PERIOD], solution.times])
        values = self.feet.sample_values(times)
        sim.command_feet(t, times, values[:, :, 0], values[:, :, 1], values[:, :, 2], issued=t)


def walk(sim: RobotSimulation, until: float, driver: Driver | None = None) -> Driver:
    """Command ``sim`` every control period from its time (or the plan's start) until ``until`` (s)."""
    driver = driver or Driver.of()
    t = sim.robot.time if sim.robot.time is not None else PLAN.steps[0].t
    sim.advance(t)
    while t < until - 1e-9:
        driver.tick(sim, t)
        t = round(t + PERIOD, 9)
        sim.advance(t)
    return driver


def simulation(**values) -> RobotSimulation:
    sim = RobotSimulation(dataclasses.replace(FakeRobotSettings(), **values))
    sim.advance(PLAN.steps[0].t)
    return sim


def mid_single_support(plan: FootstepPlan, i: int) -> float:
    """Middle of the single support on footstep ``i`` (lift-off of the other foot to the next touchdown)."""
    return (plan.steps[i].t + CONTROLLER.double_support_duration + plan.steps[i + 1].t) / 2.0


# ------------------------------------------------------------------ walking on physical feet
def test_a_walk_on_physical_feet_keeps_the_zmp_on_the_soles_without_a_foot_fault() -> None:
    sim = simulation()
    driver = walk(sim, mid_single_support(PLAN, 3))
    stance = PLAN.steps[3]
    assert sim.feet.contact_names == stance.foot  # single support: one sole, where footstep 3 is
    np.testing.assert_allclose(sim.polygon().vertices, sole(stance.x, stance.y, stance.yaw, L, W).vertices,
                               atol=1e-12)
    walk(sim, PLAN.last_touchdown + 2.0, driver)
    print(f"walk: max ZMP violation {sim.balance.max_violation * 1e3:.3f} mm, foot faults {sim.feet.fault_count},"
          f" max foot speeds {sim.feet.max_speeds.round(3).tolist()} m/s")
    assert sim.balance.max_violation <= 1e-3 and sim.feet.fault_count == 0
    assert sim.feet.max_speeds.max() <= CONTROLLER.swing_max_speed
    assert np.linalg.norm(sim.robot.state[0] - PLAN.final_stance_center) < 0.02
    for step in PLAN.steps[-2:]:
        np.testing.assert_allclose(sim.feet.poses[FEET.index(step.foot)], [step.x, step.y, 0.0, step.yaw],
                                   atol=1e-12)


def test_a_plan_taken_mid_swing_as_a_new_stance_is_a_foot_jump() -> None:
    """Issue 19 case 1, as the fake robot now sees it: at plan time 2.2 (left foot in the air, landing at 2.6 s)
    a plan from [stance foot, swing foot's landing] taken as a new double support. The left foot is told to
    be on the ground 0.24 m ahead in one tick: a jump, reported; the foot does not teleport (it gets there at
    the speed limit, 80 ms later) and until then the ZMP is judged against the one sole on the ground."""
    plan = load_plan(Path(__file__).resolve().parents[1] / "config" / "plans" / "straight.yaml")
    assert (plan.steps[3].foot, plan.steps[3].x, plan.steps[3].t) == ("left", 0.4, 2.6)
    sim = simulation()
    t_replan = plan.steps[0].t + 2.2
    driver = walk(sim, t_replan, Driver.of(plan))
    assert sim.feet.contact_names == "right" and sim.balance.max_violation == 0.0
    driver.controller.set_plan(FootstepPlan(plan.steps[2:]))
    walk(sim, t_replan + 0.5, driver)
    fault = sim.feet.recent_faults[0]
    print(f"replan mid-swing: {fault.describe()}; ZMP outside by {sim.balance.max_violation * 1e3:.1f} mm")
    assert (fault.kind, fault.foot) == ("jump", "left") and fault.t == pytest.approx(t_replan)
    assert fault.size > 0.24 and fault.speed > 10 * sim.settings.max_foot_speed
    assert sim.feet.max_speeds[0] <= sim.settings.max_foot_speed * (1 + 1e-9)
    assert sim.feet.fault_count == 1 and sim.feet.contact_names == "left,right"


# ------------------------------------------------------------------ no command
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
    sim, _ = stall_mid_weight_transfer(0.05)
    assert sim.balancing and sim.feet.holding
    assert sim.balance.max_violation == 0.0, f"ZMP left the polygon by {sim.balance.max_violation * 1e3:.1f} mm"
    # The feet that were down stay down (though the last trajectory lifts one 0.05 s after the stall): the robot
    # stands on the double support it was in, at rest over it.
    polygon = sim.polygon()
    for step in PLAN.steps[TOUCHDOWN - 1:TOUCHDOWN + 1]:
        assert polygon.contains(np.array([step.x, step.y]), 1e-9)
    assert sim.feet.contact_names == "left,right" and sim.feet.fault_count == 0
    assert np.abs(sim.robot.state[1]).max() < 1e-3
    assert np.linalg.norm(sim.robot.state[0] - polygon.centroid) < 0.01


def test_stalled_commands_without_the_timeout_hold_the_last_jerk_and_fall() -> None:
    sim, _ = stall_mid_weight_transfer(0.0)
    assert not sim.balancing and not sim.feet.holding
    assert sim.balance.max_violation > 0.05, sim.balance.max_violation


def test_commands_back_after_the_timeout_give_the_walk_back() -> None:
    sim = simulation()
    t = PLAN.steps[2].t + 0.3  # single support on step 2, step 3 swinging
    driver = walk(sim, t)
    sim.advance(t + 0.2)  # the swinging foot goes on along the last trajectory meanwhile
    assert sim.balancing and sim.feet.holding
    walk(sim, PLAN.last_touchdown + 2.0, driver)
    assert not sim.balancing and not sim.feet.holding
    assert sim.balance.max_violation < 0.002, sim.balance.max_violation
    assert sim.feet.fault_count == 0
    assert np.linalg.norm(sim.robot.state[0] - PLAN.final_stance_center) < 0.02


def test_commands_stopped_mid_step_the_foot_in_the_air_lands_then_the_feet_stay() -> None:
    sim = simulation()
    t_stop = PLAN.steps[3].t + 0.4  # single support on step 3, step 4 swinging
    walk(sim, t_stop)
    stance, landing = PLAN.steps[3], PLAN.steps[4]
    assert sim.feet.contact_names == stance.foot
    for k in range(1, 501):  # 5 s: the last trajectory lands step 4 and lifts step 3 again (ignored)
        sim.advance(t_stop + k * PERIOD)
    assert sim.feet.contact_names == "left,right" and sim.feet.fault_count == 0
    final = sim.polygon()
    assert final.contains(np.array([stance.x, stance.y])) and final.contains(np.array([landing.x, landing.y]))
    np.testing.assert_allclose(sim.feet.poses[FEET.index(landing.foot), :2], [landing.x, landing.y],
                               atol=5 * CONTACT_HEIGHT)
    assert sim.balance.max_violation == 0.0  # its own balance, on the soles on the ground


def test_cancelled_mid_step_the_node_finishes_the_step_and_the_robot_stays_inside() -> None:
    """What the mpc node does with an empty plan mid-step (finish the step in progress, stand): the feet
    follow it, the robot stays inside, without a jump."""
    sim = simulation()
    t_cancel = PLAN.steps[3].t + 0.4
    driver = walk(sim, t_cancel)
    walked, _ = stopping_plan(PLAN, t_cancel, CONTROLLER.double_support_duration)
    assert len(walked) == 5 and walked.steps[-1] == PLAN.steps[4]
    driver.controller.set_plan(walked)
    walk(sim, PLAN.steps[4].t + 2.0, driver)
    assert sim.balance.max_violation < 0.001, sim.balance.max_violation
    assert sim.feet.fault_count == 0 and sim.feet.contact_names == "left,right"
    assert np.linalg.norm(sim.robot.state[0] - walked.final_stance_center) < 0.02


def test_before_any_trajectory_the_feet_are_unknown_and_nothing_is_checked() -> None:
    sim = RobotSimulation(FakeRobotSettings())
    sim.advance(1.0)
    sim.advance(2.0)
    assert not sim.feet.known and sim.polygon() is None and math.isnan(sim.balance.margin)
    assert sim.balance.max_violation == 0.0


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


def test_a_footstep_moved_mid_swing_moves_the_true_sole_where_the_foot_lands() -> None:
    """Reactive stepping moves a footstep mid-swing: the swing is retargeted, the physical foot follows it
    continuously and lands there; the true sole is there."""
    sim = simulation()
    swing = 5
    t_mid = PLAN.steps[swing].t - 0.3
    driver = walk(sim, t_mid)
    steps = list(PLAN.steps)
    s = steps[swing]
    steps[swing] = Footstep(s.foot, s.x + 0.1, s.y + 0.05, s.yaw, s.t)
    moved = FootstepPlan(tuple(steps))
    driver.feet.update(t_mid, moved)
    for k in range(46):  # to single support on the moved footstep (the jerk held: it does not matter here)
        t = t_mid + k * PERIOD
        times = np.array([t + PERIOD])
        values = driver.feet.sample_values(times)
        sim.command_feet(t, times, values[:, :, 0], values[:, :, 1], values[:, :, 2], issued=t)
        sim.advance(t + PERIOD)
    assert sim.feet.fault_count == 0 and sim.feet.contact_names == s.foot
    np.testing.assert_allclose(sim.polygon().vertices, sole(s.x + 0.1, s.y + 0.05, s.yaw, L, W).vertices,
                               atol=1e-12)


def test_keep_landed_puts_landed_footsteps_back_and_moves_the_others() -> None:
    """A later plan cannot move a footstep that is on the ground; footsteps still to land go where it says."""
    from lipm_mpc_ros.footsteps import keep_landed

    t_now = PLAN.steps[4].t + 0.3  # step 4 has landed, step 5 is in the air
    moved = FootstepPlan(tuple(Footstep(s.foot, s.x + 0.05, s.y - 0.02, s.yaw, s.t) for s in PLAN.steps))
    kept = keep_landed(moved, PLAN, t_now)
    for i, (k, old, new) in enumerate(zip(kept.steps, PLAN.steps, moved.steps)):
        expected = old if old.t <= t_now else new
        assert (k.x, k.y, k.yaw, k.t, k.foot) == (expected.x, expected.y, expected.yaw, expected.t, expected.foot), i
    # A plan with other touchdown times is another plan: nothing of it is put back.
    other = moved.shifted(0.5)
    assert keep_landed(other, PLAN, t_now) is other


# ------------------------------------------------------------------ walking_trajectory, read
def trajectory_bytes(t: float, feet: FeetTrajectory | np.ndarray, times: np.ndarray | None = None,
                     foot_ids: tuple[str, str] = ("left", "right")) -> bytes:
    """A serialized walking_trajectory at ``t`` (the mpc node's encoder; CoM at rest at the origin)."""
    from lipm_mpc_ros.ros.trajectory_messages import WalkingTrajectoryEncoder

    times = np.concatenate([[t + PERIOD], t + CONTROLLER.sampling_period * np.arange(1, 17)]) \
        if times is None else times
    values = feet.sample_values(times) if isinstance(feet, FeetTrajectory) else feet
    encoder = WalkingTrajectoryEncoder("odom", foot_ids)
    return encoder.encode(t, times, np.zeros((len(times), 3, 2)), 0.8, values)


def test_the_trajectory_reader_reads_the_feet_as_rclpy_does() -> None:
    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from lipm_mpc_ros.ros.trajectory_messages import read_walking_trajectory

    feet = FeetTrajectory.from_settings(CONTROLLER)
    feet.update(0.0, PLAN)
    reader = WalkingTrajectoryReader()
    for t in (PLAN.steps[2].t + 0.3, PLAN.steps[3].t + 0.1, 12345.678):  # a swing, a double support, far
        data = trajectory_bytes(t, feet)
        for _ in range(2):  # the layout kept from one message to the next
            mine = reader.read(data, "left", "right")
            ref = read_walking_trajectory(deserialize_message(data, MultiDOFJointTrajectory))
            assert mine.frame == ref.frame and mine.stamp == pytest.approx(ref.stamp, abs=1e-12)
            np.testing.assert_allclose(mine.times, ref.times, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(mine.poses[..., :3], ref.poses[1:, :, :3])
            np.testing.assert_allclose(mine.poses[..., 3], ref.poses[1:, :, 3], rtol=0, atol=1e-12)
            np.testing.assert_array_equal(mine.velocities, ref.velocities[1:])
            np.testing.assert_array_equal(mine.accelerations, ref.accelerations[1:])
    with pytest.raises(ValueError, match="no joint 'left'"):
        reader.read(trajectory_bytes(1.0, feet, foot_ids=("l_sole", "r_sole")), "left", "right")
    with pytest.raises(ValueError):
        reader.read(data[:100], "left", "right")


# ------------------------------------------------------------------ the node
@pytest.fixture
def robot_node(monkeypatch, request):
    """A fake robot node in a private context (no executor: callbacks called directly); what it publishes."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from rclpy.publisher import Publisher

    from lipm_mpc_ros.ros.fake_robot_node import FakeRobotNode

    sent: dict[str, list] = {t: [] for t in ("/clock", "/com_state", "/zmp_measured", "/true_feet",
                                             "/true_support_polygon", "/diagnostics")}

    def publish(publisher, msg) -> None:
        if publisher.topic_name in sent:
            sent[publisher.topic_name].append(_copy(msg))

    monkeypatch.setattr(Publisher, "publish", publish)
    context = Context()
    rclpy.init(context=context, domain_id=231)
    overrides = [Parameter(name, value=value) for name, value in getattr(request, "param", {}).items()]
    node = FakeRobotNode(context=context, parameter_overrides=overrides)
    yield node, sent
    node.destroy_node()
    rclpy.shutdown(context=context)


LOCKSTEP = {"lockstep": True, "lockstep_timeout": 0.05}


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


def standing(x: float = 0.0) -> np.ndarray:
    """Feet values (2, 1, 3, 4) of a robot standing with its feet at ``x``, 0.2 m apart."""
    values = np.zeros((2, 1, 3, 4))
    values[0, 0, 0, :2], values[1, 0, 0, :2] = (x, 0.1), (x, -0.1)
    return values


@pytest.mark.parametrize("robot_node", [LOCKSTEP], indirect=True)
def test_lockstep_steps_once_per_answer_and_times_out_otherwise(robot_node) -> None:
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.parameter import Parameter

    node, sent = robot_node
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
    assert values["lockstep_timeouts"] == 1 and float(values["sim_time_s"]) == node.lockstep.time and any(
        c is not None and "lockstep" in c.message for c in conditions)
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
    refused = node.set_parameters([Parameter("lockstep", value=False)])[0]
    assert not refused.successful and refused.reason.startswith("lockstep: chosen at start"), refused.reason


@pytest.mark.parametrize("robot_node", [LOCKSTEP], indirect=True)
def test_lockstep_applies_the_trajectory_and_the_jerk_of_a_tick_at_its_instant(robot_node) -> None:
    """Once trajectories come every tick, a step waits for its own (either order); one that does not come
    times out once, and is not waited for again until one comes."""
    node, sent = robot_node
    t = node.lockstep.time
    node.on_trajectory(trajectory_bytes(t, standing(), np.array([t + PERIOD])))  # the first: feet put down
    assert node.sim.feet.known and node.sim.feet.time == t
    answer(node, sent["/com_state"][-1])
    assert node.lockstep.time == pytest.approx(t + PERIOD)  # stepped
    for k in range(1, 4):  # the jerk first, then the trajectory (or the other way): one step per pair
        t = node.lockstep.time
        steps = len(sent["/com_state"])
        if k % 2:
            answer(node, sent["/com_state"][-1])
            assert len(sent["/com_state"]) == steps  # waits for the trajectory of this tick
            node.on_trajectory(trajectory_bytes(t, standing(0.001 * k), np.array([t + PERIOD])))
        else:
            node.on_trajectory(trajectory_bytes(t, standing(0.001 * k), np.array([t + PERIOD])))
            assert len(sent["/com_state"]) == steps
            answer(node, sent["/com_state"][-1])
        assert len(sent["/com_state"]) == steps + 1
        # The feet took that tick's command from its instant: where it puts them, one period later.
        assert node.sim.feet.poses[0, 0] == pytest.approx(0.001 * k, abs=1e-12)
    # The trajectory does not come: after lockstep_timeout the step goes on (counted), then jerks alone step.
    answer(node, sent["/com_state"][-1])
    steps = len(sent["/com_state"])
    node.lockstep.waiting_since = time.monotonic() - 1.0
    node.on_lockstep_poll()
    assert len(sent["/com_state"]) == steps + 1 and node.lockstep.timeouts == 1
    answer(node, sent["/com_state"][-1])
    assert len(sent["/com_state"]) == steps + 2
    # The robot's outputs are published with each state.
    assert len(sent["/true_feet"]) == len(sent["/true_support_polygon"]) - 1 >= 6  # feet: once known
    assert [p.position.y for p in sent["/true_feet"][-1].poses] == [0.1, -0.1]
    assert len(sent["/true_support_polygon"][-1].polygon.points) == 4  # two soles side by side: a rectangle
    assert sent["/true_support_polygon"][0].polygon.points == []  # before the feet were known


@pytest.mark.parametrize("robot_node", [LOCKSTEP], indirect=True)
def test_lockstep_after_a_timeout_the_watchdog_ticks_step_with_their_trajectories(robot_node) -> None:
    """A state that never reaches the mpc node: its step times out (no command, no trajectory: that tick never
    came), then the node's watchdog ticks step the robot, each with its commands and its walking_trajectory,
    which takes effect at that tick's instant. (Taken one step late, a trajectory's first sample, the next tick,
    is already past: the feet went by the horizon's samples 0.1 s apart, and in a double support both left the
    ground: the fall of the 0.5 s state gap in test_integration_faults.)"""
    node, sent = robot_node
    t = node.lockstep.time
    node.on_trajectory(trajectory_bytes(t, standing(), np.array([t + PERIOD])))
    received = sent["/com_state"][-1]  # the last state the mpc node gets: its watchdog's commands carry its stamp
    answer(node, received)
    steps = len(sent["/com_state"])  # the state just sent is held back
    node.lockstep.waiting_since = time.monotonic() - 1.0
    node.on_lockstep_poll()
    assert len(sent["/com_state"]) == steps + 1 and node.lockstep.timeouts == 1
    for k in range(1, 4):  # the watchdog ticks: jerk first, then its trajectory (or the other way)
        t = node.lockstep.time
        steps = len(sent["/com_state"])
        if k % 2:
            answer(node, received)
            assert len(sent["/com_state"]) == steps  # waits for the trajectory of this tick
            node.on_trajectory(trajectory_bytes(t, standing(0.001 * k), np.array([t + PERIOD])))
        else:
            node.on_trajectory(trajectory_bytes(t, standing(0.001 * k), np.array([t + PERIOD])))
            assert len(sent["/com_state"]) == steps
            answer(node, received)
        assert len(sent["/com_state"]) == steps + 1
        assert node.sim.feet.poses[0, 0] == pytest.approx(0.001 * k, abs=1e-12)  # that tick's, from its instant
    assert node.lockstep.timeouts == 1 and node.lockstep.degraded


@pytest.mark.parametrize("robot_node", [LOCKSTEP], indirect=True)
def test_the_node_reports_its_feet_and_a_jump(robot_node) -> None:
    from lipm_mpc_ros.ros.messages import ERROR, OK

    node, sent = robot_node
    conditions, values = node.report(None)
    assert values["feet_in_contact"] == "unknown" and values["foot_jumps"] == 0
    assert any(c is not None and c.message.startswith("feet unknown") for c in conditions)
    t = node.lockstep.time
    node.on_trajectory(trajectory_bytes(t, standing(), np.array([t + PERIOD])))
    answer(node, sent["/com_state"][-1])
    conditions, values = node.report(None)
    assert values["feet_in_contact"] == "left,right" and values["foot_jumps"] == 0
    assert max(c.level for c in conditions if c is not None) == OK
    assert values["zmp_margin_m"] < 0.0 and values["max_foot_speed_mps"] == 0.0
    np.testing.assert_allclose([(p.position.x, p.position.y) for p in sent["/true_feet"][-1].poses],
                               [(0.0, 0.1), (0.0, -0.1)])
    # Both feet told to be 0.3 m ahead one period later: a jump (one per foot), ERROR saying what happened.
    t = node.lockstep.time
    node.on_trajectory(trajectory_bytes(t, standing(0.3), np.array([t + PERIOD])))
    answer(node, sent["/com_state"][-1])
    conditions, values = node.report(None)
    errors = [c for c in conditions if c is not None and c.level == ERROR]
    assert values["foot_jumps"] == 2 and errors and "foot jump" in errors[0].message
    speed = node.parameters.value.max_foot_speed
    assert values["max_foot_speed_mps"] == pytest.approx(speed)
    np.testing.assert_allclose([p.position.x for p in sent["/true_feet"][-1].poses], speed * PERIOD)  # not 0.3 m
