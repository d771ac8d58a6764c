"""Every walk as a ROS 2 bag: the live recorder and the offline simulation's.

* :class:`BagRecorder` subscribes (raw) to every topic of :data:`WALK_TOPICS`
  on a node and writes what it receives to a :class:`~lipm_mpc_ros.ros.bag.BagWriter`,
  as ``ros2 bag record`` would: log time = the node clock at receipt (also the
  publish time: rclpy's EventsExecutor, which the nodes and the demo spin,
  fails on callbacks that take the message info with the sender's timestamp),
  the publishers' offered QoS as the channel's ``offered_qos_profiles``
  (``make demo`` → ``out/demo_walk.mcap``).
* :class:`SimulationRecorder` is the ``on_tick`` hook of
  :func:`~lipm_mpc_ros.simulation.simulate_walk` (``simulate --bag``): each tick
  it writes the messages the nodes would publish at that tick, built with the
  same conversions (:mod:`lipm_mpc_ros.ros.messages`), stamped and logged with
  the simulated time.

Topic names in the bags are absolute (``/com_state``), as rosbag2 writes them.
"""

from __future__ import annotations

import functools
import os
import pathlib
import threading

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PolygonStamped, PoseArray, Vector3Stamped
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from ..controller import WalkingController
from ..footsteps import FootstepPlan, same_walk
from ..simulation import Tick
from ..solution import Solution
from ..swing_foot import FeetTrajectory
from .bag import BagWriter
from .markers import SoleMarkers, horizon_markers
from .messages import (
    COM_FRAME,
    OK,
    PLAN_QOS,
    RELIABLE_QOS,
    WARN,
    FrameSettings,
    com_reference_msg,
    diagnostic_array,
    diagnostic_status,
    odometry_msg,
    plan_to_path,
    point_msg,
    predicted_com_msg,
    predicted_zmp_msg,
    seconds_to_stamp,
    solution_values,
    support_polygon_msg,
    vector_msg,
    zmp_reference_msg,
)
from .trajectory_messages import WalkingTrajectoryEncoder

#: Every topic of a walk: name → (message type, the QoS its publishers offer).
#: ``footstep_plan`` is latched (transient local); ``adapted_footstep_plan``,
#: ``walking_trajectory`` and ``footstep_markers`` are recorded when a node publishes them.
WALK_TOPICS: dict[str, tuple[type, QoSProfile]] = {
    "/footstep_plan": (Path, PLAN_QOS),
    "/com_state": (Odometry, RELIABLE_QOS),
    "/zmp_measured": (PointStamped, RELIABLE_QOS),
    "/true_zmp": (PointStamped, RELIABLE_QOS),
    "/true_support_polygon": (PolygonStamped, RELIABLE_QOS),
    "/true_feet": (PoseArray, RELIABLE_QOS),
    "/jerk_command": (Vector3Stamped, RELIABLE_QOS),
    "/zmp_reference": (PointStamped, RELIABLE_QOS),
    "/com_reference": (Odometry, RELIABLE_QOS),
    "/predicted_com": (Path, RELIABLE_QOS),
    "/predicted_zmp": (Path, RELIABLE_QOS),
    "/support_polygon": (PolygonStamped, RELIABLE_QOS),
    "/diagnostics": (DiagnosticArray, RELIABLE_QOS),
    "/footstep_markers": (MarkerArray, PLAN_QOS),
    "/horizon_markers": (MarkerArray, PLAN_QOS),
    "/adapted_footstep_plan": (Path, PLAN_QOS),
    "/walking_trajectory": (MultiDOFJointTrajectory, RELIABLE_QOS),
}
#: The fake robot's truth (recorded live; a simulated bag has it in the CSV instead).
ROBOT_TRUTH = frozenset({"/true_zmp", "/true_support_polygon", "/true_feet"})
#: Topics whose publishers are all latched (transient local): recorded with a transient local subscription,
#: so that a message published before the recorder started is recorded too. The others are recorded
#: volatile, which matches every publisher (``footstep_markers`` and the #11 topics included, whatever
#: their durability).
LATCHED_TOPICS = frozenset({"/footstep_plan"})
#: Queue depth of the recorder's subscriptions (a burst of a few hundred ms at 100 Hz fits).
RECORDER_DEPTH = 100
#: Status name and hardware id of the controller's diagnostics (those of the mpc node).
CONTROLLER_STATUS = "/lipm_mpc: controller"
CONTROLLER_NODE = "/lipm_mpc"
#: Period of ``horizon_markers`` in a simulated bag, in s of simulated time (the node's ``sampling_period``).
MARKER_PERIOD = 0.1


