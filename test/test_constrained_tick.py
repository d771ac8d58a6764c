"""Correctness of the constrained tick (issue 11).

The ZMP at phase changes (lift-offs and touchdowns on and off the tick grid),
the optional bounds at every instant of what is applied and solved for real by
the default solver, margin relief only for the ZMP rows, the time budget as a
deadline, and ``fell`` in the simulator's figures.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings as hypothesis_settings, strategies as st
from reference_qp import solve_exact, violation

from lipm_mpc_ros import qp_solvers
from lipm_mpc_ros.benchmarks.bounds import CASES
from lipm_mpc_ros.cli import simulate as simulate_cli
from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, plan_to_dict, walking_plan
from lipm_mpc_ros.model import transition
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.physical_feet import SupportPiece
from lipm_mpc_ros.mpc import WalkingMpc
from lipm_mpc_ros.simulation import Push, RobotOptions, interval_zmp_violation, simulate_walk
from lipm_mpc_ros.timeline import FootGeometry, Timeline

#: A generous budget keeps the runs deterministic on a loaded machine (the budget is tested on its own below).
DETERMINISTIC = dict(solver_time_budget=30.0, solver_max_iterations=5000)
#: "0 mm" of the issue: what the true ZMP may be outside the true polygon at any instant, in m.
ZERO = 1e-4


def sideways_plan(step_duration: float = 0.8, offset: float = 0.0) -> FootstepPlan:
    """The issue's sideways walk (y steps of 0.15 m / 0.05 m), touchdowns ``step_duration`` apart.

    ``offset`` (s) moves every touchdown after the first footstep off the tick grid.
    """
    ys = [-0.1, 0.1, -0.1, 0.25, 0.05, 0.4, 0.2, 0.55, 0.35, 0.7]
    times = [0.0] + [1.0 + offset + k * step_duration for k in range(len(ys) - 1)]
    return FootstepPlan(tuple(Footstep("right" if k % 2 == 0 else "left", 0.0, y, 0.0, t)
                              for k, (y, t) in enumerate(zip(ys, times))))


def off_grid(plan: FootstepPlan, offset: float) -> FootstepPlan:
    """``plan`` with every touchdown after the first footstep ``offset`` s later (off the tick grid)."""
    steps = plan.steps
    return FootstepPlan((steps[0],) + tuple(dataclasses.replace(s, t=s.t + offset) for s in steps[1:]))


PLANS = {
    "sideways": sideways_plan(),
    "wide": walking_plan(step_width=0.35),
    "sideways-fast": sideways_plan(step_duration=0.3),
    "crossing": walking_plan(lateral_step=0.35),
}


# ----------------------------------------------------------- the true ZMP between ticks
def timeline_pieces(timeline: Timeline, t: float, dt: float) -> list[SupportPiece]:
    """The support of ``timeline`` over ``[t, t + dt]`` split at its phase changes (what the physical feet give)."""
    cuts = [t, *timeline.phase_changes(t, t + dt), t + dt]
    return [SupportPiece(a, b, timeline.support_polygon((a + b) / 2.0)) for a, b in zip(cuts, cuts[1:]) if b > a]


def test_interval_check_sees_the_zmp_between_ticks():
    """The simulator's check is exact per interval: a ZMP that leaves the sole only between two ticks is seen."""
    plan = walking_plan()
    timeline = Timeline.from_plan(plan, FootGeometry(), 3.5)
    h, g, dt = 0.8, 9.81, 0.01
    t = 3.0  # single support on the left sole at (0.4, 0.1), 0.2 × 0.1 m: its edge at y = 0.15
    # Along y: z(s) = z0 + v s + a s²/2 with v = 0.02 m/s, a = -4 m/s², u = 0: the same at s = 0 and s = dt,
    # 0.05 mm higher at s = 5 ms. With z0 0.02 mm inside the edge it is 0.03 mm outside in between.
    a, v, z0 = -4.0, 0.02, 0.15 - 2e-5
    state = np.array([[0.4, z0 + (h / g) * a], [0.0, v], [0.0, a]])
    polygon = timeline.support_polygon(t + dt / 2)
    for s in (0.0, dt):
        x = transition(s)[0] @ state
        assert polygon.signed_distance(x[0] - (h / g) * x[2]) < 0  # inside at both ticks
    worst = interval_zmp_violation(timeline_pieces(timeline, t, dt), t, state, np.zeros(2), h / g)
    assert worst == pytest.approx(3e-5, abs=1e-9)


