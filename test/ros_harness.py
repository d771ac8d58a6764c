"""Helpers of the ROS integration tests: node processes, a test-side node, recorders.

Each test gets its own ROS domain (see :func:`allocate_domain`), starts the
nodes under test as separate processes (:class:`NodeProcess`: ``python -m
<module> --ros-args ...``, logs in files, SIGTERM then SIGKILL) and talks to
them through a :class:`TestNode` spun by an EventsExecutor in a background
thread. Recorders keep every message (as a compact :class:`Sample`) with its
receipt time; :func:`wait_for` polls a predicate with a timeout (never a
fixed sleep, discovery can take a few seconds). Time is ROS time in seconds
unless a name says ``monotonic``: the system clock, or in lockstep (the
default of :func:`start_walk_nodes`) the simulated time the fake robot owns
and publishes on ``/clock`` (both nodes and the test node on ``use_sim_time``):
it advances one control period only once the mpc node has answered the
robot's state, so a loaded machine slows a walk down but cannot change it.
Waits for what happens in a walk are on that clock (:func:`wait_until_ros_time`),
with wall-clock timeouts generous enough to be a safety net only
(:data:`SIM_TIMEOUT_FACTOR`); a test that needs something done at one
instant pauses the simulation there (:func:`pause_at`, :func:`resume`).
:class:`Lifecycle` drives a managed node through its lifecycle services.

Facts this relies on (measured, /work/shared/ros-on-pypi.md): no fork after
``rclpy.init`` (processes are started with ``subprocess``), children need
``HOME``/``ROS_LOG_DIR``, matches can take 2-3 s. Measured here as well: a
latched plan published as soon as the publisher sees its subscribers can
still reach them 1.3-2.1 s later (see :func:`confirm_plan_link`), and rcl
applies ``--params-file`` and ``-p`` in command-line order (see
:func:`lipm_mpc_ros.ros.processes.ros_args`, which builds the command lines).
"""

from __future__ import annotations

import fcntl
import math
import os
import subprocess
import tempfile
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PolygonStamped, PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry, Path as PathMsg
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from lipm_mpc_ros.ros import processes as node_processes

REPO = Path(__file__).resolve().parents[1]
MPC_MODULE = "lipm_mpc_ros.ros.mpc_node"
FAKE_ROBOT_MODULE = "lipm_mpc_ros.ros.fake_robot_node"
PLAN_PUBLISHER_MODULE = "lipm_mpc_ros.ros.footstep_plan_publisher"
MPC_NAME = "lipm_mpc"
FAKE_ROBOT_NAME = "fake_robot"
#: The nodes' diagnostics statuses: named by the node's full name (lipm_mpc_ros.ros.diagnostics.status_name).
MPC_STATUS = "/lipm_mpc: controller"
ROBOT_STATUS = "/fake_robot: balance"
WORLD = "odom"

OK, WARN, ERROR = 0, 1, 2

#: The latched plan topic: reliable + transient local, depth 1 (spec).
PLAN_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Recorders: reliable, deep enough for a burst at 100 Hz.
RECORD_QOS = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
#: Wall-clock seconds a parameter request waits for its response before it is sent again (:class:`ParameterClient`).
PARAMETER_RETRY = 3.0
#: Wall-clock seconds allowed per simulated second in the waits on simulated time (a safety net, not a figure).
SIM_TIMEOUT_FACTOR = 30.0
#: Wall-clock seconds added to every wait on simulated time (node start, discovery).
SIM_TIMEOUT_MARGIN = 60.0


def now_monotonic() -> float:
    return time.monotonic()


# ---------------------------------------------------------------------- domains
_DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "lipm_mpc_ros_test_domains"


class DomainLease:
    """A ROS domain id in 100..199 held through a lock file (safe across xdist workers)."""

    def __init__(self, key: str, low: int = 100, count: int = 100) -> None:
        _DOMAIN_LOCKS.mkdir(exist_ok=True)
        start = zlib.crc32(key.encode()) % count
        for k in range(count):
            domain = low + (start + k) % count
            handle = open(_DOMAIN_LOCKS / f"{domain}.lock", "w")
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            self.domain_id, self._handle = domain, handle
            return
        raise RuntimeError(f"no free ROS domain id in {low}..{low + count - 1}")

    def release(self) -> None:
        if self._handle is not None:
            fcntl.flock(self._handle, fcntl.LOCK_UN)
            self._handle.close()
            self._handle = None


def allocate_domain(key: str) -> DomainLease:
    """A free domain id for the test ``key`` (100 + crc32(key) mod 100, next free one)."""
    return DomainLease(key)


# -------------------------------------------------------------------- processes
def child_env(domain_id: int, log_dir: Path) -> dict[str, str]:
    """A node's environment: domain ``domain_id``, discovery on loopback whatever the environment says,
    unbuffered output, ROS logs under ``log_dir``."""
    return node_processes.child_env(domain_id, log_dir, force_localhost=True, unbuffered=True)


