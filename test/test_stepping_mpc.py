"""Reactive stepping (issue 13): the MPC moves the next footsteps when the ZMP alone cannot absorb a push."""

from __future__ import annotations

import dataclasses
import io
import json
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest
from hypothesis import Phase, example, given, settings
from hypothesis import strategies as st

from lipm_mpc_ros.cli.simulate import main as simulate_main
from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.exceptions import PlanError
from lipm_mpc_ros.footstep_reach import violations
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, load_plan, walking_plan
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk
from lipm_mpc_ros.stepping_mpc import SteppingMpc, SteppingSolution, adjustments, reference_sensitivity, step_reach
from lipm_mpc_ros.timeline import FootGeometry, Timeline

REPO = Path(__file__).resolve().parents[1]
STRAIGHT_FILE = REPO / "config" / "plans" / "straight.yaml"
STRAIGHT = load_plan(STRAIGHT_FILE)
#: ``solver_time_budget`` is a deadline of the stepping solves too (issue 20): a budget the machine's load cannot
#: reach keeps these walks' verdicts off the load (the deadline itself: test_stepping_deadline.py).
STEPPING = dataclasses.replace(ControllerSettings(), step_adjustment=True, solver_time_budget=30.0)
OMEGA = float(np.sqrt(9.81 / 0.8))


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        status = simulate_main(list(argv))
    return status, out.getvalue(), err.getvalue()


def moved(plan: FootstepPlan, j: int, delta) -> FootstepPlan:
    steps = list(plan.steps)
    s = steps[j]
    steps[j] = Footstep(s.foot, s.x + delta[0], s.y + delta[1], s.yaw, s.t)
    return FootstepPlan(tuple(steps))


def zmp_outside_steps_taken(trajectory: Path, taken: FootstepPlan, settings: ControllerSettings) -> float:
    """Worst distance (m) of the true ZMP of a --trajectory CSV outside the polygons of the steps taken."""
    rows = np.genfromtxt(trajectory, delimiter=",", names=True)
    timeline = Timeline.from_plan(taken, FootGeometry(settings.foot_length, settings.foot_width,
                                                      settings.double_support_duration), OMEGA)
    return max(timeline.support_polygon(t).signed_distance(np.array([x, y]))
               for t, x, y in zip(rows["t"], rows["zmp_x"], rows["zmp_y"]))


# ----------------------------------------------------------------- the QP's pieces
@pytest.mark.parametrize("j", [2, 6, 7, 10, 11])
def test_reference_sensitivity_is_the_references_change_of_a_moved_footstep(j):
    """The references are linear in a footstep's position: the sensitivity is exactly the difference it makes."""
    geometry = FootGeometry()
    times = np.linspace(0.0, 11.0, 1101)
    base = Timeline.from_plan(STRAIGHT, geometry, OMEGA)
    delta = np.array([0.07, -0.05])
    shifted = Timeline.from_plan(moved(STRAIGHT, j, delta), geometry, OMEGA)
    zmp, com, velocity, _ = reference_sensitivity(STRAIGHT, j, geometry.double_support_duration, OMEGA).at(times)
    expected = [r1 - r0 for r0, r1 in zip(base.references(times), shifted.references(times))]
    for got, want in zip((zmp, com, velocity), expected):
        assert np.abs(want - np.outer(got, delta)).max() < 1e-10
    assert np.abs(expected[0]).max() > 0.01  # the check has teeth: the footstep does move the references


def test_plan_breaking_the_reach_is_rejected_with_stepping_on_only():
    """With step_adjustment on, a plan whose own footsteps break the reach is rejected and the previous plan stays."""
    wide = walking_plan(steps=4, step_width=0.5)
    WalkingController(ControllerSettings()).set_plan(wide)  # accepted without stepping
    controller = WalkingController(STEPPING)
    controller.set_plan(STRAIGHT)
    with pytest.raises(PlanError, match="max_step_width"):
        controller.set_plan(wide)
    assert controller.plan is STRAIGHT
    off = WalkingController(ControllerSettings())
    off.set_plan(wide)
    with pytest.raises(PlanError, match="max_step_width"):
        off.update_settings(STEPPING)
    assert not off.settings.step_adjustment


