"""Conversions of lipm_mpc_ros.ros.messages, without a ROS graph (no rclpy.init).

Each conversion from a message either returns checked values or raises
ValueError/PlanError naming the field; hypothesis throws NaN, ±Inf, 1e300,
empty and huge paths, zero and unnormalized quaternions and any stamp at them.
"""

from __future__ import annotations

import math
import struct
import time
from unittest import mock

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseStamped, Quaternion
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry, Path
from rclpy.serialization import deserialize_message, serialize_message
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


# ------------------------------------ serialized plans read from their bytes (issue 19, item 5)
def outcome(read, *args) -> tuple:
    """What a conversion gives: the plan's footsteps exactly (repr: -0.0 is not 0.0), None, or the error."""
    try:
        plan = read(*args)
    except PlanError as error:
        return "PlanError", error.field, str(error)
    except AssertionError:
        raise  # the test's own (from_bytes_only)
    except Exception as error:  # noqa: BLE001 (rclpy's own errors on bytes it cannot read)
        return type(error).__name__, str(error)
    return "plan", None if plan is None else repr(plan.steps)


def deserialized(data: bytes, *args) -> FootstepPlan | None:
    """The reference: rclpy's deserialization, then path_to_plan."""
    return path_to_plan(deserialize_message(data, Path), *args)


def from_bytes_only(data: bytes, *args) -> FootstepPlan | None:
    """serialized_path_to_plan without rclpy's deserialization: the footsteps must be read from the bytes."""
    with mock.patch.object(ros_messages, "deserialize_message", side_effect=AssertionError("deserialized")):
        return serialized_path_to_plan(data, *args)


def through_rclpy(data: bytes, *args) -> FootstepPlan | None:
    """serialized_path_to_plan as before item 5: the length check, then rclpy's deserialization (the fallback)."""
    with mock.patch.object(ros_messages, "_read_serialized_path", return_value=None):
        return serialized_path_to_plan(data, *args)


#: Frame ids of 0 to 9 UTF-8 bytes and more: every padding before the doubles (8-aligned) and the next header.
frame_ids = st.text(st.characters(exclude_categories=("Cs",), exclude_characters="\x00"), max_size=9)
tilted = st.builds(lambda r, p, y: quaternion_from_rpy(r, p, y), st.floats(-3.2, 3.2), st.floats(-3.2, 3.2),
                   st.floats(-3.2, 3.2))  # non-planar orientations: roll and pitch
quaternions = st.one_of(tilted, st.builds(Quaternion, x=nasty_floats, y=nasty_floats, z=nasty_floats, w=nasty_floats))


@st.composite
def named_walks(draw) -> tuple[Path, str, str, str]:
    """(path, world frame, left id, right id): a walk with frame ids of any length, then some poses spoiled
    (a position, an orientation, a foot id, a stamp), or none."""
    world, left = draw(frame_ids), draw(frame_ids)
    right = draw(frame_ids.filter(lambda name: name != left))
    header_frame = draw(st.sampled_from([world, world, "", "map", world + "x"]))
    plan = walking_plan(steps=draw(st.integers(0, 6)), turn_per_step=draw(st.floats(-0.5, 0.5)))
    path = plan_to_path(plan, header_frame, (left, right), draw(st.floats(0.0, 2.0e9)))
    for _ in range(draw(st.integers(0, 3))):
        target = draw(st.sampled_from(path.poses))
        field = draw(st.sampled_from(["x", "y", "orientation", "foot", "stamp", "copy_stamp"]))
        if field in ("x", "y"):
            setattr(target.pose.position, field, draw(nasty_floats))
        elif field == "orientation":
            target.pose.orientation = draw(quaternions)
        elif field == "foot":
            target.header.frame_id = draw(st.one_of(st.sampled_from([left, right]), frame_ids))
        elif field == "stamp":
            target.header.stamp = draw(stamps)
        else:
            target.header.stamp = path.poses[0].header.stamp
    return path, world, left, right


@settings(deadline=None, max_examples=300)
@given(case=named_walks(), max_steps=st.integers(2, 10))
def test_serialized_path_gives_what_path_to_plan_gives(case: tuple[Path, str, str, str], max_steps: int) -> None:
    """Read from the bytes (rclpy's deserialization unavailable): exactly the plan, or the same PlanError, as
    path_to_plan of the deserialized message, for every alignment of the frame ids, bad ids, NaNs, tilted
    orientations, equal stamps, empty paths."""
    path, *ids = case
    data = serialize_message(path)
    assert outcome(from_bytes_only, data, *ids, max_steps) == outcome(deserialized, data, *ids, max_steps)


