"""The fake robot node ``fake_robot``: a LIPM robot that integrates the commanded jerk.

The robot is the cart-table model with its own, TRUE parameters (CoM
height, feet): it starts at rest with its CoM at ``(initial_com_x,
initial_com_y)``, holds the latest ``jerk_command`` (zero-order hold) and is
integrated exactly with :func:`lipm_mpc_ros.model.integrate`, in steps of at
most ``integration_period`` (:class:`RobotSimulation`). Its true ZMP is
``z = c - (h_true/g) c''``; its support polygon comes from the footstep plan
through the core's :class:`~lipm_mpc_ros.timeline.Timeline` (same timing model
as the controller, with the robot's feet).

It publishes ``com_state`` and ``zmp_measured`` (the state measured
``latency`` seconds earlier, stamped with that measurement time, plus
Gaussian noise from a generator seeded by ``seed``) and the noiseless
``true_zmp``. Its diagnostics status ``fake_robot: balance`` is ERROR while
the true ZMP leaves the true support polygon.

No command. Past ``command_timeout`` s without a fresh ``jerk_command`` (once
commands have come: before the first one it stands as it started) the robot stops integrating the last jerk and balances on its own, as a
robot's low-level balance would (:func:`balance_jerk`: a DCM feedback that
keeps its ZMP inside the support polygon and brings the CoM to rest over it;
WARN ``no command``). It keeps the feet that are down on the ground: the
footstep in progress lands where it was going to, at its time, then the
robot stands (:func:`~lipm_mpc_ros.state_prediction.stopping_plan`); the
plan's timeline applies again once commands come back. ``command_timeout``
0 keeps the unprotected robot, which holds the last jerk forever. An empty
plan (cancelled) is cut the same way: the robot stands on the footstep in
progress once it has landed, it does not lose its feet.

Clock. By default the robot runs on the node clock: integration every
``integration_period``, measurements every ``state_period`` (timers), a
command or a ``push`` taking effect at its arrival. With ``lockstep`` the
robot owns simulated time: it publishes ``/clock`` (start at
``lockstep_start``) and advances its simulation, and the clock, by
``lockstep_period`` (the mpc node's ``control_period``) only once the
``jerk_command`` answering its latest ``com_state`` (same stamp: the mpc
node's interface) has arrived, publishing the measurements of each new
instant; run both nodes with ``use_sim_time:=true``. A slow or stalled
process then pauses simulated time instead of changing what happens in
it. After ``lockstep_timeout`` s of wall-clock time without the answer the
robot steps anyway (counted in ``lockstep_timeouts``, WARN), then steps on
any command until an answer comes again (the mpc node's watchdog ticks of a
state that never reached it). While it waits, it sends the clock and the
latest measurements again every :data:`LOCKSTEP_RESEND` s (a node started
meanwhile gets a clock and a state). ``lockstep_pause_at`` > 0 holds the
simulation once its time reaches that value, until the parameter is set
further (or 0): what is done meanwhile (a plan, a parameter, a push) takes
effect at that very instant. In lockstep a command, a plan and a push take
effect at the simulated instant at which they arrive (between two steps); a
push stamped later than that waits for its stamp.

Run: ``python -m lipm_mpc_ros.ros.fake_robot_node --ros-args --params-file config/fake_robot.yaml``.
"""

from __future__ import annotations

import heapq
import math
import sys
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType, ROSClock
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg

from ..exceptions import SettingsError
from ..footsteps import FootstepPlan
from ..model import LipmModel, integrate
from ..settings import setting
from ..footsteps import keep_landed
from ..state_prediction import stopping_plan
from ..support_polygon import SupportPolygon
from ..timeline import FootGeometry, Timeline
from .diagnostics import Condition, DiagnosticsReporter, GuardedNode, Report
from .messages import (
    ERROR,
    OK,
    PLAN_QOS,
    RELIABLE_QOS,
    STREAM_QOS,
    WARN,
    FrameSettings,
    check_frame,
    clock_seconds,
    odometry_msg,
    point_msg,
    seconds_to_stamp,
    serialized_path_to_plan,
    stamp_to_seconds,
    vector_to_array,
)
from .parameters import SettingsParameters
from .runtime import run

