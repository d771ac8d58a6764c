"""The MPC node ``lipm_mpc``: footstep plan and CoM state in, CoM jerk out.

A thin adapter around :class:`~lipm_mpc_ros.controller.WalkingController`:
messages are converted by :mod:`ros_messages`, parameters held by
:mod:`ros_parameters`, health reported by :mod:`ros_diagnostics`.

Every control period (a timer on the node clock, so ``use_sim_time`` works)
the node steps the controller with the newest ``com_state`` (and
``zmp_measured`` while younger than ``zmp_timeout``) and publishes
``jerk_command``, ``zmp_reference``, ``com_reference``, ``predicted_com``,
``predicted_zmp`` and ``support_polygon`` (the last five only while they have
subscribers). Without a fresh state (none yet, or older than
``state_timeout``) it publishes a zero jerk and reports ``stale state``; when
the state returns, the controller forgets its acceleration estimate and
resumes. Parameter changes are applied at the next
tick (the core rebuilds what they affect; a new ``control_period`` changes the
timer's period in place).

Run: ``python -m lipm_mpc_ros.mpc_node --ros-args --params-file config/lipm_mpc.yaml``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PolygonStamped, Vector3Stamped
from nav_msgs.msg import Odometry, Path

from .controller import WalkingController
from .exceptions import PlanError
from .model import integrate
from .ros_diagnostics import Condition, DiagnosticsReporter, GuardedNode, Report
from .ros_messages import (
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
    time_to_seconds,
    vector_msg,
)
from .ros_parameters import SettingsParameters
from .ros_runtime import run
from .settings import ControllerSettings, describe
from .solution import Solution

_ZERO = np.zeros(2)


@dataclass(frozen=True)
class Measurement:
    """A measured CoM state or ZMP and when it was taken (s, node clock).

    Attributes:
        time: Measurement time, in s.
        position: CoM position or ZMP (2,), in m, world frame.
        velocity: CoM velocity (2,), in m/s (None for a ZMP).
    """

    time: float
    position: np.ndarray
    velocity: np.ndarray | None = None


class MpcNode(GuardedNode):
    """ROS adapter of the walking controller (see the module docstring)."""

    NAME = "lipm_mpc"
    STATUS_NAME = "lipm_mpc: controller"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NAME, **kwargs)
        self.frames = SettingsParameters(self, FrameSettings())
        self.parameters = SettingsParameters(self, ControllerSettings(), on_change=self._queue_settings,
                                             check=self._check_settings)
        self.controller = WalkingController(self.parameters.value)
        self._pending: ControllerSettings | None = None
        self._state: Measurement | None = None
        self._zmp: Measurement | None = None
        self._tracking = False  # the last tick had a fresh state
        self._state_age = math.nan
        self._solution: Solution | None = None  # of the last tick; None when it did not solve
        self._plan_rejection: str | None = None
        self._cancelled = False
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
        self._timer = self.guarded_timer(self.controller.settings.control_period, self.on_tick, "control tick")
        self.diagnostics = DiagnosticsReporter(self, self.STATUS_NAME, self.report)
        s = self.controller.settings
        self.get_logger().info(f"{s.method} controller, horizon {s.horizon_steps} × {s.sampling_period} s,"
                               f" control period {s.control_period} s")

    # ------------------------------------------------------------ inputs
    def on_com_state(self, msg: Odometry) -> None:
        """Keep the newest CoM state (rejected with ValueError if malformed)."""
        now = clock_seconds(self.get_clock())
        if now is None:
            return
        check_frame(msg.header, self.frames.value.world_frame, "com_state")
        position, velocity = odometry_to_state(msg)
        t = measurement_time(msg.header.stamp, now, self.controller.settings.state_timeout)
        self._state = Measurement(t, position, velocity)

    def on_zmp(self, msg: PointStamped) -> None:
        """Keep the newest measured ZMP (rejected with ValueError if malformed)."""
        now = clock_seconds(self.get_clock())
        if now is None:
            return
        check_frame(msg.header, self.frames.value.world_frame, "zmp_measured")
        zmp = point_to_array(msg, "ZMP")
        self._zmp = Measurement(measurement_time(msg.header.stamp, now, self.controller.settings.state_timeout), zmp)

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
    def on_tick(self) -> None:
        """One control period: solve (or stand still without a fresh state) and publish."""
        now = self.get_clock().now()
        t, stamp = time_to_seconds(now), now.to_msg()
        try:
            self._apply_pending_settings()
            solution = self._solve(t)
        except Exception as error:
            self.incidents.fail("controller", error)
            self.controller.forget_state()
            self._tracking, solution = False, None
        self._solution = solution
        frame = self.frames.value.world_frame
        self._jerk_pub.publish(vector_msg(_ZERO if solution is None else solution.jerk, frame, stamp,
                                          out=self._jerk_msg))
        if solution is not None:
            self._publish_references(t, stamp, solution, frame)

    def _apply_pending_settings(self) -> None:
        if self._pending is None:
            return
        new, self._pending = self._pending, None
        old = self.controller.settings
        self.controller.update_settings(new)
        if new.control_period != old.control_period:
            self._timer.timer_period_ns = round(new.control_period * 1e9)
        changed = [f.name for f in describe(ControllerSettings) if getattr(new, f.name) != getattr(old, f.name)]
        self.get_logger().info(f"settings applied: {', '.join(changed)}")

    def _solve(self, t: float) -> Solution | None:
        """The controller's solution at ``t``, or None without a fresh state.

        Raises:
            FloatingPointError: if the solution is not finite.
        """
        s, state = self.controller.settings, self._state
        self._state_age = math.nan if state is None else t - state.time
        if state is None or self._state_age > s.state_timeout:
            self._tracking = False
            return None
        if not self._tracking:
            self.controller.forget_state()  # its acceleration estimate predates the gap
            self._tracking = True
        zmp = self._zmp.position if self._zmp is not None and t - self._zmp.time <= s.zmp_timeout else None
        solution = self.controller.step(t, state.position, state.velocity, zmp)
        if not (np.all(np.isfinite(solution.jerk)) and np.all(np.isfinite(solution.states))
                and np.all(np.isfinite(solution.zmp))):
            raise FloatingPointError(f"non-finite solution ({solution.source}: {solution.message})")
        return solution

    def _publish_references(self, t: float, stamp: Time, solution: Solution, frame: str) -> None:
        """Publish what the controller plans (references now, next-tick state, horizon, polygon).

        Each message is built only for a topic with subscribers: a horizon
        Path costs about 0.2 ms to fill and publish, which matters at 500 Hz.
        """
        controller, s = self.controller, self.controller.settings
        timeline = controller.timeline

        def com_reference() -> Odometry:
            start = np.vstack([self._state.position, self._state.velocity, controller.predicted_acceleration(t)])
            following = integrate(start, solution.jerk, s.control_period)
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
        """``none``, ``walking``, ``finished`` or ``rejected: <reason>``."""
        if self._plan_rejection is not None:
            return f"rejected: {self._plan_rejection}"
        if self.controller.plan is None:
            return "none"
        return "finished" if now is not None and now >= self.controller.timeline.end_time else "walking"

    def report(self, now: float | None) -> Report:
        """Conditions and values of the ``lipm_mpc: controller`` status."""
        solution, s, plan = self._solution, self.controller.settings, self.controller.plan
        conditions = [
            Condition(ERROR, "stale state") if not self._tracking else None,
            Condition(WARN, f"plan rejected: {self._plan_rejection}") if self._plan_rejection else None,
            Condition(WARN, "plan cancelled: standing") if self._cancelled else None,
            Condition(WARN, f"fallback: {solution.message}") if solution is not None and solution.fallback else None,
        ]
        values = {
            "solve_time_us": 0.0 if solution is None else solution.solve_time * 1e6,
            "iterations": 0 if solution is None else solution.iterations,
            "source": "none" if solution is None else solution.source,
            "fallback": solution is not None and solution.fallback,
            "max_violation_m": 0.0 if solution is None else solution.max_violation,
            "state_age_s": self._state_age,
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
