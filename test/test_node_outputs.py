"""The mpc node's outputs and lifecycle at callback level (simulated clock set by hand, exact LIPM robot).

``walking_trajectory`` (the CoM of the MPC's prediction, the feet of
:class:`~lipm_mpc_ros.swing_foot.FeetTrajectory`), ``adapted_footstep_plan``
(published when the plan walked changes, reactive stepping's footsteps
included), ``footstep_markers`` (DELETEALL on a new plan, stable ids) and the
managed-node transitions, driven by :class:`test_node_inputs.Loop` (the
node's callbacks called as the executor would). The same at topic level:
``test/test_integration_trajectory.py``, ``test/test_integration_lifecycle.py``.
"""

from __future__ import annotations

import dataclasses

import math

import numpy as np
import pytest
from lifecycle_msgs.msg import State
from nav_msgs.msg import Odometry, Path
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from test_node_inputs import T0, Loop, rclpy_on_a_private_domain, walk  # noqa: F401 (the fixture)
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from lipm_mpc_ros.exceptions import SettingsError
from lipm_mpc_ros.footsteps import ADAPTED_TOLERANCE, FootstepPlan, adapted_differs, same_walk, walking_plan
from lipm_mpc_ros.ros.markers import ADAPTED_NS, PLANNED_NS, POLYGON_NS, PREDICTED_COM_NS, PREDICTED_ZMP_NS
from lipm_mpc_ros.ros.messages import (
    diagnostic_values,
    odometry_msg,
    path_to_plan,
    seconds_to_stamp,
)
from lipm_mpc_ros.ros.mpc_node import MpcNode
from lipm_mpc_ros.ros.trajectory_messages import read_walking_trajectory
from lipm_mpc_ros.state_prediction import stopping_plan

pytestmark = pytest.mark.ros


def listen(publisher, sink: list) -> None:
    """Record what ``publisher`` publishes, as if it had one subscriber."""
    publisher.publish = sink.append
    publisher.get_subscription_count = lambda: 1


def own_topics(node) -> list[str]:
    """The node's topics but rclpy's own (``/rosout``, ``/parameter_events``, ``/clock``)."""
    names = [p.topic_name for p in node.publishers] + [s.topic_name for s in node.subscriptions]
    return sorted(n for n in names if n not in ("/rosout", "/parameter_events", "/clock"))


@pytest.fixture
def loops():
    made: list[Loop] = []
    yield made
    for loop in made:
        loop.close()


# ------------------------------------------------------------ walking_trajectory
def test_walking_trajectory_carries_the_mpc_prediction_and_the_feet(loops) -> None:
    """Every tick: stamp = tick time, CoM = com_reference then predicted_com exactly, feet on the plan walked."""
    plan = walking_plan(steps=4, turn_per_step=0.2).shifted(T0 + 0.5)
    loop = Loop(plan)
    loops.append(loop)
    node = loop.node
    trajectories, references, predicted = [], [], []
    for publisher in (node._trajectory_pub, node._com_pub, node._predicted_com_pub):
        listen(publisher, trajectories)
    node._com_pub.publish = lambda msg: references.append(deserialize_message(_serialize(msg), Odometry))
    node._predicted_com_pub.publish = lambda msg: predicted.append(deserialize_message(_serialize(msg), Path))
    loop.run(plan.last_touchdown + 1.0)
    assert len(trajectories) == len(references) == len(predicted) > 400
    s = node.controller.settings
    for data, reference, horizon in zip(trajectories, references, predicted):
        msg = deserialize_message(data, MultiDOFJointTrajectory)
        trajectory = read_walking_trajectory(msg)
        assert trajectory.frame == "odom" and trajectory.joint_names == ("com", "left", "right")
        assert len(trajectory.times) == 1 + s.horizon_steps
        com = trajectory.joint("com")
        reference_t = reference.header.stamp.sec + reference.header.stamp.nanosec * 1e-9
        assert trajectory.times[0] == pytest.approx(reference_t, abs=1e-9)
        assert trajectory.stamp == pytest.approx(reference_t - s.control_period, abs=1e-9)
        p, v = reference.pose.pose.position, reference.twist.twist.linear
        assert tuple(trajectory.poses[com, 0, :3]) == (p.x, p.y, p.z)
        assert tuple(trajectory.velocities[com, 0, :2]) == (v.x, v.y)
        assert [tuple(trajectory.poses[com, k + 1, :3]) for k in range(s.horizon_steps)] == [
            (q.pose.position.x, q.pose.position.y, q.pose.position.z) for q in horizon.poses]
    # The feet at the end: standing on the final stance, at rest.
    last = read_walking_trajectory(deserialize_message(trajectories[-1], MultiDOFJointTrajectory))
    for name, step in (("left", plan.steps[-2]), ("right", plan.steps[-1])):
        if step.foot != name:
            step = plan.steps[-1] if plan.steps[-1].foot == name else plan.steps[-2]
        j = last.joint(name)
        assert np.allclose(last.poses[j, :, :3], [step.x, step.y, 0.0], atol=1e-9)
        assert np.allclose(last.velocities[j], 0.0, atol=1e-9)