#: Longest clock step integrated at once, in s; a longer (or backward) jump restarts the time base.
MAX_INTEGRATION_STEP: float = 1.0
#: Lockstep: while waiting for a command (or paused), the clock and the measurements are sent again this often (wall s).
LOCKSTEP_RESEND: float = 0.1
#: Lockstep: period of the wall-clock timer that checks the timeout and the pause, in s.
LOCKSTEP_POLL: float = 0.02


@dataclass(frozen=True)
class FakeRobotSettings:
    """Parameters of the fake robot (node ``fake_robot``), besides its frames."""

    integration_period: float = setting(
        0.001, "Longest step of the exact integration, at which the true ZMP is checked against the support polygon",
        "s", 1e-5, 0.1)
    state_period: float = setting(0.01, "Period of com_state, zmp_measured and true_zmp (not in lockstep: there "
                                  "every lockstep_period)", "s", 1e-4, 1.0)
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
    command_timeout: float = setting(
        0.05, "Time without a fresh jerk_command after which the robot stops holding the last jerk and balances "
        "on its own (DCM feedback, feet kept down); 0: hold the last jerk forever", "s", 0.0, 10.0)
    balance_dcm_gain: float = setting(2.0, "Gain of the DCM feedback of the robot's own balance (no command)",
                                      "1/s", 0.1, 100.0)
    balance_zmp_gain: float = setting(50.0, "Rate at which the robot's own balance moves its ZMP to where the DCM "
                                      "feedback wants it", "1/s", 1.0, 1000.0)
    balance_margin: float = setting(0.01, "Distance the robot's own balance keeps its ZMP inside the support polygon",
                                    "m", 0.0, 0.1)
    follow_adapted_plan: bool = setting(
        True, "Feet follow adapted_footstep_plan (the mpc node's plan as it walks it: shifted, cut, footsteps "
        "moved by reactive stepping) once one has come; footstep_plan only until then")
    lockstep: bool = setting(False, "Own simulated time: publish /clock and step it by lockstep_period once the "
                             "command answering the latest com_state has arrived (run the nodes with use_sim_time)")
    lockstep_period: float = setting(0.01, "Simulated time of one lockstep step (the mpc node's control_period)",
                                     "s", 1e-4, 1.0)
    lockstep_timeout: float = setting(1.0, "Wall-clock time after which a lockstep step goes on without its command",
                                      "s", 0.001, 3600.0)
    lockstep_start: float = setting(100.0, "Simulated time at start, in lockstep", "s", 1.0, 1e6)
    lockstep_pause_at: float = setting(0.0, "In lockstep, hold the simulation once its time reaches this (0: never)",
                                       "s", 0.0, 1e9)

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


def clip_into(polygon: SupportPolygon, point: np.ndarray, margin: float) -> np.ndarray:
    """``point`` (2,) m moved towards the polygon's centroid until it is ``margin`` m inside (at most the centroid)."""
    centre = polygon.centroid
    direction = point - centre
    normals, offsets = polygon.normals, polygon.offsets
    along = normals @ direction
    room = offsets - margin - normals @ centre
    limits = [r / a for r, a in zip(room, along) if a > 1e-15]
    s = float(np.clip(min(limits, default=1.0), 0.0, 1.0))
    return centre + s * direction


def balance_jerk(state: np.ndarray, model: LipmModel, polygon: SupportPolygon | None, hold: np.ndarray,
                 dcm_gain: float, zmp_gain: float, margin: float) -> np.ndarray:
    """The jerk (2,) m/s³ of the robot's own balance, from its state (3, 2).

    DCM feedback: with ``ξ = c + c'/ω`` and the target ``p`` (the polygon's
    centroid, or ``hold`` without a polygon), the ZMP wanted is
    ``z* = p + (1 + k/ω)(ξ - p)`` (so that ``ξ' = -k (ξ - p)``), moved into
    the polygon ``margin`` m inside its edges (:func:`clip_into`); the ZMP
    goes to it at the rate ``zmp_gain`` (``z' = K (z* - z)``), through
    ``j = ω² (c' - z')`` since ``z = c - c''/ω²``. The ZMP thus stays in the
    convex hull of where it was and of the ``z*`` (inside the polygon), and
    the CoM comes to rest over ``p``.
    """
    omega = model.omega
    position, velocity = state[0], state[1]
    zmp = model.zmp(state)
    dcm = position + velocity / omega
    target = hold if polygon is None else polygon.centroid
    wanted = target + (1.0 + dcm_gain / omega) * (dcm - target)
    if polygon is not None:
        wanted = clip_into(polygon, wanted, margin)
    return omega**2 * (velocity - zmp_gain * (wanted - zmp))


