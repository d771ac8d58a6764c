"""The mpc node's inputs as a robot stack really sends them, on a simulated clock with an exact LIPM robot.

The node's callbacks are called directly (as the executor would), the clock
is set by hand. Each control period the robot's state (and, depending on the
case, its ZMP, with stamps offset, zero, or none at all) is delivered 0.3 ms
after it is measured; the command applies from when the node sent it. The
true ZMP is checked at every tick against the true support polygon of the
footsteps the robot walks (:attr:`Loop.truth`). Cases of issues #10 and #12:
interleavings, ZMP stamp offsets, a ZMP stream that stops, no ZMP at all with
a node restart, plans at the wrong place or late, a cancel mid-step.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import rclpy
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Path
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from lipm_mpc_ros.footsteps import FootstepPlan, walking_plan
from lipm_mpc_ros.model import ExactRobot, LipmModel
from lipm_mpc_ros.ros.footstep_plan_publisher import FootstepPlanPublisher
from lipm_mpc_ros.ros.messages import (
    diagnostic_values,
    odometry_msg,
    path_to_plan,
    plan_to_path,
    point_msg,
    seconds_to_stamp,
    stamp_to_seconds,
    time_to_seconds,
)
from lipm_mpc_ros.ros.mpc_node import MpcNode
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.state_prediction import stopping_plan
from lipm_mpc_ros.timeline import FootGeometry, Timeline

pytestmark = pytest.mark.ros

PERIOD = 0.01
DELIVERY = 0.0003  # from measurement to delivery, s
T0 = 100.0


@pytest.fixture(scope="module", autouse=True)
def rclpy_on_a_private_domain() -> Iterator[None]:
    """rclpy on a private domain (200-214: beside the harness's 100-199 and test_node_callbacks' 215-231)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("ROS_DOMAIN_ID", str(200 + os.getpid() % 15))
        patch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        rclpy.init()
        try:
            yield
        finally:
            rclpy.shutdown()


def callback(node, topic: str):
    for sub in node.subscriptions:
        if sub.topic_name == f"/{topic}":
            return sub.callback
    raise KeyError(topic)


#: What a period delivers: (loop, measurement time, state) → list of (topic, msg), in delivery order.
Delivery = Callable[["Loop", float, np.ndarray], list]


def state_and_zmp(zmp_offset: float | None = 0.0, state_offset: float = 0.0, zmp_first: bool = False) -> Delivery:
    """The state stamped ``state_offset`` off and its ZMP stamped ``zmp_offset`` off (None: no ZMP; nan: zero stamp)."""
    def deliver(loop: Loop, t: float, state: np.ndarray) -> list:
        messages = [("com_state", odometry_msg(state[0], state[1], 0.8, "odom", "com",
                                               seconds_to_stamp(t + state_offset)))]
        if zmp_offset is not None:
            stamp = rclpy.time.Time().to_msg() if math.isnan(zmp_offset) else seconds_to_stamp(t + zmp_offset)
            zmp = point_msg(loop.model.zmp(state), "odom", stamp)
            messages.insert(0 if zmp_first else 1, ("zmp_measured", zmp))
        return messages
    return deliver