class NodeProcess:
    """A node started as ``python -m module --ros-args ...``; output in files."""

    def __init__(self, module: str, name: str, params: Mapping[str, Any] | None, extra_args: Sequence[str],
                 domain_id: int, log_dir: Path, pre_args: Sequence[str] = ()) -> None:
        self.module, self.name = module, name
        log_dir.mkdir(parents=True, exist_ok=True)
        self.stdout_path = log_dir / f"{name}.stdout.log"
        self.stderr_path = log_dir / f"{name}.stderr.log"
        self.command = node_processes.node_command(module, params, extra_args, pre_args, name)
        self._out = open(self.stdout_path, "wb")
        self._err = open(self.stderr_path, "wb")
        self.process = subprocess.Popen(
            self.command, stdout=self._out, stderr=self._err, stdin=subprocess.DEVNULL,
            env=child_env(domain_id, log_dir / "ros"), cwd=str(REPO))
        self.started = now_monotonic()
        self.killed = False

    @property
    def pid(self) -> int:
        return self.process.pid

    def alive(self) -> bool:
        return self.process.poll() is None

    @property
    def returncode(self) -> int | None:
        return self.process.poll()

    def stop(self, timeout: float = 5.0) -> int:
        """SIGTERM, wait ``timeout`` s, then SIGKILL; the exit code (negative: killed by signal)."""
        if node_processes.terminate(self.process, timeout):
            self.killed = True
        for handle in (self._out, self._err):
            if not handle.closed:
                handle.close()
        return self.process.returncode

    def output(self) -> str:
        text = []
        for path in (self.stdout_path, self.stderr_path):
            try:
                text.append(path.read_text(errors="replace"))
            except OSError:
                pass
        return "\n".join(text)

    def tail(self, lines: int = 40) -> str:
        parts = []
        for label, path in (("stdout", self.stdout_path), ("stderr", self.stderr_path)):
            try:
                content = path.read_text(errors="replace").splitlines()
            except OSError:
                content = ["<missing>"]
            parts.append(f"--- {self.name} {label} (last {lines} lines of {len(content)}) ---")
            parts.extend(content[-lines:])
        return "\n".join(parts)


# ------------------------------------------------------------------------ waits
def wait_for(predicate: Callable[[], Any], timeout: float, message: str = "", interval: float = 0.01,
             processes: Iterable[NodeProcess] = ()) -> Any:
    """Poll ``predicate`` until it returns a truthy value (returned) or ``timeout`` s pass.

    Fails early if one of ``processes`` exits.
    """
    deadline = now_monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        for proc in processes:
            if not proc.alive():
                raise AssertionError(f"{proc.name} exited with code {proc.returncode} while waiting"
                                     f" for: {message or predicate}\n{proc.tail()}")
        if now_monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for: {message or predicate}")
        time.sleep(interval)


# -------------------------------------------------------------------- recorders
class Sample(NamedTuple):
    """A message kept compact (a stored ROS message is dozens of Python objects, and
    the garbage collector's pauses over 10^5 of them delayed the test node's receipt
    of messages by 100-250 ms).

    ``stamp`` is the header stamp (ROS time, s); ``x, y, z`` the point, vector or
    position; ``vx, vy`` a velocity (Odometry); ``n`` the number of poses or points
    (Path, PolygonStamped).
    """

    stamp: float
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    n: int = 0


def sample_of(msg: Any) -> Sample:
    """The :class:`Sample` of a Vector3Stamped, PointStamped, Odometry, Path or PolygonStamped."""
    stamp = stamp_seconds(msg.header.stamp)
    if isinstance(msg, Vector3Stamped):
        v = msg.vector
        return Sample(stamp, v.x, v.y, v.z)
    if isinstance(msg, PointStamped):
        p = msg.point
        return Sample(stamp, p.x, p.y, p.z)
    if isinstance(msg, Odometry):
        p, v = msg.pose.pose.position, msg.twist.twist.linear
        return Sample(stamp, p.x, p.y, p.z, v.x, v.y)
    if isinstance(msg, PathMsg):
        first = msg.poses[0].pose.position if msg.poses else None
        return Sample(stamp, first.x if first else math.nan, first.y if first else math.nan, n=len(msg.poses))
    if isinstance(msg, PolygonStamped):
        return Sample(stamp, n=len(msg.polygon.points))
    raise TypeError(f"no compact form for {type(msg).__name__}")


class Recorder:
    """Every message of one topic with its receipt time (monotonic s).

    With ``compact`` (the default for streams), messages are kept as :class:`Sample`.
    """

    def __init__(self, topic: str, compact: bool = True) -> None:
        self.topic = topic
        self.compact = compact
        self.messages: list[Any] = []
        self.receipt: list[float] = []
        self._lock = threading.Lock()

    def callback(self, msg: Any) -> None:
        t = now_monotonic()
        item = sample_of(msg) if self.compact else msg
        with self._lock:
            self.messages.append(item)
            self.receipt.append(t)

    def __len__(self) -> int:
        return len(self.receipt)

    def snapshot(self) -> tuple[list[Any], list[float]]:
        with self._lock:
            return list(self.messages), list(self.receipt)

    def last(self) -> Any | None:
        with self._lock:
            return self.messages[-1] if self.messages else None

    def since(self, t_monotonic: float) -> list[Any]:
        """Messages received at or after ``t_monotonic``."""
        msgs, times = self.snapshot()
        return [m for m, t in zip(msgs, times) if t >= t_monotonic]

    def stamped_since(self, t_ros: float) -> list[Any]:
        """Samples whose header stamp is at or after ``t_ros`` (ROS time, s)."""
        return [m for m in self.snapshot()[0] if m.stamp >= t_ros]


