"""``humanoid_sim_node`` alone (issue 23): its measurements, bad input, and its stand-ins for the MPC and the feet.

The node runs as a process without an mpc node: its lockstep steps on ``lockstep_timeout`` (a few
hundredths of a second of wall time each), the body balancing on its own. What the tests judge never
depends on how many steps the machine's load lets pass, nor on every message reaching the test (a
publisher keeps only its last 10 for a reader that lags).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PointStamped, PoseArray, Transform, Twist, Vector3Stamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock as ClockMsg
from ros_harness import RECORD_QOS, WARN, set_stamp, stamp_seconds
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from lipm_mpc_ros.ros.fake_robot_node import FeetCommand
from lipm_mpc_ros.ros.humanoid_sim_node import HumanoidSimSettings, TopicFeet, TopicMpc, mpc_parameters
from lipm_mpc_ros.support_polygon import double_support, sole

MODULE = "lipm_mpc_ros.ros.humanoid_sim_node"
NAME = "humanoid_sim"
STATUS = "/humanoid_sim: balance"


# ------------------------------------------------------------------ no ROS
def test_the_mpc_node_parameters_of_a_robot_come_from_its_preset():
    """The mpc node plans from its own reference pulled towards the body's com_state (reference_blend)."""
    assert {"com_height": 0.66, "foot_length": 0.1752, "foot_width": 0.075, "zmp_margin": 0.015,
            "swing_height": 0.04, "reference_blend": 5.0}.items() <= mpc_parameters("g1").items()
    assert mpc_parameters("talos")["reference_blend"] == 5.0
    assert HumanoidSimSettings().robot == "g1"


