"""ROS messages of the nodes: QoS, frames and every conversion, written once.

Everything that crosses the wire is converted here, for all three nodes:

* footstep plans ↔ ``nav_msgs/Path`` (:func:`plan_to_path`, :func:`path_to_plan`,
  and :func:`serialized_path_to_plan` for raw subscriptions);
* CoM state ↔ ``nav_msgs/Odometry``, points and vectors ↔ their ``*Stamped``
  messages, horizons → ``nav_msgs/Path``, polygons → ``PolygonStamped``;
* the controller's outputs of a tick (``zmp_reference``, ``com_reference``,
  ``predicted_com``/``predicted_zmp``, ``support_polygon``, the solve's
  diagnostic values), for the mpc node and ``simulate --bag`` alike;
* ROS time ↔ float seconds (the core's time);
* ``diagnostic_msgs`` statuses.

Incoming values are checked at this boundary: a conversion from a message
raises :class:`ValueError` (:class:`~lipm_mpc_ros.exceptions.PlanError` for
plans) naming the field, so the core only ever sees finite, plausible numbers.
Builders of outgoing messages take an optional ``out`` message, filled in
place, so that a node can preallocate what it publishes every tick.

Units are SI (m, m/s, m/s³, rad, s); positions are in the world frame.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import rclpy.clock
import rclpy.time
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point32, PointStamped, PolygonStamped, PoseStamped, Quaternion, Vector3Stamped
from nav_msgs.msg import Odometry, Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Header

from ..exceptions import PlanError, SettingsError
from ..footsteps import FEET, Foot, Footstep, FootstepPlan
from ..settings import setting
from ..solution import Solution
from ..support_polygon import SupportPolygon
from ..timeline import Timeline

# ------------------------------------------------------------------ QoS
#: ``footstep_plan``: latched, so a node started late still gets the plan.
PLAN_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Streams the nodes subscribe to (state, ZMP, jerk): only the newest message
#: matters, and best effort matches both reliable and best-effort publishers.
STREAM_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
#: Everything the nodes publish, and event topics (``push``): reliable, so any subscriber matches.
RELIABLE_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)

#: Largest magnitude accepted in an incoming position (m), velocity (m/s), jerk
#: (m/s³) or velocity change: anything beyond is a broken producer, like NaN.
MAX_MAGNITUDE: float = 1e6

_INT32_MAX = 2**31 - 1


# --------------------------------------------------------------- frames
@dataclass(frozen=True)
class FrameSettings:
    """Frame ids shared by every node (ROS parameters of each node).

    Raises:
        SettingsError: on an empty id or the same id for both feet.
    """

    world_frame: str = setting("odom", "World frame: frame_id of every position, plan and command")
    left_foot_id: str = setting("left", "frame_id that marks a footstep pose of the left foot")
    right_foot_id: str = setting("right", "frame_id that marks a footstep pose of the right foot")

    def __post_init__(self) -> None:
        for name in ("world_frame", "left_foot_id", "right_foot_id"):
            if not getattr(self, name):
                raise SettingsError(name, "must not be empty")
        if self.left_foot_id == self.right_foot_id:
            raise SettingsError("right_foot_id", f"must differ from left_foot_id ({self.left_foot_id!r})")

    @property
    def foot_ids(self) -> dict[Foot, str]:
        """Foot → the ``frame_id`` of its footstep poses."""
        return {"left": self.left_foot_id, "right": self.right_foot_id}


def check_frame(header: Header | str, world_frame: str, what: str) -> None:
    """Accept a message in the world frame, or with no frame id at all (``header``: the message's, or its
    ``frame_id``).

    Raises:
        ValueError: if ``header.frame_id`` names another frame.
    """
    frame_id = header if isinstance(header, str) else header.frame_id
    if frame_id not in ("", world_frame):
        raise ValueError(f"{what}: frame_id {frame_id!r} is not the world frame {world_frame!r}")


# ----------------------------------------------------------------- time
def stamp_to_seconds(stamp: Time) -> float:
    """A ``builtin_interfaces/Time`` as float seconds (``sec + nanosec·1e-9``)."""
    return _seconds(stamp.sec, stamp.nanosec)


def _seconds(sec: int, nanosec: int) -> float:
    """The fields of a stamp as float seconds (see :func:`stamp_to_seconds`)."""
    return sec + nanosec * 1e-9


def time_to_seconds(time: rclpy.time.Time) -> float:
    """An ``rclpy`` time (e.g. ``node.get_clock().now()``) as float seconds."""
    return time.nanoseconds * 1e-9


def clock_seconds(clock: rclpy.clock.Clock) -> float | None:
    """The clock's time in s, or None while it reads 0 (a simulated clock before the first ``/clock``)."""
    now = clock.now()
    return time_to_seconds(now) if now.nanoseconds else None


