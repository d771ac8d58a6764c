"""The humanoid node ``humanoid_sim``: the G1 or TALOS body of issue 21 in MuJoCo, at topic level (issue 23).

It stands in for a robot with a body beside ``fake_robot_node``: the mpc
node's ``jerk_command`` and ``walking_trajectory`` in, what the robot's own
estimator and sensors give out. It runs the offline closed loop's own code
(:class:`~lipm_mpc_ros.body.walk.BodyLoop`: stabilizer → whole-body IK →
servos → MuJoCo), with the MPC's answer taken from the topics instead of
solved in-process (:class:`TopicMpc`, :class:`TopicFeet`). Where the
stabilizer runs, and why, in ``docs/humanoid_node.md``: here, as the robot's
whole-body controller, between the pattern generator (the mpc node) and the
servos.

Each step of ``lockstep_period`` (the mpc node's ``control_period``), on the
fake robot's lockstep clock (:class:`~lipm_mpc_ros.ros.fake_robot_node.Lockstep`:
``/clock`` owned by this node, a step taken once the ``jerk_command``
answering the latest ``com_state`` and that tick's ``walking_trajectory`` have
arrived, or after ``lockstep_timeout`` s of wall time without them):

* the reference pendulum the stabilizer tracks is the CoM of the tick's
  ``walking_trajectory`` at the next tick (its first point: the mpc node's
  own reference, what it planned from advanced by its jerk; the mpc node
  pulls that reference towards ``com_state`` at the preset's
  ``reference_blend``, :meth:`~lipm_mpc_ros.controller.WalkingController.planning_state`),
  the feet's IK targets are the trajectory's samples at the next tick, the
  stabilizer turns the DCM error into ankle, force-difference and swing
  offsets, the IK into joint references, MuJoCo steps ``dt / timestep`` times;
* it publishes what a robot's estimator gives: ``com_state``
  (``nav_msgs/Odometry``: the whole-body CoM, MuJoCo's subtree CoM of the
  base, and its velocity, z its real height) and ``zmp_measured`` (the CoP
  of the foot contact forces; the last one while in the air), with
  ``latency`` (stamped with their measurement time) and Gaussian noise
  (``position_noise``, ``velocity_noise``, ``zmp_noise``, ``seed``); the same
  without noise nor latency, the body's truth: ``whole_body_com`` and
  ``true_zmp``;
  ``joint_states`` (``sensor_msgs/JointState``: every actuated joint's angle,
  velocity and servo torque); the feet: ``true_feet`` (``PoseArray`` [left,
  right], the real soles' centres, z = sole height, yaw), ``left_foot_wrench``
  and ``right_foot_wrench`` (``geometry_msgs/WrenchStamped``, world frame:
  ``force.z`` the sole's vertical contact force in N, ``torque`` zero), and
  ``true_support_polygon`` (``PolygonStamped``: the soles that carry weight,
  above :data:`~lipm_mpc_ros.body.walk.LOADED_FORCE`; empty in the air);
* its status ``<node>: balance`` is ERROR once the body fell (base below
  :data:`~lipm_mpc_ros.body.walk.FALL_HEIGHT` of its standing height or tilted
  past :data:`~lipm_mpc_ros.body.walk.FALL_TILT`), WARN while it balances on its
  own, for a rejected message and for steps without their command; values
  ``fell``, ``steps_landed``, ``max_landing_error_m`` (each footstep of the
  ``adapted_footstep_plan`` against the real sole at the end of its double
  support, as offline), ``cop_margin_m``, ``min_cop_margin_m``,
  ``max_stance_tilt_deg``, ``feet_in_contact``, ``command``, ``sim_time_s``,
  ``lockstep_timeouts``, ``robot``.

No command. Past ``command_timeout`` s of simulated time without a fresh
``jerk_command`` the body balances on its own: the reference pendulum,
pulled towards the measured CoM and velocity at the preset's
``reference_blend`` as the mpc node's is, is driven by the fake robot's own
balance law (:func:`~lipm_mpc_ros.ros.fake_robot_node.balance_jerk`: its DCM
brought over the soles that carry weight) and the stabilizer, IK and servos
go on around it; past ``command_timeout`` without a fresh ``walking_trajectory`` a foot on
the ground stays where it is and a foot in the air follows the last
trajectory until it touches down (WARN ``no command``). Before the first
command it stands where it started (``initial_com_x``, ``initial_com_y``: the
centre of its stance, feet ``foot_spacing`` apart, as the preset says).

Bad input. An unknown ``robot`` or a model the preset does not match ends the
node at start with one line naming it (exit 2, as every node's invalid
configuration). A ``walking_trajectory`` that is malformed, has NaN or
infinite values, lacks a foot (``left_foot_id``, ``right_foot_id``) or the CoM
(``com``) or has no point is rejected with the reason (WARN on the status, a log line a second at
most); so is a non-finite ``jerk_command`` or ``push``. The body then goes on
with what it had, then holds its posture (``command_timeout``). It never
crashes: every callback is guarded (:class:`~lipm_mpc_ros.ros.diagnostics.GuardedNode`).

Push: ``push`` (``Vector3Stamped``, m/s, like the fake robot's) adds the
velocity to the whole body at its stamp (now if it has passed).

Video: with ``video`` set to a path, the body is built with its meshes and
rendered (:class:`~lipm_mpc_ros.body.video.VideoRecorder`, MuJoCo's offscreen
renderer: ``MUJOCO_GL=egl`` headless) into that MP4 until the node stops.

Run: ``python -m lipm_mpc_ros.ros.humanoid_sim_node --ros-args --params-file config/humanoid_sim.yaml``
(the mpc node with the robot's controller settings: :func:`mpc_parameters`).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import Point32, PointStamped, Pose, PoseArray, PolygonStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.clock import Clock, ClockType, ROSClock
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..exceptions import SettingsError
from ..footsteps import Footstep, FootstepPlan
from ..controller import pull_towards, reference_pull
from ..model import LipmModel, integrate
from ..physical_feet import PhysicalFeet
from ..settings import ControllerSettings, setting
from ..simulation import Push
from ..swing_foot import YAW, FeetSamples, FootSamples
from .diagnostics import Condition, DiagnosticsReporter, GuardedNode, Report
from .fake_robot_node import (
    COMMAND_QOS,
    LOCKSTEP_POLL,
    LOCKSTEP_RESEND,
    DelayLine,
    FakeRobotSettings,
    FeetCommand,
    Lockstep,
    WalkingTrajectoryReader,
    balance_jerk,
)
from .messages import (
    ERROR,
    OK,
    PLAN_QOS,
    RELIABLE_QOS,
    WARN,
    FrameSettings,
    check_frame,
    odometry_msg,
    path_to_plan,
    point_msg,
    quaternion_from_yaw,
    seconds_to_stamp,
    stamp_to_seconds,
    vector_to_array,
)
from .parameters import SettingsParameters
from .trajectory_messages import COM_JOINT
from .runtime import run

#: The body's topics a bag of its walk records besides the walk's (:data:`~lipm_mpc_ros.ros.recorder.WALK_TOPICS`).
BODY_TOPICS: dict[str, tuple[type, Any]] = {
    "/joint_states": (JointState, RELIABLE_QOS),
    "/whole_body_com": (Odometry, RELIABLE_QOS),
    "/left_foot_wrench": (WrenchStamped, RELIABLE_QOS),
    "/right_foot_wrench": (WrenchStamped, RELIABLE_QOS),
}

_FAKE_ROBOT = {f.name: f for f in dataclasses.fields(FakeRobotSettings)}


def _fake_robot_setting(name: str) -> Any:
    """The fake robot's parameter ``name`` (default, description, unit, range): one declaration for both robots."""
    f = _FAKE_ROBOT[name]
    return dataclasses.field(default=f.default, metadata=f.metadata)


