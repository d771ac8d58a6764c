"""RViz markers of a walk (issue 15): stable ids, one sole per footstep, DELETEALL on a new plan; issue 19 item 5:
``footstep_markers`` (the soles, written into the serialized message with numpy) apart from ``horizon_markers``
(polygon and predicted paths, every tick), the soles' bytes the very message the Marker objects make."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, adapted_differs, walking_plan
from lipm_mpc_ros.ros.markers import (
    ADAPTED_NS,
    COLORS,
    PLANNED_NS,
    POLYGON_NS,
    PREDICTED_COM_NS,
    PREDICTED_ZMP_NS,
    SOLE_THICKNESS,
    SoleMarkers,
    footstep_markers,
    horizon_markers,
    sole_markers,
)
from lipm_mpc_ros.ros.messages import quaternion_from_yaw
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.timeline import FootGeometry

FRAME = "odom"


def keys(array, action=Marker.ADD) -> list[tuple[str, int]]:
    return [(m.ns, m.id) for m in array.markers if m.action == action]


def walk_markers(plan: FootstepPlan, times, adapted: FootstepPlan | None = None, replace_first: bool = True):
    """The markers of ``plan`` at each of ``times``, from the controller's own solves (what the node has)."""
    controller = WalkingController(ControllerSettings())
    controller.set_plan(plan)
    com = (plan.steps[0].position + plan.steps[1].position) / 2.0
    out = []
    for i, t in enumerate(times):
        solution = controller.step(t, com, np.zeros(2), com)
        out.append(footstep_markers(FRAME, Time(sec=int(t)), controller.geometry(), plan=plan, adapted=adapted,
                                    polygon=controller.timeline.support_polygon(t),
                                    predicted_com=solution.states[:, 0, :], predicted_zmp=solution.zmp,
                                    com_height=controller.settings.com_height, replace=replace_first and i == 0))
    return out


def test_one_sole_per_footstep_in_the_world_frame():
    plan = walking_plan(steps=4)
    (array,) = walk_markers(plan, [0.0])
    soles = [m for m in array.markers if m.ns == PLANNED_NS]
    assert [m.id for m in soles] == list(range(len(plan)))
    assert all(m.type == Marker.CUBE and m.action == Marker.ADD for m in soles)
    for marker, step in zip(soles, plan.steps):
        assert (marker.pose.position.x, marker.pose.position.y) == (step.x, step.y)
        yaw = 2.0 * math.atan2(marker.pose.orientation.z, marker.pose.orientation.w)
        assert math.isclose(yaw, step.yaw, abs_tol=1e-12)
        assert marker.scale.x == ControllerSettings().foot_length and marker.scale.y == ControllerSettings().foot_width
    assert {m.header.frame_id for m in array.markers} == {FRAME}
    left, right = (m for m in soles[:2])
    assert (left.color.r, left.color.b) != (right.color.r, right.color.b)  # the feet are told apart


def test_ids_are_stable_across_ticks():
    plan = walking_plan(steps=4)
    arrays = walk_markers(plan, np.arange(0.0, 2.0, 0.1))
    later = [keys(a) for a in arrays[1:]]
    assert all(k == later[0] for k in later)
    assert set(later[0]) == {(PLANNED_NS, i) for i in range(len(plan))} | {
        (POLYGON_NS, 0), (PREDICTED_COM_NS, 0), (PREDICTED_ZMP_NS, 0)}
    assert keys(arrays[0]) == later[0]  # the first array adds the same markers, after its DELETEALL
    assert all(not keys(a, Marker.DELETEALL) for a in arrays[1:])
    # The polygon and the paths move with the walk: same ids, new points.
    polygons = [next(m for m in a.markers if m.ns == POLYGON_NS) for a in arrays]
    assert len({tuple((p.x, p.y) for p in m.points) for m in polygons}) > 1
    com = next(m for m in arrays[5].markers if m.ns == PREDICTED_COM_NS)
    assert len(com.points) == ControllerSettings().horizon_steps
    assert {p.z for p in com.points} == {ControllerSettings().com_height}


def test_deleteall_first_when_a_plan_is_replaced():
    first, second = walking_plan(steps=6), walking_plan(steps=2, step_length=0.1)
    (replaced,) = walk_markers(second, [0.0])
    assert replaced.markers[0].action == Marker.DELETEALL and replaced.markers[0].ns == ""
    assert sum(m.action == Marker.DELETEALL for m in replaced.markers) == 1
    assert keys(replaced) == [(PLANNED_NS, i) for i in range(len(second))] + [
        (POLYGON_NS, 0), (PREDICTED_COM_NS, 0), (PREDICTED_ZMP_NS, 0)]
    (kept,) = walk_markers(first, [0.0], replace_first=False)
    assert not keys(kept, Marker.DELETEALL)


def test_a_shorter_plan_without_replace_deletes_the_extra_soles():
    plan = walking_plan(steps=2)
    controller = WalkingController(ControllerSettings())
    array = footstep_markers(FRAME, Time(), controller.geometry(), plan=plan, previous_steps=len(plan) + 3)
    assert {(ns, i) for ns, i in keys(array, Marker.DELETE) if ns == PLANNED_NS} == {
        (PLANNED_NS, i) for i in range(len(plan), len(plan) + 3)}


