"""Reactive stepping at topic level (issue 13): the nodes as processes catch a push the fixed footsteps cannot.

Both nodes run as processes on the lockstep clock (the fake robot owns
simulated time, so what happens does not depend on the machine's load). The
straight plan (``config/plans/straight.yaml``) is published through the
harness; the simulation is paused before the push, the push (a CoM velocity
change of :data:`PUSH` m/s, inwards, +y) is sent stamped at the mid single
support of :data:`PUSH_TIME` s after the plan's start, and the walk runs on.
The push is above the fixed-footstep limit (the capturability LP, checked
here) and below the limit of stepping (the MPC with stepping survives up to
~0.45 m/s inwards in ``bench push``).

* With ``step_adjustment:=true`` on the mpc node: the node publishes an
  ``adapted_footstep_plan`` with a footstep moved by more than
  :data:`MOVED` m; the fake robot's physical feet, which follow the swing
  the node commands on ``walking_trajectory``, land there; the walk
  completes: the CoM ends at rest within 2 cm of the final stance of the
  adapted plan; the true ZMP stays inside the
  robot's true support polygon within 1 mm (its ``fake_robot: balance``
  status never ERROR, its ``max_zmp_violation_m``; and every ``true_zmp``
  sample against the polygons of the adapted plan, the steps taken), while
  it leaves the *planned* polygons by centimetres (the moved foot carried it).
* The same push with stepping off is lost: the fake robot reports its ZMP
  outside its polygon (ERROR, ``max_zmp_violation_m`` > 1 mm), from the
  push's step on. That walk is stopped there.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Path as PathMsg
from ros_harness import (
    ERROR,
    PLAN_QOS,
    ROBOT_STATUS,
    SIM_TIMEOUT_FACTOR,
    SIM_TIMEOUT_MARGIN,
    WORLD,
    check_jerks_finite,
    format_figures,
    pause_at,
    publish_walk,
    resume,
    start_walk_nodes,
    wait_until_ros_time,
    walk_figures,
)

from lipm_mpc_ros.capturability import push_limit
from lipm_mpc_ros.footsteps import FootstepPlan, load_plan
from lipm_mpc_ros.ros.messages import path_to_plan
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.timeline import FootGeometry, Timeline

pytestmark = pytest.mark.ros

STRAIGHT = Path(__file__).resolve().parents[1] / "config" / "plans" / "straight.yaml"
DEFAULTS = ControllerSettings()
PERIOD = DEFAULTS.control_period
#: The push: CoM velocity change (m/s), inwards (+y, towards the swing foot), and when (s after the plan's start:
#: the mid single support before the left foot lands at 5.8 s, as in ``bench push``).
PUSH = (0.0, 0.35)
PUSH_TIME = 5.45
#: The simulation is paused this long (s) before the push while the push is sent.
PAUSE_BEFORE = 0.5
#: A footstep of the adapted plan moved by more than this (m) from the plan published.
MOVED = 0.05
#: Largest distance (m) of the true ZMP outside the true support polygon in a walk that survived.
VIOLATION_TOLERANCE = 1e-3


def straight_plan() -> FootstepPlan:
    return load_plan(STRAIGHT)


def geometry() -> FootGeometry:
    return FootGeometry(DEFAULTS.foot_length, DEFAULTS.foot_width, DEFAULTS.double_support_duration)


def omega() -> float:
    return math.sqrt(DEFAULTS.gravity / DEFAULTS.com_height)


def pushed_walk(ros, step_adjustment: bool, stop_at_fall: bool = False):
    """Walk the straight plan, pushed by :data:`PUSH` at :data:`PUSH_TIME`; (setup, absolute plan, the walk's
    adapted plans received, end time). With ``stop_at_fall``, return once the robot reports its ZMP more than
    :data:`VIOLATION_TOLERANCE` outside its polygon."""
    setup = start_walk_nodes(ros, {"step_adjustment": step_adjustment}, record_true_zmp=True)
    adapted = ros.node.record("adapted_footstep_plan", PathMsg, PLAN_QOS)
    push_publisher = ros.node.publisher("push", Vector3Stamped)  # the one publish_push uses
    ros.node.wait_for_subscribers(push_publisher, 1, 30.0, processes=ros.processes)
    absolute = publish_walk(ros, straight_plan(), delay=0.5, diagnostics=setup.diagnostics)
    t0 = absolute.steps[0].t
    t_push = t0 + PUSH_TIME
    pause_at(ros, setup.diagnostics, t_push - PAUSE_BEFORE)
    ros.node.publish_push(*PUSH, at=t_push)
    ros.wait_for(lambda: "pushed" in setup.robot.output(), 30.0, "the robot got the push (for its stamp)")
    resume(ros)
    t_end = absolute.last_touchdown + 3.0
    if stop_at_fall:
        since = time.monotonic()

        def fallen_or_ended() -> bool:
            return ros.node.now() >= t_end or any(
                s.level == ERROR and s.number("max_zmp_violation_m") > VIOLATION_TOLERANCE
                for s in setup.diagnostics.of(ROBOT_STATUS, since))

        ros.wait_for(fallen_or_ended, (t_end - t_push) * SIM_TIMEOUT_FACTOR + SIM_TIMEOUT_MARGIN,
                     "a fall or the walk's end")
        t_end = min(t_end, ros.node.now())
    else:
        wait_until_ros_time(ros, t_end)
    plans = [path_to_plan(m, WORLD, "left", "right", 1000) for m in adapted.snapshot()[0]]
    # (Those of the walk: not the initial stance that publish_walk sends first to confirm the link.)
    return setup, absolute, [p for p in plans if p is not None and len(p) == len(absolute)], t_end


def largest_move(adapted: FootstepPlan, planned: FootstepPlan) -> tuple[float, int]:
    """Largest distance (m) of a footstep of ``adapted`` from the same footstep of ``planned``, and its index."""
    timing = [(a.foot, round(a.t, 6)) for a in adapted.steps]
    assert timing == [(p.foot, round(p.t, 6)) for p in planned.steps], "the adapted plan must keep feet and times"
    moves = np.linalg.norm([a.position - p.position for a, p in zip(adapted.steps, planned.steps)], axis=1)
    return float(moves.max()), int(moves.argmax())


def zmp_outside(samples, timeline: Timeline) -> float:
    """Worst signed distance (m, > 0 outside) of the ``true_zmp`` samples to ``timeline``'s polygons at their stamps."""
    return max(timeline.support_polygon(s.stamp).signed_distance(np.array([s.x, s.y])) for s in samples)