def test_interval_check_uses_both_phases_at_an_off_grid_lift_off():
    """Lift-off inside an interval: after it, the ZMP must be inside the new sole, not the double-support hull."""
    plan = off_grid(walking_plan(), 0.005)
    timeline = Timeline.from_plan(plan, FootGeometry(), 3.5)
    lift_off = plan.steps[2].t + 0.1  # left stance from here on (sole at (0.4, 0.1)... first: right (0.2, -0.1))
    h_over_g = 0.8 / 9.81
    # A ZMP at rest in the hull's middle, between the soles: fine before the lift-off, outside after it.
    state = np.array([[0.1, 0.0], [0.0, 0.0], [0.0, 0.0]])
    before = interval_zmp_violation(timeline_pieces(timeline, lift_off - 0.01, 0.0099), lift_off - 0.01, state,
                                    np.zeros(2), h_over_g)
    across = interval_zmp_violation(timeline_pieces(timeline, lift_off - 0.005, 0.01), lift_off - 0.005, state,
                                    np.zeros(2), h_over_g)
    assert before < 0 and across == pytest.approx(timeline.support_polygon(lift_off + 1e-3).signed_distance([0.1, 0.0]))
    assert across > 0.01


# ---------------------------------------------------------------- the ZMP at phase changes
@pytest.mark.parametrize("offset", [0.0, 0.0043], ids=["on-grid", "off-grid"])
@pytest.mark.parametrize("name", list(PLANS))
def test_zmp_stays_inside_at_phase_changes(name, offset):
    plan = off_grid(PLANS[name], offset)
    result = simulate_walk(plan, ControllerSettings(**DETERMINISTIC))
    assert result.max_zmp_violation <= ZERO, (name, result.summary())
    assert result.completed and not result.fell


@pytest.mark.parametrize("name", ["sideways", "crossing"])
def test_zmp_stays_inside_at_phase_changes_with_daqp(name):
    result = simulate_walk(off_grid(PLANS[name], 0.0061), ControllerSettings(solver="daqp", **DETERMINISTIC))
    assert result.max_zmp_violation <= ZERO, result.summary()


def test_phase_lookup_is_not_fooled_by_rounding():
    """2.69 + 0.01 is 2.6999999999999997 in floating point: still the lift-off at 2.7."""
    timeline = Timeline.from_plan(walking_plan(), FootGeometry(), 3.5)
    at = timeline.halfplanes(np.array([2.69 + 0.01]))
    exact = timeline.halfplanes(np.array([2.7]))
    np.testing.assert_array_equal(at[0], exact[0])
    np.testing.assert_array_equal(at[1], exact[1])
    # At a phase change the ZMP must be in both polygons: here the single-support sole.
    sole = timeline.support_polygon(2.75)
    assert sorted(map(tuple, np.round(timeline.support_polygon(2.7).vertices, 9))) == \
        sorted(map(tuple, np.round(sole.vertices, 9)))


# --------------------------------------------------------------------------- bounds
#: Issue 11's bound cases (the benchmark's list: `bench bounds` runs them at the default budget).
BOUND_CASES = {name: changes for name, changes in CASES.items() if changes}


