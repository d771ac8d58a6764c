"""The stepping QP's per-plan caches (issue 20, the QP ticks): what the stepping tick keeps from tick to tick (the
phases' sole sets, the support polygons of timelines with moved footsteps, the rows' layout, daqp's matrix) gives
what building it anew gives, and a change of plan, settings or support phase is never answered from a stale cache."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, walking_plan
from lipm_mpc_ros.qp_solvers import HotDaqp, SoftRows
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk
from lipm_mpc_ros.stepping_mpc import SteppingMpc, _inverse_cholesky, with_positions
from lipm_mpc_ros.timeline import Timeline

#: A budget the machine's load cannot reach: the verdicts do not depend on it.
STEPPING = dataclasses.replace(ControllerSettings(), step_adjustment=True, solver_time_budget=30.0)
#: The inward push of ``bench tick``'s stepping case: footsteps move, land away from the plan, lock.
PUSH = Push(5.45, 0.0, 0.3)


def reference_rows(mpc: SteppingMpc, t, state, timeline, base, adjustable):
    """The stepping QP's ZMP rows built phase by phase, as before the caches (session 8's ``SteppingMpc._rows``)."""
    n = mpc.n
    points = mpc.fixed.constraint_points(t, timeline)
    column = {j: 2 * k for k, j in enumerate(adjustable)}
    m2 = 2 * len(adjustable)
    transfer, margin = mpc.transfer_time, mpc.settings.zmp_margin
    phase = np.searchsorted(mpc._phase_starts, points.times, "right") - 1
    all_normals, all_offsets, owners, moving_rows = [], [], [], []
    count = 0
    for ph in np.unique(phase):
        index = np.flatnonzero(phase == ph)
        kind, feet, touchdown = mpc._phase_list[ph]
        if not any(f in column for f in feet):
            keep = np.isfinite(points.offsets[index])
            normals, offsets = points.normals[index][keep], points.offsets[index][keep] - margin
            owner = np.broadcast_to(index[:, None], keep.shape)[keep]
        else:
            if kind == "single":
                weights = np.ones((len(index), 1))
            else:
                ramp = (np.clip((points.times[index] - touchdown) / transfer, 0.0, 1.0) if transfer > 0
                        else np.ones(len(index)))
                share = 0.5 * ramp if kind == "final" else ramp
                weights = np.column_stack([1.0 - share, share])
            sole_normals, support = mpc._sole_set(feet)
            centre = weights @ base[list(feet)]
            offsets = (weights @ support + centre @ sole_normals.T - margin).reshape(-1)
            normals = np.tile(sole_normals, (len(index), 1))
            owner = np.repeat(index, len(sole_normals))
            moving_rows.append((count, sole_normals, feet, weights))
        all_normals.append(normals)
        all_offsets.append(offsets)
        owners.append(owner)
        count += len(owner)
    normals, offsets, owner = np.vstack(all_normals), np.concatenate(all_offsets), np.concatenate(owners)
    block = np.zeros((count, 2 * n + m2))
    basis = points.basis[owner]
    block[:, :n] = normals[:, :1] * basis
    block[:, n:2 * n] = normals[:, 1:] * basis
    for first, sole_normals, feet, weights in moving_rows:
        length = len(weights) * len(sole_normals)
        for i, f in enumerate(feet):
            if f in column:
                block[first:first + length, 2 * n + column[f]:2 * n + column[f] + 2] = \
                    -(weights[:, i, None, None] * sole_normals[None]).reshape(-1, 2)
    free = points.state[owner] @ state
    return block, points.slack[owner], offsets - np.einsum("rd,rd->r", normals, free)


def recorded_walk(settings, plan, pushes=(PUSH,)):
    """(timeline, [(t, state)]) of a closed-loop stepping walk of ``plan``."""
    controller = WalkingController(settings)
    ticks, solve = [], controller.solver.solve

    def recorded(t, state, timeline):
        ticks.append((t, np.array(state, dtype=float)))
        return solve(t, state, timeline)

    controller.solver.solve = recorded
    simulate_walk(plan, robot=RobotOptions(pushes=pushes), controller=controller)
    return controller.timeline, ticks


class CheckedRows:
    """Wraps ``mpc._rows``: every call is compared with :func:`reference_rows`, and the timeline it is given with a
    fresh timeline of the same footsteps (the shared support polygons)."""

    def __init__(self, mpc: SteppingMpc) -> None:
        self.mpc, self.calls, self.moving = mpc, 0, 0
        self._rows = mpc._rows
        mpc._rows = self

    def __call__(self, t, state, timeline, base, adjustable, spare=0):
        got = self._rows(t, state, timeline, base, adjustable, spare)
        want = reference_rows(self.mpc, t, state, timeline, base, adjustable)
        assert len(got[0]) == len(got[1]) + spare and not got[0][len(got[1]):].any()
        for a, b in zip((got[0][:len(got[1])], *got[1:]), want):
            assert a.shape == b.shape
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        fresh = Timeline.from_plan(timeline.plan, timeline.geometry, timeline.omega)
        times = t + np.linspace(0.0, 1.6, 81)
        for a, b in zip(timeline.halfplanes(times), fresh.halfplanes(times)):
            np.testing.assert_array_equal(a, b)
        self.calls += 1
        self.moving += bool(adjustable) and bool(got[0][:, 2 * self.mpc.n:].any())
        return got


def rotated(plan: FootstepPlan, yaw: float) -> FootstepPlan:
    """The same footsteps (positions, times) with every sole turned by ``yaw`` (rad)."""
    return FootstepPlan(tuple(Footstep(s.foot, s.x, s.y, s.yaw + yaw, s.t) for s in plan.steps))


def test_the_vectorized_rows_are_the_phase_by_phase_rows_through_a_push_and_a_change_of_plan():
    """Through a pushed walk (footsteps moved, landed away from their plan, locked: new support phases and new
    timelines) the cached rows equal the rows built phase by phase, and the timelines with moved footsteps have a
    fresh timeline's polygons; then the same MPC on a plan with the same footsteps turned by 0.3 rad (the same
    phases and feet: a stale table of sole sets would keep the old normals), then on the first plan again."""
    plan = walking_plan()
    turned = rotated(plan, 0.3)
    timeline, ticks = recorded_walk(STEPPING, plan)
    turned_timeline, turned_ticks = recorded_walk(STEPPING, turned)
    mpc = SteppingMpc(STEPPING)
    mpc.always_step = True  # the stepping QP at every tick with an adjustable footstep
    checked = CheckedRows(mpc)
    adjusted = 0.0
    for tl, walk in ((timeline, ticks[:700]), (turned_timeline, turned_ticks[500:700]), (timeline, ticks[500:700])):
        for t, state in walk:
            adjusted = max(adjusted, mpc.solve(t, state, tl).max_adjustment)
    assert checked.calls >= 400 and checked.moving >= 400
    assert adjusted > 0.05  # the push moved footsteps (and the timelines with them landed were checked)


def test_a_timeline_with_moved_footsteps_shares_only_the_polygons_of_soles_that_did_not_move():
    """:meth:`SteppingMpc._timeline_at`: a footstep moved once, then again (the same phase, new positions), then
    back to its plan: each timeline's polygons are the ones a fresh timeline builds, never the last ones kept."""
    plan = walking_plan()
    mpc = SteppingMpc(STEPPING)
    timeline = Timeline.from_plan(plan, mpc.geometry, 3.5)
    mpc.solve(0.0, np.zeros((3, 2)), timeline)  # adopts the plan
    planned = np.array([s.position for s in plan.steps])
    times = np.linspace(0.0, plan.last_touchdown + 1.0, 2001)
    for shift in (0.05, 0.08, 0.0, 0.05):
        positions = planned.copy()
        positions[6] += (0.0, shift)
        moved = with_positions(plan, positions)
        shared = mpc._timeline_at(moved, positions, timeline)
        fresh = Timeline.from_plan(moved, mpc.geometry, 3.5)
        for a, b in zip(shared.halfplanes(times), fresh.halfplanes(times)):
            np.testing.assert_array_equal(a, b)
        for k in range(len(fresh.polygons)):
            np.testing.assert_array_equal(shared.polygons[k].vertices, fresh.polygons[k].vertices)


