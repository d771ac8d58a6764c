"""walking_trajectory messages (lipm_mpc_ros.ros.trajectory_messages), without a ROS graph (no rclpy.init).

The message object and the numpy-built bytes the node publishes must be the
same message; the values in it are exactly the CoM arrays and the feet
samples given.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import MultiDOFJointTrajectory

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import load_plan, walking_plan
from lipm_mpc_ros.ros.messages import stamp_to_seconds, yaw_from_quaternion
from lipm_mpc_ros.ros.trajectory_messages import (
    COM_JOINT,
    WalkingTrajectoryEncoder,
    read_walking_trajectory,
    walking_trajectory_msg,
)
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.swing_foot import FeetTrajectory

T0 = 1.7e9  # s, a wall-clock-like ROS time
SETTINGS = ControllerSettings()
FRAMES = st.text(st.characters(min_codepoint=97, max_codepoint=122), min_size=1, max_size=9)


def tracker_at(t: float, plan_t0: float = T0) -> FeetTrajectory:
    """The feet of the turning straight walk starting at ``plan_t0``, followed at ``t``."""
    feet = FeetTrajectory.from_settings(SETTINGS)
    feet.update(t, walking_plan(turn_per_step=0.3).shifted(plan_t0))
    return feet


def tick_inputs(t: float, plan_t0: float = T0, points: int = 17, seed: int = 0):
    """Times (next tick, then horizon samples), random CoM states, feet samples of the straight walk."""
    times = t + np.concatenate([[SETTINGS.control_period], SETTINGS.sampling_period * np.arange(1, points)])[:points]
    com = np.random.default_rng(seed).normal(size=(points, 3, 2))
    return times, com, tracker_at(t, plan_t0).sample(times)


def same_trajectory(a: MultiDOFJointTrajectory, b: MultiDOFJointTrajectory) -> None:
    """The same message but for rounding in the feet's values (1e-12 relative): compiled vs numpy sampling."""
    x, y = read_walking_trajectory(a), read_walking_trajectory(b)
    assert (x.stamp, x.frame, x.joint_names) == (y.stamp, y.frame, y.joint_names)
    np.testing.assert_array_equal(x.times, y.times)
    for name in ("poses", "velocities", "accelerations"):
        np.testing.assert_allclose(getattr(x, name), getattr(y, name), rtol=1e-12, atol=1e-12, err_msg=name)
    np.testing.assert_array_equal(x.poses[0], y.poses[0])  # the CoM: exactly the arrays given


def test_message_carries_the_arrays():
    t = T0 + 2.05  # the first right swing after the weight shift, the left foot's yaw turning
    times, com, feet = tick_inputs(t)
    msg = walking_trajectory_msg(t, times, com, 0.8, feet, "odom", ("left_sole", "right_sole"))
    assert stamp_to_seconds(msg.header.stamp) == pytest.approx(t, abs=1e-9)
    assert msg.header.frame_id == "odom"
    assert list(msg.joint_names) == [COM_JOINT, "left_sole", "right_sole"]
    assert len(msg.points) == len(times)
    for k, point in enumerate(msg.points):
        offset = point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
        assert offset == pytest.approx(times[k] - t, abs=1e-9)
        c = point.transforms[0]
        assert [c.translation.x, c.translation.y, c.translation.z] == [*com[k, 0], 0.8]
        assert [c.rotation.x, c.rotation.y, c.rotation.z, c.rotation.w] == [0.0, 0.0, 0.0, 1.0]
        assert [point.velocities[0].linear.x, point.velocities[0].linear.y] == com[k, 1].tolist()
        assert [point.accelerations[0].linear.x, point.accelerations[0].linear.y] == com[k, 2].tolist()
        assert point.velocities[0].linear.z == point.accelerations[0].linear.z == 0.0
        for joint, foot in ((1, feet.left), (2, feet.right)):
            transform = point.transforms[joint]
            tr = transform.translation
            assert [tr.x, tr.y, tr.z] == foot.position[k].tolist()
            assert math.remainder(yaw_from_quaternion(transform.rotation) - foot.yaw[k], 2 * math.pi) \
                == pytest.approx(0.0, abs=1e-12)
            v, a = point.velocities[joint], point.accelerations[joint]
            assert [v.linear.x, v.linear.y, v.linear.z, v.angular.z] == [*foot.velocity[k], foot.yaw_rate[k]]
            assert [a.linear.x, a.linear.y, a.linear.z, a.angular.z] == [*foot.acceleration[k],
                                                                        foot.yaw_acceleration[k]]
            assert v.angular.x == v.angular.y == a.angular.x == a.angular.y == 0.0
    assert max(abs(p.velocities[2].angular.z) for p in msg.points) > 0.1  # a turning swing in the horizon
    assert max(p.transforms[2].translation.z for p in msg.points) > 0.01  # and off the ground


