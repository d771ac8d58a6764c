"""The leg's reach from the CoM as stepping constraints (``com_reach_length``, ``com_reach_width``; issue 21).

A leg puts its foot only so far from the body it carries: the stepping MPC keeps each adjusted footstep within
``com_reach_*`` of the CoM at its touchdown (as the last tick planned it). Judged on the LIPM robot from the
footsteps where it really touched down and its true CoM at that instant.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from lipm_mpc_ros.footstep_reach import com_reach_rows
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, load_plan
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk

REPO = Path(__file__).resolve().parents[1]
#: G1's stop-and-go walk and its size (config/robots/g1.yaml), stepping with a budget the load cannot reach.
PLAN = load_plan(REPO / "config" / "plans" / "g1" / "walk_and_stop.yaml")
G1 = dataclasses.replace(ControllerSettings(), com_height=0.66, foot_length=0.1752, foot_width=0.075,
                         zmp_margin=0.015, swing_height=0.04, step_adjustment=True, solver_time_budget=30.0)
PUSH = Push(2.25, 0.0, -0.2)  # mid single support, the left foot in the air, pushed away from it


def test_the_rows_bound_a_footstep_from_the_com_in_its_own_yaw_frame_towards_its_own_side():
    plan = FootstepPlan((Footstep("right", 0.0, -0.1, 0.0, 0.0), Footstep("left", 0.0, 0.1, 0.0, 1.0),
                         Footstep("right", 0.2, -0.1, 0.5 * np.pi, 1.8)))
    A, b = com_reach_rows(plan, [2], np.array([[1.0, 2.0]]), 0.3, 0.25)
    # Turned 90°: forward is +y, the right foot's own side (its -y) is +x.
    inside = np.array([1.0 + 0.24, 2.0 + 0.29])
    assert (A @ inside <= b).all()
    assert (A @ np.array([1.0 + 0.26, 2.0]) > b).any() and (A @ np.array([1.0, 2.0 - 0.31]) > b).any()
    assert (A @ np.array([1.0 - 0.5, 2.0]) <= b).all()  # towards the other side: the step width rows' business
    assert com_reach_rows(plan, [2], np.array([[1.0, 2.0]]), 0.0, 0.0)[0].shape == (0, 2)


def touchdown_offsets(settings: ControllerSettings) -> np.ndarray:
    """Each footstep landed after the push: (forward, towards its side) from the true CoM at its touchdown, m."""
    result = simulate_walk(PLAN, settings, RobotOptions(pushes=(PUSH,)))
    assert result.completed and result.max_zmp_violation <= 1e-3
    time, com = np.asarray(result.time), np.asarray(result.com)
    rows = []
    for step in result.steps_taken.steps[3:]:
        c = com[np.searchsorted(time, step.t)]
        rows.append([abs(step.position[0] - c[0]), (1.0 if step.foot == "left" else -1.0) * (step.position[1] - c[1])])
    return np.array(rows)


def test_the_mpc_lands_the_adjusted_footsteps_within_the_legs_reach_of_the_com():
    free = touchdown_offsets(G1)
    assert free[:, 0].max() > 0.088  # the catch steps land 89-92 mm ahead of the CoM
    bounded = touchdown_offsets(dataclasses.replace(G1, com_reach_length=0.08))
    assert bounded[:, 0].max() <= 0.08 + 0.002  # (the rows use the CoM the last tick planned)


@pytest.mark.parametrize("name", ["com_reach_length", "com_reach_width"])
def test_a_negative_reach_is_refused(name):
    from lipm_mpc_ros.exceptions import SettingsError
    from lipm_mpc_ros.settings import with_values

    with pytest.raises(SettingsError, match=name):
        with_values(ControllerSettings(), {name: -0.1})
