"""Closed-loop walks of the simulated robot: random plans, model errors, long walks, pushes."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, walking_plan
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk

# A generous wall-time budget keeps these runs deterministic on a loaded machine;
# the budget itself is tested below.
SETTINGS = ControllerSettings(solver_time_budget=1.0)


@st.composite
def random_plans(draw):
    """Feasible plans: step lengths within ±0.3 m, widths 0.15-0.3 m, yaw changes
    within ±0.3 rad, step durations 0.5-1.2 s."""
    n = draw(st.integers(2, 6))
    width = draw(st.floats(0.15, 0.3))
    heading, x, y, t = 0.0, 0.0, 0.0, 1.0
    steps = [Footstep("right", 0.0, -width / 2, 0.0, 0.0), Footstep("left", 0.0, width / 2, 0.0, t)]
    for k in range(1, n + 1):
        foot = "right" if k % 2 else "left"
        length = draw(st.floats(-0.3, 0.3))
        heading += draw(st.floats(-0.3, 0.3))
        t += draw(st.floats(0.5, 1.2))
        x += length * math.cos(heading)
        y += length * math.sin(heading)
        side = width / 2 if foot == "left" else -width / 2
        steps.append(Footstep(foot, x - side * math.sin(heading), y + side * math.cos(heading), heading, t))
    return FootstepPlan(tuple(steps))


def check_walk(result):
    assert result.completed, result.summary()
    assert result.max_zmp_violation <= 1e-3, result.summary()
    assert result.max_com_deviation <= 0.1  # bounded: never far outside the footprints


# derandomize: CI draws the same examples every run (a failure is a regression,
# not a lucky draw); a 400-example random run found the case pinned below.
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(plan=random_plans(), height_error=st.sampled_from([-0.1, 0.0, 0.1]))
def test_random_feasible_plans_complete_inside_the_support_polygon(plan, height_error):
    robot = RobotOptions(com_height=SETTINGS.com_height * (1 + height_error))
    check_walk(simulate_walk(plan, SETTINGS, robot))


def test_known_height_error_counterexample():
    """The one plan of 400 random ones (x 3 height errors) whose true ZMP left the sole by more than 1 mm.

    It was 1.6 mm outside at a lift-off until the ZMP was constrained exactly at phase changes (issue 11).
    """
    feet = [("right", 0.0, -0.146297, 0.0, 0.0), ("left", 0.0, 0.146297, 0.0, 1.0),
            ("right", 0.000696, -0.146295, 0.004758, 1.5), ("left", 0.027462, 0.143696, -0.188832, 2.6),
            ("right", -0.027462, -0.143696, -0.188832, 3.1), ("left", -0.026194, 0.152264, -0.156966, 3.6),
            ("right", -0.071933, -0.136733, -0.156966, 4.493455), ("left", 0.132555, 0.127139, -0.156966, 5.657397)]
    plan = FootstepPlan(tuple(Footstep(*f) for f in feet))
    check_walk(simulate_walk(plan, SETTINGS, RobotOptions(com_height=SETTINGS.com_height * 1.1)))


@pytest.mark.parametrize("plan", [
    walking_plan(turn_per_step=0.3), walking_plan(step_length=0.0, lateral_step=-0.1),
    walking_plan(step_length=0.3, single_support_duration=0.4), walking_plan(steps=4),
], ids=["turning", "lateral", "long-fast", "walk-and-stop"])
@pytest.mark.parametrize("method", ["proxqp", "riccati", "preview"])
def test_example_walks_complete(plan, method):
    result = simulate_walk(plan, ControllerSettings(method=method, solver_time_budget=1.0))
    if method == "proxqp":
        assert result.completed and result.max_zmp_violation <= 1e-3, result.summary()
    else:  # unconstrained laws: they end standing, but nothing keeps their ZMP inside (lateral: 6 mm out)
        assert result.final_error < 0.02 and result.final_speed < 0.01, result.summary()


def test_measurement_noise_and_delay():
    robot = RobotOptions(position_noise=0.001, velocity_noise=0.005, zmp_noise=0.002, delay=0.01, seed=3)
    check_walk(simulate_walk(walking_plan(turn_per_step=0.1), SETTINGS, robot))


@pytest.mark.slow
def test_two_hundred_step_walk_stays_bounded():
    result = simulate_walk(walking_plan(steps=200, turn_per_step=0.05), SETTINGS)
    check_walk(result)


@pytest.mark.parametrize("push", [Push(5.45, 0.0, 0.15), Push(5.45, 0.0, -0.1), Push(5.45, 0.15, 0.0)])
def test_mpc_recovers_from_moderate_pushes_where_riccati_leaves_the_polygon(push):
    robot = RobotOptions(pushes=(push,))
    check_walk(simulate_walk(walking_plan(), SETTINGS, robot))
    unconstrained = simulate_walk(walking_plan(), ControllerSettings(method="riccati"), robot)
    assert unconstrained.max_zmp_violation > 5e-3


def test_infeasible_push_returns_on_budget_with_a_report():
    """A push no footstep can catch: every tick returns, flags the violation, stays finite."""
    settings = ControllerSettings(solver_max_iterations=20)
    controller = WalkingController(settings)
    solutions, step = [], controller.step

    def recording_step(*args, **kwargs):
        solutions.append(step(*args, **kwargs))
        return solutions[-1]

    controller.step = recording_step
    result = simulate_walk(walking_plan(), robot=RobotOptions(pushes=(Push(5.45, 0.0, 1.5),)),
                           controller=controller, duration=6.5)
    after = [s for s in solutions[545:]]
    assert all(np.all(np.isfinite(s.jerk)) for s in solutions)
    # ProxQP may take one iteration past the cap of its last call; a tick whose margin is relieved
    # runs a second solve with a full budget of its own.
    assert all(s.iterations <= (2 if "margin relieved" in s.message else 1) * (settings.solver_max_iterations + 1)
               for s in solutions)
    assert any(s.max_violation > 0.01 for s in after)          # reported as infeasible
    assert any(s.fallback for s in after) or all(s.source == "proxqp" for s in after if s.iterations)
    assert not result.completed


def test_starved_solver_falls_back_without_failing():
    settings = ControllerSettings(solver_max_iterations=1)
    # A lateral push makes QPs that one iteration cannot solve (a nominal turning
    # walk needs a handful of one-row QPs, which one iteration may solve exactly).
    result = simulate_walk(walking_plan(), settings, RobotOptions(pushes=(Push(5.45, 0.0, -0.15),)))
    assert result.fallbacks > 0
    assert np.all(np.isfinite(result.jerk))
