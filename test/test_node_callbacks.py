"""The nodes in-process: their callbacks called directly, as the executor would.

rclpy is initialized once for the module on a private ROS domain, with
discovery kept on localhost. Each test builds its nodes, records what they
publish (every published number must be finite) and feeds their guarded
subscription and timer callbacks random messages from hypothesis: no
exception may escape.
"""

from __future__ import annotations

import math
import os
import re
import time
from collections import defaultdict, deque
from collections.abc import Iterator

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header

from lipm_mpc_ros.exceptions import PlanError
from lipm_mpc_ros.ros.fake_robot_node import BalanceMonitor, DelayLine, FakeRobotNode, LipmRobot, balance_jerk
from lipm_mpc_ros.ros.footstep_plan_publisher import FootstepPlanPublisher
from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.state_prediction import stopping_plan
from lipm_mpc_ros.ros.mpc_node import MpcNode
from lipm_mpc_ros.ros.messages import (
    ERROR,
    OK,
    WARN,
    diagnostic_values,
    odometry_msg,
    plan_to_path,
    point_msg,
    seconds_to_stamp,
    time_to_seconds,
)
from lipm_mpc_ros.model import LipmModel, integrate
from lipm_mpc_ros.ros.diagnostics import GuardedNode
from lipm_mpc_ros.ros.parameters import parameter_descriptor
from lipm_mpc_ros.ros.runtime import TriggeredTick
from lipm_mpc_ros.settings import ControllerSettings, describe
from lipm_mpc_ros.support_polygon import sole
from lipm_mpc_ros.timeline import FootGeometry, Timeline

pytestmark = pytest.mark.ros

NASTY = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e7, 0.0]
nasty_floats = st.one_of(st.sampled_from(NASTY), st.floats(allow_nan=True, allow_infinity=True))
small_floats = st.floats(-0.3, 0.3)
values = st.one_of(small_floats, small_floats, nasty_floats)  # mostly plausible
frames = st.sampled_from(["odom", "odom", "", "map"])
fuzz = settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module", autouse=True)
def rclpy_on_a_private_domain() -> Iterator[None]:
    """rclpy on a private domain (215-231: above Linux's ephemeral ports), discovery on localhost."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("ROS_DOMAIN_ID", str(215 + os.getpid() % 17))
        patch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        rclpy.init()
        try:
            yield
        finally:
            rclpy.shutdown()


class Published:
    """What a node publishes, per topic, as if every topic had a subscriber.

    Every number of a message is checked finite when it is published.
    """

    def __init__(self, node: Node, monkeypatch: pytest.MonkeyPatch) -> None:
        self.messages: dict[str, list] = defaultdict(list)
        for publisher in node.publishers:
            monkeypatch.setattr(publisher, "publish", self._recorder(publisher.topic_name))
            monkeypatch.setattr(publisher, "get_subscription_count", lambda: 1)

    def _recorder(self, topic: str):
        def publish(msg) -> None:
            bad = [v for v in numbers(msg) if not math.isfinite(v)]
            assert not bad, f"{topic} published non-finite values {bad[:4]}"
            self.messages[topic].append(msg)
        return publish

    def last_status(self):
        return self.messages["/diagnostics"][-1].status[0]


def numbers(msg) -> Iterator[float]:
    """Every float of a message, recursively (rosidl messages, sequences, arrays)."""
    if isinstance(msg, float):
        yield msg
    elif isinstance(msg, (list, tuple, np.ndarray)):
        for item in msg:
            yield from numbers(item)
    elif hasattr(msg, "get_fields_and_field_types"):
        for name in msg.get_fields_and_field_types():
            yield from numbers(getattr(msg, name))


def callback(node: Node, name: str):
    """The guarded callback the executor would call: of a subscription (by topic) or a timer (by method)."""
    for sub in node.subscriptions:
        if sub.topic_name == f"/{name}":
            if sub._callback_type == sub.CallbackType.WithMessageInfo:  # the executor would add the info
                return lambda msg, callback=sub.callback: callback(msg, None)
            return sub.callback
    for timer in node.timers:
        if timer.callback.__name__ == name:
            return timer.callback
    raise KeyError(name)


def send_plan(node: Node, path: Path) -> None:
    """Deliver a plan as the raw ``footstep_plan`` subscription does: serialized."""
    callback(node, "footstep_plan")(serialize_message(path))


def dispatch(node: Node, name: str, msg=None) -> None:
    """Call the callback of a topic with ``msg`` (serialized for a plan), or the timer ``name``."""
    if name == "footstep_plan":
        send_plan(node, msg)
    elif msg is None:
        callback(node, name)()
    else:
        callback(node, name)(msg)


def now(node: Node) -> float:
    return time_to_seconds(node.get_clock().now())


def walk(node: Node, steps: int = 4, delay: float = 0.0) -> Path:
    return plan_to_path(walking_plan(steps=steps), "odom", ("left", "right"), now(node) + delay)


def state(position=(0.0, 0.0), velocity=(0.0, 0.0), stamp: Time | None = None) -> Odometry:
    return odometry_msg(np.array(position), np.array(velocity), 0.8, "odom", "com", stamp or Time())


#: The mpc node of these tests runs on a clock the test sets (:func:`frozen_clock`: it moves only when told): on a
#: loaded machine two lines of a test can be 0.2 s of wall time apart, which a wall-clock node would take for a
#: stale state or a stall of its own. Stalls are tested in :class:`ClosedLoop`.
FROZEN_CLOCK_MPC: list[Parameter] = [Parameter("use_sim_time", value=True)]


def frozen_clock(node: Node, t: float = 100.0) -> None:
    """Set ``node``'s (simulated) clock to ``t`` s."""
    clock = node.get_clock()
    clock.set_ros_time_override(rclpy.time.Time(nanoseconds=round(t * 1e9), clock_type=clock.clock_type))


@pytest.fixture
def mpc(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[MpcNode, Published]]:
    node = MpcNode(parameter_overrides=FROZEN_CLOCK_MPC)
    frozen_clock(node)
    yield node, Published(node, monkeypatch)
    node.destroy_node()


@pytest.fixture
def robot(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[FakeRobotNode, Published]]:
    node = FakeRobotNode()
    yield node, Published(node, monkeypatch)
    node.destroy_node()


