"""Push recovery: the capturability LP, and the closed loop against it (issue 4).

The LP (:mod:`lipm_mpc_ros.capturability`) is checked against a closed form,
for exactness (grid independence, a witness ZMP path that really catches the
push) and for monotonicity; the closed loop (``bench push --quick``
bisection) pins the MPC's survivable push as a ratio of the LP's limit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lipm_mpc_ros.benchmarks.push import (
    DIRECTIONS,
    QUICK_TOLERANCE,
    UPPER_FACTOR,
    bisect,
    default_scenario,
    push_time,
    survives,
)
from lipm_mpc_ros.capturability import CapturabilityError, capturable, push_limit, zmp_grid
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, walking_plan
from lipm_mpc_ros.model import LipmModel
from lipm_mpc_ros.timeline import FootGeometry, Timeline

OMEGA = LipmModel().omega
LATERAL, FORWARD = (np.array(DIRECTIONS[k]) for k in ("lateral", "forward"))
#: The MPC's survivable push over the limit with the default settings, measured (README "Robustness"):
#: lateral 0.815 (``bench push``; 0.79 with the quick bisection's 10 mm/s), forward 0.903. The floors
#: keep a margin below. Lateral stays under the issue's 90 % because of ``zmp_margin`` (1 cm of a 10 cm
#: sole): the same LP on the shrunk polygons gives 0.83, of which the MPC reaches 98 %.
MPC_LATERAL_RATIO_FLOOR = 0.90
MPC_FORWARD_RATIO_FLOOR = 0.90


def timeline(plan: FootstepPlan | None = None, foot_width: float = 0.1, foot_length: float = 0.2) -> Timeline:
    return Timeline.from_plan(plan or walking_plan(), FootGeometry(foot_length, foot_width, 0.1), OMEGA)


T_PUSH = push_time(walking_plan(), 0.1)


# ------------------------------------------------------------------ the LP
def test_standing_limit_is_the_distance_to_the_edge_times_omega():
    """Both feet down for good: the DCM may move up to the polygon's edge, ``Δv = ω d``."""
    stance = FootstepPlan((Footstep("right", 0.0, -0.1, 0.0, 0.0), Footstep("left", 0.0, 0.1, 0.0, 0.0)))
    line = timeline(stance)
    for direction, distance in (((0.0, 1.0), 0.15), ((0.0, -1.0), 0.15), ((1.0, 0.0), 0.1), ((-1.0, 0.0), 0.1)):
        result = push_limit(line, 1.0, np.array(direction))
        assert result.limit == pytest.approx(OMEGA * distance, rel=1e-6), direction
    diagonal = push_limit(line, 1.0, np.array([1.0, 1.0])).limit  # the corner (0.1, 0.15)
    assert diagonal == pytest.approx(OMEGA * 0.1 * np.sqrt(2), rel=1e-6)


def test_limit_does_not_depend_on_the_grid():
    """Exact: one ZMP per support phase reaches what a 5 ms grid reaches."""
    line = timeline()
    for direction in (LATERAL, -LATERAL, FORWARD):
        fine = push_limit(line, T_PUSH, direction, grid_step=0.005).limit
        coarse = push_limit(line, T_PUSH, direction, grid_step=10.0).limit
        longer = push_limit(line, T_PUSH, direction, grid_step=0.01, settle_time=5.0).limit
        assert coarse == pytest.approx(fine, abs=1e-6) and longer == pytest.approx(fine, abs=1e-6)


def test_push_at_the_limit_is_capturable_and_five_percent_more_is_not():
    line = timeline()
    nominal = line.dcm_reference(np.array([T_PUSH]))[0]
    for direction in (LATERAL, -LATERAL, FORWARD):
        limit = push_limit(line, T_PUSH, direction).limit
        assert limit > 0.1
        assert capturable(line, T_PUSH, nominal)
        assert capturable(line, T_PUSH, nominal + 0.999 * limit * direction / OMEGA)
        assert not capturable(line, T_PUSH, nominal + 1.05 * limit * direction / OMEGA)