@settings(deadline=None, max_examples=200)
@given(path=paths, max_steps=st.integers(2, 10))
def test_serialized_random_path_gives_what_path_to_plan_gives(path: Path, max_steps: int) -> None:
    """The same on the paths of the path_to_plan fuzz test (random poses of nasty values, mutated walks)."""
    data = serialize_message(path)
    args = ("odom", "left", "right", max_steps)
    assert outcome(from_bytes_only, data, *args) == outcome(deserialized, data, *args)


@settings(deadline=None, max_examples=300)
@given(case=named_walks(), edit=st.sampled_from(["truncate", "byte", "bytes", "big_endian_flag"]),
       data_=st.data())
def test_spoiled_bytes_are_read_as_rclpy_reads_them(case: tuple[Path, str, str, str], edit: str, data_) -> None:
    """Truncated or overwritten bytes, another encapsulation: the same plan or error as the deserialization
    (read from the bytes where they are plain CDR as rclpy would read it, deserialized by rclpy otherwise)."""
    path, *ids = case
    data = bytearray(serialize_message(path))
    if edit == "truncate":
        data = data[:data_.draw(st.integers(0, len(data) - 1))]
    elif edit == "big_endian_flag":
        data[1] = 0
    else:
        for _ in range(1 if edit == "byte" else 4):
            data[data_.draw(st.integers(0, len(data) - 1))] = data_.draw(st.integers(0, 255))
    data = bytes(data)
    assert outcome(serialized_path_to_plan, data, *ids, 10) == outcome(through_rclpy, data, *ids, 10)


