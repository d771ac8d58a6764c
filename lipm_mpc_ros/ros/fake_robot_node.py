"""The fake robot node ``fake_robot``: a LIPM robot that integrates the commanded jerk.

The robot is the cart-table model with its own, TRUE parameters (CoM
height, feet): it starts at rest with its CoM at ``(initial_com_x,
initial_com_y)``, holds the latest ``jerk_command`` (zero-order hold) and is
integrated exactly with :func:`lipm_mpc_ros.model.integrate` on the node
clock: every ``integration_period``, and up to the arrival time of each new
command or ``push`` (a CoM velocity change). Its true ZMP is
``z = c - (h_true/g) c''``; its support polygon comes from the footstep plan
through the core's :class:`~lipm_mpc_ros.timeline.Timeline` (same timing model
as the controller, with the robot's feet).

Every ``state_period`` it publishes ``com_state`` and ``zmp_measured`` (the
state measured ``latency`` seconds earlier, stamped with that measurement
time, plus Gaussian noise from a generator seeded by ``seed``) and the
noiseless ``true_zmp``. Its diagnostics status ``fake_robot: balance`` is
ERROR while the true ZMP leaves the true support polygon.

Run: ``python -m lipm_mpc_ros.ros.fake_robot_node --ros-args --params-file config/fake_robot.yaml``.
"""

from __future__ import annotations

import math
import sys
from collections import deque
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from nav_msgs.msg import Odometry, Path

from ..footsteps import FootstepPlan
from ..model import LipmModel, integrate
from ..settings import setting
from ..support_polygon import SupportPolygon
from ..timeline import FootGeometry, Timeline
from .diagnostics import Condition, DiagnosticsReporter, GuardedNode, Report
from .messages import (
    ERROR,
    OK,
    PLAN_QOS,
    RELIABLE_QOS,
    STREAM_QOS,
    FrameSettings,
    check_frame,
    clock_seconds,
    odometry_msg,
    point_msg,
    seconds_to_stamp,
    serialized_path_to_plan,
    vector_to_array,
)
from .parameters import SettingsParameters
from .runtime import run

#: Longest clock step integrated at once, in s; a longer (or backward) jump restarts the time base.
MAX_INTEGRATION_STEP: float = 1.0


@dataclass(frozen=True)
class FakeRobotSettings:
    """Parameters of the fake robot (node ``fake_robot``), besides its frames."""

    integration_period: float = setting(
        0.001, "Period at which the state is advanced and the true ZMP checked against the support polygon",
        "s", 1e-5, 0.1)
    state_period: float = setting(0.01, "Period of com_state, zmp_measured and true_zmp", "s", 1e-4, 1.0)
    com_height: float = setting(0.8, "TRUE CoM height of the robot (the controller may assume another)",
                                "m", 0.05, 5.0)
    gravity: float = setting(9.81, "Gravity", "m/s^2", 0.1, 30.0)
    initial_com_x: float = setting(0.0, "CoM x at start (the robot starts at rest)", "m")
    initial_com_y: float = setting(0.0, "CoM y at start (the robot starts at rest)", "m")
    foot_length: float = setting(0.2, "TRUE sole length (along the foot's yaw)", "m", 0.01, 1.0)
    foot_width: float = setting(0.1, "TRUE sole width", "m", 0.01, 1.0)
    double_support_duration: float = setting(0.1, "TRUE duration of each double support after a touchdown",
                                             "s", 0.0, 5.0)
    position_noise: float = setting(0.0, "Standard deviation of the com_state position noise", "m", 0.0, 1.0)
    velocity_noise: float = setting(0.0, "Standard deviation of the com_state velocity noise", "m/s", 0.0, 10.0)
    zmp_noise: float = setting(0.0, "Standard deviation of the zmp_measured noise", "m", 0.0, 1.0)
    latency: float = setting(0.0, "Age of the measurement each com_state/zmp_measured carries", "s", 0.0, 10.0)
    seed: int = setting(0, "Seed of the measurement noise generator (reseeded when changed)", "", 0, 2**31 - 1)
    max_plan_steps: int = setting(1000, "Longest footstep plan accepted (a longer one is refused unread)", "",
                                  2, 100000)

    @property
    def model(self) -> LipmModel:
        """The robot's true pendulum."""
        return LipmModel(self.com_height, self.gravity)

    @property
    def geometry(self) -> FootGeometry:
        """The robot's true feet and double-support duration."""
        return FootGeometry(self.foot_length, self.foot_width, self.double_support_duration)


