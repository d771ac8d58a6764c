"""``dcm_handover``: the DCM error the support polygon cannot hold goes to the MPC's reference at once (issue 21).

With ``reference_blend`` on, the MPC plans from its own reference pulled towards the estimate: a push reaches it
only at the blend's rate, and the stepping MPC moves the swinging foot's footstep late. The part of the DCM error
beyond the room the support polygon leaves the ZMP grows whatever a stabilizer does; the controller
(:meth:`~lipm_mpc_ros.controller.WalkingController.dcm_excess`) moves it into the reference in the tick it is
measured, in the core, so the mpc node and the offline body loop both do it.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import lipm_mpc_ros.timeline as timeline_module
from lipm_mpc_ros.controller import WalkingController, pull_towards, reference_pull
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, walking_plan
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.support_polygon import sole
from lipm_mpc_ros.timeline import Timeline

DT = 0.01
PLAN = walking_plan(steps=3, step_length=0.2, step_width=0.2)
ON = dict(reference_blend=5.0, step_adjustment=True, dcm_handover=1.0)


def controller(**values) -> WalkingController:
    c = WalkingController(ControllerSettings(solver_time_budget=10.0, **values))
    c.set_plan(PLAN)
    return c


def single_support() -> tuple[float, np.ndarray]:
    """A time (s) in the single support on the plan's second sole, and that sole's centre (m)."""
    s = ControllerSettings()
    steps = PLAN.steps
    return (steps[1].t + s.double_support_duration + steps[2].t) / 2.0, steps[1].position.copy()


def at_rest_over(point: np.ndarray) -> np.ndarray:
    return np.array([point, [0.0, 0.0], [0.0, 0.0]], dtype=float)


def pushed(point: np.ndarray, velocity) -> np.ndarray:
    state = at_rest_over(point)
    state[1] = velocity
    return state


def test_the_error_beyond_the_soles_room_is_handed_over_along_the_heading():
    c = controller(**ON)
    t, centre = single_support()
    s, w = c.settings, c.model.omega
    room = s.foot_length / 2.0 + s.dcm_handover_deadband  # from the sole's centre forward (yaw 0)
    reference = at_rest_over(centre)
    e = 0.5 / w
    assert e > room
    np.testing.assert_allclose(c.dcm_excess(t, reference, pushed(centre, (0.5, 0.0))), [e - room, 0.0], atol=1e-12)
    # Within the room: nothing (the ZMP can hold it).
    small = room * w * 0.9
    assert not c.dcm_excess(t, reference, pushed(centre, (small, 0.0))).any()
    # Across the heading: dcm_handover_lateral's share only.
    side_room = s.foot_width / 2.0 + s.dcm_handover_deadband
    e_side = 0.3 / w
    assert e_side > side_room
    assert not c.dcm_excess(t, reference, pushed(centre, (0.0, 0.3))).any()
    across = controller(**{**ON, "dcm_handover": 0.0, "dcm_handover_lateral": 0.5})
    np.testing.assert_allclose(across.dcm_excess(t, reference, pushed(centre, (0.0, 0.3))),
                               [0.0, 0.5 * (e_side - side_room)], atol=1e-12)


def test_the_heading_is_the_stance_soles():
    """The plan turned 90° (walking along y): a forward (x) error is across the sole, a y error along it."""
    plan = FootstepPlan(tuple(Footstep(st.foot, -st.y, st.x, st.yaw + math.pi / 2.0, st.t) for st in PLAN.steps))
    c = WalkingController(ControllerSettings(solver_time_budget=10.0, **ON))
    c.set_plan(plan)
    t, _ = single_support()
    centre = plan.steps[1].position
    reference = at_rest_over(centre)
    s, w = c.settings, c.model.omega
    assert not c.dcm_excess(t, reference, pushed(centre, (0.3, 0.0))).any()  # across the turned sole
    np.testing.assert_allclose(c.dcm_excess(t, reference, pushed(centre, (0.0, 0.5))),
                               [0.0, 0.5 / w - (s.foot_length / 2.0 + s.dcm_handover_deadband)], atol=1e-12)


@pytest.mark.parametrize("values", [
    {"dcm_handover": 0.0},            # off (the default)
    {"step_adjustment": False},       # fixed footsteps: the MPC cannot step
    {"reference_blend": 0.0},         # no reference: the MPC plans from the estimate itself
])
def test_nothing_is_handed_over_when_off_or_when_the_mpc_cannot_use_it(values):
    c = controller(**{**ON, **values})
    t, centre = single_support()
    assert not c.dcm_excess(t, at_rest_over(centre), pushed(centre, (0.8, 0.0))).any()


def test_nothing_is_handed_over_while_the_references_zmp_is_outside_the_support():
    c = controller(**ON)
    t, centre = single_support()
    elsewhere = at_rest_over(centre + np.array([0.0, -0.2]))  # over the other foot, in the air
    assert not c.dcm_excess(t, elsewhere, pushed(centre, (0.8, 0.0))).any()


def test_the_mpc_plans_from_the_reference_with_the_excess_and_unpulled_along_it():
    """The reference's velocity moves by omega × the excess, its position does not; across the heading (no share)
    it is pulled towards the estimate as without the handover; the ticks are counted."""
    c = controller(**ON)
    t, centre = single_support()
    w = c.model.omega
    reference = at_rest_over(centre)
    c.take_over(t - DT, reference)
    ahead = c.reference_at(t)
    measured = pushed(centre + np.array([0.002, 0.003]), (0.5, 0.05))
    excess = c.dcm_excess(t, ahead, measured)
    assert excess[0] > 0.0 and excess[1] == 0.0
    planned = c.planning_state(t, measured)
    assert c.handovers == 1
    assert planned[1, 0] == pytest.approx(ahead[1, 0] + w * excess[0], rel=1e-12)
    assert planned[0, 0] == pytest.approx(ahead[0, 0], abs=1e-15)  # along: not pulled
    pulled = pull_towards(ahead, measured, reference_pull(5.0, DT))
    assert planned[0, 1] == pytest.approx(pulled[0, 1], abs=1e-15)  # across: pulled
    assert planned[1, 1] == pytest.approx(pulled[1, 1], abs=1e-15)
    np.testing.assert_array_equal(planned[2], ahead[2])
    # Off: the plain pull.
    off = controller(**{**ON, "dcm_handover": 0.0})
    off.take_over(t - DT, reference)
    np.testing.assert_allclose(off.planning_state(t, measured), pulled, atol=1e-15)
    assert off.handovers == 0


def moved() -> tuple[WalkingController, float]:
    """A controller whose stepping MPC moved footsteps (its first tick plans from a 0.8 m/s push), and that time."""
    c = controller(**ON)
    t, centre = single_support()
    c.solve(t, pushed(centre, (0.8, 0.3)))
    assert c.adapted_plan is not c.plan
    assert np.abs(c.adapted_plan.values[:, :2] - c.plan.values[:, :2]).max() > 0.01
    return c, t


def test_the_room_is_measured_in_the_adapted_plans_polygon_and_the_walked_plans_heading():
    """At every time of the plan, phase changes included, the handover's polygon is the one a timeline of the plan
    as adapted has there, and its heading that timeline's."""
    c, _ = moved()
    adapted = Timeline.from_plan(c.adapted_plan, c.geometry(), c.model.omega)
    times = np.concatenate([np.arange(0.0, PLAN.last_touchdown + 1.0, 0.005), adapted.phase_starts[1:]])
    for t in times:
        expected = adapted.support_polygon(t)
        got = c._adapted_support(t)
        np.testing.assert_array_equal(got.normals, expected.normals)
        np.testing.assert_array_equal(got.offsets, expected.offsets)
        rotation, _ = c._handover_axes(t)
        assert math.atan2(rotation[1, 0], rotation[0, 0]) == pytest.approx(adapted.support_yaw(t), abs=1e-15)