def test_a_change_of_settings_changes_the_rows():
    """The caches live in one MPC, built for its settings: another sole size or margin gives other rows (an MPC
    whose caches outlived its settings would give the same)."""
    plan = walking_plan()
    timeline, ticks = recorded_walk(STEPPING, plan)
    rows = {}
    for name, changes in (("default", {}), ("wider", {"foot_width": 0.12}), ("margin", {"zmp_margin": 0.015})):
        settings = dataclasses.replace(STEPPING, **changes)
        mpc = SteppingMpc(settings)
        mpc.always_step = True
        checked = CheckedRows(mpc)
        tl = Timeline.from_plan(plan, mpc.geometry, timeline.omega)
        for t, state in ticks[540:560]:
            mpc.solve(t, state, tl)
        assert checked.calls == 20
        rows[name] = mpc._rows(*_last_args(mpc, ticks[559], tl))[2]
    assert not np.allclose(rows["default"], rows["wider"]) and not np.allclose(rows["default"], rows["margin"])


def _last_args(mpc: SteppingMpc, tick, timeline):
    t, state = tick
    adjustable = [j for j in range(2, len(mpc._touchdowns))
                  if t + mpc.settings.step_adjustment_lock < mpc._touchdowns[j] <= t + mpc._sample_offsets[-1]]
    return t, state, timeline, mpc._planned.copy(), adjustable


