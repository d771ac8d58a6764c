"""The fake robot node ``fake_robot``: a LIPM robot that integrates the commanded jerk, on physical feet.

The robot is the cart-table model with its own, TRUE parameters (CoM
height, feet): it starts at rest with its CoM at ``(initial_com_x,
initial_com_y)``, holds the latest ``jerk_command`` (zero-order hold) and is
integrated exactly with :func:`lipm_mpc_ros.model.integrate`, in steps of at
most ``integration_period`` (:class:`RobotSimulation`). Its true ZMP is
``z = c - (h_true/g) c''``.

Feet. Its two feet are physical (:class:`~lipm_mpc_ros.physical_feet.PhysicalFeet`,
soles ``foot_length`` × ``foot_width``): they move only along the swing the
mpc node commands on ``walking_trajectory`` (the feet's samples of each
message, from its arrival on), continuously (quintic Hermite from where each
foot is), never faster than ``max_foot_speed``; a commanded move that would
need more (a teleport), or that moves a foot carrying weight, is a fault
(``foot_jumps``), and the foot does not jump. The feet are unknown (no
balance check) until the first ``walking_trajectory``, which puts them where
its first sample says (the robot stood there). A foot is on the ground while
its sole is at most :data:`~lipm_mpc_ros.physical_feet.CONTACT_HEIGHT` above
it; the support polygon is the convex hull of the soles on the ground (none
when no foot touches: the robot falls). The plans themselves
(``footstep_plan``, ``adapted_footstep_plan``) are not read.

It publishes ``com_state`` and ``zmp_measured`` (the state measured
``latency`` seconds earlier, stamped with that measurement time, plus
Gaussian noise from a generator seeded by ``seed``), the noiseless
``true_zmp``, and with each of them ``true_support_polygon``
(``PolygonStamped``: the soles on the ground, empty when none or unknown) and,
once the feet are known, ``true_feet`` (``PoseArray`` [left, right], z =
height of the sole above the ground). Its diagnostics status ``<node>: balance`` is ERROR while the true
ZMP is outside the soles on the ground, and for :data:`INCIDENT_HOLD` s
after a foot fault; its values say ``max_zmp_violation_m``,
``foot_jumps``, ``max_foot_speed_mps`` and ``feet_in_contact``.

No command. Past ``command_timeout`` s without a fresh ``jerk_command`` (once
commands have come: before the first one it stands as it started) the robot
stops integrating the last jerk and balances on its own, as a robot's
low-level balance would (:func:`balance_jerk`: a DCM feedback that keeps its
ZMP inside the support polygon of its soles on the ground and brings the CoM
to rest over it; WARN ``no command``). Past ``command_timeout`` without a
fresh ``walking_trajectory`` the feet keep what is down on the ground: a foot
in the air follows the last trajectory until it touches down, then stays;
the next trajectory moves them again. ``command_timeout`` 0 keeps the
unprotected robot, which holds the last jerk and trajectory forever.

Clock. By default the robot runs on the node clock: measurements every
``state_period`` (a timer), a command or a ``push`` taking effect at its
arrival; the exact integration runs up to each of these instants (no timer
of its own: 1 kHz of callbacks cost a loaded machine more than the physics). With ``lockstep`` the
robot owns simulated time: it publishes ``/clock`` (start at
``lockstep_start``) and advances its simulation, and the clock, by
``lockstep_period`` (the mpc node's ``control_period``) only once the
``jerk_command`` answering its latest ``com_state`` (same stamp: the mpc
node's interface) has arrived, and, while the mpc node sends one every tick,
the ``walking_trajectory`` of that tick (stamped with the step's time): both
take effect at the instant of the step they answer. A slow or stalled
process then pauses simulated time instead of changing what happens in it.
After ``lockstep_timeout`` s of wall-clock time without the answer the
robot steps anyway (counted in ``lockstep_timeouts``, WARN), then steps on
any command until an answer comes again (the mpc node's watchdog ticks of a
state that never reached it), each with that tick's ``walking_trajectory``
as any step (taken one step late, a trajectory's first sample, the next
tick, would be past, and the feet would go by the horizon's samples alone);
a trajectory that does not come in that time is not waited for again until
one comes. While it waits, it sends the clock
and the latest measurements again every :data:`LOCKSTEP_RESEND` s (a node
started meanwhile gets a clock and a state). ``lockstep_pause_at`` > 0
holds the simulation once its time reaches that value, until the parameter
is set further (or 0): what is done meanwhile (a command, a parameter, a
push) takes effect at that very instant. In lockstep a command, a
trajectory and a push take effect at the simulated instant at which they
arrive (between two steps); a push stamped later than that waits for its
stamp.

Run: ``python -m lipm_mpc_ros.ros.fake_robot_node --ros-args --params-file config/fake_robot.yaml``.
"""

from __future__ import annotations

