"""RViz markers of a walk (issue 15): stable ids, one sole per footstep, DELETEALL on a new plan."""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from visualization_msgs.msg import Marker

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, walking_plan
from lipm_mpc_ros.ros.markers import ADAPTED_NS, PLANNED_NS, POLYGON_NS, PREDICTED_COM_NS, PREDICTED_ZMP_NS, \
    footstep_markers
from lipm_mpc_ros.settings import ControllerSettings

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
        "/footstep_markers": "MarkerArray", "/predicted_com": "Path", "/predicted_zmp": "Path",
        "/support_polygon": "Polygon", "/zmp_reference": "PointStamped", "/com_reference": "Odometry",
        "/com_state": "Odometry", "/footstep_plan": "Path", "/adapted_footstep_plan": "Path",
    }
    assert {topic: displays[topic]["Class"] for topic in expected if topic in displays} == {
        topic: f"rviz_default_plugins/{kind}" for topic, kind in expected.items()}
    for topic, display in displays.items():
        assert display["Topic"]["Reliability Policy"] == "Reliable", topic  # the nodes publish reliable
    assert displays["/footstep_markers"]["Topic"]["Durability Policy"] == "Transient Local"  # latched
    assert set(displays["/footstep_markers"]["Namespaces"]) == {
        PLANNED_NS, ADAPTED_NS, POLYGON_NS, PREDICTED_COM_NS, PREDICTED_ZMP_NS}
    assert "glob('config/*.rviz')" in (repo / "setup.py").read_text()  # installed to share/lipm_mpc_ros/config