class Loop:
    """An mpc node on a clock set by hand, walking with an exact LIPM robot (see the module docstring).

    Attributes:
        truth: The footsteps the robot's feet really follow (default: the
            node's plan, whatever it walks; a test sets it when the feet
            cannot follow the node, e.g. a plan at the wrong place).
        worst: Largest distance of the true ZMP outside the true support polygon so far, in m.
    """

    def __init__(self, plan: FootstepPlan | None = None, overrides: list[Parameter] | None = None,
                 deliver: Delivery | None = None, com: np.ndarray | None = None) -> None:
        self.model = LipmModel()
        self.deliver = deliver or state_and_zmp()
        self.overrides = overrides or []
        self.k = 0
        self.t = T0
        self.plan = plan
        start = com if com is not None else (
            np.zeros(2) if plan is None else (plan.steps[0].position + plan.steps[1].position) / 2.0)
        self.robot = ExactRobot(np.asarray(start, dtype=float), T0)
        self.truth: FootstepPlan | None = None
        self._truth_timeline: tuple[FootstepPlan, Timeline] | None = None
        self.worst = -math.inf
        self.jerks: list[np.ndarray] = []
        self.walked: list[Path] = []  # what the node published on adapted_footstep_plan
        self.history: list[tuple[float, np.ndarray]] = []  # the true states, each period
        self.statuses: list[tuple[float, object]] = []
        self.node = self._new_node()
        if plan is not None:
            self.send_plan(plan)

    def _new_node(self) -> MpcNode:
        # A generous solve budget: no fallback from the machine's load, the run is deterministic.
        node = MpcNode(parameter_overrides=[Parameter("use_sim_time", value=True),
                                            Parameter("solver_time_budget", value=1.0), *self.overrides])
        self.clock = node.get_clock()
        self._set_time(self.t)
        node._jerk_pub.publish = lambda msg: self.jerks.append(np.array([msg.vector.x, msg.vector.y]))
        node._adapted_pub.publish = self.walked.append
        return node

    def restart(self) -> None:
        """A new mpc node (the robot holds the last jerk meanwhile), given the same plan again."""
        self.node.destroy_node()
        self.node = self._new_node()
        if self.plan is not None:
            self.send_plan(self.plan)

    def _set_time(self, t: float) -> None:
        self.clock.set_ros_time_override(rclpy.time.Time(nanoseconds=round(t * 1e9),
                                                         clock_type=self.clock.clock_type))

    def now(self) -> float:
        return time_to_seconds(self.clock.now())

    def send_plan(self, plan: FootstepPlan | None) -> None:
        path = Path() if plan is None else plan_to_path(plan, "odom", ("left", "right"))
        callback(self.node, "footstep_plan")(serialize_message(path))

    def true_polygon(self, t: float):
        plan = self.truth or self.node.controller.plan
        if plan is None:
            return None
        if self._truth_timeline is None or self._truth_timeline[0] is not plan:
            self._truth_timeline = (plan, Timeline.from_plan(plan, FootGeometry(), self.model.omega))
        return self._truth_timeline[1].support_polygon(t)

    def run(self, until: float, deliver: Delivery | None = None) -> None:
        """Run control periods until ``until`` (node clock, s)."""
        deliver = deliver or self.deliver
        while (t := T0 + self.k * PERIOD) < until - 1e-9:
            self.k += 1
            self.t = t
            self.robot.advance(t)
            state = self.robot.state.copy()
            self.history.append((t, state))
            polygon = self.true_polygon(t)
            if polygon is not None:
                self.worst = max(self.worst, polygon.signed_distance(self.model.zmp(state)))
            assert np.all(np.abs(state[0]) < 1e3), f"the CoM diverged at {t:.2f} s: {state[0]}"
            sent = len(self.jerks)
            self._set_time(t + DELIVERY)
            for topic, msg in deliver(self, t, state):
                callback(self.node, topic)(msg)
            if len(self.jerks) == sent:  # no state-triggered tick: the watchdog's, at the slot's end
                self._set_time(t + PERIOD / 2)
                self.node.ticks.on_timer()
            if len(self.jerks) > sent:
                self.robot.command(self.now(), self.jerks[-1])
            if self.k % 10 == 0:
                self.statuses.append((t, self.node.diagnostics.publish().status[0]))
        assert self.node.incidents.failures == 0, self.node.incidents.last_failure

    def status(self):
        return self.node.diagnostics.publish().status[0]

    def values(self) -> dict:
        return diagnostic_values(self.status())

    def standing_at(self, point: np.ndarray, tolerance: float = 0.01) -> bool:
        return bool(np.linalg.norm(self.robot.state[0] - point) < tolerance
                    and np.abs(self.robot.state[1]).max() < 0.01)

    def close(self) -> None:
        self.node.destroy_node()


