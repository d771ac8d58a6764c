"""``bench realtime``'s figures on synthetic streams, and what session 13 changed on the loop's critical path.

* :func:`~lipm_mpc_ros.benchmarks.realtime.split_misses` tells the mpc node's
  misses (its state came on time) from the robot's (the state came late),
  :func:`~lipm_mpc_ros.benchmarks.realtime.loop_figures` gives the misses and
  the latency of send times, :func:`~lipm_mpc_ros.benchmarks.realtime.cpu_figures`
  the CPU per tick and its ratios to the bare pair;
* the mpc node reads ``com_state`` raw
  (:func:`~lipm_mpc_ros.ros.messages.odometry_values`): the same values, to
  the bit, as from rclpy's message, on varied messages (frame ids of every
  length, child frames, non-finite and huge numbers), the same errors, and the
  same commands from a node fed the bytes as from one fed the messages;
* the fake robot publishes ``com_state`` and ``zmp_measured`` first in its
  state tick, then ``true_zmp`` and the feet.

No timing is asserted.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message

from lipm_mpc_ros.benchmarks import realtime
from lipm_mpc_ros.ros import messages
from lipm_mpc_ros.ros.messages import odometry_msg, odometry_to_state, odometry_values, seconds_to_stamp

P = 0.002  # s, 500 Hz


def loop(n: int, latency: float = 0.3 * P) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """States every P (stamps in ns, send times in s) and a command answering each ``latency`` later."""
    sent = 100.0 + P * np.arange(n)
    stamps = np.round(sent * 1e9).astype(np.int64)
    return stamps, sent, stamps.copy(), sent + latency


def test_a_late_command_after_an_on_time_state_is_the_nodes_miss() -> None:
    states, state_sent, jerks, jerk_sent = loop(50)
    jerk_sent[20:] += 1.2 * P  # command 20 late: the gap 19 -> 20 is 2.2 P, one period missed
    assert realtime.deadline_misses(jerk_sent, P) == 1
    assert realtime.split_misses(P, states, state_sent, jerks, jerk_sent) == (1, 0)


def test_a_command_late_because_its_state_came_late_is_the_robots_miss() -> None:
    states, state_sent, jerks, jerk_sent = loop(50)
    state_sent[30:] += 2.1 * P  # the robot's state 30 comes 3.1 P after state 29, and its command with it
    jerk_sent[30:] += 2.1 * P
    assert realtime.deadline_misses(jerk_sent, P) == 2
    assert realtime.split_misses(P, states, state_sent, jerks, jerk_sent) == (0, 2)


def test_a_watchdog_tick_repeating_a_stamp_is_judged_by_the_state_it_waited_for() -> None:
    states, state_sent, jerks, jerk_sent = loop(50)
    # State 10 never reaches the node (it was sent on time): the watchdog ticks late on state 9's stamp.
    jerks[10], jerk_sent[10] = jerks[9], jerk_sent[9] + 2.0 * P
    assert realtime.split_misses(P, states, state_sent, jerks, jerk_sent) == (1, 0)
    # Had state 10 been late itself, the robot's.
    state_sent[10:] += 1.0 * P
    assert realtime.split_misses(P, states, state_sent, jerks, jerk_sent) == (0, 1)


def test_loop_figures_on_send_times() -> None:
    states, state_sent, jerks, jerk_sent = loop(1000, latency=0.25 * P)
    kept = np.r_[0:500, 502:1000]  # the commands of states 500 and 501 never sent: a 3 P gap, two periods missed
    jerks, jerk_sent = jerks[kept], jerk_sent[kept]
    figures = realtime.loop_figures(P, 1000 * P, states, state_sent, jerks, jerk_sent)
    assert figures["miss_pct"] == pytest.approx(100.0 * 2 / 1000)
    assert figures["latency_method"] == "stamp" and figures["matched_pct"] == 100.0
    assert figures["latency_median_us"] == pytest.approx(0.25 * P * 1e6, abs=0.1)
    assert figures["max_gap_ms"] == pytest.approx(3.0 * P * 1e3, abs=1e-3)


def test_cpu_per_tick_and_the_ratios_to_the_bare_pair() -> None:
    per_tick, ratios = realtime.cpu_figures(
        {"mpc_node": 4.0, "fake_robot": 6.0, "echo": 1.0, "echo_source": 0.5},
        {"mpc_node": 10000, "fake_robot": 10000, "echo": 10000, "echo_source": 10000})
    assert per_tick == {"mpc_node": 400.0, "fake_robot": 600.0, "echo": 100.0, "echo_source": 50.0}
    assert ratios == {"mpc_node_vs_echo": 4.0, "fake_robot_vs_source": 12.0}
    per_tick, ratios = realtime.cpu_figures({"mpc_node": 1.0, "fake_robot": 1.0, "echo": 0.0, "echo_source": 1.0},
                                            {"mpc_node": 10, "fake_robot": 0, "echo": 10, "echo_source": 10})
    assert math.isnan(per_tick["fake_robot"]) and math.isnan(ratios["mpc_node_vs_echo"])


def test_the_bare_pair_is_compared_on_arrival_times_too() -> None:
    ours = {"miss_pct": 1.25, "latency_p99_us": 900.0, "arrival": {"miss_pct": 4.0, "latency_p99_us": 2000.0}}
    bare = {"miss_pct": 0.5, "latency_p99_us": 600.0, "arrival": {"miss_pct": 2.0, "latency_p99_us": 1000.0}}
    assert realtime.compare_with_bare(ours, bare) == {"miss_pp": 0.75, "latency_p99_ratio": 1.5,
                                                      "arrival_miss_pp": 2.0, "arrival_latency_p99_ratio": 2.0}


# ------------------------------------------------------- com_state, raw
NASTY = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e7, -0.0, 5e-324]
numbers = st.one_of(st.floats(-2.0, 2.0), st.sampled_from(NASTY), st.floats(allow_nan=True, allow_infinity=True))
frame_ids = st.one_of(st.sampled_from(["", "odom", "com", "map", "base_link"]),
                      st.text(st.characters(min_codepoint=33, max_codepoint=0x2FF), max_size=11))


def odometry(frame: str, child: str, values: list[float], sec: int, nanosec: int) -> Odometry:
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = frame, child
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear
    p.x, p.y, p.z, q.x, q.y, q.z, q.w, v.x, v.y, v.z = values
    msg.twist.twist.angular.z = 0.5
    msg.pose.covariance[0] = msg.twist.covariance[35] = 1.0  # the covariances are skipped, not read
    return msg


def bits(values) -> list:
    """Floats as their bits (NaN == NaN, -0.0 != 0.0), anything else as itself."""
    return [struct.pack("<d", v) if isinstance(v, float) else v for v in values]


def outcome(source) -> tuple:
    try:
        position, velocity = odometry_to_state(source)
    except ValueError as error:
        return ("ValueError", str(error))
    return ("state", bits(position.tolist() + velocity.tolist()))


@settings(max_examples=300, deadline=None)
@given(frame_ids, frame_ids, st.lists(numbers, min_size=10, max_size=10), st.integers(-2**31, 2**31 - 1),
       st.integers(0, 2**32 - 1))
def test_com_state_bytes_read_as_the_message_to_the_bit(frame: str, child: str, values: list[float], sec: int,
                                                        nanosec: int) -> None:
    msg = odometry(frame, child, values, sec, nanosec)
    with pytest.MonkeyPatch.context() as patch:  # plain CDR is read from the bytes, never handed to rclpy
        patch.setattr(messages, "deserialize_message", lambda *_: pytest.fail("deserialized by rclpy"))
        from_bytes = odometry_values(serialize_message(msg))
    from_msg = odometry_values(msg)
    assert (from_bytes.stamp.sec, from_bytes.stamp.nanosec) == (sec, nanosec)
    assert (from_bytes.frame_id, from_bytes.child_frame_id) == (frame, child)
    assert bits([*from_bytes.position, *from_bytes.orientation, *from_bytes.linear]) == bits(
        [*from_msg.position, *from_msg.orientation, *from_msg.linear]) == bits(values)
    assert outcome(from_bytes) == outcome(from_msg) == outcome(msg)


def test_com_state_bytes_that_are_not_plain_cdr_go_to_rclpy() -> None:
    msg = odometry_msg(np.array([0.1, -0.2]), np.array([0.3, 0.0]), 0.8, "odom", "com", seconds_to_stamp(12.5))
    data = serialize_message(msg)
    with pytest.raises(Exception):  # truncated: rclpy cannot read it either
        odometry_values(data[:200])
    values = odometry_values(bytearray(data))  # a buffer, not bytes
    assert values.position == (0.1, -0.2, 0.8) and values.linear == (0.3, 0.0, 0.0)


# ------------------------------------------------------------ the nodes
@pytest.fixture
def context():
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=77)
    yield ctx
    rclpy.shutdown(context=ctx)


@pytest.mark.ros
def test_the_mpc_node_commands_the_same_from_com_state_bytes_as_from_messages(context) -> None:
    """Two nodes on one hand-set clock walking a plan: one gets each state as bytes (what its raw subscription
    delivers), the other as a message; their commands are equal to the bit, tick by tick, through a QP push."""
    from rclpy.parameter import Parameter
    from rclpy.time import Time

    from lipm_mpc_ros.footsteps import walking_plan
    from lipm_mpc_ros.model import LipmModel
    from lipm_mpc_ros.ros.fake_robot_node import LipmRobot
    from lipm_mpc_ros.ros.messages import plan_to_path, point_msg
    from lipm_mpc_ros.ros.mpc_node import MpcNode

    overrides = [Parameter("use_sim_time", value=True), Parameter("solver_time_budget", value=1.0),
                 Parameter("control_period", value=P)]
    nodes = [MpcNode(context=context, parameter_overrides=overrides) for _ in range(2)]
    subscriptions = [{s.topic_name: s for s in node.subscriptions} for node in nodes]
    assert all(s["/com_state"].raw for s in subscriptions)
    jerks: list[list[tuple]] = [[], []]
    for node, sent in zip(nodes, jerks):
        node._jerk_pub.publish = lambda msg, sent=sent: sent.append(
            (msg.header.stamp.sec, msg.header.stamp.nanosec, *bits([msg.vector.x, msg.vector.y])))
    robot, model, t0 = LipmRobot(np.zeros(2)), LipmModel(), 100.0

    def set_time(t: float) -> None:
        for node in nodes:
            clock = node.get_clock()
            clock.set_ros_time_override(Time(nanoseconds=round(t * 1e9), clock_type=clock.clock_type))

    set_time(t0)
    plan = plan_to_path(walking_plan(steps=4).shifted(t0 + 0.3), "odom", ("left", "right"))
    for s in subscriptions:
        s["/footstep_plan"].callback(serialize_message(plan))
    robot.advance(t0)
    for k in range(1, 1200):
        t = t0 + k * P
        robot.advance(t)
        if k == 700:
            robot.push(t, np.array([0.0, 0.25]))  # the QP takes over for a while
        stamp = seconds_to_stamp(t)
        state = odometry_msg(robot.state[0], robot.state[1], 0.8, "odom", "com", stamp)
        zmp = point_msg(model.zmp(robot.state), "odom", stamp)
        set_time(t + 0.0003)
        for s, payload in zip(subscriptions, (serialize_message(state), state)):
            s["/com_state"].callback(payload)
            s["/zmp_measured"].callback(zmp)
        assert len(jerks[0]) == len(jerks[1]) == k, f"no tick at {k}"
        x, y = struct.unpack("<d", jerks[0][-1][2])[0], struct.unpack("<d", jerks[0][-1][3])[0]
        robot.command(t + 0.0003, np.array([x, y]))
    assert jerks[0] == jerks[1]
    assert len({j[2:] for j in jerks[0]}) > 1000  # a walk: the commands change tick by tick
    for node in nodes:
        node.destroy_node()


@pytest.mark.ros
def test_the_fake_robot_publishes_its_measurements_first(context, monkeypatch) -> None:
    """In each state tick: ``com_state``, ``zmp_measured`` (what the mpc node's tick waits for), then ``true_zmp``,
    ``true_support_polygon`` and, once the feet are known, ``true_feet``."""
    from rclpy.publisher import Publisher

    from lipm_mpc_ros.ros.fake_robot_node import FakeRobotNode

    order: list[str] = []
    monkeypatch.setattr(Publisher, "publish", lambda publisher, msg: order.append(publisher.topic_name))
    node = FakeRobotNode(context=context)
    try:
        for _ in range(3):
            order.clear()
            node.on_state_tick()
            assert order == ["/com_state", "/zmp_measured", "/true_zmp", "/true_support_polygon"], order
    finally:
        node.destroy_node()
