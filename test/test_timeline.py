"""Footstep plans, support polygons over time, and the references."""

import numpy as np
import pytest

from lipm_mpc_ros.exceptions import PlanError
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, plan_from_dict, walking_plan
from lipm_mpc_ros.model import LipmModel
from lipm_mpc_ros.support_polygon import convex_hull, double_support, sole
from lipm_mpc_ros.timeline import FootGeometry, Timeline

OMEGA = LipmModel().omega
GEOMETRY = FootGeometry(0.2, 0.1, 0.1)


def same_polygon(a, b):
    return a is not None and sorted(map(tuple, np.round(a.vertices, 9))) == sorted(map(tuple, np.round(b.vertices, 9)))


def test_support_phases_follow_the_timing_model():
    plan = walking_plan(steps=4, turn_per_step=0.2)
    tl = Timeline.from_plan(plan, GEOMETRY, OMEGA)
    soles = [sole(s.x, s.y, s.yaw, 0.2, 0.1) for s in plan.steps]
    t = [s.t for s in plan.steps]
    ds = GEOMETRY.double_support_duration
    assert same_polygon(tl.support_polygon(-5.0), double_support(soles[0], soles[1]))
    assert same_polygon(tl.support_polygon(t[1] + ds - 1e-6), double_support(soles[0], soles[1]))
    for i in range(2, len(plan)):
        assert same_polygon(tl.support_polygon(t[i] - 1e-6), soles[i - 1]), i  # single support
        assert same_polygon(tl.support_polygon(t[i] + 1e-6), double_support(soles[i - 1], soles[i])), i
    assert same_polygon(tl.support_polygon(t[-1] + 100.0), double_support(soles[-2], soles[-1]))


def test_rotated_sole_halfplanes():
    polygon = sole(0.3, -0.1, 0.4, 0.2, 0.1)
    assert polygon.contains([0.3, -0.1])
    corner = polygon.vertices[0]
    assert abs(polygon.signed_distance(corner)) < 1e-12
    outward = corner + 0.01 * (corner - polygon.centroid) / np.linalg.norm(corner - polygon.centroid)
    assert polygon.signed_distance(outward) == pytest.approx(0.01, rel=1e-9)
    normals, offsets = polygon.padded_halfplanes(margin=0.01)
    assert normals.shape == (8, 2) and np.isinf(offsets[4:]).all()
    np.testing.assert_allclose(np.linalg.norm(normals[:4], axis=1), 1.0)
    hull = convex_hull(np.vstack([polygon.vertices, [[0.3, -0.1]]]))
    assert len(hull.vertices) == 4


def test_references_are_consistent_lipm_solutions():
    plan = walking_plan(turn_per_step=0.15)
    tl = Timeline.from_plan(plan, GEOMETRY, OMEGA)
    times = np.linspace(-1.0, plan.last_touchdown + 4.0, 400)
    com, velocity = tl.com_reference(times)
    np.testing.assert_allclose(tl.dcm_reference(times), com + velocity / OMEGA, atol=1e-12)
    h = 1e-6
    com2, velocity2 = tl.com_reference(times + h)
    np.testing.assert_allclose((com2 - com) / h, velocity, atol=1e-4)
    np.testing.assert_allclose((velocity2 - velocity) / h, OMEGA**2 * (com - tl.zmp_reference(times)), atol=1e-3)
    np.testing.assert_allclose(com[-1], plan.final_stance_center, atol=1e-3)
    # The ZMP reference sits on the single-support sole's centre.
    s = plan.steps
    np.testing.assert_allclose(tl.zmp_reference(np.array([(s[3].t + s[4].t) / 2 + 0.05]))[0], s[3].position)


def step(foot, t, x=0.0, y=0.0):
    return {"foot": foot, "x": x, "y": y, "yaw": 0.0, "t": t}


@pytest.mark.parametrize("data, field", [
    ({"steps": [step("left", 0.0)]}, "steps"),
    ({"steps": [step("left", 0.0), step("left", 1.0)]}, "steps[1].foot"),
    ({"steps": [step("left", 1.0), step("right", 0.5)]}, "steps[1].t"),
    ({"steps": [step("left", 0.0), step("right", 1.0), step("left", 1.0)]}, "steps[2].t"),
    ({"steps": [step("left", 0.0), step("middle", 1.0)]}, "steps[1].foot"),
    ({"steps": [step("left", 0.0), {"foot": "right", "x": "a", "y": 0, "t": 1}]}, "steps[1].x"),
    ({"steps": [step("left", 0.0), {"foot": "right", "y": 0, "t": 1}]}, "steps[1].x"),
    ({"stepz": []}, "steps"),
])
def test_malformed_plans_name_the_field(data, field):
    with pytest.raises(PlanError) as error:
        plan_from_dict(data)
    assert error.value.field == field


def test_plan_limits_and_single_support_shorter_than_double_support():
    plan = walking_plan(steps=3)
    with pytest.raises(PlanError, match="max_plan_steps"):
        plan.check_limits(max_steps=4, max_step_length=1.0)
    with pytest.raises(PlanError, match="max_step_length"):
        plan.check_limits(max_steps=100, max_step_length=0.2)
    tight = FootstepPlan((Footstep("right", 0, -0.1, 0, 0), Footstep("left", 0, 0.1, 0, 1.0),
                          Footstep("right", 0.2, -0.1, 0, 1.05)))
    with pytest.raises(PlanError, match="double_support_duration"):
        Timeline.from_plan(tight, GEOMETRY, OMEGA)


