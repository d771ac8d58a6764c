"""``walking_trajectory``, ``footstep_markers`` and ``horizon_markers`` at topic level (nodes as processes, lockstep
clock).

While the turning plan (config/plans/turning.yaml) is walked, the test records
every ``walking_trajectory`` (raw, deserialized afterwards), ``com_reference``
and ``footstep_markers``, and checks on the messages what
``test/test_swing_foot.py`` checks in the core: the feet's references C2
across ticks (bounded finite differences of the positions, velocities and
accelerations of the next-tick points), every swing peaking at
``swing_height`` within 1 mm, every touchdown on its footstep within 1 mm at
rest, a stance foot exactly still on its footstep; and that the CoM in it is
the one of ``com_reference`` with the same stamp (exactly). The soles
(``footstep_markers``) are drawn when the plan changes, not every tick, the
polygon and the predicted paths (``horizon_markers``) every sampling period,
and an RViz subscribing after the walk gets both (latched).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from ros_harness import (
    MPC_STATUS,
    REPO,
    check_jerks_finite,
    format_figures,
    publish_walk,
    start_walk_nodes,
    wait_plan_status,
    wait_until_ros_time,
    walk_figures,
)
from test_swing_foot import assert_c2_across_ticks, foot_steps, jerk_bound, stance_step
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from lipm_mpc_ros.footsteps import load_plan
from lipm_mpc_ros.ros.markers import PLANNED_NS, POLYGON_NS, PREDICTED_COM_NS, PREDICTED_ZMP_NS
from lipm_mpc_ros.ros.trajectory_messages import read_walking_trajectory
from lipm_mpc_ros.settings import ControllerSettings

pytestmark = pytest.mark.ros

S = ControllerSettings()
DT, DS, H = S.control_period, S.double_support_duration, S.swing_height
RECORD_DEPTH = 2000  # a whole walk's trajectories may queue while the test node is busy


class RawRecorder:
    """Serialized messages of one topic (kept as bytes: no Python objects to collect while recording)."""

    def __init__(self) -> None:
        self.data: list[bytes] = []
        self._lock = threading.Lock()

    def callback(self, data: bytes) -> None:
        with self._lock:
            self.data.append(data)

    def messages(self, msg_type: type) -> list:
        with self._lock:
            data = list(self.data)
        return [deserialize_message(d, msg_type) for d in data]


def record_raw(ros, topic: str, msg_type: type, qos) -> RawRecorder:
    recorder = RawRecorder()
    ros.node.node.create_subscription(msg_type, topic, recorder.callback, qos, raw=True)
    return recorder


def test_walking_trajectory_while_walking_the_turning_plan(ros):
    qos = QoSProfile(depth=RECORD_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
    trajectories = record_raw(ros, "walking_trajectory", MultiDOFJointTrajectory, qos)
    references = record_raw(ros, "com_reference", Odometry, qos)
    latched = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    markers = record_raw(ros, "footstep_markers", MarkerArray, latched)
    horizons = record_raw(ros, "horizon_markers", MarkerArray, latched)
    setup = start_walk_nodes(ros)
    plan = load_plan(REPO / "config" / "plans" / "turning.yaml")
    absolute = publish_walk(ros, plan, delay=0.5, diagnostics=setup.diagnostics)
    wait_plan_status(ros, setup.diagnostics, lambda s: s.value("plan_status") == "walking", time.monotonic(),
                     timeout=30.0, message="plan_status walking")
    t_end = absolute.last_touchdown + 1.5
    wait_until_ros_time(ros, t_end)
    figures = walk_figures(setup, absolute, absolute.steps[0].t, t_end, DT)
    print(format_figures("turning plan with walking_trajectory", figures))
    assert setup.mpc.alive() and setup.robot.alive()
    check_jerks_finite(setup.jerk)
    assert figures["max_zmp_violation_m"] <= 0.001, figures
    assert figures["foot_jumps"] == 0, figures  # no foot teleported (the robot's physical feet)
    assert setup.diagnostics.latest(MPC_STATUS).value("plan_status") == "finished"

    # The messages of the walk (from the touchdown of the initial stance on), in stamp order.
    walk = [read_walking_trajectory(m) for m in trajectories.messages(MultiDOFJointTrajectory)]
    walk = sorted((w for w in walk if absolute.steps[0].t <= w.stamp <= t_end), key=lambda w: w.stamp)
    assert len(walk) >= 0.95 * (t_end - absolute.steps[0].t) / DT, len(walk)
    first = walk[0]
    assert first.frame == "odom" and first.joint_names == ("com", "left", "right")
    assert all(len(w.times) == 1 + S.horizon_steps for w in walk)
    assert all(w.times[0] == pytest.approx(w.stamp + DT, abs=1e-9) for w in walk)

    # CoM: the very numbers of com_reference (stamped at the next tick, as the trajectory's first point).
    reference = {round(r.header.stamp.sec + r.header.stamp.nanosec * 1e-9, 6): r
                 for r in references.messages(Odometry)}
    matched = 0
    for w in walk:
        r = reference.get(round(w.times[0], 6))
        if r is None:
            continue
        com = w.joint("com")
        p, v = r.pose.pose.position, r.twist.twist.linear
        assert tuple(w.poses[com, 0, :3]) == (p.x, p.y, p.z), w.stamp
        assert tuple(w.velocities[com, 0, :2]) == (v.x, v.y), w.stamp
        matched += 1
    assert matched >= 0.95 * len(walk), (matched, len(walk))

    # Feet: the next-tick points of consecutive messages, one control period apart.
    times = np.array([w.times[0] for w in walk])
    for name in ("left", "right"):
        j = first.joint(name)
        values = np.stack([np.stack([w.poses[j, 0], w.velocities[j, 0], w.accelerations[j, 0]], axis=-1)
                           for w in walk])  # (n, 4 channels, 3 derivatives)
        consecutive = np.flatnonzero(np.isclose(np.diff(times), DT, atol=1e-6))
        runs = np.split(consecutive, np.flatnonzero(np.diff(consecutive) > 1) + 1)
        checked = 0
        for run in runs:
            if len(run):
                indices = np.append(run, run[-1] + 1)
                assert_c2_across_ticks(values[indices], jerk_bound(absolute, H) * 1.001)
                checked += len(run)
        assert checked >= 0.95 * len(walk), checked
        # A stance foot stands still on its footstep (exactly, but within a nanosecond of a touchdown: the
        # stamps carry nanoseconds, the end of the swing polynomial is within 1e-9 of it there).
        for k, t in enumerate(times):
            i = stance_step(absolute, name, t)
            if i is not None:
                s = absolute.steps[i]
                assert np.allclose(values[k, :3, 0], [s.x, s.y, 0.0], rtol=0.0, atol=1e-9), (name, t)
                assert np.allclose(values[k, :, 1:], 0.0, rtol=0.0, atol=1e-6), (name, t)
        for i in foot_steps(absolute, name)[1:]:
            step, lift = absolute.steps[i], absolute.steps[i - 1].t + DS
            inside = (times > lift) & (times < step.t)
            assert inside.sum() >= 0.9 * (step.t - lift) / DT, (name, i)
            assert H - 1e-3 <= values[inside, 2, 0].max() <= H + 1e-9, (name, i)  # the apex
            before = np.flatnonzero(times < step.t)[-1]  # the last tick of the swing: landing, nearly at rest
            assert np.hypot(*(values[before, :2, 0] - [step.x, step.y])) < 1e-3, (name, i)
            assert abs(values[before, 2, 0]) < 1e-3 and np.linalg.norm(values[before, :3, 1]) < 0.05, (name, i)
            after = np.flatnonzero(times >= step.t)[0]  # touched down: on the footstep, at rest
            assert np.hypot(*(values[after, :2, 0] - [step.x, step.y])) < 1e-3, (name, i)
            assert np.linalg.norm(values[after, :3, 1]) < 1e-3, (name, i)

    # footstep_markers: the plan's soles (DELETEALL first on the new plan), one per footstep, in place.
    arrays = markers.messages(MarkerArray)
    replaced = [a for a in arrays if a.markers and a.markers[0].action == Marker.DELETEALL]
    assert replaced, "no footstep_markers replacing the plan"
    final = [a for a in arrays if sum(m.ns == PLANNED_NS for m in a.markers) == len(absolute)]
    assert final, [sum(m.ns == PLANNED_NS for m in a.markers) for a in arrays]
    soles = sorted((m for m in final[-1].markers if m.ns == PLANNED_NS), key=lambda m: m.id)
    assert [m.id for m in soles] == list(range(len(absolute)))
    assert all(m.action == Marker.ADD and m.type == Marker.CUBE and m.header.frame_id == "odom" for m in soles)
    assert np.allclose([(m.pose.position.x, m.pose.position.y) for m in soles],
                       [(s.x, s.y) for s in absolute.steps], atol=1e-9)
    assert all(a.markers[0].action == Marker.DELETEALL for a in arrays)  # each one the whole picture
    print(f"footstep_markers: {len(arrays)} messages in the walk, {len(arrays[-1].markers)} markers in the last")
    assert len(arrays) <= 4, f"{len(arrays)} footstep_markers for one plan: the soles are redrawn without a change"
    # horizon_markers: the polygon and the predicted paths, every sampling period of the walk.
    paths = [a for a in horizons.messages(MarkerArray) if a.markers
             and absolute.steps[0].t <= a.markers[0].header.stamp.sec + a.markers[0].header.stamp.nanosec * 1e-9]
    assert len(paths) >= 0.9 * (t_end - absolute.steps[0].t) / S.sampling_period, len(paths)
    assert all([m.ns for m in a.markers] == [POLYGON_NS, PREDICTED_COM_NS, PREDICTED_ZMP_NS] for a in paths)
    assert all(len(a.markers[1].points) == S.horizon_steps for a in paths)
    # An RViz started now still sees everything: the last soles and the last horizon (latched).
    late_soles = record_raw(ros, "footstep_markers", MarkerArray, latched)
    late_horizon = record_raw(ros, "horizon_markers", MarkerArray, latched)
    ros.wait_for(lambda: late_soles.data and late_horizon.data, 10.0, "the latched markers for a late subscriber")
    last_soles = late_soles.messages(MarkerArray)[0].markers
    assert sum(m.ns == PLANNED_NS for m in last_soles) == len(absolute)
    assert [m.ns for m in late_horizon.messages(MarkerArray)[0].markers] == [
        POLYGON_NS, PREDICTED_COM_NS, PREDICTED_ZMP_NS]
