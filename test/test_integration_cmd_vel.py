"""Walking on ``cmd_vel`` at topic level (issue 22): a ``geometry_msgs/Twist`` publisher walks the fake robot.

Both nodes run as processes on the lockstep clock (the fake robot owns simulated time, so what happens does not
depend on the machine's load). The stance is given first (a plan of the stance alone: the feet are known), then
the test pauses the simulation at set instants, publishes a command and lets it run on: forward at 0.3 m/s,
then 0.2 m/s while turning left at 0.3 rad/s, then zero, then a NaN command (ignored and counted). ``cmd_vel_timeout`` is long here so that the test's
publishing rate (wall clock) does not matter; the timeout itself is tested offline (``test_cmd_vel.py``).

Judged from the fake robot (its physical feet, its true ZMP against the soles on the ground): no fall (its
``max_zmp_violation_m`` within 1 mm, never ERROR), no foot jump; the walk went forward and turned, and it ended
at rest on two feet side by side (the last two footsteps of ``adapted_footstep_plan``, the CoM over them).

The hand-over (``docs/cmd_vel.md``): while the command walks the robot, a ``footstep_plan`` in the mid-walk
format (the robot's stance, then footsteps of its own: turning right) takes precedence; a new command sent
while it is walked (forward and turning left) is counted and does not touch it; its footsteps land where it
says (the fake robot's ``true_feet``); once it ended, the command walks on from its final stance. A second plan
then comes with a zero command sent while it is walked, or with the command absent (``cmd_vel_timeout`` lowered
below the last command's age): at its end the robot stands on its final stance.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray, Twist, TwistStamped
from nav_msgs.msg import Path as PathMsg
from ros_harness import (
    MPC_STATUS,
    PLAN_QOS,
    RECORD_QOS,
    ROBOT_STATUS,
    WORLD,
    check_jerks_finite,
    confirm_plan_link,
    format_figures,
    pause_at,
    plan_message,
    resume,
    stamp_seconds,
    start_walk_nodes,
    wait_until_ros_time,
    walk_figures,
)

from lipm_mpc_ros.footsteps import FootstepPlan, walking_plan
from lipm_mpc_ros.plan_checks import current_stance
from lipm_mpc_ros.ros.messages import path_to_plan
from lipm_mpc_ros.settings import ControllerSettings
from test_integration_faults import paused_statuses, turning_continuation

pytestmark = pytest.mark.ros

DEFAULTS = ControllerSettings()
#: The commands: (from s after the stance is confirmed, vx m/s, vy m/s, wz rad/s); the last, a NaN, is ignored
#: (counted): the zero before it holds.
COMMANDS = ((0.5, 0.3, 0.0, 0.0), (6.5, 0.2, 0.0, 0.3), (12.5, 0.0, 0.0, 0.0), (14.0, math.nan, 0.0, 0.0))
#: Simulated time after the zero command until the end, s (the stop takes two footsteps and the CoM settles).
SETTLE = 4.5
VIOLATION_TOLERANCE = 1e-3


def twist(vx: float, vy: float, wz: float, stamped: bool):
    msg = TwistStamped() if stamped else Twist()
    body = msg.twist if stamped else msg
    body.linear.x, body.linear.y, body.angular.z = float(vx), float(vy), float(wz)
    return msg


def send(ros, setup, publisher, t: float, command, stamped: bool) -> None:
    """Hold the simulation at ``t``, publish ``command`` (a few times: best effort), run on."""
    pause_at(ros, setup.diagnostics, t)
    for _ in range(5):
        publisher.publish(twist(*command, stamped))
        time.sleep(0.05)
    resume(ros)


@pytest.mark.parametrize("stamped", [False, True], ids=["Twist", "TwistStamped"])
def test_cmd_vel_walks_the_fake_robot_forward_turns_it_and_stops_it(ros, stamped):
    setup = start_walk_nodes(ros, {"cmd_vel_timeout": 100.0, "cmd_vel_stamped": stamped})
    adapted = ros.node.record("adapted_footstep_plan", PathMsg, PLAN_QOS)
    stance = walking_plan(steps=0)
    confirm_plan_link(ros, setup.diagnostics, stance)
    publisher = ros.node.publisher("cmd_vel", TwistStamped if stamped else Twist)
    ros.node.wait_for_subscribers(publisher, 1, 30.0, processes=ros.processes)
    t0 = ros.node.now()
    for at, *command in COMMANDS:
        send(ros, setup, publisher, t0 + at, command, stamped)
    t_end = t0 + COMMANDS[2][0] + SETTLE
    wait_until_ros_time(ros, t_end)

    figures = walk_figures(setup, stance, t0, t_end, DEFAULTS.control_period)
    status = setup.diagnostics.latest(MPC_STATUS)
    plans = [p for p in (path_to_plan(m, WORLD, "left", "right", 1000) for m in adapted.snapshot()[0])
             if p is not None]
    last = plans[-1]
    a, b = last.steps[-2], last.steps[-1]
    figures.update({"cmd_vel_received": status.value("cmd_vel_received"), "cmd_vel_plans": status.value("cmd_vel_plans"),
                    "plan_status": status.value("plan_status"), "final_yaw": b.yaw,
                    "last_feet_apart_m": float(np.hypot(a.x - b.x, a.y - b.y))})
    print(format_figures(f"cmd_vel ({'TwistStamped' if stamped else 'Twist'})", figures))

    assert setup.mpc.alive() and setup.robot.alive()
    check_jerks_finite(setup.jerk)
    assert int(status.value("cmd_vel_received")) >= len(COMMANDS)
    assert int(status.value("cmd_vel_ignored")) >= 1 and int(status.value("cmd_vel_clamped")) == 0
    assert int(status.value("cmd_vel_plans")) >= 10 and int(status.value("cmd_vel_rejected_plans")) == 0
    # The fake robot's own verdict: never outside its soles on the ground, no foot jump.
    assert figures["robot_errors"] == 0, figures["robot_error_messages"]
    assert figures["max_zmp_violation_m"] <= VIOLATION_TOLERANCE, figures
    assert figures["foot_jumps"] == 0, figures
    # Forward about 0.3 m/s × 6 s, then turned left by about 0.3 rad/s × 6 s.
    assert figures["final_com"][0] > 1.5, figures
    assert 1.2 < b.yaw < 2.2, figures
    # Stopped on two feet side by side at the nominal width, the CoM at rest over them.
    assert abs(math.remainder(a.yaw - b.yaw, math.tau)) < 1e-6
    assert figures["last_feet_apart_m"] == pytest.approx(DEFAULTS.cmd_vel_step_width, abs=1e-6)
    assert np.linalg.norm(np.array(figures["final_com"]) - last.final_stance_center) < 0.02, figures
    assert figures["final_speed_mps"] < 0.01, figures
    assert status.value("plan_status") == "finished"


# ------------------------------------------------------------------ the hand-over with a footstep plan
#: (s after the stance is confirmed): the forward command, the first plan (sent at a pause: the robot's stance
#: then :data:`PLAN_STEPS` footsteps turning :data:`TURNS` [0] rad each), the command sent while it is walked,
#: the second plan (turning :data:`TURNS` [1]) and the zero command sent while that one is walked.
FORWARD_AT, PLAN1_AT, WHILE_PLAN1_AT, PLAN2_AT, ZERO_AT = 0.5, 4.05, 5.5, 11.05, 12.3
FORWARD, WHILE_PLAN1, ZERO = (0.3, 0.0, 0.0), (0.25, 0.0, 0.2), (0.0, 0.0, 0.0)
TURNS, PLAN_STEPS = (-0.15, 0.1), 4
#: ``cmd_vel_timeout`` set at :data:`ZERO_AT` instead of the zero command ("absent": the last command, sent at
#: :data:`WHILE_PLAN1_AT`, is then older than it), s.
ABSENT_TIMEOUT = 1.0
#: Largest distance (m) of a physical foot from its footstep once landed (the fake robot's feet follow the
#: node's trajectories exactly; a footstep moved by the generator would be 0.05 m off or more).
LANDING_TOLERANCE = 1e-3


class TrueFeet:
    """The fake robot's ``true_feet`` as rows (stamp s, left x, y, right x, y; m)."""

    def __init__(self, ros) -> None:
        self.rows: list[tuple[float, float, float, float, float]] = []
        ros.node.node.create_subscription(PoseArray, "true_feet", self.callback, RECORD_QOS)

    def callback(self, msg: PoseArray) -> None:
        left, right = (p.position for p in msg.poses)
        self.rows.append((stamp_seconds(msg.header.stamp), left.x, left.y, right.x, right.y))

    def at(self, t: float) -> np.ndarray:
        """(2, 2) [left, right] x, y at the sample nearest ``t`` (s)."""
        rows = np.array(list(self.rows)).reshape(-1, 5)
        k = int(np.argmin(np.abs(rows[:, 0] - t)))
        assert abs(rows[k, 0] - t) < 0.011, f"no true_feet sample at {t:.3f} s"
        return rows[k, 1:].reshape(2, 2)

    def landing_errors(self, plan: FootstepPlan, first: int = 2) -> list[float]:
        """Each footstep of ``plan`` from ``first`` on: distance (m) of its physical foot from it in the double
        support after its touchdown."""
        out = []
        for step in plan.steps[first:]:
            feet = self.at(step.t + DEFAULTS.double_support_duration / 2.0)
            out.append(float(np.linalg.norm(feet[0 if step.foot == "left" else 1] - step.position)))
        return out


