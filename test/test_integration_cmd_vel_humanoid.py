"""Walking the G1 body on ``cmd_vel`` at topic level (issue 22 with issue 23's ``humanoid_sim_node``).

``humanoid_sim_node`` (the G1 in MuJoCo, its stabilizer, IK and servos) and the mpc node run as processes in
lockstep (the humanoid node owns ``/clock``: what happens does not depend on the machine's load), started as in
``test_integration_humanoid.py``. The test gives the stance first (the start of the G1's straight plan alone:
where the body stands), then at a pause publishes a forward ``Twist`` of :data:`FORWARD` m/s, at a later pause the
same with a turn of :data:`TURN` rad/s, and at a last pause a zero one: the mpc node places the footsteps online,
steps forward, steps turning left by yaw steps, then one closing beside the last.

Judged from the body's truth: its status (never ``fell``, never ERROR), its ``true_feet`` (the real soles in
MuJoCo) against every footstep of the ``adapted_footstep_plan`` the mpc node walked (within 2 cm, as the body's
own ``max_landing_error_m``), and at the end both feet in contact, side by side at the nominal width, its
``whole_body_com`` at rest over them. ``cmd_vel_timeout`` is long so that the test's publishing (wall clock)
does not matter. A G1 tick costs more than real time here: about 7 s simulated, minutes of wall time (slow).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from ros_harness import MPC_STATUS, WORLD, confirm_plan_link, wait_until_ros_time
from test_integration_humanoid import DOUBLE_SUPPORT, STRAIGHT, HumanoidWalk

from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, load_plan
from lipm_mpc_ros.ros.messages import path_to_plan
from lipm_mpc_ros.settings import ControllerSettings

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DEFAULTS = ControllerSettings()
#: The forward command, m/s (0.12 m steps at the nominal 0.8 s: the G1's plans step 0.15 m); the turn, rad/s.
FORWARD, TURN = 0.15, 0.25
#: (s after the stance is confirmed): the forward command; the turning one; the zero command (footsteps have
#: landed or are in the air by then: the walk ends at the next touchdown with one footstep closing beside the last).
FORWARD_AT, TURN_AT, ZERO_AT = 0.3, 2.9, 5.3
#: Simulated time watched after the last touchdown, s (the CoM settles over the stance).
SETTLE = 1.5
#: Largest distance of a real sole from its footstep at the end of its double support, m (the issue's).
LANDING_TOLERANCE = 0.02


def send(walk: HumanoidWalk, publisher, t: float, vx: float, wz: float = 0.0) -> None:
    """Hold the simulation at ``t`` (s), publish ``Twist(linear.x = vx, angular.z = wz)`` (a few times: best
    effort), run on."""
    walk.pause_at(t)
    msg = Twist()
    msg.linear.x, msg.angular.z = float(vx), float(wz)
    for _ in range(5):
        publisher.publish(msg)
        time.sleep(0.05)
    walk.resume()


def footsteps_walked(walk: HumanoidWalk, since: float) -> FootstepPlan:
    """Every footstep of the ``adapted_footstep_plan`` messages landing after ``since`` (s), in time order: each
    message replaces the footsteps from its first one on (a generated plan is the footsteps landed last, then
    those placed from them), so the footsteps of an earlier message past the walk's end are gone.

    A new start re-stamps the stance the feet stand on (both footsteps at one time): those are no touchdown and
    are left out.
    """
    latest: dict[tuple[str, float], Footstep] = {}
    for msg in walk.adapted.snapshot()[0]:
        plan = path_to_plan(msg, WORLD, "left", "right", 1000)
        if plan is None:
            continue
        latest = {key: step for key, step in latest.items() if step.t <= plan.steps[0].t}
        for step in plan.steps:
            if step.t > since:
                latest[(step.foot, round(step.t, 6))] = step
    times = [t for _, t in latest]
    steps = [s for (_, t), s in latest.items() if times.count(t) == 1]
    return FootstepPlan(tuple(sorted(steps, key=lambda s: s.t)))


def test_g1_walks_forward_on_cmd_vel_and_stops_on_two_feet(ros):
    walk = HumanoidWalk(ros, {"cmd_vel_timeout": 100.0})
    confirm_plan_link(ros, walk.diagnostics, load_plan(STRAIGHT), robot=False)  # the stance alone: the body's feet
    publisher = ros.node.publisher("cmd_vel", Twist)
    ros.node.wait_for_subscribers(publisher, 1, 30.0, processes=ros.processes)
    t0 = ros.node.now()
    send(walk, publisher, t0 + FORWARD_AT, FORWARD)
    send(walk, publisher, t0 + TURN_AT, FORWARD, TURN)
    send(walk, publisher, t0 + ZERO_AT, 0.0)
    # The walk's end: the last touchdown of the plan the node walks once the zero command took effect.
    wait_until_ros_time(ros, t0 + ZERO_AT + 1.0)  # past the next touchdown: the walk's end is placed
    walked = footsteps_walked(walk, t0)
    t_end = walked.last_touchdown + DOUBLE_SUPPORT + SETTLE
    wait_until_ros_time(ros, t_end)

    walked = footsteps_walked(walk, t0)
    status, mpc = walk.statuses()[-1], walk.diagnostics.latest(MPC_STATUS)
    rows = walk.feet.array()
    errors = []
    for step in walked.steps:
        k = int(np.argmin(np.abs(rows[:, 0] - (step.t + DOUBLE_SUPPORT))))
        assert abs(rows[k, 0] - (step.t + DOUBLE_SUPPORT)) < 0.011, "no true_feet sample at a landing"
        column = 1 if step.foot == "left" else 3
        errors.append(float(np.hypot(rows[k, column] - step.x, rows[k, column + 1] - step.y)))
    a, b = walked.steps[-2], walked.steps[-1]
    centre = (a.position + b.position) / 2.0
    com = walk.com.last()
    final = np.array([com.x, com.y])
    print(f"[G1 on cmd_vel {FORWARD} m/s, then turning {TURN} rad/s, then 0] footsteps {[(s.foot, round(s.x, 3), round(s.y, 3), round(s.t - t0, 2))
                                                          for s in walked.steps]}, landings"
          f" {np.round(errors, 4).tolist()} m, status {status.message!r}, steps_landed {status.value('steps_landed')},"
          f" max_landing_error_m {status.value('max_landing_error_m')}, min_cop_margin_m"
          f" {status.value('min_cop_margin_m')}, feet_in_contact {status.value('feet_in_contact')}, final CoM"
          f" {final.round(4).tolist()} at {math.hypot(com.vx, com.vy):.4f} m/s, cmd_vel_plans"
          f" {mpc.value('cmd_vel_plans')}, plan_status {mpc.value('plan_status')}")

    assert walk.robot.alive() and walk.mpc.alive()
    assert not walk.errors(), walk.errors()[:3]
    assert all(s.value("fell") == "false" for s in walk.statuses() if "fell" in s.values)
    assert int(mpc.value("cmd_vel_rejected_plans")) == 0 and int(mpc.value("cmd_vel_plans")) >= 2
    # Forward a few steps (the command's 0.12 m steps) straight, then turning left by yaw steps (never more
    # than the yaw limit a step), then one closing beside the last.
    assert len(walked) >= 6, walked
    before_turn = [s for s in walked.steps if s.t < t0 + TURN_AT]
    assert before_turn and all(abs(s.yaw) < 1e-6 for s in before_turn), walked
    assert walked.steps[-1].yaw > 0.2 and walked.steps[-1].x > 0.3, walked
    yaws = [s.yaw for s in walked.steps]
    assert all(b - a >= -1e-9 and b - a <= DEFAULTS.cmd_vel_max_step_yaw + 1e-9 for a, b in zip(yaws, yaws[1:])), yaws
    # Every footstep landed within 2 cm of the adapted plan (the real soles, and the body's own verdict).
    assert max(errors) < LANDING_TOLERANCE, errors
    assert float(status.value("max_landing_error_m")) < LANDING_TOLERANCE
    # Stopped on two feet, side by side at the nominal width, the CoM at rest over them.
    assert mpc.value("plan_status") == "finished"
    assert status.value("feet_in_contact") == "left,right"
    heading = np.array([math.cos(b.yaw), math.sin(b.yaw)])
    apart = b.position - a.position
    assert abs(a.yaw - b.yaw) < 1e-6 and abs(float(apart @ heading)) < 1e-6, (a, b)
    assert abs(float(np.linalg.norm(apart)) - DEFAULTS.cmd_vel_step_width) < 1e-6, (a, b)
    assert np.linalg.norm(final - centre) < 0.02, final
    assert math.hypot(com.vx, com.vy) < 0.02
