"""Issue 20 item 2: the stepping MPC honours ``solver_time_budget`` as a deadline, with a reported fallback.

Before, the stepping QP had only an iteration cap: with a 1 ms budget and a 0.35 m/s push, 70 ticks went over
budget (worst 12.1 ms) and none reported a fallback. The verdicts here do not depend on the machine's speed: the
stepping MPC reads its deadline off an injected clock (:attr:`~lipm_mpc_ros.stepping_mpc.SteppingMpc.clock`), here
one on which every budget is spent before the solve starts, and the fixed-footstep MPC it falls back on gets a
budget no load can reach.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import load_plan
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk
from lipm_mpc_ros.stepping_mpc import SteppingMpc

REPO = Path(__file__).resolve().parents[1]
STRAIGHT = load_plan(REPO / "config" / "plans" / "straight.yaml")
STEPPING = dataclasses.replace(ControllerSettings(), step_adjustment=True, solver_time_budget=30.0)


class SpentClock:
    """A clock on which an hour passes between two readings: every deadline is past when it is next read."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        self.now += 3600.0
        return self.now


def walk(clock, push: Push):
    """The walk with the stepping MPC on ``clock``, and its stepping ticks (the QP had footsteps as variables)."""
    controller = WalkingController(STEPPING)
    assert isinstance(controller.solver, SteppingMpc)
    controller.solver.clock = clock
    ticks = []

    def record(tick):
        solution = tick.solution
        if solution.adjusted:
            ticks.append((tick.t, solution.source, solution.fallback, solution.message, solution.qp_time,
                          np.array([s.position for s in solution.adapted_plan.steps])))

    result = simulate_walk(STRAIGHT, STEPPING, RobotOptions(pushes=(push,)), controller=controller, on_tick=record)
    return result, ticks


def test_the_default_clock_is_the_wall_clock():
    assert SteppingMpc(STEPPING).clock is time.perf_counter


def test_a_spent_budget_gives_a_safe_reported_fallback_and_holds_the_footsteps():
    """With every budget spent, no stepping QP runs: each stepping tick reports a fallback (``fallback:...``, the
    message says why), keeps the footsteps where they are (they never move: no QP answer moved them) and the walk
    survives a push the fixed footsteps can take (0.18 m/s inwards needs the margin's reserve, so the stepping QP is
    asked at every tick from the push on)."""
    result, ticks = walk(SpentClock(), Push(5.45, 0.0, 0.18))
    assert result.completed and result.max_zmp_violation <= 1e-3
    assert len(ticks) > 10
    planned = np.array([s.position for s in STRAIGHT.steps])
    for _, source, fallback, message, qp_time, positions in ticks:
        assert fallback and source.startswith("fallback:"), source
        assert "time budget spent" in message and source.split(":", 1)[1] in message
        assert qp_time > STEPPING.solver_time_budget  # on the clock the budget is measured on
        assert np.array_equal(positions, planned)


def test_a_budget_never_spent_gives_no_time_fallback():
    """The issue's push (0.35 m/s inwards) with a budget no solve reaches: every stepping tick is the QP's own
    answer."""
    result, ticks = walk(time.perf_counter, Push(5.45, 0.0, 0.35))
    assert result.completed and result.max_zmp_violation <= 1e-3
    assert len(ticks) > 50
    assert not any("time budget" in message for _, _, _, message, _, _ in ticks)
    assert not any(qp_time > STEPPING.solver_time_budget for _, _, _, _, qp_time, _ in ticks)
    answers = sum(source == "proxqp_stepping" and not fallback for _, source, fallback, _, _, _ in ticks)
    assert answers >= 0.95 * len(ticks)


def test_a_budget_spent_after_stepping_started_holds_the_adapted_footsteps():
    """The budget runs out while footsteps are adapted (the QP moved them at the push, then every later solve is
    out of time): the fallbacks keep the footsteps where the QP left them, none goes back to its plan."""
    clock = SwitchedClock()
    controller = WalkingController(STEPPING)
    controller.solver.clock = clock
    moves = []

    def record(tick):
        solution = tick.solution
        if tick.t >= 5.49 - 1e-9:  # the solves from 5.5 s on
            clock.spent = True
        if solution.adjusted:
            moves.append((tick.t, solution.source, np.array([s.position for s in solution.adapted_plan.steps])))

    simulate_walk(STRAIGHT, STEPPING, RobotOptions(pushes=(Push(5.45, 0.0, 0.35),)), controller=controller,
                  on_tick=record)
    before = [m for m in moves if m[0] < 5.5 - 1e-9]
    after = [m for m in moves if m[0] >= 5.5 - 1e-9 and m[0] < 5.7]  # footstep 7 locks at 5.7
    assert before and before[-1][1] == "proxqp_stepping"
    adapted = before[-1][2]
    planned = np.array([s.position for s in STRAIGHT.steps])
    assert np.linalg.norm(adapted - planned, axis=1).max() > 0.1  # the QP did move a footstep
    assert after and all(source.startswith("fallback:") for _, source, _ in after)
    for _, _, positions in after:
        assert np.allclose(positions, adapted, rtol=0.0, atol=1e-12)


class SwitchedClock:
    """The wall clock until :attr:`spent` is set, then a :class:`SpentClock`."""

    def __init__(self) -> None:
        self.spent = False
        self._spent = SpentClock()

    def __call__(self) -> float:
        return self._spent() if self.spent else time.perf_counter()