def test_adapted_soles_where_they_differ_in_another_colour():
    plan = walking_plan(steps=4)
    moved = list(plan.steps)
    step = moved[3]
    moved[3] = Footstep(step.foot, step.x + 0.05, step.y - 0.02, step.yaw, step.t)
    adapted = FootstepPlan(tuple(moved))
    (array,) = walk_markers(plan, [0.0], adapted=adapted, replace_first=False)
    added = [m for m in array.markers if m.ns == ADAPTED_NS and m.action == Marker.ADD]
    assert [m.id for m in added] == [3]
    assert (added[0].pose.position.x, added[0].pose.position.y) == (step.x + 0.05, step.y - 0.02)
    planned = next(m for m in array.markers if m.ns == PLANNED_NS and m.id == 3)
    assert (added[0].color.r, added[0].color.g, added[0].color.b) != (planned.color.r, planned.color.g, planned.color.b)
    # Where the adapted footstep equals the planned one, its adapted marker (if any was drawn) is deleted.
    assert {m.id for m in array.markers if m.ns == ADAPTED_NS and m.action == Marker.DELETE} == {0, 1, 2, 4, 5}


def test_no_support_polygon_deletes_its_marker():
    controller = WalkingController(ControllerSettings())
    array = footstep_markers(FRAME, Time(), controller.geometry(), polygon=None)
    assert keys(array, Marker.DELETE) == [(POLYGON_NS, 0)] and not keys(array)


def test_rviz_config_has_a_display_for_every_topic_the_node_publishes():
    """config/lipm_mpc.rviz: fixed frame = world_frame, one display of the right class per topic, QoS that matches."""
    from pathlib import Path

    import yaml

    from lipm_mpc_ros.ros.messages import FrameSettings

    repo = Path(__file__).resolve().parents[1]
    config = yaml.safe_load((repo / "config" / "lipm_mpc.rviz").read_text())
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == FrameSettings().world_frame
    displays = {d["Topic"]["Value"]: d for d in manager["Displays"] if "Topic" in d}
    expected = {
        "/footstep_markers": "MarkerArray", "/horizon_markers": "MarkerArray", "/predicted_com": "Path",
        "/predicted_zmp": "Path",
        "/support_polygon": "Polygon", "/zmp_reference": "PointStamped", "/com_reference": "Odometry",
        "/com_state": "Odometry", "/footstep_plan": "Path", "/adapted_footstep_plan": "Path",
    }
    assert {topic: displays[topic]["Class"] for topic in expected if topic in displays} == {
        topic: f"rviz_default_plugins/{kind}" for topic, kind in expected.items()}
    for topic, display in displays.items():
        assert display["Topic"]["Reliability Policy"] == "Reliable", topic  # the nodes publish reliable
    for topic in ("/footstep_markers", "/horizon_markers"):
        assert displays[topic]["Topic"]["Durability Policy"] == "Transient Local", topic  # latched
    assert set(displays["/footstep_markers"]["Namespaces"]) == {PLANNED_NS, ADAPTED_NS}
    assert set(displays["/horizon_markers"]["Namespaces"]) == {POLYGON_NS, PREDICTED_COM_NS, PREDICTED_ZMP_NS}
    assert "glob('config/*.rviz')" in (repo / "setup.py").read_text()  # installed to share/lipm_mpc_ros/config


# ------------------------------------------------------------ footstep_markers: the soles' bytes
def objects(frame: str, stamp: Time, geometry: FootGeometry, plan: FootstepPlan | None,
            adapted: FootstepPlan | None) -> MarkerArray:
    """The soles as Marker objects, field by field (what the node published before issue 19), through rclpy."""
    header = Header(frame_id=frame, stamp=stamp)

    def marker(ns: str, i: int, kind: int, action: int = Marker.ADD) -> Marker:
        m = Marker(header=header, ns=ns, id=i, type=kind, action=action)
        m.pose.orientation.w = 1.0
        return m

    def sole(ns: str, i: int, step: Footstep, color, lift: float = 0.0) -> Marker:
        m = marker(ns, i, Marker.CUBE)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = step.x, step.y, SOLE_THICKNESS / 2.0 + lift
        m.pose.orientation = quaternion_from_yaw(step.yaw)
        m.scale.x, m.scale.y, m.scale.z = geometry.foot_length, geometry.foot_width, SOLE_THICKNESS
        m.color = color
        return m

    markers = [marker("", 0, Marker.LINE_STRIP, Marker.DELETEALL)]
    if plan is not None:
        markers += [sole(PLANNED_NS, i, step, COLORS[step.foot]) for i, step in enumerate(plan.steps)]
        if adapted is not None:
            markers += [sole(ADAPTED_NS, i, moved, COLORS["adapted"], SOLE_THICKNESS)
                        for i, (step, moved) in enumerate(zip(plan.steps, adapted.steps))
                        if adapted_differs(step, moved)]
    return deserialize_message(serialize_message(MarkerArray(markers=markers)), MarkerArray)  # colours as float32


