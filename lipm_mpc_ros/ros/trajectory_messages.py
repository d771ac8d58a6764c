"""``walking_trajectory``: the CoM and both feet as one ``trajectory_msgs/MultiDOFJointTrajectory``.

What a whole-body controller consumes at every tick (issue 14): ``joint_names``
= [``com``, ``left_foot_id``, ``right_foot_id``]; one point per sample time
(the next tick, then every sample of the MPC horizon), ``time_from_start``
counted from ``header.stamp`` (the tick's time), strictly increasing: a sample
within :data:`SAME_TIME` of the previous one is that point again and is sent once
(with ``control_period`` = ``sampling_period``, or the preview controller's
one-sample horizon, the next tick is the horizon's first sample: the next
tick's point is kept). Per joint and point:

* ``transforms``: the CoM at height ``com_height`` with the identity rotation;
  each foot at its reference position (z = sole height above the ground) and
  yaw (a rotation about z);
* ``velocities`` and ``accelerations`` (``Twist``): linear in m/s and m/s²; a
  foot's yaw rate (rad/s) and yaw acceleration (rad/s²) as ``angular.z``; the
  CoM's angular part and vertical components are 0.

Positions in m in ``world_frame`` (``header.frame_id``). The CoM numbers are
exactly the arrays given (the MPC's prediction); the feet's come from
:class:`~lipm_mpc_ros.swing_foot.FeetTrajectory`. Builders take an optional
``out`` message filled in place (the node reuses one per tick).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Transform, Twist
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ..swing_foot import YAW, FeetSamples, FeetTrajectory, X, Y, Z
from .messages import CdrLayout, set_stamp, stamp_to_seconds, yaw_from_quaternion

#: Name of the CoM joint (first of ``joint_names``).
COM_JOINT: str = "com"


#: Doubles per point, in message order: 3 transforms (translation x, y, z; rotation x, y, z, w),
#: 3 velocities and 3 accelerations (linear x, y, z; angular x, y, z).
POINT_DOUBLES: int = 3 * 7 + 3 * 6 + 3 * 6
_TRANSFORMS, _VELOCITIES, _ACCELERATIONS = 0, 21, 39


def _point_source() -> np.ndarray:
    """Column of each of a point's doubles in the source rows of :func:`point_values`.

    Source row: c_x, c_y, c'_x, c'_y, c''_x, c''_y (0-5); per foot f (0 left, 1 right) and derivative d,
    x, y, z, yaw at 6 + 12 f + 4 d (6-29); sin(yaw/2) left, right (30, 31); cos(yaw/2) left, right
    (32, 33); the constants 0, 1 and com_height (34, 35, 36).
    """
    zero, one, height = 34, 35, 36
    com_t, com_v, com_a = [0, 1, height, zero, zero, zero, one], [2, 3] + [zero] * 4, [4, 5] + [zero] * 4
    columns = com_t.copy()
    for f in range(2):
        p = 6 + 12 * f
        columns += [p + X, p + Y, p + Z, zero, zero, 30 + f, 32 + f]
    columns += com_v
    for f in range(2):
        v = 6 + 12 * f + 4
        columns += [v + X, v + Y, v + Z, zero, zero, v + YAW]
    columns += com_a
    for f in range(2):
        a = 6 + 12 * f + 8
        columns += [a + X, a + Y, a + Z, zero, zero, a + YAW]
    return np.array(columns)


_POINT_SOURCE = _point_source()

#: Two sample times closer than this (s) are one point of the trajectory (float rounding of ``t + offset``
#: at a wall-clock ROS time is about 2.4e-7 s; the closest distinct samples are a control period apart).
SAME_TIME: float = 1e-6


def distinct_points(offsets: np.ndarray) -> np.ndarray | None:
    """The points to send of samples at ``offsets`` (n,) s: each one later than the previous by more than
    :data:`SAME_TIME` (the first of a coinciding pair is kept); None when all are.

    Raises:
        ValueError: if the times go back (by more than :data:`SAME_TIME`).
    """
    if len(offsets) < 2:
        return None
    gaps = np.diff(offsets)
    if gaps.min() > SAME_TIME:
        return None
    if gaps.min() < -SAME_TIME:
        k = int(np.argmin(gaps)) + 1
        raise ValueError(f"sample times must increase: sample {k} is {-gaps[k - 1]:.3g} s before sample {k - 1}")
    keep = np.flatnonzero(np.concatenate([[True], gaps > SAME_TIME]))
    if np.any(np.diff(offsets[keep]) <= 0.0):
        raise ValueError("sample times must increase")
    return keep


def point_values(stamp: float, times: np.ndarray, com_states: np.ndarray, com_height: float,
                 feet: FeetSamples) -> tuple[np.ndarray, np.ndarray]:
    """``time_from_start`` (m,) in s and the :data:`POINT_DOUBLES` doubles of each point (m, 57).

    Arguments as :func:`walking_trajectory_msg`; m ≤ n: the :func:`distinct_points`. Raises ValueError (see there).
    """
    times = np.asarray(times, dtype=float).reshape(-1)
    com_states = np.asarray(com_states, dtype=float)
    n = len(times)
    if com_states.shape != (n, 3, 2):
        raise ValueError(f"com_states must have shape ({n}, 3, 2), got {com_states.shape}")
    if len(feet.times) != n:
        raise ValueError(f"feet are sampled at {len(feet.times)} times, expected {n}")
    offsets = times - stamp
    if n and offsets.min() < -1e-9:
        raise ValueError(f"a sample is {-offsets.min():.3g} s before the stamp")
    if not np.all(np.isfinite(offsets)):
        raise ValueError("walking trajectory is not finite")
    feet_values = feet.values
    keep = distinct_points(offsets)
    if keep is not None:
        offsets, com_states, feet_values, n = offsets[keep], com_states[keep], feet_values[:, keep], len(keep)
    half_yaw = 0.5 * feet_values[:, :, 0, YAW]  # (2, n)
    source = np.concatenate([com_states.reshape(n, 6), feet_values.transpose(1, 0, 2, 3).reshape(n, 24),
                             np.sin(half_yaw).T, np.cos(half_yaw).T,
                             np.broadcast_to([0.0, 1.0, float(com_height)], (n, 3))], axis=1)
    values = source[:, _POINT_SOURCE]
    if not np.all(np.isfinite(values)):
        raise ValueError("walking trajectory is not finite")
    return np.maximum(offsets, 0.0), values


def _point(joints: int) -> MultiDOFJointTrajectoryPoint:
    point = MultiDOFJointTrajectoryPoint()
    point.transforms = [Transform() for _ in range(joints)]
    point.velocities = [Twist() for _ in range(joints)]
    point.accelerations = [Twist() for _ in range(joints)]
    return point


def _set_twist(twist: Twist, values: list[float]) -> None:
    twist.linear.x, twist.linear.y, twist.linear.z, twist.angular.x, twist.angular.y, twist.angular.z = values


def walking_trajectory_msg(stamp: float, times: np.ndarray, com_states: np.ndarray, com_height: float,
                           feet: FeetSamples, frame: str, foot_ids: tuple[str, str],
                           out: MultiDOFJointTrajectory | None = None) -> MultiDOFJointTrajectory:
    """The ``walking_trajectory`` message of one tick.

    Filling and publishing this object costs about 0.15 ms + 0.6 ms (rclpy's
    conversion) for 17 points: a node publishing every tick should publish
    :meth:`WalkingTrajectoryEncoder.encode`'s bytes instead (same message).

    Args:
        stamp: Tick time in s (``header.stamp``; ``time_from_start`` is counted from it).
        times: (n,) sample times in s, not before ``stamp`` and not decreasing (e.g. the next tick, then the
            horizon's samples); a time within :data:`SAME_TIME` of the previous one is not sent again.
        com_states: (n, 3, 2) CoM position (m), velocity (m/s), acceleration (m/s²) per axis x, y at ``times``.
        com_height: Height of the CoM, in m (``transforms[0].translation.z``).
        feet: Both feet's references at ``times`` (:meth:`FeetTrajectory.sample`).
        frame: World frame id.
        foot_ids: Joint names of the left and right foot.
        out: A message to fill in place (its points are reused when their number matches).

    Raises:
        ValueError: on mismatched shapes, a sample before ``stamp``, times that go back, or a non-finite value.
    """
    offsets, values = point_values(stamp, times, com_states, com_height, feet)
    msg = out if out is not None else MultiDOFJointTrajectory()
    set_stamp(msg.header.stamp, stamp)
    msg.header.frame_id = frame
    names = [COM_JOINT, foot_ids[0], foot_ids[1]]
    if list(msg.joint_names) != names:
        msg.joint_names = names
    if len(msg.points) != len(offsets):
        msg.points = [_point(3) for _ in range(len(offsets))]
    for point, offset, row in zip(msg.points, offsets.tolist(), values.tolist(), strict=True):
        set_stamp(point.time_from_start, offset)  # a Duration has the same sec/nanosec
        for joint in range(3):
            transform, first = point.transforms[joint], _TRANSFORMS + 7 * joint
            translation, rotation = transform.translation, transform.rotation
            translation.x, translation.y, translation.z = row[first:first + 3]
            rotation.x, rotation.y, rotation.z, rotation.w = row[first + 3:first + 7]
            _set_twist(point.velocities[joint], row[_VELOCITIES + 6 * joint:_VELOCITIES + 6 * joint + 6])
            _set_twist(point.accelerations[joint], row[_ACCELERATIONS + 6 * joint:_ACCELERATIONS + 6 * joint + 6])
    return msg


def _source_columns() -> dict[int, int]:
    """Where each source column of :func:`point_values` lands among a point's doubles (absent: not sent)."""
    return {int(source): column for column, source in enumerate(_POINT_SOURCE)}


_COLUMN_OF = _source_columns()
#: Source columns of the CoM (n, 3, 2), the feet (2, n, 3, 4) and a foot's sin, cos(yaw/2) (2, n).
_COM_SOURCES = np.arange(6).reshape(3, 2)
_FEET_SOURCES = (6 + np.arange(24).reshape(2, 3, 4))  # per foot 6 + 12 f + 4 d + channel
_SIN_SOURCES, _COS_SOURCES = np.array([30, 31]), np.array([32, 33])
_ONE, _HEIGHT = 35, 36


class WalkingTrajectoryEncoder:
    """Serialized ``walking_trajectory`` messages, built with numpy (publish the bytes).

    The layout for a frame, joint names and number of points is computed
    once: a buffer holding the message's constant bytes (lengths, names, the
    zeros and ones) and, per value, its slot. In CDR every double is 8-aligned
    from the payload's start (byte 4 of the buffer) and every 32-bit integer
    4-aligned, so one float64 view and one uint32 view from byte 4 address
    them all; :meth:`encode` writes the tick's numbers into those views (given
    the :class:`~lipm_mpc_ros.swing_foot.FeetTrajectory`, the feet are sampled
    straight into their slots by one compiled call: about 7 µs for 17 points in
    a loop, 12 µs in a tick; the ``time_from_start`` are rewritten only when the
    offsets' bits change, which the node's fixed sample offsets make rare) and
    returns a copy of the bytes. They deserialize to the message
    :func:`walking_trajectory_msg` builds from the same arguments (``rclpy``
    publishers accept ``bytes``; its own serialization leaves the padding
    bytes uninitialized, so compare messages, not bytes).
    """

    def __init__(self, frame: str, foot_ids: tuple[str, str]) -> None:
        self.frame, self.joint_names = frame, (COM_JOINT, foot_ids[0], foot_ids[1])
        self._points = -1
        self._stamp = Time()
        self._selection: tuple[bytes, np.ndarray | None] | None = None  # offsets checked, the points kept

    def _layout(self, points: int) -> None:
        cdr = CdrLayout()
        self._stamp_offset = cdr.uint32()
        cdr.uint32()
        cdr.string(self.frame)
        cdr.uint32(len(self.joint_names))
        for name in self.joint_names:
            cdr.string(name)
        cdr.uint32(points)
        blocks, durations = [], []
        for _ in range(points):
            for size in (7 * 3, 6 * 3, 6 * 3):  # transforms, velocities, accelerations of the 3 joints
                cdr.uint32(3)
                blocks.append(cdr.doubles(size) + 8 * np.arange(size))
            durations.append(cdr.uint32())
            cdr.uint32()
        self._size = len(cdr.data)
        cdr.doubles(1)  # scratch: where the values the message has no slot for (a foot's yaw) are written
        start = len(CdrLayout.HEADER)
        self._buffer = cdr.data
        self._doubles = np.frombuffer(self._buffer, dtype="<f8", offset=start, count=(len(cdr.data) - start) // 8)
        self._uint32 = np.frombuffer(self._buffer, dtype="<u4", offset=start, count=(len(cdr.data) - start) // 4)
        scratch = len(self._doubles) - 1
        # Slot (index in the float64 view) of each point's doubles, in the order of point_values' columns.
        slots = ((np.concatenate(blocks) - start) // 8).reshape(points, POINT_DOUBLES) if points \
            else np.zeros((0, POINT_DOUBLES), dtype=int)

        def slots_of(sources: np.ndarray) -> np.ndarray:  # (points, *sources.shape)
            columns = np.vectorize(lambda c: _COLUMN_OF.get(int(c), -1))(sources)
            return np.where(columns >= 0, slots[:, np.maximum(columns, 0)], scratch)

        # The values written each tick, in one array: the CoM (n, 3, 2), the feet (2, n, 3, 4) and the
        # feet's sin, cos(yaw/2) (2, 2, n), and their slots.
        self._com_slots = slots_of(_COM_SOURCES).reshape(-1)
        self._feet_slots = np.ascontiguousarray(slots_of(_FEET_SOURCES).transpose(1, 0, 2, 3), dtype=np.int64)
        self._rotation_slots = np.ascontiguousarray(np.stack([slots_of(c).T for c in (_SIN_SOURCES, _COS_SOURCES)]),
                                                    dtype=np.int64)  # (sin, cos), foot, point
        self._value_slots = np.concatenate([self._com_slots, self._feet_slots.reshape(-1),
                                            self._rotation_slots.reshape(-1)])
        self._values = np.empty(len(self._value_slots))
        self._rotations = np.empty((2, 2, points))
        self._doubles[slots[:, _POINT_SOURCE == _ONE].reshape(-1)] = 1.0
        self._height_slots = slots[:, _POINT_SOURCE == _HEIGHT].reshape(-1)
        self._height = math.nan
        # Each point's time_from_start: (sec, nanosec) at these uint32 slots.
        durations = (np.array(durations, dtype=int) - start) // 4
        self._duration_slots = np.stack([durations, durations + 1])
        self._durations = np.empty((2, points), dtype="<u4")
        self._durations_key: bytes | None = None  # offsets of the durations written
        self._points = points

    def encode(self, stamp: float, times: np.ndarray, com_states: np.ndarray, com_height: float,
               feet: FeetSamples | np.ndarray | FeetTrajectory) -> bytes:
        """The serialized message of :func:`walking_trajectory_msg` (same arguments, same errors).

        ``feet`` may also be the (2, n, 3, 4) array of :meth:`FeetTrajectory.sample_values`, or the
        :class:`~lipm_mpc_ros.swing_foot.FeetTrajectory` itself (fastest: sampled at ``times`` straight into
        the message, :meth:`~lipm_mpc_ros.swing_foot.FeetTrajectory.sample_into`).
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        com_states = np.asarray(com_states, dtype=float)
        n = len(times)
        if com_states.shape != (n, 3, 2):
            raise ValueError(f"com_states must have shape ({n}, 3, 2), got {com_states.shape}")
        if isinstance(feet, FeetSamples):
            if len(feet.times) != n:
                raise ValueError(f"feet are sampled at {len(feet.times)} times, expected {n}")
            feet = feet.values
        elif not isinstance(feet, FeetTrajectory) and feet.shape != (2, n, 3, 4):
            raise ValueError(f"feet values must have shape (2, {n}, 3, 4), got {feet.shape}")
        # The node's samples are the tick plus fixed offsets: the same bits from one tick to the next, checked
        # (and the points kept chosen) and written (time_from_start) only when they change.
        offsets = times - stamp
        key = offsets.tobytes()
        if self._selection is None or self._selection[0] != key:
            earliest = offsets.min() if n else 0.0
            if earliest < -1e-9:
                raise ValueError(f"a sample is {-earliest:.3g} s before the stamp")
            if not math.isfinite(float(offsets.sum())):
                raise ValueError("walking trajectory is not finite")
            self._selection = (key, distinct_points(offsets))
        keep = self._selection[1]
        if keep is not None:  # a sample coincides with the previous one: sent once
            times, offsets, com_states = times[keep], offsets[keep], com_states[keep]
            if not isinstance(feet, FeetTrajectory):
                feet = feet[:, keep]
        if len(times) != self._points:
            self._layout(len(times))
        doubles = self._doubles
        if isinstance(feet, FeetTrajectory):
            total = feet.sample_into(doubles, self._feet_slots, self._rotation_slots, times)
            doubles[self._com_slots] = com_states.reshape(-1)
            total += float(com_states.sum())
        else:
            rotations = self._rotations  # sin, cos of half the yaw: the quaternion's z and w
            np.multiply(feet[:, :, 0, YAW], 0.5, out=rotations[1])
            np.sin(rotations[1], out=rotations[0])
            np.cos(rotations[1], out=rotations[1])
            values = np.concatenate((com_states.reshape(-1), feet.reshape(-1), rotations.reshape(-1)),
                                    out=self._values)
            total = float(values.sum())
            doubles[self._value_slots] = values
        # One sum: inf or nan anywhere makes it non-finite (nothing is returned then; every slot is rewritten).
        if not math.isfinite(total + com_height):
            raise ValueError("walking trajectory is not finite")
        if com_height != self._height:
            doubles[self._height_slots] = self._height = float(com_height)
        if key != self._durations_key:  # time_from_start, rounded as set_stamp: whole s, then ns (1e9 carries over)
            offsets = np.maximum(offsets, 0.0)  # within the tolerance before the stamp: from the stamp
            fraction, sec = np.modf(offsets)  # offsets >= 0: sec = floor, fraction exact
            nanosec = np.rint(fraction * 1e9)
            if len(offsets) and nanosec.max() >= 1e9:
                carry = nanosec >= 1e9
                sec[carry] += 1.0
                nanosec[carry] = 0.0
            durations = self._durations
            durations[0], durations[1] = sec, nanosec
            self._uint32[self._duration_slots] = durations
            self._durations_key = key
        set_stamp(self._stamp, stamp)
        struct.pack_into("<iI", self._buffer, self._stamp_offset, self._stamp.sec, self._stamp.nanosec)
        return bytes(memoryview(self._buffer)[:self._size])


@dataclass(frozen=True)
class WalkingTrajectory:
    """A ``walking_trajectory`` message as arrays (inverse of :func:`walking_trajectory_msg`).

    Attributes:
        stamp: ``header.stamp`` in s.
        frame: ``header.frame_id``.
        joint_names: The J joint names.
        times: (n,) absolute sample times in s (stamp + ``time_from_start``).
        poses: (J, n, 4) x, y, z (m) and yaw (rad, in (-π, π]) per joint.
        velocities: (J, n, 4) linear velocity (m/s) and yaw rate (rad/s, ``angular.z``).
        accelerations: (J, n, 4) linear acceleration (m/s²) and yaw acceleration (rad/s²).
    """

    stamp: float
    frame: str
    joint_names: tuple[str, ...]
    times: np.ndarray
    poses: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray

    def joint(self, name: str) -> int:
        """Index of joint ``name``. Raises ValueError if absent."""
        return self.joint_names.index(name)


def read_walking_trajectory(msg: MultiDOFJointTrajectory) -> WalkingTrajectory:
    """The arrays of a ``walking_trajectory`` message (for subscribers and tests).

    Raises:
        ValueError: if a point does not have one transform, velocity and acceleration per joint,
            or a rotation is not a valid quaternion.
    """
    joints, n = len(msg.joint_names), len(msg.points)
    poses, velocities, accelerations = (np.empty((joints, n, 4)) for _ in range(3))
    times = np.empty(n)
    stamp = stamp_to_seconds(msg.header.stamp)
    for k, point in enumerate(msg.points):
        if not len(point.transforms) == len(point.velocities) == len(point.accelerations) == joints:
            raise ValueError(f"points[{k}] must have {joints} transforms, velocities and accelerations")
        times[k] = stamp + point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
        for j in range(joints):
            t, v, a = point.transforms[j], point.velocities[j], point.accelerations[j]
            poses[j, k] = t.translation.x, t.translation.y, t.translation.z, yaw_from_quaternion(t.rotation)
            velocities[j, k] = v.linear.x, v.linear.y, v.linear.z, v.angular.z
            accelerations[j, k] = a.linear.x, a.linear.y, a.linear.z, a.angular.z
    return WalkingTrajectory(stamp, msg.header.frame_id, tuple(msg.joint_names), times, poses, velocities,
                             accelerations)