def test_the_controller_uses_the_stepping_mpc_only_when_asked():
    assert not isinstance(WalkingController(ControllerSettings()).solver, SteppingMpc)
    controller = WalkingController(STEPPING)
    assert isinstance(controller.solver, SteppingMpc)
    controller.set_plan(STRAIGHT)
    solution = controller.solve(0.0, np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]))
    assert isinstance(solution, SteppingSolution) and solution.adapted_plan == STRAIGHT
    assert controller.adapted_plan == STRAIGHT


# ----------------------------------------------------------------- the reproduction
def test_push_above_the_fixed_limit_is_caught_by_stepping_and_lost_without(tmp_path):
    """simulate --set step_adjustment=true --push 5.45:0:0.4 completes with adjusted steps, the true ZMP within
    1 mm of the polygons of the steps taken; the same push without stepping falls."""
    taken_file, trajectory = tmp_path / "taken.yaml", tmp_path / "walk.csv"
    status, out, err = run_cli("--plan", str(STRAIGHT_FILE), "--set", "step_adjustment=true", "--push", "5.45:0:0.4",
                               "--set", "solver_time_budget=30.0", "--steps-taken", str(taken_file),
                               "--trajectory", str(trajectory), "--json")
    assert status == 0, err
    data = json.loads(out)
    assert data["completed"] and not data["fell"]
    assert data["steps_adjusted"] >= 1 and data["max_step_adjustment_m"] > 0.05
    assert data["max_zmp_violation_m"] <= 1e-3
    taken = load_plan(taken_file)
    moves = adjustments(taken, STRAIGHT)
    assert int(np.sum(moves > 1e-3)) == data["steps_adjusted"]
    assert moves.max() == pytest.approx(data["max_step_adjustment_m"], abs=1e-5)
    assert np.all(moves[:2] == 0.0)                                  # the initial stance never moves
    assert taken.steps[7].y > STRAIGHT.steps[7].y + 0.05             # the next (left) foot steps out into the push
    assert np.all(violations(taken, STRAIGHT, step_reach(STEPPING)) <= 1e-6)
    # Independently of the simulator's own figure: the true ZMP against the polygons of the steps taken.
    assert zmp_outside_steps_taken(trajectory, taken, STEPPING) <= 1e-3
    final = np.genfromtxt(trajectory, delimiter=",", names=True)[-1]
    assert np.hypot(final["com_x"] - taken.final_stance_center[0], final["com_y"] - taken.final_stance_center[1]) < 0.02

    status, out, err = run_cli("--plan", str(STRAIGHT_FILE), "--push", "5.45:0:0.4", "--set", "solver_time_budget=30.0",
                               "--json")
    assert status == 0, err
    data = json.loads(out)
    assert data["fell"] and not data["completed"]
    assert data["steps_adjusted"] == 0 and data["max_step_adjustment_m"] == 0.0


def test_set_is_validated_like_params():
    for value, names in (("step_adjustment=1", ["--set", "step_adjustment"]), ("nope=1", ["nope"]),
                         ("step_reach_length", ["--set", "NAME=VALUE"]), ("min_step_width=0.5", ["max_step_width"]),
                         ("weight_footstep=-1", ["weight_footstep"])):
        status, _, err = run_cli("--plan", str(STRAIGHT_FILE), "--set", value, "--duration", "0.1")
        lines = err.strip().splitlines()
        assert status == 2 and len(lines) == 1 and lines[0].startswith("simulate: error: "), err
        for name in names:
            assert name in lines[0]


# ----------------------------------------------------------------- nominal walks
@pytest.mark.parametrize("name", ["straight.yaml", "turning.yaml"])
def test_unpushed_walk_is_the_same_with_stepping_on(name):
    """An unpushed walk keeps every footstep within 1 mm of its plan and gives the same figures as with stepping off."""
    plan = load_plan(REPO / "config" / "plans" / name)
    # A time budget the machine's load cannot reach: the fixed MPC's own answers do not depend on it.
    off_settings = dataclasses.replace(ControllerSettings(), solver_time_budget=1.0)
    off = simulate_walk(plan, off_settings)
    on = simulate_walk(plan, dataclasses.replace(off_settings, step_adjustment=True))
    assert adjustments(on.steps_taken, plan).max() <= 1e-3
    assert on.completed and off.completed
    assert on.max_zmp_violation == pytest.approx(off.max_zmp_violation, abs=1e-9)
    assert np.abs(on.com - off.com).max() < 1e-6
    assert on.final_error == pytest.approx(off.final_error, abs=1e-9)