# ------------------------------------------------------------ mpc node
def test_without_state_the_command_is_zero_and_the_state_stale(mpc) -> None:
    node, published = mpc
    callback(node, "on_timer")()
    jerk = published.messages["/jerk_command"][-1]
    assert (jerk.vector.x, jerk.vector.y, jerk.header.frame_id) == (0.0, 0.0, "odom")
    node.diagnostics.publish()
    status = published.last_status()
    assert (status.name, status.hardware_id, status.level, status.message) == (
        "/lipm_mpc: controller", "/lipm_mpc", ERROR, "stale state")
    assert set(diagnostic_values(status)) == {
        "solve_time_us", "iterations", "source", "fallback", "max_violation_m", "state_age_s", "control",
        "open_loop_s", "plan_status", "plan_steps", "rejected_messages", "method", "horizon_steps",
        "acceleration_source", "zmp_age_s", "dropped_states", "dropped_zmps", "lifecycle", "swing_retargets",
        "swing_over_speed", "max_retarget_speed_mps", "max_step_adjustment_m", "plans_accepted", "plans_resent",
        "reinitializations", "last_reinitialization", "dcm_handovers", "footstep_plan_qos", "tick_stalls", "cmd_vel_received", "cmd_vel_ignored", "cmd_vel_clamped",
        "cmd_vel_while_plan", "cmd_vel_rejected_plans", "cmd_vel_plans", "cmd_vel_walked"}
    assert diagnostic_values(status)["control"] == "none"
    assert diagnostic_values(status)["lifecycle"] == "active"


def test_fresh_state_and_a_plan_give_a_full_horizon(mpc) -> None:
    node, published = mpc
    send_plan(node, walk(node, delay=-1.2))  # in the weight shift already
    callback(node, "com_state")(state())
    node.tick(now(node))  # whatever triggers it (calls µs apart: the trigger would wait)
    assert len(published.messages["/predicted_com"][-1].poses) == ControllerSettings().horizon_steps
    assert len(published.messages["/support_polygon"][-1].polygon.points) >= 4
    assert published.messages["/jerk_command"][-1].vector.y != 0.0
    node.diagnostics.publish()
    values = diagnostic_values(published.last_status())
    assert published.last_status().level in (OK, WARN)  # WARN: a solver fallback (slow solve on a busy machine)
    assert (values["plan_status"], values["plan_steps"], values["method"]) == ("walking", "6", "proxqp")


def test_a_state_stale_on_arrival_is_rejected_and_tracking_starts_with_a_fresh_one(mpc) -> None:
    node, published = mpc
    callback(node, "com_state")(state(stamp=seconds_to_stamp(now(node) - 1.0)))
    callback(node, "on_timer")()
    node.diagnostics.publish()
    assert published.last_status().message == "stale state"  # ERROR outranks the rejection's WARN
    assert node.incidents.rejected == 1 and not node.estimator.has_state
    assert published.messages["/jerk_command"][-1].vector.x == 0.0
    fresh = seconds_to_stamp(now(node))
    callback(node, "com_state")(state(stamp=fresh))
    node.tick(now(node))
    node.diagnostics.publish()
    status = published.last_status()
    # The node's clock moved on since the stamp was made (a ms or more on a busy machine).
    assert status.level == WARN and re.match(r"rejected com_state: stamp is 1\.0\d\d s old", status.message), status
    assert diagnostic_values(published.last_status())["control"] == "closed loop"
    assert published.messages["/jerk_command"][-1].header.stamp == fresh  # the stamp of the state used


def test_plan_over_max_plan_steps_is_rejected_with_a_reason_and_the_previous_plan_stays(mpc) -> None:
    node, published = mpc
    assert node.set_parameters([Parameter("max_plan_steps", value=10)])[0].successful
    callback(node, "on_timer")()
    callback(node, "com_state")(state())  # a plan is admitted against the robot's state (held until the first)
    send_plan(node, walk(node, steps=6))  # 8 poses
    previous = node.controller.plan
    send_plan(node, walk(node, steps=9))  # 11 poses
    assert node.controller.plan is previous
    callback(node, "com_state")(state())
    node.tick(now(node))  # whatever triggers it (calls µs apart: the trigger would wait)
    node.diagnostics.publish()
    status = published.last_status()
    assert status.level == WARN
    assert "11 poses exceed max_plan_steps = 10" in status.message
    assert diagnostic_values(status)["plan_status"] == "rejected: poses: 11 poses exceed max_plan_steps = 10"
    assert diagnostic_values(status)["rejected_messages"] == "1"


def test_empty_plan_cancels_with_a_warning(mpc) -> None:
    """A cancel stops at the footstep in progress: before the first lift-off, the robot stands in the initial stance."""
    node, published = mpc
    callback(node, "com_state")(state())  # a plan is admitted against the robot's state (held until the first)
    send_plan(node, walk(node))
    full = node.controller.plan
    send_plan(node, Path())
    callback(node, "com_state")(state())
    node.tick(now(node))  # whatever triggers it (calls µs apart: the trigger would wait)
    node.diagnostics.publish()
    assert node.controller.plan.steps == full.steps[:2]
    assert published.last_status().level == WARN
    assert published.last_status().message.startswith("plan cancelled: standing after footstep 1")
    assert len(published.messages["/support_polygon"][-1].polygon.points) >= 4  # both soles, not nothing
    node2 = MpcNode(parameter_overrides=FROZEN_CLOCK_MPC)  # without a walk: standing where the CoM is
    frozen_clock(node2, now(node))
    try:
        send_plan(node2, Path())
        assert node2.controller.plan is None and node2.plan_status(now(node2)) == "cancelled: standing where the CoM is"
    finally:
        node2.destroy_node()


def test_rejected_parameter_leaves_the_node_unchanged(mpc) -> None:
    node, published = mpc
    for name, value, reason in [("horizon_steps", 0, "horizon_steps"), ("method", "mpc", "unknown value 'mpc'"),
                                ("sampling_period", 0.005, "control_period"), ("world_frame", "", "world_frame"),
                                ("zmp_margin", 0.06, "zmp_margin")]:
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and reason in result.reason
    assert node.parameters.value == ControllerSettings()
    callback(node, "com_state")(state())
    node.tick(now(node))  # whatever triggers it (calls µs apart: the trigger would wait)
    assert node.controller.settings == ControllerSettings()


@pytest.mark.parametrize("nodes", ["mpc"])  # the fake robot reads no plan: its feet follow walking_trajectory
def test_settings_the_current_plan_cannot_be_walked_with_are_rejected(nodes: str, request) -> None:
    node, _ = request.getfixturevalue(nodes)
    if nodes == "mpc":
        callback(node, "com_state")(state())  # a plan is admitted against the robot's state (held until the first)
    send_plan(node, walk(node))
    result = node.set_parameters([Parameter("double_support_duration", value=1.0)])[0]
    assert not result.successful and "less than double_support_duration = 1.0 s" in result.reason
    assert node.set_parameters([Parameter("double_support_duration", value=0.2)])[0].successful


def test_a_plan_is_checked_under_the_settings_pending_for_the_next_tick(mpc) -> None:
    node, _ = mpc
    assert node.set_parameters([Parameter("double_support_duration", value=0.2)])[0].successful
    send_plan(node, walk(node))
    assert node.controller.settings.double_support_duration == 0.2