@dataclass(frozen=True)
class HumanoidSimSettings:
    """Parameters of the humanoid node (``humanoid_sim``), besides its frames."""

    robot: str = setting("g1", "Robot preset: a name in config/robots/ (g1, talos) or a preset YAML file; chosen at"
                         " start")
    initial_com_x: float = _fake_robot_setting("initial_com_x")
    initial_com_y: float = _fake_robot_setting("initial_com_y")
    position_noise: float = _fake_robot_setting("position_noise")
    velocity_noise: float = _fake_robot_setting("velocity_noise")
    zmp_noise: float = _fake_robot_setting("zmp_noise")
    latency: float = _fake_robot_setting("latency")
    seed: int = _fake_robot_setting("seed")
    command_timeout: float = setting(
        0.05, "Simulated time without a fresh jerk_command after which the body balances on its own (its reference"
        " pendulum on the fake robot's balance law), and without a fresh walking_trajectory after which its feet"
        " stay down once on the ground; 0: hold the last jerk and trajectory forever", "s", 0.0, 10.0)
    balance_dcm_gain: float = _fake_robot_setting("balance_dcm_gain")
    balance_zmp_gain: float = _fake_robot_setting("balance_zmp_gain")
    balance_margin: float = _fake_robot_setting("balance_margin")
    lockstep_period: float = _fake_robot_setting("lockstep_period")
    lockstep_timeout: float = _fake_robot_setting("lockstep_timeout")
    lockstep_start: float = _fake_robot_setting("lockstep_start")
    lockstep_pause_at: float = _fake_robot_setting("lockstep_pause_at")
    video: str = setting("", "MP4 file the body's video is written to while it walks (empty: none; chosen at start;"
                         " MUJOCO_GL=egl renders headless)")


