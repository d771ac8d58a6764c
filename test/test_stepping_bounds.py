"""Issue 20 item 3: the optional bounds are constraints of the stepping QP, and adapted footsteps never jump back.

Before, a stepping answer that broke a bound (``jerk_limit``, ``com_velocity_limit``, ``com_acceleration_limit``)
was replaced by the fixed-footstep MPC's with the footsteps reset to the plan: with ``jerk_limit: 30`` and an inward
push of 0.3 m/s, 301 of 321 ticks fell back, footsteps jumped back to the plan (up to 0.167 m in one tick), the swing
foot went over ``swing_max_speed`` and the walk fell. Judged from the true ZMP against the soles on the ground and
from where the feet physically are (:mod:`~lipm_mpc_ros.physical_feet`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import load_plan
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk

REPO = Path(__file__).resolve().parents[1]
STRAIGHT = load_plan(REPO / "config" / "plans" / "straight.yaml")
#: A budget the machine's load cannot reach: these tests are about the plans, not the deadline.
STEPPING = dataclasses.replace(ControllerSettings(), step_adjustment=True, solver_time_budget=30.0)
PUSH = Push(5.45, 0.0, 0.3)  # inwards, mid single support on footstep 6


def walk(settings: ControllerSettings, push: Push = PUSH):
    """The walk, its stepping ticks' (t, source, planned jerks) (the ticks the stepping QP ran at: footsteps were
    variables) and the adapted footsteps (M, 2) after each tick."""
    controller = WalkingController(settings)
    ticks, positions = [], []

    def record(tick):
        solution = tick.solution
        if solution.adjusted:
            ticks.append((tick.t, solution.source, solution.jerks.copy()))
        positions.append(np.array([s.position for s in solution.adapted_plan.steps]))

    result = simulate_walk(STRAIGHT, settings, RobotOptions(pushes=(push,)), controller=controller, on_tick=record)
    return result, ticks, np.array(positions)


def jumps_back(times: np.ndarray, positions: np.ndarray, settings: ControllerSettings) -> tuple[float, float]:
    """(largest one-tick move of a footstep towards its plan while its foot swings, largest one-tick move of a
    footstep that was >= 1 cm off its plan to within 1 mm of it: a reset to the plan), in m."""
    planned = np.array([s.position for s in STRAIGHT.steps])
    touchdowns = np.array([s.t for s in STRAIGHT.steps])
    off = np.linalg.norm(positions - planned, axis=2)                       # (ticks, M)
    towards = off[:-1] - off[1:]
    lift_off = np.concatenate([[np.inf, np.inf], touchdowns[1:-1] + settings.double_support_duration])
    swinging = (times[1:, None] > lift_off) & (times[1:, None] < touchdowns)
    reset = (off[:-1] >= 0.01) & (off[1:] <= 1e-3)
    return float(towards[swinging].max(initial=0.0)), float(towards[reset].max(initial=0.0))


CASES = {
    # The issue's: fell before, 301 of 321 ticks on the fixed-footstep fallback, footsteps reset 6 times.
    "jerk_limit": dict(jerk_limit=30.0),
    # Walked before, but its footstep was reset to the plan while its foot swung (0.165 m in one tick).
    "com_acceleration_limit": dict(com_acceleration_limit=2.0),
    # Walked before too (the bound binds less).
    "com_velocity_limit": dict(com_velocity_limit=0.8),
}


@pytest.mark.parametrize("name", list(CASES))
def test_a_bounded_stepping_walk_keeps_its_bounds_and_its_footsteps(name):
    settings = dataclasses.replace(STEPPING, **CASES[name])
    result, stepping, positions = walk(settings)
    assert result.completed and result.max_zmp_violation <= 1e-3
    assert len(stepping) > 50, "the stepping QP ran"
    # The bounds are rows of the stepping QP: its own answers meet them, and the fixed-footstep fallback (301 of 321
    # ticks before) is the exception (measured: 0-1 tick, a solve that ran out of iterations).
    assert sum(source == "proxqp_stepping" for _, source, _ in stepping) >= 0.95 * len(stepping)
    if settings.jerk_limit > 0:
        assert max(np.abs(jerks).max() for _, _, jerks in stepping) <= settings.jerk_limit * (1 + 1e-6)
    # The robot's own motion keeps them (the true CoM: the model's height here).
    if settings.jerk_limit > 0:
        assert np.abs(result.jerk).max() <= settings.jerk_limit * (1 + 1e-6)
    if settings.com_acceleration_limit > 0:
        assert np.abs(result.com_acceleration).max() <= settings.com_acceleration_limit * (1 + 1e-6)
    if settings.com_velocity_limit > 0:
        after = result.time > PUSH.t + 0.05
        assert np.abs(result.com_velocity[after]).max() <= settings.com_velocity_limit * (1 + 1e-6)
    # Footsteps never jump back: no reset to the plan, and a swinging foot's footstep moves back at most 3 cm in a tick
    # (measured: 2.6 cm with jerk_limit, 0.6 cm with com_acceleration_limit; 16.5-16.7 cm before).
    swinging_back, reset = jumps_back(result.time, positions, settings)
    assert reset == 0.0
    assert swinging_back <= 0.03
    assert result.max_foot_speed <= settings.swing_max_speed and result.foot_jumps == 0


def test_every_stepping_answer_meets_the_bounds_it_is_checked_against():
    """At each stepping tick of the jerk-bounded walk, the applied plan meets every optional bound from the state it
    was planned from (:meth:`~lipm_mpc_ros.mpc.WalkingMpc.bound_excess`), at every instant of the horizon."""
    settings = dataclasses.replace(STEPPING, jerk_limit=30.0, com_acceleration_limit=3.0)
    controller = WalkingController(settings)
    solver = controller.solver
    excess = []

    class Checked:
        def __init__(self, inner):
            self.inner = inner

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def solve(self, t, state, timeline):
            solution = self.inner.solve(t, state, timeline)
            if "stepping" in solution.source:
                excess.append(self.inner.fixed.bound_excess(solution.jerks, state))
            return solution

    controller.solver = Checked(solver)
    result = simulate_walk(STRAIGHT, settings, RobotOptions(pushes=(PUSH,)), controller=controller)
    assert result.completed
    assert len(excess) > 50 and max(excess) <= 1e-6
