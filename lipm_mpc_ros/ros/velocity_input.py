"""The ``cmd_vel`` input of the mpc node: ``geometry_msgs/Twist`` (or ``TwistStamped``) to a velocity walk.

A thin adapter (the walk is :class:`~lipm_mpc_ros.velocity_command.VelocityWalk`, ROS-free): each message is a
command ``(linear.x, linear.y, angular.z)`` in the robot's heading frame, received at the node's clock (the
stamp of a ``TwistStamped`` is not used: Nav2 stamps with its own clock, and a command holds until
``cmd_vel_timeout`` after it arrives). ``cmd_vel_stamped`` (read at configure: a change applies at the next configure) picks the message type, as Nav2
publishes either (``enable_stamped_cmd_vel``). The other components (linear z, angular x, y) are ignored.

Without any plan walked yet the node knows no feet: the walk starts from a stance under the CoM, facing the
world frame's x axis, feet ``cmd_vel_step_width`` apart (a ``footstep_plan`` of the stance alone gives the
real feet first).
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped

from ..footsteps import Footstep, FootstepPlan
from ..settings import ControllerSettings
from ..velocity_command import VelocityWalk, standing_stance, step_width
from .messages import STREAM_QOS


class VelocityInput:
    """The ``cmd_vel`` subscription of ``node`` and its velocity walk."""

    def __init__(self, node, settings: ControllerSettings, now, guard) -> None:
        """``now()``: the node's clock in s (None before it is set); ``guard(callback, topic)``: the node's guard
        of a subscription callback (an exception is an incident, not a crash)."""
        self.walk = VelocityWalk(settings)
        self._now = now
        self.stamped = settings.cmd_vel_stamped  # the message type is fixed until the next configure
        msg_type = TwistStamped if self.stamped else Twist
        self.subscription = node.create_subscription(msg_type, "cmd_vel", guard(self.on_cmd_vel, "cmd_vel"),
                                                     STREAM_QOS)

    def on_cmd_vel(self, msg) -> None:
        twist = msg.twist if self.stamped else msg
        t = self._now()
        if t is None:
            return
        self.walk.command(t, twist.linear.x, twist.linear.y, twist.angular.z)

    def configure(self, settings: ControllerSettings) -> None:
        self.walk.configure(settings)

    def update(self, t: float, controller, com: np.ndarray | None, feet: np.ndarray | None, set_plan) -> bool:
        """Before the solve at ``t``: the footsteps ahead re-placed if due (``set_plan(plan)`` walks a new plan).

        Without a plan (none yet, or cancelled) and a nonzero command, first the stance the feet stand on:
        ``feet`` (2, 4), left and right x, y, z (m), yaw (rad), where the feet's trajectories left them; unknown
        (None), a stance under ``com`` (m) facing x (see the module doc).
        """
        if controller.plan is None:
            if com is None or not np.any(np.abs(self.walk.filter.wanted(t)) > 0.0):
                self.walk.filter.advance(t)
                return False
            set_plan(self.stance(t, com, feet, step_width(controller.settings)))
        return self.walk.update(t, controller, set_plan)

    @staticmethod
    def stance(t: float, com: np.ndarray, feet: np.ndarray | None, width: float) -> FootstepPlan:
        """The plan of the stance alone at ``t``: where ``feet`` are, else under ``com`` facing x."""
        if feet is None:
            return standing_stance(float(com[0]), float(com[1]), 0.0, width, t)
        left, right = feet
        return FootstepPlan((Footstep("right", float(right[0]), float(right[1]), float(right[3]), t),
                             Footstep("left", float(left[0]), float(left[1]), float(left[3]), t)))

    def values(self) -> dict:
        """The status values (``/diagnostics``): the commands' counts and the command walked."""
        status = self.walk.status
        current = self.walk.filter.current
        return {"cmd_vel_received": status.received, "cmd_vel_ignored": status.ignored,
                "cmd_vel_clamped": status.clamped, "cmd_vel_while_plan": status.while_plan,
                "cmd_vel_rejected_plans": status.rejected_plans, "cmd_vel_plans": self.walk.plans,
                "cmd_vel_walked": f"{current[0]:.3f},{current[1]:.3f},{current[2]:.3f}"}