def mpc_parameters(robot: str) -> dict[str, Any]:
    """The mpc node's parameters for ``robot``'s body: the preset's controller settings that differ from the
    defaults (sole, CoM height, its ``controller`` section: ``reference_blend`` among them, with which the mpc node
    plans from its own reference pulled towards this node's raw ``com_state``; without it the MPC would close the
    loop on the body's measured state, which falls: issue 21).

    Raises:
        PresetError: if the preset cannot be loaded.
    """
    from ..body.preset import load_preset

    settings, defaults = load_preset(robot).controller_settings(), ControllerSettings()
    return {f.name: getattr(settings, f.name) for f in dataclasses.fields(ControllerSettings)
            if getattr(settings, f.name) != getattr(defaults, f.name)}


def stance(preset, centre: np.ndarray, t: float) -> FootstepPlan:
    """Both feet ``preset.foot_spacing`` apart about ``centre`` (2,) m, yaw 0, both down at ``t``."""
    half = preset.foot_spacing / 2.0
    return FootstepPlan((Footstep("right", float(centre[0]), float(centre[1]) - half, 0.0, t),
                         Footstep("left", float(centre[0]), float(centre[1]) + half, 0.0, t)))


@dataclass(frozen=True)
class _Answer:
    """What :meth:`TopicMpc.solve` gives the loop (the field of a Solution the loop reads)."""

    jerk: np.ndarray


class TopicMpc:
    """Stands in for :attr:`BodyLoop.controller <lipm_mpc_ros.body.walk.BodyLoop>`: the MPC's answer as it came
    over the topics (the tick's ``jerk_command`` and the reference CoM of its ``walking_trajectory``: the mpc node
    plans from its own reference pulled towards this node's ``com_state``, ``reference_blend``), or the body's own
    balance without a fresh one.

    Without a fresh command the reference pendulum balances on the fake robot's law (:func:`balance_jerk`), pulled
    towards the measured CoM and velocity at the preset's ``reference_blend`` as the mpc node's would be (the core's
    :func:`~lipm_mpc_ros.controller.pull_towards`).

    Args:
        plan: The initial stance (landings are judged against it while no plan is walked).
        model: The pendulum.
        settings: The node's parameters.
        reference: The reference pendulum's state (3, 2) now (the body standing: the loop's).
        blend: The pull rate towards the measurement while balancing alone, 1/s.
        dt: The tick, s.

    Attributes:
        walked: The latest ``adapted_footstep_plan`` (None: none, or an empty one: no plan).
        jerk: The latest commanded jerk (2,) m/s³; ``jerk_time``: the simulated time it came (None: none yet).
        com_times, com_states: The reference CoM of the latest ``walking_trajectory`` ((n,) s, (n, 3, 2)); ``com_time``:
            its stamp, the tick it was computed at (None: none yet).
        balancing: Whether the last :meth:`step` balanced on its own.
    """

    def __init__(self, plan: FootstepPlan, model: LipmModel, settings: HumanoidSimSettings, reference: np.ndarray,
                 blend: float, dt: float) -> None:
        self.walked: FootstepPlan | None = None
        self._standing = plan
        self.model, self.settings = model, settings
        self.blend, self.dt = float(blend), float(dt)
        self.jerk = np.zeros(2)
        self.jerk_time: float | None = None
        self.com_times, self.com_states = np.zeros(0), np.zeros((0, 3, 2))
        self.com_time: float | None = None
        self.balancing = False
        self.support = None  # the loaded soles' polygon, set by the node before each tick
        self._hold: np.ndarray | None = None
        self._reference = np.array(reference, dtype=float)  # the reference at the tick (the loop's)
        self._time: float | None = None  # the latest tick, its reference (or balanced state) and jerk
        self._planned, self._planned_jerk = self._reference.copy(), np.zeros(2)
        #: The body's own reference minus the trajectory's when the latter took over, easing out (None: not
        #: following a trajectory), (3, 2).
        self.takeover: np.ndarray | None = None

    @property
    def adapted_plan(self) -> FootstepPlan:
        """The plan the loop judges landings against: the walked one while commanded; else the initial stance
        alone (no footstep lands while the body balances on its own: the plan is not being walked)."""
        return self.walked if self.walked is not None and not self.balancing else self._standing

    def command(self, t: float, jerk: np.ndarray) -> None:
        self.jerk, self.jerk_time = np.asarray(jerk, dtype=float), t

    def take_com(self, t: float, times: np.ndarray, states: np.ndarray) -> None:
        """The reference CoM ``states`` (n, 3, 2) at ``times`` (n,) s of a ``walking_trajectory`` stamped ``t``
        (s): only the one of the tick itself is followed (one that comes late, after a step taken without it, is
        not)."""
        self.com_times, self.com_states, self.com_time = np.asarray(times, dtype=float), states, t

    def fresh(self, t: float) -> bool:
        timeout = self.settings.command_timeout
        return self.jerk_time is not None and (timeout <= 0.0 or t - self.jerk_time < timeout - 1e-9)

    def step(self, t: float, com: np.ndarray, velocity: np.ndarray, zmp: np.ndarray | None = None,
             measured_at: float | None = None) -> _Answer:
        """The jerk for the tick at ``t`` (s) from the body's measured CoM (2,) and velocity (2,), as
        :meth:`WalkingController.step <lipm_mpc_ros.controller.WalkingController.step>`: the command if fresh (the
        mpc node had the measurement), else the own balance of the reference pulled towards the measurement."""
        reference = self._reference
        if self.fresh(t):
            self.balancing, self._hold = False, None
            jerk, planned = self.jerk, reference
        else:
            elapsed = self.dt if self._time is None else t - self._time
            planned = pull_towards(reference, np.array([com, velocity]), reference_pull(self.blend, elapsed))
            if not self.balancing or self._hold is None:
                self._hold = planned[0].copy()
            self.balancing = True
            s = self.settings
            jerk = balance_jerk(planned, self.model, self.support, self._hold, s.balance_dcm_gain,
                                s.balance_zmp_gain, s.balance_margin)
        self._time, self._planned, self._planned_jerk = t, planned, np.asarray(jerk, dtype=float)
        return _Answer(jerk)

    def reference_at(self, t: float) -> np.ndarray:
        """The reference pendulum (3, 2) at ``t`` (the next tick): the CoM sample at ``t`` of the tick's
        ``walking_trajectory`` (stamped with the tick) while commanded, else the tick's state advanced by its jerk
        (the own balance's, or a command that came without its trajectory).

        Taking over: when the trajectory's reference replaces the body's own (the first command, a restarted mpc
        node, a trajectory back after a tick without), the difference between them is eased out at
        ``reference_blend`` (:attr:`takeover`), as the offline loop starts the MPC's reference where the IK's CoM
        is (:meth:`~lipm_mpc_ros.controller.WalkingController.take_over`): the mpc node starts its reference at
        the measured CoM, about 1 mm from the IK's on G1, and a jump of that much of the IK's target in one tick
        kicks the CoP to the toe.
        """
        elapsed = 0.0 if self._time is None else t - self._time
        own = integrate(self._planned, self._planned_jerk, elapsed)
        k = int(np.searchsorted(self.com_times, t - 1e-6))
        if (not self.balancing and self.com_time is not None and self._time is not None
                and abs(self.com_time - self._time) <= 1e-6 and k < len(self.com_times)
                and abs(self.com_times[k] - t) <= 1e-6):
            sample = self.com_states[k]
            if self.takeover is None:
                self.takeover = own - sample
            else:
                self.takeover = self.takeover * (1.0 - reference_pull(self.blend, elapsed))
            self._reference = sample + self.takeover
        else:
            self.takeover = None
            self._reference = own
        return self._reference