# ------------------------------------------------------------- the per-tick lookups (issue 20)
def brute_support_index(tl: Timeline, times: np.ndarray) -> np.ndarray:
    """The definition, one time at a time: the phase at ``t``; within PHASE_TOLERANCE of phase changes, the
    smallest polygon of the phases that meet there."""
    from lipm_mpc_ros.timeline import PHASE_TOLERANCE

    starts = tl.phase_starts
    out = []
    for t in times:
        before = int(np.searchsorted(starts, t - PHASE_TOLERANCE, "right")) - 1
        after = int(np.searchsorted(starts, t + PHASE_TOLERANCE, "right")) - 1
        phases = range(before, after + 1)
        out.append(min(phases, key=lambda k: tl.polygons[k].area))
    return np.array(out)


@pytest.mark.parametrize("double_support", [0.1, 0.0, 0.25], ids=["ds-0.1", "ds-0 (zero-length phases)", "ds-0.25"])
def test_support_index_is_the_smallest_polygon_at_every_phase_change(double_support):
    """One search per call (issue 20: the per-time loop was a third of the tick) and the same answer as the
    definition: on and around every phase change (at, within and just past the tolerance), on the tick grid
    and off it, in shuffled order, with zero-length phases (no double support) too."""
    plan = walking_plan(turn_per_step=0.2)
    tl = Timeline.from_plan(plan, FootGeometry(0.2, 0.1, double_support), OMEGA)
    changes = tl.phase_starts[1:]
    rng = np.random.default_rng(3)
    times = np.concatenate([changes + d for d in (0.0, 1e-7, -1e-7, 0.99e-7, -0.99e-7, 1.01e-7, -1.01e-7, 1e-9)]
                           + [np.arange(-1.0, plan.last_touchdown + 2.0, 0.01),
                              rng.uniform(-1.0, plan.last_touchdown + 2.0, 2000)])
    rng.shuffle(times)
    expected = brute_support_index(tl, times)
    np.testing.assert_array_equal(tl.support_index(times), expected)
    normals, offsets = tl.halfplanes(times)
    for k in np.flatnonzero(np.isin(expected, np.unique(expected)[:6])):
        n, o = tl.polygons[expected[k]].padded_halfplanes()
        np.testing.assert_array_equal(normals[k], n)
        np.testing.assert_array_equal(offsets[k], o)


def test_reference_values_are_the_references_in_one_array():
    """``reference_values`` (the MPC's one call per tick: ZMP, CoM, CoM velocity as (n, 3, 2)) is
    ``references``, and writes into a given array; far from the origin of time too (1e4 s)."""
    for plan in (walking_plan(turn_per_step=0.15), walking_plan().shifted(1e4)):
        tl = Timeline.from_plan(plan, GEOMETRY, OMEGA)
        times = plan.steps[0].t + np.linspace(-2.0, plan.last_touchdown - plan.steps[0].t + 3.0, 333)
        values = tl.reference_values(times)
        for k, reference in enumerate(tl.references(times)):
            np.testing.assert_array_equal(values[:, k], reference)
        out = np.empty((len(times), 3, 2))
        assert tl.reference_values(times, out=out) is out
        np.testing.assert_array_equal(out, values)
        # The closed forms stay consistent there: ξ = c + c'/ω.
        np.testing.assert_allclose(tl.dcm_reference(times), values[:, 1] + values[:, 2] / OMEGA, atol=1e-9)


def test_a_moved_timeline_is_the_timeline_of_the_moved_plan():
    """:meth:`Timeline.moved` copies the half-planes, areas and resolved phase changes of the phases whose soles did
    not move: after a footstep moves (from a timeline whose horizon is built), moves again (from the moved timeline)
    and comes back, every half-plane, polygon and reference is what :meth:`Timeline.from_plan` builds anew (a copy
    that kept a moved phase's polygon, or a window at its phase change, would give the old sole)."""
    geometry = FootGeometry()
    plan = walking_plan()
    planned = np.array([s.position for s in plan.steps])
    times = np.linspace(-0.5, plan.last_touchdown + 1.0, 1501)
    changes = np.concatenate([plan.values[2:, 3], plan.values[1:-1, 3] + geometry.double_support_duration])
    times = np.sort(np.concatenate([times, changes, changes + 5e-8]))  # at the phase changes too
    source = Timeline.from_plan(plan, geometry, 3.5)
    source.halfplanes(times)  # every phase built: the copy has something to copy
    for step, shift in ((6, (0.03, 0.05)), (6, (-0.02, 0.08)), (7, (0.0, -0.04)), (6, (0.0, 0.0))):
        positions = np.array([s.position for s in source.plan.steps])
        positions[step] = planned[step] + shift
        moved = source.moved(plan.with_positions(positions))
        fresh = Timeline.from_plan(moved.plan, geometry, 3.5)
        for a, b in zip(moved.halfplanes(times), fresh.halfplanes(times)):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(moved.support_index(times), fresh.support_index(times))
        for a, b in zip(moved.references(times), fresh.references(times)):
            np.testing.assert_array_equal(a, b)
        for k in range(len(fresh.polygons)):
            np.testing.assert_array_equal(moved.polygons[k].vertices, fresh.polygons[k].vertices)
        source = moved
    later = plan.values.copy()
    later[5, 3] += 0.05
    with pytest.raises(ValueError, match="times and yaws"):
        source.moved(FootstepPlan(tuple(Footstep(s.foot, s.x, s.y, s.yaw, float(t))
                                        for s, t in zip(plan.steps, later[:, 3]))))
    with pytest.raises(ValueError, match="from_plan"):
        Timeline.standing(np.zeros(2), 3.5).moved(plan)