@dataclass
class Status:
    """One DiagnosticStatus as the tests read it."""

    receipt: float  # monotonic s
    stamp: float  # ROS time of the array, s
    name: str
    level: int
    message: str
    hardware_id: str
    values: dict[str, str]

    def value(self, key: str, default: str | None = None) -> str | None:
        return self.values.get(key, default)

    def number(self, key: str) -> float:
        return float(self.values[key])

    def text(self) -> str:
        """Message and values, lower case: where a reason is looked for."""
        return (self.message + " " + " ".join(f"{k}={v}" for k, v in self.values.items())).lower()


def level_of(raw: Any) -> int:
    if isinstance(raw, (bytes, bytearray)):
        return raw[0] if raw else 0
    return int(raw)


class DiagnosticsRecorder(Recorder):
    """``/diagnostics``: each DiagnosticStatus flattened into a :class:`Status`."""

    def __init__(self) -> None:
        super().__init__("/diagnostics", compact=False)
        self.statuses: list[Status] = []

    def callback(self, msg: DiagnosticArray) -> None:
        t = now_monotonic()
        stamp = stamp_seconds(msg.header.stamp)
        parsed = [Status(t, stamp, s.name, level_of(s.level), s.message, s.hardware_id,
                         {kv.key: kv.value for kv in s.values}) for s in msg.status]
        with self._lock:
            self.receipt.append(t)
            self.statuses.extend(parsed)

    def of(self, name: str, since: float | None = None) -> list[Status]:
        """Statuses named ``name`` (received at or after monotonic ``since``)."""
        with self._lock:
            statuses = list(self.statuses)
        return [s for s in statuses if s.name == name and (since is None or s.receipt >= since)]

    def latest(self, name: str) -> Status | None:
        found = self.of(name)
        return found[-1] if found else None