def bounds_met(result, s: ControllerSettings) -> dict:
    """Worst excess of each bound over every instant of the applied trajectory (units of the bound)."""
    dt = s.control_period
    jerk = np.abs(result.jerk)
    acceleration = np.abs(result.com_acceleration)  # linear between ticks: the ticks are its extremes
    excess = {}
    if s.jerk_limit > 0:
        excess["jerk"] = float(jerk.max() - s.jerk_limit)
    if s.com_acceleration_limit > 0:
        excess["acceleration"] = float(acceleration.max() - s.com_acceleration_limit)
    if s.com_velocity_limit > 0:
        v, a, u = result.com_velocity, result.com_acceleration, result.jerk
        # Quadratic between ticks: its extreme is where the acceleration crosses zero.
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = np.where(u != 0, -a / u, -1.0)
        inside = (tau > 0) & (tau < dt)
        peak = np.where(inside, v + a * tau + u * tau * tau / 2, v)
        excess["velocity"] = float(max(np.abs(v).max(), np.abs(peak).max()) - s.com_velocity_limit)
    return excess


def run_checked(settings: ControllerSettings, plan: FootstepPlan):
    """Walk ``plan``; at every QP tick compare the applied cost with the exact optimum (relative gap)."""
    controller = WalkingController(settings)
    mpc = controller.solver
    gaps, solve = [], mpc.solve

    def checked(t, state, timeline):
        solution = solve(t, state, timeline)
        if solution.source != "unconstrained":
            qp = mpc.condensed_qp(t, state, timeline, solution.margin)
            x = solve_exact(qp)
            assert violation(qp, x) < 1e-7
            best = mpc.merit(qp.jerks(x), t, state, timeline, solution.margin)
            gaps.append((solution.source, (solution.objective - best) / max(abs(best), 1e-9), solution.message))
        return solution

    mpc.solve = checked
    return simulate_walk(plan, controller=controller), gaps


@pytest.mark.parametrize("case", [c for c in BOUND_CASES if c != "jerk_limit 5"])
def test_bounds_are_met_and_solved_exactly(case):
    s = ControllerSettings(**BOUND_CASES[case], **DETERMINISTIC)
    result, gaps = run_checked(s, walking_plan())
    assert gaps, "the walk should need the QP"
    assert result.fallbacks == 0, [m for src, _, m in gaps if src.startswith("fallback")][:3]
    assert max(g for _, g, _ in gaps) <= 1e-6, max(gaps, key=lambda g: g[1])
    for name, excess in bounds_met(result, s).items():
        assert excess <= 1e-6, (name, excess)
    assert result.max_zmp_violation <= ZERO and result.completed


def test_tiny_jerk_weight_keeps_the_margin():
    """weight_jerk = 1e-12 (its minimum): the margin was relieved on about 70 ticks, 11.3 mm outside."""
    result = simulate_walk(walking_plan(), ControllerSettings(weight_jerk=1e-12, **DETERMINISTIC))
    assert result.margin_relieved_ticks == 0 and result.fallbacks == 0
    assert result.max_zmp_violation <= ZERO


@pytest.mark.parametrize("case", ["jerk_limit 10", "com_acceleration_limit 1.0", "com_acceleration_limit 0.8"])
def test_proxqp_matches_daqp_on_the_bound_cases(case):
    walks = {solver: simulate_walk(walking_plan(), ControllerSettings(solver=solver, **BOUND_CASES[case],
                                                                      **DETERMINISTIC))
             for solver in ("proxqp", "daqp")}
    proxqp, daqp = walks["proxqp"], walks["daqp"]
    assert proxqp.fallbacks == 0 and daqp.fallbacks == 0
    assert proxqp.max_zmp_violation <= ZERO and daqp.max_zmp_violation <= ZERO
    # The margin is relieved where keeping it needs the ZMP slacks: the same ticks for both.
    assert abs(proxqp.margin_relieved_ticks - daqp.margin_relieved_ticks) <= 0.02 * daqp.margin_relieved_ticks + 2


def test_jerk_limit_5_is_reported_as_a_fall():
    """With |jerk| <= 5 m/s³ the ZMP cannot stay inside (an LP puts the best at 10.4 mm): the
    bound holds at every instant, the ZMP ends as far out as with daqp, and the walk is a fall."""
    s = ControllerSettings(jerk_limit=5.0, **DETERMINISTIC)
    result = simulate_walk(walking_plan(), s)
    daqp = simulate_walk(walking_plan(), dataclasses.replace(s, solver="daqp"))
    assert bounds_met(result, s)["jerk"] <= 1e-9
    assert 0.0104 <= result.max_zmp_violation <= daqp.max_zmp_violation + 2e-4
    assert result.fell and not result.completed and daqp.fell
    assert daqp.fallbacks == 0