import heapq
import itertools
import math
import struct
import sys
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np
from builtin_interfaces.msg import Time as StampMsg
from geometry_msgs.msg import Point32, PointStamped, Pose, PoseArray, PolygonStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType, ROSClock
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..exceptions import SettingsError
from ..model import LipmModel, integrate
from ..physical_feet import MAX_FOOT_SPEED, PhysicalFeet
from ..settings import setting
from ..support_polygon import SupportPolygon
from .diagnostics import INCIDENT_HOLD, Condition, DiagnosticsReporter, GuardedNode, Report
from .messages import (
    ERROR,
    OK,
    RELIABLE_QOS,
    WARN,
    FrameSettings,
    check_frame,
    clock_seconds,
    odometry_msg,
    point_msg,
    quaternion_from_yaw,
    seconds_to_stamp,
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
#: jerk_command: best effort (matches any publisher), but queued: on the wall clock each takes effect at its instant.
#: Commands (jerk_command, walking_trajectory) a reader of the fake robot keeps while its process is held up:
#: 1 s at 100 Hz, taken before the hold-up is simulated (:meth:`FakeRobotNode._take_queued_commands`).
COMMAND_QUEUE: int = 100
COMMAND_QOS = QoSProfile(depth=COMMAND_QUEUE, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)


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
    max_foot_speed: float = setting(
        MAX_FOOT_SPEED, "Largest speed of a foot: a commanded move that would need more is a fault (foot_jumps) "
        "and the foot moves at this speed instead of jumping", "m/s", 0.01, 100.0)
    position_noise: float = setting(0.0, "Standard deviation of the com_state position noise", "m", 0.0, 1.0)
    velocity_noise: float = setting(0.0, "Standard deviation of the com_state velocity noise", "m/s", 0.0, 10.0)
    zmp_noise: float = setting(0.0, "Standard deviation of the zmp_measured noise", "m", 0.0, 1.0)
    latency: float = setting(0.0, "Age of the measurement each com_state/zmp_measured carries", "s", 0.0, 10.0)
    seed: int = setting(0, "Seed of the measurement noise generator (reseeded when changed)", "", 0, 2**31 - 1)
    command_timeout: float = setting(
        0.05, "Time without a fresh jerk_command after which the robot stops holding the last jerk and balances "
        "on its own (DCM feedback), and without a fresh walking_trajectory after which its feet stay down once "
        "on the ground; 0: hold the last jerk and trajectory forever", "s", 0.0, 10.0)
    balance_dcm_gain: float = setting(2.0, "Gain of the DCM feedback of the robot's own balance (no command)",
                                      "1/s", 0.1, 100.0)
    balance_zmp_gain: float = setting(50.0, "Rate at which the robot's own balance moves its ZMP to where the DCM "
                                      "feedback wants it", "1/s", 1.0, 1000.0)
    balance_margin: float = setting(0.01, "Distance the robot's own balance keeps its ZMP inside the support polygon",
                                    "m", 0.0, 0.1)
    fall_distance: float = setting(
        100.0, "Distance of the true DCM (capture point) outside the soles on the ground (any, with no foot on the "
        "ground) past which the robot has fallen for good: it lies still from then on (at rest where its CoM was, "
        "commands, feet commands and pushes ignored, ERROR fell for good) until the node restarts (a pendulum "
        "integrated on reaches 1e88 m); far beyond any step's reach, and beyond where the ZMP has long left the soles",
        "m", 0.01, 100.0)
    lockstep: bool = setting(False, "Own simulated time: publish /clock and step it by lockstep_period once the "
                             "command answering the latest com_state has arrived (run the nodes with use_sim_time)")
    lockstep_period: float = setting(0.01, "Simulated time of one lockstep step (the mpc node's control_period)",
                                     "s", 1e-4, 1.0)
    lockstep_timeout: float = setting(1.0, "Wall-clock time after which a lockstep step goes on without its command",
                                      "s", 0.001, 3600.0)
    lockstep_start: float = setting(100.0, "Simulated time at start, in lockstep", "s", 1.0, 1e6)
    lockstep_pause_at: float = setting(0.0, "In lockstep, hold the simulation once its time reaches this (0: never)",
                                       "s", 0.0, 1e9)
    simulation_delay: float = setting(
        0.04, "On the wall clock, how far the simulation runs behind the node clock: a jerk_command or "
        "walking_trajectory takes effect at the instant it was sent (its DDS source timestamp), however late this "
        "process gets to it within that delay; the measurements are stamped with their true (simulated) time, so "
        "they are that much older when published. 0: commands take effect when this process handles them",
        "s", 0.0, 1.0)

    @property
    def model(self) -> LipmModel:
        """The robot's true pendulum."""
        return LipmModel(self.com_height, self.gravity)

    def feet(self) -> PhysicalFeet:
        """The robot's physical feet (unknown until the first command)."""
        return PhysicalFeet(self.foot_length, self.foot_width, self.max_foot_speed)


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
        """The newest sample taken at or before ``t`` (dropping older ones), or None. "At" is within 1 ns:
        ``now - latency`` in floating point falls a rounding error short of the sample it names."""
        samples, t = self._samples, t + 1e-9
        while len(samples) > 1 and samples[1][0] <= t:
            samples.popleft()
        return samples[0] if samples and samples[0][0] <= t else None

    def clear(self) -> None:
        self._samples.clear()


class BalanceMonitor:
    """Where the true ZMP is with respect to the true support polygon, and its worst.

    Attributes:
        margin: Signed distance of the last ZMP checked to its polygon, in m
            (> 0 outside, +inf without a polygon: no foot on the ground; NaN before any check).
        max_violation: Worst distance outside since start, in m (0 if never outside).
    """

    def __init__(self) -> None:
        self.margin = math.nan
        self.max_violation = 0.0
        self._worst = -math.inf
        self._polygon: SupportPolygon | None = None
        self._edges: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 2)), np.zeros(0))

    def check(self, polygon: SupportPolygon | None, zmp: np.ndarray) -> None:
        """Measure ``zmp`` (2,) m against ``polygon`` (None: no support at all, a fall)."""
        if polygon is None:
            self.margin = self.max_violation = self._worst = math.inf
            return
        if polygon is not self._polygon:  # half-planes computed once per support phase
            self._polygon, self._edges = polygon, (polygon.normals, polygon.offsets)
        normals, offsets = self._edges
        margin = float(np.max(normals @ zmp - offsets))  # exact inside; outside, see signed_distance
        self.margin = margin if margin <= 0.0 else polygon.signed_distance(zmp)
        self.max_violation = max(self.max_violation, self.margin)
        self._worst = max(self._worst, self.margin)

    def forget(self) -> None:
        """No polygon known (the feet are unknown)."""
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


