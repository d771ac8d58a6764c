"""The three controllers agree where they should, and ProxQP is checked against an exact solver."""

import dataclasses

import numpy as np
import pytest
from reference_qp import solve_exact, violation

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.mpc import WalkingMpc
from lipm_mpc_ros.preview import kajita_gains, lq_preview_gains
from lipm_mpc_ros.riccati import RiccatiMpc
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk
from lipm_mpc_ros.timeline import FootGeometry, Timeline

DETERMINISTIC = dict(solver_time_budget=30.0, solver_max_iterations=2000)


@pytest.mark.parametrize("changes", [
    {},
    {"weight_com_position": 0.3, "weight_com_velocity": 0.1, "weight_terminal_dcm": 10.0},
    {"sampling_period": 0.01, "horizon_steps": 160},
    {"control_period": 0.03, "horizon_steps": 24},
])
def test_unconstrained_qp_equals_riccati_recursion(changes):
    settings = dataclasses.replace(ControllerSettings(), **changes)
    mpc, riccati = WalkingMpc(settings), RiccatiMpc(settings)
    timeline = Timeline.from_plan(walking_plan(turn_per_step=0.2), FootGeometry(), mpc.model.omega)
    rng = np.random.default_rng(3)
    for t in (0.3, 2.05, 3.4, 5.0, 20.0):
        state = rng.normal(size=(3, 2)) * [[0.05], [0.1], [0.5]]
        _, _, gradient = mpc._tick_data(t, state, timeline)
        qp_jerks = -mpc.hessian_inverse @ gradient
        dp_jerks = riccati.solve(t, state, timeline).jerks
        np.testing.assert_allclose(dp_jerks, qp_jerks, rtol=0, atol=1e-6 * np.abs(qp_jerks).max())


def test_long_horizon_riccati_law_approaches_preview_gains():
    """ZMP-only cost, T = 5 ms: the finite-horizon law tends to the LQ preview law."""
    settings = ControllerSettings(control_period=0.005, sampling_period=0.005, horizon_steps=800,
                                  weight_com_velocity=0.0, weight_terminal_dcm=0.0, weight_jerk=1e-6,
                                  com_height=0.814)
    mpc = WalkingMpc(settings)
    state_gain = -(mpc.hessian_inverse @ mpc.cost.state_gradient)[0]  # u_0 = state_gain @ X_0 + ...
    preview_gain = (mpc.hessian_inverse @ mpc.cost.zmp_gradient)[0]   # ... + Σ preview_gain[j] z*_j
    lq = lq_preview_gains(mpc.model, 0.005, 320, 1.0, 1e-6)
    np.testing.assert_allclose(state_gain, -lq.state, rtol=1e-6)
    np.testing.assert_allclose(preview_gain[:320], -lq.preview, atol=1e-6 * np.abs(lq.preview).max())
    # Kajita's integral form: the preview gains decay to under 1 % of their peak over 1.6 s.
    kajita = kajita_gains(mpc.model, 0.005, 320, 1.0, 1e-6)
    assert abs(kajita.preview[-1]) < 1e-2 * abs(kajita.preview).max()


def check_against_exact(settings, plan, robot=None):
    """Run a walk; at every QP tick compare the applied plan's cost with the exact optimum."""
    controller = WalkingController(settings)
    mpc = controller.solver
    gaps, solve = [], mpc.solve

    def checked_solve(t, state, timeline):
        solution = solve(t, state, timeline)
        if solution.source != "unconstrained":
            # Against the problem the MPC solved (its margin may have been relieved).
            qp = mpc.condensed_qp(t, state, timeline, solution.margin)
            x = solve_exact(qp)
            assert violation(qp, x) < 1e-9
            best = mpc.merit(qp.jerks(x), t, state, timeline, solution.margin)
            gaps.append((solution.source, (solution.objective - best) / max(abs(best), 1e-9)))
        return solution

    mpc.solve = checked_solve
    result = simulate_walk(plan, robot=robot, controller=controller)
    return result, gaps