def test_accepted_parameters_apply_at_the_next_tick(mpc) -> None:
    node, published = mpc
    results = node.set_parameters([Parameter("horizon_steps", value=24), Parameter("control_period", value=0.002)])
    assert all(r.successful for r in results)
    assert node.controller.settings.horizon_steps == 16  # not before the tick
    callback(node, "com_state")(state())
    node.tick(now(node))
    assert node.controller.settings.horizon_steps == 24
    assert len(published.messages["/predicted_com"][-1].poses) == 24
    assert node.ticks.period == 0.002


def test_parameters_are_declared_from_the_settings_metadata(mpc) -> None:
    node, _ = mpc
    for f in describe(ControllerSettings):
        assert node.get_parameter(f.name).value == f.default
        assert node.describe_parameter(f.name) == parameter_descriptor(f)
    horizon = node.describe_parameter("horizon_steps").integer_range[0]
    assert (horizon.from_value, horizon.to_value) == (1, 400)
    assert "[s]" in node.describe_parameter("control_period").description
    assert "proxqp, riccati, preview" in node.describe_parameter("method").description
    assert not node.describe_parameter("world_frame").read_only


def test_simulated_clock_before_the_first_clock_message_reports_no_clock() -> None:
    node = MpcNode(parameter_overrides=[Parameter("use_sim_time", value=True)])
    try:
        callback(node, "com_state")(state(stamp=seconds_to_stamp(5.0)))
        callback(node, "on_timer")()
        status = node.diagnostics.publish().status[0]
        assert (status.level, status.message) == (ERROR, "no clock")
        assert node.incidents.failures == 0 and node.incidents.rejected == 0
    finally:
        node.destroy_node()


stamps = st.one_of(st.just(None), st.floats(-0.5, 0.05), st.builds(
    Time, sec=st.integers(-(2**31), 2**31 - 1), nanosec=st.integers(0, 999_999_999)))


@st.composite
def mpc_events(draw):
    """One input of the mpc node: a CoM state, a ZMP, a plan, a tick, a diagnostics status."""
    kind = draw(st.sampled_from(["com_state", "zmp_measured", "footstep_plan", "on_timer", "on_timer", "publish"]))
    stamp = draw(stamps)
    if kind == "com_state":
        msg = state((draw(values), draw(values)), (draw(values), draw(values)))
    elif kind == "zmp_measured":
        msg = PointStamped()
        msg.point.x, msg.point.y = draw(values), draw(values)
    elif kind == "footstep_plan":
        return kind, draw(st.sampled_from(["walk", "walk", "empty", "random"])), None
    else:
        return kind, None, None
    msg.header.frame_id = draw(frames)
    return kind, msg, stamp


def random_plan(draw_poses) -> Path:
    path = Path(header=Header(frame_id="odom"))
    for x, y, qz, qw, t, foot in draw_poses:
        pose = PoseStamped(header=Header(frame_id=foot, stamp=t))
        pose.pose.position.x, pose.pose.position.y = x, y
        pose.pose.orientation.z, pose.pose.orientation.w = qz, qw
        path.poses.append(pose)
    return path


plan_poses = st.lists(st.tuples(values, values, values, values, st.builds(
    Time, sec=st.integers(0, 2**31 - 1), nanosec=st.integers(0, 999_999_999)),
    st.sampled_from(["left", "right", "x"])), max_size=6)


@fuzz
@given(events=st.lists(mpc_events(), max_size=25), poses=plan_poses,
       plan_start=st.floats(-12.0, 1.0), steps=st.integers(0, 8))
def test_fuzz_mpc_callbacks(mpc, events, poses, plan_start: float, steps: int) -> None:
    node, published = mpc
    for kind, msg, stamp in events:
        if kind == "footstep_plan":
            msg = {"walk": lambda: walk(node, steps, plan_start), "empty": Path,
                   "random": lambda: random_plan(poses)}[msg]()
        elif kind == "publish":
            node.diagnostics.publish()
            assert published.last_status().level in (OK, WARN, ERROR)
            continue
        elif stamp is not None:
            msg.header.stamp = stamp if isinstance(stamp, Time) else seconds_to_stamp(now(node) + stamp)
        dispatch(node, kind, msg)
    assert node.incidents.failures == 0, node.incidents.last_failure


@fuzz
@given(changes=st.lists(st.tuples(st.sampled_from([f.name for f in describe(ControllerSettings)]),
                                  st.one_of(st.integers(-10, 500), st.floats(-1.0, 2.0), st.sampled_from(
                                      ["proxqp", "riccati", "preview", "daqp", "x", True])),
                                  st.booleans()), max_size=4))
def test_fuzz_parameters(mpc, changes) -> None:
    """Any set request either applies at the next tick or is rejected with a reason; the node keeps ticking."""
    node, published = mpc
    send_plan(node, walk(node, delay=-1.0))
    for name, value, tick in changes:
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert result.successful or result.reason
        callback(node, "com_state")(state((0.01, 0.0)))  # ticks when its slot is due (rarely: calls µs apart)
        if tick:
            node.tick(now(node))  # the tick itself, whatever triggers it
            assert node.controller.settings == node.parameters.value
    assert node.parameters.value == ControllerSettings(**{f.name: node.get_parameter(f.name).value
                                                          for f in describe(ControllerSettings)})
    callback(node, "on_timer")()
    assert node.incidents.failures == 0, node.incidents.last_failure
    assert published.messages["/jerk_command"]


# ------------------------------------------------- tick trigger, dead reckoning
class FakeClock:
    """Times for :class:`TriggeredTick` called by hand (its timer is never spun here)."""

    def __init__(self) -> None:
        self.t = 100.0
        self.ticks: list[float] = []

    def tick(self, t: float) -> None:
        self.ticks.append(t)


@pytest.fixture
def trigger() -> Iterator[tuple[TriggeredTick, FakeClock]]:
    node, clock = GuardedNode("trigger_test"), FakeClock()
    yield TriggeredTick(node, 0.01, clock.tick, lambda: clock.t), clock
    node.destroy_node()


def test_states_at_the_control_rate_tick_the_moment_they_arrive(trigger) -> None:
    ticks, clock = trigger
    arrivals = 100.0 + 0.003 + 0.01 * np.arange(50) + np.random.default_rng(1).uniform(-0.002, 0.002, 50)
    for t in arrivals:
        assert ticks.event(float(t)), t
        clock.t = float(t) + 0.004  # the watchdog, if it fires between two states, has nothing to do
        ticks.on_timer()
    assert clock.ticks == pytest.approx(arrivals.tolist())
    assert (ticks.event_ticks, ticks.watchdog_ticks) == (50, 0)