def test_the_own_balance_targets_the_middle_of_the_soles_not_a_vertex_mean_pulled_by_inner_corners():
    """The hull of two soles a few µrad apart in yaw keeps two inner corners on one edge: its centroid is the
    area's, in the middle of the soles (the mean of its vertices was 3.5 cm off on G1)."""
    left, right = sole(0.0, 0.1, 1e-4, 0.208, 0.075), sole(0.0, -0.1, -1e-4, 0.208, 0.075)
    hull = double_support(left, right)
    assert len(hull.vertices) > 4
    assert abs(hull.vertices.mean(axis=0)[0]) > 0.03
    np.testing.assert_allclose(hull.centroid, [0.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(left.centroid, [0.0, 0.1], atol=1e-9)


def test_topic_mpc_tracks_the_trajectory_reference_and_eases_a_takeover_in_at_the_blend_rate():
    """The stabilizer's reference is the walking_trajectory's CoM at the next tick (the mpc node's own reference);
    when it takes over from the body's own (1 mm away here) the difference fades at reference_blend, no jump; alone,
    the own reference is pulled towards the measured CoM at that rate (the core's pull)."""
    from lipm_mpc_ros.footsteps import Footstep, FootstepPlan
    from lipm_mpc_ros.model import LipmModel

    dt, rate = 0.01, 5.0
    stance = FootstepPlan((Footstep("right", 0.0, -0.1, 0.0, 0.0), Footstep("left", 0.0, 0.1, 0.0, 0.0)))
    mpc = TopicMpc(stance, LipmModel(0.66), HumanoidSimSettings(), np.zeros((3, 2)), rate, dt)
    measured = np.array([0.001, 0.0])
    # Alone (no command yet): the own reference is pulled 1 - exp(-rate dt) of the way to the measured CoM.
    mpc.step(0.0, measured, np.zeros(2))
    assert mpc.balancing
    first = mpc.reference_at(dt)
    assert first[0, 0] == pytest.approx(0.001 * (1.0 - math.exp(-rate * dt)), rel=0.05)
    # Commanded: the trajectory's CoM sample at the next tick, plus the takeover's difference easing out.
    references = []
    for k in range(1, 40):
        t = k * dt
        mpc.command(t, np.zeros(2))
        trajectory = np.zeros((2, 3, 2))
        trajectory[:, 0, 0] = 0.001  # the mpc node's reference: at the measured CoM
        mpc.take_com(t, np.array([t + dt, t + 0.1]), trajectory)
        mpc.step(t, measured, np.zeros(2))
        assert not mpc.balancing
        references.append(mpc.reference_at(t + dt)[0, 0])
    steps = np.diff(np.concatenate([[first[0, 0]], references]))
    assert np.max(np.abs(steps)) < 0.1 * 0.001  # no jump of the IK's target
    assert references[-1] == pytest.approx(0.001, abs=0.001 * math.exp(-rate * 0.3))
    gaps = 0.001 - np.array(references)
    np.testing.assert_allclose(gaps[1:] / gaps[:-1], math.exp(-rate * dt), rtol=1e-6)
    # A tick without its trajectory: the reference goes on from its own state with the command's jerk.
    t = 40 * dt
    mpc.command(t, np.array([1.0, 0.0]))
    mpc.step(t, measured, np.zeros(2))
    np.testing.assert_allclose(mpc.reference_at(t + dt)[0, 0], references[-1] + dt ** 3 / 6.0, rtol=1e-9)


def feet_command(times, left_x, left_z) -> FeetCommand:
    """A trajectory of the left foot along x (z its height), the right foot still at (0, -0.1)."""
    n = len(times)
    poses = np.zeros((2, n, 4))
    poses[0, :, 0], poses[0, :, 1], poses[0, :, 2] = left_x, 0.1, left_z
    poses[1, :, 1] = -0.1
    return FeetCommand(0.0, 0, "odom", np.asarray(times, dtype=float), poses, np.zeros((2, n, 4)),
                       np.zeros((2, n, 4)))


def test_topic_feet_sample_the_trajectory_and_hold_what_is_down_once_stale():
    standing = np.array([[0.0, 0.1, 0.0, 0.0], [0.0, -0.1, 0.0, 0.0]])
    feet = TopicFeet(standing, 0.01)
    # The left foot lifts off at 0.01 s, lands at 0.3 m at 0.03 s, lifts off again at 0.05 s.
    feet.take(0.0, feet_command([0.01, 0.02, 0.03, 0.04, 0.05], [0.0, 0.1, 0.3, 0.3, 0.35],
                                [0.0, 0.02, 0.0, 0.0, 0.01]))
    assert not feet.sample(np.array([0.0])).left.swinging[0]  # its reference at 0.01 s: where it stands
    assert feet.sample_values(np.array([0.01]))[0, 0, 0, 0] == 0.0
    feet.advance()
    assert feet.sample(np.array([0.01])).left.swinging[0] and not feet.sample(np.array([0.01])).right.swinging[0]
    both = feet.sample(np.array([0.01, 0.02]))  # the tick and the next one at once (BodyLoop.tick's call)
    assert both.left.swinging.tolist() == [True, True] and not both.right.swinging.any()
    np.testing.assert_allclose(both.values[0, 1, 0, :3], [0.1, 0.1, 0.02])
    np.testing.assert_allclose(feet.sample_values(np.array([0.015]))[0, 0, 0, :3], [0.05, 0.1, 0.01])  # between
    feet.sample_values(np.array([0.02]))
    feet.advance()
    feet.hold()  # stale from here: the foot in the air lands, then stays
    assert feet.sample_values(np.array([0.03]))[0, 0, 0, 0] == pytest.approx(0.3)
    feet.advance()
    for t in (0.04, 0.05, 0.2):  # the old trajectory lifts it again at 0.05 s: held down instead
        values = feet.sample_values(np.array([t]))
        feet.advance()
        np.testing.assert_allclose(values[0, 0, 0, :3], [0.3, 0.1, 0.0])
        np.testing.assert_allclose(values[1, 0, 0, :3], [0.0, -0.1, 0.0])


# ------------------------------------------------------------------ the node as a process
def test_an_unknown_robot_is_one_line_at_start_and_exit_2(ros):
    proc = ros.start_node(MODULE, NAME, {"robot": "no_such_robot"})
    deadline = time.monotonic() + 60.0
    while proc.alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    output = proc.output()
    lines = [line for line in output.splitlines() if line.strip()]
    assert proc.returncode == 2, output
    assert len(lines) == 1 and "no_such_robot" in lines[0] and "invalid configuration" in lines[0], output
    assert "Traceback" not in output


class Rows:
    """(stamp, x, y, z, vx, vy) of an Odometry topic, (stamp, x, y) of a PointStamped one, the feet, the clock."""

    def __init__(self, node, topic: str, msg_type=Odometry) -> None:
        self.rows: list[tuple] = []
        self._lock = threading.Lock()
        self.subscription = node.create_subscription(msg_type, topic, self.callback, RECORD_QOS)

    def callback(self, msg) -> None:
        if isinstance(msg, ClockMsg):
            row = (stamp_seconds(msg.clock),)
        elif isinstance(msg, PoseArray):
            row = (stamp_seconds(msg.header.stamp), *[v for p in msg.poses for v in (p.position.x, p.position.y)])
        elif isinstance(msg, PointStamped):
            row = (stamp_seconds(msg.header.stamp), msg.point.x, msg.point.y)
        else:
            p, v = msg.pose.pose.position, msg.twist.twist.linear
            row = (stamp_seconds(msg.header.stamp), p.x, p.y, p.z, v.x, v.y)
        with self._lock:
            self.rows.append(row)

    def array(self) -> np.ndarray:
        with self._lock:
            return np.array(self.rows)


def trajectory(names=("com", "left", "right"), points: int = 3, value: float = 0.0, stamp: float = 0.0,
               feet=((0.0, 0.1), (0.0, -0.1))) -> MultiDOFJointTrajectory:
    """A walking_trajectory standing on ``feet`` (the CoM between), every position offset by ``value``."""
    msg = MultiDOFJointTrajectory()
    msg.header.frame_id = "odom"
    set_stamp(msg.header.stamp, stamp)
    msg.joint_names = list(names)
    positions = [(0.0, 0.0, 0.66), (*feet[0], 0.0), (*feet[1], 0.0)]
    for k in range(points):
        point = MultiDOFJointTrajectoryPoint()
        for x, y, z in positions[:len(names)]:
            transform = Transform()
            transform.translation.x, transform.translation.y, transform.translation.z = x + value, y, z
            transform.rotation.w = 1.0
            point.transforms.append(transform)
            point.velocities.append(Twist())
            point.accelerations.append(Twist())
        point.time_from_start = Duration(sec=0, nanosec=10_000_000 * (k + 1))
        msg.points.append(point)
    return msg


def test_alone_it_measures_with_noise_and_latency_and_rejects_bad_input_standing(ros):
    """Noise and latency on com_state (the whole-body truth without), then bad walking_trajectory, jerk_command
    and push messages: each rejected with its reason on the status, the body standing where it was. Then pushed:
    com_state and zmp_measured are what a robot's estimator gives, the whole-body CoM and velocity and the CoP of
    the contact forces (whole_body_com and true_zmp at their stamp), not a reference pendulum."""
    node = ros.node.node
    statuses = ros.node.record_diagnostics()
    state, truth = Rows(node, "com_state"), Rows(node, "whole_body_com")
    zmp, cop = Rows(node, "zmp_measured", PointStamped), Rows(node, "true_zmp", PointStamped)
    feet, clock = Rows(node, "true_feet", PoseArray), Rows(node, "/clock", ClockMsg)
    latency, start, pause, period = 0.03, 100.0, 100.5, 0.01
    # Held at its start until every topic read here is matched (else the first ticks go before the test is
    # discovered: how many depends on the machine's load), then run to the pause at 100.5 s.
    proc = ros.start_node(MODULE, NAME, {"lockstep_timeout": 0.02, "lockstep_start": start,
                                         "lockstep_pause_at": start, "latency": latency, "position_noise": 0.005,
                                         "seed": 3})
    rows = (state, truth, zmp, cop, feet, clock)
    ros.wait_for(lambda: all(r.subscription.get_publisher_count() >= 1 for r in rows), 90.0,
                 "the node's topics matched")
    assert ros.node.parameter_client(NAME, timeout=30.0).set("lockstep_pause_at", pause).successful
    # At the pause the node sends its last clock and com_state again until answered: those two always come.
    ros.wait_for(lambda: len(state.rows) and state.array()[:, 0].max() >= pause - latency - 1e-6
                 and len(clock.rows) and clock.array()[:, 0].max() >= pause - 1e-6, 90.0, "the pause")
    s, w, c = state.array(), truth.array(), clock.array()
    # Latency: each com_state is stamped with its measurement time, a tick of the clock; the first is the start's,
    # the last one, sent with the clock at the pause, is latency older.
    ticks = (s[:, 0] - start) / period
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-6)
    assert (s[:, 0].min(), s[:, 0].max(), c[:, 0].max()) == pytest.approx((start, pause - latency, pause))
    assert len(s) > 40 and len(w) > 40, (len(s), len(w))
    # Noise: on com_state only (the body stands: its true CoM barely moves).
    assert np.std(s[-30:, 1]) > 0.002 and np.std(w[-30:, 1]) < 0.0005, (np.std(s[-30:, 1]), np.std(w[-30:, 1]))

    publisher = ros.node.publisher("walking_trajectory", MultiDOFJointTrajectory)
    jerk = ros.node.publisher("jerk_command", Vector3Stamped)
    push = ros.node.publisher("push", Vector3Stamped)
    for p in (publisher, jerk, push):
        ros.node.wait_for_subscribers(p, 1, 30.0, processes=[proc])
    before = feet.array()[-1, 1:]
    bad = {
        "NaN": trajectory(value=math.nan),
        "no point": trajectory(points=0),
        "no joint 'left'": trajectory(names=("com", "left_foot", "right_foot")),
    }
    for reason, msg in bad.items():
        since = time.monotonic()
        publisher.publish(msg)
        status = ros.wait_for(lambda: next((x for x in statuses.of(STATUS, since)
                                            if "rejected walking_trajectory" in x.message), None), 30.0,
                              f"the status of a walking_trajectory with {reason}")
        print(f"[{reason}] {status.message}")
        assert status.level == WARN
    for publisher_, what in ((jerk, "jerk_command"), (push, "push")):
        msg = Vector3Stamped()
        msg.header.frame_id = "odom"
        msg.vector.x = math.nan
        since = time.monotonic()
        publisher_.publish(msg)
        ros.wait_for(lambda: any(f"rejected {what}" in x.message for x in statuses.of(STATUS, since)), 30.0,
                     f"the status of a NaN {what}")
    client = ros.node.parameter_client(NAME, timeout=30.0)
    assert client.set("lockstep_pause_at", 0.0).successful
    count = len(feet.rows)
    ros.wait_for(lambda: len(feet.rows) > count + 20, 60.0, "20 more steps")
    last = statuses.of(STATUS)[-1]
    print(f"[alone] {last.message}; rejected {last.value('rejected_messages')}, feet {feet.array()[-1, 1:]}")
    assert proc.alive()
    assert last.value("fell") == "false" and last.value("feet_in_contact") == "left,right"
    assert int(last.value("rejected_messages")) >= 5
    np.testing.assert_allclose(feet.array()[-1, 1:], before, atol=0.002)  # the feet stayed where they were
    for name, value in (("robot", "talos"), ("lockstep_period", 0.005)):
        result = client.set(name, value)
        assert not result.successful and "chosen at start" in result.reason, (name, result.reason)
    assert client.set("latency", 0.0).successful
    # Pushed sideways (the body balancing on its own): com_state is the whole-body CoM, its velocity (no velocity
    # noise here) and its height exactly, the position within its noise; zmp_measured the contact forces' CoP.
    pushed_at = feet.array()[-1, 0]
    msg = Vector3Stamped()
    msg.header.frame_id = "odom"
    msg.vector.y = 0.1
    push.publish(msg)
    ros.wait_for(lambda: len(truth.rows) and truth.array()[-1, 0] > pushed_at + 0.3, 60.0, "0.3 s after the push")
    s, w = state.array(), truth.array()
    truth_at = {round(row[0], 6): row for row in w}
    pairs = np.array([(row, truth_at[round(row[0], 6)]) for row in s if round(row[0], 6) in truth_at])
    moving = pairs[np.abs(pairs[:, 1, 5]) > 0.02]  # after the push
    assert len(moving) > 5, len(moving)
    np.testing.assert_array_equal(moving[:, 0, 3:], moving[:, 1, 3:])  # height, velocity
    assert np.max(np.abs(moving[:, 0, 1:3] - moving[:, 1, 1:3])) < 5 * 0.005
    z, c = zmp.array(), {round(row[0], 6): row for row in cop.array()}
    zmp_pairs = np.array([(row, c[round(row[0], 6)]) for row in z if round(row[0], 6) in c])
    assert len(zmp_pairs) > 20
    np.testing.assert_array_equal(zmp_pairs[:, 0, 1:], zmp_pairs[:, 1, 1:])


def test_rviz_config_draws_the_bodys_feet_support_and_com():
    from pathlib import Path

    import yaml

    config = yaml.safe_load((Path(__file__).resolve().parents[1] / "config" / "lipm_mpc.rviz").read_text())
    displays = {d["Topic"]["Value"]: d["Class"] for d in config["Visualization Manager"]["Displays"] if "Topic" in d}
    assert {t: displays.get(t) for t in ("/true_feet", "/true_support_polygon", "/whole_body_com")} == {
        "/true_feet": "rviz_default_plugins/PoseArray", "/true_support_polygon": "rviz_default_plugins/Polygon",
        "/whole_body_com": "rviz_default_plugins/Odometry"}


@pytest.mark.slow
def test_the_demo_walks_the_g1_through_the_nodes_into_a_bag_and_a_video(request, tmp_path):
    """``make demo ROBOT=g1``'s process, on a 3-step plan: the walk completes (exit 0), the bag has the body's
    joint_states (every joint, one per tick), the video has frames, the summary says the landings."""
    import subprocess
    import sys

    import yaml
    from mcap.reader import make_reader
    from ros_harness import REPO, allocate_domain, child_env
    from test_integration_humanoid import short_plan

    steps = short_plan()
    plan = tmp_path / "plan.yaml"
    plan.write_text(yaml.safe_dump({"steps": [{"foot": s.foot, "x": s.x, "y": s.y, "yaw": s.yaw, "t": s.t}
                                              for s in steps.steps]}))
    # Recorded until 2 s after the last touchdown (the demo's default settles 3 s, 35 % of this walk's simulated
    # time): the G1 stands within the demo's 2 cm of its final stance centre by then (1.5 s through the nodes in
    # test_integration_humanoid's test_g1_walks_three_steps_through_the_nodes).
    duration = steps.last_touchdown - steps.steps[0].t + 2.0
    lease = allocate_domain(request.node.nodeid)
    try:
        env = {**child_env(lease.domain_id, tmp_path / "ros_log"), "MUJOCO_GL": "egl"}
        result = subprocess.run([sys.executable, "-m", "lipm_mpc_ros.ros.demo", "--robot", "g1", "--out",
                                 str(tmp_path), "--plan", str(plan), "--start-delay", "2.0", "--no-plot",
                                 "--duration", f"{duration:g}"],
                                env=env, capture_output=True, text=True, timeout=900, cwd=REPO)
    finally:
        lease.release()
    print(result.stdout)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "g1 in MuJoCo: 3 footstep(s) landed" in result.stdout and "walk completed" in result.stdout
    assert "falls (body ERROR): 0" in result.stdout
    joints = []
    with open(tmp_path / "demo_walk.mcap", "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=["/joint_states"]):
            joints.append(message)
    assert len(joints) > 500, len(joints)  # 2 + 3.4 + 2 s of walk at 100 Hz, and the stand before
    import imageio.v2 as imageio

    reader = imageio.get_reader(str(tmp_path / "demo_g1.mp4"))
    assert reader.count_frames() > 150


def test_the_shipped_parameter_file_is_the_defaults_and_the_g1_mpc_settings():
    import dataclasses
    from pathlib import Path

    import yaml

    config = yaml.safe_load((Path(__file__).resolve().parents[1] / "config" / "humanoid_sim.yaml").read_text())
    body = config["humanoid_sim"]["ros__parameters"]
    defaults = {f.name: getattr(HumanoidSimSettings(), f.name) for f in dataclasses.fields(HumanoidSimSettings)}
    assert {k: v for k, v in body.items() if k != "use_sim_time"} == defaults
    mpc = config["lipm_mpc"]["ros__parameters"]
    assert {k: v for k, v in mpc.items() if k not in ("use_sim_time", "solver_time_budget")} == mpc_parameters("g1")