def test_the_push_is_beyond_the_fixed_footsteps():
    """Precondition of the topic-level tests: no ZMP path on the planned footsteps catches :data:`PUSH`."""
    plan = straight_plan()
    line = Timeline.from_plan(plan, geometry(), omega())
    limit = push_limit(line, plan.steps[0].t + PUSH_TIME, np.array(PUSH)).limit
    assert limit < 0.8 * np.linalg.norm(PUSH), limit


def test_stepping_on_the_nodes_catch_the_push_on_the_adapted_plan(ros):
    setup, absolute, plans, t_end = pushed_walk(ros, step_adjustment=True)
    t0 = absolute.steps[0].t
    figures = walk_figures(setup, absolute, t0, t_end, PERIOD)
    assert plans, "no adapted_footstep_plan received"
    walked = plans[-1]
    move, index = largest_move(walked, absolute)
    figures.update({"adapted_plans": len(plans), "largest_move_m": move, "moved_footstep": index,
                    "final_error_adapted_m": float(np.linalg.norm(np.array(figures["final_com"]) -
                                                                  walked.final_stance_center))})
    samples = [s for s in setup.true_zmp.snapshot()[0] if t0 <= s.stamp <= t_end]
    assert len(samples) > (t_end - t0) / PERIOD * 0.9, f"{len(samples)} true_zmp samples"
    figures["true_zmp_outside_adapted_m"] = zmp_outside(samples, Timeline.from_plan(walked, geometry(), omega()))
    figures["true_zmp_outside_planned_m"] = zmp_outside(samples, Timeline.from_plan(absolute, geometry(), omega()))
    print(format_figures(f"stepping on, pushed {PUSH} m/s at {PUSH_TIME} s", figures))

    assert setup.mpc.alive() and setup.robot.alive()
    check_jerks_finite(setup.jerk)
    # The node moved a footstep (the next one to land after the push), and the plan walked says so.
    assert move > MOVED, f"largest footstep move {move:.4f} m"
    assert absolute.steps[index].t > t0 + PUSH_TIME, "a footstep that had landed before the push moved"
    # The fake robot's own verdict on its true polygon (the steps taken): never outside.
    assert figures["robot_errors"] == 0, figures["robot_error_messages"]
    assert figures["max_zmp_violation_m"] <= VIOLATION_TOLERANCE, figures
    assert figures["foot_jumps"] == 0, figures  # no foot teleported (the robot's physical feet)
    # The same from its true_zmp stream, against the adapted plan's polygons; the planned ones would not hold it.
    assert figures["true_zmp_outside_adapted_m"] <= VIOLATION_TOLERANCE, figures
    assert figures["true_zmp_outside_planned_m"] > 0.01, figures
    # The CoM at rest over the final stance of the adapted plan.
    assert figures["final_error_adapted_m"] < 0.02, figures["final_com"]
    assert figures["final_speed_mps"] < 0.01, figures


def test_stepping_off_the_same_push_is_lost(ros):
    setup, absolute, plans, _ = pushed_walk(ros, step_adjustment=False, stop_at_fall=True)
    t0 = absolute.steps[0].t
    robot = [s for s in setup.diagnostics.of(ROBOT_STATUS) if s.stamp >= t0]
    errors = [s for s in robot if s.level == ERROR]
    worst = max((s.number("max_zmp_violation_m") for s in robot if "max_zmp_violation_m" in s.values), default=0.0)
    moves = [largest_move(p, absolute)[0] for p in plans]
    print(f"[stepping off, pushed {PUSH} m/s at {PUSH_TIME} s] robot errors {len(errors)}"
          f" (first at {errors[0].stamp - t0 if errors else math.nan:.2f} s: {errors[0].message if errors else '-'}),"
          f" max_zmp_violation_m {worst:.4g}, adapted plans {len(plans)}, largest move {max(moves, default=0.0):.4g} m")
    assert setup.mpc.alive() and setup.robot.alive()
    assert plans, "no adapted_footstep_plan of the walk received"
    assert max(moves) <= 1e-3, "stepping off: no footstep may move"
    assert errors, "the fake robot never reported its ZMP outside its polygon"
    assert errors[0].stamp >= t0 + PUSH_TIME - 1e-6 and "fell" in errors[0].message
    assert worst > VIOLATION_TOLERANCE