def set_stamp(stamp: Time, seconds: float) -> Time:
    """Write ``seconds`` into ``stamp`` in place (nanoseconds rounded) and return it.

    Raises:
        ValueError: if ``seconds`` is not finite or outside the int32 seconds of a stamp.
    """
    if not math.isfinite(seconds) or not -_INT32_MAX - 1 <= seconds < _INT32_MAX:
        raise ValueError(f"time {seconds!r} s does not fit a ROS stamp")
    sec = math.floor(seconds)
    nanosec = round((seconds - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    stamp.sec, stamp.nanosec = sec, nanosec
    return stamp


def seconds_to_stamp(seconds: float) -> Time:
    """Float seconds as a new ``builtin_interfaces/Time`` (see :func:`set_stamp`)."""
    return set_stamp(Time(), seconds)


def measurement_time(stamp: Time, now: float, max_future: float) -> float:
    """When a measurement was taken, in s: its stamp, or ``now`` for a zero stamp.

    Raises:
        ValueError: if the stamp lies more than ``max_future`` seconds after ``now``.
    """
    if stamp.sec == 0 and stamp.nanosec == 0:
        return now
    t = stamp_to_seconds(stamp)
    if t > now + max_future:
        raise ValueError(f"header.stamp is {t - now:.3f} s in the future")
    return t


# ----------------------------------------------------- vectors and yaw
def finite_vector(values: Sequence[float], what: str) -> np.ndarray:
    """``values`` as a float array, checked finite and within :data:`MAX_MAGNITUDE`.

    Raises:
        ValueError: naming ``what``.
    """
    array = np.array(values, dtype=float)
    if all(abs(v) <= MAX_MAGNITUDE for v in array.tolist()):  # NaN fails the comparison: one check, in Python
        return array  # (a tenth of numpy's isfinite + abs + any on a few values: it runs on every message)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} must be finite, got {array.tolist()}")
    if np.any(np.abs(array) > MAX_MAGNITUDE):
        raise ValueError(f"{what} exceeds {MAX_MAGNITUDE:g} in magnitude, got {array.tolist()}")
    return array


def yaw_from_quaternion(q: Quaternion) -> float:
    """Yaw (rad, about z, in (-π, π]) of ``q``, normalized first.

    Raises:
        ValueError: if ``q`` is not finite or has a zero norm.
    """
    return _yaw(q.x, q.y, q.z, q.w)


def _yaw(x: float, y: float, z: float, w: float) -> float:
    """:func:`yaw_from_quaternion` of the quaternion's components."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(w)):
        raise ValueError("quaternion must be finite")
    norm = math.hypot(x, y, z, w)  # no overflow for huge components
    if norm == 0.0:
        raise ValueError("quaternion has a zero norm")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw: float) -> Quaternion:
    """Unit quaternion of a rotation by ``yaw`` rad about z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


# ---------------------------------------------------------------- plans
def plan_to_path(plan: FootstepPlan, frame: str,
                 foot_ids: Mapping[Foot, str] | tuple[str, str] = ("left", "right"),
                 t0: float = 0.0) -> Path:
    """A footstep plan as a ``nav_msgs/Path`` (inverse of :func:`path_to_plan`).

    Args:
        plan: Footsteps, touchdown times ``t`` in s relative to ``t0``.
        frame: World frame id of the path.
        foot_ids: ``frame_id`` of each foot's poses: ``{'left': ..., 'right': ...}``
            or a pair ``(left_id, right_id)``.
        t0: Absolute ROS time (s) added to every touchdown time; also the path's stamp.
    """
    ids = dict(foot_ids) if isinstance(foot_ids, Mapping) else dict(zip(FEET, foot_ids, strict=True))
    path = Path(header=Header(frame_id=frame, stamp=seconds_to_stamp(t0)))
    for step in plan.steps:
        pose = PoseStamped(header=Header(frame_id=ids[step.foot], stamp=seconds_to_stamp(t0 + step.t)))
        pose.pose.position.x, pose.pose.position.y = float(step.x), float(step.y)
        pose.pose.orientation = quaternion_from_yaw(step.yaw)
        path.poses.append(pose)
    return path


def serialized_path_length(data: bytes) -> int | None:
    """Number of poses of a serialized ``nav_msgs/Path``, read without deserializing it.

    Reads the plain-CDR layout (encapsulation ``CDR_LE``/``CDR_BE``, what Fast
    DDS sends): 4-byte encapsulation, ``header.stamp`` (8 bytes),
    ``header.frame_id`` (uint32 length with the NUL, characters), then the
    uint32 length of ``poses`` at the next multiple of 4.

    Returns:
        The number of poses, or None for another encapsulation or truncated data.
    """
    if len(data) < 16 or data[0] != 0 or data[1] not in (0, 1):
        return None
    order = "<" if data[1] == 1 else ">"
    (frame_length,) = struct.unpack_from(order + "I", data, 12)
    offset = 4 + (12 + frame_length + 3) // 4 * 4
    if offset + 4 > len(data):
        return None
    return struct.unpack_from(order + "I", data, offset)[0]


def serialized_path_to_plan(data: bytes, world_frame: str, left_id: str, right_id: str,
                            max_steps: int) -> FootstepPlan | None:
    """:func:`path_to_plan` of a serialized ``nav_msgs/Path`` (a raw subscription's message).

    A path longer than ``max_steps`` is rejected from its length alone: rclpy
    would spend about 40 ms per 1000 poses just building the Python message
    (4 s for 100 000), all of it inside the executor. The footsteps are read
    straight from the CDR bytes (:func:`_read_serialized_path`: about 1 ms for
    1000 poses, 4-7 ms with the checks and the plan, where ``deserialize_message``
    and :func:`path_to_plan` took 70-360 ms), then go through the checks of :func:`path_to_plan`: the same
    plan, or the same :class:`PlanError`, as :func:`path_to_plan` of the
    deserialized message. Bytes that are not plain little-endian CDR as Fast DDS
    writes it (big endian, truncated, a frame id that is not a NUL-terminated
    UTF-8 string) are deserialized by rclpy instead.

    Raises:
        PlanError: as :func:`path_to_plan`.
    """
    length = serialized_path_length(data)
    if length is not None:
        _check_length(length, max_steps)
    read = _read_serialized_path(bytes(data))
    if read is None:
        return path_to_plan(deserialize_message(data, Path), world_frame, left_id, right_id, max_steps)
    frame_id, poses = read
    return _plan(frame_id, poses, world_frame, left_id, right_id, max_steps, _checked_footstep)


def _check_length(length: int, max_steps: int) -> None:
    if length > max_steps:
        raise PlanError("poses", f"{length} poses exceed max_plan_steps = {max_steps}")


def path_to_plan(msg: Path, world_frame: str, left_id: str, right_id: str,
                 max_steps: int) -> FootstepPlan | None:
    """The footstep plan of a ``nav_msgs/Path``; None for an empty path (cancel).

    Each pose is one footstep in touchdown order: position = sole centre,
    orientation = yaw, ``header.stamp`` = absolute touchdown time,
    ``header.frame_id`` = ``left_id`` or ``right_id``. An empty path cancels
    whatever its header says. A path longer than ``max_steps`` is rejected
    before any pose is read.

    Raises:
        PlanError: naming the field at fault (frame, length, foot id,
            orientation, position, or the plan's structure).
    """
    return _plan(msg.header.frame_id, msg.poses, world_frame, left_id, right_id, max_steps, _footstep)


#: What a plan reads of one pose: its ``header.frame_id`` (the foot id), ``pose.position`` x, y (m),
#: ``pose.orientation`` x, y, z, w and ``header.stamp`` sec, nanosec.
PoseValues = tuple[str, float, float, float, float, float, float, int, int]


def _plan(frame_id: str, poses: Sequence[Any], world_frame: str, left_id: str, right_id: str, max_steps: int,
          footstep: Callable[[int, Any, Mapping[str, Foot]], Footstep]) -> FootstepPlan | None:
    """The checks of :func:`path_to_plan`, in its order, on a path's ``header.frame_id`` and ``poses`` (messages
    or :data:`PoseValues`, read by ``footstep``)."""
    if not poses:
        return None
    _check_length(len(poses), max_steps)
    if frame_id != world_frame:
        raise PlanError("header.frame_id", f"{frame_id!r} is not the world frame {world_frame!r}")
    feet: dict[str, Foot] = {left_id: "left", right_id: "right"}
    return FootstepPlan(tuple(footstep(i, pose, feet) for i, pose in enumerate(poses)))


def _footstep(index: int, pose: PoseStamped, feet: Mapping[str, Foot]) -> Footstep:
    """Footstep ``index`` of a plan path (see :func:`path_to_plan`)."""
    p, q, stamp = pose.pose.position, pose.pose.orientation, pose.header.stamp
    return _checked_footstep(index, (pose.header.frame_id, p.x, p.y, q.x, q.y, q.z, q.w, stamp.sec, stamp.nanosec),
                             feet)


def _checked_footstep(index: int, values: PoseValues, feet: Mapping[str, Foot]) -> Footstep:
    """Footstep ``index`` of a plan path from its pose's values: the foot id, then the sole centre, then the
    orientation checked (the first at fault raises :class:`PlanError` naming it)."""
    foot_id, x, y, qx, qy, qz, qw, sec, nanosec = values
    foot = feet.get(foot_id)
    if foot is None:
        raise PlanError(f"poses[{index}].header.frame_id",
                        f"{foot_id!r} is not a foot id (expected {' or '.join(map(repr, feet))})")
    try:
        if not (abs(x) <= MAX_MAGNITUDE and abs(y) <= MAX_MAGNITUDE):  # false for NaN too
            finite_vector((x, y), "sole centre")  # raises, with its message
        yaw = _yaw(qx, qy, qz, qw)
    except ValueError as error:
        raise PlanError(f"poses[{index}].pose", str(error)) from None
    return Footstep(foot, float(x), float(y), yaw, _seconds(sec, nanosec))


_CDR_LE = b"\x00\x01"  # encapsulation of plain little-endian CDR (options bytes ignored)
_UINT32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: sec, nanosec
_POSE = struct.Struct("<7d")  # geometry_msgs/Pose: position x, y, z, orientation x, y, z, w


def _read_serialized_path(data: bytes) -> tuple[str, list[PoseValues]] | None:
    """``header.frame_id`` and the :data:`PoseValues` of every pose of a serialized ``nav_msgs/Path``, read
    straight from its bytes, or None unless they are plain little-endian CDR (see :class:`CdrLayout`).

    The layout: 4-byte encapsulation, then from the payload's start (byte 4) every field aligned to its size:
    ``header`` (stamp: int32 sec, uint32 nanosec; frame_id: uint32 length with the NUL, the characters), the
    uint32 number of poses, and per ``PoseStamped`` its header likewise and its pose (7 float64). A string
    must end in its only NUL and be UTF-8 (rclpy reads others its own way).
    """
    if data[:2] != _CDR_LE:
        return None
    texts: dict[bytes, str] = {}  # a frame id's bytes → its text: a plan has two foot ids, decoded once each
    try:
        frame_id, offset = _cdr_string(data, 12, texts)
        offset += -offset % 4
        (count,) = _UINT32.unpack_from(data, offset)
        offset += 4
        poses: list[PoseValues] = []
        for _ in range(count):
            sec, nanosec = _STAMP.unpack_from(data, offset)  # 4-aligned: after the count or a pose's doubles
            foot_id, offset = _cdr_string(data, offset + 8, texts)
            offset += (4 - offset) % 8  # 8-aligned from the payload's start, byte 4
            x, y, _, qx, qy, qz, qw = _POSE.unpack_from(data, offset)
            offset += _POSE.size
            poses.append((foot_id, x, y, qx, qy, qz, qw, sec, nanosec))
    except (struct.error, ValueError):  # truncated, or not a string rclpy would read as it is (UnicodeDecodeError)
        return None
    return frame_id, poses


def _cdr_string(data: bytes, offset: int, texts: dict[bytes, str]) -> tuple[str, int]:
    """The CDR string whose uint32 length (4-aligned) is at ``offset``, and the offset past its NUL.

    Raises:
        struct.error, ValueError: for truncated data, or characters that are not a NUL-terminated UTF-8 string.
    """
    (length,) = _UINT32.unpack_from(data, offset)
    start = offset + 4
    raw = data[start:start + length]
    if len(raw) != length:
        raise ValueError("truncated string")
    text = texts.get(raw)
    if text is None:
        if raw.find(0) != length - 1:  # also for length 0
            raise ValueError("not a NUL-terminated string")
        text = texts[raw] = raw[:-1].decode()
    return text, start + length


# ------------------------------------------------- CoM, points, vectors
class OdometryValues(NamedTuple):
    """What a ``com_state`` (``nav_msgs/Odometry``) says of the CoM, unchecked: its ``header``'s ``stamp`` and
    ``frame_id``, its ``child_frame_id``, ``pose.pose.position`` and ``.orientation`` and ``twist.twist.linear``
    (x, y, z and x, y, z, w)."""

    stamp: Time
    frame_id: str
    child_frame_id: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    linear: tuple[float, float, float]


_ODOMETRY_POSE = struct.Struct("<7d")  # pose.pose: position x, y, z, orientation x, y, z, w
_ODOMETRY_LINEAR = struct.Struct("<3d")  # twist.twist.linear x, y, z, after the pose's 36-double covariance
_ODOMETRY_DOUBLES = 7 + 36 + 6 + 36  # pose, covariance, twist, covariance


def odometry_values(msg: Odometry | bytes) -> OdometryValues:
    """The :class:`OdometryValues` of a ``com_state``: a message, or its serialized bytes (a raw subscription's).

    The bytes are read straight from plain little-endian CDR (what Fast DDS
    sends; about 3 µs where rclpy's deserialization takes 45 µs): 4-byte
    encapsulation, ``header`` (stamp: int32 sec, uint32 nanosec; frame_id:
    uint32 length with the NUL, the characters), ``child_frame_id`` likewise,
    then from the next 8-aligned offset (from the payload's start, byte 4)
    ``pose`` (7 float64 and 36 of covariance) and ``twist`` (linear, angular
    and 36 of covariance). Other bytes (big endian, truncated, a frame id that
    is not a NUL-terminated UTF-8 string) are deserialized by rclpy, which
    raises on what it cannot read.
    """
    if isinstance(msg, Odometry):
        p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear
        return OdometryValues(msg.header.stamp, msg.header.frame_id, msg.child_frame_id, (p.x, p.y, p.z),
                              (q.x, q.y, q.z, q.w), (v.x, v.y, v.z))
    data = bytes(msg)
    if data[:2] == _CDR_LE:
        try:
            sec, nanosec = _STAMP.unpack_from(data, 4)
            texts: dict[bytes, str] = {}
            frame_id, offset = _cdr_string(data, 12, texts)
            child_frame_id, offset = _cdr_string(data, offset + -offset % 4, texts)
            offset += (4 - offset) % 8
            if offset + 8 * _ODOMETRY_DOUBLES == len(data):
                values = _ODOMETRY_POSE.unpack_from(data, offset)
                linear = _ODOMETRY_LINEAR.unpack_from(data, offset + 8 * (7 + 36))
                return OdometryValues(Time(sec=sec, nanosec=nanosec), frame_id, child_frame_id, values[:3],
                                      values[3:], linear)
        except (struct.error, ValueError):
            pass
    return odometry_values(deserialize_message(data, Odometry))


def odometry_to_state(msg: Odometry | OdometryValues) -> tuple[np.ndarray, np.ndarray]:
    """CoM position (2,) in m and velocity (2,) in m/s, both in the world frame, of a ``com_state`` message
    (or of its :func:`odometry_values`).

    As ``nav_msgs/Odometry`` defines them: ``pose.pose.position`` is in
    ``header.frame_id`` (the world frame), ``twist.twist.linear`` in
    ``child_frame_id``. A twist whose ``child_frame_id`` is empty or the
    header's frame is in the world frame already; in any other child frame (a
    body frame such as ``base_link``; the fake robot's :data:`COM_FRAME`,
    whose orientation is the identity, is one too) it is rotated into the world
    frame by ``pose.pose.orientation`` (the child frame's orientation in the
    world frame, normalized first; roll and pitch included).

    Raises:
        ValueError: if a component (x, y or z) is not finite or implausibly large, or a twist in a child frame
            comes with an orientation that is not a rotation (non-finite, zero norm).
    """
    values = msg if isinstance(msg, OdometryValues) else odometry_values(msg)
    position = finite_vector(values.position, "CoM position")
    velocity = finite_vector(values.linear, "CoM velocity")
    child = values.child_frame_id
    if child not in ("", values.frame_id):
        velocity = _rotate(values.orientation, velocity,
                           f"child_frame_id {child!r}: its twist cannot be brought into {values.frame_id!r}")
    return position[:2], velocity[:2]


def _rotate(q: tuple[float, float, float, float], vector: np.ndarray, what: str) -> np.ndarray:
    """``vector`` (3,) rotated by the unit quaternion ``q`` (x, y, z, w; normalized first). Raises ValueError naming
    ``what``."""
    x, y, z, w = q
    if not all(math.isfinite(c) for c in (x, y, z, w)):
        raise ValueError(f"{what}: pose.pose.orientation must be finite")
    norm = math.hypot(x, y, z, w)
    if norm == 0.0:
        raise ValueError(f"{what}: pose.pose.orientation has a zero norm")
    if x == y == z == 0.0:
        return vector  # the identity (the fake robot's com frame): no arithmetic
    axis, w = np.array([x, y, z]) / norm, w / norm
    twice = 2.0 * np.cross(axis, vector)
    return vector + w * twice + np.cross(axis, twice)


def point_to_array(msg: PointStamped, what: str) -> np.ndarray:
    """Horizontal coordinates (2,) of a ``PointStamped``, in m. Raises ValueError."""
    return finite_vector((msg.point.x, msg.point.y, msg.point.z), what)[:2]


def vector_to_array(msg: Vector3Stamped, what: str) -> np.ndarray:
    """Horizontal components (2,) of a ``Vector3Stamped``. Raises ValueError."""
    return finite_vector((msg.vector.x, msg.vector.y, msg.vector.z), what)[:2]


def odometry_msg(position: np.ndarray, velocity: np.ndarray, height: float, frame: str, child_frame: str,
                 stamp: Time, out: Odometry | None = None) -> Odometry:
    """A CoM state as ``nav_msgs/Odometry``: position (2,) m at ``height`` m, velocity (2,) m/s."""
    msg = out if out is not None else Odometry()
    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, frame, child_frame
    p, v = msg.pose.pose.position, msg.twist.twist.linear
    p.x, p.y, p.z = float(position[0]), float(position[1]), float(height)
    v.x, v.y = float(velocity[0]), float(velocity[1])
    return msg


def point_msg(point: np.ndarray, frame: str, stamp: Time, out: PointStamped | None = None) -> PointStamped:
    """A ground point (2,) in m as ``PointStamped`` (z = 0)."""
    msg = out if out is not None else PointStamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    msg.point.x, msg.point.y = float(point[0]), float(point[1])
    return msg


def vector_msg(vector: np.ndarray, frame: str, stamp: Time, out: Vector3Stamped | None = None) -> Vector3Stamped:
    """A horizontal vector (2,) as ``Vector3Stamped`` (z = 0)."""
    msg = out if out is not None else Vector3Stamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    msg.vector.x, msg.vector.y = float(vector[0]), float(vector[1])
    return msg


def path_msg(times: np.ndarray, points: np.ndarray, frame: str, height: float = 0.0,
             out: Path | None = None) -> Path:
    """Samples as a ``nav_msgs/Path``: one pose per time (s) at ``points`` (n, 2) m, z = ``height``.

    The path's stamp is the first sample's. With ``out``, poses are reused
    (and added or removed to match ``len(times)``).
    """
    msg = out if out is not None else Path()
    if len(msg.poses) != len(times):
        msg.poses = [PoseStamped() for _ in range(len(times))]
    msg.header.frame_id = frame
    for pose, t, (x, y) in zip(msg.poses, times.tolist(), points.tolist(), strict=True):
        set_stamp(pose.header.stamp, t)
        pose.header.frame_id = frame
        position = pose.pose.position
        position.x, position.y, position.z = x, y, height
    if len(times):
        msg.header.stamp = msg.poses[0].header.stamp
    return msg


def polygon_msg(polygon: SupportPolygon | None, frame: str, stamp: Time,
                out: PolygonStamped | None = None) -> PolygonStamped:
    """A support polygon (CCW vertices, m) as ``PolygonStamped``; None gives an empty polygon."""
    msg = out if out is not None else PolygonStamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    vertices = [] if polygon is None else polygon.vertices.tolist()
    msg.polygon.points = [Point32(x=x, y=y, z=0.0) for x, y in vertices]
    return msg


# --------------------------------------------------- controller outputs
#: ``child_frame_id`` of the CoM states (``com_state``, ``com_reference``).
COM_FRAME = "com"


def zmp_reference_msg(timeline: Timeline, t: float, frame: str, stamp: Time,
                      out: PointStamped | None = None) -> PointStamped:
    """``zmp_reference``: the planned ZMP at ``t`` s (m, world frame)."""
    return point_msg(timeline.zmp_reference(np.array([t]))[0], frame, stamp, out=out)


def com_reference_msg(state: np.ndarray, t: float, height: float, frame: str,
                      out: Odometry | None = None) -> Odometry:
    """``com_reference``: the CoM state (3, 2) the command leads to at ``t`` s (the next tick), stamped ``t``."""
    return odometry_msg(state[0], state[1], height, frame, COM_FRAME, seconds_to_stamp(t), out=out)


def predicted_com_msg(solution: Solution, frame: str, height: float, out: Path | None = None) -> Path:
    """``predicted_com``: the CoM at the horizon's samples, at ``height`` m."""
    return path_msg(solution.times, solution.states[:, 0, :], frame, height, out=out)


def predicted_zmp_msg(solution: Solution, frame: str, out: Path | None = None) -> Path:
    """``predicted_zmp``: the ZMP at the horizon's samples (z = 0)."""
    return path_msg(solution.times, solution.zmp, frame, out=out)


def support_polygon_msg(timeline: Timeline, t: float, frame: str, stamp: Time,
                        out: PolygonStamped | None = None) -> PolygonStamped:
    """``support_polygon``: the planned support polygon at ``t`` s (empty when there is none)."""
    return polygon_msg(timeline.support_polygon(t), frame, stamp, out=out)


def solution_values(solution: Solution | None) -> dict[str, Any]:
    """The values of the ``/lipm_mpc: controller`` status that come from one tick's solve (zeros for none)."""
    return {
        "solve_time_us": 0.0 if solution is None else solution.solve_time * 1e6,
        "iterations": 0 if solution is None else solution.iterations,
        "source": "none" if solution is None else solution.source,
        "fallback": solution is not None and solution.fallback,
        "max_violation_m": 0.0 if solution is None else solution.max_violation,
    }


# ------------------------------------------------------- serialized (CDR)
class CdrLayout:
    """A message being laid out in CDR (little endian, what Fast DDS sends), for builders that write numbers
    straight into a message's bytes (:mod:`.trajectory_messages`, :mod:`.markers`): the bytes so far, every
    field aligned to its size from the payload's start (byte 4, after the encapsulation header)."""

    HEADER = b"\x00\x01\x00\x00"  # encapsulation: CDR_LE

    def __init__(self) -> None:
        self.data = bytearray(self.HEADER)

    @property
    def offset(self) -> int:
        """Offset of the next byte from the payload's start."""
        return len(self.data) - len(self.HEADER)

    def align(self, size: int) -> None:
        self.data += bytes(-self.offset % size)

    def uint32(self, value: int = 0) -> int:
        """Append a 32-bit integer (an int32 too, for a value >= 0); returns its byte offset."""
        self.align(4)
        offset = len(self.data)
        self.data += int(value).to_bytes(4, "little")
        return offset

    def string(self, text: str) -> None:
        encoded = text.encode()
        self.uint32(len(encoded) + 1)
        self.data += encoded + b"\x00"

    def doubles(self, count: int) -> int:
        """Append ``count`` zero doubles; returns the offset of the first."""
        self.align(8)
        offset = len(self.data)
        self.data += bytes(8 * count)
        return offset

    def floats(self, count: int) -> int:
        """Append ``count`` zero float32; returns the offset of the first."""
        self.align(4)
        offset = len(self.data)
        self.data += bytes(4 * count)
        return offset

    def boolean(self, value: bool = False) -> None:
        self.data += b"\x01" if value else b"\x00"


# ---------------------------------------------------------- diagnostics
OK: bytes = DiagnosticStatus.OK
WARN: bytes = DiagnosticStatus.WARN
ERROR: bytes = DiagnosticStatus.ERROR


def format_value(value: Any) -> str:
    """A diagnostic value as text: ``true``/``false``, floats to 6 significant digits."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}"
    return str(value)


def diagnostic_status(name: str, hardware_id: str, level: bytes, message: str,
                      values: Mapping[str, Any]) -> DiagnosticStatus:
    """One ``DiagnosticStatus`` with ``values`` as KeyValues (see :func:`format_value`)."""
    return DiagnosticStatus(
        name=name, hardware_id=hardware_id, level=level, message=message,
        values=[KeyValue(key=key, value=format_value(value)) for key, value in values.items()],
    )


def diagnostic_array(stamp: Time, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    """A ``DiagnosticArray`` of ``statuses`` stamped ``stamp``."""
    return DiagnosticArray(header=Header(stamp=stamp), status=list(statuses))


def diagnostic_values(status: DiagnosticStatus) -> dict[str, str]:
    """The KeyValues of a status as a mapping (for consumers and tests)."""
    return {kv.key: kv.value for kv in status.values}