@pytest.mark.parametrize("hot_daqp", [False, True], ids=["working_sets", "hot_daqp"])
def test_jerk_limit_5_is_solved_exactly_without_fallbacks(hot_daqp, monkeypatch):
    """With 40 jerk rows active the reduced dual is ill-posed (condition number 1e17): ProxQP fell back
    on 60-120 of the walk's QP ticks. The primal with the jerks as box constraints solves them all: every
    QP tick at the exact optimum, the bound met at every instant. The same with daqp hot-started first
    (issue 20), where installed. "Exact" is 1e-5 relative here, not the 1e-6 of the other bound cases: the
    worst tick (the margin relieved, the working set settled on rows within the solver's tolerance) was
    6e-8 off on this machine and 1.2e-6 on the CI's, the same code on the same inputs rounding differently;
    a fallback, with the iterations cut to 10, was 2e-3 to 4e3 off (median 7)."""
    if hot_daqp:
        pytest.importorskip("daqp")
    else:
        monkeypatch.setattr("lipm_mpc_ros.mpc.daqp_available", lambda: False)  # the working sets alone
    s = ControllerSettings(**BOUND_CASES["jerk_limit 5"], **DETERMINISTIC)
    result, gaps = run_checked(s, walking_plan())
    assert len(gaps) > 500, "the walk should need the QP"
    if not hot_daqp:
        assert any("SOLVED_PRIMAL" in m for _, _, m in gaps), "the primal with jerk boxes should have been needed"
    assert result.fallbacks == 0, [m for src, _, m in gaps if src.startswith("fallback")][:3]
    assert max(g for _, g, _ in gaps) <= 1e-5, max(gaps, key=lambda g: g[1])
    assert bounds_met(result, s)["jerk"] <= 1e-9


def test_a_bound_that_cannot_be_met_is_reported_infeasible():
    """A CoM acceleration already over a bound the jerk bound cannot bring back in one tick."""
    s = ControllerSettings(jerk_limit=1.0, com_acceleration_limit=0.5, **DETERMINISTIC)
    controller = WalkingController(s)
    controller.set_plan(walking_plan())
    mpc = controller.solver
    state = np.array([[0.0, 0.0], [0.0, 0.0], [2.0, 0.0]])
    solution = mpc.solve(1.5, state, controller.timeline)
    assert solution.fallback and "infeasible" in solution.message
    # Only once: the next tick is not a silent loop of fallbacks either.
    assert "infeasible" in mpc.solve(1.51, state, controller.timeline).message


# ---------------------------------------------------------------------- time budget
class FakeClock:
    """``time.perf_counter`` that advances ``step`` seconds per call (deterministic budgets)."""

    def __init__(self, step: float) -> None:
        self.now, self.step = 0.0, step

    def __call__(self) -> float:
        self.now += self.step
        return self.now


def test_time_budget_is_a_deadline(monkeypatch):
    """With a clock that moves 0.2 ms per reading, a 1 ms budget stops the solve early and says so; it
    overshoots by no more than 20 % and the few readings that bracket a call."""
    s = ControllerSettings(jerk_limit=5.0, solver_time_budget=0.001)
    controller = WalkingController(s)
    controller.set_plan(walking_plan())
    mpc = controller.solver
    timeline = controller.timeline
    state = np.array([[0.05, 0.0], [0.3, 0.2], [0.0, 0.5]])
    clock = FakeClock(2e-4)
    monkeypatch.setattr(qp_solvers.time, "perf_counter", clock)
    solution = mpc.solve(2.65, state, timeline)
    assert "TIME_BUDGET" in solution.message and solution.fallback
    assert solution.qp_time <= 1.2 * s.solver_time_budget + 3 * clock.step