def test_witness_zmp_path_catches_the_push():
    """The LP's ZMP path is inside every polygon and brings the pushed DCM to rest in the final stance."""
    line = timeline()
    result = push_limit(line, T_PUSH, LATERAL)
    grid = result.grid
    for zmp, polygon in zip(result.zmp, grid.polygons):
        assert polygon.signed_distance(zmp) <= 1e-7
    assert grid.final_polygon.signed_distance(result.dcm[-1]) <= 1e-7
    assert np.allclose(result.dcm[0], result.pushed_dcm, atol=1e-7)
    # Forward integration of ξ' = ω (ξ - z) with that ZMP stays bounded (tiny drift from round-off).
    xi = result.pushed_dcm.copy()
    for k, zmp in enumerate(result.zmp):
        dt = grid.times[k + 1] - grid.times[k]
        xi = zmp + np.exp(OMEGA * dt) * (xi - zmp)
    assert np.linalg.norm(xi - result.dcm[-1]) < 1e-3
    assert np.sum(grid.weights) + grid.final_weight == pytest.approx(1.0)


@pytest.mark.parametrize("direction, key", [(LATERAL, "foot_width"), (FORWARD, "foot_length")])
def test_limit_grows_with_the_foot(direction, key):
    sizes = [0.04, 0.07, 0.1, 0.13] if key == "foot_width" else [0.1, 0.15, 0.2, 0.25]
    limits = [push_limit(timeline(**{key: size}), T_PUSH, direction).limit for size in sizes]
    assert all(b > a + 1e-3 for a, b in zip(limits, limits[1:])), limits


def test_tolerance_and_margin_move_the_limit_by_omega_per_metre():
    """Widening every polygon by ``d`` lets the DCM go ``d`` further: ``ω d`` more push (within the step)."""
    line = timeline()
    base = push_limit(line, T_PUSH, LATERAL).limit
    wider = push_limit(line, T_PUSH, LATERAL, tolerance=0.001).limit
    narrower = push_limit(line, T_PUSH, LATERAL, tolerance=-0.01).limit
    assert base < wider < base + 0.0015 * OMEGA
    assert base - 0.0115 * OMEGA < narrower < base


def test_uncapturable_nominal_state_and_no_feet_are_errors():
    line = timeline()
    with pytest.raises(CapturabilityError, match="not capturable"):
        push_limit(line, T_PUSH, LATERAL, nominal_dcm=np.array([1.0, -1.0]))
    with pytest.raises(CapturabilityError, match="no footstep plan"):
        zmp_grid(Timeline.standing(np.zeros(2), OMEGA), 0.0)
    with pytest.raises(ValueError, match="direction"):
        push_limit(line, T_PUSH, np.zeros(2))


# -------------------------------------------------------- the closed loop
@pytest.fixture(scope="module")
def scenario():
    return default_scenario()


@pytest.fixture(scope="module")
def lateral_limit(scenario):
    return push_limit(scenario.timeline, scenario.t_push, LATERAL).limit


def test_mpc_survives_its_floor_ratio_of_the_limit_and_twice_preview(scenario, lateral_limit):
    mpc = bisect(scenario, scenario.settings, LATERAL, UPPER_FACTOR * lateral_limit, QUICK_TOLERANCE)
    print(f"lateral limit {lateral_limit:.4f} m/s; MPC survives {mpc.survived:.4f} ({mpc.survived / lateral_limit:.3f})")
    assert mpc.survived / lateral_limit >= MPC_LATERAL_RATIO_FLOOR
    assert mpc.failed is not None and mpc.failed <= UPPER_FACTOR * lateral_limit
    # MPC >= 2x preview: preview control does not survive half of what the MPC survives.
    preview = dataclasses.replace(scenario.settings, method="preview")
    assert not survives(scenario, preview, 0.5 * mpc.survived * LATERAL)
    assert survives(scenario, preview, 0.0 * LATERAL)


def test_mpc_forward_ratio(scenario):
    limit = push_limit(scenario.timeline, scenario.t_push, FORWARD).limit
    # One run just above the floor: cheaper than a bisection.
    assert survives(scenario, scenario.settings, MPC_FORWARD_RATIO_FLOOR * limit * FORWARD)


def test_no_controller_survives_well_beyond_the_limit(scenario, lateral_limit):
    """The limit is an upper bound for every controller (the survival rule tolerates 1 mm, ω × 1 mm of push)."""
    for method in ("proxqp", "riccati"):
        settings = dataclasses.replace(scenario.settings, method=method)
        assert not survives(scenario, settings, 1.05 * lateral_limit * LATERAL), method
