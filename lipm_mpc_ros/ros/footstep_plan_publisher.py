"""The footstep plan publisher ``footstep_plan_publisher``: one latched plan.

Reads a plan file (``plan_file``) or builds a regular walk from the
parameters (:func:`~lipm_mpc_ros.footsteps.walking_plan`), and publishes it
once on ``footstep_plan`` (reliable, transient local: late subscribers get it)
with touchdown times ``now + start_delay + t``. It waits until the clock runs
(``use_sim_time`` before the first ``/clock``) and the topic has a subscriber,
then keeps spinning; a parameter change publishes the new plan, a bad one is
rejected with its reason. A bad plan file at start: one error line and exit
code 2.

Where the robot is. The regular walk starts where the robot stands: with
``start_from_robot`` (default) and a ``com_state`` received, the initial
stance's midpoint is the CoM's (x, y) — a standing robot's CoM is over its
stance — instead of ``start_x``/``start_y``; so a plan republished after a
walk (any parameter change does it) starts from where that walk ended, not
from the origin, which the mpc node would reject (its ``max_stance_offset``).
A plan file is published as written.

When. The default ``start_delay`` (2 s) leaves room for discovery: latched
delivery took 1.3-2.1 s in the project's measurements, and the first lift-off
comes ``initial_stance_duration`` + ``double_support_duration`` after the
start (1.1 s by default). A plan that still arrives less than
``min_lift_off_lead`` before its first lift-off is shifted by the mpc node.

Run: ``python -m lipm_mpc_ros.ros.footstep_plan_publisher --ros-args -p plan_file:=config/plans/straight.yaml``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any

from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType

from ..footsteps import FootstepPlan, load_plan, walking_plan
from ..settings import setting
from .diagnostics import GuardedNode
from .messages import (
    PLAN_QOS,
    STREAM_QOS,
    FrameSettings,
    check_frame,
    odometry_to_state,
    plan_to_path,
    time_to_seconds,
)
from .parameters import SettingsParameters
from .runtime import run

#: How often the publisher checks whether the clock runs before its (re)publication, in s (steady time).
PUBLISH_POLL_PERIOD: float = 0.05


@dataclass(frozen=True)
class PlanPublisherSettings:
    """Parameters of the plan publisher (node ``footstep_plan_publisher``), besides its frames."""

    plan_file: str = setting("", "Footstep plan YAML file (times from the plan's start); empty: a regular walk"
                                 " from the parameters below")
    steps: int = setting(10, "Footsteps after the initial stance (the last one closes the feet)", "", 0, 10000)
    step_length: float = setting(0.2, "Distance each footstep lands ahead of the previous one", "m", -1.0, 1.0)
    step_width: float = setting(0.2, "Distance between the feet", "m", 0.0, 1.0)
    turn_per_step: float = setting(0.0, "Heading change per footstep (positive: left)", "rad", -math.pi, math.pi)
    lateral_step: float = setting(0.0, "Sideways displacement per footstep (positive: left)", "m", -1.0, 1.0)
    single_support_duration: float = setting(0.7, "Duration of each single support", "s", 0.01, 60.0)
    double_support_duration: float = setting(0.1, "Duration of each double support", "s", 0.0, 60.0)
    initial_stance_duration: float = setting(1.0, "Time t_1 of the initial stance, to shift the weight", "s",
                                             0.0, 3600.0)
    start_x: float = setting(0.0, "x of the initial stance's midpoint", "m")
    start_y: float = setting(0.0, "y of the initial stance's midpoint", "m")
    start_yaw: float = setting(0.0, "Heading of the initial stance", "rad", -math.pi, math.pi)
    start_delay: float = setting(2.0, "Time from publication to the plan's start (its t = 0); room for discovery and"
                                 " latched delivery (measured 1.3-2.1 s)", "s", 0.0, 3600.0)
    start_from_robot: bool = setting(True, "Start the regular walk under the robot's CoM (from com_state) once one has"
                                     " been received, instead of at start_x, start_y")


def build_plan(s: PlanPublisherSettings, com: tuple[float, float] | None = None) -> FootstepPlan:
    """The plan of ``plan_file``, or the regular walk of the parameters (times from the plan's start).

    ``com``: the robot's CoM (x, y) in m; with ``start_from_robot`` the regular walk starts under it.

    Raises:
        PlanError: on an unreadable or invalid plan.
    """
    if s.plan_file:
        return load_plan(s.plan_file)
    return walking_plan(
        steps=s.steps, step_length=s.step_length, step_width=s.step_width, turn_per_step=s.turn_per_step,
        lateral_step=s.lateral_step, single_support_duration=s.single_support_duration,
        double_support_duration=s.double_support_duration, initial_stance_duration=s.initial_stance_duration,
        start=(*(com if com is not None and s.start_from_robot else (s.start_x, s.start_y)), s.start_yaw))


class FootstepPlanPublisher(GuardedNode):
    """Publishes the configured plan once the clock runs and someone subscribes, again after each parameter change."""

    NAME = "footstep_plan_publisher"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NAME, **kwargs)
        self.frames = SettingsParameters(self, FrameSettings(), on_change=self._republish)
        self.parameters = SettingsParameters(self, PlanPublisherSettings(), on_change=self._republish,
                                             check=build_plan)
        self.plan = build_plan(self.parameters.value)
        self.com: tuple[float, float] | None = None  # the robot's, from com_state
        self._publisher = self.create_publisher(Path, "footstep_plan", PLAN_QOS)
        self.guarded_subscription(Odometry, "com_state", self.on_com_state, STREAM_QOS)
        self._timer = self.guarded_timer(PUBLISH_POLL_PERIOD, self.publish, "publication",
                                         clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_com_state(self, msg: Odometry) -> None:
        """Keep where the robot's CoM is (ValueError if malformed or in another frame)."""
        check_frame(msg.header, self.frames.value.world_frame, "com_state")
        position, _ = odometry_to_state(msg)
        self.com = (float(position[0]), float(position[1]))

    def _republish(self, _: Any) -> None:
        self.plan = build_plan(self.parameters.value)
        self._timer.reset()

    def publish(self) -> None:
        """Publish the plan from ``now + start_delay`` on, once the clock runs and someone listens.

        Waiting for a subscriber keeps discovery time out of the plan: its
        times start when it can be delivered, not before.
        """
        now = self.get_clock().now()
        if now.nanoseconds == 0:
            self.get_logger().info("waiting for the clock", once=True)
            return
        subscribers = self._publisher.get_subscription_count()
        if subscribers == 0:
            self.get_logger().info("waiting for a subscriber of footstep_plan", once=True)
            return
        self._timer.cancel()
        if self.com is not None:
            self.plan = build_plan(self.parameters.value, self.com)
        t0 = time_to_seconds(now) + self.parameters.value.start_delay
        f = self.frames.value
        self._publisher.publish(plan_to_path(self.plan, f.world_frame, f.foot_ids, t0))
        self.get_logger().info(f"published a plan of {len(self.plan)} footsteps to {subscribers} subscriber(s):"
                               f" t = {t0:.3f} s to {t0 + self.plan.last_touchdown:.3f} s")


def main(args: list[str] | None = None) -> int:
    """Entry point of ``footstep_plan_publisher``: publish, then spin until SIGINT/SIGTERM."""
    return run(FootstepPlanPublisher, FootstepPlanPublisher.NAME, args)


if __name__ == "__main__":
    sys.exit(main())