@dataclass(frozen=True)
class Incident:
    """The first instant of a fall (the true ZMP just left the soles on the ground), with what the robot was doing.

    Attributes:
        time: When, in s (robot clock).
        violation: Distance of the true ZMP outside the soles on the ground, in m (inf: no foot on the ground).
        com: (3, 2) CoM position (m), velocity (m/s), acceleration (m/s²) then.
        jerk: (2,) jerk held then, in m/s³.
        balancing: Whether the robot balanced on its own (no fresh command).
        command_age: Time since the latest jerk command, in s (inf: none yet).
        trajectory_age: Time since the latest feet command, in s (inf: none yet).
        contact: The feet on the ground (``left,right``, ``left``, ``right``, ``none``).
    """

    time: float
    violation: float
    com: np.ndarray
    jerk: np.ndarray
    balancing: bool
    command_age: float
    trajectory_age: float
    contact: str

    def describe(self) -> str:
        c = self.com
        how = "balancing on its own" if self.balancing else "holding the commanded jerk"
        outside = "no foot on the ground" if self.violation == math.inf else \
            f"true ZMP {self.violation * 1e3:.1f} mm outside the soles on the ground ({self.contact})"
        return (f"fall at {self.time:.3f} s: {outside}; CoM ({c[0, 0]:.3f}, {c[0, 1]:.3f}) m at "
                f"({c[1, 0]:.3f}, {c[1, 1]:.3f}) m/s, jerk ({self.jerk[0]:.1f}, {self.jerk[1]:.1f}) m/s^3, {how};"
                f" last jerk_command {self.command_age:.3f} s ago, last walking_trajectory "
                f"{self.trajectory_age:.3f} s ago")