def _ns(seconds: float) -> int:
    """Seconds as integer ns (a bag's log time)."""
    return round(seconds * 1e9)


# ------------------------------------------------------------------ live
class BagRecorder:
    """Records the walk topics seen by ``node`` into a bag at ``path`` until :meth:`close`.

    Subscriptions are raw (the CDR bytes go to the bag untouched) and
    reliable; those of :data:`LATCHED_TOPICS` transient local (the latched
    plan of a publisher started earlier is recorded too), the others volatile. A topic gets its channel at its first message, with the QoS its
    publishers offer then (``node.get_publishers_info_by_topic``); a topic
    never published is not in the bag (as with ``ros2 bag record``).

    Args:
        node: The node to subscribe with; its executor must spin.
        path: The ``.mcap`` file.
        topics: Topic → (type, publishers' QoS); default :data:`WALK_TOPICS`.
    """

    def __init__(self, node: Node, path: str | os.PathLike,
                 topics: dict[str, tuple[type, QoSProfile]] | None = None) -> None:
        self.node = node
        self.writer = BagWriter(path)
        self._lock = threading.Lock()  # close() may run in another thread than the executor's callbacks
        self._types: dict[str, type] = {}
        self._declared: dict[str, QoSProfile] = {}
        self._subscriptions = []
        for topic, (msg_type, qos) in (topics or WALK_TOPICS).items():
            durability = qos.durability if topic in LATCHED_TOPICS else DurabilityPolicy.VOLATILE
            request = QoSProfile(depth=max(RECORDER_DEPTH, qos.depth), reliability=qos.reliability,
                                 durability=durability)
            subscription = node.create_subscription(msg_type, topic, functools.partial(self._receive, topic),
                                                    request, raw=True)
            self._types[topic], self._declared[topic] = msg_type, qos
            self._subscriptions.append(subscription)

    @property
    def path(self) -> pathlib.Path:
        """The bag file."""
        return self.writer.path

    def _receive(self, topic: str, data: bytes) -> None:
        received = self.node.get_clock().now().nanoseconds
        with self._lock:
            writer = self.writer
            if writer.closed:
                return
            if not writer.has_topic(topic):
                offered = [endpoint.qos_profile for endpoint in self.node.get_publishers_info_by_topic(topic)]
                writer.add_topic(topic, self._types[topic], offered or [self._declared[topic]])
            writer.write(topic, data, received)

    def counts(self) -> dict[str, int]:
        """Messages recorded per topic so far."""
        with self._lock:
            return {topic: self.writer.message_count(topic) for topic in self.writer.topics}

    def close(self) -> None:
        """Finish the file and stop recording (the subscriptions are destroyed); idempotent."""
        with self._lock:
            self.writer.close()
        for subscription in self._subscriptions:
            self.node.destroy_subscription(subscription)
        self._subscriptions.clear()