@pytest.mark.parametrize("plan, robot", [
    (walking_plan(turn_per_step=0.25), None),
    (walking_plan(step_length=0.0, lateral_step=-0.1), None),
    (walking_plan(), RobotOptions(pushes=(Push(5.45, 0.1, 0.12),))),
], ids=["turning", "lateral", "pushed"])
@pytest.mark.parametrize("solver", ["proxqp", "daqp"])
def test_qp_solvers_match_exact_solver_over_whole_walks(plan, robot, solver):
    result, gaps = check_against_exact(ControllerSettings(solver=solver, **DETERMINISTIC), plan, robot)
    solved = [gap for source, gap in gaps if source == solver]
    assert len(solved) >= 5, "the walk should activate the ZMP constraints"
    assert max(solved) <= 1e-6
    # Whatever was applied is never worse than the solver's own answer would be.
    assert all(gap <= 1e-6 or source.startswith("fallback") for source, gap in gaps)
    assert result.completed and result.max_zmp_violation <= 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["proxqp", "daqp"])
def test_long_horizon_solves_to_exact_objective(solver):
    """T = 5 ms, N = 320 (Kajita's 1.6 s): a pushed state activates the constraints.

    Accuracy, not speed.
    """
    settings = ControllerSettings(control_period=0.005, sampling_period=0.005, horizon_steps=320, solver=solver,
                                  **DETERMINISTIC)
    mpc = WalkingMpc(settings)
    plan = walking_plan(steps=4)
    timeline = Timeline.from_plan(plan, FootGeometry(), mpc.model.omega)
    checked = 0
    for t, push in ((2.2, 0.25), (3.0, -0.3), (2.25, 0.2)):
        com, velocity = timeline.com_reference(np.array([t]))
        state = np.vstack([com, velocity + [0.1, push], [[0.0, 0.0]]])
        solution = mpc.solve(t, state, timeline)
        assert solution.source == solver, solution.message
        qp = mpc.condensed_qp(t, state, timeline, solution.margin)
        exact = qp.objective(solve_exact(qp))
        ours = mpc.merit(solution.jerks, t, state, timeline, solution.margin)
        reference = mpc.merit(qp.jerks(solve_exact(qp)), t, state, timeline, solution.margin)
        assert abs(ours - reference) <= 1e-6 * abs(reference), (ours, reference, exact)
        checked += 1
    assert checked == 3


@pytest.mark.slow
def test_long_horizon_closed_loop_completes():
    settings = ControllerSettings(control_period=0.005, sampling_period=0.005, horizon_steps=320)
    result = simulate_walk(walking_plan(steps=4), settings)
    assert result.completed and result.max_zmp_violation <= 1e-3


# ------------------------------------------------------------ the active sets (issue 20)
@pytest.mark.parametrize("changes, robot", [
    ({}, RobotOptions(pushes=(Push(5.45, 0.0, -0.12),))),
    ({"jerk_limit": 10.0}, None),
    ({"com_acceleration_limit": 0.8}, None),
], ids=["pushed", "jerk_limit-10", "com_acceleration_limit-0.8"])
def test_qp_ticks_are_solved_by_active_sets_exactly(changes, robot):
    """The tick's QP is solved by active-set steps from the warm start (the ZMP and bound rows in the dual,
    the jerks at a jerk bound fixed in the primal), ProxQP only where they do not settle: ProxQP ran on
    nearly every QP tick before (2.6 ms a pushed tick, 16 ms p99 with ``jerk_limit: 10``). Every QP tick
    is still the exact optimum (against quadprog/daqp)."""
    settings = ControllerSettings(**changes, **DETERMINISTIC)
    controller = WalkingController(settings)
    controller.solver = WalkingMpc(settings, hot_daqp=False)  # the working sets alone (daqp first: below)
    statuses, solve = [], controller.solver._solver.solve

    def recorded(*args, **kwargs):
        result = solve(*args, **kwargs)
        statuses.append(result.status)
        return result

    controller.solver._solver.solve = recorded
    mpc = controller.solver
    gaps, mpc_solve = [], mpc.solve

    def checked(t, state, timeline):
        solution = mpc_solve(t, state, timeline)
        if solution.source != "unconstrained" and len(gaps) < 60:
            qp = mpc.condensed_qp(t, state, timeline, solution.margin)
            best = mpc.merit(qp.jerks(solve_exact(qp)), t, state, timeline, solution.margin)
            gaps.append((solution.objective - best) / max(abs(best), 1e-9))
        return solution

    mpc.solve = checked
    result = simulate_walk(walking_plan(), robot=robot, controller=controller, duration=8.0)
    active_set = sum(status.endswith(("ACTIVE_SET", "BOX_ACTIVE_SET")) for status in statuses)
    assert active_set >= 0.9 * len(statuses), sorted(set(statuses))
    assert len(gaps) >= 20 and max(gaps) <= 1e-6
    assert not result.fell and result.max_zmp_violation <= 1e-3