# ------------------------------------------------------------------ conversions
def stamp_seconds(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def set_stamp(stamp: Any, seconds: float) -> None:
    ns = int(round(seconds * 1e9))
    stamp.sec, stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000


def quaternion_z(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def raw_path(steps: Sequence[tuple], frame: str = WORLD, stamp: float = 0.0) -> PathMsg:
    """A footstep Path built by hand (for malformed plans the converter cannot make).

    Each step is ``(foot_id, x, y, yaw, t)`` with ``t`` absolute ROS time (s),
    or ``(foot_id, x, y, (qx, qy, qz, qw), t)`` to give the quaternion itself.
    """
    msg = PathMsg()
    msg.header.frame_id = frame
    set_stamp(msg.header.stamp, stamp)
    for foot, x, y, yaw, t in steps:
        pose = PoseStamped()
        pose.header.frame_id = foot
        set_stamp(pose.header.stamp, t)
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        q = yaw if isinstance(yaw, tuple) else quaternion_z(yaw)
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in q)
        msg.poses.append(pose)
    return msg


def plan_steps(plan) -> list[tuple]:
    """A core FootstepPlan as ``raw_path`` steps (foot ids ``left``/``right``)."""
    return [(s.foot, s.x, s.y, s.yaw, s.t) for s in plan.steps]


def plan_message(plan, t0: float = 0.0, frame: str = WORLD,
                 foot_ids: tuple[str, str] = ("left", "right")) -> PathMsg:
    """``plan`` (touchdown times relative to ``t0``, absolute ROS time in s) as a footstep Path.

    Goes through the nodes' own converter,
    ``lipm_mpc_ros.ros.messages.plan_to_path(plan, frame, foot_ids, t0)``.
    """
    from lipm_mpc_ros.ros import messages as ros_messages

    return ros_messages.plan_to_path(plan, frame, foot_ids, t0)


def position_xy(sample: Sample) -> np.ndarray:
    return np.array([sample.x, sample.y])


def jerk_xyz(sample: Sample) -> np.ndarray:
    return np.array([sample.x, sample.y, sample.z])


# -------------------------------------------------------------------- test node
class StateSource:
    """Publishes ``com_state`` at a fixed rate from the test node (a robot at a given state).

    ``set()`` changes the state, ``pause()``/``resume()`` stop and restart the
    stream, ``inject(n, com, velocity)`` adds ``n`` extra messages with those
    (possibly non-finite) values, one per period, besides the good ones.
    """

    def __init__(self, test_node: TestNode, rate: float = 100.0, com=(0.0, 0.0), velocity=(0.0, 0.0),
                 topic: str = "com_state", frame: str = WORLD) -> None:
        self._node = test_node
        self.frame = frame
        self.publisher = test_node.node.create_publisher(Odometry, topic, 10)
        self.com, self.velocity = tuple(com), tuple(velocity)
        self.active = True
        self.published = 0
        self.injected = 0
        self._inject: list[tuple[tuple, tuple]] = []
        self._lock = threading.Lock()
        self.timer = test_node.node.create_timer(1.0 / rate, self._tick)

    def message(self, com, velocity, stamp: float | None = None) -> Odometry:
        msg = Odometry()
        msg.header.frame_id = self.frame
        msg.child_frame_id = "com"
        set_stamp(msg.header.stamp, self._node.now() if stamp is None else stamp)
        msg.pose.pose.position.x, msg.pose.pose.position.y = float(com[0]), float(com[1])
        msg.pose.pose.orientation.w = 1.0
        msg.twist.twist.linear.x, msg.twist.twist.linear.y = float(velocity[0]), float(velocity[1])
        return msg

    def _tick(self) -> None:
        with self._lock:
            active, com, velocity = self.active, self.com, self.velocity
            bad = self._inject.pop(0) if self._inject else None
        if active:
            self.publisher.publish(self.message(com, velocity))
            self.published += 1
        if bad is not None:
            self.publisher.publish(self.message(*bad))
            self.injected += 1

    def set(self, com=None, velocity=None) -> None:
        with self._lock:
            if com is not None:
                self.com = tuple(com)
            if velocity is not None:
                self.velocity = tuple(velocity)

    def pause(self) -> None:
        with self._lock:
            self.active = False

    def resume(self) -> None:
        with self._lock:
            self.active = True

    def wait_matched(self, node_name: str, timeout: float = 10.0, processes=()) -> None:
        """Until the publisher is matched with every subscription the graph shows on its topic, ``node_name``'s
        included: messages published before the match are lost (a new publisher takes 1-3 s on a busy machine)."""
        def matched() -> bool:
            infos = self._node.node.get_subscriptions_info_by_topic(self.publisher.topic_name)
            return any(info.node_name == node_name for info in infos) \
                and self.publisher.get_subscription_count() >= len(infos)
        wait_for(matched, timeout, f"{self.publisher.topic_name} matched with {node_name}", processes=processes)

    def inject(self, count: int, com, velocity) -> None:
        with self._lock:
            self._inject.extend([(tuple(com), tuple(velocity))] * count)

    def pending(self) -> int:
        with self._lock:
            return len(self._inject)


class TestNode:
    """The tests' own rclpy node in a private context, spun in a background thread."""

    __test__ = False  # not a pytest class

    def __init__(self, domain_id: int, name: str = "integration_test") -> None:
        os.environ["ROS_DOMAIN_ID"] = str(domain_id)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._errors: list[BaseException] = []
        self._thread = threading.Thread(target=self._spin, name="test-node-spin", daemon=True)
        self._thread.start()
        self.recorders: dict[str, Recorder] = {}
        self.publishers: dict[str, Any] = {}

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception as error:  # keep spinning; the test sees it in .errors
                self._errors.append(error)

    def now(self) -> float:
        """ROS time of the node clock, in s (simulated, 0 before the first ``/clock``, after :meth:`use_sim_time`)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def use_sim_time(self) -> None:
        """Follow ``/clock`` from now on (the fake robot's, in lockstep)."""
        result = self.node.set_parameters([Parameter("use_sim_time", value=True)])[0]
        assert result.successful, result.reason

    @property
    def sim_time(self) -> bool:
        return bool(self.node.get_parameter("use_sim_time").value)

    # recorders ---------------------------------------------------------------
    def record(self, topic: str, msg_type: type, qos: QoSProfile = RECORD_QOS) -> Recorder:
        if topic not in self.recorders:
            if msg_type is DiagnosticArray:
                recorder = DiagnosticsRecorder()
            else:
                recorder = Recorder(topic, compact=not (msg_type is PathMsg and qos is PLAN_QOS))
            self.node.create_subscription(msg_type, topic, recorder.callback, qos)
            self.recorders[topic] = recorder
        return self.recorders[topic]

    def record_jerk(self) -> Recorder:
        return self.record("jerk_command", Vector3Stamped)

    def record_com_state(self) -> Recorder:
        return self.record("com_state", Odometry)

    def record_true_zmp(self) -> Recorder:
        return self.record("true_zmp", PointStamped)

    def record_diagnostics(self) -> DiagnosticsRecorder:
        return self.record("/diagnostics", DiagnosticArray)  # type: ignore[return-value]

    def record_predicted_com(self) -> Recorder:
        return self.record("predicted_com", PathMsg)

    def record_zmp_reference(self) -> Recorder:
        return self.record("zmp_reference", PointStamped)

    def record_support_polygon(self) -> Recorder:
        return self.record("support_polygon", PolygonStamped)

    def record_plan(self) -> Recorder:
        return self.record("footstep_plan", PathMsg, PLAN_QOS)

    # publishers --------------------------------------------------------------
    def publisher(self, topic: str, msg_type: type, qos: QoSProfile | int = 10):
        if topic not in self.publishers:
            self.publishers[topic] = self.node.create_publisher(msg_type, topic, qos)
        return self.publishers[topic]

    @property
    def plan_publisher(self):
        return self.publisher("footstep_plan", PathMsg, PLAN_QOS)

    def publish_plan(self, msg: PathMsg) -> None:
        self.plan_publisher.publish(msg)

    def publish_push(self, vx: float, vy: float, at: float | None = None) -> None:
        """A CoM velocity change (m/s) for the fake robot, stamped ``at`` (ROS time, s; default now): in
        lockstep it takes effect at that simulated instant if it has not passed."""
        msg = Vector3Stamped()
        msg.header.frame_id = WORLD
        set_stamp(msg.header.stamp, self.now() if at is None else at)
        msg.vector.x, msg.vector.y = float(vx), float(vy)
        self.publisher("push", Vector3Stamped).publish(msg)

    def state_source(self, **kwargs) -> StateSource:
        return StateSource(self, **kwargs)

    def wait_for_subscribers(self, publisher, count: int, timeout: float = 10.0, processes=()) -> None:
        wait_for(lambda: publisher.get_subscription_count() >= count, timeout,
                 f"{count} subscriber(s) on {publisher.topic_name}", processes=processes)

    # parameters --------------------------------------------------------------
    def parameter_client(self, node_name: str = MPC_NAME, timeout: float = 10.0) -> ParameterClient:
        client = ParameterClient(self, node_name)
        assert client.client.wait_for_services(timeout_sec=timeout), f"parameter services of {node_name} not ready"
        return client

    # teardown ----------------------------------------------------------------
    @property
    def errors(self) -> list[BaseException]:
        return list(self._errors)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        try:
            self.executor.shutdown()
        except Exception:
            pass
        try:
            self.node.destroy_node()
        finally:
            if self.context.ok():
                rclpy.shutdown(context=self.context)


class ParameterClient:
    """Blocking wrappers of ``AsyncParameterClient`` (the executor thread completes the futures).

    A request that has no response within :data:`PARAMETER_RETRY` s is sent
    again, until ``timeout``: a client that sees the parameter services may
    still send its request before the server has matched the client's response
    reader, and that response is lost (the discovery race of ROS 2 services,
    ros2/rmw_fastrtps#390, ros2/rmw_connextdds#132; once in a fresh-clone run
    here: a get that never came back). Every call here is idempotent (a get, a
    list, a describe, a set of one value), so sending it twice is harmless.
    """

    def __init__(self, test_node: TestNode, node_name: str) -> None:
        self.node_name = node_name
        self.client = AsyncParameterClient(test_node.node, node_name)

    @staticmethod
    def _call(request: Callable[[], Any], timeout: float):
        deadline = now_monotonic() + timeout
        while True:
            future = request()
            attempt_end = min(deadline, now_monotonic() + PARAMETER_RETRY)
            while not future.done() and now_monotonic() < attempt_end:
                time.sleep(0.005)
            if future.done():
                return future.result()
            if now_monotonic() >= deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for: parameter service response")

    def set(self, name: str, value: Any, timeout: float = 15.0):
        """Set one parameter; the SetParametersResult."""
        response = self._call(lambda: self.client.set_parameters([Parameter(name, value=value)]), timeout)
        return response.results[0]

    def get(self, names: Sequence[str], timeout: float = 15.0) -> dict[str, Any]:
        response = self._call(lambda: self.client.get_parameters(list(names)), timeout)
        return {name: parameter_value(v) for name, v in zip(names, response.values)}

    def describe(self, names: Sequence[str], timeout: float = 15.0) -> dict[str, Any]:
        response = self._call(lambda: self.client.describe_parameters(list(names)), timeout)
        return {d.name: d for d in response.descriptors}

    def list(self, timeout: float = 15.0) -> list[str]:
        response = self._call(lambda: self.client.list_parameters(), timeout)
        return list(response.result.names)


def parameter_value(value) -> Any:
    """The Python value of an rcl_interfaces ParameterValue."""
    from rcl_interfaces.msg import Parameter as ParameterMsg

    return Parameter.from_parameter_msg(ParameterMsg(name="p", value=value)).value


# ----------------------------------------------------------------- the fixture
class RosSession:
    """What a test uses: its domain, its test node, its node processes, its log dir."""

    def __init__(self, domain_id: int, log_dir: Path) -> None:
        self.domain_id = domain_id
        self.log_dir = log_dir
        self.processes: list[NodeProcess] = []
        self.node = TestNode(domain_id)

    def start_node(self, module: str, name: str, params: Mapping[str, Any] | None = None,
                   extra_args: Sequence[str] = (), pre_args: Sequence[str] = ()) -> NodeProcess:
        proc = NodeProcess(module, name, params, extra_args, self.domain_id, self.log_dir, pre_args)
        self.processes.append(proc)
        return proc

    def start_mpc(self, params: Mapping[str, Any] | None = None, extra_args: Sequence[str] = ()) -> NodeProcess:
        return self.start_node(MPC_MODULE, MPC_NAME, params, extra_args)

    def start_fake_robot(self, params: Mapping[str, Any] | None = None, extra_args: Sequence[str] = ()) -> NodeProcess:
        return self.start_node(FAKE_ROBOT_MODULE, FAKE_ROBOT_NAME, params, extra_args)

    def wait_for(self, predicate: Callable[[], Any], timeout: float, message: str = "") -> Any:
        """:func:`wait_for`, failing early when one of this session's nodes exits."""
        return wait_for(predicate, timeout, message, processes=[p for p in self.processes if p.alive()])

    def tails(self, lines: int = 40) -> str:
        return "\n".join(p.tail(lines) for p in self.processes)

    def close(self) -> None:
        for proc in reversed(self.processes):
            proc.stop()
        self.node.close()


# ---------------------------------------------------------------- lifecycle
class Lifecycle:
    """Blocking clients of a managed node's standard services (the test node's executor completes them):
    ``<node>/change_state``, ``get_state``, ``get_available_transitions`` (what ``ros2 lifecycle`` calls)."""

    def __init__(self, ros: RosSession, node_name: str = MPC_NAME, timeout: float = 30.0) -> None:
        from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

        node = ros.node.node
        self.change = node.create_client(ChangeState, f"/{node_name}/change_state")
        self.get = node.create_client(GetState, f"/{node_name}/get_state")
        self.transitions = node.create_client(GetAvailableTransitions, f"/{node_name}/get_available_transitions")
        for client in (self.change, self.get, self.transitions):
            assert client.wait_for_service(timeout_sec=timeout), f"{client.srv_name} not available"

    @staticmethod
    def _call(client, request, timeout: float = 10.0):
        future = client.call_async(request)
        wait_for(future.done, timeout, f"{client.srv_name} response")
        return future.result()

    def set(self, transition: int) -> bool:
        """Trigger ``transition`` (a ``lifecycle_msgs/Transition`` id); whether it succeeded."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        return self._call(self.change, ChangeState.Request(transition=Transition(id=transition))).success

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState

        return self._call(self.get, GetState.Request()).current_state.label

    def available(self) -> list[str]:
        from lifecycle_msgs.srv import GetAvailableTransitions

        return [t.transition.label for t in self._call(self.transitions,
                                                       GetAvailableTransitions.Request()).available_transitions]


# ------------------------------------------------------------- common checks
def check_jerks_finite(jerk: Recorder) -> int:
    """All jerk commands finite with z = 0; returns how many."""
    msgs, _ = jerk.snapshot()
    values = np.array([jerk_xyz(m) for m in msgs]) if msgs else np.zeros((0, 3))
    assert np.all(np.isfinite(values)), "non-finite jerk_command"
    if len(values):
        assert np.all(values[:, 2] == 0.0), "jerk_command.z must be 0"
    return len(values)


def arrival_figures(receipt: Sequence[float], t_from: float, t_to: float, period: float) -> dict[str, float]:
    """Count, expected count and gaps (s) of messages received in [t_from, t_to] (monotonic)."""
    times = np.array([t for t in receipt if t_from <= t <= t_to])
    window = t_to - t_from
    gaps = np.diff(times) if len(times) > 1 else np.array([window])
    worst = int(np.argmax(gaps))
    return {
        "count": int(len(times)),
        "expected": window / period,
        "ratio": len(times) / (window / period),
        "rate_hz": len(times) / window,
        "max_gap_s": float(gaps.max()),
        "max_gap_at_s": float(times[worst] - t_from) if len(times) > 1 else 0.0,
        "p99_gap_s": float(np.percentile(gaps, 99)),
        "median_gap_s": float(np.median(gaps)),
    }


# ------------------------------------------------------------------ walking
@dataclass
class WalkSetup:
    """Nodes and recorders of a closed-loop walk (fake robot + MPC)."""

    mpc: NodeProcess
    robot: NodeProcess
    jerk: Recorder
    com: Recorder
    true_zmp: Recorder | None
    diagnostics: DiagnosticsRecorder
    lockstep: bool = False


def lockstep_params(mpc_params: Mapping[str, Any] | None, robot_params: Mapping[str, Any] | None,
                    lockstep: bool = True) -> tuple[dict[str, Any], dict[str, Any]]:
    """The nodes' parameters with lockstep added: the robot owns the clock, both nodes on ``use_sim_time``.

    The robot's step is the mpc node's ``control_period`` (given or its default). The solver's time budget
    is wall-clock time, which lockstep does not stop: unless a test sets it, it is 1 s there, so that a loaded
    machine cannot turn a solve into a fallback (what the budget does is tested where it is set).
    """
    mpc, robot = dict(mpc_params or {}), dict(robot_params or {})
    if lockstep:
        from lipm_mpc_ros.settings import ControllerSettings

        period = mpc.get("control_period", ControllerSettings().control_period)
        mpc.setdefault("use_sim_time", True)
        mpc.setdefault("solver_time_budget", 1.0)
        robot = {"lockstep": True, "use_sim_time": True, "lockstep_period": period, **robot}
    return mpc, robot


def start_walk_nodes(ros: RosSession, mpc_params: Mapping[str, Any] | None = None,
                     robot_params: Mapping[str, Any] | None = None, mpc_args: Sequence[str] = (),
                     timeout: float = 30.0, record_true_zmp: bool = False, lockstep: bool = True,
                     robot_args: Sequence[str] = ()) -> WalkSetup:
    """Start the fake robot and the MPC node (in lockstep unless told otherwise, the test node on the
    simulated clock); return once both publish and the mpc node sees the plan topic (the fake robot reads no
    plan: its feet follow the mpc node's ``walking_trajectory``)."""
    node = ros.node
    setup = WalkSetup(
        mpc=None, robot=None,  # type: ignore[arg-type]
        jerk=node.record_jerk(), com=node.record_com_state(), true_zmp=None,  # type: ignore[arg-type]
        diagnostics=node.record_diagnostics())
    if record_true_zmp:
        setup.true_zmp = node.record_true_zmp()
    mpc_params, robot_params = lockstep_params(mpc_params, robot_params, lockstep)
    setup.lockstep = lockstep
    if lockstep:
        node.use_sim_time()
    setup.robot = ros.start_fake_robot(robot_params, robot_args)
    setup.mpc = ros.start_mpc(mpc_params, mpc_args)
    wait_nodes_ready(ros, setup, timeout)
    return setup


def wait_nodes_ready(ros: RosSession, setup: WalkSetup, timeout: float = 30.0, plan_subscribers: int = 1) -> None:
    ros.wait_for(lambda: len(setup.jerk) > 0, timeout, "first jerk_command from the mpc node")
    ros.wait_for(lambda: len(setup.com) > 0, timeout, "first com_state from the fake robot")
    wait_for_sim_clock(ros, timeout)
    ros.wait_for(lambda: setup.diagnostics.of(MPC_STATUS) and setup.diagnostics.of(ROBOT_STATUS), timeout,
                 "diagnostics of both nodes")
    ros.node.wait_for_subscribers(ros.node.plan_publisher, plan_subscribers, timeout,
                                  processes=ros.processes)


def wait_for_sim_clock(ros: RosSession, timeout: float = 30.0) -> None:
    """On the simulated clock, wait until the test node has received a ``/clock`` (its time reads 0 before)."""
    if ros.node.sim_time:
        ros.wait_for(lambda: ros.node.now() > 0.0, timeout, "the simulated clock")


def stance_plan(plan, t: float):
    """The initial stance of ``plan`` alone, both touchdowns at ``t``: standing where the walk starts."""
    from lipm_mpc_ros.footsteps import Footstep, FootstepPlan

    return FootstepPlan(tuple(Footstep(s.foot, s.x, s.y, s.yaw, t) for s in plan.steps[:2]))


def confirm_plan_link(ros: RosSession, diagnostics: DiagnosticsRecorder, plan, robot: bool = True,
                      timeout: float = 10.0) -> float:
    """Make sure the nodes' plan subscriptions have matched the test's publisher; the time it took (s).

    A publisher that sees its subscribers matched does not mean the subscribers
    have matched it: a plan published then can reach them 1-3 s later (the
    reliable repair of a late reader match; measured 1.3-1.5 s here). So the
    test first publishes the initial stance of ``plan`` alone (harmless: the
    robot stands there already) and waits until the mpc node reports a
    2-step plan and the fake robot knows its support polygon (its feet are
    where the node's ``walking_trajectory`` of that stance put them); a plan
    published next arrives at once.
    """
    t = time.monotonic()
    ros.node.publish_plan(plan_message(stance_plan(plan, ros.node.now() - 1.0), 0.0))
    ros.wait_for(lambda: any(s.value("plan_steps") == "2" for s in diagnostics.of(MPC_STATUS, t)), timeout,
                 "mpc node got the stance plan")
    if robot:
        ros.wait_for(lambda: any(math.isfinite(float(s.value("zmp_margin_m", "nan")))
                                 for s in diagnostics.of(ROBOT_STATUS, t)), timeout,
                     "fake robot's feet on the stance")
    return time.monotonic() - t


def publish_walk(ros: RosSession, plan, delay: float = 0.5, diagnostics: DiagnosticsRecorder | None = None,
                 robot: bool = True):
    """Publish ``plan`` (times relative to its start) to start ``delay`` s from now; the absolute plan.

    With ``diagnostics``, :func:`confirm_plan_link` first.
    """
    relative = plan.shifted(-plan.steps[0].t)
    wait_for_sim_clock(ros)  # before the first /clock the test node's time is 0: the plan would come 100 s late
    if diagnostics is not None:
        confirm_plan_link(ros, diagnostics, relative, robot)
    t0 = ros.node.now() + delay
    ros.node.publish_plan(plan_message(relative, t0))
    return relative.shifted(t0)


def wait_until_ros_time(ros: RosSession, t: float, margin: float | None = None) -> None:
    """Wait until the test node's clock reads ``t`` (s).

    On the simulated clock the wall-clock timeout is :data:`SIM_TIMEOUT_FACTOR`
    times the simulated time to go plus :data:`SIM_TIMEOUT_MARGIN`: a safety
    net (a load that slows the simulation down does not change what happens in it).
    """
    ahead = max(t - ros.node.now(), 0.0)
    if ros.node.sim_time:
        timeout = ahead * SIM_TIMEOUT_FACTOR + (SIM_TIMEOUT_MARGIN if margin is None else margin)
    else:
        timeout = ahead + (30.0 if margin is None else margin)
    ros.wait_for(lambda: ros.node.now() >= t, timeout, f"ROS time {t:.2f}")


def robot_client(ros: RosSession) -> ParameterClient:
    """The fake robot's parameter client (made once per session)."""
    client = ros.node.__dict__.get("_robot_client")
    if client is None:
        client = ros.node.parameter_client(FAKE_ROBOT_NAME, timeout=30.0)
        ros.node.__dict__["_robot_client"] = client
    return client


def pause_at(ros: RosSession, diagnostics: DiagnosticsRecorder, t: float, exact: bool = False,
             period: float = 0.01) -> float:
    """Lockstep: hold the simulation once its time reaches ``t`` (s); returns the time it holds at.

    The simulation holds at the first step at or after ``t`` (if ``t`` has
    passed when the robot gets the request, at its current step: with
    ``exact``, that fails the test, as a pause later than one step ``period``
    after ``t``).
    """
    result = robot_client(ros).set("lockstep_pause_at", float(t))
    assert result.successful, result.reason
    since = time.monotonic()
    status = ros.wait_for(lambda: next((s for s in diagnostics.of(ROBOT_STATUS, since)
                                        if s.value("clock") == "lockstep paused"
                                        and s.number("sim_time_s") >= t - 1e-6), None),
                          max(t - ros.node.now(), 0.0) * SIM_TIMEOUT_FACTOR + SIM_TIMEOUT_MARGIN,
                          f"the simulation paused at {t:.2f} s")
    at = status.number("sim_time_s")
    assert not exact or at < t + period - 1e-6, f"paused at {at:.3f} s, asked for {t:.3f} s: the request came late"
    return at


def resume(ros: RosSession, until: float = 0.0) -> None:
    """Lockstep: let the simulation run again (up to ``until`` s, if given)."""
    result = robot_client(ros).set("lockstep_pause_at", float(until))
    assert result.successful, result.reason


def wait_plan_status(ros: RosSession, diagnostics: DiagnosticsRecorder, predicate: Callable[[Status], bool],
                     since: float, timeout: float = 3.0, message: str = "") -> Status:
    """The first mpc status received after monotonic ``since`` that satisfies ``predicate``."""
    def found():
        for status in diagnostics.of(MPC_STATUS, since):
            if predicate(status):
                return status
        return None
    return ros.wait_for(found, timeout, message or "mpc diagnostics status")


def stamp_figures(stamps: Sequence[float], t_from: float, t_to: float, period: float) -> dict[str, float]:
    """:func:`arrival_figures` of the commands by the state each answers: distinct stamps in [t_from, t_to] (s).

    In lockstep a command's stamp is the simulated instant it was computed
    for, so these are the control loop's figures in simulated time.
    """
    return arrival_figures(sorted({round(t, 9) for t in stamps}), t_from, t_to, period)


def walk_figures(setup: WalkSetup, plan, t_from: float, t_to: float, period: float) -> dict[str, Any]:
    """The figures of a finished walk; ``t_from``/``t_to``: window of the jerk count, ROS time in lockstep
    (the commands' stamps), else monotonic (their receipt)."""
    last_com = setup.com.last()
    com = position_xy(last_com)
    velocity = np.array([last_com.vx, last_com.vy])
    robot = setup.diagnostics.of(ROBOT_STATUS)
    if setup.lockstep:
        mpc = [s for s in setup.diagnostics.of(MPC_STATUS) if t_from <= s.stamp]
    else:
        mpc = setup.diagnostics.of(MPC_STATUS, t_from)
    solve = np.array([s.number("solve_time_us") for s in mpc if "solve_time_us" in s.values]) if mpc else np.zeros(1)
    margins = [m for s in robot if "zmp_margin_m" in s.values and math.isfinite(m := s.number("zmp_margin_m"))]
    t0 = plan.steps[0].t
    if setup.lockstep:
        stamps = [m.stamp for m in setup.jerk.snapshot()[0] if t_from <= m.stamp <= t_to]
        figures = stamp_figures(stamps, t_from, t_to, period)
        # A command whose stamp another one carries already was not triggered by a new state (a watchdog tick).
        figures["repeated_stamps"] = len(stamps) - len({round(t, 9) for t in stamps})
        before = [s for s in robot if s.stamp < t_from and "lockstep_timeouts" in s.values]
        if before and "lockstep_timeouts" in robot[-1].values:
            figures["lockstep_timeouts_in_window"] = (int(robot[-1].value("lockstep_timeouts"))
                                                      - int(before[-1].value("lockstep_timeouts")))
        else:
            figures["lockstep_timeouts_in_window"] = None  # no robot status before the window
    else:
        figures = arrival_figures(setup.jerk.snapshot()[1], t_from, t_to, period)
        stamps = [m.stamp for m, t in zip(*setup.jerk.snapshot()) if t_from <= t <= t_to]
    figures.update({
        "final_com": com.round(4).tolist(),
        "final_com_error_m": float(np.linalg.norm(com - plan.final_stance_center)),
        "final_speed_mps": float(np.linalg.norm(velocity)),
        "max_zmp_violation_m": robot[-1].number("max_zmp_violation_m"),
        "foot_jumps": int(robot[-1].number("foot_jumps")) if "foot_jumps" in robot[-1].values else -1,
        "max_foot_speed_mps": robot[-1].number("max_foot_speed_mps") if "max_foot_speed_mps" in robot[-1].values
        else float("nan"),
        "worst_zmp_margin_m": max(margins) if margins else float("nan"),
        "robot_errors": sum(1 for s in robot if s.level == ERROR),
        "lockstep_timeouts": robot[-1].value("lockstep_timeouts", "-"),  # since the robot started (its start too)
        "robot_error_messages": sorted({s.message for s in robot if s.level == ERROR})[:3],
        "robot_error_times_s": [round(s.stamp - t0, 2) for s in robot if s.level == ERROR][:5],
        "mpc_levels": {lvl: sum(1 for s in mpc if s.level == lvl) for lvl in (OK, WARN, ERROR)},
        "mpc_non_ok_messages": sorted({s.message for s in mpc if s.level != OK})[:5],
        "solve_time_us_median": float(np.median(solve)),
        "solve_time_us_p99": float(np.percentile(solve, 99)),
        "max_stamp_gap_s": float(np.max(np.diff(stamps))) if len(stamps) > 1 else float("nan"),
    })
    return figures


def check_every_state_answered(figures: Mapping[str, Any]) -> None:
    """In lockstep: every state of the window answered by a command with its stamp, each triggered by that
    state (none by the watchdog).

    The robot steps only once the command answering its state has arrived, or
    after ``lockstep_timeout`` s of wall time without it (counted): so no timeout
    in the window means one command a control period of simulated time, every
    period. Counted by the robot, which needs every command, not by the test's
    recorder, which a loaded machine can make lose a burst of them (the mpc
    node's reliable writer keeps 10): the recorder's ``ratio`` and ``max_gap_s``
    are printed, not asserted. ``repeated_stamps`` (a command for a stamp that
    had one: a watchdog tick) stays valid with a lost command.
    """
    assert figures.get("lockstep_timeouts_in_window") is not None, f"no robot status before the window: {figures}"
    assert figures["lockstep_timeouts_in_window"] == 0, figures
    assert figures["repeated_stamps"] == 0, figures


def format_figures(title: str, figures: Mapping[str, Any]) -> str:
    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)
    return f"[{title}] " + ", ".join(f"{k}={fmt(v)}" for k, v in figures.items())
