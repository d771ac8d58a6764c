"""Issue 20 item 1: the stepping MPC gives ``zmp_margin`` up only when no footstep move within reach keeps it.

The stepping QP used to plan at ``zmp_margin_min`` whenever it ran (a push): the ZMP went to 2 mm from the sole
edge at the push tick, and a CoM 10 % higher than the model's (``--com-height-true 0.88``) put the true ZMP 3.3 mm
outside: a fall, where moving a footstep keeps the full 1 cm. Judged from the true ZMP against the soles on the
ground (:mod:`~lipm_mpc_ros.simulation`, :mod:`~lipm_mpc_ros.physical_feet`).
"""

from __future__ import annotations

import copy
import dataclasses
import io
import json
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

from lipm_mpc_ros.cli.simulate import main as simulate_main
from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import load_plan
from lipm_mpc_ros.mpc import RELIEF_THRESHOLD
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk

REPO = Path(__file__).resolve().parents[1]
PLANS = REPO / "config" / "plans"
STRAIGHT_FILE = PLANS / "straight.yaml"
#: A budget the machine's load cannot reach: these tests are about the plans, not the deadline.
STEPPING = dataclasses.replace(ControllerSettings(), step_adjustment=True, solver_time_budget=30.0)
PUSH_TIME = 5.45  # mid single support on the right foot (footstep 6) of the straight plan: +y is inwards


def walk(plan: str, settings: ControllerSettings, height: float, push: Push):
    """The walk and the stepping solutions of its ticks (t, source, margin, max_violation)."""
    controller = WalkingController(settings)
    ticks = []
    result = simulate_walk(load_plan(PLANS / plan), settings, RobotOptions(com_height=height, pushes=(push,)),
                           controller=controller,
                           on_tick=lambda tick: ticks.append((tick.t, tick.solution.source, tick.solution.margin,
                                                              tick.solution.max_violation)))
    return result, ticks


def test_the_issue_reproduction_completes_with_the_full_margin():
    """``simulate --plan straight.yaml --set step_adjustment=true --com-height-true 0.88 --push 5.45:0:0.3 --json``:
    fell before (true ZMP 3.27 mm outside at 5.45 s, 108 ticks planned at 2 mm); now it completes with the true ZMP
    inside the soles on the ground and no tick giving the margin up."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        status = simulate_main(["--plan", str(STRAIGHT_FILE), "--set", "step_adjustment=true", "--com-height-true",
                                "0.88", "--push", "5.45:0:0.3", "--set", "solver_time_budget=30.0", "--json"])
    assert status == 0, err.getvalue()
    data = json.loads(out.getvalue())
    assert data["completed"] and not data["fell"]
    assert data["max_zmp_violation_m"] == 0.0
    assert data["margin_relieved_ticks"] == 0
    assert data["steps_adjusted"] >= 1 and data["max_step_adjustment_m"] > 0.1  # the footsteps kept the margin


@pytest.mark.parametrize("height", [0.88, 0.92])
@pytest.mark.parametrize("speed", [0.19, 0.30, 0.35])
def test_inward_pushes_with_a_higher_com_are_caught_without_giving_the_margin_up(height, speed):
    """The issue's cases (+10 % and +15 % CoM height; they fell by 3.2-3.4 and 6.4-6.6 mm): every stepping tick
    keeps the full margin (the N-step limit on soles shrunk by 1 cm, 0.432 m/s, is far above these pushes)."""
    result, ticks = walk("straight.yaml", STEPPING, height, Push(PUSH_TIME, 0.0, speed))
    assert result.completed and result.max_zmp_violation == 0.0
    stepping = [tick for tick in ticks if "stepping" in tick[1]]
    assert stepping, "the stepping QP ran"
    assert all(margin == STEPPING.zmp_margin for _, _, margin, _ in stepping)


# Cases the issue did not list: other plans, directions, push times and heights. Each fell before (true ZMP
# 1.8-7.0 mm outside, margin given up at the push tick) but the last, which walked before too (a lower CoM).
OTHER_CASES = [
    ("straight.yaml", 0.88, Push(5.45, 0.0, -0.18)),          # outwards
    ("straight.yaml", 0.88, Push(5.45, 0.45, 0.0)),           # forward
    ("straight.yaml", 0.88, Push(5.45, 0.2, -0.2)),           # diagonal 315°
    ("straight.yaml", 0.92, Push(3.0, 0.0, -0.25)),           # the other foot, earlier, inwards
    ("turning.yaml", 0.88, Push(4.0, 0.0, 0.3)),
    ("walk_and_stop.yaml", 0.88, Push(3.0, 0.0, -0.25)),
    ("straight.yaml", 0.72, Push(5.45, 0.0, 0.3)),            # CoM 10 % lower than the model's
]


@pytest.mark.parametrize("plan, height, push", OTHER_CASES)
def test_other_plans_directions_and_heights(plan, height, push):
    result, ticks = walk(plan, STEPPING, height, push)
    assert result.completed and result.max_zmp_violation <= 1e-3


def test_the_margin_is_given_up_only_where_no_footstep_move_keeps_it():
    """A push no footstep move can absorb at the full margin (0.42 m/s inwards; the N-step limit on the soles shrunk
    by 1 cm is 0.432) is caught with the relief to ``zmp_margin_min``; at every tick that gives the margin up, the
    same stepping QP without the relief (from the same state, footsteps and warm start) needs its ZMP slacks."""
    controller = WalkingController(STEPPING)
    checked = []

    class Checked:
        """The controller's stepping MPC, each of whose relieved ticks is solved again by a twin without relief."""

        def __init__(self, solver):
            self.solver = solver

        def __getattr__(self, name):
            return getattr(self.solver, name)

        def solve(self, t, state, timeline):
            twin = copy.deepcopy(self.solver) if PUSH_TIME <= t <= PUSH_TIME + 0.5 else None
            solution = self.solver.solve(t, state, timeline)
            if twin is not None and solution.margin < STEPPING.zmp_margin:
                twin.relief = 0.0
                full = twin.solve(t, state, timeline)
                checked.append((solution.margin, full.margin, full.max_violation))
            return solution

    controller.solver = Checked(controller.solver)
    result = simulate_walk(load_plan(STRAIGHT_FILE), STEPPING, RobotOptions(pushes=(Push(PUSH_TIME, 0.0, 0.42),)),
                           controller=controller)
    assert result.completed and result.max_zmp_violation <= 1e-3
    assert checked, "this push needs the reserve"
    for margin, full_margin, full_violation in checked:
        assert margin == pytest.approx(STEPPING.zmp_margin_min)
        assert full_margin == STEPPING.zmp_margin and full_violation > RELIEF_THRESHOLD


def test_the_stepping_qp_keeps_the_margin_where_the_old_one_gave_it_up():
    """At the push tick of the issue's walk, the stepping QP's plan keeps ``zmp_margin`` with no slack (it moved a
    footstep for it) where the old QP planned at ``zmp_margin_min``."""
    _, ticks = walk("straight.yaml", STEPPING, 0.88, Push(PUSH_TIME, 0.0, 0.3))
    push_tick = next(tick for tick in ticks if tick[0] >= PUSH_TIME - 1e-9)
    assert push_tick[1] == "proxqp_stepping"
    assert push_tick[2] == STEPPING.zmp_margin and push_tick[3] <= RELIEF_THRESHOLD
