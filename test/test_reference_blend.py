"""``reference_blend``: the MPC plans from its own reference pulled towards the estimate (issue 23).

The controller (:class:`~lipm_mpc_ros.controller.WalkingController`) keeps the state it planned from and the jerk
it answered; with ``reference_blend`` > 0 the next tick plans from that reference advanced by the jerk, pulled
towards the estimated position and velocity by ``1 - exp(-rate dt)``, the acceleration the reference's. Off (the
default) it plans from the estimate, as before.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from lipm_mpc_ros.controller import WalkingController, pull_towards
from lipm_mpc_ros.exceptions import SettingsError
from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.model import ExactRobot, integrate
from lipm_mpc_ros.settings import ControllerSettings

DT = 0.01
PLAN = walking_plan(steps=3, step_length=0.2, step_width=0.2)
START = (PLAN.steps[0].position + PLAN.steps[1].position) / 2.0


def controller(**values) -> WalkingController:
    c = WalkingController(ControllerSettings(solver_time_budget=10.0, **values))
    c.set_plan(PLAN)
    return c


def state(com=(0.0, 0.0), velocity=(0.0, 0.0), acceleration=(0.0, 0.0)) -> np.ndarray:
    return np.array([com, velocity, acceleration], dtype=float)


def test_off_by_default_the_mpc_plans_from_the_estimate():
    c = controller()
    assert c.settings.reference_blend == 0.0
    c.solve(0.0, state())
    measured = state((0.01, 0.002), (0.05, 0.0), (0.3, 0.0))
    np.testing.assert_array_equal(c.planning_state(DT, measured), measured)
    c.solve(DT, measured)
    np.testing.assert_array_equal(c.planned, measured)


def test_on_the_mpc_plans_from_its_reference_pulled_towards_the_estimate():
    rate = 5.0
    c = controller(reference_blend=rate)
    first = state((0.001, 0.0), (0.0, 0.01), (0.1, 0.0))
    answer = c.solve(0.0, first)
    start = first.copy()
    start[2] = 0.0
    np.testing.assert_array_equal(c.planned, start)  # no reference yet: the estimate, its ZMP under its CoM
    reference = integrate(start, answer.jerk, DT)
    np.testing.assert_allclose(c.reference_at(DT), reference, rtol=0, atol=1e-15)
    measured = state((0.02, -0.01), (0.2, 0.1), (5.0, 5.0))
    pull = 1.0 - math.exp(-rate * DT)
    planned = c.planning_state(DT, measured)
    np.testing.assert_allclose(planned[:2], reference[:2] + pull * (measured[:2] - reference[:2]), atol=1e-15)
    np.testing.assert_array_equal(planned[2], reference[2])  # the acceleration stays the reference's
    # The solution is the MPC's from that state: the same as a controller without the blend fed it.
    blended = c.solve(DT, measured)
    plain = controller()
    plain.solve(0.0, start)
    np.testing.assert_allclose(blended.jerk, plain.solve(DT, planned).jerk, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(c.planned, planned)


def test_the_pull_follows_the_time_elapsed():
    c = controller(reference_blend=20.0)
    answer = c.solve(0.0, state())
    measured = state((0.05, 0.0))
    for elapsed in (0.01, 0.03):
        reference = integrate(state(), answer.jerk, elapsed)
        expected = pull_towards(reference, measured, 1.0 - math.exp(-20.0 * elapsed))
        np.testing.assert_allclose(c.planning_state(elapsed, measured), expected, atol=1e-15)


def test_without_a_reference_to_predict_from_it_plans_from_the_estimate():
    """After a gap beyond state_timeout, a clock gone back, or forget_state: the estimate itself."""
    measured = state((0.03, 0.01), (0.1, 0.0))
    for case in ("gap", "back", "forgotten"):
        c = controller(reference_blend=5.0, state_timeout=0.1)
        c.solve(1.0, state())
        if case == "forgotten":
            c.forget_state()
        t = {"gap": 1.2, "back": 0.9, "forgotten": 1.01}[case]
        assert c.reference_at(t) is None, case
        np.testing.assert_array_equal(c.planning_state(t, measured), measured)  # (its acceleration is 0)


def test_switched_off_while_walking_the_next_tick_plans_from_the_estimate():
    c = controller(reference_blend=5.0)
    c.solve(0.0, state())
    c.update_settings(ControllerSettings(solver_time_budget=10.0, reference_blend=0.0))
    measured = state((0.01, 0.0))
    np.testing.assert_array_equal(c.planning_state(DT, measured), measured)


def test_on_a_robot_that_realizes_its_jerk_the_blend_changes_nothing():
    """The LIPM robot is the MPC's own pendulum: its state is the reference, whatever the rate."""
    walks = []
    for rate in (0.0, 5.0):
        c, robot = controller(reference_blend=rate), ExactRobot(START, PLAN.steps[0].t)
        t, jerks = PLAN.steps[0].t, []
        for _ in range(300):
            robot.advance(t)
            jerk = c.solve(t, robot.state).jerk
            robot.command(t, jerk)
            jerks.append(jerk)
            t += DT
        walks.append(np.array(jerks))
    np.testing.assert_allclose(walks[1], walks[0], rtol=0, atol=1e-6)


def test_a_measurement_offset_reaches_the_mpc_at_the_blend_rate():
    """Held 1 cm off its reference, the measured CoM pulls the planned state 1 - exp(-rate t) of the way."""
    rate = 5.0
    c = controller(reference_blend=rate)
    robot = ExactRobot(START, PLAN.steps[0].t)
    t = PLAN.steps[0].t
    c.solve(t, robot.state)
    gaps = []
    for _ in range(20):
        t += DT
        reference = c.reference_at(t)
        measured = reference.copy()
        measured[0, 1] += 0.01
        gaps.append(c.planning_state(t, measured)[0, 1] - reference[0, 1])
        c.solve(t, measured)
    np.testing.assert_allclose(gaps, 0.01 * (1.0 - math.exp(-rate * DT)), rtol=1e-9)


@pytest.mark.parametrize("value", [-1.0, 2000.0])
def test_the_rate_is_checked(value):
    with pytest.raises(SettingsError, match="reference_blend"):
        WalkingController(ControllerSettings(reference_blend=value))