def test_read_is_the_inverse():
    t = T0 + 3.3
    times, com, feet = tick_inputs(t)
    msg = walking_trajectory_msg(t, times, com, 0.8, feet, "world", ("l", "r"))
    back = read_walking_trajectory(msg)
    assert back.joint_names == (COM_JOINT, "l", "r") and back.frame == "world"
    np.testing.assert_allclose(back.times, times, atol=2e-9)
    np.testing.assert_array_equal(back.poses[0, :, :2], com[:, 0])
    np.testing.assert_array_equal(back.velocities[0, :, :2], com[:, 1])
    np.testing.assert_array_equal(back.accelerations[0, :, :2], com[:, 2])
    for joint, foot in ((1, feet.left), (2, feet.right)):
        np.testing.assert_array_equal(back.poses[joint, :, :3], foot.position)
        np.testing.assert_allclose(np.remainder(back.poses[joint, :, 3] - foot.yaw + np.pi, 2 * np.pi) - np.pi,
                                   0.0, atol=1e-12)
        np.testing.assert_array_equal(back.velocities[joint, :, 3], foot.yaw_rate)
        np.testing.assert_array_equal(back.accelerations[joint, :, :3], foot.acceleration)


def test_out_message_is_reused_and_resized():
    t = T0 + 1.95
    times, com, feet = tick_inputs(t)
    out = walking_trajectory_msg(t, times, com, 0.8, feet, "odom", ("left", "right"))
    first_point = out.points[0]
    times2, com2, feet2 = tick_inputs(t + 0.01, seed=1)
    again = walking_trajectory_msg(t + 0.01, times2, com2, 0.8, feet2, "odom", ("left", "right"), out=out)
    assert again is out and out.points[0] is first_point
    assert out == walking_trajectory_msg(t + 0.01, times2, com2, 0.8, feet2, "odom", ("left", "right"))
    times3, com3, feet3 = tick_inputs(t, points=5)
    walking_trajectory_msg(t, times3, com3, 0.8, feet3, "odom", ("left", "right"), out=out)
    assert len(out.points) == 5
    assert out == walking_trajectory_msg(t, times3, com3, 0.8, feet3, "odom", ("left", "right"))


@settings(max_examples=40, deadline=None)
@given(
    since_start=st.floats(0.0, 12.0),
    stamp_base=st.sampled_from([0.0, 12.5, T0, 2.0**31 - 100.0]),
    points=st.integers(1, 40),
    frame=FRAMES, left=FRAMES, right=FRAMES,
    seed=st.integers(0, 2**16),
)
def test_encoded_bytes_are_the_message(since_start, stamp_base, points, frame, left, right, seed):
    """The bytes the node publishes deserialize to the message object (any lengths of ids: CDR alignment)."""
    t = stamp_base + since_start
    times, com, feet = tick_inputs(t, plan_t0=stamp_base, points=points, seed=seed)
    msg = walking_trajectory_msg(t, times, com, 0.8, feet, frame, (left, right))
    encoder = WalkingTrajectoryEncoder(frame, (left, right))
    data = encoder.encode(t, times, com, 0.8, feet)
    assert deserialize_message(data, MultiDOFJointTrajectory) == msg
    assert len(data) == len(serialize_message(msg))
    # The node's path: the feet sampled straight into the message by the compiled kernel.
    fast = encoder.encode(t, times, com, 0.8, tracker_at(t, plan_t0=stamp_base))
    assert len(fast) == len(data)
    same_trajectory(deserialize_message(fast, MultiDOFJointTrajectory), msg)
    # The layout is kept between ticks and rebuilt when the number of points changes.
    times2, com2, feet2 = tick_inputs(t, plan_t0=stamp_base, points=max(points - 1, 1), seed=seed + 1)
    again = encoder.encode(t, times2, com2, 0.8, feet2)
    assert deserialize_message(again, MultiDOFJointTrajectory) == walking_trajectory_msg(
        t, times2, com2, 0.8, feet2, frame, (left, right))


def test_one_encoder_over_ticks_is_the_message_every_tick():
    """As the node uses it: one encoder, tick after tick (same offsets, other offsets, another com_height,
    a sample a rounding error before the stamp, the feet as the raw array): each time the message."""
    encoder = WalkingTrajectoryEncoder("odom", ("left", "right"))
    base = T0 + 2.0
    cases = [(base, 0.0, 0.8), (base + 0.01, 0.0, 0.8), (base + 0.02, 0.0037, 0.8), (base + 0.03, 0.0037, 0.75),
             (base + 0.04, 0.0, 0.75), (base + 0.05, -5e-10, 0.75)]
    for k, (t, shift, height) in enumerate(cases):
        times, com, feet = tick_inputs(t, seed=k)
        times = times + shift
        if shift < 0:
            times[1:] -= shift  # only the next tick's sample is (within the tolerance) before the stamp
        feet = FeetTrajectory.from_settings(SETTINGS)
        feet.update(t, walking_plan(turn_per_step=0.3).shifted(T0))
        samples = feet.sample(times)
        expected = walking_trajectory_msg(t, times, com, height, samples, "odom", ("left", "right"))
        data = encoder.encode(t, times, com, height, samples)
        assert deserialize_message(data, MultiDOFJointTrajectory) == expected, k
        assert len(data) == len(serialize_message(expected))  # (rclpy leaves its padding bytes uninitialized)
        assert encoder.encode(t, times, com, height, feet.sample_values(times)) == data, k


