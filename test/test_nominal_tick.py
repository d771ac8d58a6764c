"""The nominal (unconstrained) tick's caches in :class:`~lipm_mpc_ros.mpc.WalkingMpc` (issue 20).

The MPC keeps the last timeline's phase starts as a list (:meth:`WalkingMpc.constraint_points` bisects it) and
writes each tick's state and references into one input array of its condensed law: with several timelines and
states in turn, each tick is what a fresh MPC gives, to the bit, and no earlier answer changes; so are a deep
copy's ticks.
"""

import copy

import numpy as np

from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.mpc import WalkingMpc
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.timeline import FootGeometry, Timeline


def _timelines(omega: float) -> list[Timeline]:
    """Two timelines of as many phases whose phase changes are at other instants (other double supports)."""
    plan = walking_plan()
    return [Timeline.from_plan(plan, FootGeometry(double_support_duration=ds), omega) for ds in (0.1, 0.13)]


def test_constraint_points_follow_the_timeline_they_are_asked_for():
    """Phase changes inside the first sample's intervals, with two timelines in turn: each tick's constraint
    points are those of an MPC that only ever saw that timeline (the cached phase starts are the timeline's)."""
    settings = ControllerSettings()
    mpc = WalkingMpc(settings)
    timelines = _timelines(mpc.model.omega)
    alone = [WalkingMpc(settings) for _ in timelines]
    with_changes, differ = [0, 0], 0
    for t in np.arange(0.9, 3.0, 0.01) + 0.003:  # off the 0.01 grid of the phase changes: inside intervals
        got = [mpc.constraint_points(t, timeline) for timeline in timelines]
        for k, (timeline, points) in enumerate(zip(timelines, got)):
            expected = alone[k].constraint_points(t, timeline)
            for name, value in expected._asdict().items():
                np.testing.assert_array_equal(getattr(points, name), value, err_msg=f"{name} at t = {t}")
            with_changes[k] += len(points.times) > mpc.n_points
        differ += not np.array_equal(got[0].times, got[1].times)
    assert min(with_changes) >= 10 and differ >= 10, (with_changes, differ)


def test_the_condensed_laws_input_array_is_rewritten_each_tick_and_never_handed_out():
    """Unconstrained ticks from other states and timelines in turn on one MPC: each is a fresh MPC's answer to
    the bit (the whole input array written each tick), and the answers returned before stay as they were (the
    product is a new array each tick, the input array never in a Solution)."""
    settings = ControllerSettings()
    mpc = WalkingMpc(settings)
    timelines = _timelines(mpc.model.omega)
    rng = np.random.default_rng(7)
    kept = []
    for t in np.arange(0.5, 4.0, 0.07):
        for timeline in timelines:
            com, velocity = timeline.com_reference(np.array([t]))
            state = np.vstack([com, velocity, [[0.0, 0.0]]]) + rng.normal(size=(3, 2)) * [[1e-3], [1e-3], [1e-2]]
            solution = mpc.solve(t, state, timeline)
            expected = WalkingMpc(settings).solve(t, state, timeline)
            if solution.source != "unconstrained":
                continue
            for name in ("jerk", "jerks", "states", "zmp", "times", "objective", "max_violation"):
                np.testing.assert_array_equal(getattr(solution, name), getattr(expected, name), err_msg=name)
            np.testing.assert_array_equal(solution.times, mpc.horizon.sample_times(t))
            kept.append((solution, expected))
    assert len(kept) >= 50
    for solution, expected in kept:
        for name in ("jerk", "jerks", "states", "zmp", "times"):
            np.testing.assert_array_equal(getattr(solution, name), getattr(expected, name), err_msg=name)


def test_a_copy_of_the_mpc_plans_as_a_fresh_one():
    """A deep copy (as the stepping MPC and the solvers' copies make) after some ticks: its ticks from other states
    are a fresh MPC's, to the bit (its input array is its own and fed whole each tick), and the original's too."""
    settings = ControllerSettings()
    mpc = WalkingMpc(settings)
    timeline = _timelines(mpc.model.omega)[0]
    com, velocity = timeline.com_reference(np.array([1.0]))
    mpc.solve(1.0, np.vstack([com, velocity, [[0.0, 0.0]]]), timeline)
    copied = copy.deepcopy(mpc)
    compared = 0
    for t in np.arange(1.2, 3.0, 0.11):
        com, velocity = timeline.com_reference(np.array([t]))
        state = np.vstack([com, velocity, [[0.0, 0.0]]])
        expected = WalkingMpc(settings).solve(t, state, timeline)
        for solver in (copied, mpc):
            solution = solver.solve(t, state, timeline)
            if solution.source == expected.source == "unconstrained":
                np.testing.assert_array_equal(solution.jerks, expected.jerks)
                np.testing.assert_array_equal(solution.states, expected.states)
                compared += 1
    assert compared >= 20