def pushed_state(t: float, push: float) -> tuple[Timeline, np.ndarray]:
    """The straight walk's timeline and the MPC's state at ``t`` after a lateral push of ``push`` m/s at 5.45 s
    (recorded with a generous budget: the same on every machine)."""
    from lipm_mpc_ros.benchmarks.tick_cost import record

    timeline, ticks = record(ControllerSettings(**DETERMINISTIC), (Push(5.45, 0.0, push),), duration=t + 0.01)
    return timeline, next(state for time, state in ticks if abs(time - t) < 1e-9)


def test_daqp_is_set_up_for_the_grid_rows_ahead_of_the_first_qp_tick(monkeypatch):
    """Issue 20, the pushed walk's slowest QP tick (its first: about 200 µs of daqp's setup and the rows' layout):
    the fixed MPC sets daqp up for the shape of a tick without phase changes inside intervals on its first
    unconstrained tick, and again on the first one after :meth:`~lipm_mpc_ros.mpc.WalkingMpc.reset`
    (:meth:`~lipm_mpc_ros.qp_solvers.HotDaqp.prepare`, with placeholder normals), so that the QP ticks set nothing
    up; each tick's answer is bitwise the one of an MPC that sets daqp up on its first QP tick (a model or matrix
    left with the placeholders would answer other rows)."""
    pytest.importorskip("daqp")
    from lipm_mpc_ros.benchmarks.tick_cost import record

    settings = ControllerSettings(**DETERMINISTIC)
    timeline, ticks = record(settings, (Push(5.45, 0.0, -0.12),), duration=5.5)
    ticks = [ticks[0]] + [(t, state) for t, state in ticks if t > 5.455]  # a quiet tick, the QP ticks of the push
    setups = []
    setup = qp_solvers.HotDaqp._setup
    monkeypatch.setattr(qp_solvers.HotDaqp, "_setup", lambda self, *args: setups.append(1) or setup(self, *args))

    def walk(mpc, after_quiet, after_qp):  # daqp setups counted after the quiet tick, after the QP ticks
        answers = [mpc.solve(*ticks[0], timeline)]
        assert answers[0].source == "unconstrained" and len(setups) == after_quiet
        answers += [mpc.solve(t, state, timeline) for t, state in ticks[1:]]
        assert all(a.source == "proxqp" and not a.fallback for a in answers[1:]) and len(setups) == after_qp
        return np.array([a.jerks for a in answers])

    prepared = WalkingMpc(settings)
    assert not setups  # not at construction (a daqp replaced after it is the one set up)
    first = walk(prepared, 1, 1)
    prepared.reset()
    again = walk(prepared, 2, 2)
    monkeypatch.setattr(qp_solvers.HotDaqp, "prepare", lambda self, rows, n2: False)  # set up on the first QP tick
    np.testing.assert_array_equal(walk(WalkingMpc(settings), 2, 3), first)
    np.testing.assert_array_equal(again, first)


def test_a_solve_cut_by_the_budget_gives_the_margin_up_from_the_next_tick():
    """Issue 20 item 4: after a push keeping ``zmp_margin`` is infeasible; a solve the budget cuts short
    (every clock reading past it) leaves a plan that needs the ZMP slacks. The margin is relieved from the
    next tick on, so that a starved solver works on the feasible problem (before, only a converged solve
    relieved it: under load the solver timed out on the full margin tick after tick, 156 fallbacks, a fall)."""
    timeline, state = pushed_state(5.46, -0.18)
    mpc = WalkingMpc(ControllerSettings(), clock=FakeClock(1.0))
    first = mpc.solve(5.46, state, timeline)
    assert first.fallback and "TIME_BUDGET" in first.message and first.margin == ControllerSettings().zmp_margin
    assert first.max_violation > 1e-3  # the plan applied needs the slacks: the margin cannot be kept
    second = mpc.solve(5.47, state, timeline)
    assert second.margin == pytest.approx(ControllerSettings().zmp_margin_min)
    assert second.message.startswith("margin relieved")