@pytest.fixture
def loops() -> Iterator[list[Loop]]:
    made: list[Loop] = []
    yield made
    for loop in made:
        loop.close()


def walk(delay: float = 0.5, steps: int = 6, start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> FootstepPlan:
    return walking_plan(steps=steps, start=start).shifted(T0 + delay)


def steps_of(plan: FootstepPlan) -> list[tuple]:
    """The footsteps to the nanosecond and nanometre (as a message carries them)."""
    return [(s.foot, round(s.x, 9), round(s.y, 9), round(s.t, 6)) for s in plan.steps]


def told(loop: Loop) -> list[tuple]:
    """The plan the node last published on ``adapted_footstep_plan``."""
    return steps_of(path_to_plan(loop.walked[-1], "odom", "left", "right", 1000))


def completes(loop: Loop, plan: FootstepPlan) -> None:
    """The walk ended standing on the plan's final stance, the true ZMP inside by 1 mm all along."""
    assert loop.worst <= 1e-3, f"true ZMP {loop.worst * 1e3:.1f} mm outside"
    assert loop.standing_at(plan.final_stance_center), loop.robot.state


# ------------------------------------------------ ZMP and state timing (#12)
@pytest.mark.parametrize("zmp_offset", [0.005, -0.005, 0.02, -0.02, math.nan])
def test_zmp_stamped_off_the_state_still_closes_the_loop(loops, zmp_offset: float) -> None:
    """ZMPs stamped ±5, ±20 ms off their state, or zero-stamped: every state ticks, the walk completes."""
    plan = walk()
    loop = Loop(plan, deliver=state_and_zmp(zmp_offset))
    loops.append(loop)
    loop.run(plan.last_touchdown + 2.5)
    completes(loop, plan)
    ticks = loop.node.ticks
    assert ticks.watchdog_ticks <= 0.02 * ticks.event_ticks, (ticks.event_ticks, ticks.watchdog_ticks)
    assert all(s.level == b"\x00" for _, s in loop.statuses[1:]), [s.message for _, s in loop.statuses if s.level]
    assert loop.values()["acceleration_source"] == "zmp"


def delayed_state(periods: int) -> Delivery:
    """The state measured ``periods`` control periods before (stamped when it was measured), then a zero-stamped
    ZMP measured now (a faster force-sensor pipeline)."""
    def deliver(loop: Loop, t: float, state: np.ndarray) -> list:
        t_state, old = loop.history[max(0, len(loop.history) - 1 - periods)]
        return [("com_state", odometry_msg(old[0], old[1], 0.8, "odom", "com", seconds_to_stamp(t_state))),
                ("zmp_measured", point_msg(loop.model.zmp(state), "odom", rclpy.time.Time().to_msg()))]
    return deliver


def test_a_state_stamped_20_ms_before_delivery(loops) -> None:
    """The state 20 ms old on arrival, the ZMP zero-stamped: the ZMP is brought to the state's time."""
    plan = walk()
    loop = Loop(plan, deliver=delayed_state(2))
    loops.append(loop)
    loop.run(plan.last_touchdown + 2.5)
    completes(loop, plan)
    assert loop.node.ticks.watchdog_ticks <= 0.02 * loop.node.ticks.event_ticks
    assert all(diagnostic_values(s)["control"] == "closed loop" for _, s in loop.statuses[1:])


def test_a_zmp_stream_that_stops_and_resumes(loops) -> None:
    """No ZMP for 1.5 s mid-walk: detected within zmp_timeout, named in the status, the walk completes."""
    plan = walk()
    loop = Loop(plan)
    loops.append(loop)
    stop, resume = plan.steps[3].t + 0.2, plan.steps[5].t
    loop.run(stop)
    before = loop.node.ticks.watchdog_ticks
    loop.run(stop + 0.06, state_and_zmp(None))  # zmp_timeout 0.05 s + a period
    status = loop.status()
    assert status.message.startswith("zmp_measured late: none for 0.0"), status.message
    assert diagnostic_values(status)["control"] == "closed loop"
    loop.run(resume, state_and_zmp(None))
    during = [s for t, s in loop.statuses if stop + 0.1 <= t < resume]
    assert during and all(s.message.startswith("zmp_measured late") for s in during)
    assert all(diagnostic_values(s)["control"] == "closed loop" and diagnostic_values(s)["acceleration_source"]
               == "observer" for s in during)
    waited = loop.node.ticks.watchdog_ticks - before
    assert waited <= 1, f"{waited} states waited for ZMPs that no longer come"
    loop.run(plan.last_touchdown + 2.5)
    completes(loop, plan)
    assert loop.status().level == b"\x00" and loop.values()["acceleration_source"] == "zmp"


# ------------------------------------------- no ZMP at all, node restarts (#12)
@pytest.mark.parametrize("restart", [1.9, 2.15, 2.4, 2.65, 2.9])
def test_without_zmp_a_node_restarted_mid_walk_completes(loops, restart: float) -> None:
    """The acceleration is unknown to the new node: its observer finds it from the measured velocities."""
    plan = walk(delay=0.0)
    loop = Loop(plan, deliver=state_and_zmp(None))
    loops.append(loop)
    loop.run(T0 + restart)
    loop.restart()
    loop.run(plan.last_touchdown + 2.5)
    completes(loop, plan)
    assert loop.values()["acceleration_source"] == "observer"


# --------------------------------------------------------- ordering (#10)
@st.composite
def interleavings(draw):
    """Per period: which of the state and its ZMP come, in which order, duplicated, or held back a period; the
    ZMP's stamp jitters by up to 2 ms (larger stamp errors: the tests above, one offset at a time)."""
    return draw(st.lists(st.tuples(
        st.sampled_from(["both", "both", "both", "zmp first", "state only", "zmp only", "none", "held", "twice"]),
        st.sampled_from([0.0, 0.0, -0.002, 0.002])), min_size=60, max_size=120))


@settings(deadline=None, max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture],
          phases=[Phase.generate])