class LipmRobot:
    """CoM state ``[c, c', c'']`` × (x, y) integrated exactly under a held jerk.

    Attributes:
        state: (3, 2) CoM position (m), velocity (m/s), acceleration (m/s²).
        jerk: (2,) held jerk, in m/s³.
        time: Time of ``state`` in s (None before the first :meth:`advance`).
    """

    def __init__(self, com: np.ndarray) -> None:
        self.state = np.zeros((3, 2))
        self.state[0] = com
        self.jerk = np.zeros(2)
        self.time: float | None = None

    def advance(self, t: float) -> bool:
        """Integrate the state up to ``t`` (s) with the held jerk.

        Returns:
            False if the clock jumped (backwards, or more than
            :data:`MAX_INTEGRATION_STEP` ahead): the time base restarts at ``t``
            and the state is kept.
        """
        if self.time is None:
            self.time = t
            return True
        dt = t - self.time
        if dt > MAX_INTEGRATION_STEP or dt < 0.0:
            self.time = t
            return False
        if dt > 0.0:
            self.state = integrate(self.state, self.jerk, dt)
            self.time = t
        return True

    def command(self, t: float, jerk: np.ndarray) -> None:
        """Hold ``jerk`` (2,) m/s³ from ``t`` on."""
        self.advance(t)
        self.jerk = np.asarray(jerk, dtype=float)

    def push(self, t: float, velocity_change: np.ndarray) -> None:
        """Add ``velocity_change`` (2,) m/s to the CoM velocity at ``t``."""
        self.advance(t)
        self.state[1] += velocity_change


class DelayLine:
    """Timestamped samples, read back later (measurement latency)."""

    def __init__(self) -> None:
        self._samples: deque[tuple[float, np.ndarray]] = deque()

    def record(self, t: float, sample: np.ndarray) -> None:
        """Store ``sample`` taken at ``t`` (s); times must not decrease."""
        self._samples.append((t, sample))

    def read(self, t: float) -> tuple[float, np.ndarray] | None:
        """The newest sample taken at or before ``t`` (dropping older ones), or None."""
        samples = self._samples
        while len(samples) > 1 and samples[1][0] <= t:
            samples.popleft()
        return samples[0] if samples and samples[0][0] <= t else None

    def clear(self) -> None:
        self._samples.clear()


class BalanceMonitor:
    """Where the true ZMP is with respect to the true support polygon, and its worst.

    Attributes:
        margin: Signed distance of the last ZMP checked to its polygon, in m
            (> 0 outside, NaN before any check).
        max_violation: Worst distance outside since start, in m (0 if never outside).
    """

    def __init__(self) -> None:
        self.margin = math.nan
        self.max_violation = 0.0
        self._worst = -math.inf
        self._polygon: SupportPolygon | None = None
        self._edges: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 2)), np.zeros(0))

    def check(self, polygon: SupportPolygon, zmp: np.ndarray) -> None:
        """Measure ``zmp`` (2,) m against ``polygon``."""
        if polygon is not self._polygon:  # half-planes computed once per support phase
            self._polygon, self._edges = polygon, (polygon.normals, polygon.offsets)
        normals, offsets = self._edges
        margin = float(np.max(normals @ zmp - offsets))  # exact inside; outside, see signed_distance
        self.margin = margin if margin <= 0.0 else polygon.signed_distance(zmp)
        self.max_violation = max(self.max_violation, self.margin)
        self._worst = max(self._worst, self.margin)

    def forget(self) -> None:
        """No polygon known (no plan)."""
        self.margin, self._polygon = math.nan, None

    def worst_since_last_call(self) -> float:
        """Largest margin checked since the previous call, in m (-inf if none)."""
        worst, self._worst = self._worst, -math.inf
        return worst