class RobotSimulation:
    """The fake robot without ROS: state, physical feet, commands, pushes, its own balance, its measurements' history.

    Times are in s on the robot's clock (the node clock, or the simulated
    time in lockstep). See the module docstring for what it does.

    Attributes:
        robot: The integrated CoM state.
        feet: Where the feet are (:class:`~lipm_mpc_ros.physical_feet.PhysicalFeet`).
        balance: Where the true ZMP is with respect to the soles on the ground.
        history: The states, for measurements published ``latency`` later.
        last_command: Time of the latest jerk command (None: none yet).
        last_feet_command: Time of the latest feet command (None: none yet).
    """

    def __init__(self, settings: FakeRobotSettings) -> None:
        self.settings = settings
        self.model = settings.model
        self.robot = LipmRobot(np.array([settings.initial_com_x, settings.initial_com_y]))
        self.feet = settings.feet()
        self.balance = BalanceMonitor()
        self.history = DelayLine()
        self.last_command: float | None = None
        self.last_feet_command: float | None = None
        self._balancing = False
        self._hold = self.robot.state[0].copy()  # where the CoM is kept without feet known
        self._pushes: list[tuple[float, int, np.ndarray]] = []  # heap of (time, order, velocity change)
        self._order = 0
        self.incidents = 0  # falls begun (the true ZMP leaving the soles on the ground)
        self.last_incident: Incident | None = None
        self.fallen_at: float | None = None  # when the robot fell for good (fall_distance), None: up

    # -------------------------------------------------------------- inputs
    def configure(self, settings: FakeRobotSettings) -> None:
        """New settings, at once (the initial CoM only matters at start)."""
        self.settings, self.model = settings, settings.model
        self.feet.configure(settings.foot_length, settings.foot_width, settings.max_foot_speed)

    def command(self, t: float, jerk: np.ndarray) -> None:
        """Hold ``jerk`` (2,) m/s³ from ``t`` on (the robot's own balance stops); ignored once fallen."""
        self.advance(t)
        if self.fallen_at is not None:
            return
        self.robot.jerk = np.asarray(jerk, dtype=float)
        self.last_command = t
        self._balancing = False

    def command_feet(self, t: float, times: np.ndarray, poses: np.ndarray, velocities: np.ndarray,
                     accelerations: np.ndarray | None = None, issued: float | None = None) -> None:
        """Move the feet along samples from ``t`` on (:meth:`~lipm_mpc_ros.physical_feet.PhysicalFeet.command`).

        Raises:
            ValueError: on a malformed or non-finite command.
        """
        self.advance(t)
        if self.fallen_at is not None:
            self.feet.check_command(times, poses, velocities, accelerations)
            return
        known = self.feet.known
        self.feet.command(t, times, poses, velocities, accelerations, issued)
        self.last_feet_command = t
        if not known:
            self._check()  # the feet just put down: the balance from now on

    def push(self, t: float, velocity_change: np.ndarray) -> float:
        """Add ``velocity_change`` (2,) m/s to the CoM velocity at ``t`` (now if ``t`` has passed); when, in s."""
        now = self.robot.time
        when = t if now is None or t > now else now
        if self.fallen_at is not None:
            return when  # lying still
        heapq.heappush(self._pushes, (when, self._order, np.asarray(velocity_change, dtype=float)))
        self._order += 1
        if now is not None and when <= now:
            self._apply_pushes(now)
        return when

    # --------------------------------------------------------------- state
    def _fresh(self, t: float, last: float | None) -> bool:
        timeout = self.settings.command_timeout
        return timeout <= 0.0 or last is None or t - last < timeout

    def commanded(self, t: float) -> bool:
        """Whether the robot follows the commands at ``t``: one is fresh, none came yet (it holds zero jerk,
        standing as it started), or ``command_timeout`` is 0."""
        return self._fresh(t, self.last_command)

    @property
    def balancing(self) -> bool:
        """Whether the robot balances on its own (no fresh command)."""
        return self._balancing

    def polygon(self) -> SupportPolygon | None:
        """The soles on the ground now (None: none, or feet unknown)."""
        return self.feet.support()

    # ----------------------------------------------------------- integrate
    def advance(self, t: float) -> bool:
        """Integrate up to ``t`` (s), in steps of at most ``integration_period``, checking the balance at each.

        Returns:
            False if the clock jumped (backwards, or more than
            :data:`MAX_INTEGRATION_STEP` ahead): the time base restarts at
            ``t``, the state is kept, the feet stay where they are (their
            command dropped) and the history is forgotten.
        """
        robot = self.robot
        if robot.time is None:
            robot.time = t
            self._sample(t)
            return True
        if t < robot.time or t - robot.time > MAX_INTEGRATION_STEP:
            robot.time = t
            self.history.clear()
            self.feet.restart(t)
            self._apply_pushes(t)
            self._sample(t)
            return False
        if self.fallen_at is not None:  # lying still
            robot.time = t
            return True
        step = self.settings.integration_period
        feet = self.feet
        while robot.time < t and self.fallen_at is None:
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
            if feet.known and not feet.holding and not self._fresh(now, self.last_feet_command):
                feet.hold()  # no fresh trajectory: what is on the ground stays there
            if end > now:
                robot.advance(end)
            else:
                robot.time = end
            feet.advance(end)
            self._apply_pushes(end)
            self._sample(end)
            self._check_fallen(end)
        if self.fallen_at is not None:
            robot.time = t
        return True

    def _check_fallen(self, t: float) -> None:
        """Fallen for good at ``t`` if the true DCM is more than ``fall_distance`` outside the soles on the ground:
        the robot lies still from then on (its velocity and acceleration zero)."""
        if not self.feet.known:
            return
        polygon, state = self.feet.support(), self.robot.state
        dcm = state[0] + state[1] / self.model.omega
        if polygon is not None and polygon.signed_distance(dcm) <= self.settings.fall_distance:
            return
        self.fallen_at = t
        state[1:] = 0.0
        self.robot.jerk = np.zeros(2)
        self._pushes.clear()

    def _balance(self, t: float) -> None:
        """Set the jerk of the robot's own balance at ``t``, over the soles on the ground."""
        if not self._balancing:
            self._balancing = True
            self._hold = self.robot.state[0].copy()
        s = self.settings
        self.robot.jerk = balance_jerk(self.robot.state, self.model, self.polygon(), self._hold,
                                       s.balance_dcm_gain, s.balance_zmp_gain, s.balance_margin)

    def _apply_pushes(self, t: float) -> None:
        while self._pushes and self._pushes[0][0] <= t:
            _, _, change = heapq.heappop(self._pushes)
            self.robot.state[1] += change

    def _sample(self, t: float) -> None:
        """Record the state at ``t`` and check the true ZMP against the soles on the ground."""
        self.history.record(t, self.robot.state.copy())
        self._check()

    def _check(self) -> None:
        if not self.feet.known:
            self.balance.forget()
            return
        was_outside = self.balance.margin > 0.0
        self.balance.check(self.feet.support(), self.model.zmp(self.robot.state))
        if self.balance.margin > 0.0 and not was_outside:
            robot, t = self.robot, self.robot.time
            self.incidents += 1
            self.last_incident = Incident(
                t, self.balance.margin, robot.state.copy(), robot.jerk.copy(), self._balancing,
                math.inf if self.last_command is None else t - self.last_command,
                math.inf if self.last_feet_command is None else t - self.last_feet_command,
                self.feet.contact_names)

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
        feet_expected: The mpc node sends a ``walking_trajectory`` every tick: a step waits for its own (after a
            timeout too: the node's watchdog ticks send theirs, stamped with the step's time).
        feet_stamp_ns: Stamp of the latest ``walking_trajectory``, in integer ns.
    """

    #: A trajectory stamped this close to the step's time (ns) is the step's (the stamp is rounded from float s).
    SAME_STAMP_NS = 1000

    def __init__(self, start: float) -> None:
        self.time_ns = round(start * 1e9)
        self.awaited: tuple[int, int] | None = None
        self.answered = True
        self.degraded = False
        self.timeouts = 0
        self.feet_expected = False
        self.feet_stamp_ns = -1
        self.waiting_since = time.monotonic()
        self.sent = time.monotonic()

    @property
    def time(self) -> float:
        return self.time_ns * 1e-9

    def feet_missing(self) -> bool:
        """Whether the step still waits for its ``walking_trajectory``."""
        return self.feet_expected and self.feet_stamp_ns < self.time_ns - self.SAME_STAMP_NS


@dataclass(frozen=True)
class FeetCommand:
    """The feet's part of a ``walking_trajectory`` message.

    Attributes:
        stamp: ``header.stamp`` in s (when the mpc node computed it); ``stamp_ns`` the same in integer ns.
        frame: ``header.frame_id``.
        times: (n,) absolute sample times in s.
        poses: (2, n, 4) left, right foot x, y, z (m, z = sole height above the ground), yaw (rad).
        velocities: (2, n, 4) their linear velocity (m/s) and yaw rate (rad/s).
        accelerations: (2, n, 4) their linear acceleration (m/s²) and yaw acceleration (rad/s²).
    """

    stamp: float
    stamp_ns: int
    frame: str
    times: np.ndarray
    poses: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray


class WalkingTrajectoryReader:
    """The feet of serialized ``walking_trajectory`` messages, read with numpy.

    rclpy's deserialization of one 17-point ``MultiDOFJointTrajectory`` takes
    milliseconds (it builds every Transform and Twist as a Python object): the
    robot reads the CDR bytes (little endian, as rclpy publishes them)
    itself. The layout of a message (its frame, joint names and number of
    points, from which every offset follows) is parsed once and kept while
    the messages keep it; each message then costs a few array gathers. The
    result is what :func:`~lipm_mpc_ros.ros.trajectory_messages.read_walking_trajectory`
    gives for the two feet.
    """

    _HEADER = b"\x00\x01"  # encapsulation CDR_LE

    def __init__(self) -> None:
        self._key: tuple | None = None

    def read(self, data: bytes, left_id: str, right_id: str) -> FeetCommand:
        """The feet of ``data`` (a serialized message). Raises ValueError if it is malformed or has no such foot."""
        try:
            return self._read(bytes(data), left_id, right_id)
        except (struct.error, IndexError, OverflowError) as error:  # offsets past the end: a truncated message
            self._key = None
            raise ValueError(f"walking_trajectory: malformed message ({error})") from error

    def _read(self, data: bytes, left_id: str, right_id: str) -> FeetCommand:
        if len(data) < 16 or data[:2] != self._HEADER:
            raise ValueError("walking_trajectory: not a little-endian CDR message")
        frame, names, points_end = _cdr_header(data)
        key = (len(data), data[12:points_end], left_id, right_id)
        if key != self._key:
            self._layout(data, frame, names, points_end, left_id, right_id)
            self._key = key
        u32 = np.frombuffer(data, dtype="<u4", offset=4, count=(len(data) - 4) // 4)
        if np.any(u32[self._counts] != self._joints):
            self._key = None
            raise ValueError("walking_trajectory: each point must have one transform, velocity and acceleration "
                             "per joint")
        doubles = np.frombuffer(data, dtype="<f8", offset=4, count=(len(data) - 4) // 8)
        sec, nanosec = struct.unpack_from("<iI", data, 4)
        stamp_ns = sec * 1_000_000_000 + nanosec
        stamp = sec + nanosec * 1e-9
        durations = np.frombuffer(data, dtype="<i4", offset=4, count=(len(data) - 4) // 4)[self._durations]
        times = stamp + durations[0] + u32[self._durations[1]] * 1e-9
        poses = np.empty(self._shape)
        poses[..., :3] = doubles[self._positions]
        x, y, z, w = (doubles[self._rotations[..., i]] for i in range(4))
        squared = x * x + y * y + z * z + w * w
        if not (np.all(np.isfinite(squared)) and np.all(squared > 0.0)):
            raise ValueError("walking_trajectory: a foot rotation is not a valid quaternion")
        poses[..., 3] = np.arctan2(2.0 * (w * z + x * y), squared - 2.0 * (y * y + z * z))
        return FeetCommand(stamp, stamp_ns, frame, times, poses, doubles[self._velocities],
                           doubles[self._accelerations])

    def _layout(self, data: bytes, frame: str, names: list[str], points_end: int, left_id: str,
                right_id: str) -> None:
        feet = []
        for name in (left_id, right_id):
            if name not in names:
                raise ValueError(f"walking_trajectory: no joint {name!r} (joint_names {names})")
            feet.append(names.index(name))
        joints = len(names)
        (n,) = struct.unpack_from("<I", data, points_end - 4)
        counts, transforms, velocities, accelerations, durations = [], [], [], [], []
        pos = points_end
        for _ in range(n):
            for size, starts in ((7, transforms), (6, velocities), (6, accelerations)):
                pos = _cdr_align(pos, 4)
                counts.append(pos)
                pos = _cdr_align(pos + 4, 8)
                starts.append(pos)
                pos += 8 * size * joints
            pos = _cdr_align(pos, 4)
            durations.append(pos)
            pos += 8
        if pos > len(data):
            raise ValueError("walking_trajectory: truncated message")
        words = lambda offsets: (np.array(offsets, dtype=np.int64) - 4) // 4  # noqa: E731 (index in a view)
        self._counts, self._joints = words(counts), joints
        self._durations = np.stack([words(durations), words(durations) + 1])
        feet_index = np.array(feet)[:, None, None]
        first_transform = ((np.array(transforms, dtype=np.int64) - 4) // 8)[None, :, None] + 7 * feet_index
        self._positions = first_transform + np.arange(3)
        self._rotations = first_transform + 3 + np.arange(4)
        linear_and_yaw = np.array([0, 1, 2, 5])  # of a Twist: linear x, y, z; angular z
        first_velocity = ((np.array(velocities, dtype=np.int64) - 4) // 8)[None, :, None] + 6 * feet_index
        self._velocities = first_velocity + linear_and_yaw
        first_acceleration = ((np.array(accelerations, dtype=np.int64) - 4) // 8)[None, :, None] + 6 * feet_index
        self._accelerations = first_acceleration + linear_and_yaw
        self._shape = (2, n, 4)


def _cdr_align(pos: int, size: int) -> int:
    """``pos`` (byte offset in the message) aligned to ``size`` from the payload's start (byte 4)."""
    return pos + (-(pos - 4)) % size