class RobotSimulation:
    """The fake robot without ROS: state, feet, commands, pushes, its own balance and its measurements' history.

    Times are in s on the robot's clock (the node clock, or the simulated
    time in lockstep). See the module docstring for what it does.

    Attributes:
        robot: The integrated CoM state.
        balance: Where the true ZMP is with respect to the true support polygon.
        history: The states, for measurements published ``latency`` later.
        last_command: Time of the latest command (None: none yet).
        plan: The footsteps the robot walks (a cancelled plan cut to stand), or None.
    """

    def __init__(self, settings: FakeRobotSettings) -> None:
        self.settings = settings
        self.model = settings.model
        self.robot = LipmRobot(np.array([settings.initial_com_x, settings.initial_com_y]))
        self.balance = BalanceMonitor()
        self.history = DelayLine()
        self.last_command: float | None = None
        self.plan: FootstepPlan | None = None
        self._timeline: Timeline | None = None
        self._standing: Timeline | None = None  # while balancing: the feet kept down (None: the plan's)
        self._balancing = False
        self._hold = self.robot.state[0].copy()  # where the CoM is kept without feet known
        self._pushes: list[tuple[float, int, np.ndarray]] = []  # heap of (time, order, velocity change)
        self._order = 0

    # -------------------------------------------------------------- inputs
    def configure(self, settings: FakeRobotSettings) -> None:
        """New settings, at once (the feet of the plan rebuilt; the initial CoM only matters at start)."""
        self.settings, self.model = settings, settings.model
        self._timeline = self.timeline_of(self.plan, settings)
        self._standing = None
        if self._balancing and self.robot.time is not None:
            self._standing = self._stand(self.robot.time)

    @staticmethod
    def timeline_of(plan: FootstepPlan | None, settings: FakeRobotSettings) -> Timeline | None:
        """The true support timeline of ``plan`` (PlanError if the robot's feet or timing cannot walk it)."""
        return None if plan is None else Timeline.from_plan(plan, settings.geometry, settings.model.omega)

    def set_plan(self, t: float | None, plan: FootstepPlan | None) -> FootstepPlan | None:
        """Walk ``plan`` from ``t``; None (cancelled) cuts the current one after the footstep in progress at ``t``.

        ``t`` None: no clock yet (nothing is in progress).

        Returns:
            The plan now walked.
        """
        if t is not None:
            self.advance(t)
        if plan is None and self.plan is not None and t is not None:
            cut = stopping_plan(self.plan, t, self.settings.double_support_duration)
            plan = self.plan if cut is None else cut[0]
        self._timeline = self.timeline_of(plan, self.settings)
        self.plan = plan
        self._standing = self._stand(t) if self._balancing and t is not None else None
        return plan

    def command(self, t: float, jerk: np.ndarray) -> None:
        """Hold ``jerk`` (2,) m/s³ from ``t`` on (the robot's own balance stops)."""
        self.advance(t)
        self.robot.jerk = np.asarray(jerk, dtype=float)
        self.last_command = t
        self._balancing, self._standing = False, None

    def push(self, t: float, velocity_change: np.ndarray) -> float:
        """Add ``velocity_change`` (2,) m/s to the CoM velocity at ``t`` (now if ``t`` has passed); when, in s."""
        now = self.robot.time
        when = t if now is None or t > now else now
        heapq.heappush(self._pushes, (when, self._order, np.asarray(velocity_change, dtype=float)))
        self._order += 1
        if now is not None and when <= now:
            self._apply_pushes(now)
        return when

    # --------------------------------------------------------------- state
    def commanded(self, t: float) -> bool:
        """Whether the robot follows the commands at ``t``: one is fresh, none came yet (it holds zero jerk,
        standing as it started), or ``command_timeout`` is 0."""
        timeout = self.settings.command_timeout
        return timeout <= 0.0 or self.last_command is None or t - self.last_command < timeout

    @property
    def balancing(self) -> bool:
        """Whether the robot balances on its own (no fresh command)."""
        return self._balancing

    @property
    def timeline(self) -> Timeline | None:
        """The true support timeline in effect: the plan's, or the stance kept while balancing."""
        return self._standing if self._standing is not None else self._timeline

    def polygon(self, t: float) -> SupportPolygon | None:
        """The true support polygon at ``t`` (None: feet unknown)."""
        timeline = self.timeline
        return None if timeline is None else timeline.support_polygon(t)

    def _stand(self, t: float) -> Timeline | None:
        """The feet kept down from ``t``: the plan cut after the footstep in progress (None: the plan's own)."""
        if self.plan is None:
            return None
        cut = stopping_plan(self.plan, t, self.settings.double_support_duration)
        return None if cut is None else self.timeline_of(cut[0], self.settings)

    # ----------------------------------------------------------- integrate
    def advance(self, t: float) -> bool:
        """Integrate up to ``t`` (s), in steps of at most ``integration_period``, checking the balance at each.

        Returns:
            False if the clock jumped (backwards, or more than
            :data:`MAX_INTEGRATION_STEP` ahead): the time base restarts at
            ``t``, the state is kept and the history forgotten.
        """
        robot = self.robot
        if robot.time is None:
            robot.time = t
            self._sample(t)
            return True
        if t < robot.time or t - robot.time > MAX_INTEGRATION_STEP:
            robot.time = t
            self.history.clear()
            self._apply_pushes(t)
            self._sample(t)
            return False
        step = self.settings.integration_period
        while robot.time < t:
            now = robot.time
            end = min(t, now + step)
            if self._pushes:
                end = min(end, max(self._pushes[0][0], now))
            if self.commanded(now):
                timeout = self.settings.command_timeout
                if timeout > 0.0 and self.last_command is not None and self.last_command + timeout > now:
                    end = min(end, self.last_command + timeout)  # the held jerk stops there
            else:
                self._balance(now)
            if end > now:
                robot.advance(end)
            else:
                robot.time = end
            self._apply_pushes(end)
            self._sample(end)
        return True

    def _balance(self, t: float) -> None:
        """Set the jerk of the robot's own balance at ``t`` (entering it: keep the feet that are down)."""
        if not self._balancing:
            self._balancing = True
            self._standing = self._stand(t)
            self._hold = self.robot.state[0].copy()
        s = self.settings
        self.robot.jerk = balance_jerk(self.robot.state, self.model, self.polygon(t), self._hold,
                                       s.balance_dcm_gain, s.balance_zmp_gain, s.balance_margin)

    def _apply_pushes(self, t: float) -> None:
        while self._pushes and self._pushes[0][0] <= t:
            _, _, change = heapq.heappop(self._pushes)
            self.robot.state[1] += change

    def _sample(self, t: float) -> None:
        """Record the state at ``t`` and check the true ZMP against the true support polygon."""
        self.history.record(t, self.robot.state.copy())
        polygon = self.polygon(t)
        if polygon is None:
            self.balance.forget()
        else:
            self.balance.check(polygon, self.model.zmp(self.robot.state))

    def true_zmp(self) -> np.ndarray:
        """The true ZMP now (2,), in m."""
        return self.model.zmp(self.robot.state)