def test_footstep_weight_keeps_a_nominal_walk_on_its_plan_even_when_the_qp_runs_every_tick():
    """weight_footstep is large enough that the stepping QP itself, solved at every tick of an unpushed walk
    (not only when the fixed-footstep plan breaks its margin), moves no footstep by 1 mm."""
    controller = WalkingController(STEPPING)
    controller.solver.always_step = True
    worst = []
    result = simulate_walk(STRAIGHT, STEPPING, controller=controller,
                           on_tick=lambda tick: worst.append(tick.solution.max_adjustment))
    assert sum(s == "proxqp_stepping" for s in result.sources) > 100  # the QP did run
    assert max(worst) <= 1e-3
    assert result.completed and result.max_zmp_violation <= 1e-9


# ----------------------------------------------------------------- random pushed walks
@settings(max_examples=4, deadline=None, derandomize=True, phases=(Phase.explicit, Phase.generate))
@example(t=3.3, angle=4.0, speed=0.375)  # once broke the reach: a planned footstep out of reach of a moved one
@given(t=st.sampled_from([2.5, 3.3, 4.0, 5.45, 6.2]), angle=st.floats(0.0, 2.0 * np.pi),
       speed=st.floats(0.1, 0.45))
def test_every_step_taken_keeps_the_reach(t, angle, speed):
    """In random pushed walks with stepping on, every footstep taken keeps the reach limits (whether or not the
    walk survives), the initial stance never moves and the true ZMP is checked against the steps taken.

    A walk that falls stops there: the footsteps after it were never taken (one outside the horizon may still be
    where the plan had it, out of reach of a moved one until it enters the horizon)."""
    push = Push(t, speed * np.cos(angle), speed * np.sin(angle))
    result = simulate_walk(STRAIGHT, STEPPING, RobotOptions(pushes=(push,)))
    taken = result.steps_taken
    landed = max(2, sum(s.t <= result.time[-1] + 1e-9 for s in taken.steps))
    assert np.all(violations(FootstepPlan(taken.steps[:landed]), FootstepPlan(STRAIGHT.steps[:landed]),
                             step_reach(STEPPING)) <= 1e-6)
    assert np.all(adjustments(taken, STRAIGHT)[:2] == 0.0)
    landed = [s for s in taken.steps if s.t <= t + STEPPING.step_adjustment_lock]
    assert all(a == b for a, b in zip(landed, STRAIGHT.steps))  # locked/landed before the push: never moved


# ----------------------------------------------------------------- the targets, as measured floors
@pytest.mark.parametrize("name", ["inwards", "forward", "outwards"])
def test_stepping_survives_90_percent_of_the_n_step_limit(name):
    """Measured (``bench --json push``, ``proxqp_stepping``): 0.96 inwards, 0.96 forward, 1.04 outwards
    of the N-step LP limit; pinned at 0.90. Inwards and forward that is > 2× and > 1.4× the fixed MPC's figure."""
    from lipm_mpc_ros.benchmarks.push import default_scenario, stepping_settings, survives
    from lipm_mpc_ros.capturability import stepping_push_limit

    direction = np.array({"inwards": (0.0, 1.0), "forward": (1.0, 0.0), "outwards": (0.0, -1.0)}[name])
    limit = stepping_push_limit(STRAIGHT, FootGeometry(), OMEGA, 5.45, direction, step_reach(STEPPING)).limit
    scenario = default_scenario()
    assert scenario.t_push == pytest.approx(5.45)  # the same walk as STRAIGHT's (walking_plan)
    assert np.allclose([(s.x, s.y, s.t) for s in scenario.plan.steps], [(s.x, s.y, s.t) for s in STRAIGHT.steps])
    assert survives(scenario, stepping_settings(scenario.settings), 0.90 * limit * direction)
    fixed_mpc = {"inwards": 0.201, "forward": 0.374, "outwards": 0.194}[name]  # README push table
    factor = {"inwards": 2.0, "forward": 1.4, "outwards": 1.0}[name]
    assert 0.90 * limit >= factor * fixed_mpc