def _serialize(msg) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(msg)


@pytest.mark.parametrize("overrides", [
    {"sampling_period": 0.01, "horizon_steps": 100},  # = control_period: the next tick is the first sample
    {"method": "preview"},  # its prediction is the next tick only
], ids=["sampling_period=control_period", "preview"])
def test_walking_trajectory_times_strictly_increase(loops, overrides) -> None:
    """Issue 19, item 6: with the next tick equal to the horizon's first sample, every message's point times
    strictly increase (the next tick's point is sent once, first)."""
    plan = walk()
    loop = Loop(plan, overrides=[Parameter(name, value=value) for name, value in overrides.items()])
    loops.append(loop)
    trajectories: list[bytes] = []
    listen(loop.node._trajectory_pub, trajectories)
    loop.run(plan.steps[2].t + 0.2)
    s = loop.node.controller.settings
    assert len(trajectories) > 100
    for data in trajectories:
        msg = deserialize_message(data, MultiDOFJointTrajectory)
        offsets = [p.time_from_start.sec * 10**9 + p.time_from_start.nanosec for p in msg.points]
        assert all(b > a for a, b in zip(offsets, offsets[1:])), offsets[:3]
        assert offsets[0] == round(s.control_period * 1e9)
        assert len(offsets) == (1 if s.method == "preview" else s.horizon_steps)


# ------------------------------------------------------------ adapted_footstep_plan
def test_adapted_footstep_plan_is_published_when_the_plan_walked_changes(loops) -> None:
    """Once per new plan (not every tick), again when a cancel cuts it."""
    plan = walk()
    loop = Loop(plan)
    loops.append(loop)
    loop.run(T0 + 0.05)  # the first state admits the plan (held until then)
    first = len(loop.walked)
    loop.run(plan.steps[3].t + 0.3)
    assert len(loop.walked) == first, "republished without a change"
    assert path_to_plan(loop.walked[-1], "odom", "left", "right", 1000).steps == plan.steps
    t = loop.now()
    loop.send_plan(None)  # cancel mid single support
    cut = stopping_plan(plan, t, 0.1)[0]
    assert len(loop.walked) == first + 1
    assert same_walk(path_to_plan(loop.walked[-1], "odom", "left", "right", 1000), cut)
    loop.run(cut.last_touchdown + 1.0)
    assert len(loop.walked) == first + 1


def test_adapted_footstep_plan_follows_reactive_stepping(loops) -> None:
    """With step_adjustment, a push moves footsteps: the adapted plan is published, the controller's one."""
    plan = walk(steps=8)
    loop = Loop(plan, overrides=[Parameter("step_adjustment", value=True)])
    loops.append(loop)
    trajectories: list[bytes] = []
    listen(loop.node._trajectory_pub, trajectories)
    loop.run(plan.steps[3].t + 0.2)
    published = len(loop.walked)
    loop.robot.state[1] += np.array([0.0, 0.15])  # a lateral push, m/s (0.2: diverges, see the report)
    loop.run(plan.last_touchdown + 2.0)
    adapted = loop.node.controller.adapted_plan
    assert adapted is not None and not same_walk(adapted, plan), "the push moved no footstep"
    assert len(loop.walked) > published
    told = path_to_plan(loop.walked[-1], "odom", "left", "right", 1000)
    assert same_walk(told, adapted)
    # The diagnostics say how far the largest adjustment is.
    _, values = loop.node.report(loop.now())
    moved = max(math.hypot(a.x - p.x, a.y - p.y) for p, a in zip(plan.steps, adapted.steps))
    assert float(values["max_step_adjustment_m"]) == pytest.approx(moved) and moved > 1e-3
    # The feet landed on the adapted footsteps.
    last = read_walking_trajectory(deserialize_message(trajectories[-1], MultiDOFJointTrajectory))
    for step in adapted.steps[-2:]:
        j = last.joint(step.foot)
        assert np.allclose(last.poses[j, 0, :3], [step.x, step.y, 0.0], atol=1e-3)


