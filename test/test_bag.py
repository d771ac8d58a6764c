"""Every run as a ROS 2 bag (issue 15): ``simulate --bag`` and the live recorder.

The bags are read back with ``rosbags`` (its own MCAP reader, CDR
deserializer and ``.msg`` parser), not with the writer's code: every topic
with its type, a message per tick, the values of the ``--trajectory`` CSV.
The rosbags type store built from the bag's own schemas must give the type
hashes the ROS install ships, which holds only if each schema is the type's
complete definition; Foxglove's ROS 2 decoder (``mcap-ros2-support``) decodes
every message too. The container records rosbag2 reads besides (header
profile, channel metadata, the ``rosbag2`` metadata record) are read with the
``mcap`` package's reader.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg

from lipm_mpc_ros.cli.simulate import main as simulate
from lipm_mpc_ros.footsteps import load_plan
from lipm_mpc_ros.ros.bag import DELIMITER, message_definition, qos_profiles_yaml, share_directory
from lipm_mpc_ros.ros.messages import PLAN_QOS, RELIABLE_QOS
from lipm_mpc_ros.simulation import TRAJECTORY_HEADER

REPO = Path(__file__).resolve().parents[1]
PLAN = REPO / "config" / "plans" / "straight.yaml"
DURATION = 4.0  # s of the walk simulated: 401 ticks of 10 ms

#: Topics of ``simulate --bag`` and their types.
SIMULATED_TOPICS = {
    "/footstep_plan": "nav_msgs/msg/Path",
    "/com_state": "nav_msgs/msg/Odometry",
    "/zmp_measured": "geometry_msgs/msg/PointStamped",
    "/jerk_command": "geometry_msgs/msg/Vector3Stamped",
    "/zmp_reference": "geometry_msgs/msg/PointStamped",
    "/com_reference": "nav_msgs/msg/Odometry",
    "/predicted_com": "nav_msgs/msg/Path",
    "/predicted_zmp": "nav_msgs/msg/Path",
    "/support_polygon": "geometry_msgs/msg/PolygonStamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/footstep_markers": "visualization_msgs/msg/MarkerArray",
    "/horizon_markers": "visualization_msgs/msg/MarkerArray",
    "/adapted_footstep_plan": "nav_msgs/msg/Path",
    "/walking_trajectory": "trajectory_msgs/msg/MultiDOFJointTrajectory",
}
PER_TICK = [t for t in SIMULATED_TOPICS
            if t not in ("/footstep_plan", "/footstep_markers", "/horizon_markers", "/adapted_footstep_plan")]


def stamp_of(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def read_bag(path: Path) -> tuple[dict, dict[str, list[tuple[int, object]]]]:
    """Connections by topic and the deserialized messages (log time ns, message) per topic, with rosbags."""
    with AnyReader([path]) as reader:
        connections = {c.topic: c for c in reader.connections}
        messages: dict[str, list[tuple[int, object]]] = {topic: [] for topic in connections}
        for connection, log_time, raw in reader.messages():
            messages[connection.topic].append((log_time, reader.deserialize(raw, connection.msgtype)))
    return connections, messages


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """``simulate --bag --trajectory`` of the straight plan: (bag path, CSV columns, exit status)."""
    out = tmp_path_factory.mktemp("simulate_bag")
    bag, csv = out / "walk.mcap", out / "walk.csv"
    status = simulate(["--plan", str(PLAN), "--duration", str(DURATION), "--bag", str(bag),
                       "--trajectory", str(csv), "--json"])
    data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    columns = {name: data[:, i] for i, name in enumerate(TRAJECTORY_HEADER.split(","))}
    return bag, columns, status


def test_simulate_bag_has_every_topic_with_its_type_and_one_message_per_tick(simulated):
    bag, columns, status = simulated
    assert status == 0
    ticks = len(columns["t"])
    assert ticks == round(DURATION / 0.01) + 1
    connections, messages = read_bag(bag)
    assert {topic: c.msgtype for topic, c in connections.items()} == SIMULATED_TOPICS
    for topic in PER_TICK:
        assert len(messages[topic]) == ticks, topic
        assert connections[topic].msgcount == ticks, topic
    assert len(messages["/footstep_plan"]) == 1
    assert len(messages["/adapted_footstep_plan"]) == 1  # no push, no stepping: the plan as planned, once
    assert len(messages["/footstep_markers"]) == 1  # the soles, drawn once: nothing moved them
    assert len(messages["/horizon_markers"]) == round(DURATION / 0.1) + 1
    for connection in connections.values():
        assert connection.ext.serialization_format == "cdr"
    plan_qos, = connections["/footstep_plan"].ext.offered_qos_profiles
    assert (plan_qos.reliability.name, plan_qos.durability.name, plan_qos.depth) == ("RELIABLE", "TRANSIENT_LOCAL", 1)


def test_simulate_bag_values_equal_the_trajectory_csv(simulated):
    bag, columns, _ = simulated
    _, messages = read_bag(bag)
    t = columns["t"]
    for topic in PER_TICK:  # logged at the tick's simulated time
        np.testing.assert_array_equal([log for log, _ in messages[topic]], np.round(t * 1e9).astype(np.int64))
    state = [msg for _, msg in messages["/com_state"]]
    np.testing.assert_allclose([stamp_of(m) for m in state], t, atol=1e-9)
    np.testing.assert_allclose([[m.pose.pose.position.x, m.pose.pose.position.y] for m in state],
                               np.column_stack([columns["com_x"], columns["com_y"]]), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose([[m.twist.twist.linear.x, m.twist.twist.linear.y] for m in state],
                               np.column_stack([columns["com_vx"], columns["com_vy"]]), rtol=1e-9, atol=1e-12)
    zmp = [msg.point for _, msg in messages["/zmp_measured"]]
    np.testing.assert_allclose([[p.x, p.y] for p in zmp], np.column_stack([columns["zmp_x"], columns["zmp_y"]]),
                               rtol=1e-9, atol=1e-12)
    jerk = [msg for _, msg in messages["/jerk_command"]]
    np.testing.assert_allclose([[m.vector.x, m.vector.y] for m in jerk],
                               np.column_stack([columns["jerk_x"], columns["jerk_y"]]), rtol=1e-9, atol=1e-9)
    assert all(m.header.frame_id == "odom" for m in jerk)
    # The next tick's planned CoM is where the robot (its model, no noise) gets to.
    reference = [msg.pose.pose.position for _, msg in messages["/com_reference"]][:-1]
    np.testing.assert_allclose([[p.x, p.y] for p in reference],
                               np.column_stack([columns["com_x"], columns["com_y"]])[1:], atol=1e-9)
    horizon = [msg for _, msg in messages["/predicted_com"]]
    assert all(len(m.poses) == 16 for m in horizon)
    assert all(len(msg.polygon.points) >= 3 for _, msg in messages["/support_polygon"])
    plan = load_plan(PLAN)
    (_, path), = messages["/footstep_plan"]
    assert [(p.header.frame_id, p.pose.position.x, p.pose.position.y) for p in path.poses] == \
        [(s.foot, s.x, s.y) for s in plan.steps]
    # walking_trajectory: the CoM of the first point is com_reference's, the feet are the CSV's.
    trajectory = [msg for _, msg in messages["/walking_trajectory"]]
    assert all(list(m.joint_names) == ["com", "left", "right"] and len(m.points) == 17 for m in trajectory)
    first = [m.points[0].transforms for m in trajectory]
    np.testing.assert_allclose([[c.translation.x, c.translation.y] for c, _, _ in first],
                               [[p.pose.pose.position.x, p.pose.pose.position.y]
                                for _, p in messages["/com_reference"]], atol=1e-12)
    now = [m.points[0].transforms for m in trajectory[:-1]]  # the next tick's feet = the CSV's row of that tick
    for j, foot in ((1, "left"), (2, "right")):
        np.testing.assert_allclose([[f[j].translation.x, f[j].translation.y, f[j].translation.z] for f in now],
                                   np.column_stack([columns[f"{foot}_x"], columns[f"{foot}_y"],
                                                    columns[f"{foot}_z"]])[1:], atol=1e-9)
    statuses = [msg.status[0] for _, msg in messages["/diagnostics"]]
    assert {(s.name, s.hardware_id) for s in statuses} == {("/lipm_mpc: controller", "/lipm_mpc")}
    assert {kv.key for kv in statuses[0].values} >= {"solve_time_us", "source", "plan_status", "method"}


def test_simulate_bag_schemas_are_the_complete_definitions(simulated):
    """The rosbags type store parsed from each schema hashes every type as the ROS install's type description."""
    bag, _, _ = simulated
    connections, _ = read_bag(bag)
    for connection in connections.values():
        assert connection.msgdef.format.name == "MSG"
        definitions = connection.msgdef.data.split("\n" + DELIMITER)
        types = get_types_from_msg(definitions[0], connection.msgtype)
        for part in definitions[1:]:
            header, text = part.split("\n", 1)
            assert header.startswith("MSG: ")
            types.update(get_types_from_msg(text, header[len("MSG: "):]))
        store = get_typestore(Stores.EMPTY)
        store.register(types)
        package, _, name = connection.msgtype.split("/")
        shipped = json.loads((share_directory(package) / "msg" / f"{name}.json").read_text())["type_hashes"]
        assert store.hash_rihs01(connection.msgtype) == shipped[0]["hash_string"], connection.msgtype