def test_faster_states_tick_once_a_period_and_missing_ones_leave_it_to_the_watchdog(trigger) -> None:
    ticks, clock = trigger
    events = 100.0 + 0.004 * np.arange(250)  # 250 Hz of states for a 100 Hz loop, 1 s
    for t in events:
        ticks.event(float(t))
    assert set(clock.ticks) <= set(events.tolist())  # each at a state's arrival
    assert len(clock.ticks) in (99, 100, 101) and np.diff(clock.ticks).min() >= 0.005 - 1e-9
    assert np.diff(clock.ticks).max() <= 0.02 + 1e-9
    count, last = len(clock.ticks), clock.ticks[-1]
    for k in range(1, 30):  # no more states: the timer fires every millisecond, ticks every period
        clock.t = last + 0.001 * k
        ticks.on_timer()
    watchdog = clock.ticks[count:]
    assert len(watchdog) == 2 and watchdog[1] - watchdog[0] == pytest.approx(0.01)
    assert 0.01 <= watchdog[0] - last <= 0.02 + 1e-9 and ticks.watchdog_ticks == 2


def test_the_watchdog_ticks_every_period_without_states(trigger) -> None:
    ticks, clock = trigger
    for k in range(100):
        clock.t = 100.0 + 0.001 * k
        ticks.on_timer()
    assert len(clock.ticks) == 10 and np.diff(clock.ticks) == pytest.approx(0.01)
    clock.t += 5.0  # a stall: no burst of ticks to catch up
    ticks.on_timer()
    ticks.on_timer()
    assert len(clock.ticks) == 11


class ClosedLoop:
    """An mpc node on a clock set by hand, walking a plan with an exact LIPM robot (callbacks called directly).

    Each control period the robot's state and ZMP are delivered 0.3 ms after they are measured, and the
    command applies from when the node sent it (the clock does not move during a tick). ``gap`` = (start,
    end) times (s from the plan start) without state: the node ticks on its watchdog alone. The robot's
    support polygons are those of the node's plan (a stopped walk puts no foot down after the stop).
    """

    PERIOD = 0.01

    def __init__(self, overrides: list[Parameter] | None = None, plan_delay: float = 0.5) -> None:
        # A generous solve budget: no fallback from the machine's load, the run is deterministic.
        self.node = MpcNode(parameter_overrides=[Parameter("use_sim_time", value=True),
                                                 Parameter("solver_time_budget", value=1.0), *(overrides or [])])
        self.clock = self.node.get_clock()
        self.t0 = 100.0
        self.set_time(self.t0)
        self.jerks: list[tuple[float, np.ndarray]] = []
        self.node._jerk_pub.publish = lambda msg: self.jerks.append(
            (self.now(), np.array([msg.vector.x, msg.vector.y])))
        self.plan = walking_plan(steps=6).shifted(self.t0 + plan_delay)
        send_plan(self.node, plan_to_path(self.plan, "odom", ("left", "right")))
        self.robot, self.model = LipmRobot(np.zeros(2)), LipmModel()
        self.robot.advance(self.t0)
        self.timeline = Timeline.from_plan(self.plan, FootGeometry(), self.model.omega)
        self.balance = BalanceMonitor()
        self._history: deque[tuple[float, np.ndarray]] = deque(maxlen=50)  # (t, true state) for delays
        self.statuses: list[tuple[float, object]] = []
        self._k = 0  # control periods run

    def set_time(self, t: float) -> None:
        frozen_clock(self.node, t)

    def now(self) -> float:
        return time_to_seconds(self.clock.now())

    def run(self, until: float, gap: tuple[float, float] = (math.inf, math.inf), delay_ticks: int = 0,
            stamped: bool = True) -> None:
        """Walk until plan time ``until``; ``delay_ticks``: each measurement delivered that many periods late,
        stamped with its time (``stamped``) or not at all (a zero stamp: a robot without measurement stamps)."""
        start = self.plan.steps[0].t
        while (t := self.t0 + self._k * self.PERIOD) < start + until:
            self._k += 1
            k = self._k
            self.robot.advance(t)
            self._history.append((t, self.robot.state.copy()))
            measured_at, state = self._history[max(0, len(self._history) - 1 - delay_ticks)]
            stamp = seconds_to_stamp(measured_at) if stamped else seconds_to_stamp(0.0)
            plan = self.node.controller.plan  # None until the first state admits the plan
            if plan is not None and plan is not self.timeline.plan:  # the feet do what the node's plan says
                self.timeline = Timeline.from_plan(plan, FootGeometry(), self.model.omega)
            self.balance.check(self.timeline.support_polygon(t), self.model.zmp(self.robot.state))
            sent = len(self.jerks)
            self.set_time(t + 0.0003)
            if gap[0] <= t - start < gap[1]:
                self.node.tick(t + 0.0003)  # what the watchdog does
            else:
                callback(self.node, "com_state")(odometry_msg(state[0], state[1], 0.8, "odom", "com", stamp))
                callback(self.node, "zmp_measured")(point_msg(self.model.zmp(state), "odom", stamp))
            assert len(self.jerks) == sent + 1, f"no tick at {t - start:.3f} s"
            self.robot.command(self.jerks[-1][0], self.jerks[-1][1])  # from when the node says it sent it
            if k % 10 == 0:
                self.statuses.append((t - start, self.node.diagnostics.publish().status[0]))

    def stall(self, duration: float, command_timeout: float = 0.05) -> None:
        """The node's process stalls ``duration`` s: no tick, no callback. The robot holds the last jerk
        ``command_timeout`` s, then balances on its own (the fake robot's DCM feedback, every ms) over the feet
        that are down: the walk cut after the footstep in progress (no foot lifts off without commands)."""
        start, end = self.t0 + self._k * self.PERIOD, self.t0 + (self._k + round(duration / self.PERIOD)) * self.PERIOD
        plan = self.node.controller.plan
        cut = stopping_plan(plan, start, ControllerSettings().double_support_duration)
        self.timeline = Timeline.from_plan(plan if cut is None else cut[0], FootGeometry(), self.model.omega)
        hold = self.robot.state[0].copy()
        t = start
        while t < end - 1e-9:
            t = min(end, t + 0.001)
            if t > start + command_timeout:
                self.robot.jerk = balance_jerk(self.robot.state, self.model, self.timeline.support_polygon(t), hold,
                                               2.0, 50.0, 0.01)
            self.robot.advance(t)
            self.balance.check(self.timeline.support_polygon(t), self.model.zmp(self.robot.state))
        self._k += round(duration / self.PERIOD)

    def close(self) -> None:
        self.node.destroy_node()