class TopicFeet:
    """Stands in for :attr:`BodyLoop.feet <lipm_mpc_ros.body.walk.BodyLoop>`: the feet of the latest
    ``walking_trajectory``, sampled as :class:`~lipm_mpc_ros.swing_foot.FeetTrajectory` is.

    Between samples the poses are interpolated linearly; past the last one the last pose holds (at rest).
    A foot *swings* at ``t`` when its reference moves from ``t`` to the next tick (lift-off included,
    touchdown not, as the offline feet say). Once the trajectory is older than ``command_timeout``, a foot whose
    reference is on the ground and at rest stays there (:meth:`hold`).
    """

    def __init__(self, poses: np.ndarray, dt: float) -> None:
        self.dt = dt
        self.command: FeetCommand | None = None
        self.command_time: float | None = None
        self._current = np.asarray(poses, dtype=float).copy()  # (2, 4): the targets of this tick
        self._held: list[np.ndarray | None] = [None, None]
        self._holding = False

    def take(self, t: float, command: FeetCommand) -> None:
        """Follow ``command`` from ``t`` (simulated s) on."""
        self.command, self.command_time = command, t
        self._held, self._holding = [None, None], False

    def hold(self) -> None:
        """No fresh trajectory: what is on the ground stays there from now on."""
        self._holding = True

    def update(self, t: float, plan) -> tuple:
        return ()

    def _values(self, t: float) -> np.ndarray:
        """(2, 3, 4): each foot's pose, velocity and acceleration at ``t``."""
        out = np.zeros((2, 3, 4))
        c = self.command
        if c is None:
            out[:, 0] = self._current
            return out
        times = c.times
        k = int(np.searchsorted(times, t - 1e-6))
        if k < len(times) and abs(times[k] - t) <= 1e-6:
            out[:, 0], out[:, 1], out[:, 2] = c.poses[:, k], c.velocities[:, k], c.accelerations[:, k]
        elif k >= len(times):
            out[:, 0] = c.poses[:, -1]
        elif k == 0:
            out[:, 0] = c.poses[:, 0]
        else:
            w = (t - times[k - 1]) / (times[k] - times[k - 1])
            out[:, 0] = (1.0 - w) * c.poses[:, k - 1] + w * c.poses[:, k]
            out[:, 1] = (1.0 - w) * c.velocities[:, k - 1] + w * c.velocities[:, k]
        for side in range(2):
            held = self._held[side]
            if held is not None:
                out[side] = 0.0
                out[side, 0] = held
        return out

    def _prepare(self, t_next: float) -> None:
        """The next tick's targets (``t_next``), holding down, once stale, what reaches the ground at rest."""
        if self._holding:
            following = self._values(t_next)[:, 0]
            for side in range(2):
                if (self._held[side] is None and following[side, 2] <= 1e-9
                        and np.allclose(following[side], self._current[side], atol=1e-9)):
                    self._held[side] = following[side].copy()
        self._next = self._values(t_next)[:, 0].copy()

    def sample_values(self, times: np.ndarray) -> np.ndarray:
        """(2, n, 3, 4) as :meth:`~lipm_mpc_ros.swing_foot.FeetTrajectory.sample_values` (its last time: the next
        tick, whose targets it makes them)."""
        times = np.asarray(times, dtype=float).reshape(-1)
        self._prepare(float(times[-1]))
        return np.stack([self._values(float(t)) for t in times], axis=1)

    def sample(self, times: np.ndarray) -> FeetSamples:
        """Both feet at ``times`` (n,) s as :meth:`~lipm_mpc_ros.swing_foot.FeetTrajectory.sample`; the first time
        is the tick's (its targets: the current ones), ``times[0] + dt`` the next tick's."""
        times = np.asarray(times, dtype=float).reshape(-1)
        t = float(times[0])
        self._prepare(t + self.dt)
        values = np.stack([self._values(float(u)) for u in times], axis=1)
        swinging = np.zeros((2, len(times)), dtype=bool)
        for k, u in enumerate(times):
            before = self._current if k == 0 else self._values(float(u))[:, 0]
            after = self._values(float(u) + self.dt)[:, 0]
            swinging[:, k] = np.any(np.abs(after - before) > 1e-9, axis=1)
        feet = [FootSamples(position=v[:, 0, :3], yaw=v[:, 0, YAW], velocity=v[:, 1, :3], yaw_rate=v[:, 1, YAW],
                            acceleration=v[:, 2, :3], yaw_acceleration=v[:, 2, YAW], swinging=swinging[side])
                for side, v in enumerate(values)]
        return FeetSamples(times, feet[0], feet[1], values)

    def advance(self) -> None:
        """After the tick: the next tick's targets become the current ones."""
        self._current = self._next


