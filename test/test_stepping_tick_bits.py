"""The stepping tick made cheaper (issue 20, session 13) answers as before, to the bit.

:class:`~lipm_mpc_ros.stepping_mpc.SteppingMpc` after session 13 (its rows gathered on flat indices with the
footstep columns of both soles at once, the candidates checked as arrays, the nominal tick's shortcut while every
footstep is at its plan, the touchdowns compared as floats) is replayed against the module as it was at
:data:`BEFORE` (read from git: the old path, with today's other modules) on the same ticks of varied walks: pushes
forward, inward, diagonal, a turning plan, the optional bounds ``jerk_limit`` and ``com_acceleration_limit``, the
G1 settings with ``reference_blend`` and ``dcm_handover`` (their ``request_step`` calls replayed too). Every answer
is the same: jerks, predictions, source, fallback, iterations, cost, slack, margin, footsteps, message (but its
times). The solvers read fake clocks (ProxQP sizes its calls by the time an iteration took: a real clock makes its
path depend on the machine's load) and a budget no tick reaches. No tick of these walks leaves daqp for the ProxQP
working sets: ProxQP's answers are not reproducible to the bit from one process to the next (``jerk_limit: 30``
pushed 0.3 m/s inward, its one relieved ProxQP solve took 82 or 99 iterations in two runs of the same code).

Once :mod:`~lipm_mpc_ros.stepping_mpc` changes its answers on purpose, the replay against :data:`BEFORE` is to be
dropped (or :data:`BEFORE` moved on); the shortcut's own test stays.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import itertools
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import lipm_mpc_ros
from lipm_mpc_ros.body.preset import load_preset
from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import load_plan, walking_plan
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk
from lipm_mpc_ros.stepping_mpc import SteppingMpc

from git_history import source_at

#: The commit whose stepping MPC the replay compares with (HEAD before session 13's changes).
BEFORE = "87d6f22"
ROOT = Path(lipm_mpc_ros.__file__).resolve().parents[1]
PLANS = ROOT / "config" / "plans"
#: A budget no tick reaches (the answers do not depend on the machine's load).
STEPPING = dataclasses.replace(ControllerSettings(), step_adjustment=True, solver_time_budget=30.0)
#: Walk name → (settings, plan file or None for the straight example plan, pushes, simulated duration s).
WALKS = {
    "inward": (STEPPING, None, (Push(5.45, 0.0, 0.3),), 8.0),
    "forward": (STEPPING, None, (Push(5.45, 0.35, 0.0),), 8.0),
    "diagonal": (STEPPING, None, (Push(5.2, 0.22, 0.22),), 8.0),
    "turning": (STEPPING, "turning.yaml", (Push(4.0, 0.1, 0.3),), 7.0),
    "jerk_limit": (dataclasses.replace(STEPPING, jerk_limit=30.0), None, (Push(5.45, 0.0, 0.28),), 8.0),
    "com_acceleration_limit": (dataclasses.replace(STEPPING, com_acceleration_limit=0.8), None,
                               (Push(5.45, 0.0, 0.25),), 7.0),
    "g1_handover": (None, "g1/backward.yaml", (Push(2.3, -0.35, 0.0),), 5.0),
}


def _settings(name: str) -> ControllerSettings:
    settings = WALKS[name][0]
    if settings is None:  # G1's preset: reference_blend, dcm_handover, its reach and soles
        settings = load_preset("g1").controller_settings(STEPPING)
        assert settings.reference_blend > 0 and settings.dcm_handover > 0
    return settings


def _before_module():
    """:mod:`lipm_mpc_ros.stepping_mpc` as it was at :data:`BEFORE` (skips where git or the commit is missing)."""
    source = source_at(BEFORE, "lipm_mpc_ros/stepping_mpc.py")
    name = f"lipm_mpc_ros._stepping_mpc_{BEFORE}"
    module = importlib.util.module_from_spec(importlib.util.spec_from_loader(name, loader=None))
    module.__package__ = "lipm_mpc_ros"
    sys.modules[name] = module  # (dataclasses look their module up)
    exec(compile(source, f"stepping_mpc.py@{BEFORE}", "exec"), module.__dict__)
    return module


def _recorded(name: str):
    """The MPC's calls of a closed-loop walk: [(t, state, timeline, step requested)]."""
    settings, plan_file, pushes, duration = WALKS[name]
    controller = WalkingController(_settings(name))
    mpc, calls = controller.solver, []
    solve = mpc.solve

    def recorded(t, state, timeline):
        calls.append((t, np.array(state, dtype=float), timeline, mpc.step_requested))
        return solve(t, state, timeline)

    mpc.solve = recorded
    plan = walking_plan() if plan_file is None else load_plan(PLANS / plan_file)
    simulate_walk(plan, robot=RobotOptions(pushes=pushes), duration=duration, controller=controller)
    return calls