@pytest.mark.parametrize("identify", [True, False])
def test_unstamped_measurements_50_ms_late_are_walked_on_the_latency_identified(identify: bool) -> None:
    """A robot without measurement stamps whose states arrive 50 ms late (the zero-stamp path): the node
    identifies the latency from how the velocities follow its jerks (issue 20) and walks the plan; without the
    identification (the old path: measured at arrival) the same walk falls."""
    loop = ClosedLoop([Parameter("estimate_measurement_delay", value=identify)])
    try:
        if identify:
            loop.run(6.5, delay_ticks=5, stamped=False)
            assert loop.node.controller.latency.delay == pytest.approx(0.05, abs=0.01)
            assert loop.balance.max_violation <= 1e-3
            assert np.linalg.norm(loop.robot.state[0] - loop.plan.final_stance_center) < 0.02
        else:
            loop.run(1.5, delay_ticks=5, stamped=False)  # (past it the node re-initializes on a far state)
            assert loop.balance.max_violation > 1e-3
    finally:
        loop.close()


def test_a_stall_of_the_node_cuts_the_walk_after_the_footstep_in_progress() -> None:
    """0.3 s without a tick mid-step (max_tick_gap 0.1 s): the robot went without commands, so the walk is cut
    after the footstep in progress at the last tick, as a deactivation cuts it, and the node says why."""
    loop = ClosedLoop()
    try:
        loop.run(3.55)  # step 5 swinging (lift-off 3.6 s)
        full, last_tick = loop.node.controller.plan, loop.jerks[-1][0]
        loop.stall(0.3)
        loop.run(3.9)
        status = loop.node.diagnostics.publish().status[0]
        values = diagnostic_values(status)
        assert values["tick_stalls"] == "1"
        cut, _ = stopping_plan(full, last_tick, ControllerSettings().double_support_duration)
        assert loop.node.controller.plan.steps == cut.steps  # stands after the swing in progress lands
        assert len(cut) < len(full)
        assert status.level == WARN and status.message.startswith("after a stall of 0.3"), status.message
        loop.run(12.0)  # stopped or continued, the rest of the walk is walked
        assert np.all(np.isfinite([j for _, j in loop.jerks]))
        assert loop.balance.max_violation == 0.0  # up: its own balance through the stall, the node's after
        assert np.linalg.norm(loop.robot.state[1]) < 0.01
        assert np.linalg.norm(loop.robot.state[0] - full.final_stance_center) < 0.02, [(round(t, 2), s.message, diagnostic_values(s)["plan_status"]) for t, s in loop.statuses[-140::10]]
        assert diagnostic_values(loop.node.diagnostics.publish().status[0])["plan_status"] == "finished"
    finally:
        loop.close()


def test_after_a_stall_the_node_commands_nothing_until_a_fresh_state() -> None:
    """1.5 s stall mid-step, then (as on the wall clock, where the timer fires before the states queued meanwhile
    are taken) a tick with only the state from before the stall: dead reckoning across the stall (the CoM
    predicted metres away) is no ground to command from, so the node sends no jerk_command until a fresh state
    comes; the robot's own balance holds it meanwhile, and the walk goes on from the fresh state."""
    loop = ClosedLoop()
    try:
        loop.run(3.55)  # step 5 swinging
        full = loop.node.controller.plan
        loop.stall(1.5)
        sent = len(loop.jerks)
        for k in range(3):  # watchdog ticks before the backlog's states are taken
            t = loop.t0 + loop._k * loop.PERIOD + 0.0003 + k * 0.001
            loop.set_time(t)
            loop.node.tick(t)
        assert len(loop.jerks) == sent, f"commanded from a 1.5 s dead reckoning: {loop.jerks[sent:]}"
        status = loop.node.diagnostics.publish().status[0]
        assert diagnostic_values(status)["control"] == "stalled", diagnostic_values(status)["control"]
        loop.stall(0.01, command_timeout=0.0)  # its own balance, still
        loop.run(14.0)  # fresh states from now on (the rest of the walk shifted by the stall)
        assert loop.balance.max_violation == 0.0
        assert np.linalg.norm(loop.robot.state[1]) < 0.01
        assert np.linalg.norm(loop.robot.state[0] - full.final_stance_center) < 0.02, [(round(t, 2), s.message, diagnostic_values(s)["plan_status"]) for t, s in loop.statuses[-140::10]]
    finally:
        loop.close()


def test_a_stall_within_a_tick_sends_nothing_of_that_tick() -> None:
    """The process stopped mid-solve for 1.5 s (a SIGSTOP between computing and sending): what the tick computed
    is for a robot 1.5 s ago, so nothing of it is sent (no jerk_command, no walking_trajectory); the next tick
    sees the stall and the walk goes on as after any stall."""
    loop = ClosedLoop()
    try:
        loop.run(3.55)
        trajectories: list = []
        loop.node._trajectory_pub.publish = trajectories.append
        loop.node._trajectory_pub.get_subscription_count = lambda: 1
        sent, solve = len(loop.jerks), loop.node.controller.solve
        t = loop.t0 + loop._k * loop.PERIOD + 0.0003

        def stopped_mid_solve(*args, **kwargs):
            loop.set_time(t + 1.5)
            return solve(*args, **kwargs)

        loop.node.controller.solve = stopped_mid_solve
        loop.set_time(t)
        loop.node.tick(t)
        loop.node.controller.solve = solve
        assert len(loop.jerks) == sent and not trajectories
        loop.node.tick(t + 1.5)
        assert diagnostic_values(loop.node.diagnostics.publish().status[0])["tick_stalls"] == "1"
        assert len(loop.jerks) == sent  # no state since: nothing sent on the prediction across the stall
    finally:
        loop.close()


def test_short_tick_gaps_are_no_stall() -> None:
    """Gaps up to max_tick_gap (a loaded machine's jitter) leave the walk as it is."""
    loop = ClosedLoop()
    try:
        loop.run(3.45)
        full = loop.node.controller.plan
        loop.stall(0.08)
        loop.run(3.8)
        assert loop.node.controller.plan is full
        assert diagnostic_values(loop.node.diagnostics.publish().status[0])["tick_stalls"] == "0"
    finally:
        loop.close()


def test_past_release_after_the_node_stops_commanding_on_dead_reckoning() -> None:
    """State lost for good: open loop, the walk stopped (max_open_loop), and once its last touchdown is
    release_after past, no jerk_command any more (the robot's own balance holds it); a state brings it back."""
    loop = ClosedLoop([Parameter("max_open_loop", value=0.2), Parameter("release_after", value=0.5)])
    try:
        loop.run(3.45)
        jerks = len(loop.jerks)
        for k in range(1, 400):  # 4 s of watchdog ticks without a state
            t = loop.t0 + (loop._k + k) * loop.PERIOD
            loop.set_time(t)
            loop.node.tick(t)
        plan = loop.node.controller.plan
        released = [t for t, _ in loop.jerks[jerks:]]
        assert released and released[-1] < plan.last_touchdown + 0.5 + 0.02 <= t
        status = loop.node.diagnostics.publish().status[0]
        assert diagnostic_values(status)["control"] == "released"
        assert "own balance" in status.message
    finally:
        loop.close()


