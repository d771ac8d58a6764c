"""The MPC node ``lipm_mpc``: footstep plan and CoM state in, CoM jerk out.

A thin adapter around :class:`~lipm_mpc_ros.controller.WalkingController`:
messages are converted by :mod:`messages`, parameters held by
:mod:`parameters`, health reported by :mod:`diagnostics`, the CoM
predicted by :mod:`state_prediction`.

Tick. One control tick per ``control_period``, triggered by the arrival of a
``com_state`` when one comes in time, by a watchdog timer otherwise
(:class:`~lipm_mpc_ros.ros.runtime.TriggeredTick`; both on the node clock, so
``use_sim_time`` works): a state is used the moment it arrives, not up to a
period later. Each tick predicts the CoM state at the tick's time from the
newest measurement (its stamp is when it was measured) and the jerks
commanded since, steps the controller from that state and publishes
``jerk_command`` — stamped with the stamp of the ``com_state`` it was
computed from, so that a consumer can tell which state a command answers and
how old the information behind it is — then ``zmp_reference``,
``com_reference``, ``predicted_com``, ``predicted_zmp`` and
``support_polygon`` (those five only while they have subscribers).

Acceleration. While ``zmp_measured`` comes (one arrived in the last
:data:`ZMP_STREAM_MEMORY` s), a state is taken when the ZMP measured with it
(same stamp, to a quarter period) is there, and its acceleration is
``g/h (c - z)`` (after ``zmp_timeout`` without it, the state is taken
anyway): measured, as the timer-driven node had it, rather than carried
from the previous ZMP through the latest commands, which assumes the robot
applied each from when it was sent. Without ZMPs the acceleration is the
prediction's.

Stale state. A ``com_state`` older than the newest one, or older than
``state_timeout`` when it arrives, is rejected (WARN): it cannot make the
state fresher. Without a state (none yet) the node commands zero jerk. Once the
state is older than ``state_timeout`` it goes on open loop on its
prediction — the plan is walked on dead reckoning — and reports ERROR
``stale state`` with the age; past ``max_open_loop`` more it stops the walk
at the footstep in progress and brings the predicted CoM to rest there
(:func:`~lipm_mpc_ros.state_prediction.stopping_plan`; why, in that
module's docstring). The walk resumes if the state returns before the first
dropped footstep would have lifted off; otherwise it stays stopped (WARN
``walk stopped``) until a new plan.

Parameter changes are applied at the next tick (the core rebuilds what they
affect; a new ``control_period`` restarts the tick's slots).

Run: ``python -m lipm_mpc_ros.ros.mpc_node --ros-args --params-file config/lipm_mpc.yaml``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PolygonStamped, Vector3Stamped
from nav_msgs.msg import Odometry, Path

from ..controller import WalkingController
from ..exceptions import PlanError
from ..footsteps import FootstepPlan
from ..settings import ControllerSettings, describe, setting
from ..solution import Solution
from ..state_prediction import StatePredictor, stopping_plan
from .diagnostics import Condition, DiagnosticsReporter, GuardedNode, Report
from .messages import (
    ERROR,
    PLAN_QOS,
    RELIABLE_QOS,
    STREAM_QOS,
    WARN,
    FrameSettings,
    check_frame,
    clock_seconds,
    measurement_time,
    odometry_msg,
    odometry_to_state,
    path_msg,
    point_msg,
    point_to_array,
    polygon_msg,
    seconds_to_stamp,
    serialized_path_to_plan,
    vector_msg,
)
from .parameters import SettingsParameters
from .runtime import TriggeredTick, run

_ZERO = np.zeros(2)
#: How long after the last ``zmp_measured`` a state waits for the ZMP measured with it, in s.
ZMP_STREAM_MEMORY: float = 1.0


@dataclass(frozen=True)
class DeadReckoningSettings:
    """Parameters of the mpc node alone (not of the controller): what to do without a fresh state."""

    max_open_loop: float = setting(
        1.0, "How long the walk goes on open loop on the node's own prediction once the state is stale "
        "(older than state_timeout); past it the walk stops at the footstep in progress (0: at once)",
        "s", 0.0, 10.0)


@dataclass(frozen=True)
class Measurement:
    """A measured ZMP and when it was taken.

    Attributes:
        time: Measurement time, in s (node clock).
        position: ZMP (2,), in m, world frame.
    """

    time: float
    position: np.ndarray


def step_from_state(controller: WalkingController, t: float, state: np.ndarray) -> Solution:
    """One controller tick from a full CoM state (3, 2): position, velocity, acceleration × (x, y).

    A thin adapter until the controller takes the state itself: it is handed
    the ZMP of ``state``, ``c - (h/g) c''``, from which it gets ``c''`` back
    (to about 1e-15 m/s²).
    """
    return controller.step(t, state[0], state[1], controller.model.zmp(state))


class MpcNode(GuardedNode):
    """ROS adapter of the walking controller (see the module docstring)."""

    NAME = "lipm_mpc"
    STATUS_NAME = "lipm_mpc: controller"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NAME, **kwargs)
        self.frames = SettingsParameters(self, FrameSettings())
        self.parameters = SettingsParameters(self, ControllerSettings(), on_change=self._queue_settings,
                                             check=self._check_settings)
        self.dead_reckoning = SettingsParameters(self, DeadReckoningSettings())
        self.controller = WalkingController(self.parameters.value)
        self.predictor = StatePredictor()
        self._pending: ControllerSettings | None = None
        self._stamp: Time | None = None  # of the newest com_state: the stamp of the commands computed from it
        self._zmp: Measurement | None = None
        self._zmp_arrival = -math.inf  # node clock, s
        # A state waiting for its ZMP: (arrival, time, position, velocity, stamp).
        self._waiting: tuple[float, float, np.ndarray, np.ndarray, Time] | None = None
        self._control = "none"  # closed loop | open loop | stopping | none (no state: zero jerk)
        self._state_age = math.nan
        self._solution: Solution | None = None  # of the last tick; None when it did not solve
        self._plan_rejection: str | None = None
        self._cancelled = False
        self._held_plan: tuple[FootstepPlan, float] | None = None  # (the plan a stop cut, resume before)
        self._stopped: str | None = None  # why the walk was stopped, until a new plan
        self._jerk_msg, self._zmp_msg, self._com_msg = Vector3Stamped(), PointStamped(), Odometry()
        self._predicted_com_msg, self._predicted_zmp_msg = Path(), Path()
        self._polygon_msg = PolygonStamped()
        self._jerk_pub = self.create_publisher(Vector3Stamped, "jerk_command", RELIABLE_QOS)
        self._zmp_pub = self.create_publisher(PointStamped, "zmp_reference", RELIABLE_QOS)
        self._com_pub = self.create_publisher(Odometry, "com_reference", RELIABLE_QOS)
        self._predicted_com_pub = self.create_publisher(Path, "predicted_com", RELIABLE_QOS)
        self._predicted_zmp_pub = self.create_publisher(Path, "predicted_zmp", RELIABLE_QOS)
        self._polygon_pub = self.create_publisher(PolygonStamped, "support_polygon", RELIABLE_QOS)
        self.guarded_subscription(Path, "footstep_plan", self.on_plan, PLAN_QOS, raw=True)
        self.guarded_subscription(Odometry, "com_state", self.on_com_state, STREAM_QOS)
        self.guarded_subscription(PointStamped, "zmp_measured", self.on_zmp, STREAM_QOS)
        self.ticks = TriggeredTick(self, self.controller.settings.control_period, self.tick,
                                   lambda: clock_seconds(self.get_clock()))
        self.diagnostics = DiagnosticsReporter(self, self.STATUS_NAME, self.report)
        s = self.controller.settings
        self.get_logger().info(f"{s.method} controller, horizon {s.horizon_steps} × {s.sampling_period} s,"
                               f" control period {s.control_period} s")

    # ------------------------------------------------------------ inputs
    def on_com_state(self, msg: Odometry) -> None:
        """Take a CoM state (rejected with ValueError if malformed or stale) and tick.

        Its time is its stamp (a zero stamp: its arrival; a stamp ahead of
        the node clock by up to ``state_timeout``: its arrival too). While
        ``zmp_measured`` comes, the state waits for the ZMP measured with it
        (:meth:`on_zmp`) before it is taken and ticks.
        """
        now = clock_seconds(self.get_clock())
        if now is None:
            return
        s = self.controller.settings
        check_frame(msg.header, self.frames.value.world_frame, "com_state")
        position, velocity = odometry_to_state(msg)
        t = min(measurement_time(msg.header.stamp, now, s.state_timeout), now)
        if now - t > s.state_timeout:
            raise ValueError(f"stamp is {now - t:.3f} s old, older than state_timeout = {s.state_timeout} s")
        if self.predictor.measured_at is not None and t < self.predictor.measured_at:
            raise ValueError(f"stamp {t:.6f} s is older than the latest state's ({self.predictor.measured_at:.6f} s)")
        stamp = msg.header.stamp if msg.header.stamp.sec or msg.header.stamp.nanosec else seconds_to_stamp(t)
        zmp = self._zmp
        if zmp is not None and now - self._zmp_arrival <= ZMP_STREAM_MEMORY and not self._same_instant(zmp.time, t):
            self._waiting = (now, t, position, velocity, stamp)  # for its ZMP (a newer state replaces it)
            return
        acceleration = None if zmp is None or not self._same_instant(zmp.time, t) else \
            self.controller.model.acceleration_from_zmp(position, zmp.position)
        self._measure(now, t, position, velocity, stamp, acceleration)
        self.ticks.event(now)

    def on_zmp(self, msg: PointStamped) -> None:
        """Keep the newest measured ZMP (ValueError if malformed); the state measured with it is taken and ticks."""
        now = clock_seconds(self.get_clock())
        if now is None:
            return
        check_frame(msg.header, self.frames.value.world_frame, "zmp_measured")
        zmp = point_to_array(msg, "ZMP")
        t = min(measurement_time(msg.header.stamp, now, self.controller.settings.state_timeout), now)
        self._zmp, self._zmp_arrival = Measurement(t, zmp), now
        waiting = self._waiting
        if waiting is not None and self._same_instant(t, waiting[1]):
            self._waiting = None
            _, t_state, position, velocity, stamp = waiting
            self._measure(now, t_state, position, velocity, stamp, self.controller.model.acceleration_from_zmp(
                position, zmp))
            self.ticks.event(now)

    def _same_instant(self, t: float, other: float) -> bool:
        """Whether two measurement times are the same instant (to a quarter control period)."""
        return abs(t - other) <= 0.25 * self.controller.settings.control_period

    def _take_overdue(self, now: float) -> None:
        """A state that waited ``zmp_timeout`` for its ZMP in vain is taken with the predicted acceleration."""
        waiting = self._waiting
        if waiting is not None and now - waiting[0] > self.controller.settings.zmp_timeout:
            self._waiting = None
            self._measure(now, *waiting[1:], None)

    def _measure(self, now: float, t: float, position: np.ndarray, velocity: np.ndarray, stamp: Time,
                 acceleration: np.ndarray | None) -> None:
        """Take the state measured at ``t`` (acceleration: measured, else predicted)."""
        predictor = self.predictor
        if predictor.latest > now:
            predictor.reset()  # the clock went back (a restarted simulation)
        if acceleration is None:
            acceleration = predictor.predict(t)[2] if predictor.has_measurement else _ZERO
        predictor.measure(t, position, velocity, acceleration)
        self._stamp = stamp

    def on_plan(self, data: bytes) -> None:
        """Walk a new plan (a serialized Path), or stand for an empty one; a rejected plan keeps the previous one."""
        f = self.frames.value
        self._apply_pending_settings()  # check the plan under the settings it will be walked with
        try:
            plan = serialized_path_to_plan(data, f.world_frame, f.left_foot_id, f.right_foot_id,
                                           self.controller.settings.max_plan_steps)
            self.controller.set_plan(plan)
        except PlanError as error:
            self._plan_rejection = str(error)
            raise  # counted and logged by the guard
        self._plan_rejection = None
        self._cancelled = plan is None
        self._held_plan = self._stopped = None
        if plan is None:
            self.get_logger().warning("plan cancelled: standing where the CoM is")
        else:
            self.get_logger().info(f"new plan: {len(plan)} footsteps, touchdowns {plan.steps[0].t:.3f} s"
                                   f" to {plan.last_touchdown:.3f} s")

    def _check_settings(self, settings: ControllerSettings) -> None:
        """Reject settings under which the plan being walked does not fit (PlanError)."""
        self.controller.check_settings(settings)

    def _queue_settings(self, settings: ControllerSettings) -> None:
        self._pending = settings

    # -------------------------------------------------------------- tick
    def tick(self, t: float) -> None:
        """One control period at ``t`` (s): solve from the predicted state (zero jerk without one) and publish."""
        if self.predictor.latest > t:
            self.predictor.reset()  # the clock went back (a restarted simulation): nothing to predict from
        try:
            self._take_overdue(t)
            self._apply_pending_settings()
            solution = self._solve(t)
        except Exception as error:
            self.incidents.fail("controller", error)
            self.controller.forget_state()
            self.predictor.reset()
            self._control, solution = "none", None
        self._solution = solution
        frame = self.frames.value.world_frame
        jerk = _ZERO if solution is None else solution.jerk
        stamp = seconds_to_stamp(t) if self._stamp is None or solution is None else self._stamp
        self._jerk_pub.publish(vector_msg(jerk, frame, stamp, out=self._jerk_msg))
        sent = clock_seconds(self.get_clock())  # the jerk applies from about now (after the solve), not from t
        self.predictor.command(t if sent is None else max(t, sent), jerk)
        if solution is not None:
            self._publish_references(t, seconds_to_stamp(t), solution, frame)

    def _apply_pending_settings(self) -> None:
        if self._pending is None:
            return
        new, self._pending = self._pending, None
        old = self.controller.settings
        self.controller.update_settings(new)
        if new.control_period != old.control_period:
            self.ticks.set_period(new.control_period)
        changed = [f.name for f in describe(ControllerSettings) if getattr(new, f.name) != getattr(old, f.name)]
        self.get_logger().info(f"settings applied: {', '.join(changed)}")

    def _solve(self, t: float) -> Solution | None:
        """The controller's solution at ``t`` from the predicted state, or None without a state.

        Raises:
            FloatingPointError: if the solution is not finite.
        """
        s, predictor = self.controller.settings, self.predictor
        if not predictor.has_measurement:
            self._control, self._state_age = "none", math.nan
            return None
        age = self._state_age = predictor.age(t)
        if age <= s.state_timeout:
            self._control = "closed loop"
            self._resume(t)
        elif age <= s.state_timeout + self.dead_reckoning.value.max_open_loop:
            self._control = "open loop"
        else:
            self._control = "stopping"
            self._stop(t, age)
        solution = step_from_state(self.controller, t, predictor.predict(t))
        if not (np.all(np.isfinite(solution.jerk)) and np.all(np.isfinite(solution.states))
                and np.all(np.isfinite(solution.zmp))):
            raise FloatingPointError(f"non-finite solution ({solution.source}: {solution.message})")
        return solution

    def _stop(self, t: float, age: float) -> None:
        """Past the open-loop limit: cut the plan after the footstep in progress (once), keeping the rest back."""
        plan = self.controller.plan
        if self._stopped is not None or plan is None:
            return
        cut = stopping_plan(plan, t, self.controller.settings.double_support_duration)
        if cut is None:
            return  # the last footstep is in progress or done: the plan ends standing anyway
        stopped, resume_before = cut
        self.controller.set_plan(stopped)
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
                self.controller.set_plan(plan)
            except PlanError as error:  # settings changed meanwhile that the plan does not fit
                self.get_logger().warning(f"state back, the stopped walk cannot resume: {error}")
                return
            self._stopped = None
            self.get_logger().info("state back: walk resumed")
        else:
            self.get_logger().warning(f"state back after the walk was stopped ({self._stopped}): standing,"
                                      " waiting for a new plan")

    def _publish_references(self, t: float, stamp: Time, solution: Solution, frame: str) -> None:
        """Publish what the controller plans (references now, next-tick state, horizon, polygon).

        Each message is built only for a topic with subscribers: a horizon
        Path costs about 0.2 ms to fill and publish, which matters at 500 Hz.
        """
        controller, s = self.controller, self.controller.settings
        timeline = controller.timeline

        def com_reference() -> Odometry:
            following = self.predictor.predict(t + s.control_period)  # the command is recorded already
            return odometry_msg(following[0], following[1], s.com_height, frame, "com",
                                seconds_to_stamp(t + s.control_period), out=self._com_msg)

        outputs = (
            (self._zmp_pub, lambda: point_msg(timeline.zmp_reference(np.array([t]))[0], frame, stamp,
                                              out=self._zmp_msg)),
            (self._com_pub, com_reference),
            (self._predicted_com_pub, lambda: path_msg(solution.times, solution.states[:, 0, :], frame,
                                                       s.com_height, out=self._predicted_com_msg)),
            (self._predicted_zmp_pub, lambda: path_msg(solution.times, solution.zmp, frame,
                                                       out=self._predicted_zmp_msg)),
            (self._polygon_pub, lambda: polygon_msg(timeline.support_polygon(t), frame, stamp,
                                                    out=self._polygon_msg)),
        )
        for publisher, build in outputs:
            if publisher.get_subscription_count():
                publisher.publish(build())

    # ------------------------------------------------------- diagnostics
    def plan_status(self, now: float | None) -> str:
        """``none``, ``walking``, ``finished``, ``stopped: <why>`` or ``rejected: <reason>``."""
        if self._plan_rejection is not None:
            return f"rejected: {self._plan_rejection}"
        if self.controller.plan is None:
            return "none"
        if self._stopped is not None:
            return f"stopped: {self._stopped}"
        return "finished" if now is not None and now >= self.controller.timeline.end_time else "walking"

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
        return Condition(ERROR, f"stale state: {age:.2f} s old, open loop past max_open_loop: "
                                f"{'walk stopped, ' if self._stopped else ''}standing on the prediction")

    def report(self, now: float | None) -> Report:
        """Conditions and values of the ``lipm_mpc: controller`` status."""
        solution, s, plan = self._solution, self.controller.settings, self.controller.plan
        conditions = [
            self.control_condition(),
            Condition(WARN, f"plan rejected: {self._plan_rejection}") if self._plan_rejection else None,
            Condition(WARN, "plan cancelled: standing") if self._cancelled else None,
            Condition(WARN, f"walk stopped: {self._stopped}") if self._stopped else None,
            Condition(WARN, f"fallback: {solution.message}") if solution is not None and solution.fallback else None,
        ]
        values = {
            "solve_time_us": 0.0 if solution is None else solution.solve_time * 1e6,
            "iterations": 0 if solution is None else solution.iterations,
            "source": "none" if solution is None else solution.source,
            "fallback": solution is not None and solution.fallback,
            "max_violation_m": 0.0 if solution is None else solution.max_violation,
            "state_age_s": self._state_age,
            "control": self._control,
            "open_loop_s": max(0.0, self._state_age - s.state_timeout) if self._control in (
                "open loop", "stopping") else 0.0,
            "plan_status": self.plan_status(now),
            "plan_steps": 0 if plan is None else len(plan),
            "method": s.method,
            "horizon_steps": s.horizon_steps,
        }
        return conditions, values


def main(args: list[str] | None = None) -> int:
    """Entry point of ``mpc_node``: run the node until SIGINT/SIGTERM."""
    return run(MpcNode, MpcNode.NAME, args)


if __name__ == "__main__":
    sys.exit(main())