@given(pattern=interleavings())
def test_any_interleaving_of_states_zmps_and_ticks_is_handled(loops, pattern) -> None:
    """States out of order, missing or duplicated ZMPs, ZMPs before their state, two states before one ZMP:
    no controller failure, the estimator always holds the newest state, dropped messages are counted."""
    plan = walk(delay=-0.5)
    loop = Loop(plan)
    loops.append(loop)
    held: list = []
    newest = [-math.inf]

    def deliver(loop: Loop, t: float, state: np.ndarray) -> list:
        kind, offset = pattern[loop.k % len(pattern)]
        messages = state_and_zmp(offset)(loop, t, state)
        late = list(held)  # the previous period's, after this one's: out of order
        held.clear()
        out: list = []
        if kind == "both":
            out += messages
        elif kind == "zmp first":
            out += messages[::-1]
        elif kind == "state only":
            out += messages[:1]
        elif kind == "zmp only":
            out += messages[1:]
        elif kind == "held":  # delivered after the next period's
            held.extend(messages)
        elif kind == "twice":
            out += messages + messages
        return out + late

    def checked(loop: Loop, t: float, state: np.ndarray) -> list:
        out = deliver(loop, t, state)
        for topic, msg in out:
            if topic == "com_state":
                newest[0] = max(newest[0], stamp_to_seconds(msg.header.stamp))
        return out

    for _ in range(250):  # 2.5 s, the pattern repeated: through the weight shift into the first step
        before = len(loop.jerks)
        loop.run(T0 + loop.k * PERIOD + PERIOD / 2, checked)  # one period
        assert len(loop.jerks) >= before
        if math.isfinite(newest[0]):
            assert loop.node.estimator.measured_at == pytest.approx(newest[0], abs=1e-9)
    assert loop.node.incidents.failures == 0, loop.node.incidents.last_failure
    values = loop.values()
    dropped = loop.node.estimator.dropped_states
    assert int(values["dropped_states"]) == dropped
    assert int(values["dropped_zmps"]) == loop.node.estimator.dropped_zmps
    if any(kind == "twice" for kind, _ in pattern[1:]):  # a duplicate state is never newer
        assert dropped > 0
    assert loop.worst <= 1e-3