def test_open_loop_through_a_state_gap_commands_what_closed_loop_would() -> None:
    """0.5 s without state mid-step: the prediction is exact, so the commands are the gapless walk's."""
    runs = {}
    for name, gap in (("gapless", (math.inf, math.inf)), ("gap", (3.45, 3.95))):
        loop = ClosedLoop()
        try:
            loop.run(5.5, gap)
            runs[name] = loop
        finally:
            loop.close()
    gapless, gap = (np.array([j for _, j in runs[n].jerks]) for n in ("gapless", "gap"))
    assert np.abs(gap - gapless).max() < 1e-4 * max(1.0, np.abs(gapless).max())
    assert np.abs(gapless).max() > 1.0  # a walk, not a standstill
    loop = runs["gap"]
    assert loop.balance.max_violation == 0.0
    during = [status for t, status in loop.statuses if 3.6 <= t < 3.95]
    assert during and all(s.level == ERROR and "open loop" in s.message for s in during)
    assert {diagnostic_values(s)["control"] for s in during} == {"open loop"}
    after = [status for t, status in loop.statuses if t >= 4.0]
    assert after and all(s.level == OK and diagnostic_values(s)["control"] == "closed loop" for s in after)


def test_past_max_open_loop_the_walk_stops_on_the_footstep_in_progress() -> None:
    loop = ClosedLoop([Parameter("max_open_loop", value=0.2)])
    try:
        loop.run(3.45)  # mid single support on step 4 (touchdown 3.2 s), step 5 swinging
        full = loop.node.controller.plan
        loop.run(4.3, gap=(3.45, 4.3))  # 0.85 s blind: stop at 0.3 s, the state is back after step 6 would lift off
        stopped = loop.node.controller.plan
        assert stopped.steps == full.steps[:6]
        loop.run(9.0)
        status = loop.node.diagnostics.publish().status[0]
        assert status.level == WARN and status.message.startswith("walk stopped: no state for 0.3")
        assert diagnostic_values(status)["plan_status"].startswith("stopped: no state")
        assert loop.node.controller.plan is stopped  # stays stopped until a new plan
        com = loop.robot.state[0]
        assert np.linalg.norm(com - stopped.final_stance_center) < 0.01 and np.abs(loop.robot.state[1]).max() < 0.01
        assert loop.balance.max_violation == 0.0
    finally:
        loop.close()


def test_a_stop_before_the_walk_is_undone_when_the_state_returns_in_time() -> None:
    loop = ClosedLoop(plan_delay=3.0)
    try:
        loop.run(-2.5)
        full = loop.node.controller.plan
        loop.run(-0.9, gap=(-2.5, -0.9))  # 1.6 s blind in the initial stance: stopped
        assert loop.node.controller.plan.steps == full.steps[:2]
        loop.run(-0.8)  # the state is back 1.8 s before the first lift-off: the walk resumes
        assert loop.node.controller.plan is full
        loop.run(6.5)
        assert loop.balance.max_violation == 0.0
        assert np.linalg.norm(loop.robot.state[0] - full.final_stance_center) < 0.01
        assert diagnostic_values(loop.node.diagnostics.publish().status[0])["plan_status"] == "finished"
        assert [s for t, s in loop.statuses if "stopped" in s.message and t < -0.9]  # it did stop
    finally:
        loop.close()


# ------------------------------------------------------------ fake robot
def test_robot_integrates_the_held_jerk_exactly() -> None:
    robot = LipmRobot(np.array([0.1, 0.0]))
    robot.command(0.0, np.array([6.0, 0.0]))
    assert robot.advance(0.5) and robot.advance(1.0)
    assert robot.state[:, 0].tolist() == pytest.approx([0.1 + 1.0, 3.0, 6.0])  # jerk t³/6, t²/2, t
    robot.push(1.0, np.array([0.0, 0.5]))
    assert robot.state[1, 1] == 0.5
    assert not robot.advance(0.5)  # backwards: time base restarted
    assert not robot.advance(5.0)  # too far ahead
    assert robot.state[0, 0] == pytest.approx(1.1)


def test_delay_line_returns_the_newest_sample_old_enough() -> None:
    line = DelayLine()
    assert line.read(1.0) is None
    for t in (0.0, 0.01, 0.02, 0.03):
        line.record(t, np.array([t]))
    assert line.read(0.005)[0] == 0.0
    assert line.read(0.025)[0] == 0.02
    assert line.read(1.0)[0] == 0.03
    # now - latency a rounding error short of the sample it names still reads that sample
    line.clear()
    for k in range(60):  # the lockstep's times: integer nanoseconds, in seconds
        line.record((100_000_000_000 + k * 10_000_000) * 1e-9, np.array([k]))
    now = 100_500_000_000 * 1e-9
    assert now - 0.03 < 100_470_000_000 * 1e-9
    assert line.read(now - 0.03)[1][0] == 47


def test_balance_monitor_measures_outside_exactly() -> None:
    monitor, foot = BalanceMonitor(), sole(0.0, 0.0, 0.0, 0.2, 0.1)
    monitor.check(foot, np.array([0.0, 0.0]))
    assert monitor.margin == pytest.approx(-0.05) and monitor.max_violation == 0.0
    monitor.check(foot, np.array([0.13, 0.09]))  # beyond a corner
    assert monitor.margin == pytest.approx(math.hypot(0.03, 0.04))
    assert monitor.worst_since_last_call() == pytest.approx(0.05) and monitor.worst_since_last_call() == -math.inf
    assert monitor.max_violation == pytest.approx(0.05)


def standing_trajectory(node: Node, left_x: float = 0.0, stamp: float | None = None, lead: float = 1.0) -> bytes:
    """A serialized ``walking_trajectory``: both feet standing 0.2 m apart at the origin (the left one at
    ``left_x``) ``lead`` s after its ``stamp`` (s; None: the node clock's now)."""
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
    from geometry_msgs.msg import Transform, Twist

    header_stamp = node.get_clock().now().to_msg() if stamp is None else seconds_to_stamp(stamp)
    msg = MultiDOFJointTrajectory(header=Header(frame_id="odom", stamp=header_stamp))
    msg.joint_names = ["com", "left", "right"]
    point = MultiDOFJointTrajectoryPoint(velocities=[Twist()] * 3, accelerations=[Twist()] * 3)
    point.transforms = [Transform() for _ in range(3)]
    point.transforms[1].translation.y, point.transforms[2].translation.y = 0.1, -0.1
    point.transforms[1].translation.x = left_x
    point.time_from_start.sec = int(lead)
    point.time_from_start.nanosec = round((lead - int(lead)) * 1e9)
    msg.points = [point]
    return serialize_message(msg)