def _with_fake_clocks(mpc):
    """``mpc`` with every clock its solves read replaced by a counter (1 µs a reading), one per reader."""
    for owner in (mpc, mpc.fixed, mpc._solver, getattr(mpc.fixed, "_solver", None)):
        if owner is not None and hasattr(owner, "clock"):
            ticks = itertools.count()
            owner.clock = lambda ticks=ticks: next(ticks) * 1e-6
    return mpc


def _answer(solution) -> tuple:
    """What a tick answers, times left out (the message's too)."""
    plan = solution.adapted_plan
    return (solution.jerk.tobytes(), solution.jerks.tobytes(), solution.times.tobytes(), solution.states.tobytes(),
            solution.zmp.tobytes(), solution.source, solution.fallback, solution.iterations,
            np.float64(solution.objective).tobytes(), np.float64(solution.max_violation).tobytes(),
            np.float64(solution.margin).tobytes(), None if plan is None else plan.values.tobytes(),
            tuple(solution.adjusted), np.float64(solution.max_adjustment).tobytes(),
            re.sub(r"[-\d.]+ ms", "ms", solution.message))


def _replay(mpcs, calls) -> list[list[tuple]]:
    answers = [[] for _ in mpcs]
    for t, state, timeline, requested in calls:
        for mpc, out in zip(mpcs, answers):
            if requested:
                mpc.request_step()
            out.append(_answer(mpc.solve(t, state.copy(), timeline)))
    return answers


@pytest.mark.parametrize("name", list(WALKS))
def test_the_stepping_tick_answers_as_before_to_the_bit(name):
    before = _before_module()
    settings = _settings(name)
    calls = _recorded(name)
    now, old = _replay([_with_fake_clocks(SteppingMpc(settings)),
                        _with_fake_clocks(before.SteppingMpc(settings))], calls)
    stepping = [k for k, answer in enumerate(now) if answer[5].startswith(("proxqp_stepping", "fallback"))
                and answer[12]]
    assert len(stepping) >= 20, "the walk must run the stepping QP"
    assert not any("PROXQP" in answer[14] for answer in now), "a ProxQP solve: not reproducible to the bit"
    assert max(np.frombuffer(answer[13])[0] for answer in now) > 0.01  # footsteps moved
    if name == "g1_handover":
        assert any(call[3] for call in calls), "the walk must hand a DCM error over (request_step)"
    for k, (a, b) in enumerate(zip(now, old)):
        assert a == b, f"tick {k} (t = {calls[k][0]:.2f} s) differs from {BEFORE}'s"


class _AlwaysComparing(SteppingMpc):
    """The stepping MPC without the shortcut of a plan whose footsteps are all at their plan: every tick builds the
    base timeline and measures the footsteps' moves (the path before session 13)."""

    def solve(self, t, state, timeline):
        self._at_plan = False
        return super().solve(t, state, timeline)


@pytest.mark.parametrize("name", ["inward", "g1_handover"])
def test_the_shortcut_of_footsteps_at_their_plan_is_the_full_path(name):
    """While every footstep is at its plan (most ticks: nothing pushed, or the footsteps back), the tick takes the
    plan's timeline as the base one and nothing as moved without comparing: the same answers, to the bit, as
    comparing at every tick, through footsteps moved, landed away from their plan and walked on."""
    settings = _settings(name)
    calls = _recorded(name)
    fast, full = _replay([_with_fake_clocks(SteppingMpc(settings)),
                          _with_fake_clocks(_AlwaysComparing(settings))], calls)
    assert fast == full
    assert max(np.frombuffer(answer[13])[0] for answer in fast) > 0.01