# ------------------------------------------------------------ footstep_markers, horizon_markers
def soles_of(data: bytes) -> list[tuple[str, int]]:
    array = deserialize_message(data, MarkerArray)
    assert array.markers[0].action == Marker.DELETEALL  # every soles message is the whole picture
    return [(m.ns, m.id) for m in array.markers[1:]]


def test_footstep_markers_are_drawn_when_the_plan_changes_and_the_horizon_every_sampling_period(loops) -> None:
    """Issue 19, item 5: the soles are not rebuilt every 0.1 s; the polygon and the predicted paths are."""
    plan = walk()
    loop = Loop(plan)
    loops.append(loop)
    soles: list[bytes] = []
    horizons: list = []
    listen(loop.node._markers_pub, soles)
    listen(loop.node._horizon_markers_pub, horizons)
    loop.send_plan(plan)  # the plan again: a new plan for the node
    loop.run(plan.steps[2].t)
    assert [soles_of(data) for data in soles] == [[(PLANNED_NS, i) for i in range(len(plan))]]
    t = loop.now()
    loop.run(t + 1.0)
    assert len(soles) == 1, "soles redrawn without a change"
    recent = horizons[-10:]
    assert len(horizons) >= 10 and all([(m.ns, m.id) for m in a.markers] == [
        (POLYGON_NS, 0), (PREDICTED_COM_NS, 0), (PREDICTED_ZMP_NS, 0)] for a in recent)
    stamps = [a.markers[0].header.stamp.sec + a.markers[0].header.stamp.nanosec * 1e-9 for a in recent]
    assert np.allclose(np.diff(stamps), loop.node.controller.settings.sampling_period, atol=0.011)
    t = loop.now()
    loop.send_plan(None)  # a cancel replaces the plan by its cut
    cut = loop.node.controller.plan
    assert len(cut) < len(plan)
    loop.run(t + 0.05)
    assert len(soles) == 2 and soles_of(soles[-1]) == [(PLANNED_NS, i) for i in range(len(cut))]
    loop.run(cut.last_touchdown + 1.0)
    assert len(soles) == 2


def test_footstep_markers_show_the_footsteps_reactive_stepping_moved(loops) -> None:
    plan = walk(steps=8)
    loop = Loop(plan, overrides=[Parameter("step_adjustment", value=True)])
    loops.append(loop)
    soles: list[bytes] = []
    listen(loop.node._markers_pub, soles)
    loop.run(plan.steps[3].t + 0.2)
    assert len(soles) == 1 and all(ns == PLANNED_NS for ns, _ in soles_of(soles[0]))
    loop.robot.state[1] += np.array([0.0, 0.15])  # the push of test_adapted_footstep_plan_follows_reactive_stepping
    loop.run(plan.last_touchdown + 2.0)
    adapted = loop.node.controller.adapted_plan
    moved = [i for i, (p, a) in enumerate(zip(plan.steps, adapted.steps)) if adapted_differs(p, a)]
    assert moved, "the push moved no footstep"
    last = deserialize_message(soles[-1], MarkerArray).markers
    drawn = {m.id: m for m in last if m.ns == ADAPTED_NS}
    assert sorted(drawn) == moved
    for i in moved:  # redrawn once a footstep moved by more than ADAPTED_TOLERANCE from where it is drawn
        assert math.hypot(drawn[i].pose.position.x - adapted.steps[i].x,
                          drawn[i].pose.position.y - adapted.steps[i].y) <= ADAPTED_TOLERANCE
    assert len(soles) <= 1 + (plan.last_touchdown + 2.0 - plan.steps[3].t) / 0.1, "more than one per sampling period"