class FakeRobotNode(GuardedNode):
    """ROS adapter of the fake robot (see the module docstring)."""

    NAME = "fake_robot"
    STATUS_NAME = "fake_robot: balance"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NAME, **kwargs)
        self.frames = SettingsParameters(self, FrameSettings())
        self.parameters = SettingsParameters(self, FakeRobotSettings(), on_change=self._apply_settings,
                                             check=self._check_settings)
        s = self.parameters.value
        self.robot = LipmRobot(np.array([s.initial_com_x, s.initial_com_y]))
        self._model = s.model
        self._rng, self._seed = np.random.default_rng(s.seed), s.seed
        self._history = DelayLine()
        self._plan: FootstepPlan | None = None
        self._timeline: Timeline | None = None
        self.balance = BalanceMonitor()
        self._state_msg, self._zmp_msg, self._true_zmp_msg = Odometry(), PointStamped(), PointStamped()
        self._state_pub = self.create_publisher(Odometry, "com_state", RELIABLE_QOS)
        self._zmp_pub = self.create_publisher(PointStamped, "zmp_measured", RELIABLE_QOS)
        self._true_zmp_pub = self.create_publisher(PointStamped, "true_zmp", RELIABLE_QOS)
        self.guarded_subscription(Vector3Stamped, "jerk_command", self.on_jerk, STREAM_QOS)
        self.guarded_subscription(Path, "footstep_plan", self.on_plan, PLAN_QOS, raw=True)
        self.guarded_subscription(Vector3Stamped, "push", self.on_push, RELIABLE_QOS)
        self._integration_timer = self.guarded_timer(s.integration_period, self.on_integration_tick, "integration")
        self._state_timer = self.guarded_timer(s.state_period, self.on_state_tick, "state publication")
        self.diagnostics = DiagnosticsReporter(self, self.STATUS_NAME, self.report)

    # ---------------------------------------------------------- settings
    def _check_settings(self, s: FakeRobotSettings) -> None:
        """Reject feet or timing under which the current plan has no timeline (PlanError)."""
        self._timeline_of(self._plan, s)

    def _apply_settings(self, s: FakeRobotSettings) -> None:
        """Take new settings at once (the initial CoM only matters at start)."""
        self._model = s.model
        self._timeline = self._timeline_of(self._plan, s)
        if s.seed != self._seed:
            self._rng, self._seed = np.random.default_rng(s.seed), s.seed
        for timer, period in ((self._integration_timer, s.integration_period), (self._state_timer, s.state_period)):
            if timer.timer_period_ns != round(period * 1e9):
                timer.timer_period_ns = round(period * 1e9)

    @staticmethod
    def _timeline_of(plan: FootstepPlan | None, s: FakeRobotSettings) -> Timeline | None:
        return None if plan is None else Timeline.from_plan(plan, s.geometry, s.model.omega)

    # ------------------------------------------------------------ inputs
    def on_jerk(self, msg: Vector3Stamped) -> None:
        """Hold the commanded jerk from now on."""
        now = clock_seconds(self.get_clock())
        if now is not None:
            check_frame(msg.header, self.frames.value.world_frame, "jerk_command")
            self.robot.command(now, vector_to_array(msg, "jerk"))

    def on_push(self, msg: Vector3Stamped) -> None:
        """Change the CoM velocity by the message's vector (m/s), now."""
        now = clock_seconds(self.get_clock())
        if now is not None:
            check_frame(msg.header, self.frames.value.world_frame, "push")
            change = vector_to_array(msg, "velocity change")
            self.robot.push(now, change)
            self.get_logger().info(f"pushed: CoM velocity changed by {change.tolist()} m/s")

    def on_plan(self, data: bytes) -> None:
        """Feet of a new plan, a serialized Path (an empty plan: feet unknown)."""
        f = self.frames.value
        plan = serialized_path_to_plan(data, f.world_frame, f.left_foot_id, f.right_foot_id,
                                       self.parameters.value.max_plan_steps)
        self._timeline = self._timeline_of(plan, self.parameters.value)
        self._plan = plan
        self.get_logger().info("plan cancelled: feet unknown" if plan is None else
                               f"new plan: {len(plan)} footsteps, last touchdown at {plan.last_touchdown:.3f} s")

    # ------------------------------------------------------------ timers
    def _sample(self, t: float) -> None:
        """Advance the robot to ``t``, record its state and check its balance."""
        if not self.robot.advance(t):
            self._history.clear()
            self.get_logger().warning(f"clock jumped to {t:.3f} s: time base restarted")
        self._history.record(t, self.robot.state.copy())
        if self._timeline is None:
            self.balance.forget()
        else:
            self.balance.check(self._timeline.support_polygon(t), self._model.zmp(self.robot.state))

    def on_integration_tick(self) -> None:
        now = clock_seconds(self.get_clock())
        if now is not None:
            self._sample(now)

    def on_state_tick(self) -> None:
        """Publish the measurement taken ``latency`` ago (with noise) and the true ZMP now."""
        now = clock_seconds(self.get_clock())
        if now is None:
            return
        self._sample(now)
        s, frame = self.parameters.value, self.frames.value.world_frame
        self._true_zmp_pub.publish(point_msg(self._model.zmp(self.robot.state), frame, seconds_to_stamp(now),
                                             out=self._true_zmp_msg))
        measured = self._history.read(now - s.latency)
        if measured is None:
            return
        t, state = measured
        stamp, rng = seconds_to_stamp(t), self._rng
        self._state_pub.publish(odometry_msg(
            state[0] + rng.normal(0.0, s.position_noise, 2), state[1] + rng.normal(0.0, s.velocity_noise, 2),
            s.com_height, frame, "com", stamp, out=self._state_msg))
        self._zmp_pub.publish(point_msg(self._model.zmp(state) + rng.normal(0.0, s.zmp_noise, 2), frame, stamp,
                                        out=self._zmp_msg))

    # ------------------------------------------------------- diagnostics
    def report(self, now: float | None) -> Report:
        """Conditions and values of the ``fake_robot: balance`` status (since the previous report)."""
        worst = self.balance.worst_since_last_call()
        if self._timeline is None:
            condition = Condition(OK, "no plan")
        elif worst > 0.0:
            condition = Condition(ERROR, f"fell: ZMP outside support polygon by {worst * 1e3:.1f} mm")
        else:
            condition = Condition(OK, f"ZMP {-self.balance.margin * 1e3:.1f} mm inside the support polygon")
        com = self.robot.state[0]
        values = {"zmp_margin_m": self.balance.margin, "max_zmp_violation_m": self.balance.max_violation,
                  "com_x": com[0], "com_y": com[1]}
        return [condition], values


def main(args: list[str] | None = None) -> int:
    """Entry point of ``fake_robot_node``: run the node until SIGINT/SIGTERM."""
    return run(FakeRobotNode, FakeRobotNode.NAME, args)


if __name__ == "__main__":
    sys.exit(main())
