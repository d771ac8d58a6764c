"""The MPC node ``lipm_mpc``: footstep plan and CoM state in, CoM jerk out.

A thin adapter around :class:`~lipm_mpc_ros.controller.WalkingController`:
messages are converted by :mod:`messages`, parameters held by
:mod:`parameters`, health reported by :mod:`diagnostics`, the CoM state
estimated by :mod:`~lipm_mpc_ros.state_estimation`, plans checked by
:mod:`~lipm_mpc_ros.plan_checks`.

Tick. One control tick per ``control_period``, triggered by the arrival of a
``com_state`` when one comes in time, by a watchdog timer otherwise
(:class:`~lipm_mpc_ros.ros.runtime.TriggeredTick`; both on the node clock, so
``use_sim_time`` works): a state is used the moment it arrives, not up to a
period later. Each tick predicts the CoM state at the tick's time from the
newest measurement (its stamp is when it was measured) and the jerks
commanded since, solves the controller from that state and publishes
``jerk_command`` — stamped with the stamp of the ``com_state`` it was
computed from, so that a consumer can tell which state a command answers and
how old the information behind it is — then ``zmp_reference``,
``com_reference``, ``predicted_com``, ``predicted_zmp``, ``support_polygon``
(built by :mod:`messages`' shared builders) and ``walking_trajectory`` (the CoM
of the MPC's prediction and both feet of
:class:`~lipm_mpc_ros.swing_foot.FeetTrajectory`, serialized by
:class:`~lipm_mpc_ros.ros.trajectory_messages.WalkingTrajectoryEncoder`), those
six only while they have subscribers.
``adapted_footstep_plan`` (latched like ``footstep_plan``) tells the plan being
walked whenever it changes — as adapted: shifted when it came late, cut by a
cancel or a stop, footsteps moved by reactive stepping (by more than 1 mm) —
so that a robot's feet (or a planner) can follow it; empty without a plan.
For RViz (:mod:`markers`, both latched): ``footstep_markers`` draws the
plan's soles and the adapted ones (a DELETEALL, then the whole picture) when
they change — a new plan at once, a footstep moved by reactive stepping within
a ``sampling_period`` — and only then; ``horizon_markers`` draws the support
polygon and the predicted CoM and ZMP every ``sampling_period`` while it has
subscribers.

Lifecycle. The node is a managed node (``rclpy.lifecycle``): its parameters
are declared at start (and can be set in every state), but read and
validated, the controller (its QP) built and the topics created only by
``configure`` (a failed configure logs why, reports it on the diagnostics
and stays unconfigured); ``activate`` starts the commands (at once, a tick on
the newest state); ``deactivate`` stops them (states and plans are still
taken; the diagnostics say ``inactive``); ``cleanup`` and ``shutdown``
destroy the topics and the controller. ``/diagnostics`` is published in every
state. With ``autostart`` (default) the node configures and activates itself
at start — an invalid configuration then ends the process (exit code 2), as
before.

Inactive mid-walk. While inactive the node sends nothing: the robot is on
its own (a robot's low-level balance, as the fake robot's: the foot in the
air lands where its last trajectory took it, then the robot stands on its
feet and keeps its CoM over them). So ``deactivate`` cuts the walk after the
footstep in progress (:func:`~lipm_mpc_ros.state_prediction.stopping_plan`,
told on ``adapted_footstep_plan``), as does a plan admitted while inactive.
``activate`` re-checks the cut walk against where and when the robot now is,
as a plan arriving now would be checked against a standing robot
(:func:`~lipm_mpc_ros.plan_checks.admit_plan` against the CoM): if no
footstep the cut dropped would have lifted off yet and the robot's DCM is
within ``max_stance_offset`` of the plan's (it still walks it: a short
deactivation) the walk is **continued** (or **shifted**, when the robot still
stands in the initial stance and the first lift-off is late); otherwise the
walk is **stopped**: the robot stands on the feet that are down (the foot in
the air lands first), and once both are down the rest of the walk is taken up
from that stance, **shifted** so that its first lift-off is
``min_lift_off_lead`` ahead (or rejected, with ``late_plan`` = ``reject``:
then it stands, waiting for a new plan). Each outcome is reported (WARN, for
:data:`~lipm_mpc_ros.ros.diagnostics.INCIDENT_HOLD` s; ``walk stopped``
until the rest is taken up).

State estimate. Every ``com_state`` and ``zmp_measured`` goes into the
node's :class:`~lipm_mpc_ros.state_estimation.CoMEstimator` the moment it
arrives (its time is its stamp; a zero stamp: its arrival); the estimator
is the one source of the state ``[c, c', c'']`` the controller is solved
from. Its acceleration comes from a ZMP no farther than ``zmp_timeout``
from the state — taken as measured with the state when it is the state's
nearest within ``zmp_pairing_tolerance``, else brought to the state's time
through the commanded jerks — and otherwise from its observer on the
measured velocities (time constant ``acceleration_time_constant``). A
measurement that is not newer than the newest of its kind (out of order, a
duplicate) is dropped and counted (``dropped_states``, ``dropped_zmps``):
it can never raise through a tick nor reset the estimate.

Tick trigger. A state ticks the moment it arrives, except while the ZMP
stream is aligned with the states (its last ZMP paired with a state) and
live (one arrived in the last ``zmp_timeout``): then it waits for the ZMP
measured with it, which ticks on arrival. A ZMP that pairs with no state
(stamped early, or delivered after the next state) ends the alignment;
the next paired one restores it. A waiting state is used by the watchdog
tick if its ZMP does not come first (which ends the alignment too), so no
state waits longer than about a control period, and a ZMP stream that
stops costs one such wait; once ``zmp_measured`` has been silent
``zmp_timeout``, the status says so (WARN ``zmp_measured late``: the input
that is late is named).

Stale state. A ``com_state`` older than ``state_timeout`` when it arrives is
rejected (WARN). Without a state (none yet) the node commands zero jerk. Once the
state is older than ``state_timeout`` it goes on open loop on its
prediction — the plan is walked on dead reckoning — and reports ERROR
``stale state`` with the age; past ``max_open_loop`` more it stops the walk
at the footstep in progress and brings the predicted CoM to rest there
(:func:`~lipm_mpc_ros.state_prediction.stopping_plan`; why, in that
module's docstring). The walk resumes if the state returns before the first
dropped footstep would have lifted off; otherwise it stays stopped (WARN
``walk stopped``) until a new plan.

Plans. A new plan is admitted once, against where the robot stands and
against now (:meth:`~lipm_mpc_ros.controller.WalkingController.admit`, i.e.
:func:`~lipm_mpc_ros.plan_checks.admit_plan` with the plan walked as adapted
and the feet's trajectories; the mid-walk format is in that module's
docstring): standing, an initial stance farther than ``max_stance_offset``
from the robot's is rejected with the reason, and a plan whose first
lift-off is less than ``min_lift_off_lead`` ahead is shifted in time
(``late_plan`` = ``shift``) or rejected; mid-walk, the plan is spliced onto
the walk (the footsteps on the ground stay, a foot in the air keeps its
swing and lands where and when the new plan says). A rejection or a shift is
reported (WARN, ``plan_status``) for
:data:`~lipm_mpc_ros.ros.diagnostics.INCIDENT_HOLD` s of node time; then the
status tells the plan walked again. A plan is never walked unchecked: one
that comes before any state (or before the clock) is held (``plan_status``
``pending``) and admitted at the first state. A plan equal to the last one
received (as received, before any splice or shift: the message again but
its header stamp, or :func:`~lipm_mpc_ros.footsteps.same_walk`) is a resend,
a no-op (counted in ``plans_resent``): a republisher at 20 Hz costs a byte
compare. An empty plan cancels: the walk stops at the footstep in progress
(the same cut as a lost state: the swing foot lands where it was going to,
the robot stands on its last two footsteps); without a plan, the robot
stands where the CoM is. ``footstep_plan`` is reliable + transient local
(latched): a publisher whose QoS cannot match (volatile, best effort) never
delivers; rclpy's incompatible-QoS event makes the status say so (WARN,
``footstep_plan_qos``, naming the publisher and the policy) while that
publisher is in the graph.

Resets. A clock that jumps back or changes (a simulator reset, a restarted
fake robot whose clock starts again at 100 s; ``use_sim_time`` switched:
rclpy's time-jump callback on the node clock; or a measurement older than
the newest input), or a ``com_state`` farther than ``max_prediction_error``
from the node's prediction (the robot was moved or its simulation reset),
ends the walk and re-initializes the node: the estimate, the plan (and one
held or cut), the solver's warm start, the feet's trajectories, the plan last
received. The robot then stands where its CoM is, until a new plan; the
status says why (WARN, for
:data:`~lipm_mpc_ros.ros.diagnostics.INCIDENT_HOLD` s, unless a more severe
or earlier condition hides it) and counts it for good: ``reinitializations``
and ``last_reinitialization`` (the reason), so that a monitor that missed
the WARN still sees the reset.

Parameter changes are applied at the next tick without forgetting the walk:
the controller keeps the plan as adapted (the footsteps stepping moved), its
timing and the estimate
(:meth:`~lipm_mpc_ros.controller.WalkingController.update_settings`), the
feet keep the swing in progress
(:meth:`~lipm_mpc_ros.swing_foot.FeetTrajectory.reconfigure`); a new
``control_period`` restarts the tick's slots. A setting that cannot change
while a plan is walked (e.g. ``double_support_duration``) is refused by the
parameter service with the reason
(:meth:`~lipm_mpc_ros.controller.WalkingController.check_settings`).

Run: ``python -m lipm_mpc_ros.ros.mpc_node --ros-args --params-file config/lipm_mpc.yaml``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, replace

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PolygonStamped, Vector3Stamped
from nav_msgs.msg import Odometry, Path
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import ClockChange, JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSPolicyKind, ReliabilityPolicy
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from ..controller import WalkingController
from ..exceptions import LipmMpcError, PlanError
from ..footsteps import FootstepPlan, max_step_adjustment, same_walk
from ..plan_checks import TIME_TOLERANCE, admit_plan
from ..settings import ControllerSettings, describe, setting
from ..solution import Solution
from ..state_estimation import CoMEstimator
from ..state_prediction import stopping_plan
from ..swing_foot import FeetTrajectory
from ..timeline import Timeline
from .diagnostics import (
    INCIDENT_HOLD,
    Condition,
    DiagnosticsReporter,
    GuardedNode,
    Report,
    guarded,
)
from .markers import SoleMarkers, horizon_markers
from .messages import (
    ERROR,
    PLAN_QOS,
    RELIABLE_QOS,
    STREAM_QOS,
    WARN,
    FrameSettings,
    check_frame,
    clock_seconds,
    com_reference_msg,
    measurement_time,
    odometry_to_state,
    odometry_values,
    plan_to_path,
    point_to_array,
    predicted_com_msg,
    predicted_zmp_msg,
    seconds_to_stamp,
    serialized_path_to_plan,
    solution_values,
    support_polygon_msg,
    vector_msg,
    zmp_reference_msg,
)
from .parameters import SettingsParameters
from .runtime import TriggeredTick, run
from .trajectory_messages import WalkingTrajectoryEncoder
from .velocity_input import VelocityInput

_ZERO = np.zeros(2)
#: Errors of a configure that mean "bad parameters", not a bug: it fails with the reason.
_CONFIGURE_ERRORS: tuple[type[Exception], ...] = (LipmMpcError, ParameterException, ValueError)


#: Sentinel of :attr:`MpcNode._received` before any plan message (None is a cancel).
_NOTHING = object()


@dataclass(frozen=True)
class DeadReckoningSettings:
    """Parameters of the mpc node alone (not of the controller): what to do without a fresh state, or with one
    that its estimate cannot explain."""

    max_open_loop: float = setting(
        1.0, "How long the walk goes on open loop on the node's own prediction once the state is stale "
        "(older than state_timeout); past it the walk stops at the footstep in progress (0: at once)",
        "s", 0.0, 10.0)
    max_prediction_error: float = setting(
        0.1, "Largest distance between a com_state's position and the node's prediction for its time: a state "
        "farther (a simulator reset, a robot carried elsewhere) ends the plan and re-initializes the node "
        "(estimate, plan, solver warm start, feet); 0: never. A CoM moves millimetres between two states 10 ms "
        "apart, centimetres from the prediction through max_open_loop of dead reckoning",
        "m", 0.0, 100.0)
    max_tick_gap: float = setting(
        0.1, "Longest time between two of the node's own ticks: after a longer gap (its process stalled, its "
        "executor held up) the robot went without commands (its own balance took over, its feet stayed down), so "
        "the walk is handled as after a deactivation: cut after the footstep in progress at the last tick, then "
        "re-checked against the robot at the first fresh state (continued, or stopped and the rest taken up); 0: "
        "never", "s", 0.0, 10.0)
    release_after: float = setting(
        1.0, "Once the walk stopped for a lost state (max_open_loop) and its last touchdown is this far past (at "
        "once without a plan), the node stops commanding on dead reckoning: no jerk_command until a state comes "
        "back, so that the robot's own balance holds it; 0: command on dead reckoning forever", "s", 0.0, 100.0)


@dataclass(frozen=True)
class _Suspension:
    """A walk cut by a deactivate (see the module docstring, *Lifecycle*).

    Attributes:
        plan: The plan walked (as adapted) when the node was deactivated.
        stopped: It cut after the footstep in progress (what the robot's own balance walks meanwhile).
        resume_before: Lift-off of the first footstep the cut dropped, in s: past it, ``plan`` cannot go on.
        since: When the node was deactivated, in s.
    """

    plan: FootstepPlan
    stopped: FootstepPlan
    resume_before: float
    since: float


class MpcNode(GuardedNode, LifecycleNode):
    """ROS adapter of the walking controller, a managed node (see the module docstring).

    Until configured (and after ``cleanup``) :attr:`controller` and
    :attr:`estimator` are None and the node has no topic but ``/diagnostics``.
    """

    NAME = "lipm_mpc"
    STATUS_NAME = "controller"  # the status: "<full name>: controller", e.g. "/r1/lipm_mpc: controller"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NAME, **kwargs)
        autostart = self.declare_parameter("autostart", True, ParameterDescriptor(
            description="Configure and activate at start (false: wait for the lifecycle transitions, "
                        "e.g. ros2 lifecycle set lipm_mpc configure)", read_only=True)).value
        self.frames = SettingsParameters(self, FrameSettings(), read=False)
        self.parameters = SettingsParameters(self, ControllerSettings(), on_change=self._queue_settings,
                                             check=self._check_settings, read=False)
        self.dead_reckoning = SettingsParameters(self, DeadReckoningSettings(), read=False)
        self.controller: WalkingController | None = None
        self.estimator: CoMEstimator | None = None
        self.feet: FeetTrajectory | None = None
        self.ticks: TriggeredTick | None = None
        self._pending: ControllerSettings | None = None
        self._lifecycle = "unconfigured"  # unconfigured | inactive | active | finalized
        self._configure_error: Exception | None = None
        self._autostarting = bool(autostart)
        self._topics: list = []  # publishers and subscriptions made by configure
        # A clock that jumps back (a simulator reset) or changes (use_sim_time switched) ends the walk.
        self._time_jumps = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1), on_clock_change=True),
            post_callback=guarded(self._on_time_jump, self.incidents, "clock jump", rejects=()))
        self.diagnostics = DiagnosticsReporter(self, self.STATUS_NAME, self.report)
        if autostart:
            self.trigger_configure()
            if self._configure_error is not None:
                raise self._configure_error  # the process ends with exit code 2 (runtime.run)
            self.trigger_activate()
        self._autostarting = False

    # --------------------------------------------------------- lifecycle
    @property
    def lifecycle_state(self) -> str:
        """``unconfigured``, ``inactive``, ``active`` or ``finalized``."""
        return self._lifecycle

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read and validate the parameters, build the controller, create the topics; FAILURE (with the reason,
        logged and on the diagnostics) leaves the node unconfigured."""
        try:
            self._configure()
        except _CONFIGURE_ERRORS as error:
            self._configure_error = error
            self._destroy_topics()
            self.controller = self.estimator = self.feet = None
            if not self._autostarting:  # at autostart, runtime.run logs it (one line) and exits
                self.get_logger().error(f"configure failed: {error}")
            return TransitionCallbackReturn.FAILURE
        self._configure_error = None
        self._lifecycle = "inactive"
        s = self.controller.settings
        self.get_logger().info(f"configured: {s.method} controller, horizon {s.horizon_steps} × "
                               f"{s.sampling_period} s, control period {s.control_period} s")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Re-check a walk the deactivation cut against the robot now (continue, shift or stand), then command at
        once (a tick on the newest state) and from every tick on."""
        self._lifecycle = "active"
        now = clock_seconds(self.get_clock())
        self.get_logger().info("active: commanding from now")
        if self.controller is not None:
            self._last_tick, self._stall = -math.inf, None  # an inactive time is no stall
        if now is not None and self.controller is not None:
            try:
                self._reactivate(now)
            except Exception as error:  # never fail the transition: the robot stands on the cut walk then
                self.incidents.fail("activate", error)
            if self.estimator.has_state:
                guarded(self.tick, self.incidents, "control tick", rejects=())(now)  # the robot waits for it
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """No more commands; a walk in progress is cut after the footstep in progress (what the robot's own balance
        does meanwhile); the estimate goes on from the measurements, assuming no jerk from now."""
        self._lifecycle = "inactive"
        now = clock_seconds(self.get_clock())
        if now is not None and self.estimator is not None and self.estimator.has_state:
            self.estimator.command(now, _ZERO)  # the robot is no longer driven by this node's jerks
        if now is not None and self.controller is not None:
            self._suspend(now)
        self.get_logger().info("inactive: no more jerk_command")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Destroy the topics and the controller (back to unconfigured)."""
        self._unconfigure()
        self._lifecycle = "unconfigured"
        self.get_logger().info("cleaned up: unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._unconfigure()
        self._lifecycle = "finalized"
        self.get_logger().info("shut down")
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._unconfigure()
        self._lifecycle = "unconfigured"
        return TransitionCallbackReturn.SUCCESS

    def _configure(self) -> None:
        """Parameters read and validated, controller built, topics created.

        Raises:
            SettingsError, ParameterException, ValueError: the parameters are invalid (nothing is kept).
        """
        frames, settings = self.frames.read(), self.parameters.read()
        self.dead_reckoning.read()
        controller = WalkingController(settings)
        self.controller, self.estimator = controller, CoMEstimator(settings)
        self.feet = FeetTrajectory.from_settings(settings)
        self._trajectory_encoder = WalkingTrajectoryEncoder(frames.world_frame,
                                                            (frames.left_foot_id, frames.right_foot_id))
        self._pending = None
        self._stamp: Time | None = None  # of the newest com_state: the stamp of the commands computed from it
        self._zmp_arrival = -math.inf  # node clock, s
        self._zmp_aligned = False  # the last ZMP paired with a state: states wait for theirs
        self._waiting = False  # the newest state waits for its ZMP to tick
        self._control = "none"  # closed loop | open loop | stopping | released | stalled | none (no state: zero jerk)
        self._last_tick = -math.inf  # node time of the last tick (a longer gap than max_tick_gap: a stall)
        self._tick_stalls = 0
        self._stall: tuple[float, float] | None = None  # (last tick before it, end) of a stall not yet re-checked
        self._state_age = math.nan
        self._solution: Solution | None = None  # of the last tick; None when it did not solve
        self._plan_event: tuple[float, Condition, str] | None = None  # (node time, condition, plan_status)
        self._cancelled: str | None = None  # how the walk was cancelled, until a new plan
        self._first_plan: FootstepPlan | None = None  # came before any state: admitted at the first one
        self._received: object = _NOTHING  # the last plan received, as received (None: a cancel)
        self._received_data: bytes | None = None  # its message, serialized
        self._plans_accepted = self._plans_resent = 0
        self._reinitializations, self._last_reinitialization = 0, ""  # count and why, since start
        self._suspension: _Suspension | None = None  # the walk a deactivate cut
        self._take_up: tuple[FootstepPlan, float] | None = None  # (rest of that walk, when both feet are down)
        self._plan_qos: tuple[int, str] | None = None  # (count, policy) of the last incompatible plan publisher
        self._rejection: tuple[Condition, str] | None = None  # why the last plan received was rejected
        self._held_plan: tuple[FootstepPlan, float] | None = None  # (the plan a stop cut, resume before)
        self._stopped: str | None = None  # why the walk was stopped, until a new plan
        self._adapted: FootstepPlan | None = None  # as last published on adapted_footstep_plan
        self._adapted_published = False
        self._markers_at = -math.inf  # node time of the last horizon_markers
        self._markers_replace = False  # a new plan: footstep_markers redrawn at the next tick
        self._soles = SoleMarkers(frames.world_frame)  # footstep_markers, and what it last drew
        self._jerk_msg, self._zmp_msg, self._com_msg = Vector3Stamped(), PointStamped(), Odometry()
        self._predicted_com_msg, self._predicted_zmp_msg = Path(), Path()
        self._polygon_msg = PolygonStamped()
        publisher = self._publisher
        self._jerk_pub = publisher(Vector3Stamped, "jerk_command", RELIABLE_QOS)
        self._zmp_pub = publisher(PointStamped, "zmp_reference", RELIABLE_QOS)
        self._com_pub = publisher(Odometry, "com_reference", RELIABLE_QOS)
        self._predicted_com_pub = publisher(Path, "predicted_com", RELIABLE_QOS)
        self._predicted_zmp_pub = publisher(Path, "predicted_zmp", RELIABLE_QOS)
        self._polygon_pub = publisher(PolygonStamped, "support_polygon", RELIABLE_QOS)
        self._trajectory_pub = publisher(MultiDOFJointTrajectory, "walking_trajectory", RELIABLE_QOS)
        self._adapted_pub = publisher(Path, "adapted_footstep_plan", PLAN_QOS)
        self._markers_pub = publisher(MarkerArray, "footstep_markers", PLAN_QOS)
        self._horizon_markers_pub = publisher(MarkerArray, "horizon_markers", PLAN_QOS)
        self._plan_sub = self.create_subscription(
            Path, "footstep_plan", guarded(self.on_plan, self.incidents, "footstep_plan"), PLAN_QOS, raw=True,
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible_plan_qos))
        self._topics += [
            self._plan_sub,
            self.guarded_subscription(Odometry, "com_state", self.on_com_state, STREAM_QOS, raw=True),
            self.guarded_subscription(PointStamped, "zmp_measured", self.on_zmp, STREAM_QOS),
        ]
        self.velocity = VelocityInput(self, settings, lambda: clock_seconds(self.get_clock()),
                                      lambda callback, topic: guarded(callback, self.incidents, topic))
        self._topics.append(self.velocity.subscription)
        self.ticks = TriggeredTick(self, settings.control_period, self.tick, lambda: clock_seconds(self.get_clock()))
        self._publish_adapted()

    def _publisher(self, msg_type: type, topic: str, qos):
        publisher = self.create_publisher(msg_type, topic, qos)
        self._topics.append(publisher)
        return publisher

    def _destroy_topics(self) -> None:
        for entity in reversed(self._topics):
            if entity in self.publishers:
                self.destroy_publisher(entity)
            else:
                self.destroy_subscription(entity)
        self._topics = []
        if self.ticks is not None:
            self.ticks.destroy(self)
            self.ticks = None

    def _unconfigure(self) -> None:
        self._destroy_topics()
        self.controller = self.estimator = self.feet = None
        self._pending = None

    # ------------------------------------------------------------ inputs
    def on_com_state(self, msg: Odometry | bytes) -> None:
        """Take a CoM state (ValueError if malformed or stale on arrival) and tick, or wait for its ZMP.

        The subscription is raw: the message's bytes are read by
        :func:`~lipm_mpc_ros.ros.messages.odometry_values` (a message object
        is taken too), so that the state's way to its command skips rclpy's
        deserialization (45 µs of an Odometry's 36-double covariances).
        Its time is its stamp (a zero stamp: its arrival; a stamp ahead of
        the node clock by up to ``state_timeout``: its arrival too). A state
        not newer than the newest one is dropped (counted). A state farther
        than ``max_prediction_error`` from the prediction re-initializes the
        node first (see the module docstring, *Resets*). The first state
        admits a plan that came before it.
        """
        now = clock_seconds(self.get_clock())
        if now is None:
            return
        s = self.controller.settings
        values = odometry_values(msg)
        check_frame(values.frame_id, self.frames.value.world_frame, "com_state")
        position, velocity = odometry_to_state(values)
        stamp = values.stamp
        t = min(measurement_time(stamp, now, s.state_timeout), now)
        if not (stamp.sec or stamp.nanosec):  # unstamped: as old as the latency identified
            t = min(self.controller.latency.observe(now, velocity), now)
        if now - t > s.state_timeout:
            raise ValueError(f"stamp is {now - t:.3f} s old, older than state_timeout = {s.state_timeout} s")
        self._reinitialize_if_the_clock_went_back(now)
        if not self._stalled(now):  # after a stall the robot moved on its own: a state far from the prediction
            self._reinitialize_if_far(now, t, position)
        if not self.estimator.measure_state(t, position, velocity):
            return  # out of order or a duplicate: it cannot make the estimate fresher
        self._stamp = stamp if stamp.sec or stamp.nanosec else seconds_to_stamp(t)
        if self._first_plan is not None:
            self._admit_first_plan(now)
        self._waiting = self._awaits_zmp(now)
        if not self._waiting:
            self.ticks.event(now)

    def on_zmp(self, msg: PointStamped) -> None:
        """Take a measured ZMP (ValueError if malformed); the state waiting for it ticks.

        A ZMP not newer than the newest one is dropped (counted).
        """
        now = clock_seconds(self.get_clock())
        if now is None:
            return
        check_frame(msg.header, self.frames.value.world_frame, "zmp_measured")
        zmp = point_to_array(msg, "ZMP")
        t = min(measurement_time(msg.header.stamp, now, self.controller.settings.state_timeout), now)
        if not (msg.header.stamp.sec or msg.header.stamp.nanosec):  # unstamped: as old as the latency identified
            t = now - self.controller.latency.delay
        self._reinitialize_if_the_clock_went_back(now)
        if not self.estimator.measure_zmp(t, zmp):
            return
        self._zmp_arrival = now
        offset = self.estimator.zmp_offset()
        if offset is None:
            return
        if self.estimator.zmp_paired():
            self._zmp_aligned = True
        elif offset < 0.0:
            self._zmp_aligned = False  # stamped early or delivered late: states do not wait for ZMPs
        if self._waiting:
            self._waiting = False
            self.ticks.event(now)

    def _awaits_zmp(self, now: float) -> bool:
        """Whether the newest state waits for its ZMP: the stream is aligned and live, and its ZMP not here."""
        if now - self._zmp_arrival > self.controller.settings.zmp_timeout:
            self._zmp_aligned = False  # the stream stopped
        offset = self.estimator.zmp_offset()
        return self._zmp_aligned and offset is not None and offset < 0.0 and not self.estimator.zmp_paired()

    # ------------------------------------------------------------ resets
    def _on_time_jump(self, jump: TimeJump) -> None:
        """The node clock jumped back or changed (rclpy's jump callback, after the new time is set)."""
        if self.controller is None:
            return
        if jump.clock_change == ClockChange.ROS_TIME_ACTIVATED:
            why = "the clock changed (use_sim_time: ROS time activated)"
        elif jump.clock_change == ClockChange.ROS_TIME_DEACTIVATED:
            why = "the clock changed (use_sim_time: ROS time deactivated)"
        else:
            why = f"the clock jumped back {-jump.delta.nanoseconds * 1e-9:.3f} s"
        self._reinitialize(clock_seconds(self.get_clock()), why)

    def _reinitialize_if_the_clock_went_back(self, now: float) -> None:
        """A measurement or a tick at ``now`` before the newest input: the clock went back (a jump callback
        that did not come, e.g. a clock overridden without one)."""
        if self.estimator.latest > now:
            self._reinitialize(now, f"the clock went back {self.estimator.latest - now:.3f} s")

    def _reinitialize_if_far(self, now: float, t: float, position: np.ndarray) -> None:
        """A state at ``t`` farther than ``max_prediction_error`` from the prediction: the robot is elsewhere.
        Not checked on the first state after a stall: the robot's own balance moved it meanwhile, not the jerk the
        prediction holds (:meth:`_recheck_after_stall` checks the walk against that state instead)."""
        limit, estimator = self.dead_reckoning.value.max_prediction_error, self.estimator
        if limit <= 0.0 or not estimator.has_state or t <= estimator.measured_at or self._stall is not None:
            return
        error = float(np.linalg.norm(estimator.predict(t)[0] - position))
        if error > limit:
            self._reinitialize(now, f"com_state {error:.3f} m from its prediction (more than max_prediction_error"
                                    f" = {limit} m: the robot was moved or its simulation reset)")

    def _reinitialize(self, now: float | None, why: str) -> None:
        """End the walk and forget the robot: the estimate, the plan (and one held or cut), the solver's warm
        start, the feet, the plan last received (a resend is a new plan then); WARN ``why`` for a while."""
        if self.controller.plan is None and not self.estimator.has_state and self._first_plan is None:
            return  # nothing to forget (e.g. the clock set at start)
        self._walk(None)
        self.controller.forget_state()
        self.estimator.reset()
        self.feet = FeetTrajectory.from_settings(self.controller.settings)
        self._stamp, self._solution, self._control = None, None, "none"
        self._last_tick, self._stall = -math.inf, None
        self._zmp_arrival, self._zmp_aligned, self._waiting = -math.inf, False, False
        self._first_plan = self._suspension = self._take_up = None
        self._held_plan = self._stopped = self._cancelled = None
        self._received, self._received_data, self._rejection = _NOTHING, None, None
        note = f"{why}: walk ended, re-initialized (estimate, plan, solver, feet); standing where the CoM is"
        self._reinitializations, self._last_reinitialization = self._reinitializations + 1, why
        self._plan_event = (-math.inf if now is None else now, Condition(WARN, note), "none")
        self.get_logger().warning(note)

    # ------------------------------------------------------------- plans
    def on_plan(self, data: bytes) -> None:
        """Walk a new plan (a serialized Path) once admitted, or cancel for an empty one; a rejected plan keeps the
        previous one; a resend of the last plan received is a no-op; before any state the plan is held."""
        now = clock_seconds(self.get_clock())
        if self._is_resend(data):
            self._resent(now)
            return
        f = self.frames.value
        self._apply_pending_settings(now)  # check the plan under the settings it will be walked with
        s = self.controller.settings
        plan: object = _NOTHING
        try:
            plan = serialized_path_to_plan(data, f.world_frame, f.left_foot_id, f.right_foot_id, s.max_plan_steps)
            if self._received is not _NOTHING and same_walk(plan, self._received):
                self._resent(now)  # the same plan restamped: nothing to do
                return
            self._received, self._rejection = plan, None
            if plan is None:
                self._first_plan = None
                self._cancel(now)
                return
            if now is None or not self.estimator.has_state:
                self._first_plan = plan  # checked against the robot at its first state
                self._plan_event = None
                self.get_logger().info(f"plan of {len(plan)} footsteps held: admitted at the first state")
                return
            self._first_plan = None
            shift = self._admit(plan, now)
        except PlanError as error:
            if plan is _NOTHING:
                self._received = _NOTHING  # not a plan: what came before it is no longer the last one received
            self._rejection = (Condition(WARN, f"plan rejected: {error}"), f"rejected: {error}")
            self._plan_event = (-math.inf if now is None else now, *self._rejection)
            raise  # counted and logged by the guard
        self._accepted(shift)
        if self._lifecycle != "active":
            self._suspend(now)  # not walked until activated: re-checked then

    def _is_resend(self, data: bytes) -> bool:
        """Whether ``data`` is the last plan message again (but its header's stamp); otherwise it becomes the last.

        Compared as bytes, before anything is deserialized: the same message sent again costs a memory compare,
        not the 0.1-0.3 s per 1000 poses of building it (measured here). A copy serialized anew may differ in its
        CDR padding: :func:`~lipm_mpc_ros.footsteps.same_walk` on the plan catches it then.
        """
        last = self._received_data
        if last is not None and len(data) == len(last) and data[:4] == last[:4] and data[12:] == last[12:]:
            return True
        self._received_data = data
        return False

    def _resent(self, now: float | None) -> None:
        """The last plan received came again: counted, nothing else; a rejected one stays reported as long as it
        is resent (not counted again as a rejection)."""
        self._plans_resent += 1
        if self._rejection is not None and now is not None:
            self._plan_event = (now, *self._rejection)

    def _admit(self, plan: FootstepPlan, now: float, late: str = "plan came late") -> float:
        """Check ``plan`` against the robot now and walk it (spliced onto the walk, shifted if late); the shift in s.

        Raises:
            PlanError: if it is rejected (the plan walked stays).
        """
        s = self.controller.settings
        com = self.estimator.predict(now)[:2] if self.estimator.has_state else None
        admission = self.controller.admit(plan, now, com, feet=self.feet)
        self._walk(admission.plan, admission.timeline)
        if admission.shift > 0.0:
            note = f"{late}: shifted by {admission.shift:.3f} s, first lift-off {s.min_lift_off_lead} s ahead"
            self._plan_event = (now, Condition(WARN, note), "walking")
            self.get_logger().warning(note)
        return admission.shift

    def _accepted(self, shift: float, held: bool = False) -> None:
        """A plan received was admitted (walked from now): the incidents of the previous walk end (a later plan's
        rejection stays when the plan admitted is one ``held`` until the first state)."""
        self._plans_accepted += 1
        self._cancelled = None
        self._held_plan = self._stopped = self._suspension = self._take_up = None
        if shift == 0.0 and not held:
            self._plan_event = None
        plan = self.controller.plan
        self.get_logger().info(f"new plan: {len(plan)} footsteps, touchdowns {plan.steps[0].t:.3f} s"
                               f" to {plan.last_touchdown:.3f} s{' (held until the first state)' if held else ''}")

    def _admit_first_plan(self, now: float) -> None:
        """At the first state: the plan that came before it, admitted against the robot (rejected: stand)."""
        plan, self._first_plan = self._first_plan, None
        try:
            shift = self._admit(plan, now)
        except PlanError as error:
            self._rejection = (Condition(WARN, f"plan rejected: {error}"), f"rejected: {error}")
            self._plan_event = (now, *self._rejection)
            self.incidents.reject("footstep_plan", str(error))
            return
        self._accepted(shift, held=True)
        if self._lifecycle != "active":
            self._suspend(now)

    def _walk(self, plan: FootstepPlan | None, timeline: Timeline | None = None) -> None:
        """Walk ``plan`` from the next tick on (None: stand where the CoM is) and say so on
        ``adapted_footstep_plan`` (and on ``footstep_markers``, replacing the previous plan's soles).

        ``timeline``: the plan's, as its admission built it (the plan is not checked again).

        Raises:
            PlanError: if the controller rejects it (the plan walked stays).
        """
        self.controller.set_plan(plan, timeline)
        self._markers_replace = True
        self._markers_at = -math.inf
        self._publish_adapted(only_if_changed=True)

    def walked_plan(self) -> FootstepPlan | None:
        """The plan as it will now be walked: the controller's adapted plan (reactive stepping) once the solver
        has taken the current plan up, else the plan (shifted, cut, spliced) as given to the controller."""
        return self.controller.adapted_plan

    def _publish_adapted(self, only_if_changed: bool = False) -> None:
        """``adapted_footstep_plan``: the plan being walked, as adapted (shifted, cut, footsteps moved); empty
        without one. With ``only_if_changed``, only when it differs from the last one published by more than
        :data:`~lipm_mpc_ros.footsteps.ADAPTED_TOLERANCE`."""
        plan, f = self.walked_plan(), self.frames.value
        if only_if_changed and self._adapted_published and same_walk(plan, self._adapted):
            return
        self._adapted, self._adapted_published = plan, True
        msg = Path() if plan is None else plan_to_path(plan, f.world_frame, f.foot_ids)
        msg.header.frame_id = f.world_frame
        msg.header.stamp = self.get_clock().now().to_msg()
        self._adapted_pub.publish(msg)

    def _cancel(self, now: float | None) -> None:
        """An empty plan: stop at the footstep in progress (stand where the CoM is without a plan)."""
        plan = self.walked_plan()  # as adapted: the footsteps on the ground stay where they are
        self._held_plan = self._stopped = self._suspension = self._take_up = None
        self._plan_event = None
        if plan is None:
            self._walk(None)
            self._cancelled = "standing where the CoM is"
        else:
            cut = None if now is None else stopping_plan(plan, now, self.controller.settings.double_support_duration)
            if cut is not None:
                plan = cut[0]
                self._walk(plan)
            self._cancelled = f"standing after footstep {len(plan) - 1} (touchdown {plan.last_touchdown:.3f} s)"
        self.get_logger().warning(f"plan cancelled: {self._cancelled}")

    # ------------------------------------------------- inactive mid-walk
    def _suspend(self, now: float, why: str = "while inactive") -> None:
        """Deactivated (or a plan admitted while inactive) at ``now``: cut the walk after the footstep in progress,
        as the robot's own balance does without commands; :meth:`_reactivate` re-checks it."""
        plan = self.walked_plan()
        self._suspension = None
        cut = None if plan is None else stopping_plan(plan, now, self.controller.settings.double_support_duration)
        if cut is None:
            return  # standing, or the last footstep in progress: it ends standing anyway (a rest to take up stays)
        stopped, resume_before = cut
        self._walk(stopped)
        self._suspension, self._take_up = _Suspension(plan, stopped, resume_before, now), None
        self.get_logger().info(f"walk cut {why}: standing after footstep {len(stopped) - 1}"
                               f" (touchdown {stopped.last_touchdown:.3f} s)")

    def _reactivate(self, now: float, after: str | None = None) -> None:
        """Activated at ``now`` after a walk was cut: the plan is checked against the robot now as a plan arriving
        now would be (standing: :func:`~lipm_mpc_ros.plan_checks.admit_plan` against the CoM) — walked on if the
        robot still walks it (continued; or shifted if it still stands in the initial stance), else the robot
        stands on the feet that are down and the rest of the walk is taken up, shifted, once both are down.
        ``after``: what cut the walk when it was not a deactivation (e.g. ``a stall of 0.3 s``), for the status."""
        suspension, self._suspension = self._suspension, None
        if suspension is None:
            return
        inactive = now - suspension.since
        what = f"activated after {inactive:.3f} s inactive" if after is None else f"after {after}"
        reason = "no state to check it against"
        if self.estimator.has_state and now < suspension.resume_before:
            s, com = self.controller.settings, self.estimator.predict(now)[:2]
            try:
                admission = admit_plan(suspension.plan, now, s, None, com)
                self._walk(admission.plan, admission.timeline)
            except PlanError as error:
                timeline = Timeline.from_plan(suspension.plan, self.controller.geometry(), self.controller.model.omega)
                offset = float(np.linalg.norm(com[0] + com[1] / timeline.omega
                                              - timeline.dcm_reference(np.array([now]))[0]))
                reason = (f"its DCM is {offset:.3f} m from the plan's, more than max_stance_offset ="
                          f" {s.max_stance_offset} m" if offset > s.max_stance_offset else str(error))
            else:
                how = "walk continued" if admission.shift == 0.0 else f"walk shifted by {admission.shift:.3f} s"
                self._activation_event(now, f"{what}: {how}")
                return
        elif self.estimator.has_state:
            reason = f"a footstep it dropped lifted off at {suspension.resume_before:.3f} s"
        stopped = suspension.stopped
        rest = FootstepPlan(stopped.steps[-2:] + suspension.plan.steps[len(stopped):])
        self._take_up = (rest, stopped.last_touchdown)
        self._stopped = f"inactive for {inactive:.3f} s mid-walk" if after is None else after
        self._activation_event(now, f"{what}: walk stopped ({reason}); standing"
                                    f" after footstep {len(stopped) - 1} (touchdown {stopped.last_touchdown:.3f} s),"
                                    " the rest of the walk taken up once both feet are down")

    def _take_up_rest(self, t: float) -> None:
        """Both feet down after a stop at activation: the rest of the walk admitted from the stance (shifted)."""
        rest, _ = self._take_up
        self._take_up = None
        try:
            shift = self._admit(rest, t, late="rest of the walk after the cut")
        except PlanError as error:
            self._plan_event = (t, Condition(WARN, f"rest of the walk rejected: {error}"), f"rejected: {error}")
            self.get_logger().warning(f"the rest of the walk cut ({self._stopped}) cannot be taken up: {error};"
                                      " standing, waiting for a new plan")
            return
        self._stopped = None
        if shift == 0.0:
            self._activation_event(t, "rest of the cut walk taken up as planned")

    def _activation_event(self, now: float, note: str) -> None:
        self._plan_event = (now, Condition(WARN, note), "walking")
        self.get_logger().warning(note)

    def _check_settings(self, settings: ControllerSettings) -> None:
        """Reject settings under which the plan being walked does not fit (PlanError); unconfigured: none."""
        if self.controller is not None:
            self.controller.check_settings(settings)

    def _queue_settings(self, settings: ControllerSettings) -> None:
        self._pending = settings

    # -------------------------------------------------------------- tick
    def tick(self, t: float) -> None:
        """One control period at ``t`` (s): solve from the estimated state (zero jerk without one) and publish.

        Inactive (lifecycle): nothing is solved nor published (the estimate still takes the measurements).
        """
        if self._lifecycle != "active":
            return
        self._reinitialize_if_the_clock_went_back(t)
        self._stalled(t)
        self._last_tick = t
        if self._waiting:  # its ZMP did not come in time: the next states tick on arrival until one pairs again
            self._waiting = self._zmp_aligned = False
        try:
            self._apply_pending_settings(t)
            if self._take_up is not None and t >= self._take_up[1] - TIME_TOLERANCE and self.estimator.has_state:
                self._take_up_rest(t)
            self._recheck_after_stall(t)
            if self._stall is not None and self.estimator.has_state:
                # No state measured since the stall: its dead reckoning across the stall is no ground to command
                # from (on the wall clock the timer fires before the states queued meanwhile are taken).
                self._control, solution = "stalled", None
            else:
                self._walk_velocity(t)
                solution = self._solve(t)
        except Exception as error:
            self.incidents.fail("controller", error)
            self.controller.forget_state()
            self.estimator.reset()
            self._control, solution = "none", None
        self._solution = solution
        if self._control in ("released", "stalled"):
            return  # the robot's own balance holds it: no command on dead reckoning
        done, limit = clock_seconds(self.get_clock()), self.dead_reckoning.value.max_tick_gap
        if done is not None and limit > 0.0 and done - t > limit:
            return  # the process stalled within this tick: its answer is stale, the next tick sees the stall
        frame = self.frames.value.world_frame
        jerk = _ZERO if solution is None else solution.jerk
        stamp = seconds_to_stamp(t) if self._stamp is None or solution is None else self._stamp
        self._jerk_pub.publish(vector_msg(jerk, frame, stamp, out=self._jerk_msg))
        sent = clock_seconds(self.get_clock())  # the jerk applies from about now (after the solve), not from t
        self.estimator.command(t if sent is None else max(t, sent), jerk)
        self.controller.latency.command(t if sent is None else max(t, sent), jerk)  # what identifies a latency
        if self.controller.plan is not None:
            self._publish_adapted(only_if_changed=True)
        if solution is not None:
            self._publish_references(t, seconds_to_stamp(t), solution, frame)
            self._publish_markers(t, solution)

    def _walk_velocity(self, t: float) -> None:
        """The ``cmd_vel`` walk's footsteps ahead, re-placed if due (:mod:`.velocity_input`): in closed loop only,
        never while a walk is stopped, cut or taken up (its plan is the node's then)."""
        if (self._control != "closed loop" or self._stopped is not None or self._suspension is not None
                or self._take_up is not None or self._first_plan is not None):
            self.velocity.walk.filter.advance(t)
            return
        com = feet = None  # what a stance is placed from: needed only without a plan (the feet cost 20-70 µs)
        if self.controller.plan is None:
            com = self.estimator.predict(t)[0] if self.estimator.has_state else None
            feet = self.feet.poses(np.array([t]))[0] if self.feet.has_feet else None
        if self.velocity.update(t, self.controller, com, feet, self._walk):
            self._cancelled = None

    def _stalled(self, now: float) -> bool:
        """Whether the node went more than ``max_tick_gap`` without a tick before ``now`` (a stall it has not
        handled yet): the walk is then cut after the footstep in progress at the last tick (:meth:`_suspend`, what
        the robot's own balance walked meanwhile), and re-checked at the first fresh state
        (:meth:`_recheck_after_stall`)."""
        limit, last = self.dead_reckoning.value.max_tick_gap, self._last_tick
        if self._lifecycle != "active" or limit <= 0.0 or not math.isfinite(last) or now - last <= limit:
            return False
        self._last_tick = now
        self._stall = (last, now)
        self._tick_stalls += 1
        self.get_logger().warning(f"no control tick for {now - last:.3f} s (the process stalled or its executor was"
                                  " held up): the robot went without commands; walk cut after the footstep in"
                                  " progress, re-checked at the next state")
        if self.estimator.has_state and self.estimator.latest <= last:
            self.estimator.command(last, _ZERO)  # not driven by this node since: no jerk of ours to predict with
        self._suspend(last, "by the stall")
        return True

    def _recheck_after_stall(self, t: float) -> None:
        """The first state measured after a stall: the cut walk re-checked against the robot (:meth:`_reactivate`:
        continued, or stopped and the rest taken up once both feet are down)."""
        if self._stall is None or not self.estimator.has_state or self.estimator.measured_at < self._stall[1] - (
                self.controller.settings.state_timeout):
            return
        since, end = self._stall
        self._stall = None
        if self._suspension is not None:
            self._suspension = replace(self._suspension, since=since)
            self._reactivate(t, after=f"a stall of {end - since:.3f} s")

    def _apply_pending_settings(self, t: float | None) -> None:
        """The settings accepted since the last tick, applied at ``t`` without forgetting the walk: the controller
        keeps the plan as adapted, its timing and the estimate (:meth:`WalkingController.update_settings`), the
        feet keep the swing in progress (:meth:`FeetTrajectory.reconfigure`)."""
        if self._pending is None:
            return
        new, self._pending = self._pending, None
        old = self.controller.settings
        self.controller.update_settings(new)
        self.estimator.configure(new)
        self.velocity.configure(new)
        if t is None or not self.feet.has_feet:
            self.feet = FeetTrajectory.from_settings(new)  # no feet yet: nothing to keep
        else:
            self.feet.reconfigure(t, new)
        if new.control_period != old.control_period:
            self.ticks.set_period(new.control_period)
        changed = [f.name for f in describe(ControllerSettings) if getattr(new, f.name) != getattr(old, f.name)]
        self.get_logger().info(f"settings applied: {', '.join(changed)}")

    def _solve(self, t: float) -> Solution | None:
        """The controller's solution at ``t`` from the estimated state, or None without a state.

        Raises:
            FloatingPointError: if the solution is not finite.
        """
        s, estimator = self.controller.settings, self.estimator
        if not estimator.has_state:
            self._control, self._state_age = "none", math.nan
            return None
        age = self._state_age = estimator.age(t)
        if age <= s.state_timeout:
            self._control = "closed loop"
            self._resume(t)
        elif age <= s.state_timeout + self.dead_reckoning.value.max_open_loop:
            self._control = "open loop"
        else:
            self._control = "stopping"
            self._stop(t, age)
            release = self.dead_reckoning.value.release_after
            plan = self.controller.plan
            if release > 0.0 and (plan is None or t > plan.last_touchdown + release):
                self._control = "released"  # standing on dead reckoning long enough: the robot's own balance
                return None
        solution = self.controller.solve(t, estimator.predict(t))
        if not (np.all(np.isfinite(solution.jerk)) and np.all(np.isfinite(solution.states))
                and np.all(np.isfinite(solution.zmp))):
            raise FloatingPointError(f"non-finite solution ({solution.source}: {solution.message})")
        return solution

    def _stop(self, t: float, age: float) -> None:
        """Past the open-loop limit: cut the plan after the footstep in progress (once), keeping the rest back."""
        plan = self.walked_plan()  # as adapted: the footsteps on the ground stay where they are
        if self._stopped is not None or plan is None:
            return
        cut = stopping_plan(plan, t, self.controller.settings.double_support_duration)
        if cut is None:
            return  # the last footstep is in progress or done: the plan ends standing anyway
        stopped, resume_before = cut
        self._walk(stopped)
        self._held_plan = (plan, resume_before)
        self._stopped = f"no state for {age:.2f} s"
        self.get_logger().warning(f"walk stopped: no state for {age:.2f} s; standing after footstep "
                                  f"{len(stopped) - 1} (touchdown {stopped.last_touchdown:.3f} s)")

    def _resume(self, t: float) -> None:
        """The state is back: take the cut plan up again if no dropped footstep would have lifted off yet."""
        if self._held_plan is None:
            return
        plan, resume_before = self._held_plan
        self._held_plan = None
        if t < resume_before:
            try:
                self._walk(plan)
            except PlanError as error:  # settings changed meanwhile that the plan does not fit
                self.get_logger().warning(f"state back, the stopped walk cannot resume: {error}")
                return
            self._stopped = None
            self.get_logger().info("state back: walk resumed")
        else:
            self.get_logger().warning(f"state back after the walk was stopped ({self._stopped}): standing,"
                                      " waiting for a new plan")

    def _publish_references(self, t: float, stamp: Time, solution: Solution, frame: str) -> None:
        """Publish what the controller plans (references now, next-tick state, horizon, polygon, trajectory).

        Each message is built only for a topic with subscribers: a horizon
        Path costs about 0.2 ms to fill and publish, which matters at 500 Hz.
        The feet follow the plan walked at every tick all the same, so that
        their references stay C2 whoever listens.
        """
        controller, s = self.controller, self.controller.settings
        timeline = controller.timeline
        following_time = t + s.control_period
        walked = self.walked_plan()
        if walked is not None:
            self._follow_feet(t, walked)
        following: list[np.ndarray] = []

        def next_state() -> np.ndarray:  # the command is recorded already: the state it leads to (with
            if not following:  # reference_blend, the MPC's own reference: what it planned from, advanced by its jerk)
                planned = controller.reference_at(following_time) if s.reference_blend > 0.0 else None
                following.append(self.estimator.predict(following_time) if planned is None else planned)
            return following[0]

        outputs = (
            (self._zmp_pub, lambda: zmp_reference_msg(timeline, t, frame, stamp, out=self._zmp_msg)),
            (self._com_pub, lambda: com_reference_msg(next_state(), following_time, s.com_height, frame,
                                                      out=self._com_msg)),
            (self._predicted_com_pub, lambda: predicted_com_msg(solution, frame, s.com_height,
                                                                out=self._predicted_com_msg)),
            (self._predicted_zmp_pub, lambda: predicted_zmp_msg(solution, frame, out=self._predicted_zmp_msg)),
            (self._polygon_pub, lambda: support_polygon_msg(timeline, t, frame, stamp, out=self._polygon_msg)),
        )
        for publisher, build in outputs:
            if publisher.get_subscription_count():
                publisher.publish(build())
        if self.feet.has_feet and self._trajectory_pub.get_subscription_count():
            self._trajectory_pub.publish(self._walking_trajectory(t, next_state(), solution))

    def _follow_feet(self, t: float, plan: FootstepPlan) -> None:
        """Feed the plan walked to the feet's trajectories (a moved footstep replans the swing in progress)."""
        for event in self.feet.update(t, plan):
            if event.over_speed:
                self.get_logger().warning(
                    f"swing of the {event.foot} foot retargeted by {event.shift:.3f} m with {event.remaining:.3f} s"
                    f" left: {event.peak_speed:.2f} m/s, over swing_max_speed = {self.feet.swing_max_speed} m/s")

    def _walking_trajectory(self, t: float, following: np.ndarray, solution: Solution) -> bytes:
        """``walking_trajectory`` (serialized): the CoM of the next tick and of the horizon, the feet there."""
        s, f = self.controller.settings, self.frames.value
        encoder = self._trajectory_encoder
        if encoder.frame != f.world_frame or encoder.joint_names[1:] != (f.left_foot_id, f.right_foot_id):
            encoder = self._trajectory_encoder = WalkingTrajectoryEncoder(f.world_frame,
                                                                          (f.left_foot_id, f.right_foot_id))
        times = np.concatenate([[t + s.control_period], solution.times])
        com = np.concatenate([following[None], solution.states])
        return encoder.encode(t, times, com, s.com_height, self.feet)

    def _publish_markers(self, t: float, solution: Solution) -> None:
        """``footstep_markers`` (the soles, latched: each message the whole picture) when what it draws changed:
        the plan (at once), the foot size, the world frame, or the adapted plan walked (checked every
        ``sampling_period``: a footstep moved by more than ``ADAPTED_TOLERANCE``); ``horizon_markers``
        (latched) every ``sampling_period`` while someone listens. Neither rebuilds the other."""
        controller, s = self.controller, self.controller.settings
        frame = self.frames.value.world_frame
        due = t - self._markers_at >= s.sampling_period
        plan, geometry = controller.plan, controller.geometry()
        walked = None if plan is None else self.walked_plan()
        soles = self._soles
        if soles.frame != frame:
            soles = self._soles = SoleMarkers(frame)
        drawn = soles.drawn
        if (drawn is None or self._markers_replace or plan is not drawn[0] or geometry != drawn[2]
                or (due and walked is not drawn[1] and not same_walk(walked, drawn[1]))):
            self._markers_pub.publish(soles.encode(seconds_to_stamp(t), geometry, plan, walked))
            self._markers_replace = False
        if due:
            self._markers_at = t
            if self._horizon_markers_pub.get_subscription_count():
                self._horizon_markers_pub.publish(horizon_markers(
                    frame, seconds_to_stamp(t), controller.timeline.support_polygon(t), solution.states[:, 0, :],
                    solution.zmp, s.com_height))

    # ------------------------------------------------------- diagnostics
    def plan_status(self, now: float | None) -> str:
        """``none``, ``pending: ...`` (a plan held until the first state), ``walking``, ``finished``,
        ``stopped: <why>``, ``cancelled: <how>`` or, for a while after a rejected plan, ``rejected: <reason>``."""
        event = self._recent_plan_event(now)
        if event is not None and event[2].startswith("rejected"):
            return event[2]
        if self._first_plan is not None:
            return f"pending: {len(self._first_plan)} footsteps, admitted at the first state"
        if self.controller.plan is None:
            return f"cancelled: {self._cancelled}" if self._cancelled else "none"
        if self._stopped is not None:
            return f"stopped: {self._stopped}"
        if self._cancelled is not None:
            return f"cancelled: {self._cancelled}"
        return "finished" if now is not None and now >= self.controller.timeline.end_time else "walking"

    def _recent_plan_event(self, now: float | None) -> tuple[float, Condition, str] | None:
        """The latest plan rejection or shift, while it is at most :data:`INCIDENT_HOLD` s old (node time)."""
        event = self._plan_event
        if event is None or now is None or not 0.0 <= now - event[0] <= INCIDENT_HOLD:
            return None
        return event

    def zmp_condition(self, now: float | None) -> Condition | None:
        """WARN when ``zmp_measured`` came and then stopped (silent longer than ``zmp_timeout``)."""
        if now is None or not math.isfinite(self._zmp_arrival):
            return None
        silent = now - self._zmp_arrival
        if silent <= self.controller.settings.zmp_timeout:
            return None
        return Condition(WARN, f"zmp_measured late: none for {silent:.2f} s, acceleration from the observer")

    def control_condition(self) -> Condition | None:
        """ERROR without a fresh state (what the node does then, and the state's age); None while closed loop."""
        if self._control == "closed loop":
            return None
        if self._control == "none":
            return Condition(ERROR, "stale state")
        age, limit = self._state_age, self.controller.settings.state_timeout + self.dead_reckoning.value.max_open_loop
        if self._control == "open loop":
            return Condition(ERROR, f"stale state: {age:.2f} s old, open loop on the prediction"
                                    f" (walk stops past {limit:.2f} s)")
        if self._control == "released":
            return Condition(ERROR, f"stale state: {age:.2f} s old, no jerk_command: the robot's own balance holds"
                                    " it (release_after)")
        if self._control == "stalled":
            return Condition(ERROR, "no state measured since the node's stall: no jerk_command until one comes, the"
                                    " robot's own balance holds it")
        return Condition(ERROR, f"stale state: {age:.2f} s old, open loop past max_open_loop: "
                                f"{'walk stopped, ' if self._stopped else ''}standing on the prediction")

    def lifecycle_condition(self) -> Condition | None:
        """WARN unless active (ERROR after a failed configure, with its reason)."""
        state = self._lifecycle
        if state == "active":
            return None
        if state == "unconfigured" and self._configure_error is not None:
            return Condition(ERROR, f"unconfigured: configure failed: {self._configure_error}")
        if state == "inactive":
            return Condition(WARN, "inactive: no jerk_command until activated")
        return Condition(WARN, f"{state}: no controller")

    def _on_incompatible_plan_qos(self, status) -> None:
        """rclpy's event: a ``footstep_plan`` publisher's QoS cannot match the subscription's."""
        kind = status.last_policy_kind
        policy = (kind.name if isinstance(kind, QoSPolicyKind) else QoSPolicyKind(int(kind)).name).lower()
        self._plan_qos = (status.total_count, policy)
        self.get_logger().warning(f"footstep_plan: a publisher with an incompatible QoS ({policy}) never delivers:"
                                  " plans need reliable + transient_local (latched)")

    def plan_qos_condition(self) -> Condition | None:
        """WARN while a ``footstep_plan`` publisher that cannot match is in the graph (after rclpy said so)."""
        if self._plan_qos is None:
            return None
        topic = self._plan_sub.topic_name
        bad = []
        for info in self.get_publishers_info_by_topic(topic):
            qos = info.qos_profile
            policies = [name for name, wrong in (("reliability", qos.reliability == ReliabilityPolicy.BEST_EFFORT),
                                                 ("durability", qos.durability == DurabilityPolicy.VOLATILE)) if wrong]
            if policies:
                bad.append(f"{info.node_namespace.rstrip('/')}/{info.node_name} ({', '.join(policies)})")
        if not bad:
            self._plan_qos = None  # gone
            return None
        return Condition(WARN, f"{topic.lstrip('/')}: incompatible QoS of {', '.join(bad)}: its plans never arrive"
                               f" (footstep_plan is reliable + transient_local)")

    def swing_condition(self, now: float | None) -> Condition | None:
        """WARN for a while after a swing was retargeted over ``swing_max_speed`` (applied anyway)."""
        event = self.feet.last_retarget
        if event is None or not event.over_speed or now is None or not 0.0 <= now - event.t <= INCIDENT_HOLD:
            return None
        return Condition(WARN, f"swing retarget over swing_max_speed: {event.peak_speed:.2f} m/s"
                               f" ({event.foot} foot, moved {event.shift:.3f} m, {event.remaining:.3f} s left)")

    def report(self, now: float | None) -> Report:
        """Conditions and values of the ``lipm_mpc: controller`` status (every lifecycle state)."""
        if self.controller is None:
            return [self.lifecycle_condition()], {"lifecycle": self._lifecycle, **solution_values(None)}
        solution, s, plan = self._solution, self.controller.settings, self.controller.plan
        event = self._recent_plan_event(now)
        plan_qos = self.plan_qos_condition()
        conditions = [
            self.lifecycle_condition(),
            self.control_condition() if self._lifecycle == "active" else None,
            None if event is None else event[1],
            Condition(WARN, f"plan cancelled: {self._cancelled}") if self._cancelled else None,
            Condition(WARN, f"walk stopped: {self._stopped}") if self._stopped else None,
            Condition(WARN, f"fallback: {solution.message}") if solution is not None and solution.fallback else None,
            self.zmp_condition(now),
            self.swing_condition(now),
            plan_qos,
        ]
        estimator, feet = self.estimator, self.feet
        values = {
            "lifecycle": self._lifecycle,
            **solution_values(solution),
            "state_age_s": self._state_age,
            "control": self._control,
            "open_loop_s": max(0.0, self._state_age - s.state_timeout) if self._control in (
                "open loop", "stopping", "released") else 0.0,
            "tick_stalls": self._tick_stalls,
            "acceleration_source": estimator.acceleration_source,
            "zmp_age_s": math.nan if now is None or not math.isfinite(self._zmp_arrival) else now - self._zmp_arrival,
            "dropped_states": estimator.dropped_states,
            "dropped_zmps": estimator.dropped_zmps,
            "plan_status": self.plan_status(now),
            "plan_steps": 0 if plan is None else len(plan),
            "plans_accepted": self._plans_accepted,
            "plans_resent": self._plans_resent,
            "reinitializations": self._reinitializations,
            "last_reinitialization": self._last_reinitialization,
            "dcm_handovers": self.controller.handovers,
            "footstep_plan_qos": "ok" if plan_qos is None else plan_qos.message,
            "max_step_adjustment_m": max_step_adjustment(self.controller.plan, self.controller.adapted_plan),
            "swing_retargets": feet.retargets,
            "swing_over_speed": feet.over_speed,
            "max_retarget_speed_mps": feet.max_retarget_speed,
            "method": s.method,
            "horizon_steps": s.horizon_steps,
            **self.velocity.values(),
        }
        return conditions, values


def main(args: list[str] | None = None) -> int:
    """Entry point of ``mpc_node``: run the node until SIGINT/SIGTERM."""
    return run(MpcNode, MpcNode.NAME, args)


if __name__ == "__main__":
    sys.exit(main())
