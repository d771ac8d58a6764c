"""The limit of stepping (issue 13, part 5): the N-step LP and the reach constraints it shares with the MPC."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lipm_mpc_ros.capturability import push_limit, stepping_push_limit
from lipm_mpc_ros.exceptions import PlanError
from lipm_mpc_ros.footstep_reach import StepReach, check_reach, reach_rows, violations
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, load_plan, walking_plan
from lipm_mpc_ros.timeline import FootGeometry, Timeline

REPO = Path(__file__).resolve().parents[1]

GEOMETRY = FootGeometry()
OMEGA = float(np.sqrt(9.81 / 0.8))
STRAIGHT = load_plan(REPO / "config" / "plans" / "straight.yaml")
DIRECTIONS = {"outwards": (0.0, -1.0), "inwards": (0.0, 1.0), "forward": (1.0, 0.0)}


def moved(plan: FootstepPlan, indices, positions) -> FootstepPlan:
    steps = list(plan.steps)
    for j, (x, y) in zip(indices, positions):
        s = steps[j]
        steps[j] = Footstep(s.foot, float(x), float(y), s.yaw, s.t)
    return FootstepPlan(tuple(steps))


@pytest.mark.parametrize("time", [2.1, 5.45, 5.85])
@pytest.mark.parametrize("name", sorted(DIRECTIONS))
def test_fixed_footsteps_give_the_exact_fixed_limit(time, name):
    """With no footstep free, the stepping LP is today's exact fixed-footstep LP."""
    direction = np.array(DIRECTIONS[name])
    exact = push_limit(Timeline.from_plan(STRAIGHT, GEOMETRY, OMEGA), time, direction).limit
    result = stepping_push_limit(STRAIGHT, GEOMETRY, OMEGA, time, direction, StepReach(), adjust=False)
    assert result.adjusted == ()
    assert result.limit == pytest.approx(exact, abs=1e-6)
    assert result.fixed_limit == pytest.approx(exact, abs=1e-6)


@pytest.mark.parametrize("name", sorted(DIRECTIONS))
def test_the_placement_found_is_real(name):
    """The LP's placement keeps the reach, and the exact fixed-footstep limit of the plan it gives is at least the
    stepping figure (the weighted-pair double support is inside the hull: the figure is a lower bound)."""
    direction = np.array(DIRECTIONS[name])
    result = stepping_push_limit(STRAIGHT, GEOMETRY, OMEGA, 5.45, direction, StepReach())
    assert result.limit >= result.fixed_limit - 1e-9
    walked = moved(STRAIGHT, result.adjusted, result.positions)
    assert np.all(violations(walked, STRAIGHT, StepReach(), first=min(result.adjusted)) <= 1e-7)
    nominal = Timeline.from_plan(STRAIGHT, GEOMETRY, OMEGA).dcm_reference(np.array([5.45]))[0]
    exact = push_limit(Timeline.from_plan(walked, GEOMETRY, OMEGA), 5.45, direction, nominal_dcm=nominal).limit
    assert exact >= result.limit - 1e-6


def test_stepping_gains_where_the_next_foot_can_go():
    """Straight plan, mid single support on the right foot (5.45 s): inwards and forward the next footsteps catch
    far more than the fixed plan (the issue's independent LP: about 0.46 and 0.60 m/s against 0.21 and 0.38);
    outwards the next foot may not cross, so it gains little."""
    limits = {name: stepping_push_limit(STRAIGHT, GEOMETRY, OMEGA, 5.45, np.array(d), StepReach())
              for name, d in DIRECTIONS.items()}
    assert limits["inwards"].limit >= 2.0 * limits["inwards"].fixed_limit
    assert limits["forward"].limit >= 1.4 * limits["forward"].fixed_limit
    assert limits["inwards"].limit == pytest.approx(0.46, abs=0.02)
    assert limits["forward"].limit == pytest.approx(0.60, abs=0.02)
    assert limits["outwards"].fixed_limit < limits["outwards"].limit < 1.5 * limits["outwards"].fixed_limit


def test_a_locked_or_landed_footstep_does_not_move():
    """Footsteps landing before time + lock are fixed: with a lock past the last touchdown the figure is the fixed one."""
    result = stepping_push_limit(STRAIGHT, GEOMETRY, OMEGA, 5.45, np.array([0.0, 1.0]), StepReach(), lock=10.0)
    assert result.adjusted == ()
    assert result.limit == pytest.approx(result.fixed_limit)
    result = stepping_push_limit(STRAIGHT, GEOMETRY, OMEGA, 5.45, np.array([0.0, 1.0]), StepReach())
    assert min(result.adjusted) == 7 and all(STRAIGHT.steps[j].t > 5.45 for j in result.adjusted)


def test_check_reach_rejects_crossing_and_overreach():
    check_reach(STRAIGHT, StepReach())
    crossing = walking_plan(steps=6, lateral_step=0.35)
    with pytest.raises(PlanError, match="min_step_width"):
        check_reach(crossing, StepReach())
    with pytest.raises(PlanError, match="step_reach_length"):
        check_reach(STRAIGHT, StepReach(reach_length=0.1))
    with pytest.raises(PlanError, match="max_step_width"):
        check_reach(STRAIGHT, StepReach(max_width=0.15))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)), min_size=3, max_size=3),
       st.floats(-0.6, 0.6))
def test_reach_rows_agree_with_check_reach(offsets, turn):
    """The LP/QP rows and the plan check say the same thing about a placement (turning plans: rows in yaw frames)."""
    plan = walking_plan(steps=6, turn_per_step=turn)
    indices = [3, 4, 5]
    positions = [plan.steps[j].position + np.array(o) for j, o in zip(indices, offsets)]
    walked = moved(plan, indices, positions)
    A, b = reach_rows(plan, indices, StepReach())
    inside_rows = bool(np.all(A @ np.concatenate(positions) <= b + 1e-9))
    box_ok = all(np.max(np.abs(np.array(o) @ np.array([[np.cos(plan.steps[j].yaw), -np.sin(plan.steps[j].yaw)],
                                                        [np.sin(plan.steps[j].yaw), np.cos(plan.steps[j].yaw)]])))
                 <= 0.3 + 1e-9 for j, o in zip(indices, offsets))
    try:
        check_reach(walked, StepReach(), first=3)
        reach_ok = True
    except PlanError:
        reach_ok = False
    assert inside_rows == (reach_ok and box_ok)
    assert (np.max(violations(walked, plan, StepReach(), first=3)) <= 1e-9) == inside_rows