def _cdr_header(data: bytes) -> tuple[str, list[str], int]:
    """The frame id and joint names of a serialized trajectory, and the offset just after its point count."""
    pos = 12  # after the encapsulation and header.stamp

    def string() -> str:
        nonlocal pos
        pos = _cdr_align(pos, 4)
        (length,) = struct.unpack_from("<I", data, pos)
        start, pos = pos + 4, pos + 4 + length
        if length == 0 or pos > len(data):
            raise ValueError("walking_trajectory: malformed string")
        return data[start:pos - 1].decode()

    try:
        frame = string()
        pos = _cdr_align(pos, 4)
        (count,) = struct.unpack_from("<I", data, pos)
        pos += 4
        if count > 64:
            raise ValueError(f"walking_trajectory: {count} joints")
        names = [string() for _ in range(count)]
        pos = _cdr_align(pos, 4) + 4
        if pos > len(data):
            raise ValueError("walking_trajectory: truncated message")
    except (struct.error, UnicodeDecodeError) as error:
        raise ValueError(f"walking_trajectory: malformed message ({error})") from error
    return frame, names, pos


class FakeRobotNode(GuardedNode):
    """ROS adapter of the fake robot (see the module docstring)."""

    NAME = "fake_robot"
    STATUS_NAME = "balance"  # the status: "<full name>: balance", e.g. "/fake_robot: balance"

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
        self._support_msg, self._feet_msg = PolygonStamped(), PoseArray()
        self._feet_msg.poses = [Pose(), Pose()]
        self._support_pub = self.create_publisher(PolygonStamped, "true_support_polygon", RELIABLE_QOS)
        self._feet_pub = self.create_publisher(PoseArray, "true_feet", RELIABLE_QOS)
        self._support_drawn: SupportPolygon | None | bool = False  # the polygon in _support_msg (False: none yet)
        # On the wall clock with a simulation delay, the commands take effect at the instant they were sent:
        # the callbacks get the message info (its DDS source timestamp), which only rclpy's
        # SingleThreadedExecutor passes (runtime.run picks it for a node that sets needs_message_info).
        self.needs_message_info = not s.lockstep and s.simulation_delay > 0.0
        on_jerk, on_trajectory = self.on_jerk, self.on_trajectory
        if self.needs_message_info:
            on_jerk = lambda msg, info: self.on_jerk(msg, info)  # noqa: E731 (two parameters: info wanted)
            on_trajectory = lambda data, info: self.on_trajectory(data, info)  # noqa: E731
        # Every command matters on the wall clock (each takes effect at its own instant): a queue, not the newest.
        jerk_sub = self.guarded_subscription(Vector3Stamped, "jerk_command", on_jerk, COMMAND_QOS)
        # Reliable as the mpc node publishes it: every tick's feet arrive (raw: decoded with numpy, not rclpy).
        self._trajectory_reader = WalkingTrajectoryReader()
        trajectory_sub = self.guarded_subscription(MultiDOFJointTrajectory, "walking_trajectory", on_trajectory,
                                                   QoSProfile(depth=COMMAND_QUEUE, history=HistoryPolicy.KEEP_LAST,
                                                              reliability=ReliabilityPolicy.RELIABLE,
                                                              durability=DurabilityPolicy.VOLATILE), raw=True)
        self._command_subscriptions = (jerk_sub, trajectory_sub) if self.needs_message_info else ()
        self._taking_queued = False
        self.guarded_subscription(Vector3Stamped, "push", self.on_push, RELIABLE_QOS)
        self.lockstep: Lockstep | None = None
        self._timeouts_reported = 0
        self._incidents_logged = 0
        #: Wall clock: commands waiting for the simulation to reach the instant they were sent, a heap of
        #: (time in s, order, apply(time), topic); and how many came later than simulation_delay.
        self._commands: list[tuple[float, int, Callable[[float], None], str]] = []
        self._order = itertools.count()
        self.late_commands = 0
        self.stale_commands = 0  # later than command_timeout: dropped
        self._sent: float | None = None  # source time of the command being taken
        self._faults_reported = 0
        self._fault_seen = -math.inf  # monotonic time of the latest foot fault reported
        if s.lockstep:
            self.lockstep = Lockstep(s.lockstep_start)
            self._clock_pub = self.create_publisher(ClockMsg, "/clock", RELIABLE_QOS)
            self.guarded_timer(LOCKSTEP_POLL, self.on_lockstep_poll, "lockstep",
                               clock=Clock(clock_type=ClockType.STEADY_TIME))
            self.sim.advance(self.lockstep.time)
            self.lockstep.answered = not self._publish(self.lockstep.time)
        else:
            # No integration timer: the integration is exact, so it runs when something happens (a command, a
            # trajectory, a push, a measurement), up to that instant, in steps of at most integration_period.
            self._state_timer = self.guarded_timer(s.state_period, self.on_state_tick, "state publication")
        self.diagnostics = DiagnosticsReporter(self, self.STATUS_NAME, self.report)

    @property
    def robot(self) -> LipmRobot:
        """The integrated CoM state."""
        return self.sim.robot

    # ---------------------------------------------------------- settings
    def _check_settings(self, s: FakeRobotSettings) -> None:
        """Reject a lockstep switch (SettingsError)."""
        if s.lockstep != (self.lockstep is not None):
            raise SettingsError("lockstep", "chosen at start; it cannot change while the node runs")

    def _apply_settings(self, s: FakeRobotSettings) -> None:
        """Take new settings at once."""
        self.sim.configure(s)
        if s.seed != self._seed:
            self._rng, self._seed = np.random.default_rng(s.seed), s.seed
        if self.lockstep is None:
            if self._state_timer.timer_period_ns != round(s.state_period * 1e9):
                self._state_timer.timer_period_ns = round(s.state_period * 1e9)
        else:
            self._run_lockstep()  # a pause lifted

    # ------------------------------------------------------------ inputs
    def _now(self) -> float | None:
        """The robot's time: the simulated one in lockstep, else the node clock's less ``simulation_delay``
        (None before the clock starts)."""
        if self.lockstep is not None:
            return self.lockstep.time
        now = clock_seconds(self.get_clock())
        return None if now is None else now - self.parameters.value.simulation_delay

    def _when_sent(self, info: dict | None, now: float) -> float:
        """Wall clock: the instant a command takes effect, the time it was sent (DDS source timestamp, on the
        system clock, as the node clock unless ``use_sim_time``), never before the simulation's time (a command
        handled more than ``simulation_delay`` after it was sent is late: counted, and applied at once)."""
        sim_time = self.sim.robot.time
        sent = now
        self._sent = None
        if info is not None and info.get("source_timestamp") and not self.get_clock().ros_time_is_active:
            sent = self._sent = info["source_timestamp"] * 1e-9
        if sim_time is not None and sent < sim_time:
            if sent < sim_time - 1e-6:
                self.late_commands += 1
            sent = sim_time
        return sent

    def _take_effect(self, info: dict | None, now: float, apply: Callable[[float], None], topic: str,
                     computed: float | None = None) -> None:
        """Wall clock: ``apply(t)`` at the instant the command was sent (:meth:`_when_sent`), once the
        simulation gets there (at once if it is there); one that raises ValueError then (a command checked on
        arrival, but that the state of the feet cannot take) is a rejected message of ``topic``. A command
        older than ``command_timeout`` when it would take effect (delivered late: e.g. resent by DDS after its
        sender's process stalled), or sent more than ``command_timeout`` after the instant it was ``computed``
        for (its stamp, s: the sender's process stopped between computing and sending it), is dropped: the
        robot went on without it, a stale swing must not move a foot."""
        when = self._when_sent(info, now)
        timeout, sent = self.parameters.value.command_timeout, self._sent
        if timeout > 0.0 and sent is not None and (
                when - sent > timeout or (computed is not None and computed > 0.0 and sent - computed > timeout)):
            self.stale_commands += 1
            return
        heapq.heappush(self._commands, (when, next(self._order), apply, topic))
        if not self._taking_queued:
            self._advance(now)

    def on_jerk(self, msg: Vector3Stamped, info: dict | None = None) -> None:
        """Hold the commanded jerk from the instant it was sent on (wall clock, :meth:`_take_effect`; in lockstep:
        from now, the step's command, then the next step)."""
        now = self._now()
        if now is None:
            return
        check_frame(msg.header, self.frames.value.world_frame, "jerk_command")
        jerk = vector_to_array(msg, "jerk")
        step = self.lockstep
        if step is None:
            self._take_effect(info, now, lambda t: self.sim.command(t, jerk), "jerk_command")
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

    def on_trajectory(self, data: bytes, info: dict | None = None) -> None:
        """Move the feet along a serialized ``walking_trajectory`` from the instant it was sent on (wall clock,
        :meth:`_take_effect`; in lockstep: from now, the step's).

        The first one puts the feet down where its first sample says.
        """
        now = self._now()
        if now is None:
            return
        f = self.frames.value
        command = self._trajectory_reader.read(data, f.left_foot_id, f.right_foot_id)
        if command.frame not in ("", f.world_frame):
            raise ValueError(f"walking_trajectory: frame_id {command.frame!r} is not the world frame "
                             f"{f.world_frame!r}")
        if self.lockstep is None:
            PhysicalFeet.check_command(command.times, command.poses, command.velocities, command.accelerations)
            self._take_effect(info, now, lambda t: self._move_feet(t, command), "walking_trajectory", command.stamp)
            return
        self._advance(now)
        self._move_feet(now, command)
        step = self.lockstep
        if step is not None:
            step.feet_stamp_ns, step.feet_expected = command.stamp_ns, True  # one comes every tick
            if step.answered:
                self._run_lockstep()

    def _move_feet(self, t: float, command: FeetCommand) -> None:
        """The feet along ``command`` from ``t`` on (the first command puts them down)."""
        known = self.sim.feet.known
        self.sim.command_feet(t, command.times, command.poses, command.velocities, command.accelerations,
                              issued=command.stamp)
        if not known:
            left, right = self.sim.feet.poses[:, :2].round(3).tolist()
            self.get_logger().info(f"feet put down where the first walking_trajectory says: left {left},"
                                   f" right {right}")

    # ---------------------------------------------------------- wall clock
    def on_state_tick(self) -> None:
        now = self._now()
        if now is not None:
            self._advance(now)
            self._publish(now)

    def _take_queued_commands(self) -> None:
        """Wall clock: take the commands already in this process's readers but not yet handled (queued while the
        process was held up: a garbage collection, the machine's load), so that the simulation applies each at
        the instant it was sent before simulating past it. A real robot got them on time; without this, the
        hold-up was simulated as the robot going without commands (its own balance, its feet held) and the
        commands then came late, or stale."""
        if self._taking_queued:
            return
        self._taking_queued = True
        try:
            for subscription in self._command_subscriptions:
                while True:
                    with subscription.handle:
                        taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
                    if taken is None:
                        break
                    subscription.callback(*taken)  # (message, info): the guarded callback, as the executor calls
        finally:
            self._taking_queued = False

    def _advance(self, t: float) -> None:
        """Simulate up to ``t``, applying the commands due on the way (wall clock) at their instants (those
        waiting in the readers taken first)."""
        self._take_queued_commands()
        commands = self._commands
        while commands and commands[0][0] <= t:
            when, _, apply, topic = heapq.heappop(commands)
            self._integrate(when)
            try:
                apply(when)
            except ValueError as error:
                self.incidents.reject(topic, str(error))
        self._integrate(t)

    def _integrate(self, t: float) -> None:
        if not self.sim.advance(t):
            self.get_logger().warning(f"clock jumped to {t:.3f} s: time base restarted")
            self._commands.clear()
        if self.sim.incidents > self._incidents_logged:  # each fall once, with what the robot was doing
            self._incidents_logged = self.sim.incidents
            self.get_logger().error(self.sim.last_incident.describe())

    # ------------------------------------------------------------ lockstep
    def _paused(self) -> bool:
        pause_at = self.parameters.value.lockstep_pause_at
        return pause_at > 0.0 and self.lockstep.time >= pause_at - 1e-9

    def _run_lockstep(self, timed_out: bool = False) -> None:
        """Step while the current step's command (and trajectory, when due) is there and the simulation is not
        paused; ``timed_out``: the current step goes on without its command, so without its trajectory (the
        tick that would send them never came), the next ones wait for theirs again."""
        step = self.lockstep
        while step.answered and (timed_out or not step.feet_missing()) and not self._paused():
            timed_out = False
            step.time_ns += round(self.parameters.value.lockstep_period * 1e9)
            t = step.time
            self._advance(t)
            step.answered = not self._publish(t)
            step.waiting_since = step.sent = time.monotonic()

    def on_lockstep_poll(self) -> None:
        """Wall clock: step on after ``lockstep_timeout`` without the command; send the clock (and state) again."""
        step, wall = self.lockstep, time.monotonic()
        late = not self._paused() and wall - step.waiting_since > self.parameters.value.lockstep_timeout
        if step.answered and step.feet_missing() and late:  # not waited for again until one comes
            step.timeouts += 1
            step.feet_expected = False
            self.get_logger().warning(f"lockstep: no walking_trajectory for the step of {step.time:.3f} s after"
                                      f" {wall - step.waiting_since:.2f} s: stepping on (timeouts: {step.timeouts})")
        if step.answered:
            self._run_lockstep()
        elif late:
            step.timeouts += 1
            step.answered = step.degraded = True
            self.get_logger().warning(f"lockstep: no command for the state of {step.time:.3f} s after"
                                      f" {wall - step.waiting_since:.2f} s: stepping on (timeouts: {step.timeouts})")
            self._run_lockstep(timed_out=True)
        if wall - step.sent >= LOCKSTEP_RESEND:
            step.sent = wall
            self._clock_pub.publish(self._clock_msg)
            if not step.answered and step.awaited is not None:  # a node that missed them (not while paused: answered)
                self._state_pub.publish(self._state_msg)
                self._zmp_pub.publish(self._zmp_msg)

    # ------------------------------------------------------------ outputs
    def _publish(self, now: float) -> bool:
        """Publish the clock (lockstep), the measurement taken ``latency`` earlier (``com_state``, then
        ``zmp_measured``: the mpc node's tick waits for them, so they go first), then the true ZMP at ``now`` and
        the feet.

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
        measured = self.sim.history.read(now - s.latency)
        if measured is not None:
            t, state = measured
            stamp, rng = seconds_to_stamp(t), self._rng
            self._state_pub.publish(odometry_msg(
                state[0] + rng.normal(0.0, s.position_noise, 2), state[1] + rng.normal(0.0, s.velocity_noise, 2),
                s.com_height, frame, "com", stamp, out=self._state_msg))
            self._zmp_pub.publish(point_msg(self.sim.model.zmp(state) + rng.normal(0.0, s.zmp_noise, 2), frame,
                                            stamp, out=self._zmp_msg))
            if self.lockstep is not None:
                self.lockstep.awaited = (stamp.sec, stamp.nanosec)
        self._true_zmp_pub.publish(point_msg(self.sim.true_zmp(), frame, stamp_now, out=self._true_zmp_msg))
        self._publish_feet(frame, stamp_now)
        return measured is not None

    def _publish_feet(self, frame: str, stamp: StampMsg) -> None:
        """``true_support_polygon`` (the soles on the ground; empty: none, or feet unknown) and ``true_feet``."""
        feet = self.sim.feet
        support = self._support_msg
        support.header.frame_id = frame
        support.header.stamp = stamp
        polygon = feet.support()
        if polygon is not self._support_drawn:  # new points only when the support changed
            support.polygon.points = [] if polygon is None else [
                Point32(x=float(x), y=float(y), z=0.0) for x, y in polygon.vertices]
            self._support_drawn = polygon
        self._support_pub.publish(support)
        if not feet.known:
            return
        msg = self._feet_msg
        msg.header.frame_id, msg.header.stamp = frame, stamp
        for pose, (x, y, z, yaw) in zip(msg.poses, feet.poses.tolist()):
            pose.position.x, pose.position.y, pose.position.z = x, y, z
            pose.orientation = quaternion_from_yaw(yaw)
        self._feet_pub.publish(msg)

    # ------------------------------------------------------- diagnostics
    def _feet_condition(self) -> Condition | None:
        """ERROR for a foot fault since the previous report, or in the last :data:`INCIDENT_HOLD` s."""
        feet = self.sim.feet
        new = feet.fault_count - self._faults_reported
        if new > 0:
            self._faults_reported, self._fault_seen = feet.fault_count, time.monotonic()
            self.get_logger().error(f"foot fault{'s' if new > 1 else ''} ({new}): {feet.last_fault.describe()}"
                                    f" (max_foot_speed {self.parameters.value.max_foot_speed} m/s)")
        if time.monotonic() - self._fault_seen > INCIDENT_HOLD or feet.last_fault is None:
            return None
        return Condition(ERROR, f"foot jump: {feet.last_fault.describe()} (foot_jumps: {feet.fault_count})")

    def report(self, now: float | None) -> Report:
        """Conditions and values of the ``<node>: balance`` status (since the previous report)."""
        sim, step = self.sim, self.lockstep
        worst = sim.balance.worst_since_last_call()
        if sim.fallen_at is not None:
            condition = Condition(ERROR, f"fell for good at {sim.fallen_at:.3f} s: the DCM went more than fall_distance ="
                                         f" {self.parameters.value.fall_distance} m outside the soles on the ground;"
                                         " lying still (restart the node)")
        elif not sim.feet.known:
            condition = Condition(OK, "feet unknown: no walking_trajectory yet")
        elif worst == math.inf:
            condition = Condition(ERROR, "fell: no foot on the ground")
        elif worst > 0.0:
            condition = Condition(ERROR, f"fell: ZMP outside the soles on the ground by {worst * 1e3:.1f} mm")
        else:
            condition = Condition(OK, f"ZMP {-sim.balance.margin * 1e3:.1f} mm inside the soles on the ground")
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
        feet = sim.feet
        values = {"zmp_margin_m": sim.balance.margin, "max_zmp_violation_m": sim.balance.max_violation,
                  "foot_jumps": feet.fault_count, "max_foot_speed_mps": float(feet.max_speeds.max()),
                  "feet_in_contact": feet.contact_names,
                  "com_x": com[0], "com_y": com[1], "command": "own balance" if sim.balancing else "jerk_command",
                  "clock": "node" if step is None else ("lockstep paused" if self._paused() else "lockstep")}
        if step is not None:
            values.update({"sim_time_s": f"{step.time:.6f}", "lockstep_timeouts": step.timeouts})
        else:
            values.update({"simulation_delay_s": self.parameters.value.simulation_delay,
                           "late_commands": self.late_commands, "stale_commands": self.stale_commands})
        fall = condition if condition.level == ERROR else None
        return [fall, self._feet_condition(), no_command, timeouts, condition], values


def main(args: list[str] | None = None) -> int:
    """Entry point of ``fake_robot_node``: run the node until SIGINT/SIGTERM."""
    return run(FakeRobotNode, FakeRobotNode.NAME, args)


if __name__ == "__main__":
    sys.exit(main())