def test_the_unconstrained_tick_is_one_product_of_the_condensed_law():
    """The nominal tick's plan, its ZMP and its predicted states come from one product (issue 20): they are
    the condensed cost's optimum ``-H⁻¹ g`` and its prediction, also with a timeline whose ω is not the
    model's (its final DCM reference then has its own ω)."""
    settings = ControllerSettings(weight_com_position=0.3)
    mpc = WalkingMpc(settings)
    for omega in (mpc.model.omega, 3.3):
        timeline = Timeline.from_plan(walking_plan(), FootGeometry(), omega)
        for t in np.arange(0.0, 3.0, 0.13):  # a tick whose unconstrained optimum meets every constraint
            com, velocity = timeline.com_reference(np.array([t]))
            state = np.vstack([com, velocity, [[0.0, 0.0]]])
            mpc.reset()
            solution = mpc.solve(t, state, timeline)
            if solution.source == "unconstrained":
                break
        assert solution.source == "unconstrained"
        _, _, gradient = mpc._tick_data(t, state, timeline)
        expected = -mpc.hessian_inverse @ gradient
        np.testing.assert_allclose(solution.jerks, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
        states = mpc.horizon.states(state, solution.jerks)[mpc.horizon.samples]
        np.testing.assert_allclose(solution.states, states, atol=1e-12)
        np.testing.assert_allclose(solution.zmp, mpc.model.zmp(states.transpose(1, 0, 2)), atol=1e-12)
        law = mpc.condensed_law
        assert law.shape == (mpc.n_samples, 3 + 3 * settings.horizon_steps)


def test_bench_tick_reports_ratios_to_the_law_product():
    """``bench tick``'s figures (issue 20) on a short walk: every field there and finite. No timing assert."""
    from lipm_mpc_ros.benchmarks import tick_cost

    settings = dataclasses.replace(ControllerSettings(), solver_time_budget=tick_cost.RECORD_BUDGET)
    timeline, ticks = tick_cost.record(settings, (Push(1.25, 0.0, -0.15),), duration=2.0)
    result = tick_cost.replay(settings, timeline, ticks, repeats=2)
    assert result["ticks"] == len(ticks) == 201 and 0 < result["qp_ticks"] < result["ticks"]
    assert result["product_us"] > 0 and result["law_shape"] == [25, 3 + 3 * 16]
    for key in ("nominal_median", "qp_median", "qp_p99"):
        assert np.isfinite(result["ratios"][key]) and result["ratios"][key] > 0
    assert "nominal" in tick_cost.table({"nominal": result})


def test_bench_tick_times_the_stepping_mpc_and_the_working_sets_alone():
    """``bench tick``'s ``stepping`` case replays the stepping MPC (its QP ticks counted), and each case is also
    replayed with the ProxQP working sets alone (the comparison in the same run): the same walk, the same
    ticks, every field finite. No timing assert."""
    from lipm_mpc_ros.benchmarks import tick_cost
    from lipm_mpc_ros.stepping_mpc import SteppingMpc

    changes, _ = tick_cost.CASES["stepping"]
    settings = dataclasses.replace(ControllerSettings(), solver_time_budget=tick_cost.RECORD_BUDGET, **changes)
    timeline, ticks = tick_cost.record(settings, (Push(1.25, 0.0, 0.3),), duration=2.0)
    assert isinstance(WalkingController(settings).solver, SteppingMpc)
    hot = tick_cost.replay(settings, timeline, ticks)
    alone = tick_cost.replay(settings, timeline, ticks, hot_daqp=False)
    assert hot["ticks"] == alone["ticks"] == len(ticks) and hot["qp_ticks"] == alone["qp_ticks"] > 0
    assert hot["fallbacks"] == alone["fallbacks"] == 0
    for result in (hot, alone):
        assert all(np.isfinite(result["ratios"][key]) for key in ("nominal_median", "qp_median", "qp_p99"))


def _walk_with_gaps(settings, robot, mpc):
    """Walk 8 s with ``mpc``; per QP tick the solver status (from the message) and, for the first 60, the relative
    gap of the applied plan's true cost to the exact solver's optimum."""
    controller = WalkingController(settings)
    controller.solver = mpc
    statuses, gaps, mpc_solve = [], [], mpc.solve

    def checked(t, state, timeline):
        solution = mpc_solve(t, state, timeline)
        if solution.source != "unconstrained":
            statuses.append(solution.message.split("; ")[-1].split(",")[0])
            if len(gaps) < 60:
                qp = mpc.condensed_qp(t, state, timeline, solution.margin)
                best = mpc.merit(qp.jerks(solve_exact(qp)), t, state, timeline, solution.margin)
                gaps.append((solution.objective - best) / max(abs(best), 1e-9))
        return solution

    mpc.solve = checked
    result = simulate_walk(walking_plan(), robot=robot, controller=controller, duration=8.0)
    return statuses, gaps, result


@pytest.mark.parametrize("changes, robot", [
    ({}, RobotOptions(pushes=(Push(5.45, 0.0, -0.12),))),
    ({"jerk_limit": 10.0}, None),
    ({"com_acceleration_limit": 0.8}, None),
], ids=["pushed", "jerk_limit-10", "com_acceleration_limit-0.8"])
def test_qp_ticks_are_solved_by_hot_daqp_exactly(changes, robot):
    """Issue 20: with daqp installed, each QP of the fixed MPC is first solved by daqp hot-started from its last
    working set (its C active set: 5-10× cheaper than the Python working sets with ``jerk_limit: 10``), and its
    answer is applied only when its duality gap certifies it. Nearly every QP tick is so solved, and every QP
    tick is still the exact optimum (against quadprog/daqp cold)."""
    pytest.importorskip("daqp")
    settings = ControllerSettings(**changes, **DETERMINISTIC)
    statuses, gaps, result = _walk_with_gaps(settings, robot, WalkingMpc(settings))
    assert sum(status.endswith("DAQP_SOLVED") for status in statuses) >= 0.9 * len(statuses), sorted(set(statuses))
    assert len(gaps) >= 20 and max(gaps) <= 1e-6
    assert not result.fell and result.max_zmp_violation <= 1e-3


class _LyingModel:
    """A ``daqp.Model`` whose answers are off the optimum by ``error`` while it reports success (exit flag 1)."""

    def __init__(self, error: float) -> None:
        import daqp

        self.model, self.error = daqp.Model(), error

    def __getattr__(self, name):
        return getattr(self.model, name)

    @property
    def settings(self):
        return self.model.settings

    @settings.setter
    def settings(self, value):
        self.model.settings = value

    def solve(self):
        x, value, _, info = self.model.solve()
        return np.asarray(x) + self.error, value, 1, info


def test_a_daqp_answer_is_applied_only_when_certified():
    """A controller does not trust a solver's flag: a daqp that reports success on a point off the optimum (1 mm
    of slack and whitened jerk more) is not applied; the ProxQP working sets solve those ticks, and every QP tick
    is still the exact optimum (issue 20)."""
    import types

    pytest.importorskip("daqp")
    settings = ControllerSettings(**DETERMINISTIC)
    mpc = WalkingMpc(settings)
    mpc._hot._daqp = types.SimpleNamespace(Model=lambda: _LyingModel(1e-3))
    statuses, gaps, result = _walk_with_gaps(settings, RobotOptions(pushes=(Push(5.45, 0.0, -0.12),)), mpc)
    assert statuses and not any(status.startswith("DAQP_SOLVED") for status in statuses), sorted(set(statuses))
    assert len(gaps) >= 20 and max(gaps) <= 1e-6
    assert not result.fell and result.max_zmp_violation <= 1e-3


def test_the_daqp_certificate():
    """:meth:`HotDaqp._certify` accepts daqp's optimum and rejects a point 1e-4 off it or multipliers that do not
    close the duality gap (zero multipliers on an active row)."""
    pytest.importorskip("daqp")
    import time

    from lipm_mpc_ros.qp_solvers import HotDaqp, SoftRows

    rng = np.random.default_rng(3)
    n, P, E = 6, 5, 4
    normals = rng.standard_normal((P, E, 2))
    rows = SoftRows(normals, rng.standard_normal((P, n)), None, None, 1e4)
    gradient, bound = rng.standard_normal(2 * n), np.full(P * E, -0.5)
    hot = HotDaqp()
    result, multipliers = hot.solve(rows, gradient, bound, time.perf_counter() + 10.0, time.perf_counter, 1000)
    assert result.solved and result.status == "DAQP_SOLVED" and multipliers.max() > 0
    C, finite, w = rows.dense(), np.ones(P * E, dtype=bool), result.x[:2 * n]
    assert hot._certify(rows, C, gradient, bound, finite, w, multipliers)[1]
    assert not hot._certify(rows, C, gradient, bound, finite, w + 1e-4, multipliers)[1]
    assert not hot._certify(rows, C, gradient, bound, finite, w, np.zeros_like(multipliers))[1]
    late, _ = hot.solve(rows, gradient, bound, time.perf_counter() - 1.0, time.perf_counter, 1000)
    assert not late.solved and late.status == "DAQP_TIME_BUDGET"


def test_a_copied_mpc_plans_what_the_original_plans():
    """``copy.deepcopy`` of a :class:`WalkingMpc` and of a :class:`~lipm_mpc_ros.stepping_mpc.SteppingMpc` after a
    few ticks (a replan that continues the walk copies the controller) plans what the original plans at every later
    tick: a buffer kept as a view of another one would be detached by the copy (the references written to a copy of
    the view, the law's input stale: a replanned walk diverged, 2.4e6 m)."""
    import copy

    from lipm_mpc_ros.stepping_mpc import SteppingMpc

    plan = walking_plan()
    for settings in (dataclasses.replace(ControllerSettings(), solver_time_budget=30.0),
                     dataclasses.replace(ControllerSettings(), solver_time_budget=30.0, step_adjustment=True)):
        mpc = (SteppingMpc if settings.step_adjustment else WalkingMpc)(settings)
        timeline = Timeline.from_plan(plan, FootGeometry(settings.foot_length, settings.foot_width,
                                                         settings.double_support_duration), mpc.model.omega)
        state = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
        for k in range(5):
            mpc.solve(0.01 * k, state, timeline)
        twin = copy.deepcopy(mpc)
        rng = np.random.default_rng(3)
        for k in range(5, 40):
            state = np.array([[0.02 * k, 0.03], [0.2, 0.05], [0.0, 0.0]]) + 0.01 * rng.standard_normal((3, 2))
            a, b = mpc.solve(0.01 * k, state, timeline), twin.solve(0.01 * k, state, timeline)
            np.testing.assert_allclose(a.jerks, b.jerks, rtol=0, atol=1e-9)
            assert np.abs(a.jerks).max() > 0.0