@pytest.mark.parametrize("m", [1, 2, 3, 4, 6, 7])
def test_the_small_cholesky_is_numpys(m):
    rng = np.random.default_rng(m)
    a = rng.standard_normal((m, m))
    S = a @ a.T + 0.1 * np.eye(m)
    np.testing.assert_allclose(_inverse_cholesky(S), np.linalg.inv(np.linalg.cholesky(S)), rtol=1e-12, atol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        _inverse_cholesky(-S)


def test_daqp_matrix_follows_new_extra_rows_of_the_same_layout():
    """:class:`HotDaqp` keeps its constraint matrix while the rows' layout stays: extra rows that are another array
    (the stepping QP's whitened rows, every tick) are written in and reported changed; the same array is not."""
    pytest.importorskip("daqp")
    rng = np.random.default_rng(5)
    n, S, k = 4, 3, 6
    slack = np.array([0, 1, 2, 0, -1, -1])
    hot = HotDaqp()
    first = SoftRows(np.zeros((0, 1, 2)), np.zeros((0, n)), rng.standard_normal((k, 2 * n)), slack, np.ones(S))
    A, changed = hot._matrix(first, S, 2 * n)
    np.testing.assert_array_equal(A[:k, S:], first.extra)
    assert not hot._matrix(first, S, 2 * n)[1]
    second = SoftRows(np.zeros((0, 1, 2)), np.zeros((0, n)), rng.standard_normal((k, 2 * n)), slack, np.ones(S))
    A, changed = hot._matrix(second, S, 2 * n)
    assert changed
    np.testing.assert_array_equal(A[:k, S:], second.extra)
    np.testing.assert_array_equal(A[np.arange(4), slack[:4]], -1.0)
    # And the solve on the second rows is the optimum of the second rows (a stale matrix would solve the first).
    gradient, bound = rng.standard_normal(2 * n), np.full(k, -0.3)
    for rows in (first, second):
        result, _ = hot.solve(rows, gradient, bound, time.perf_counter() + 10.0, time.perf_counter, 1000)
        cold, _ = HotDaqp().solve(rows, gradient, bound, time.perf_counter() + 10.0, time.perf_counter, 1000)
        assert result.solved and cold.solved
        np.testing.assert_allclose(result.x, cold.x, atol=1e-9)


def test_a_plan_with_moved_positions_is_the_checked_plan():
    """:func:`with_positions` builds the plan without the whole :func:`~lipm_mpc_ros.footsteps.check_plan` (only
    positions change): the same plan as :class:`FootstepPlan` builds, values and all, and a position that is not a
    number or too far is still refused by the check."""
    from lipm_mpc_ros.exceptions import PlanError

    plan = walking_plan()
    positions = np.array([s.position for s in plan.steps])
    positions[5] += (0.01, -0.02)
    moved = with_positions(plan, positions)
    checked = FootstepPlan(tuple(Footstep(s.foot, float(x), float(y), s.yaw, s.t)
                                 for s, (x, y) in zip(plan.steps, positions)))
    assert moved == checked and hash(moved) == hash(checked) and moved.steps[4] is plan.steps[4]
    np.testing.assert_array_equal(moved.values, checked.values)
    assert not moved.values.flags.writeable and len(moved) == len(plan)
    for bad in (np.nan, 2e6):
        positions[5, 0] = bad
        with pytest.raises(PlanError):
            with_positions(plan, positions)


def test_sole_sets_are_kept_per_heading_for_every_plan():
    """:meth:`SteppingMpc._sole_set` is kept per tuple of the soles' yaws, across plans: the phases of a straight walk
    share one set per kind (one object), and a plan with the same footsteps turned gets its own soles' sets (a set
    kept per footstep index, or per kind, would keep the straight walk's normals)."""
    plan = walking_plan()
    turned = rotated(plan, 0.3)
    mpc = SteppingMpc(STEPPING)
    for walked in (plan, turned, plan):
        mpc._adopt(walked)
        fresh = SteppingMpc(STEPPING)
        fresh._adopt(walked)
        for feet in ((3,), (5,), (3, 4), (6, 7)):
            for a, b in zip(mpc._sole_set(feet), fresh._sole_set(feet)):
                np.testing.assert_array_equal(a, b)
        assert mpc._sole_set((3,)) is mpc._sole_set((5,)) and mpc._sole_set((3, 4)) is mpc._sole_set((6, 7))
    assert not np.allclose(_adopted(turned)._sole_set((3,))[0], _adopted(plan)._sole_set((3,))[0])


def _adopted(plan: FootstepPlan) -> SteppingMpc:
    mpc = SteppingMpc(STEPPING)
    mpc._adopt(plan)
    return mpc


def test_reference_sensitivities_shared_by_shape_are_each_footsteps_own():
    """:meth:`SteppingMpc._sensitivities` keeps one sensitivity per hat shape (the step's duration, the final
    stance's share) and shifts it to each footstep's touchdown: on a plan whose steps last 0.7, 0.8 or 0.9 s, then on
    the regular straight walk, every footstep's columns are its own :func:`reference_sensitivity`'s (a cache that
    ignored the duration, or shifted by another footstep's touchdown, would give another footstep's), and footsteps
    of one shape share one."""
    from lipm_mpc_ros.stepping_mpc import hat_shape, reference_sensitivity

    plan = walking_plan()
    durations = np.array([0.0, 1.0] + [0.7, 0.8, 0.9] * 4)[:len(plan.steps)]
    uneven = FootstepPlan(tuple(Footstep(s.foot, s.x, s.y, s.yaw, float(t))
                                for s, t in zip(plan.steps, np.cumsum(durations))))
    mpc = SteppingMpc(STEPPING)
    omega = 3.5
    for walked in (uneven, plan, uneven):
        mpc._adopt(walked)
        ds = mpc.geometry.double_support_duration
        last = len(walked.steps) - 1
        for adjustable in ([2, 3], [4, 5, 6], [last - 1, last], [last - 2]):
            times = walked.steps[adjustable[0]].t - 0.3 + np.arange(16) * 0.1
            got = mpc._sensitivities(adjustable, times, omega)
            for column, j in enumerate(adjustable):
                zmp, com, velocity, dcm = reference_sensitivity(walked, j, ds, omega).at(times)
                want = np.concatenate([zmp, velocity, com, [dcm]])
                np.testing.assert_allclose(got[:, column], want, rtol=0, atol=1e-12)
                assert np.abs(want).max() > 0.1
    shapes = {hat_shape(plan, j) for j in range(2, len(plan.steps))}
    assert len(shapes) == 3  # the inner steps (one duration once rounded), the one before the last, the last


def test_daqp_keeps_a_model_per_shape_and_each_answers_its_own_rows():
    """:class:`HotDaqp` keeps one daqp model per shape of the QP, its variables padded to VARIABLE_BLOCK (the
    stepping QP's footstep count, the fixed MPC's constraint points come and go): alternating between shapes, and
    between variable counts that share a padded shape, each solve is the cold optimum of its own rows (a matrix or
    model of another shape, or padding that moved a variable, would answer another QP) and a shape that comes back
    finds its model kept (not set up again); at most HOT_MODELS shapes are kept."""
    pytest.importorskip("daqp")
    from lipm_mpc_ros.qp_solvers import HOT_MODELS, VARIABLE_BLOCK

    rng = np.random.default_rng(11)
    S, k = 3, 6
    slack = np.array([0, 1, 2, 0, -1, -1])
    hot = HotDaqp()
    models = {}

    def solve(n):
        rows = SoftRows(np.zeros((0, 1, 2)), np.zeros((0, n)), rng.standard_normal((k, 2 * n)), slack, np.ones(S))
        gradient, bound = rng.standard_normal(2 * n), np.full(k, -0.3)
        result, _ = hot.solve(rows, gradient, bound, time.perf_counter() + 10.0, time.perf_counter, 1000)
        cold, _ = HotDaqp().solve(rows, gradient, bound, time.perf_counter() + 10.0, time.perf_counter, 1000)
        assert result.solved and cold.solved and len(result.x) == 2 * n + S
        np.testing.assert_allclose(result.x, cold.x, atol=1e-9)
        models.setdefault(-(-2 * n // VARIABLE_BLOCK), set()).add(id(hot._slots[next(reversed(hot._slots))].model))

    for turn in range(3):
        for n in (4, 5, 6, 8, 12 if turn == 2 else 4):  # 2n = 10, 12 and 16 share a padded shape; 24 comes last
            solve(n)
    assert all(len(ids) == 1 for ids in models.values()) and len(models) == 3 and len(hot._slots) == 3
    for n in range(16, 16 + 4 * HOT_MODELS, 4):  # HOT_MODELS more shapes: the oldest go
        solve(n)
    assert len(hot._slots) == HOT_MODELS


def test_the_row_layout_follows_the_adjustable_footsteps_and_the_timelines_rows():
    """:meth:`SteppingMpc._row_layout` is kept while the points' phases, the timeline's real rows and the adjustable
    footsteps stay: the same tick's rows with another set of adjustable footsteps, then on a timeline whose double
    support has fewer edges (a footstep straight ahead of the other: a 4-edge hull), are each the rows built phase by
    phase (a layout kept on the phases alone would give the last call's)."""
    plan = walking_plan()
    mpc = SteppingMpc(STEPPING)
    geometry = mpc.geometry
    timeline = Timeline.from_plan(plan, geometry, 3.5)
    t, state = 4.25, np.array([[2.0, 0.0], [0.3, 0.0], [0.0, 0.0]])
    mpc.solve(t, state, timeline)  # adopts the plan
    base = mpc._planned.copy()
    ahead = base.copy()
    ahead[5, 1] = ahead[4, 1]  # footstep 5 straight ahead of 4: their double support is a rectangle
    aligned = Timeline.from_plan(with_positions(plan, ahead), geometry, 3.5)
    counts = set()
    for tl, positions, adjustable in ((timeline, base, [6, 7]), (timeline, base, [7]), (aligned, ahead, [7]),
                                      (timeline, base, [7])):
        got = mpc._rows(t, state, tl, positions, adjustable)
        want = reference_rows(mpc, t, state, tl, positions, adjustable)
        for a, b in zip(got, want):
            assert a.shape == b.shape
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        counts.add((len(got[1]), got[0].shape[1]))
    assert len(counts) == 3  # the three calls differ in rows or columns: the check has teeth