# ------------------------------------------------------------ lifecycle
def test_lifecycle_transitions_gate_the_commands(loops) -> None:
    """autostart false: unconfigured (parameters settable), configure, activate, deactivate, activate, cleanup."""
    node = MpcNode(parameter_overrides=[Parameter("autostart", value=False), Parameter("use_sim_time", value=True)])
    try:
        clock = node.get_clock()
        import rclpy.time

        def at(t: float) -> None:
            clock.set_ros_time_override(rclpy.time.Time(nanoseconds=round(t * 1e9), clock_type=clock.clock_type))

        at(T0)
        assert node.lifecycle_state == "unconfigured" and node.controller is None
        assert own_topics(node) == ["/diagnostics"]
        status = node.diagnostics.publish().status[0]
        assert status.message.startswith("unconfigured") and diagnostic_values(status)["lifecycle"] == "unconfigured"
        assert node.set_parameters([Parameter("horizon_steps", value=20)])[0].successful  # in any state
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node._state_machine.current_state[0] == State.PRIMARY_STATE_INACTIVE
        assert node.controller.settings.horizon_steps == 20
        jerks: list = []
        node._jerk_pub.publish = jerks.append
        state_callback = next(s.callback for s in node.subscriptions if s.topic_name == "/com_state")

        def period(k: int) -> None:
            at(T0 + 0.01 * k)
            state_callback(odometry_msg(np.zeros(2), np.zeros(2), 0.8, "odom", "com", seconds_to_stamp(T0 + 0.01 * k)))
            node.ticks.on_timer()

        for k in range(1, 6):
            period(k)
        assert jerks == [] and node.diagnostics.publish().status[0].message.startswith("inactive")
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert len(jerks) == 1  # at once, on the newest state
        for k in range(6, 11):
            period(k)
        assert len(jerks) == 6
        assert node.set_parameters([Parameter("zmp_margin", value=0.02)])[0].successful
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        for k in range(11, 16):
            period(k)
        assert len(jerks) == 6
        status = node.diagnostics.publish().status[0]
        assert diagnostic_values(status)["lifecycle"] == "inactive" and "inactive" in status.message
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        for k in range(16, 21):
            period(k)
        assert len(jerks) == 12 and node.controller.settings.zmp_margin == 0.02
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert node.controller is None and own_topics(node) == ["/diagnostics"] and node.ticks is None
        assert node._state_machine.current_state[0] == State.PRIMARY_STATE_UNCONFIGURED
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS  # configurable again
        assert node.trigger_shutdown() == TransitionCallbackReturn.SUCCESS
        assert node._state_machine.current_state[0] == State.PRIMARY_STATE_FINALIZED
        assert node.lifecycle_state == "finalized" and own_topics(node) == ["/diagnostics"]
        assert node.diagnostics.publish().status[0].message.startswith("finalized")
    finally:
        node.destroy_node()


def test_a_failed_configure_says_why_and_stays_unconfigured() -> None:
    node = MpcNode(parameter_overrides=[Parameter("autostart", value=False),
                                        Parameter("sampling_period", value=0.005)])  # below control_period
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert node._state_machine.current_state[0] == State.PRIMARY_STATE_UNCONFIGURED
        assert node.controller is None and own_topics(node) == ["/diagnostics"]
        status = node.diagnostics.publish().status[0]
        assert status.level == b"\x02" and status.message.startswith("unconfigured: configure failed:")
        assert "control_period" in status.message, status.message
        # A set request that makes the parameters valid is accepted; then configure succeeds.
        assert node.set_parameters([Parameter("control_period", value=0.005)])[0].successful
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.controller.settings.control_period == 0.005
    finally:
        node.destroy_node()


def test_autostart_with_an_invalid_configuration_raises() -> None:
    """As before the lifecycle: the process ends with exit code 2 (runtime.run) on this error."""
    with pytest.raises(SettingsError, match="control_period"):
        MpcNode(parameter_overrides=[Parameter("sampling_period", value=0.005)])


# ------------------------------------------------------------ swing feet settings and diagnostics
def test_a_swing_retarget_over_swing_max_speed_is_reported(loops) -> None:
    plan = walk()
    loop = Loop(plan)
    loops.append(loop)
    swing = plan.steps[3]
    loop.run(swing.t - 0.2)  # its foot in the air, 0.2 s before touchdown
    moved = FootstepPlan(plan.steps[:3] + (dataclasses.replace(swing, y=swing.y + 0.5),) + plan.steps[4:])
    loop.node._follow_feet(loop.now(), moved)  # as if reactive stepping moved it by 0.5 m
    values = loop.values()
    assert values["swing_retargets"] == "1" and values["swing_over_speed"] == "1"
    assert float(values["max_retarget_speed_mps"]) > loop.node.controller.settings.swing_max_speed
    assert "swing retarget over swing_max_speed" in loop.status().message


def test_swing_settings_change_live_without_rebuilding_the_mpc(loops) -> None:
    plan = walk()
    loop = Loop(plan)
    loops.append(loop)
    loop.run(plan.steps[2].t)
    solver = loop.node.controller.solver
    for name, value in (("swing_height", 0.08), ("swing_max_speed", 1.0)):
        assert loop.node.set_parameters([Parameter(name, value=value)])[0].successful
    loop.run(plan.steps[2].t + 0.05)
    assert loop.node.controller.solver is solver
    assert (loop.node.feet.swing_height, loop.node.feet.swing_max_speed) == (0.08, 1.0)
    loop.run(plan.last_touchdown + 1.0)
    assert loop.worst <= 1e-3