def test_a_tick_whose_footsteps_moved_builds_no_timeline(monkeypatch):
    """The handover reads one polygon of the adapted plan: no ``Timeline.from_plan`` of it (1.1 ms) on the ticks
    after a footstep moved, and that polygon is built once per adapted plan and phase."""
    c, t = moved()
    built = []
    monkeypatch.setattr(Timeline, "from_plan", classmethod(lambda cls, *a: built.append(a)))
    soles = []
    monkeypatch.setattr(timeline_module, "sole", lambda *a: soles.append(a) or sole(*a))
    centre = PLAN.steps[1].position
    for _ in range(3):
        assert c.dcm_excess(t, at_rest_over(centre), pushed(centre, (0.8, 0.0))).any()
    assert not built
    assert len(soles) == 1  # single support: one sole, built once for the three ticks


def test_a_handover_runs_the_stepping_qp_though_the_fixed_plan_keeps_its_margin():
    """A handover says the stance cannot hold the measured DCM error: the stepping QP runs that tick
    (:meth:`~lipm_mpc_ros.stepping_mpc.SteppingMpc.request_step`), though the fixed-footstep plan of the reference as
    handed over keeps its whole margin (it judges the reference, which the measurement reaches gradually). Walking
    backward, G1 pushed 0.45 m/s against the walk moved its catch step only at the lock, 0.1 s before touchdown, and
    fell; requested, it moves from 0.05 s after the push on and the body walks on (docs/humanoid_body.md)."""
    t, centre = single_support()
    reference = at_rest_over(centre)
    measured = pushed(centre, (0.5, 0.0))
    c = controller(**ON)
    c.take_over(t - DT, reference)
    assert c.dcm_excess(t, c.reference_at(t), measured)[0] > 0.0
    solution = c.solve(t, measured)
    assert c.handovers == 1
    assert "stepping" in solution.source and c.solver.max_adjustment > 0.01
    assert not c.solver.step_requested  # consumed by that solve
    # The same tick unrequested: the fixed plan from the same planning state keeps its margin and moves nothing.
    unrequested = controller(**ON)
    unrequested.take_over(t - DT, reference)
    state = unrequested.planning_state(t, measured)
    np.testing.assert_array_equal(state, c.planned)
    unrequested.solver.step_requested = False
    fixed = unrequested.solver.solve(t, state, unrequested.timeline)
    assert "stepping" not in fixed.source and fixed.margin >= unrequested.settings.zmp_margin - 1e-12
    assert unrequested.solver.max_adjustment == 0.0
    # Within the room: no handover, no request, the fixed plan.
    within = controller(**ON)
    within.take_over(t - DT, reference)
    solution = within.solve(t, pushed(centre, (0.3, 0.0)))
    assert within.handovers == 0 and "stepping" not in solution.source and within.solver.max_adjustment == 0.0