def random_trajectory(draw_poses) -> bytes:
    """A serialized ``walking_trajectory`` of random points (one per pose; the poses' values for every joint)."""
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
    from geometry_msgs.msg import Transform, Twist

    msg = MultiDOFJointTrajectory(header=Header(frame_id="odom"), joint_names=["com", "left", "right"])
    for x, y, qz, qw, t, foot in draw_poses:
        transform = Transform()
        transform.translation.x, transform.translation.y, transform.rotation.z, transform.rotation.w = x, y, qz, qw
        joints = 3 if foot != "x" else 2  # "x": a point with a joint missing
        point = MultiDOFJointTrajectoryPoint(transforms=[transform] * joints, velocities=[Twist()] * joints,
                                             accelerations=[Twist()] * joints)
        point.time_from_start.sec, point.time_from_start.nanosec = t.sec, t.nanosec
        msg.points.append(point)
    return serialize_message(msg)


def test_robot_reports_no_plan_then_its_balance(robot) -> None:
    node, published = robot
    callback(node, "on_state_tick")()
    node.diagnostics.publish()
    assert (published.last_status().name, published.last_status().message) == (
        "/fake_robot: balance", "feet unknown: no walking_trajectory yet")
    assert published.messages["/com_state"][-1].child_frame_id == "com"
    callback(node, "walking_trajectory")(standing_trajectory(node))  # the feet put down where it says
    callback(node, "on_state_tick")()
    node.diagnostics.publish()
    values = diagnostic_values(published.last_status())
    assert published.last_status().level == OK and float(values["zmp_margin_m"]) < 0.0
    push = Vector3Stamped()
    push.vector.x = 5.0
    callback(node, "push")(push)
    node.robot.advance(node.robot.time + 0.5)
    callback(node, "on_state_tick")()
    node.diagnostics.publish()
    assert published.last_status().level == ERROR and published.last_status().message.startswith("fell: ZMP")


def test_on_the_wall_clock_a_command_takes_effect_at_the_instant_it_was_sent(robot) -> None:
    """simulation_delay: the simulation runs behind the clock, and a jerk_command takes effect at its source
    timestamp however late the robot's process handles it; one later than the delay is applied at once
    (counted in late_commands), one older than command_timeout dropped (stale_commands). The fall of a held
    jerk is logged with what the robot was doing."""
    node, _ = robot
    delay = node.parameters.value.simulation_delay
    assert delay > 0.0 and node.needs_message_info
    callback(node, "walking_trajectory")(standing_trajectory(node))
    start = node.sim.robot.time  # the clock less the delay, when the feet were put down
    clock = [start]
    node._now = lambda: clock[0]  # the simulation's time: the node clock less simulation_delay
    jerk = Vector3Stamped(header=Header(frame_id="odom"))
    jerk.vector.x = 2.0
    sent = start + 0.005
    node.on_jerk(jerk, {"source_timestamp": round(sent * 1e9)})  # handled before the simulation gets there
    clock[0] = sent + 0.02
    node.on_state_tick()
    expected = integrate(np.zeros((3, 2)), np.array([2.0, 0.0]), 0.02)  # at rest until sent, then 2 m/s³
    np.testing.assert_allclose(node.sim.robot.state, expected, rtol=1e-4)  # (clock times: ~0.2 µs resolution)
    assert node.late_commands == 0
    jerk.vector.x = -10.0
    node.on_jerk(jerk, {"source_timestamp": round((sent + 0.01) * 1e9)})  # sent before the simulation's time
    assert node.late_commands == 1 and node.sim.robot.jerk[0] == -10.0  # applied at once
    jerk.vector.x = 5.0  # sent longer than command_timeout before the simulation's time: stale, dropped
    node.on_jerk(jerk, {"source_timestamp": round((node.sim.robot.time - 0.2) * 1e9)})
    assert node.stale_commands == 1 and node.sim.robot.jerk[0] == -10.0
    assert node.set_parameters([Parameter("command_timeout", value=0.0)])[0].successful  # holds it forever: a fall
    for _ in range(10):
        clock[0] += 0.05
        node.on_state_tick()
    assert node.sim.incidents >= 1 and node.sim.last_incident.describe().startswith("fall at")


def test_a_walking_trajectory_sent_long_after_it_was_computed_moves_no_foot(robot) -> None:
    """A walking_trajectory stamped more than command_timeout before it was sent (its sender's process stopped
    between computing and sending it: a SIGSTOP mid-tick, found on the wall clock) is stale: where it puts the
    feet now is where the plan had gone meanwhile, not where the feet are (it moved a foot 369 mm). Dropped and
    counted; the same step sent at once is walked."""
    node, _ = robot
    callback(node, "walking_trajectory")(standing_trajectory(node))
    clock = [node.sim.robot.time]  # the simulation's time (the node clock less simulation_delay)
    node._now = lambda: clock[0]
    sent = clock[0] + 0.005  # handled before the simulation gets there
    node.on_trajectory(left_step(sent - 1.5, 0.3), {"source_timestamp": round(sent * 1e9)})
    clock[0] = sent + 0.6
    node.on_state_tick()
    assert node.stale_commands == 1
    assert node.sim.feet.poses[0, :3].tolist() == [0.0, 0.1, 0.0] and node.sim.feet.fault_count == 0
    sent = clock[0] + 0.005
    node.on_trajectory(left_step(sent, 0.3), {"source_timestamp": round(sent * 1e9)})
    clock[0] = sent + 0.6
    node.on_state_tick()
    assert node.stale_commands == 1 and node.sim.feet.fault_count == 0
    np.testing.assert_allclose(node.sim.feet.poses[0, :3], [0.3, 0.1, 0.0], atol=1e-9)


def test_commands_queued_while_the_robot_process_was_held_up_take_effect_when_they_were_sent(robot) -> None:
    """The fake robot's own process held up 0.3 s on the wall clock (found there: one state 0.37 s late, "no
    command for 0.30 s: balancing on its own", 25 late and 14 stale commands, a foot held then retargeted 179
    mm). The mpc node's commands were sent on time and wait in this process's readers: a real robot got them.
    The first callback after the hold-up takes them before simulating the hold-up, each at the instant it was
    sent: no late or stale command, the robot never on its own balance, the left foot stepped as commanded."""
    from rclpy.executors import SingleThreadedExecutor
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from lipm_mpc_ros.ros.fake_robot_node import COMMAND_QOS
    from lipm_mpc_ros.ros.messages import RELIABLE_QOS

    node, _ = robot
    assert node.needs_message_info  # wall clock with a simulation delay: commands take effect when sent
    client = rclpy.create_node("held_up_robot_client")
    try:
        jerk_pub = client.create_publisher(Vector3Stamped, "jerk_command", COMMAND_QOS)
        feet_pub = client.create_publisher(MultiDOFJointTrajectory, "walking_trajectory", RELIABLE_QOS)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + 10.0
        while (jerk_pub.get_subscription_count() < 1 or feet_pub.get_subscription_count() < 1) and (
                time.monotonic() < deadline):
            executor.spin_once(timeout_sec=0.01)
        callback(node, "walking_trajectory")(standing_trajectory(node))
        node.on_state_tick()
        start = now(node)
        # Held up (nobody spins the node): 0.3 s of commands arrive, a jerk every 10 ms and the left foot's step.
        feet_pub.publish(deserialize_message(left_step(start, 0.3), MultiDOFJointTrajectory))
        sent = 0
        while now(node) < start + 0.3:
            msg = Vector3Stamped(header=Header(frame_id="odom", stamp=seconds_to_stamp(now(node))))
            msg.vector.x = 2.0
            jerk_pub.publish(msg)
            sent += 1
            time.sleep(0.01)
        time.sleep(0.05)  # the last ones delivered
        node.on_state_tick()  # the first callback after the hold-up
        for _ in range(50):
            executor.spin_once(timeout_sec=0.0)  # the readers' queues, if anything is left there
        node.on_state_tick()
        assert (node.late_commands, node.stale_commands) == (0, 0)
        assert node.sim.last_command > start + 0.25  # the last jerk of the hold-up taken
        time.sleep(max(0.0, start + 0.6 - now(node) + node.parameters.value.simulation_delay))
        node.on_state_tick()  # past the landing
        assert node.sim.feet.fault_count == 0
        np.testing.assert_allclose(node.sim.feet.poses[0, :3], [0.3, 0.1, 0.0], atol=1e-6)
        executor.remove_node(node)
    finally:
        client.destroy_node()