# ------------------------------------------------- plans against now and here (#12)
def test_a_plan_at_the_wrong_place_after_a_walk_is_rejected_and_the_robot_stays(loops) -> None:
    """After a walk that ended at x = 1 m, a plan from x = 0 (what a publisher rebuilt from start_x sends)."""
    plan = walk()
    loop = Loop(plan)
    loops.append(loop)
    loop.run(plan.last_touchdown + 2.0)
    loop.truth = plan  # the feet stay where the walk left them
    assert plan.final_stance_center[0] == pytest.approx(1.0)
    walked = loop.node.controller.plan
    elsewhere = walk(delay=loop.t - T0 + 0.5)
    loop.send_plan(elsewhere)
    assert loop.node.controller.plan is walked
    status = loop.status()
    assert status.level == b"\x01" and "initial stance: the right foot is 1.000 m from" in status.message, status
    assert loop.values()["plan_status"].startswith("rejected: initial stance")
    loop.run(loop.t + 3.0)
    completes(loop, plan)
    assert loop.values()["plan_status"] == "finished"  # the present again, once the rejection is 1 s old


def past(plan: FootstepPlan, lift_off_past: float, now: float) -> FootstepPlan:
    """``plan`` moved so that its first lift-off was ``lift_off_past`` s before ``now``."""
    return plan.shifted(now - lift_off_past - (plan.steps[1].t + 0.1))


@pytest.mark.parametrize("late", [0.5, 1.0, 1.2, 2.0, "all"])
def test_a_late_plan_to_a_robot_standing_in_its_initial_stance_is_shifted(loops, late) -> None:
    """Delivered 0.5-2 s after its first lift-off, or with every touchdown 2.5 s past: walked from now instead."""
    loop = Loop(None)  # standing where the plan's initial stance is
    loops.append(loop)
    loop.run(T0 + 1.0)
    plan = walk()
    if late == "all":
        plan = plan.shifted(loop.now() - 2.5 - plan.last_touchdown)
    else:
        plan = past(plan, late, loop.now())
    loop.send_plan(plan)
    walked = loop.node.controller.plan
    lift_off = walked.steps[1].t + 0.1
    assert lift_off - loop.now() == pytest.approx(ControllerSettings().min_lift_off_lead, abs=1e-6)
    assert [(s.x, s.y) for s in walked.steps] == [(s.x, s.y) for s in plan.steps]
    status = loop.status()
    assert status.message.startswith("plan came late: shifted by"), status.message
    assert told(loop) == steps_of(walked)  # on adapted_footstep_plan
    assert loop.values()["plan_status"] == "walking"
    loop.run(walked.last_touchdown + 2.5)
    completes(loop, walked)
    assert loop.values()["plan_status"] == "finished"


def test_a_late_plan_is_rejected_with_late_plan_reject(loops) -> None:
    loop = Loop(None, overrides=[Parameter("late_plan", value="reject")])
    loops.append(loop)
    loop.run(T0 + 1.0)
    loop.send_plan(past(walk(), 1.0, loop.now()))
    assert loop.node.controller.plan is None
    assert loop.values()["plan_status"].startswith("rejected: t: its first lift-off is 1.000 s past")
    loop.run(T0 + 3.0)
    assert loop.worst <= 1e-3 and loop.standing_at(np.zeros(2))


