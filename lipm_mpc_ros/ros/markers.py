"""RViz markers of a walk: ``footstep_markers`` (``visualization_msgs/MarkerArray``).

:func:`footstep_markers` is a pure function of what the controller has —
the plan, the adapted plan, the support polygon now, the predicted CoM and
ZMP over the horizon — to one MarkerArray in the world frame. Markers are
replaced in RViz, never accumulated: every marker has a stable namespace and
id (:data:`PLANNED_NS` / :data:`ADAPTED_NS` with the footstep's index in the
plan, one id 0 for the polygon and each path), a marker that is no longer
wanted is sent with ``DELETE``, and a replaced plan (``replace=True``) starts
the array with one ``DELETEALL`` so that no sole of the previous plan stays.

Soles are flat ``CUBE`` markers (``foot_length`` × ``foot_width``, 1 cm
thick) at the sole centre, turned by the footstep's yaw, coloured by foot;
adapted soles (where the adapted plan moves a footstep by more than
:data:`ADAPTED_TOLERANCE`) are orange, drawn just above the planned one. The
support polygon and the predicted paths are ``LINE_STRIP`` markers (the
polygon closed, the CoM path at the CoM height).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from ..footsteps import Footstep, FootstepPlan, adapted_differs
from ..support_polygon import SupportPolygon
from ..timeline import FootGeometry
from .messages import quaternion_from_yaw

#: Namespaces (ids: the footstep's index in the plan; 0 for the single markers).
PLANNED_NS = "planned_soles"
ADAPTED_NS = "adapted_soles"
POLYGON_NS = "support_polygon"
PREDICTED_COM_NS = "predicted_com"
PREDICTED_ZMP_NS = "predicted_zmp"

#: An adapted footstep farther than this from the planned one (m, or rad of yaw) is drawn.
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


def _marker(ns: str, marker_id: int, header: Header, marker_type: int = Marker.LINE_STRIP,
            action: int = Marker.ADD) -> Marker:
    marker = Marker(header=header, ns=ns, id=marker_id, type=marker_type, action=action)
    marker.pose.orientation.w = 1.0
    return marker


def _sole(ns: str, index: int, step: Footstep, geometry: FootGeometry, header: Header, color: ColorRGBA,
          lift: float = 0.0) -> Marker:
    marker = _marker(ns, index, header, Marker.CUBE)
    marker.pose.position.x, marker.pose.position.y = float(step.x), float(step.y)
    marker.pose.position.z = SOLE_THICKNESS / 2.0 + lift
    marker.pose.orientation = quaternion_from_yaw(step.yaw)
    marker.scale.x, marker.scale.y, marker.scale.z = geometry.foot_length, geometry.foot_width, SOLE_THICKNESS
    marker.color = color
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
    """The ``footstep_markers`` of one moment, in ``frame`` (the world frame).

    Args:
        frame: frame_id of every marker.
        stamp: Their stamp.
        geometry: Sole size (``foot_length``, ``foot_width``, m).
        plan: The planned footsteps: one sole each (``PLANNED_NS``, id = index).
            None leaves the soles as they are.
        adapted: The adapted plan (same footsteps, possibly moved): an orange
            sole (``ADAPTED_NS``, id = index) where it differs from ``plan``,
            ``DELETE`` of that id where it does not. Needs ``plan``.
        polygon: The current support polygon (``POLYGON_NS``, id 0; None: DELETE).
        predicted_com: (N, 2) predicted CoM (m), drawn at ``com_height``
            (``PREDICTED_COM_NS``, id 0); None leaves it as it is.
        predicted_zmp: (N, 2) predicted ZMP (m), on the ground (``PREDICTED_ZMP_NS``).
        replace: The plan replaces another one: the array starts with a
            ``DELETEALL`` (namespace "", all markers of the display).
        previous_steps: Without ``replace``, the number of soles drawn before:
            ids from ``len(plan)`` up to it are deleted (a plan that got shorter).

    Returns:
        The MarkerArray (DELETEALL first when ``replace``).
    """
    header = Header(frame_id=frame, stamp=stamp)
    markers: list[Marker] = []
    if replace:
        markers.append(_marker("", 0, header, action=Marker.DELETEALL))
    if plan is not None:
        steps: Sequence[Footstep] = plan.steps
        markers += [_sole(PLANNED_NS, i, step, geometry, header, COLORS[step.foot]) for i, step in enumerate(steps)]
        if not replace:
            markers += [_marker(ns, i, header, Marker.CUBE, Marker.DELETE)
                        for i in range(len(steps), previous_steps) for ns in (PLANNED_NS, ADAPTED_NS)]
        if adapted is not None:
            for i, (step, moved) in enumerate(zip(steps, adapted.steps)):
                if adapted_differs(step, moved):
                    markers.append(_sole(ADAPTED_NS, i, moved, geometry, header, COLORS["adapted"],
                                         lift=SOLE_THICKNESS))
                elif not replace:
                    markers.append(_marker(ADAPTED_NS, i, header, Marker.CUBE, Marker.DELETE))
    markers.append(_line(POLYGON_NS, header, np.zeros((0, 2)) if polygon is None else polygon.vertices, 0.0,
                         COLORS["polygon"], closed=True))
    if predicted_com is not None:
        markers.append(_line(PREDICTED_COM_NS, header, predicted_com, com_height, COLORS["com"]))
    if predicted_zmp is not None:
        markers.append(_line(PREDICTED_ZMP_NS, header, predicted_zmp, 0.0, COLORS["zmp"]))
    return MarkerArray(markers=markers)