class HumanoidSimNode(GuardedNode):
    """ROS adapter of the humanoid body (see the module docstring)."""

    NAME = "humanoid_sim"
    STATUS_NAME = "balance"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NAME, **kwargs)
        from ..body.model import Body  # MuJoCo: only this node imports it
        from ..body.preset import load_preset
        from ..body.walk import BodyLoop

        self.frames = SettingsParameters(self, FrameSettings())
        self.parameters = SettingsParameters(self, HumanoidSimSettings(), on_change=self._apply_settings,
                                             check=self._check_settings)
        s = self.parameters.value
        self.preset = load_preset(s.robot)
        settings = self.preset.controller_settings(values={"control_period": s.lockstep_period})
        self.lockstep = Lockstep(s.lockstep_start)
        t0 = self.lockstep.time
        plan = stance(self.preset, np.array([s.initial_com_x, s.initial_com_y]), t0)
        self._recorder = None
        body = Body(self.preset, visual=bool(s.video))
        self.loop = BodyLoop(plan, self.preset, settings, body=body)
        loop = self.loop
        loop.t = t0
        self.dt = loop.dt
        self.mpc = TopicMpc(plan, loop.controller.model, s, loop.reference, settings.reference_blend, self.dt)
        loop.controller = self.mpc  # the MPC's answer comes over the topics
        soles = np.array([[*loop.body.sole_pose(k)[0][:2], 0.0, 0.0] for k in range(2)])
        self.feet = TopicFeet(soles, self.dt)
        loop.feet = self.feet
        if s.video:
            from ..body.video import VideoRecorder

            self._recorder = VideoRecorder(s.video, body, self.dt)
        self._rng, self._seed = np.random.default_rng(s.seed), s.seed
        self.history = DelayLine()
        self.steps = 0
        self.min_margin = math.inf
        self.max_tilt = 0.0
        self._fell_logged = False
        self._timeouts_reported = 0
        self._state_msg, self._zmp_msg, self._true_zmp_msg = Odometry(), PointStamped(), PointStamped()
        self._com_msg, self._clock_msg = Odometry(), ClockMsg()
        self._joints_msg = JointState(name=list(loop.body.joints))
        self._feet_msg, self._support_msg = PoseArray(), PolygonStamped()
        self._feet_msg.poses = [Pose(), Pose()]
        self._wrench_msgs = (WrenchStamped(), WrenchStamped())
        self._state_pub = self.create_publisher(Odometry, "com_state", RELIABLE_QOS)
        self._zmp_pub = self.create_publisher(PointStamped, "zmp_measured", RELIABLE_QOS)
        self._com_pub = self.create_publisher(Odometry, "whole_body_com", RELIABLE_QOS)
        self._true_zmp_pub = self.create_publisher(PointStamped, "true_zmp", RELIABLE_QOS)
        self._joints_pub = self.create_publisher(JointState, "joint_states", RELIABLE_QOS)
        self._feet_pub = self.create_publisher(PoseArray, "true_feet", RELIABLE_QOS)
        self._support_pub = self.create_publisher(PolygonStamped, "true_support_polygon", RELIABLE_QOS)
        self._wrench_pubs = tuple(self.create_publisher(WrenchStamped, f"{side}_foot_wrench", RELIABLE_QOS)
                                  for side in ("left", "right"))
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", RELIABLE_QOS)
        self._reader = WalkingTrajectoryReader()
        self._com_reader = WalkingTrajectoryReader()  # the same reader, of the CoM joint (and a foot)
        self.guarded_subscription(Vector3Stamped, "jerk_command", self.on_jerk, COMMAND_QOS)
        self.guarded_subscription(MultiDOFJointTrajectory, "walking_trajectory", self.on_trajectory, RELIABLE_QOS,
                                  raw=True)
        self.guarded_subscription(PathMsg, "adapted_footstep_plan", self.on_adapted_plan, PLAN_QOS)
        self.guarded_subscription(Vector3Stamped, "push", self.on_push, RELIABLE_QOS)
        self.guarded_timer(LOCKSTEP_POLL, self.on_lockstep_poll, "lockstep",
                           clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"{self.preset.name}: {loop.body.mass:.1f} kg, {len(loop.body.joints)} joints, standing at"
            f" ({s.initial_com_x:.3f}, {s.initial_com_y:.3f}) m; lockstep from {t0:.3f} s; mpc node parameters:"
            f" {mpc_parameters(s.robot)}")
        self.lockstep.answered = not self._publish(t0)
        self.diagnostics = DiagnosticsReporter(self, self.STATUS_NAME, self.report)

    # ---------------------------------------------------------- settings
    def _check_settings(self, s: HumanoidSimSettings) -> None:
        current = self.parameters.value
        for name in ("robot", "video", "lockstep_start", "lockstep_period"):  # the body's tick is built on them
            if getattr(s, name) != getattr(current, name):
                raise SettingsError(name, "chosen at start; it cannot change while the node runs")

    def _apply_settings(self, s: HumanoidSimSettings) -> None:
        self.mpc.settings = s
        if s.seed != self._seed:
            self._rng, self._seed = np.random.default_rng(s.seed), s.seed
        self._run_lockstep()  # a pause lifted

    # ------------------------------------------------------------ inputs
    def on_jerk(self, msg: Vector3Stamped) -> None:
        """The jerk of the current step (its stamp: the awaited state's), or of a degraded step."""
        check_frame(msg.header, self.frames.value.world_frame, "jerk_command")
        jerk = vector_to_array(msg, "jerk")
        step = self.lockstep
        if step.answered:
            return  # a second command for a step that has its own: the first one stands
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        self.mpc.command(step.time, jerk)
        if stamp == step.awaited or step.degraded:
            step.answered, step.degraded = True, step.degraded and stamp != step.awaited
            self._run_lockstep()

    def on_trajectory(self, data: bytes) -> None:
        """The feet of a serialized ``walking_trajectory`` (checked: finite, increasing, both feet)."""
        f = self.frames.value
        command = self._reader.read(data, f.left_foot_id, f.right_foot_id)
        if command.frame not in ("", f.world_frame):
            raise ValueError(f"walking_trajectory: frame_id {command.frame!r} is not the world frame"
                             f" {f.world_frame!r}")
        PhysicalFeet.check_command(command.times, command.poses, command.velocities, command.accelerations)
        com = self._com_reader.read(data, COM_JOINT, f.left_foot_id)
        states = np.stack([com.poses[0, :, :2], com.velocities[0, :, :2], com.accelerations[0, :, :2]], axis=1)
        if not np.all(np.isfinite(states)):
            raise ValueError("walking_trajectory: the CoM is not finite")
        step = self.lockstep
        self.feet.take(step.time, command)
        self.mpc.take_com(com.stamp, com.times, states)
        step.feet_stamp_ns, step.feet_expected = command.stamp_ns, True
        if step.answered:
            self._run_lockstep()

    def on_adapted_plan(self, msg: PathMsg) -> None:
        f = self.frames.value
        plan = path_to_plan(msg, f.world_frame, f.left_foot_id, f.right_foot_id, 100000)
        self.mpc.walked = plan if plan is not None and len(plan) >= 2 else None

    def on_push(self, msg: Vector3Stamped) -> None:
        """Add the message's vector (m/s) to the whole body's velocity at its stamp (now if passed or zero)."""
        check_frame(msg.header, self.frames.value.world_frame, "push")
        change = vector_to_array(msg, "velocity change")
        now = self.lockstep.time
        stamp = msg.header.stamp
        when = max(stamp_to_seconds(stamp), now) if stamp.sec or stamp.nanosec else now
        loop = self.loop
        loop.pushes = sorted([*loop.pushes[loop._next_push:], Push(when, float(change[0]), float(change[1]))],
                             key=lambda p: p.t)
        loop._next_push = 0
        self.get_logger().info(f"pushed: whole-body velocity changed by {change.tolist()} m/s at {when:.3f} s")

    # ------------------------------------------------------------ lockstep
    def _paused(self) -> bool:
        pause_at = self.parameters.value.lockstep_pause_at
        return pause_at > 0.0 and self.lockstep.time >= pause_at - 1e-9

    def _run_lockstep(self, timed_out: bool = False) -> None:
        """Step while the current step's command (and trajectory, when due) is there and not paused."""
        step = self.lockstep
        while step.answered and (timed_out or not step.feet_missing()) and not self._paused():
            timed_out = False
            self._tick()
            step.time_ns += round(self.parameters.value.lockstep_period * 1e9)
            step.answered = not self._publish(step.time)
            step.waiting_since = step.sent = time.monotonic()

    def on_lockstep_poll(self) -> None:
        """Wall clock: step on after ``lockstep_timeout`` without the command; send the clock (and state) again."""
        step, wall = self.lockstep, time.monotonic()
        late = not self._paused() and wall - step.waiting_since > self.parameters.value.lockstep_timeout
        if step.answered and step.feet_missing() and late:
            step.timeouts += 1
            step.feet_expected = False
        if step.answered:
            self._run_lockstep()
        elif late:
            step.timeouts += 1
            step.answered = step.degraded = True
            self._run_lockstep(timed_out=True)
        if wall - step.sent >= LOCKSTEP_RESEND:
            step.sent = wall
            self._clock_pub.publish(self._clock_msg)
            if not step.answered and step.awaited is not None:
                self._state_pub.publish(self._state_msg)
                self._zmp_pub.publish(self._zmp_msg)

    # ------------------------------------------------------------ the body
    def _tick(self) -> None:
        """One control tick of the body (:meth:`BodyLoop.tick`) with the answers received."""
        loop, s = self.loop, self.parameters.value
        t = loop.t
        self.mpc.support = loop.measure().support
        if s.command_timeout > 0.0 and (self.feet.command_time is None
                                        or t - self.feet.command_time >= s.command_timeout - 1e-9):
            self.feet.hold()
        last = loop.tick()
        self.feet.advance()
        if self.mpc.balancing:  # the plan is not walked meanwhile: none of its footsteps due by now lands later
            loop._landed_until = max(loop._landed_until, t)
        if self._recorder is not None:
            self._recorder(loop)
        self.steps += 1
        if math.isfinite(last["margin"]):
            self.min_margin = min(self.min_margin, last["margin"])
        self.max_tilt = max(self.max_tilt, last["stance_tilt"])
        if loop.fell_at is not None and not self._fell_logged:
            self._fell_logged = True
            self.get_logger().error(f"fell at {loop.fell_at:.3f} s: base {loop.body.base_height():.3f} m high,"
                                    f" tilted {math.degrees(loop.body.base_tilt()):.1f} deg")

    # ------------------------------------------------------------ outputs
    def _publish(self, now: float) -> bool:
        """The clock, the body's truth at ``now`` and the measurement taken ``latency`` earlier; whether a
        ``com_state`` was published (its stamp is then the one awaited)."""
        s, frame, loop = self.parameters.value, self.frames.value.world_frame, self.loop
        stamp_now = seconds_to_stamp(now)
        self._clock_msg.clock = stamp_now
        self._clock_pub.publish(self._clock_msg)
        clock = self.get_clock()
        if isinstance(clock, ROSClock) and clock.ros_time_is_active:
            clock.set_ros_time_override(Time(nanoseconds=self.lockstep.time_ns, clock_type=clock.clock_type))
        body = loop.body
        self._apply_pushes(now)
        measured = loop.measure()  # (and the CoP of the contact forces: loop.last_cop, the last one in the air)
        com, velocity = body.com(), body.com_velocity()
        self.history.record(now, np.array([com, [*velocity[:2], 0.0], [*loop.last_cop, 0.0]]))
        self._com_pub.publish(odometry_msg(com[:2], velocity[:2], float(com[2]), frame, "com", stamp_now,
                                           out=self._com_msg))
        self._true_zmp_pub.publish(point_msg(loop.last_cop, frame, stamp_now, out=self._true_zmp_msg))
        self._publish_body(measured, frame, stamp_now)
        sample = self.history.read(now - s.latency)
        if sample is None:
            return False
        t, (com, velocity, cop) = sample
        stamp, rng = seconds_to_stamp(t), self._rng
        self._state_pub.publish(odometry_msg(
            com[:2] + rng.normal(0.0, s.position_noise, 2), velocity[:2] + rng.normal(0.0, s.velocity_noise, 2),
            float(com[2]), frame, "com", stamp, out=self._state_msg))
        self._zmp_pub.publish(point_msg(cop[:2] + rng.normal(0.0, s.zmp_noise, 2), frame, stamp, out=self._zmp_msg))
        self.lockstep.awaited = (stamp.sec, stamp.nanosec)
        return True

    def _apply_pushes(self, t: float) -> None:
        """The pushes due at ``t`` (s), before the state of ``t`` is measured: the mpc node gets the pushed
        state of the tick, as the offline loop's MPC does (:meth:`BodyLoop.tick` applies them the same way at
        the start of its tick; it then finds none left)."""
        import mujoco

        loop = self.loop
        model, data = loop.body.model, loop.body.data
        while loop._next_push < len(loop.pushes) and loop.pushes[loop._next_push].t <= t + 1e-12:
            push = loop.pushes[loop._next_push]
            data.qvel[0:2] += [push.vx, push.vy]  # the free joint's linear velocity: every body alike
            mujoco.mj_forward(model, data)
            loop._next_push += 1

    def _publish_body(self, measured, frame: str, stamp) -> None:
        """``joint_states``, ``true_feet``, the feet's wrenches and ``true_support_polygon``."""
        body, data = self.loop.body, self.loop.body.data
        joints = self._joints_msg
        joints.header.stamp = stamp
        joints.position = data.qpos[body.qpos_index].tolist()
        joints.velocity = data.qvel[body.dof_index].tolist()
        joints.effort = data.actuator_force.tolist()
        self._joints_pub.publish(joints)
        feet = self._feet_msg
        feet.header.frame_id, feet.header.stamp = frame, stamp
        for k, pose in enumerate(feet.poses):
            position = body.sole_pose(k)[0]
            pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
            pose.orientation = quaternion_from_yaw(float(measured.soles[k, 2]))
        self._feet_pub.publish(feet)
        for k, (msg, publisher) in enumerate(zip(self._wrench_msgs, self._wrench_pubs)):
            msg.header.frame_id, msg.header.stamp = frame, stamp
            msg.wrench.force.z = float(measured.forces[k])
            publisher.publish(msg)
        support = self._support_msg
        support.header.frame_id, support.header.stamp = frame, stamp
        polygon = self.loop.real_support(measured.soles, measured.forces)  # the real soles, not the MPC's region
        support.polygon.points = [] if polygon is None else [
            Point32(x=float(x), y=float(y), z=0.0) for x, y in polygon.vertices]
        self._support_pub.publish(support)

    def feet_in_contact(self) -> str:
        from ..body.walk import LOADED_FORCE

        forces = self.loop.measure().forces
        names = [side for side, force in zip(("left", "right"), forces) if force > LOADED_FORCE]
        return ",".join(names) or "none"

    # ------------------------------------------------------- diagnostics
    def report(self, now: float | None) -> Report:
        loop, step = self.loop, self.lockstep
        if loop.fell_at is not None:
            condition = Condition(ERROR, f"fell at {loop.fell_at:.3f} s (base low or tilted)")
        else:
            condition = Condition(OK, f"standing, {len(loop.landings)} footstep(s) landed")
        no_command = None
        if self.mpc.balancing:
            since = "none yet" if self.mpc.jerk_time is None else f"{loop.t - self.mpc.jerk_time:.2f} s"
            no_command = Condition(WARN, f"no command ({since}): balancing on its own, holding its posture")
        timeouts = None
        if step.timeouts > self._timeouts_reported:
            timeouts = Condition(WARN, f"lockstep: {step.timeouts - self._timeouts_reported} step(s) without"
                                       " their command (lockstep_timeout)")
            self._timeouts_reported = step.timeouts
        last = loop.last
        values = {
            "robot": self.preset.name, "fell": loop.fell_at is not None,
            "steps_landed": len(loop.landings), "max_landing_error_m": max((x.error for x in loop.landings),
                                                                           default=0.0),
            "cop_margin_m": last.get("margin", math.nan), "min_cop_margin_m": self.min_margin,
            "max_stance_tilt_deg": math.degrees(self.max_tilt), "feet_in_contact": self.feet_in_contact(),
            "command": "own balance" if self.mpc.balancing else "jerk_command",
            "clock": "lockstep paused" if self._paused() else "lockstep",
            "sim_time_s": f"{step.time:.6f}", "lockstep_timeouts": step.timeouts, "ticks": self.steps,
        }
        fall = condition if condition.level == ERROR else None
        return [fall, no_command, timeouts, condition], values

    def destroy_node(self) -> None:
        if self._recorder is not None:
            self._recorder.close()
            self.get_logger().info(f"video: {self._recorder.path} ({self._recorder.frames} frames)")
            self._recorder = None
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``humanoid_sim_node``: run the node until SIGINT/SIGTERM."""
    return run(HumanoidSimNode, HumanoidSimNode.NAME, args)


if __name__ == "__main__":
    sys.exit(main())