def test_simulate_bag_records_what_rosbag2_reads(simulated):
    """Header profile ``ros2``, channel metadata and the ``rosbag2`` metadata record (rosbag2 Jazzy's reader)."""
    from mcap.reader import make_reader

    bag, columns, _ = simulated
    data = bag.read_bytes()
    assert data[:8] == b"\x89MCAP0\r\n" and data[8] == 0x01  # magic, then the header record
    (profile_length,) = struct.unpack_from("<I", data, 17)
    assert data[21:21 + profile_length] == b"ros2"
    with open(bag, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        channels = {c.topic: c for c in summary.channels.values()}
        metadata = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    assert {s.encoding for s in schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in channels.values()} == {"cdr"}
    for topic, channel in channels.items():
        profiles = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert [p["reliability"] for p in profiles] == ["reliable"], topic
        package, _, name = SIMULATED_TOPICS[topic].split("/")
        shipped = json.loads((share_directory(package) / "msg" / f"{name}.json").read_text())["type_hashes"]
        assert channel.metadata["topic_type_hash"] == shipped[0]["hash_string"]
    (record,) = metadata
    info = yaml.safe_load(record.metadata["serialized_metadata"])
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["ros_distro"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts["/jerk_command"] == len(columns["t"]) and set(counts) == set(SIMULATED_TOPICS)
    assert info["message_count"] == sum(counts.values())


def test_simulate_bag_decodes_with_foxgloves_ros2_decoder(simulated):
    """Foxglove's own ROS 2 decoder (mcap-ros2-support) parses every schema and message: the jerks of the CSV."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag, columns, _ = simulated
    counts: dict[str, int] = {}
    jerks = []
    with open(bag, "rb") as stream:
        for _, channel, _, decoded in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/jerk_command":
                jerks.append((decoded.vector.x, decoded.vector.y))
    assert set(counts) == set(SIMULATED_TOPICS)
    np.testing.assert_allclose(jerks, np.column_stack([columns["jerk_x"], columns["jerk_y"]]), rtol=1e-9, atol=1e-9)


def test_simulate_bag_markers_replace_the_soles(simulated):
    """footstep_markers clears the display (DELETEALL), then one sole per footstep; horizon_markers draws the
    polygon and the predicted paths, never a DELETEALL (it would erase the soles)."""
    bag, _, _ = simulated
    _, messages = read_bag(bag)
    arrays = [msg.markers for _, msg in messages["/footstep_markers"]]
    steps = len(load_plan(PLAN))
    for markers in arrays:
        assert markers[0].action == 3 and markers[0].ns == ""  # DELETEALL
        assert sorted(m.id for m in markers if m.ns == "planned_soles" and m.action == 0) == list(range(steps))
        assert {m.header.frame_id for m in markers} == {"odom"}
    horizon = [msg.markers for _, msg in messages["/horizon_markers"]]
    assert all(m.action != 3 and m.header.frame_id == "odom" for markers in horizon for m in markers)
    assert all({m.ns for m in markers} >= {"support_polygon"} for markers in horizon)


def test_message_definition_is_rosbag2s_ros2msg_text():
    """The type's .msg, then each dependency once, after a newline, 80 '=' and ``MSG: <type as in the field>``."""
    text = message_definition("nav_msgs/msg/Odometry")
    first = (share_directory("nav_msgs") / "msg" / "Odometry.msg").read_text()
    assert text.startswith(first + "\n" + "=" * 80 + "\nMSG: ")
    names = [line[len("MSG: "):] for line in text.splitlines() if line.startswith("MSG: ")]
    assert sorted(names) == sorted({"geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose", "geometry_msgs/Point",
                                    "geometry_msgs/Quaternion", "geometry_msgs/TwistWithCovariance",
                                    "geometry_msgs/Twist", "geometry_msgs/Vector3", "std_msgs/Header",
                                    "builtin_interfaces/Time"})
    assert names[0] == "geometry_msgs/PoseWithCovariance"  # dependencies in sorted order, depth first


def test_offered_qos_profiles_yaml_is_rosbag2s():
    """Metadata version 9: policy names, durations as sec/nsec, rosbag2's key order."""
    (profile,) = yaml.safe_load(qos_profiles_yaml([PLAN_QOS]))
    assert list(profile) == ["history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
                             "liveliness_lease_duration", "avoid_ros_namespace_conventions"]
    assert (profile["history"], profile["depth"], profile["reliability"], profile["durability"]) == \
        ("keep_last", 1, "reliable", "transient_local")
    assert profile["deadline"] == {"sec": 0, "nsec": 0}
    assert yaml.safe_load(qos_profiles_yaml([RELIABLE_QOS]))[0]["durability"] == "volatile"


def test_simulate_bag_without_ros_is_one_error_line(tmp_path):
    """``simulate`` runs without ROS; ``--bag`` then fails with one line and exit status 2, writing nothing."""
    from test_layout import run_without_ros

    bag = tmp_path / "walk.mcap"
    result = run_without_ros("import sys; from lipm_mpc_ros.cli.simulate import main; sys.exit(main(sys.argv[1:]))",
                             "--plan", str(PLAN), "--duration", "1", "--bag", str(bag))
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("simulate: error: --bag needs ROS 2"), result.stderr
    assert not bag.exists()


# ------------------------------------------------------------------ live
@pytest.mark.ros
def test_recorder_bag_of_a_live_walk(ros, tmp_path):
    """The recorder's bag of a short walk over ROS holds what the nodes published, as a subscriber got it."""
    from ros_harness import MPC_STATUS, publish_walk, start_walk_nodes, wait_until_ros_time

    from lipm_mpc_ros.footsteps import walking_plan
    from lipm_mpc_ros.ros.recorder import BagRecorder

    path = tmp_path / "live.mcap"
    recorder = BagRecorder(ros.node.node, path)
    setup = start_walk_nodes(ros)
    absolute = publish_walk(ros, walking_plan(steps=2), delay=0.5, diagnostics=setup.diagnostics)
    wait_until_ros_time(ros, absolute.last_touchdown + 0.5)
    recorder.close()
    jerks = {m.stamp: m for m in setup.jerk.snapshot()[0]}

    connections, messages = read_bag(path)
    expected = {topic: kind for topic, kind in SIMULATED_TOPICS.items() if topic not in ("/footstep_markers", "/horizon_markers")}
    expected["/true_zmp"] = "geometry_msgs/msg/PointStamped"
    expected["/true_support_polygon"] = "geometry_msgs/msg/PolygonStamped"
    expected["/true_feet"] = "geometry_msgs/msg/PoseArray"
    assert {topic: connections[topic].msgtype for topic in expected if topic in connections} == expected
    for topic, connection in connections.items():
        assert len(messages[topic]) == connection.msgcount > 0, topic
    # The node's latched plan and its QoS as offered (transient local).
    assert connections["/footstep_plan"].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
    assert len(messages["/footstep_plan"][-1][1].poses) == 4
    # Each tick publishes the references and the horizon once: the same ticks on each topic
    # (the last 0.2 s left out: the recording stopped while some were on the wire).
    references = ("/zmp_reference", "/support_polygon")
    stop = min(max(stamp_of(m) for _, m in messages[topic]) for topic in references) - 0.2
    ticks = {topic: {stamp_of(m) for _, m in messages[topic] if stamp_of(m) < stop} for topic in references}
    # (Not equal sets: the publishers keep 10 messages for a reliable subscriber, and a recorder in a process
    # descheduled longer than that loses some, as the other subscribers of this test can; see the README.)
    both = ticks["/zmp_reference"] & ticks["/support_polygon"]
    assert len(both) > 100 and len(both) >= 0.5 * max(len(ticks["/zmp_reference"]), len(ticks["/support_polygon"]))
    # The jerks in the bag are those a subscriber received, stamped with a recorded com_state's stamp.
    states = {round(stamp_of(m), 9) for _, m in messages["/com_state"]}
    recorded = [m for _, m in messages["/jerk_command"]]
    # (Two subscribers in this process may each miss messages when it is descheduled, whatever the package
    # does: the checks below hold for every message both got, not a count of them.)
    shared = [m for m in recorded if stamp_of(m) in jerks]
    assert len(recorded) > 100 and len(shared) > 100
    for msg in shared:
        sample = jerks[stamp_of(msg)]
        assert (msg.vector.x, msg.vector.y) == (sample.x, sample.y)
    assert sum(round(stamp_of(m), 9) in states for m in recorded) > 100
    # A jerk whose state the recorder missed still carries a state's stamp: the robot's lockstep grid (10 ms).
    for msg in recorded:
        steps = (stamp_of(msg) - 100.0) / 0.01
        assert abs(steps - round(steps)) < 1e-6, stamp_of(msg)
    assert any(s.name == MPC_STATUS for _, m in messages["/diagnostics"] for s in m.status)
    # Log times are the recorder's node clock at receipt: the clock the states are stamped with (here /clock).
    # (A message that reaches the recorder before its first /clock is logged at 0: sim time not known yet.)
    lags = [log * 1e-9 - stamp_of(m) for log, m in messages["/com_state"] if log > 0]
    assert -0.1 < min(lags) and max(lags) < 5.0  # the /clock may reach the recorder just after a state


@pytest.mark.ros
@pytest.mark.slow
def test_demo_records_the_walk_as_a_bag(request, tmp_path):
    """``make demo``'s process writes out/demo_walk.mcap: every topic of the walk, the summary's final CoM in it."""
    import re
    import subprocess
    import sys

    from ros_harness import allocate_domain, child_env

    lease = allocate_domain(request.node.nodeid)
    try:
        result = subprocess.run([sys.executable, "-m", "lipm_mpc_ros.ros.demo", "--out", str(tmp_path),
                                 "--plan", str(REPO / "config" / "plans" / "walk_and_stop.yaml"), "--no-plot"],
                                env=child_env(lease.domain_id, tmp_path / "ros_log"), capture_output=True,
                                text=True, timeout=240, cwd=REPO)
    finally:
        lease.release()
    assert result.returncode in (0, 1), result.stdout + result.stderr  # 1: walked, not completed
    assert f"bag: {tmp_path / 'demo_walk.mcap'}" in result.stdout
    connections, messages = read_bag(tmp_path / "demo_walk.mcap")
    expected = {topic: kind for topic, kind in SIMULATED_TOPICS.items() if topic not in ("/footstep_markers", "/horizon_markers")}
    expected["/true_zmp"] = "geometry_msgs/msg/PointStamped"
    expected["/true_support_polygon"] = "geometry_msgs/msg/PolygonStamped"
    expected["/true_feet"] = "geometry_msgs/msg/PoseArray"
    assert {topic: connections[topic].msgtype for topic in expected if topic in connections} == expected
    # The references of each tick, all on the same ticks (the last 0.2 s aside: the nodes were being stopped).
    references = ("/zmp_reference", "/support_polygon")  # stamped with the tick's time
    stop = min(max(stamp_of(m) for _, m in messages[topic]) for topic in references) - 0.2
    ticks = [{round(stamp_of(m), 6) for _, m in messages[topic] if stamp_of(m) < stop} for topic in references]
    # The same ticks, but for what the recorder lost (on the wall clock a stalled recording process drops
    # messages past the publishers' depth, each topic its own: see below): a stamp of one topic that is not
    # in the other is a message lost, never another stamp, so the two sets share nearly all their ticks.
    both, either = ticks[0] & ticks[1], ticks[0] | ticks[1]
    assert len(both) > 100 and len(both) >= 0.8 * len(either), (len(both), len(either))
    for topic in ("/predicted_com", "/predicted_zmp", "/com_reference"):  # one per tick too (but for losses)
        count, ticks_recorded = len(messages[topic]), len(messages["/zmp_reference"])
        assert abs(count - ticks_recorded) <= 5 + 0.2 * ticks_recorded, (topic, count, ticks_recorded)
    state_stamps = {round(stamp_of(m), 9) for _, m in messages["/com_state"]}
    first_state = min(state_stamps)  # before it the node commands zero jerk stamped with the tick's time
    jerk_stamps = {round(stamp_of(m), 9) for _, m in messages["/jerk_command"]} - {0.0}
    answered = {stamp for stamp in jerk_stamps if stamp > first_state + 0.5}
    # Each command carries the stamp of the state it answers: most the bag recorded, the rest states it lost
    # (the demo runs on the wall clock: a stall of the recording process past the publishers' depth of 10
    # periods drops messages, README, and a timer catching up after a stall sends states in bursts; 152 of
    # 1,314 were lost in one fresh-clone run). Commands stamped with anything else would miss them all.
    matched = answered & state_stamps
    assert len(matched) > 100 and len(matched) >= 0.8 * len(answered), (len(matched), len(answered))
    final = re.search(r"final CoM: \(([-0-9.]+), ([-0-9.]+)\) m", result.stdout)
    # The summary's final CoM is a state the bag has (among its last ones: the summary's recorder and the bag
    # are two subscriptions, and on the wall clock each may lose messages of its own, see above).
    states = sorted((stamp_of(m), round(m.pose.pose.position.x, 4), round(m.pose.pose.position.y, 4))
                    for _, m in messages["/com_state"])
    assert (float(final[1]), float(final[2])) in {(x, y) for _, x, y in states[-100:]}, (final.group(0), states[-3:])


def test_bag_writer_refuses_what_rosbag2_could_not_read(tmp_path):
    """An unregistered topic, a second type on a topic, a negative time, a write after close: BagError."""
    from geometry_msgs.msg import PointStamped

    from lipm_mpc_ros.ros.bag import BagError, BagWriter

    with BagWriter(tmp_path / "x.mcap") as writer:
        writer.add_topic("/zmp_reference", PointStamped, RELIABLE_QOS)
        writer.add_topic("/zmp_reference", "geometry_msgs/msg/PointStamped")  # the same again: fine
        with pytest.raises(BagError, match="registered as"):
            writer.add_topic("/zmp_reference", "nav_msgs/msg/Path")
        with pytest.raises(BagError, match="not registered"):
            writer.write("/unknown", b"", 0)
        with pytest.raises(BagError, match="negative"):
            writer.write_message("/zmp_reference", PointStamped(), -1)
        writer.write_message("/zmp_reference", PointStamped(), 5)
    with pytest.raises(BagError, match="closed"):
        writer.write_message("/zmp_reference", PointStamped(), 6)
    _, messages = read_bag(tmp_path / "x.mcap")
    assert [log for log, _ in messages["/zmp_reference"]] == [5]