class Lockstep:
    """Where the lockstep loop is: the simulated time, and the command it waits for.

    Attributes:
        time_ns: Simulated time, in integer ns (no drift over many steps).
        awaited: Stamp ``(sec, nanosec)`` of the latest ``com_state`` (None: nothing to wait for).
        answered: Whether the command of the current step has arrived.
        degraded: After a timeout: any command answers, until one carries the awaited stamp again.
        timeouts: Steps taken without their command (after ``lockstep_timeout``).
    """

    def __init__(self, start: float) -> None:
        self.time_ns = round(start * 1e9)
        self.awaited: tuple[int, int] | None = None
        self.answered = True
        self.degraded = False
        self.timeouts = 0
        self.waiting_since = time.monotonic()
        self.sent = time.monotonic()

    @property
    def time(self) -> float:
        return self.time_ns * 1e-9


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
        self.sim = RobotSimulation(s)
        self._rng, self._seed = np.random.default_rng(s.seed), s.seed
        self._state_msg, self._zmp_msg, self._true_zmp_msg = Odometry(), PointStamped(), PointStamped()
        self._clock_msg = ClockMsg()
        self._state_pub = self.create_publisher(Odometry, "com_state", RELIABLE_QOS)
        self._zmp_pub = self.create_publisher(PointStamped, "zmp_measured", RELIABLE_QOS)
        self._true_zmp_pub = self.create_publisher(PointStamped, "true_zmp", RELIABLE_QOS)
        self.guarded_subscription(Vector3Stamped, "jerk_command", self.on_jerk, STREAM_QOS)
        self.guarded_subscription(Path, "footstep_plan", self.on_plan, PLAN_QOS, raw=True)
        self.guarded_subscription(Path, "adapted_footstep_plan", self.on_adapted_plan, PLAN_QOS, raw=True)
        self._following_adapted = False
        self.guarded_subscription(Vector3Stamped, "push", self.on_push, RELIABLE_QOS)
        self.lockstep: Lockstep | None = None
        self._timeouts_reported = 0
        if s.lockstep:
            self.lockstep = Lockstep(s.lockstep_start)
            self._clock_pub = self.create_publisher(ClockMsg, "/clock", RELIABLE_QOS)
            self.guarded_timer(LOCKSTEP_POLL, self.on_lockstep_poll, "lockstep",
                               clock=Clock(clock_type=ClockType.STEADY_TIME))
            self.sim.advance(self.lockstep.time)
            self.lockstep.answered = not self._publish(self.lockstep.time)
        else:
            self._integration_timer = self.guarded_timer(s.integration_period, self.on_integration_tick,
                                                         "integration")
            self._state_timer = self.guarded_timer(s.state_period, self.on_state_tick, "state publication")
        self.diagnostics = DiagnosticsReporter(self, self.STATUS_NAME, self.report)

    @property
    def robot(self) -> LipmRobot:
        """The integrated CoM state."""
        return self.sim.robot

    # ---------------------------------------------------------- settings
    def _check_settings(self, s: FakeRobotSettings) -> None:
        """Reject feet or timing under which the current plan has no timeline (PlanError), or a lockstep switch."""
        if s.lockstep != (self.lockstep is not None):
            raise SettingsError("lockstep is chosen at start; it cannot change while the node runs")
        RobotSimulation.timeline_of(self.sim.plan, s)

    def _apply_settings(self, s: FakeRobotSettings) -> None:
        """Take new settings at once."""
        self.sim.configure(s)
        if s.seed != self._seed:
            self._rng, self._seed = np.random.default_rng(s.seed), s.seed
        if self.lockstep is None:
            for timer, period in ((self._integration_timer, s.integration_period),
                                  (self._state_timer, s.state_period)):
                if timer.timer_period_ns != round(period * 1e9):
                    timer.timer_period_ns = round(period * 1e9)
        else:
            self._run_lockstep()  # a pause lifted

    # ------------------------------------------------------------ inputs
    def _now(self) -> float | None:
        """The robot's time: the simulated one in lockstep, else the node clock's (None before it starts)."""
        return self.lockstep.time if self.lockstep is not None else clock_seconds(self.get_clock())

    def on_jerk(self, msg: Vector3Stamped) -> None:
        """Hold the commanded jerk from now on (in lockstep: the step's command, then the next step)."""
        now = self._now()
        if now is None:
            return
        check_frame(msg.header, self.frames.value.world_frame, "jerk_command")
        jerk = vector_to_array(msg, "jerk")
        step = self.lockstep
        if step is None:
            self.sim.command(now, jerk)
            return
        if step.answered:
            return  # a second command for a step that has its own (paused): the first one stands
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        self.sim.command(now, jerk)
        if stamp == step.awaited or step.degraded:
            step.answered, step.degraded = True, step.degraded and stamp != step.awaited
            self._run_lockstep()

    def on_push(self, msg: Vector3Stamped) -> None:
        """Change the CoM velocity by the message's vector (m/s), at its stamp (now if it has passed or is zero)."""
        now = self._now()
        if now is None:
            return
        check_frame(msg.header, self.frames.value.world_frame, "push")
        change = vector_to_array(msg, "velocity change")
        stamp = msg.header.stamp
        self._advance(now)
        when = self.sim.push(stamp_to_seconds(stamp) if stamp.sec or stamp.nanosec else now, change)
        self.get_logger().info(f"pushed: CoM velocity changed by {change.tolist()} m/s at {when:.3f} s")

    def on_plan(self, data: bytes) -> None:
        """Feet of a new plan, a serialized Path (an empty plan: stand once the footstep in progress has landed).

        Ignored once an ``adapted_footstep_plan`` has come (``follow_adapted_plan``): the mpc node then says
        which plan it walks, and where its footsteps went (it may reject, shift, cut or adjust this one).
        """
        if self._following_adapted:
            self.get_logger().info("footstep_plan received: the feet follow adapted_footstep_plan")
            return
        self._take_plan(data, "new plan")

    def on_adapted_plan(self, data: bytes) -> None:
        """Feet of the plan the mpc node walks now: footsteps that have landed stay where they landed."""
        if not self.parameters.value.follow_adapted_plan:
            return
        self._following_adapted = True
        self._take_plan(data, "adapted plan")

    def _take_plan(self, data: bytes, what: str) -> None:
        now = self._now()
        f = self.frames.value
        plan = serialized_path_to_plan(data, f.world_frame, f.left_foot_id, f.right_foot_id,
                                       self.parameters.value.max_plan_steps)
        if plan is not None and now is not None and self.sim.plan is not None:
            plan = keep_landed(plan, self.sim.plan, now)
        walked = self.sim.set_plan(now, plan)
        if plan is not None:
            self.get_logger().info(f"{what}: {len(plan)} footsteps, last touchdown at {plan.last_touchdown:.3f} s")
        elif walked is None:
            self.get_logger().info("plan cancelled: feet unknown")
        else:
            self.get_logger().info(f"plan cancelled: standing after footstep {len(walked) - 1}"
                                   f" (touchdown {walked.last_touchdown:.3f} s)")

    # ---------------------------------------------------------- wall clock
    def on_integration_tick(self) -> None:
        now = clock_seconds(self.get_clock())
        if now is not None:
            self._advance(now)

    def on_state_tick(self) -> None:
        now = clock_seconds(self.get_clock())
        if now is not None:
            self._advance(now)
            self._publish(now)

    def _advance(self, t: float) -> None:
        if not self.sim.advance(t):
            self.get_logger().warning(f"clock jumped to {t:.3f} s: time base restarted")

    # ------------------------------------------------------------ lockstep
    def _paused(self) -> bool:
        pause_at = self.parameters.value.lockstep_pause_at
        return pause_at > 0.0 and self.lockstep.time >= pause_at - 1e-9

    def _run_lockstep(self) -> None:
        """Step while the current step's command is there and the simulation is not paused."""
        step = self.lockstep
        while step.answered and not self._paused():
            step.time_ns += round(self.parameters.value.lockstep_period * 1e9)
            t = step.time
            self._advance(t)
            step.answered = not self._publish(t)
            step.waiting_since = step.sent = time.monotonic()

    def on_lockstep_poll(self) -> None:
        """Wall clock: step on after ``lockstep_timeout`` without the command; send the clock (and state) again."""
        step, wall = self.lockstep, time.monotonic()
        if step.answered:
            self._run_lockstep()
        elif not self._paused() and wall - step.waiting_since > self.parameters.value.lockstep_timeout:
            step.timeouts += 1
            step.answered = step.degraded = True
            self.get_logger().warning(f"lockstep: no command for the state of {step.time:.3f} s after"
                                      f" {wall - step.waiting_since:.2f} s: stepping on (timeouts: {step.timeouts})")
            self._run_lockstep()
        if wall - step.sent >= LOCKSTEP_RESEND:
            step.sent = wall
            self._clock_pub.publish(self._clock_msg)
            if not step.answered and step.awaited is not None:  # a node that missed them (not while paused: answered)
                self._state_pub.publish(self._state_msg)
                self._zmp_pub.publish(self._zmp_msg)

    # ------------------------------------------------------------ outputs
    def _publish(self, now: float) -> bool:
        """Publish the clock (lockstep), the true ZMP at ``now`` and the measurement taken ``latency`` earlier.

        Returns:
            Whether a ``com_state`` was published (lockstep: its stamp is the one awaited).
        """
        s, frame = self.parameters.value, self.frames.value.world_frame
        stamp_now = seconds_to_stamp(now)
        if self.lockstep is not None:
            self._clock_msg.clock = stamp_now
            self._clock_pub.publish(self._clock_msg)
            clock = self.get_clock()
            if isinstance(clock, ROSClock) and clock.ros_time_is_active:  # use_sim_time: its own clock at once
                clock.set_ros_time_override(Time(nanoseconds=self.lockstep.time_ns, clock_type=clock.clock_type))
        self._true_zmp_pub.publish(point_msg(self.sim.true_zmp(), frame, stamp_now, out=self._true_zmp_msg))
        measured = self.sim.history.read(now - s.latency)
        if measured is None:
            return False
        t, state = measured
        stamp, rng = seconds_to_stamp(t), self._rng
        self._state_pub.publish(odometry_msg(
            state[0] + rng.normal(0.0, s.position_noise, 2), state[1] + rng.normal(0.0, s.velocity_noise, 2),
            s.com_height, frame, "com", stamp, out=self._state_msg))
        self._zmp_pub.publish(point_msg(self.sim.model.zmp(state) + rng.normal(0.0, s.zmp_noise, 2), frame, stamp,
                                        out=self._zmp_msg))
        if self.lockstep is not None:
            self.lockstep.awaited = (stamp.sec, stamp.nanosec)
        return True

    # ------------------------------------------------------- diagnostics
    def report(self, now: float | None) -> Report:
        """Conditions and values of the ``fake_robot: balance`` status (since the previous report)."""
        sim, step = self.sim, self.lockstep
        worst = sim.balance.worst_since_last_call()
        if sim.timeline is None:
            condition = Condition(OK, "no plan")
        elif worst > 0.0:
            condition = Condition(ERROR, f"fell: ZMP outside support polygon by {worst * 1e3:.1f} mm")
        else:
            condition = Condition(OK, f"ZMP {-sim.balance.margin * 1e3:.1f} mm inside the support polygon")
        t = sim.robot.time
        no_command = None
        if sim.balancing and t is not None:
            no_command = Condition(WARN, f"no command for {t - sim.last_command:.2f} s: balancing on its own")
        timeouts = None
        if step is not None and step.timeouts > self._timeouts_reported:
            timeouts = Condition(WARN, f"lockstep: {step.timeouts - self._timeouts_reported} step(s) without"
                                       " their command (lockstep_timeout)")
            self._timeouts_reported = step.timeouts
        com = sim.robot.state[0]
        values = {"zmp_margin_m": sim.balance.margin, "max_zmp_violation_m": sim.balance.max_violation,
                  "com_x": com[0], "com_y": com[1], "command": "own balance" if sim.balancing else "jerk_command",
                  "clock": "node" if step is None else ("lockstep paused" if self._paused() else "lockstep"),
                  "plan_steps": 0 if sim.plan is None else len(sim.plan)}
        if step is not None:
            values.update({"sim_time_s": f"{step.time:.6f}", "lockstep_timeouts": step.timeouts})
        return [condition if condition.level == ERROR else None, no_command, timeouts, condition], values


def main(args: list[str] | None = None) -> int:
    """Entry point of ``fake_robot_node``: run the node until SIGINT/SIGTERM."""
    return run(FakeRobotNode, FakeRobotNode.NAME, args)


if __name__ == "__main__":
    sys.exit(main())
