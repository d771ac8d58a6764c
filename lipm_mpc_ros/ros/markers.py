"""RViz markers of a walk: ``footstep_markers`` and ``horizon_markers`` (``visualization_msgs/MarkerArray``).

Two topics, one RViz MarkerArray display each (``config/lipm_mpc.rviz``), both
latched (reliable, transient local, depth 1): an RViz started late gets the
last message of each, which is the whole picture.

* ``footstep_markers``, the soles (:class:`SoleMarkers`): every message is one
  ``DELETEALL`` (of that display) and then one sole per footstep of the plan
  (:data:`PLANNED_NS`, id = the footstep's index in the plan) and, where the
  adapted plan moves or turns a footstep by more than
  :data:`~lipm_mpc_ros.footsteps.ADAPTED_TOLERANCE`, an orange sole drawn just
  above the planned one (:data:`ADAPTED_NS`, the same id). It is published when
  the plan or the adapted plan changes, not every tick, and written straight
  into the serialized message with numpy (no Marker objects): 0.18 ms for 100
  footsteps and 1.0 ms for 1000 (a tenth of them adapted), where the Marker
  objects and rclpy's conversion took 8 ms and 82 ms (best of a loop on a
  loaded 2-core machine; issue 19 saw 16 ms and 160 ms, every 0.1 s).
* ``horizon_markers`` (:func:`horizon_markers`), what changes every tick: the
  support polygon now (:data:`POLYGON_NS`, closed) and the predicted CoM (at
  the CoM height, :data:`PREDICTED_COM_NS`) and ZMP (on the ground,
  :data:`PREDICTED_ZMP_NS`) over the horizon, one ``LINE_STRIP`` each, id 0,
  replaced in place (``DELETE`` when there is none): 0.17 ms with rclpy's
  conversion, every ``sampling_period``.

Soles are flat ``CUBE`` markers (``foot_length`` × ``foot_width``, 1 cm thick)
at the sole centre, turned by the footstep's yaw, coloured by foot.
:func:`footstep_markers` puts both parts in one array, as ``simulate --bag``
records them on ``/footstep_markers``. Positions in m in the world frame.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from rclpy.serialization import deserialize_message
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from ..footsteps import ADAPTED_TOLERANCE, FootstepPlan
from ..support_polygon import SupportPolygon
from ..timeline import FootGeometry
from .messages import CdrLayout

#: Namespaces (ids: the footstep's index in the plan; 0 for the single markers).
PLANNED_NS = "planned_soles"
ADAPTED_NS = "adapted_soles"
POLYGON_NS = "support_polygon"
PREDICTED_COM_NS = "predicted_com"
PREDICTED_ZMP_NS = "predicted_zmp"

#: Thickness of a sole marker, in m.
SOLE_THICKNESS: float = 0.01
#: Width of the polygon and path lines, in m.
LINE_WIDTH: float = 0.005

COLORS = {
    "left": ColorRGBA(r=0.2, g=0.45, b=1.0, a=0.6),
    "right": ColorRGBA(r=1.0, g=0.3, b=0.3, a=0.6),
    "adapted": ColorRGBA(r=1.0, g=0.6, b=0.0, a=0.9),
    "polygon": ColorRGBA(r=1.0, g=0.9, b=0.1, a=1.0),
    "com": ColorRGBA(r=0.1, g=0.8, b=0.2, a=1.0),
    "zmp": ColorRGBA(r=0.9, g=0.2, b=0.9, a=1.0),
}


def _rgba(color: ColorRGBA) -> np.ndarray:
    return np.array([color.r, color.g, color.b, color.a], dtype=np.float32)


# ------------------------------------------------------------------ soles
@dataclass(frozen=True)
class _Template:
    """One marker's CDR bytes for a start at payload offset ``align`` (0 or 4 mod 8) and its variable slots.

    Attributes:
        data: The marker's bytes, padded to a multiple of 4 (where the next marker starts).
        size: Its bytes without that padding (the last marker of a message ends there).
        words: Byte offsets from its start of stamp.sec, stamp.nanosec, id and color r, g, b, a (4 bytes each).
        doubles: Byte offsets from its start of pose.position x, y and pose.orientation z, w.
    """

    data: bytes
    size: int
    words: np.ndarray
    doubles: np.ndarray


def _template(frame: str, ns: str, marker_type: int, action: int, z: float, scale: tuple[float, float, float],
              align: int) -> _Template:
    """The CDR of a ``visualization_msgs/Marker`` (Jazzy) whose variable fields are zero, at ``align``."""
    cdr = CdrLayout()
    cdr.data += bytes(align)
    start = len(cdr.data)
    sec, nanosec = cdr.uint32(), cdr.uint32()  # header.stamp
    cdr.string(frame)
    cdr.string(ns)
    ident = cdr.uint32()
    cdr.uint32(marker_type)
    cdr.uint32(action)
    pose = cdr.doubles(7)  # position x, y, z, orientation x, y, z, w
    scales = cdr.doubles(3)
    color = cdr.floats(4)
    cdr.uint32(), cdr.uint32()  # lifetime
    cdr.boolean()  # frame_locked
    cdr.uint32(), cdr.uint32()  # points[], colors[]
    cdr.string("")  # texture_resource
    cdr.uint32(), cdr.uint32()  # texture: header.stamp
    cdr.string(""), cdr.string("")  # texture: header.frame_id, format
    cdr.uint32()  # texture: data[]
    cdr.uint32()  # uv_coordinates[]
    cdr.string(""), cdr.string("")  # text, mesh_resource
    cdr.string("")  # mesh_file: filename
    cdr.uint32()  # mesh_file: data[]
    cdr.boolean()  # mesh_use_embedded_materials
    size = len(cdr.data) - start
    cdr.align(4)
    struct.pack_into("<d", cdr.data, pose + 16, z)
    struct.pack_into("<3d", cdr.data, scales, *scale)
    if marker_type != Marker.CUBE:
        struct.pack_into("<d", cdr.data, pose + 48, 1.0)  # the identity orientation of the other markers
    return _Template(bytes(cdr.data[start:]), size,
                     np.array([sec, nanosec, ident, color, color + 4, color + 8, color + 12]) - start,
                     np.array([pose, pose + 8, pose + 40, pose + 48]) - start)


def _alignments(templates: dict[int, _Template], count: int, offset: int) -> np.ndarray:
    """Payload offset mod 8 (0 or 4) of each of ``count`` markers of ``templates`` laid out from ``offset``.

    A marker starts 4-aligned, at 0 or 4 mod 8; its pose (doubles, 8-aligned) comes before its last
    double-free fields, so where it ends mod 8 does not depend on where it starts: the markers after the
    first all start at the same alignment.
    """
    first = offset % 8
    return np.concatenate([[first], np.full(max(count - 1, 0), (first + len(templates[first].data)) % 8)])[:count]


def _differs(planned: np.ndarray, adapted: np.ndarray, tolerance: float = ADAPTED_TOLERANCE) -> np.ndarray:
    """:func:`~lipm_mpc_ros.footsteps.adapted_differs` of every footstep: rows x, y, yaw of each (n, 3)."""
    moved = np.hypot(adapted[:, 0] - planned[:, 0], adapted[:, 1] - planned[:, 1]) > tolerance
    turn = np.abs(np.remainder(adapted[:, 2] - planned[:, 2] + math.pi, math.tau) - math.pi)
    return moved | (turn > tolerance)


def _poses(plan: FootstepPlan) -> tuple[np.ndarray, np.ndarray]:
    """x, y, yaw (n, 3) of the footsteps of ``plan`` and whether each is of the left foot (n,)."""
    steps = plan.steps
    poses = np.fromiter((v for s in steps for v in (s.x, s.y, s.yaw)), dtype=float, count=3 * len(steps))
    left = np.fromiter((s.foot == "left" for s in steps), dtype=bool, count=len(steps))
    return poses.reshape(-1, 3), left


class SoleMarkers:
    """``footstep_markers`` serialized with numpy (publish the bytes): ``DELETEALL``, the plan's soles, the adapted
    soles where they differ (see the module docstring).

    The bytes of one marker of each kind (the DELETEALL, a planned sole, an
    adapted sole) are laid out once per geometry for both alignments a marker
    can start at (0 or 4 mod 8 from the payload's start; every double of CDR is
    8-aligned from there); a message is those bytes repeated, then the stamp,
    ids, positions, yaw (the quaternion's z, w) and colours written through
    float64, float32 and uint32 views of it. They deserialize to the
    :class:`~visualization_msgs.msg.MarkerArray` of :func:`sole_markers`.

    Attributes:
        frame: frame_id of the markers.
        drawn: ``(plan, adapted, geometry)`` of the last :meth:`encode` (None before): what the soles show.
    """

    def __init__(self, frame: str) -> None:
        self.frame = frame
        self.drawn: tuple[FootstepPlan | None, FootstepPlan | None, FootGeometry] | None = None
        self._geometry: FootGeometry | None = None
        self._templates: dict[str, dict[int, _Template]] = {}
        self._poses: dict[str, tuple[FootstepPlan, tuple[np.ndarray, np.ndarray]]] = {}

    def _layout(self, geometry: FootGeometry) -> None:
        scale = (geometry.foot_length, geometry.foot_width, SOLE_THICKNESS)
        kinds = {"deleteall": ("", Marker.LINE_STRIP, Marker.DELETEALL, 0.0, (0.0, 0.0, 0.0)),
                 "planned": (PLANNED_NS, Marker.CUBE, Marker.ADD, SOLE_THICKNESS / 2.0, scale),
                 "adapted": (ADAPTED_NS, Marker.CUBE, Marker.ADD, SOLE_THICKNESS * 1.5, scale)}
        self._templates = {kind: {align: _template(self.frame, *spec, align) for align in (0, 4)}
                           for kind, spec in kinds.items()}
        ends = {(align + len(t.data)) % 8 for templates in self._templates.values() for align, t in templates.items()}
        assert len(ends) == 1, ends  # every marker ends at the same alignment (see _alignments)
        self._geometry = geometry

    def _poses_of(self, role: str, plan: FootstepPlan) -> tuple[np.ndarray, np.ndarray]:
        cached = self._poses.get(role)
        if cached is None or cached[0] is not plan:
            cached = self._poses[role] = (plan, _poses(plan))
        return cached[1]

    def encode(self, stamp: Time, geometry: FootGeometry, plan: FootstepPlan | None,
               adapted: FootstepPlan | None = None) -> bytes:
        """The serialized ``footstep_markers`` of ``plan`` (None: the DELETEALL alone, no soles) as adapted.

        Args:
            stamp: Stamp of every marker.
            geometry: Sole size (``foot_length``, ``foot_width``, m).
            plan: The planned footsteps: one sole each (``PLANNED_NS``, id = index).
            adapted: The adapted plan (the same footsteps, possibly moved): an orange sole
                (``ADAPTED_NS``, id = index) where it differs from ``plan``.
        """
        if geometry != self._geometry:
            self._layout(geometry)
        self.drawn = (plan, adapted, geometry)
        ids = np.zeros(0, dtype=np.int64)
        poses, colors = np.zeros((0, 3)), np.zeros((0, 4), dtype=np.float32)
        runs = [("deleteall", 1)]
        if plan is not None:
            planned, left = self._poses_of("plan", plan)
            ids = np.arange(len(planned))
            poses = planned
            colors = np.where(left[:, None], _rgba(COLORS["left"]), _rgba(COLORS["right"]))
            runs.append(("planned", len(planned)))
            if adapted is not None and adapted is not plan:
                moved, _ = self._poses_of("adapted", adapted)
                count = min(len(moved), len(planned))
                differs = np.flatnonzero(_differs(planned[:count], moved[:count]))
                ids = np.concatenate([ids, differs])
                poses = np.concatenate([poses, moved[differs]])
                colors = np.concatenate([colors, np.broadcast_to(_rgba(COLORS["adapted"]), (len(differs), 4))])
                runs.append(("adapted", len(differs)))
        # Lay the markers out: each run repeats its kind's bytes in the alignment pattern of its markers.
        pieces = [CdrLayout.HEADER, struct.pack("<I", 1 + len(ids))]
        offset = 4  # payload offset of the first marker (after the sequence's length)
        starts, words, doubles = [], [], []
        for kind, count in runs:
            templates = self._templates[kind]
            aligns = _alignments(templates, count, offset)
            if not count:
                continue
            zero = aligns == 0
            lengths = np.where(zero, len(templates[0].data), len(templates[4].data))
            starts.append(offset + np.concatenate([[0], np.cumsum(lengths[:-1])]))
            words.append(np.where(zero[:, None], templates[0].words, templates[4].words))
            doubles.append(np.where(zero[:, None], templates[0].doubles, templates[4].doubles))
            pieces.append(_run_bytes(templates, aligns))
            offset += int(lengths.sum())
            last = templates[int(aligns[-1])]
        size = len(CdrLayout.HEADER) + offset - (len(last.data) - last.size)  # no padding after the last marker
        buffer = bytearray(b"".join(pieces))
        buffer += bytes(-(len(buffer) - 4) % 8)
        payload = memoryview(buffer)[4:]
        u32, f32, f64 = (np.frombuffer(payload, dtype=t) for t in ("<u4", "<f4", "<f8"))
        at = np.concatenate(starts)
        word = (at[:, None] + np.concatenate(words)) // 4
        u32[word[:, 0]] = stamp.sec & 0xFFFFFFFF
        u32[word[:, 1]] = stamp.nanosec
        soles = slice(1, None)  # after the DELETEALL (id 0, no pose, no colour)
        u32[word[soles, 2]] = ids
        f32[word[soles, 3:]] = colors
        half = 0.5 * poses[:, 2]
        f64[(at[soles, None] + np.concatenate(doubles)[soles]) // 8] = np.column_stack(
            [poses[:, 0], poses[:, 1], np.sin(half), np.cos(half)])
        return bytes(buffer[:size])


def _run_bytes(templates: dict[int, _Template], aligns: np.ndarray) -> bytes:
    """The bytes of markers of ``templates`` at ``aligns`` (all alike after the first, see :func:`_alignments`)."""
    first = templates[int(aligns[0])].data
    return first + templates[int(aligns[-1])].data * (len(aligns) - 1) if len(aligns) > 1 else first


def sole_markers(frame: str, stamp: Time, geometry: FootGeometry, plan: FootstepPlan | None,
                 adapted: FootstepPlan | None = None) -> MarkerArray:
    """The ``footstep_markers`` message of :meth:`SoleMarkers.encode`, as a MarkerArray."""
    return deserialize_message(SoleMarkers(frame).encode(stamp, geometry, plan, adapted), MarkerArray)


# ---------------------------------------------------- polygon and horizon
def _marker(ns: str, marker_id: int, header: Header, marker_type: int = Marker.LINE_STRIP,
            action: int = Marker.ADD) -> Marker:
    marker = Marker(header=header, ns=ns, id=marker_id, type=marker_type, action=action)
    marker.pose.orientation.w = 1.0
    return marker


def _line(ns: str, header: Header, points: np.ndarray, z: float, color: ColorRGBA, closed: bool = False) -> Marker:
    """A LINE_STRIP through ``points`` (n, 2) at height ``z``; DELETE when there are fewer than 2 points."""
    if len(points) < 2:
        return _marker(ns, 0, header, action=Marker.DELETE)
    marker = _marker(ns, 0, header)
    marker.scale.x = LINE_WIDTH
    marker.color = color
    xy = np.asarray(points, dtype=float).tolist()
    if closed:
        xy.append(xy[0])
    marker.points = [Point(x=x, y=y, z=float(z)) for x, y in xy]
    return marker


def horizon_markers(frame: str, stamp: Time, polygon: SupportPolygon | None = None,
                    predicted_com: np.ndarray | None = None, predicted_zmp: np.ndarray | None = None,
                    com_height: float = 0.0) -> MarkerArray:
    """The ``horizon_markers`` of one tick, in ``frame`` (the world frame).

    Args:
        polygon: The current support polygon (``POLYGON_NS``, id 0; None: DELETE).
        predicted_com: (N, 2) predicted CoM (m), drawn at ``com_height`` (``PREDICTED_COM_NS``, id 0);
            None leaves it as it is.
        predicted_zmp: (N, 2) predicted ZMP (m), on the ground (``PREDICTED_ZMP_NS``).
    """
    header = Header(frame_id=frame, stamp=stamp)
    markers = [_line(POLYGON_NS, header, np.zeros((0, 2)) if polygon is None else polygon.vertices, 0.0,
                     COLORS["polygon"], closed=True)]
    if predicted_com is not None:
        markers.append(_line(PREDICTED_COM_NS, header, predicted_com, com_height, COLORS["com"]))
    if predicted_zmp is not None:
        markers.append(_line(PREDICTED_ZMP_NS, header, predicted_zmp, 0.0, COLORS["zmp"]))
    return MarkerArray(markers=markers)


def footstep_markers(
    frame: str,
    stamp: Time,
    geometry: FootGeometry,
    plan: FootstepPlan | None = None,
    adapted: FootstepPlan | None = None,
    polygon: SupportPolygon | None = None,
    predicted_com: np.ndarray | None = None,
    predicted_zmp: np.ndarray | None = None,
    com_height: float = 0.0,
    replace: bool = False,
    previous_steps: int = 0,
) -> MarkerArray:
    """The soles and the horizon markers of one moment in one array (what ``simulate --bag`` records).

    Args:
        frame, stamp, geometry, plan, adapted: As :meth:`SoleMarkers.encode`; ``plan`` None leaves the
            soles as they are. Without ``replace``, an adapted id that does not differ is sent as ``DELETE``.
        polygon, predicted_com, predicted_zmp, com_height: As :func:`horizon_markers`.
        replace: The plan replaces another one: the array starts with a ``DELETEALL`` (namespace "", all
            markers of the display).
        previous_steps: Without ``replace``, the number of soles drawn before: ids from ``len(plan)`` up to
            it are deleted (a plan that got shorter).

    Returns:
        The MarkerArray (DELETEALL first when ``replace``).
    """
    header = Header(frame_id=frame, stamp=stamp)
    markers: list[Marker] = []
    if replace:
        markers.append(_marker("", 0, header, action=Marker.DELETEALL))
    if plan is not None:
        soles = sole_markers(frame, stamp, geometry, plan, adapted).markers[1:]  # after its DELETEALL
        markers += [m for m in soles if m.ns == PLANNED_NS]
        if not replace:
            markers += [_marker(ns, i, header, Marker.CUBE, Marker.DELETE)
                        for i in range(len(plan), previous_steps) for ns in (PLANNED_NS, ADAPTED_NS)]
        moved = {m.id: m for m in soles if m.ns == ADAPTED_NS}
        if adapted is not None:
            for i in range(min(len(plan), len(adapted))):
                if i in moved:
                    markers.append(moved[i])
                elif not replace:
                    markers.append(_marker(ADAPTED_NS, i, header, Marker.CUBE, Marker.DELETE))
    markers += horizon_markers(frame, stamp, polygon, predicted_com, predicted_zmp, com_height).markers
    return MarkerArray(markers=markers)