def test_com_is_exactly_the_mpc_prediction():
    """As the node will build it: the next tick's predicted state, then the solution's horizon states."""
    plan = load_plan(Path(__file__).resolve().parents[1] / "config" / "plans" / "turning.yaml")
    controller = WalkingController(SETTINGS)
    controller.set_plan(plan)
    feet = FeetTrajectory.from_settings(SETTINGS)
    t = 2.3
    solution = controller.step(t, np.array([0.2, 0.05]), np.array([0.3, -0.1]), np.array([0.21, 0.0]))
    feet.update(t, controller.plan)
    next_state = np.stack([np.array([0.2, 0.05]) + 0.003, np.array([0.3, -0.1]), np.zeros(2)])
    times = np.concatenate([[t + SETTINGS.control_period], solution.times])
    com = np.concatenate([next_state[None], solution.states])
    data = WalkingTrajectoryEncoder("odom", ("left", "right")).encode(t, times, com, SETTINGS.com_height, feet)
    back = read_walking_trajectory(deserialize_message(data, MultiDOFJointTrajectory))
    np.testing.assert_array_equal(back.poses[0, 1:, :2], solution.states[:, 0])
    np.testing.assert_array_equal(back.velocities[0, 1:, :2], solution.states[:, 1])
    np.testing.assert_array_equal(back.accelerations[0, 1:, :2], solution.states[:, 2])
    assert np.all(back.poses[0, :, 2] == SETTINGS.com_height)
    np.testing.assert_allclose(back.times, times, atol=2e-9)


@pytest.mark.parametrize("case", ["shape", "feet", "before", "nan", "nan_time"])
def test_bad_inputs_are_rejected(case):
    t = T0 + 2.0
    times, com, feet = tick_inputs(t)
    if case == "shape":
        com = com[:, :2]
    elif case == "feet":
        times, com = times[:-1], com[:-1]
    elif case == "before":
        times = times - 0.05
    elif case == "nan_time":
        times = times.copy()
        times[5] = math.nan
    else:
        com = com.copy()
        com[3, 1, 0] = math.nan
    with pytest.raises(ValueError):
        walking_trajectory_msg(t, times, com, 0.8, feet, "odom", ("left", "right"))
    with pytest.raises(ValueError):
        WalkingTrajectoryEncoder("odom", ("left", "right")).encode(t, times, com, 0.8, feet)
    with pytest.raises(ValueError):  # the feet as the raw (2, n, 3, 4) array of sample_values
        WalkingTrajectoryEncoder("odom", ("left", "right")).encode(t, times, com, 0.8, feet.values)


@pytest.mark.parametrize("stamp_base", [0.0, T0, 2.0**31 - 100.0])
def test_point_times_strictly_increase_when_the_next_tick_is_the_first_sample(stamp_base):
    """control_period == sampling_period (or the preview's one-sample horizon): the next tick and the horizon's
    first sample are the same time (to float rounding); that point is sent once, the next tick's, so that the
    times strictly increase (issue 19, item 6) — both builders, every tick of one encoder."""
    period = 0.02
    encoder = WalkingTrajectoryEncoder("odom", ("left", "right"))
    for k in range(3):
        t = stamp_base + 2.0 + k * period
        times = np.concatenate([[t + period], t + period * np.arange(1, 9)])  # as the node concatenates them
        com = np.random.default_rng(k).normal(size=(len(times), 3, 2))
        feet = tracker_at(t, plan_t0=stamp_base)
        samples = feet.sample(times)
        msg = walking_trajectory_msg(t, times, com, 0.8, samples, "odom", ("left", "right"))
        for data in (encoder.encode(t, times, com, 0.8, samples), encoder.encode(t, times, com, 0.8, feet)):
            back = read_walking_trajectory(deserialize_message(data, MultiDOFJointTrajectory))
            assert len(back.times) == len(times) - 1
            assert np.all(np.diff(back.times) > 0.0), np.diff(back.times)
            np.testing.assert_array_equal(back.poses[0, 0, :2], com[0, 0])  # the next tick's point is kept
            np.testing.assert_array_equal(back.poses[0, 1:, :2], com[2:, 0])
            same_trajectory(deserialize_message(data, MultiDOFJointTrajectory), msg)
        durations = [p.time_from_start.sec * 10**9 + p.time_from_start.nanosec for p in msg.points]
        assert all(b > a for a, b in zip(durations, durations[1:])), durations


def test_times_that_go_back_are_rejected():
    t = T0 + 2.0
    times, com, feet = tick_inputs(t)
    times = times.copy()
    times[3] = times[2] - 0.01
    with pytest.raises(ValueError, match="increase"):
        walking_trajectory_msg(t, times, com, 0.8, feet, "odom", ("left", "right"))
    with pytest.raises(ValueError, match="increase"):
        WalkingTrajectoryEncoder("odom", ("left", "right")).encode(t, times, com, 0.8, feet)