def moved(plan: FootstepPlan, which: list[int], by: float = 0.05, turn: float = 0.0) -> FootstepPlan:
    steps = list(plan.steps)
    for i in which:
        s = steps[i]
        steps[i] = Footstep(s.foot, s.x + by, s.y - by / 2, s.yaw + turn, s.t)
    return FootstepPlan(tuple(steps))


FRAMES = st.text(st.characters(min_codepoint=97, max_codepoint=122), min_size=1, max_size=12)


@settings(max_examples=60, deadline=None)
@given(frame=FRAMES, steps=st.integers(0, 40), moved_every=st.integers(0, 4), sec=st.integers(0, 2**31 - 1),
       nanosec=st.integers(0, 999_999_999), length=st.floats(0.05, 0.4), turn=st.floats(-0.5, 0.5))
def test_sole_bytes_are_the_marker_objects(frame, steps, moved_every, sec, nanosec, length, turn):
    """Any frame id length (CDR alignment: a marker starts at 0 or 4 mod 8), any number of soles and of adapted
    ones, any stamp: the encoder's bytes deserialize to the Marker objects, as long as rclpy's serialization."""
    plan = walking_plan(steps=steps, turn_per_step=turn) if steps else None
    adapted = None
    if plan is not None and moved_every:
        adapted = moved(plan, list(range(2, len(plan), moved_every)), turn=0.01 * moved_every)
    geometry = FootGeometry(foot_length=length, foot_width=length / 2)
    stamp = Time(sec=sec, nanosec=nanosec)
    expected = objects(frame, stamp, geometry, plan, adapted)
    encoder = SoleMarkers(frame)
    for _ in range(2):  # a second message of the same encoder (its templates and pose caches reused)
        data = encoder.encode(stamp, geometry, plan, adapted)
        assert deserialize_message(data, MarkerArray) == expected
        assert len(data) == len(serialize_message(expected))
    assert encoder.drawn == (plan, adapted, geometry)


def test_every_soles_message_is_the_whole_picture():
    """DELETEALL first (a replaced plan leaves nothing behind, a late RViz gets all from the last message),
    then the planned soles (ids = index) and the adapted ones where they differ (orange, above)."""
    plan = walking_plan(steps=6)
    adapted = moved(plan, [3], by=0.05)
    array = sole_markers(FRAME, Time(sec=3), FootGeometry(), plan, adapted)
    assert [(m.ns, m.action) for m in array.markers[:1]] == [("", Marker.DELETEALL)]
    assert keys(array) == [(PLANNED_NS, i) for i in range(len(plan))] + [(ADAPTED_NS, 3)]
    orange = array.markers[-1]
    assert (orange.pose.position.x, orange.pose.position.z) == (plan.steps[3].x + 0.05, 1.5 * SOLE_THICKNESS)
    assert keys(sole_markers(FRAME, Time(), FootGeometry(), None)) == []  # no plan: the DELETEALL alone
    assert keys(sole_markers(FRAME, Time(), FootGeometry(), plan, plan)) == [(PLANNED_NS, i) for i in range(len(plan))]


@pytest.mark.parametrize("turn", [1e-4, 0.002, 2 * math.pi + 0.0005, -2 * math.pi + 0.003])
def test_adapted_soles_differ_as_adapted_differs(turn):
    plan = walking_plan(steps=4)
    adapted = moved(plan, [2, 4], by=0.0, turn=turn)
    drawn = {i for ns, i in keys(sole_markers(FRAME, Time(), FootGeometry(), plan, adapted)) if ns == ADAPTED_NS}
    assert drawn == {i for i, (a, b) in enumerate(zip(plan.steps, adapted.steps)) if adapted_differs(a, b)}


# ------------------------------------------------------------ horizon_markers
def test_horizon_markers_are_the_polygon_and_the_predicted_paths():
    plan = walking_plan(steps=4)
    controller = WalkingController(ControllerSettings())
    controller.set_plan(plan)
    com = (plan.steps[0].position + plan.steps[1].position) / 2.0
    solution = controller.step(0.5, com, np.zeros(2), com)
    array = horizon_markers(FRAME, Time(sec=1), controller.timeline.support_polygon(0.5),
                            solution.states[:, 0, :], solution.zmp, 0.8)
    assert keys(array) == [(POLYGON_NS, 0), (PREDICTED_COM_NS, 0), (PREDICTED_ZMP_NS, 0)]
    assert not any(m.ns in (PLANNED_NS, ADAPTED_NS) or m.action == Marker.DELETEALL for m in array.markers)
    polygon, path, zmp = array.markers
    assert (polygon.points[0].x, polygon.points[0].y) == (polygon.points[-1].x, polygon.points[-1].y)  # closed
    assert [(p.x, p.y, p.z) for p in path.points] == [(x, y, 0.8) for x, y in solution.states[:, 0, :].tolist()]
    assert [(p.x, p.y, p.z) for p in zmp.points] == [(x, y, 0.0) for x, y in solution.zmp.tolist()]
    assert keys(horizon_markers(FRAME, Time(), None), Marker.DELETE) == [(POLYGON_NS, 0)]
