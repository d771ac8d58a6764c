"""The limit of stepping (issue 13, part 5; issue 20, item 6): the weighted-pair LP (a lower bound), the exact
N-step limit (the hull of both soles in double support: a MILP, HiGHS) and the reach constraints they share with
the MPC."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lipm_mpc_ros.capturability import (EXACT_GAP, CapturabilityError, n_step_push_limit, push_limit,
                                        stepping_push_limit)
from lipm_mpc_ros.exceptions import PlanError
from lipm_mpc_ros.footstep_reach import StepReach, check_reach, reach_rows, violations
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, load_plan, walking_plan
from lipm_mpc_ros.timeline import FootGeometry, Timeline

REPO = Path(__file__).resolve().parents[1]

GEOMETRY = FootGeometry()
OMEGA = float(np.sqrt(9.81 / 0.8))
STRAIGHT = load_plan(REPO / "config" / "plans" / "straight.yaml")
TURNING = load_plan(REPO / "config" / "plans" / "turning.yaml")
PLANS = {"straight": STRAIGHT, "turning": TURNING}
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


# ------------------------------------------------------------------ the exact N-step limit (issue 20, item 6)
def heading(plan: FootstepPlan, time: float, angle: float) -> np.ndarray:
    """``angle`` degrees from the yaw of the footstep last landed at ``time``."""
    yaw = [s for s in plan.steps if s.t <= time][-1].yaw + np.radians(angle)
    return np.array([np.cos(yaw), np.sin(yaw)])


def exact(plan: FootstepPlan, time: float, direction, **kwargs):
    return n_step_push_limit(plan, GEOMETRY, OMEGA, time, np.asarray(direction, dtype=float), StepReach(),
                             lock=kwargs.pop("lock", 0.1), **kwargs)


def fixed_limit_of(plan: FootstepPlan, result, time: float) -> float:
    """The exact fixed-footstep limit (the timeline's hull LP, another code path) of ``plan`` with the
    footsteps of ``result`` where it put them, from the planned walk's DCM."""
    nominal = Timeline.from_plan(plan, GEOMETRY, OMEGA).dcm_reference(np.array([time]))[0]
    walked = moved(plan, result.adjusted, result.positions)
    return push_limit(Timeline.from_plan(walked, GEOMETRY, OMEGA), time, result.direction, nominal_dcm=nominal).limit


@pytest.mark.parametrize("time", [2.1, 5.45, 5.85])
@pytest.mark.parametrize("plan_name", sorted(PLANS))
def test_exact_limit_with_footsteps_that_cannot_move_is_the_fixed_limit(plan_name, time):
    """No footstep free (adjust off, or every footstep locked): the exact N-step limit is the fixed-footstep LP's."""
    plan = PLANS[plan_name]
    for angle in (0.0, 90.0, 225.0, 270.0):
        direction = heading(plan, time, angle)
        fixed = push_limit(Timeline.from_plan(plan, GEOMETRY, OMEGA), time, direction, grid_step=0.05).limit
        for result in (exact(plan, time, direction, adjust=False), exact(plan, time, direction, lock=10.0)):
            assert result.adjusted == ()
            assert result.limit == pytest.approx(fixed, abs=1e-6), (plan_name, time, angle)
            assert result.upper == result.limit == result.fixed_limit


@pytest.mark.parametrize("plan_name", sorted(PLANS))
def test_exact_limit_is_at_least_the_weighted_pair_bound_and_attained(plan_name):
    """In 8 directions at mid single support (5.45 s): exact >= the weighted-pair LP (a lower bound) >= fixed; the
    bracket is closed to EXACT_GAP; its placement keeps the reach and its own exact fixed-footstep limit (the
    timeline's hull LP) is the figure: the limit is attained by a real placement."""
    plan, gains = PLANS[plan_name], []
    for angle in range(0, 360, 45):
        direction = heading(plan, 5.45, angle)
        result = exact(plan, 5.45, direction)
        pair = stepping_push_limit(plan, GEOMETRY, OMEGA, 5.45, direction, StepReach(), lock=0.1)
        assert result.converged and result.limit <= result.upper <= result.limit + EXACT_GAP, angle
        assert result.limit >= pair.limit - 1e-6, angle
        assert pair.fixed_limit == pytest.approx(result.fixed_limit, abs=1e-6)
        walked = moved(plan, result.adjusted, result.positions)
        assert np.all(violations(walked, plan, StepReach(), first=min(result.adjusted)) <= 1e-7), angle
        assert fixed_limit_of(plan, result, 5.45) == pytest.approx(result.limit, abs=1e-6), angle
        gains.append(result.limit - pair.limit)
    assert max(gains) > 0.015  # the hull catches more than the pair somewhere (outwards: see the next test)


def test_issue_20_cases():
    """Issue 20's three cases: the weighted-pair LP gave 0.256 / 0.297 / 0.363 m/s (straight outwards, turning
    outwards, straight diagonal 315°). The exact limit is 0.2774 / 0.3163 / 0.3924 (the issue's either-sole MILP:
    0.278 / 0.321 / 0.394, a little above this upper bound: not this model's). Outwards on the straight plan,
    the placement puts the later footsteps 0.3 m further out, the edge of the adjustment box."""
    cases = {"straight outwards": (STRAIGHT, 270.0, 0.2774, 0.256),
             "turning outwards": (TURNING, 270.0 + 45.0, 0.3163, 0.297),
             "straight 315": (STRAIGHT, 315.0, 0.3924, 0.362)}
    for name, (plan, angle, figure, pair) in cases.items():
        direction = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
        result = exact(plan, 5.45, direction)
        assert result.limit == pytest.approx(figure, abs=5e-4), name
        assert stepping_push_limit(plan, GEOMETRY, OMEGA, 5.45, direction, StepReach(),
                                   lock=0.1).limit == pytest.approx(pair, abs=1e-3), name
    outwards = exact(STRAIGHT, 5.45, (0.0, -1.0))
    later = [k for k, j in enumerate(outwards.adjusted) if j >= 9]
    assert np.allclose(outwards.positions[later, 1] - outwards.planned[later, 1], -0.3, atol=1e-6)


def test_hand_checkable_single_step():
    """Stance on the left sole (0, 0.1) from 1.1 s until the right foot lands at 1.8 s, then the final stance.
    Pushed at 1.45 s rightwards (-y) from the DCM (0.05, 0.08): the single support's share
    ``W_s = 1 - e^{-0.35 ω}`` can bring the ZMP to the left sole's inner edge (y = 0.05), the final stance's share
    ``W_f = e^{-0.35 ω}`` to the outer edge of the right sole. That sole may go to y = 0.1 - max_width = -0.35
    (the adjustment box would allow -0.4): ``Δv = ω (0.08 - 0.05 W_s + 0.40 W_f)`` = 0.5677 m/s. Where planned
    (y = -0.1): ``ω (0.08 - 0.05 W_s + 0.15 W_f)``. The weighted pair keeps half of the final stance's weight on
    each sole: ``ω (0.08 - 0.05 W_s + W_f (0.40 - 0.05) / 2)``, a lower bound."""
    plan = FootstepPlan((Footstep("right", 0.0, -0.1, 0.0, 0.0), Footstep("left", 0.0, 0.1, 0.0, 1.0),
                         Footstep("right", 0.2, -0.1, 0.0, 1.8)))
    nominal = np.array([0.05, 0.08])
    w_final = np.exp(-OMEGA * 0.35)
    w_single = 1.0 - w_final
    result = exact(plan, 1.45, (0.0, -1.0), nominal_dcm=nominal)
    assert result.adjusted == (2,)
    assert result.limit == pytest.approx(OMEGA * (0.08 - 0.05 * w_single + 0.40 * w_final), abs=1e-6)
    assert result.upper == pytest.approx(result.limit, abs=1e-6)
    assert result.positions[0, 1] == pytest.approx(-0.35, abs=1e-6)
    assert result.splits == ((1.8, pytest.approx(1.0, abs=1e-6)),)    # the DCM ends on the moved sole
    assert result.fixed_limit == pytest.approx(OMEGA * (0.08 - 0.05 * w_single + 0.15 * w_final), abs=1e-6)
    pair = stepping_push_limit(plan, GEOMETRY, OMEGA, 1.45, np.array([0.0, -1.0]), StepReach(), nominal_dcm=nominal,
                               lock=0.1)
    assert pair.limit == pytest.approx(OMEGA * (0.08 - 0.05 * w_single + 0.175 * w_final), abs=1e-6)
    assert result.limit > pair.limit + 0.2
    # With a 1 cm margin (tolerance -0.01): the inner edge at y = 0.06, the moved sole's outer edge at -0.39.
    margin = exact(plan, 1.45, (0.0, -1.0), nominal_dcm=nominal, tolerance=-0.01)
    assert margin.limit == pytest.approx(OMEGA * (0.08 - 0.06 * w_single + 0.39 * w_final), abs=1e-6)


def test_no_placement_of_one_free_footstep_beats_the_exact_limit():
    """One free footstep (the last: push at 8.6 s on the straight plan, lock 0.1 s): a 2 cm grid of its positions
    inside the reach, each with the exact fixed-footstep LP (the timeline's hull), never exceeds the upper end, and
    its best is within what 1.4 cm (half the grid's diagonal) can lose of the figure. Two directions: forward-out and
    backward-in."""
    for angle in (300.0, 135.0):
        direction = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
        result = exact(STRAIGHT, 8.6, direction)
        assert result.adjusted == (11,)
        nominal = Timeline.from_plan(STRAIGHT, GEOMETRY, OMEGA).dcm_reference(np.array([8.6]))[0]
        best = 0.0
        centre = STRAIGHT.steps[11].position
        for dx in np.arange(-0.3, 0.3001, 0.02):
            for dy in np.arange(-0.3, 0.3001, 0.02):
                walked = moved(STRAIGHT, [11], [centre + (dx, dy)])
                if violations(walked, STRAIGHT, StepReach(), first=11).max() > 1e-9:
                    continue
                limit = push_limit(Timeline.from_plan(walked, GEOMETRY, OMEGA), 8.6, direction, nominal_dcm=nominal,
                                   grid_step=0.1, settle_time=0.1).limit
                assert limit <= result.upper + 1e-6, (angle, dx, dy)
                best = max(best, limit)
        assert best >= result.limit - 0.01 * np.sqrt(2.0) * OMEGA * np.exp(-OMEGA * 0.4), angle


@pytest.mark.parametrize("plan_name", sorted(PLANS))
def test_no_other_placement_beats_the_exact_limit(plan_name):
    """Placements within reach (the reach is convex: random convex combinations of the plan and of the exact
    limit's placements in 8 directions), each with the exact fixed-footstep LP, never beat the upper end of any
    direction's bracket."""
    plan = PLANS[plan_name]
    rng = np.random.default_rng(20)
    results = [exact(plan, 5.45, heading(plan, 5.45, angle)) for angle in range(0, 360, 45)]
    corners = np.array([results[0].planned] + [r.positions for r in results])
    nominal = Timeline.from_plan(plan, GEOMETRY, OMEGA).dcm_reference(np.array([5.45]))[0]
    for result in results:
        for _ in range(8):
            positions = np.einsum("k,kij->ij", rng.dirichlet(np.full(len(corners), 0.3)), corners)
            walked = moved(plan, result.adjusted, positions)
            assert np.all(violations(walked, plan, StepReach(), first=min(result.adjusted)) <= 1e-7)
            limit = push_limit(Timeline.from_plan(walked, GEOMETRY, OMEGA), 5.45, result.direction,
                               nominal_dcm=nominal, grid_step=0.1, settle_time=0.1).limit
            assert limit <= result.upper + 1e-6, (result.direction.tolist(), positions.tolist())


def test_exact_limit_of_a_state_that_is_not_capturable_raises():
    with pytest.raises(CapturabilityError, match="not capturable"):
        exact(STRAIGHT, 5.45, (0.0, 1.0), nominal_dcm=np.array([5.0, 5.0]))