def left_step(stamp: float, length: float) -> bytes:
    """A serialized ``walking_trajectory`` stamped ``stamp`` (s): the left foot steps ``length`` m forward (up
    5 cm at 0.25 s, down at 0.5 s), the right one stands."""
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
    from geometry_msgs.msg import Transform, Twist

    msg = MultiDOFJointTrajectory(header=Header(frame_id="odom", stamp=seconds_to_stamp(stamp)))
    msg.joint_names = ["com", "left", "right"]
    for lead, x, z in ((0.25, length / 2.0, 0.05), (0.5, length, 0.0)):
        point = MultiDOFJointTrajectoryPoint(velocities=[Twist()] * 3, accelerations=[Twist()] * 3)
        point.transforms = [Transform() for _ in range(3)]
        point.transforms[1].translation.x, point.transforms[1].translation.z = x, z
        point.transforms[1].translation.y, point.transforms[2].translation.y = 0.1, -0.1
        point.time_from_start.nanosec = round(lead * 1e9)
        msg.points.append(point)
    return serialize_message(msg)


@st.composite
def robot_events(draw):
    kind = draw(st.sampled_from(["jerk_command", "push", "walking_trajectory", "on_state_tick",
                                 "publish"]))
    if kind in ("jerk_command", "push"):
        msg = Vector3Stamped(header=Header(frame_id=draw(frames)))
        msg.vector.x, msg.vector.y = draw(values), draw(values)
        return kind, msg
    if kind == "walking_trajectory":
        return kind, draw(st.sampled_from(["standing", "random", "truncated"]))
    return kind, None


@fuzz
@given(events=st.lists(robot_events(), max_size=30), poses=plan_poses,
       latency=st.sampled_from([0.0, 0.0, 0.002, 0.5]))
def test_fuzz_robot_callbacks(robot, events, poses, latency: float) -> None:
    node, published = robot
    assert node.set_parameters([Parameter("latency", value=latency), Parameter("zmp_noise", value=0.01)])
    for kind, msg in events:
        if kind == "walking_trajectory":
            msg = {"standing": lambda: standing_trajectory(node), "random": lambda: random_trajectory(poses),
                   "truncated": lambda: standing_trajectory(node)[:-9]}[msg]()
        if kind == "publish":
            node.diagnostics.publish()
            assert published.last_status().level in (OK, WARN, ERROR)
        else:
            dispatch(node, kind, msg)
    assert node.incidents.failures == 0, node.incidents.last_failure


# ------------------------------------------------------- plan publisher
def test_plan_publisher_waits_for_a_subscriber_then_publishes_once(monkeypatch: pytest.MonkeyPatch) -> None:
    node = FootstepPlanPublisher(parameter_overrides=[Parameter("steps", value=3),
                                                      Parameter("start_delay", value=2.0)])
    try:
        published = Published(node, monkeypatch)
        (publisher,) = [p for p in node.publishers if p.topic_name == "/footstep_plan"]
        monkeypatch.setattr(publisher, "get_subscription_count", lambda: 0)
        callback(node, "publish")()
        assert not published.messages["/footstep_plan"]
        monkeypatch.setattr(publisher, "get_subscription_count", lambda: 1)
        callback(node, "publish")()
        (path,) = published.messages["/footstep_plan"]
        assert len(path.poses) == 5 and path.poses[0].header.frame_id == "right"
        start = path.poses[0].header.stamp.sec + path.poses[0].header.stamp.nanosec * 1e-9
        assert start == pytest.approx(now(node) + 2.0, abs=0.5)
        assert not node.set_parameters([Parameter("plan_file", value="/nonexistent.yaml")])[0].successful
        assert node.set_parameters([Parameter("steps", value=4)])[0].successful
        callback(node, "publish")()
        assert len(published.messages["/footstep_plan"][-1].poses) == 6
    finally:
        node.destroy_node()


def test_plan_publisher_with_a_bad_plan_file_does_not_start() -> None:
    with pytest.raises(PlanError, match="cannot read"):
        FootstepPlanPublisher(parameter_overrides=[Parameter("plan_file", value="/nonexistent.yaml")])


def test_a_robot_whose_dcm_leaves_far_outside_its_soles_has_fallen_and_lies_still() -> None:
    """Past fall_distance the fake robot lies still: a fallen body does not run to 1e30 m (as the pendulum
    integrated on would), and it reports it."""
    from lipm_mpc_ros.ros.fake_robot_node import FakeRobotSettings, RobotSimulation

    sim = RobotSimulation(FakeRobotSettings(command_timeout=0.0, fall_distance=1.0))
    sim.advance(10.0)
    poses = np.array([[[0.0, 0.1, 0.0, 0.0]], [[0.0, -0.1, 0.0, 0.0]]])
    sim.command_feet(10.0, np.array([10.5]), poses, np.zeros_like(poses))
    sim.command(10.0, np.array([30.0, 0.0]))  # held: the ZMP leaves the soles, the CoM falls away
    for k in range(1, 501):
        sim.advance(10.0 + 0.01 * k)
    assert sim.fallen_at is not None and 10.0 < sim.fallen_at < 13.0
    com = sim.robot.state.copy()
    sim.command(15.0, np.array([1e3, 1e3]))
    sim.push(15.0, np.array([5.0, 5.0]))
    sim.advance(15.5)
    np.testing.assert_array_equal(sim.robot.state, com)
    assert np.all(com[1:] == 0.0) and np.linalg.norm(com[0]) < 5.0