@pytest.mark.parametrize("phase", ["single support", "double support"])
def test_a_cancel_mid_step_finishes_the_step_and_stands_on_it(loops, phase: str) -> None:
    """An empty path at mid single support (step 4 swinging) or in a double support: the walk stops there."""
    plan = walk()
    loop = Loop(plan)
    loops.append(loop)
    ds = 0.1
    at = plan.steps[3].t + ds + 0.35 if phase == "single support" else plan.steps[3].t + 0.05
    loop.run(at)
    loop.truth = stopping_plan(plan, loop.now(), ds)[0]  # the feet: the one in the air lands, then they stay
    loop.send_plan(None)
    assert loop.node.controller.plan.steps == loop.truth.steps
    assert told(loop) == steps_of(loop.truth)
    assert len(loop.truth) == (5 if phase == "single support" else 4)
    loop.run(plan.last_touchdown + 2.0)
    completes(loop, loop.truth)
    status = loop.status()
    assert status.level == b"\x01" and status.message.startswith(
        f"plan cancelled: standing after footstep {len(loop.truth) - 1}"), status.message
    assert loop.values()["plan_status"].startswith("cancelled: standing after footstep")


def test_a_rejected_plan_mid_walk_is_reported_for_a_while_then_the_walk_again(loops) -> None:
    plan = walk()
    loop = Loop(plan)
    loops.append(loop)
    loop.run(plan.steps[3].t)
    path = plan_to_path(plan, "map", ("left", "right"))
    callback(loop.node, "footstep_plan")(serialize_message(path))
    assert loop.values()["plan_status"].startswith("rejected: header.frame_id: 'map'")
    assert loop.status().message.startswith("rejected footstep_plan") or loop.status().message.startswith(
        "plan rejected")
    loop.run(plan.steps[3].t + 0.5)
    assert loop.values()["plan_status"].startswith("rejected")
    loop.run(plan.steps[3].t + 1.2)
    assert loop.values()["plan_status"] == "walking"
    loop.run(plan.last_touchdown + 2.5)
    completes(loop, plan)
    assert loop.values()["plan_status"] == "finished"


# ------------------------------------------------------- plan publisher
def test_the_plan_publisher_starts_its_walk_where_the_robot_stands(monkeypatch: pytest.MonkeyPatch) -> None:
    """After a walk that ended at x = 1 m, a republished regular walk starts there (and an mpc node accepts it)."""
    publisher = FootstepPlanPublisher(parameter_overrides=[Parameter("steps", value=3)])
    try:
        assert publisher.parameters.value.start_delay >= 2.0  # room for discovery: delivery took up to 2.1 s
        sent: list[Path] = []
        (topic,) = [p for p in publisher.publishers if p.topic_name == "/footstep_plan"]
        monkeypatch.setattr(topic, "publish", sent.append)
        monkeypatch.setattr(topic, "get_subscription_count", lambda: 1)
        publisher._timer.callback()
        first = path_to_plan(sent[-1], "odom", "left", "right", 100)
        assert first.steps[0].position.tolist() == pytest.approx([0.0, -0.1])
        callback(publisher, "com_state")(odometry_msg(np.array([1.0, 0.02]), np.zeros(2), 0.8, "odom", "com",
                                                      seconds_to_stamp(time_to_seconds(publisher.get_clock().now()))))
        assert publisher.set_parameters([Parameter("step_length", value=0.1)])[0].successful
        publisher._timer.callback()
        second = path_to_plan(sent[-1], "odom", "left", "right", 100)
        assert second.steps[0].position.tolist() == pytest.approx([1.0, -0.08])
        assert (second.steps[0].position + second.steps[1].position).tolist() == pytest.approx([2.0, 0.04])
        assert second.steps[-1].x == pytest.approx(1.2)
    finally:
        publisher.destroy_node()