@pytest.mark.parametrize("hot_daqp", [False, True], ids=["working_sets", "hot_daqp"])
@pytest.mark.parametrize("changes, pushes", [
    ({}, (Push(5.45, 0.0, -0.18),)),
    ({"jerk_limit": 10.0}, ()),
], ids=["pushed-0.18", "jerk_limit-10"])
def test_a_starved_solver_still_walks(changes, pushes, hot_daqp):
    """Issue 20 item 4, deterministic: the MPC's clock advances a sixth of ``solver_time_budget`` per reading
    (whatever the machine: a solver with a few steps per tick, as under load). The 0.18 m/s push of the
    issue (it fell at load ~6: 156 ``shifted`` fallbacks) and the jerk-bounded walk are walked with the true
    ZMP inside the soles; the fallbacks are reported. With daqp hot-started first (one C call, read on the clock
    before and after), half the budget per reading: every daqp answer comes back at the deadline, is not taken
    as solved, and the walk is still safe."""
    if hot_daqp:
        pytest.importorskip("daqp")
    s = ControllerSettings(**changes)
    controller = WalkingController(s)
    controller.solver = WalkingMpc(s, clock=FakeClock(s.solver_time_budget / (2.0 if hot_daqp else 6.0)),
                                   hot_daqp=hot_daqp)
    result = simulate_walk(walking_plan(), robot=RobotOptions(pushes=pushes), controller=controller,
                           duration=8.0 if pushes else None)
    assert result.fallbacks > 0  # the budget did run out
    assert not result.fell and result.max_zmp_violation <= ZERO, result.summary()


def test_over_budget_ticks_are_counted():
    """A benchmark figure, not a timed assert: the count is reported beside the QP ticks."""
    result = simulate_walk(walking_plan(), ControllerSettings(jerk_limit=10.0), duration=3.0)
    summary = result.summary()
    limit = 1.2 * result.settings.solver_time_budget * np.maximum(result.qp_phases, 1)
    assert summary["qp_ticks_over_budget"] == int(np.sum(result.qp_time > limit)) <= summary["qp_ticks"]


# ----------------------------------------------------------------------- fell, completed
def test_fell_is_reported_beside_completed(tmp_path, capsys):
    plan_path = tmp_path / "plan.yaml"
    import yaml

    plan_path.write_text(yaml.safe_dump(plan_to_dict(walking_plan())))
    assert simulate_cli.main(["--plan", str(plan_path), "--json", "--duration", "4"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["fell"] is False
    # A push the robot survives with its CoM back home but the ZMP out of the sole for a while.
    assert simulate_cli.main(["--plan", str(plan_path), "--json", "--push", "5.45:0.0:0.5"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["max_zmp_violation_m"] > 1e-3
    assert data["fell"] is True and data["completed"] is False


# ------------------------------------------------------------------- property test
@st.composite
def hard_plans(draw):
    """Wide stances (up to 0.4 m), sideways and diagonal steps, random timing on and off the tick grid."""
    n = draw(st.integers(2, 5))
    width = draw(st.floats(0.15, 0.4))
    off = draw(st.sampled_from([0.0, round(draw(st.floats(0.0001, 0.0099)), 4)]))  # on or off the 10 ms grid
    t = 1.0 + off
    steps = [Footstep("right", 0.0, -width / 2, 0.0, 0.0), Footstep("left", 0.0, width / 2, 0.0, t)]
    x, y = 0.0, 0.0
    for k in range(1, n + 1):
        foot = "right" if k % 2 else "left"
        angle = draw(st.sampled_from([0.0, math.pi / 4, math.pi / 2, -math.pi / 4, -math.pi / 2]))
        length = draw(st.floats(0.0, 0.2))
        t += draw(st.floats(0.3, 1.0))
        x += length * math.cos(angle)
        y += length * math.sin(angle)
        side = width / 2 if foot == "left" else -width / 2
        steps.append(Footstep(foot, x, y + side, 0.0, round(t, 4)))
    return FootstepPlan(tuple(steps))


@hypothesis_settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(plan=hard_plans())
def test_random_hard_plans_keep_the_true_zmp_inside_at_every_instant(plan):
    result = simulate_walk(plan, ControllerSettings(**DETERMINISTIC))
    assert result.max_zmp_violation <= ZERO, result.summary()