def plan_from_stance(ros, setup, adapted, t: float, turn: float) -> FootstepPlan:
    """At the pause ``t``: the robot's stance in the plan the node walks (``adapted_footstep_plan``), then
    :data:`PLAN_STEPS` footsteps turning ``turn`` rad each, published; once the node walks it, the plan."""
    time.sleep(0.3)  # the node's publications of the tick paused at
    walked = path_to_plan(adapted.last(), WORLD, "left", "right", 1000)
    a, b = current_stance(walked, t, DEFAULTS.double_support_duration)
    plan = turning_continuation(FootstepPlan((a, b)), 1, turn, PLAN_STEPS)
    told = len(adapted)
    ros.node.publish_plan(plan_message(plan, 0.0))
    ros.wait_for(lambda: len(adapted) > told, 30.0, "the mpc node walks the plan")
    return plan


@pytest.mark.parametrize("ending", ["zero", "absent"])
def test_a_footstep_plan_takes_over_a_cmd_vel_walk_and_hands_back(ros, ending):
    """The second plan ends with the command zero (a zero ``Twist`` sent while it is walked) or absent (none for
    ``cmd_vel_timeout``: the timeout lowered while it is walked, below the last command's age)."""
    setup = start_walk_nodes(ros, {"cmd_vel_timeout": 100.0})
    adapted = ros.node.record("adapted_footstep_plan", PathMsg, PLAN_QOS)
    feet = TrueFeet(ros)
    stance = walking_plan(steps=0)
    confirm_plan_link(ros, setup.diagnostics, stance)
    publisher = ros.node.publisher("cmd_vel", Twist)
    ros.node.wait_for_subscribers(publisher, 1, 30.0, processes=ros.processes)
    t0 = ros.node.now()
    send(ros, setup, publisher, t0 + FORWARD_AT, FORWARD, False)
    at1 = pause_at(ros, setup.diagnostics, t0 + PLAN1_AT)
    plan1 = plan_from_stance(ros, setup, adapted, at1, TURNS[0])
    resume(ros)
    send(ros, setup, publisher, t0 + WHILE_PLAN1_AT, WHILE_PLAN1, False)
    at2 = pause_at(ros, setup.diagnostics, t0 + PLAN2_AT)
    before_plan2 = paused_statuses(ros, setup, MPC_STATUS, count=2)[-1]  # built while paused, not before
    plan2 = plan_from_stance(ros, setup, adapted, at2, TURNS[1])
    resume(ros)
    if ending == "zero":
        send(ros, setup, publisher, t0 + ZERO_AT, ZERO, False)
    else:
        pause_at(ros, setup.diagnostics, t0 + ZERO_AT)
        result = ros.node.parameter_client().set("cmd_vel_timeout", ABSENT_TIMEOUT)
        assert result.successful, result.reason
        resume(ros)
    t_end = plan2.last_touchdown + 3.0
    wait_until_ros_time(ros, t_end)

    figures = walk_figures(setup, plan2, t0, t_end, DEFAULTS.control_period)
    status, robot = setup.diagnostics.latest(MPC_STATUS), setup.diagnostics.latest(ROBOT_STATUS)
    errors1, errors2 = feet.landing_errors(plan1), feet.landing_errors(plan2)
    # Walked on after the first plan: how far its final stance is from the second plan's (the robot's stance then).
    walked_on = float(np.linalg.norm(plan2.final_stance_center - plan1.final_stance_center))
    # The walk between the plans turned left (the command sent while the first plan was walked).
    turn_between = math.remainder(plan2.steps[1].yaw - plan1.steps[-1].yaw, math.tau)
    end_feet = feet.at(t_end)
    figures.update({"plan1_landing_errors_m": np.round(errors1, 5).tolist(),
                    "plan2_landing_errors_m": np.round(errors2, 5).tolist(), "walked_on_m": walked_on,
                    "turn_between_rad": turn_between, "cmd_vel_while_plan": status.value("cmd_vel_while_plan"),
                    "cmd_vel_plans": status.value("cmd_vel_plans"), "plan_status": status.value("plan_status")})
    print(format_figures(f"cmd_vel hand-over with footstep plans, then the command {ending}", figures))

    assert setup.mpc.alive() and setup.robot.alive()
    check_jerks_finite(setup.jerk)
    assert figures["robot_errors"] == 0, figures["robot_error_messages"]
    assert figures["max_zmp_violation_m"] <= VIOLATION_TOLERANCE, figures
    assert figures["foot_jumps"] == 0, figures
    assert robot.number("max_foot_speed_mps") <= DEFAULTS.swing_max_speed + 1e-6, figures
    assert int(status.value("cmd_vel_rejected_plans")) == 0
    # Each plan took precedence: walked to its end, its footsteps landed where it says (the generator, fed
    # with a forward and then a turning command meanwhile, moved none of them); the commands meanwhile counted.
    assert max(errors1) < LANDING_TOLERANCE and max(errors2) < LANDING_TOLERANCE, figures
    sent_while_plans = 2 if ending == "zero" else 1
    assert int(status.value("cmd_vel_while_plan")) >= 5 * sent_while_plans, figures  # 5 messages a command
    # Then the command walked on from the first plan's final stance, turning left as sent meanwhile.
    assert walked_on > 0.8, figures
    assert turn_between > 0.4, figures
    # The command zero or absent: no velocity walk after the second plan; the robot stands on its final stance at rest.
    assert status.value("cmd_vel_plans") == before_plan2.value("cmd_vel_plans"), figures
    assert status.value("plan_status") == "finished"
    last = {plan2.steps[-1].foot: plan2.steps[-1], plan2.steps[-2].foot: plan2.steps[-2]}
    for k, foot in enumerate(("left", "right")):
        assert np.linalg.norm(end_feet[k] - last[foot].position) < LANDING_TOLERANCE, (foot, end_feet)
    assert figures["final_com_error_m"] < 0.02, figures
    assert figures["final_speed_mps"] < 0.01, figures