# ------------------------------------------------------------ simulation
class SimulationRecorder:
    """Writes a simulated walk as the nodes' topics, one tick at a time (``on_tick`` of simulate_walk).

    Per tick, stamped and logged at the tick time ``t`` (simulated seconds, as ns):
    ``/com_state``, ``/zmp_measured`` (the measurement the controller got,
    stamped when it was taken), ``/jerk_command`` (stamped like the state it
    answers), ``/zmp_reference``, ``/com_reference`` (the controller's estimate
    of the state at ``t + control_period``, the command applied),
    ``/predicted_com``, ``/predicted_zmp``,
    ``/support_polygon`` and the controller's ``/diagnostics`` status; the plan
    (``/footstep_plan``) at the first tick, ``/footstep_markers`` (the soles)
    then and whenever the adapted plan changes, ``/horizon_markers`` every
    :data:`MARKER_PERIOD` s: as the mpc node publishes them.

    Args:
        writer: The bag.
        controller: The controller being simulated (its timeline, settings
            and state estimate are read after each solve).
        plan: The walked plan.
        frames: World frame and foot ids of the messages.
        com_height: Height of the CoM states (m); default the controller's.
    """

    def __init__(self, writer: BagWriter, controller: WalkingController, plan: FootstepPlan,
                 frames: FrameSettings | None = None, com_height: float | None = None) -> None:
        self.writer, self.controller, self.plan = writer, controller, plan
        self.frames = frames or FrameSettings()
        self.com_height = controller.settings.com_height if com_height is None else com_height
        self.ticks = 0
        self._next_markers: float | None = None
        self._soles = SoleMarkers(self.frames.world_frame)
        self._adapted: FootstepPlan | None = None  # as last written on /adapted_footstep_plan
        self.feet = FeetTrajectory.from_settings(controller.settings)
        self._encoder = WalkingTrajectoryEncoder(self.frames.world_frame,
                                                 (self.frames.left_foot_id, self.frames.right_foot_id))
        for topic, (msg_type, qos) in WALK_TOPICS.items():
            if topic not in ROBOT_TRUTH:  # the simulated robot's truth is in the CSV, not a node's topic
                writer.add_topic(topic, msg_type, qos)

    @classmethod
    def open(cls, path: str | os.PathLike, controller: WalkingController, plan: FootstepPlan,
             com_height: float | None = None) -> SimulationRecorder:
        """A recorder writing a new bag at ``path`` (close it with :meth:`close`).

        Raises:
            ValueError: for a plan starting before t = 0 (a bag's times are unsigned ns).
            OSError: if the file cannot be created.
        """
        if plan.steps[0].t < 0.0:
            raise ValueError(f"the plan starts at t = {plan.steps[0].t:g} s: a bag's times start at 0")
        return cls(BagWriter(path), controller, plan, com_height=com_height)

    def close(self) -> None:
        """Finish the bag (idempotent)."""
        self.writer.close()

    def __call__(self, tick: Tick) -> None:
        """Write the messages of one tick."""
        writer, controller, s = self.writer, self.controller, self.controller.settings
        frame, t, solution = self.frames.world_frame, tick.t, tick.solution
        now, stamp, measured = _ns(t), seconds_to_stamp(t), seconds_to_stamp(tick.measured_at)
        if self.ticks == 0:
            writer.write_message("/footstep_plan", plan_to_path(self.plan, frame, self.frames.foot_ids), now)
        self.ticks += 1
        writer.write_message("/com_state", odometry_msg(tick.com, tick.velocity, self.com_height, frame, COM_FRAME,
                                                        measured), now)
        if tick.zmp is not None:
            writer.write_message("/zmp_measured", point_msg(tick.zmp, frame, measured), now)
        writer.write_message("/jerk_command", vector_msg(solution.jerk, frame, measured), now)
        timeline = controller.timeline
        if timeline is not None:
            writer.write_message("/zmp_reference", zmp_reference_msg(timeline, t, frame, stamp), now)
            writer.write_message("/support_polygon", support_polygon_msg(timeline, t, frame, stamp), now)
        following = controller.estimator.predict(t + s.control_period)  # the command is recorded already
        writer.write_message("/com_reference", com_reference_msg(following, t + s.control_period, s.com_height,
                                                                 frame), now)
        writer.write_message("/predicted_com", predicted_com_msg(solution, frame, s.com_height), now)
        writer.write_message("/predicted_zmp", predicted_zmp_msg(solution, frame), now)
        writer.write_message("/diagnostics", diagnostic_array(stamp, [self._status(t, solution)]), now)
        adapted = controller.adapted_plan or self.plan  # as the node: published when it changes
        if not same_walk(adapted, self._adapted):
            self._adapted = adapted
            writer.write_message("/adapted_footstep_plan", plan_to_path(adapted, frame, self.frames.foot_ids), now)
            # the soles are redrawn when what they show changes, as the node does
            writer.write("/footstep_markers", self._soles.encode(stamp, controller.geometry(), self.plan, adapted),
                         now)
        self.feet.update(t, adapted)
        times = np.concatenate([[t + s.control_period], solution.times])
        com = np.concatenate([following[None], solution.states])
        writer.write("/walking_trajectory", self._encoder.encode(t, times, com, s.com_height, self.feet),
                     now)
        if self._next_markers is None or t >= self._next_markers - 1e-9:
            self._next_markers = t + MARKER_PERIOD
            writer.write_message("/horizon_markers", horizon_markers(
                frame, stamp, polygon=None if timeline is None else timeline.support_polygon(t),
                predicted_com=solution.states[:, 0, :], predicted_zmp=solution.zmp, com_height=s.com_height), now)

    def _status(self, t: float, solution: Solution) -> DiagnosticStatus:
        """The controller's status as the mpc node reports it while walking in closed loop."""
        s, timeline = self.controller.settings, self.controller.timeline
        level, message = (WARN, f"fallback: {solution.message}") if solution.fallback else (OK, "ok")
        values = {
            **solution_values(solution),
            "control": "closed loop",
            "plan_status": "finished" if timeline is not None and t >= timeline.end_time else "walking",
            "plan_steps": len(self.plan),
            "method": s.method,
            "horizon_steps": s.horizon_steps,
        }
        return diagnostic_status(CONTROLLER_STATUS, CONTROLLER_NODE, level, message, values)
