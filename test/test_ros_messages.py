"""Conversions of lipm_mpc_ros.ros.messages, without a ROS graph (no rclpy.init).

Each conversion from a message either returns checked values or raises
ValueError/PlanError naming the field; hypothesis throws NaN, ±Inf, 1e300,
empty and huge paths, zero and unnormalized quaternions and any stamp at them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseStamped, Quaternion
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry, Path
from rclpy.serialization import serialize_message
from std_msgs.msg import Header

from lipm_mpc_ros.ros import messages as ros_messages
from lipm_mpc_ros.exceptions import PlanError, SettingsError
from lipm_mpc_ros.footsteps import FootstepPlan, walking_plan
from lipm_mpc_ros.ros.messages import (
    ERROR,
    OK,
    WARN,
    FrameSettings,
    diagnostic_status,
    diagnostic_values,
    measurement_time,
    odometry_msg,
    odometry_to_state,
    path_msg,
    path_to_plan,
    plan_to_path,
    point_msg,
    point_to_array,
    polygon_msg,
    quaternion_from_yaw,
    seconds_to_stamp,
    serialized_path_length,
    serialized_path_to_plan,
    stamp_to_seconds,
    yaw_from_quaternion,
)
from lipm_mpc_ros.support_polygon import sole

T0 = 1.7e9  # s, a wall-clock-like ROS time
NASTY = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e-300, 0.0, -0.0, 1e6, 1e6 + 1.0]
nasty_floats = st.one_of(st.sampled_from(NASTY), st.floats(allow_nan=True, allow_infinity=True),
                         st.floats(-3.0, 3.0))
stamps = st.builds(Time, sec=st.integers(-(2**31), 2**31 - 1), nanosec=st.integers(0, 2**32 - 1))
foot_ids = st.sampled_from(["left", "right", "", "odom", "left_foot"])


def path_of(plan: FootstepPlan, t0: float = T0) -> Path:
    return plan_to_path(plan, "odom", ("left", "right"), t0)


def convert(path: Path, max_steps: int = 1000) -> FootstepPlan | None:
    return path_to_plan(path, "odom", "left", "right", max_steps)


# ------------------------------------------------------------------ plans
def test_plan_round_trip() -> None:
    plan = walking_plan(steps=6, turn_per_step=0.3, lateral_step=0.05)
    back = convert(path_of(plan))
    assert len(back) == len(plan)
    for a, b in zip(plan.steps, back.steps, strict=True):
        assert a.foot == b.foot
        assert (a.x, a.y) == pytest.approx((b.x, b.y), abs=1e-12)
        assert math.remainder(a.yaw - b.yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        assert b.t == pytest.approx(T0 + a.t, abs=1e-6)


def test_foot_ids_as_mapping_or_pair() -> None:
    plan = walking_plan(steps=2)
    by_pair = plan_to_path(plan, "map", ("L", "R"), T0)
    by_mapping = plan_to_path(plan, "map", {"left": "L", "right": "R"}, T0)
    assert [p.header.frame_id for p in by_pair.poses] == [p.header.frame_id for p in by_mapping.poses]
    assert path_to_plan(by_pair, "map", "L", "R", 100) == path_to_plan(by_mapping, "map", "L", "R", 100)


@pytest.mark.parametrize("frame", ["", "odom", "map"])
def test_empty_path_cancels_whatever_its_frame(frame: str) -> None:
    assert path_to_plan(Path(header=Header(frame_id=frame)), "odom", "left", "right", 10) is None


def test_path_in_another_frame_is_rejected() -> None:
    path = path_of(walking_plan(steps=2))
    path.header.frame_id = "map"
    with pytest.raises(PlanError, match="header.frame_id"):
        convert(path)


def test_unknown_foot_id_is_rejected() -> None:
    path = path_of(walking_plan(steps=2))
    path.poses[3].header.frame_id = "hand"
    with pytest.raises(PlanError, match=r"poses\[3\].header.frame_id"):
        convert(path)


def test_huge_path_is_rejected_before_any_pose_is_read(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_conversion(*_):
        raise AssertionError("a pose was converted")

    monkeypatch.setattr(ros_messages, "_footstep", no_conversion)
    path = Path(header=Header(frame_id="odom"))
    path.poses = [PoseStamped()] * 100_000
    with pytest.raises(PlanError, match="100000 poses exceed max_plan_steps = 1000"):
        convert(path, max_steps=1000)


@settings(deadline=None, max_examples=50)
@given(frame=st.text(max_size=20), foot=st.text(max_size=9), length=st.integers(0, 40))
def test_serialized_path_length_is_read_without_deserializing(frame: str, foot: str, length: int) -> None:
    path = Path(header=Header(frame_id=frame, stamp=seconds_to_stamp(T0)))
    path.poses = [PoseStamped(header=Header(frame_id=foot))] * length
    data = serialize_message(path)
    assert serialized_path_length(data) == length
    assert serialized_path_length(data[:14]) is None  # truncated
    assert serialized_path_length(b"\x00\x07" + data[2:]) is None  # another encapsulation


def test_huge_serialized_path_is_rejected_before_deserializing(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_deserialization(*_):
        raise AssertionError("the path was deserialized")

    path = Path(header=Header(frame_id="odom"))
    path.poses = [PoseStamped()] * 100_000
    data = serialize_message(path)
    monkeypatch.setattr(ros_messages, "deserialize_message", no_deserialization)
    with pytest.raises(PlanError, match="100000 poses exceed max_plan_steps = 1000"):
        serialized_path_to_plan(data, "odom", "left", "right", 1000)


def test_serialized_plan_round_trip() -> None:
    plan = walking_plan(steps=3)
    data = serialize_message(path_of(plan))
    assert serialized_path_to_plan(data, "odom", "left", "right", 10) == convert(path_of(plan))
    assert serialized_path_to_plan(serialize_message(Path()), "odom", "left", "right", 10) is None


def test_zero_quaternion_is_rejected_and_unnormalized_ones_are_normalized() -> None:
    path = path_of(walking_plan(steps=2, turn_per_step=0.4))
    q = path.poses[2].pose.orientation
    yaw = yaw_from_quaternion(q)
    q.x, q.y, q.z, q.w = 7.0 * q.x, 7.0 * q.y, 7.0 * q.z, 7.0 * q.w
    assert convert(path).steps[2].yaw == pytest.approx(yaw, abs=1e-12)
    q.x = q.y = q.z = q.w = 0.0
    with pytest.raises(PlanError, match=r"poses\[2\].pose: quaternion has a zero norm"):
        convert(path)


@pytest.mark.parametrize("value", [math.nan, math.inf, 1e300])
def test_bad_sole_position_is_rejected(value: float) -> None:
    path = path_of(walking_plan(steps=2))
    path.poses[1].pose.position.y = value
    with pytest.raises(PlanError, match=r"poses\[1\].pose: sole centre"):
        convert(path)


@pytest.mark.parametrize("offset, valid", [(0.0, False), (-0.5, False), (1e-3, True), (1e8, True)])
def test_touchdown_times_must_increase(offset: float, valid: bool) -> None:
    """The third step lands ``offset`` s after the second: equal and decreasing are rejected."""
    path = path_of(walking_plan(steps=3))
    second = stamp_to_seconds(path.poses[2].header.stamp)
    path.poses[3].header.stamp = seconds_to_stamp(second + offset)
    for later, pose in enumerate(path.poses[4:], start=1):
        pose.header.stamp = seconds_to_stamp(second + offset + later)
    if valid:
        assert len(convert(path)) == 5
    else:
        with pytest.raises(PlanError, match=r"steps\[3\].t"):
            convert(path)


def pose(x: float, y: float, q: tuple[float, float, float, float], stamp: Time, foot: str) -> PoseStamped:
    msg = PoseStamped(header=Header(frame_id=foot, stamp=stamp))
    msg.pose.position.x, msg.pose.position.y = x, y
    msg.pose.orientation = Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
    return msg


random_poses = st.builds(pose, nasty_floats, nasty_floats, st.tuples(nasty_floats, nasty_floats, nasty_floats,
                                                                      nasty_floats), stamps, foot_ids)


@st.composite
def mutated_walks(draw) -> Path:
    """A valid walk with one field of one pose replaced by something nasty."""
    path = path_of(walking_plan(steps=draw(st.integers(0, 6))), t0=draw(st.floats(0.0, 2.0e9)))
    target = draw(st.sampled_from(path.poses))
    field = draw(st.sampled_from(["x", "y", "qz", "qw", "stamp", "foot", "copy_stamp"]))
    if field in ("x", "y"):
        setattr(target.pose.position, field, draw(nasty_floats))
    elif field in ("qz", "qw"):
        setattr(target.pose.orientation, field[1], draw(nasty_floats))
    elif field == "stamp":
        target.header.stamp = draw(stamps)
    elif field == "foot":
        target.header.frame_id = draw(foot_ids)
    else:  # equal stamps
        target.header.stamp = path.poses[0].header.stamp
    return path


paths = st.one_of(
    st.builds(lambda frame, poses: Path(header=Header(frame_id=frame), poses=poses),
              st.sampled_from(["odom", "", "map"]), st.lists(random_poses, max_size=8)),
    mutated_walks(),
)


@settings(deadline=None, max_examples=400)
@given(path=paths, max_steps=st.integers(2, 10))
def test_fuzz_path_to_plan_returns_a_valid_plan_or_raises_plan_error(path: Path, max_steps: int) -> None:
    try:
        plan = path_to_plan(path, "odom", "left", "right", max_steps)
    except PlanError as error:
        assert error.field and error.reason
        return
    if not path.poses:
        assert plan is None
        return
    assert isinstance(plan, FootstepPlan) and len(plan) == len(path.poses) <= max_steps
    for step in plan.steps:
        assert all(math.isfinite(v) for v in (step.x, step.y, step.yaw, step.t))
        assert max(abs(step.x), abs(step.y)) <= ros_messages.MAX_MAGNITUDE


# ------------------------------------------------------------- CoM state
def odometry(values: list[float], stamp: Time | None = None) -> Odometry:
    msg = Odometry()
    p, v = msg.pose.pose.position, msg.twist.twist.linear
    p.x, p.y, p.z, v.x, v.y, v.z = values
    if stamp is not None:
        msg.header.stamp = stamp
    return msg


def test_odometry_to_state_reads_position_and_linear_velocity() -> None:
    com, velocity = odometry_to_state(odometry([0.1, -0.2, 0.8, 0.3, 0.4, 0.0]))
    assert com.tolist() == [0.1, -0.2] and velocity.tolist() == [0.3, 0.4]


@settings(deadline=None, max_examples=300)
@given(values=st.lists(nasty_floats, min_size=6, max_size=6))
def test_fuzz_odometry_to_state_returns_finite_values_or_raises_value_error(values: list[float]) -> None:
    try:
        com, velocity = odometry_to_state(odometry(values))
    except ValueError as error:
        assert "CoM" in str(error)
        return
    assert all(math.isfinite(v) and abs(v) <= ros_messages.MAX_MAGNITUDE for v in values)
    assert com.shape == velocity.shape == (2,)


def test_point_to_array_rejects_nan() -> None:
    msg = PointStamped()
    msg.point.x = math.nan
    with pytest.raises(ValueError, match="ZMP must be finite"):
        point_to_array(msg, "ZMP")


# ------------------------------------------------------------------- time
@given(seconds=st.floats(-2.0e9, 2.0e9))
def test_stamp_round_trip(seconds: float) -> None:
    stamp = seconds_to_stamp(seconds)
    assert 0 <= stamp.nanosec < 1_000_000_000
    assert stamp_to_seconds(stamp) == pytest.approx(seconds, abs=1e-6)


def test_stamp_carries_rounded_nanoseconds() -> None:
    stamp = seconds_to_stamp(1.9999999999)
    assert (stamp.sec, stamp.nanosec) == (2, 0)


@pytest.mark.parametrize("seconds", [math.nan, math.inf, 2.0**31, -(2.0**31) - 1.0])
def test_unrepresentable_stamp_raises_value_error(seconds: float) -> None:
    with pytest.raises(ValueError):
        seconds_to_stamp(seconds)


def test_measurement_time() -> None:
    assert measurement_time(Time(), now=5.0, max_future=0.1) == 5.0  # zero stamp: receipt time
    assert measurement_time(seconds_to_stamp(4.5), now=5.0, max_future=0.1) == pytest.approx(4.5)
    with pytest.raises(ValueError, match="in the future"):
        measurement_time(seconds_to_stamp(6.0), now=5.0, max_future=0.1)


@given(yaw=st.floats(-math.pi + 1e-9, math.pi))
def test_yaw_quaternion_round_trip(yaw: float) -> None:
    assert yaw_from_quaternion(quaternion_from_yaw(yaw)) == pytest.approx(yaw, abs=1e-9)


def test_quaternion_with_huge_components_is_normalized_without_overflow() -> None:
    q = quaternion_from_yaw(0.5)
    assert yaw_from_quaternion(Quaternion(x=0.0, y=0.0, z=q.z * 1e300, w=q.w * 1e300)) == pytest.approx(0.5)


# ------------------------------------------------------- outgoing messages
def test_builders_fill_the_message_given_in_place() -> None:
    stamp = seconds_to_stamp(T0)
    out = Path()
    first = path_msg(np.array([1.0, 2.0, 3.0]), np.arange(6.0).reshape(3, 2), "odom", 0.8, out=out)
    assert first is out and len(out.poses) == 3 and out.poses[2].pose.position.y == 5.0
    assert out.poses[0].pose.position.z == 0.8 and stamp_to_seconds(out.header.stamp) == 1.0
    path_msg(np.array([4.0]), np.zeros((1, 2)), "map", out=out)
    assert len(out.poses) == 1 and out.poses[0].header.frame_id == "map"
    odom = odometry_msg(np.array([1.0, 2.0]), np.array([3.0, 4.0]), 0.8, "odom", "com", stamp)
    assert odom.child_frame_id == "com" and odom.twist.twist.linear.y == 4.0
    assert point_msg(np.array([0.5, 0.25]), "odom", stamp).point.y == 0.25
    polygon = polygon_msg(sole(0.0, 0.0, 0.0, 0.2, 0.1), "odom", stamp)
    assert len(polygon.polygon.points) == 4
    assert polygon_msg(None, "odom", stamp, out=polygon).polygon.points == []


def test_diagnostic_values_are_formatted() -> None:
    status = diagnostic_status("x", "node", WARN, "why", {"flag": True, "ratio": 1 / 3, "count": 3, "nan": math.nan})
    assert status.level == WARN != OK != ERROR
    assert diagnostic_values(status) == {"flag": "true", "ratio": "0.333333", "count": "3", "nan": "nan"}


def test_frame_settings_reject_empty_and_equal_ids() -> None:
    assert FrameSettings().foot_ids == {"left": "left", "right": "right"}
    with pytest.raises(SettingsError, match="world_frame"):
        FrameSettings(world_frame="")
    with pytest.raises(SettingsError, match="right_foot_id"):
        FrameSettings(left_foot_id="foot", right_foot_id="foot")