def big_endian(path: Path) -> bytes:
    """The CDR_BE bytes of a Path (what Fast DDS sends from a big-endian host)."""
    out = bytearray(b"\x00\x00\x00\x00")

    def align(size: int) -> None:
        out.extend(bytes(-(len(out) - 4) % size))

    def header(h: Header) -> None:
        align(4)
        raw = h.frame_id.encode() + b"\x00"
        out.extend(struct.pack(">iII", h.stamp.sec, h.stamp.nanosec, len(raw)) + raw)

    header(path.header)
    align(4)
    out.extend(struct.pack(">I", len(path.poses)))
    for stamped in path.poses:
        header(stamped.header)
        align(8)
        p, q = stamped.pose.position, stamped.pose.orientation
        out.extend(struct.pack(">7d", p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    return bytes(out)


def test_bytes_other_than_little_endian_cdr_are_deserialized_by_rclpy() -> None:
    """Big endian, truncated, a foot id that is not UTF-8: rclpy deserializes them (it decides what they say);
    plain little-endian CDR is never deserialized."""
    path = plan_to_path(walking_plan(steps=3, turn_per_step=0.2), "odom", ("l", "right_foot"), T0)
    args = ("odom", "l", "right_foot", 10)
    expected = path_to_plan(path, *args)
    real, calls = deserialize_message, []

    def spy(data: bytes, kind: type) -> Path:
        calls.append(data)
        return real(data, kind)

    little = serialize_message(path)
    with mock.patch.object(ros_messages, "deserialize_message", side_effect=spy):
        assert serialized_path_to_plan(little, *args) == expected
        assert calls == []
        assert deserialize_message(big_endian(path), Path) == path  # the test's own writer is right
        calls.clear()
        assert serialized_path_to_plan(big_endian(path), *args) == expected
        assert len(calls) == 1
        with pytest.raises(Exception, match="failed to deserialize"):  # rclpy's RMWError
            serialized_path_to_plan(little[:-3], *args)
        assert len(calls) == 2
        not_utf8 = little.replace(b"right_foot\x00", b"right_foo\xff\x00")
        with pytest.raises(PlanError, match=r"poses\[0\].header.frame_id: 'right_foo\ufffd' is not a foot id"):
            serialized_path_to_plan(not_utf8, *args)  # rclpy replaces what is not UTF-8
        assert len(calls) == 3


def test_long_serialized_plan_is_read_from_its_bytes_fast() -> None:
    """Issue 19 item 5: a 1000-pose plan, read from its bytes vs deserialized by rclpy then converted; the
    wall-clock figures are printed (not asserted), the plans are asserted equal."""
    plan = walking_plan(steps=998, turn_per_step=0.01)
    data = serialize_message(plan_to_path(plan, "odom", ("left", "right"), T0))
    args = ("odom", "left", "right", 1000)

    def best_of(function, *inputs) -> float:
        times = []
        for _ in range(5):
            start = time.perf_counter()
            function(*inputs)
            times.append(time.perf_counter() - start)
        return min(times)

    assert repr(from_bytes_only(data, *args).steps) == repr(deserialized(data, *args).steps)
    fast, slow = best_of(serialized_path_to_plan, data, *args), best_of(deserialized, data, *args)
    construction = best_of(FootstepPlan, plan.steps)
    print(f"1000 poses: from the bytes {fast * 1e3:.2f} ms, deserialize_message + path_to_plan "
          f"{slow * 1e3:.2f} ms: {slow / fast:.1f} times faster; "
          f"FootstepPlan of 1000 steps {construction * 1e3:.2f} ms")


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


def in_child_frame(child: str, orientation: Quaternion, velocity: list[float], frame: str = "odom") -> Odometry:
    """A state at (0.1, -0.2, 0.8) whose twist is ``velocity`` in ``child``, oriented ``orientation`` in ``frame``."""
    msg = odometry([0.1, -0.2, 0.8, *velocity])
    msg.header.frame_id, msg.child_frame_id = frame, child
    msg.pose.pose.orientation = orientation
    return msg


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> Quaternion:
    cr, sr, cp, sp, cy, sy = (f(a / 2.0) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    return Quaternion(x=sr * cp * cy - cr * sp * sy, y=cr * sp * cy + sr * cp * sy,
                      z=cr * cp * sy - sr * sp * cy, w=cr * cp * cy + sr * sp * sy)


def test_a_twist_in_a_body_frame_is_rotated_into_the_world_frame() -> None:
    """nav_msgs/Odometry: the twist is in child_frame_id. base_link heading +90°, moving forward at 0.3 m/s
    (its x): in the world, +y at 0.3 m/s (issue 19, item 8: it was read as +x)."""
    com, velocity = odometry_to_state(in_child_frame("base_link", quaternion_from_yaw(math.pi / 2), [0.3, 0.0, 0.0]))
    assert com.tolist() == [0.1, -0.2]
    np.testing.assert_allclose(velocity, [0.0, 0.3], atol=1e-15)
    # Any rotation (roll, pitch too), unnormalized: the world-frame x, y of R v.
    roll, pitch, yaw, v = 0.2, -0.3, 2.5, np.array([0.3, -0.1, 0.05])
    q = quaternion_from_rpy(roll, pitch, yaw)
    scaled = Quaternion(x=3.0 * q.x, y=3.0 * q.y, z=3.0 * q.z, w=3.0 * q.w)
    rotation = (np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
                @ np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
                @ np.array([[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]]))
    _, velocity = odometry_to_state(in_child_frame("base_link", scaled, v.tolist()))
    np.testing.assert_allclose(velocity, (rotation @ v)[:2], atol=1e-15)


@pytest.mark.parametrize("child, frame", [("", "odom"), ("odom", "odom"), ("map", "map"), ("com", "odom")])
def test_a_twist_in_the_world_frame_or_the_com_frame_is_read_as_it_is(child: str, frame: str) -> None:
    """child_frame_id empty or the header's frame: the twist is in the world frame (the orientation, e.g. the
    robot's heading, does not turn it); the fake robot's ``com`` has the identity orientation: the same."""
    orientation = Quaternion() if child == "com" else quaternion_from_yaw(1.0)
    _, velocity = odometry_to_state(in_child_frame(child, orientation, [0.3, 0.4, 0.0], frame))
    assert velocity.tolist() == [0.3, 0.4]


@pytest.mark.parametrize("orientation", [Quaternion(x=0.0, y=0.0, z=0.0, w=0.0), Quaternion(x=math.nan)])
def test_a_body_frame_twist_without_an_orientation_is_rejected(orientation: Quaternion) -> None:
    with pytest.raises(ValueError, match="child_frame_id 'base_link'"):
        odometry_to_state(in_child_frame("base_link", orientation, [0.3, 0.0, 0.0]))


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
