"""Each robot ships its own sized versions of the example plans (issue 21): ``config/plans/talos/`` has the
plans of ``config/plans/g1/`` (straight, turning, lateral, backward, stop-and-go), sized for TALOS, and
TALOS walks each one to its end closed loop in MuJoCo: 0 falls, every footstep landed within 2 cm of the plan,
stance soles flat (tilt < 2°). The controller's time budget is large: no verdict depends on the machine.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from lipm_mpc_ros.body.preset import PLANS_DIR, load_preset
from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import load_plan

TALOS_PLANS = sorted((PLANS_DIR / "talos").glob("*.yaml"))


def test_talos_has_a_version_of_every_g1_example_plan():
    assert {p.stem for p in TALOS_PLANS} == {p.stem for p in (PLANS_DIR / "g1").glob("*.yaml")}
    assert {p.stem for p in TALOS_PLANS} >= {"straight", "turning", "lateral", "backward", "walk_and_stop"}


@pytest.mark.parametrize("path", TALOS_PLANS, ids=lambda p: p.stem)
def test_talos_plans_are_sized_for_talos(path):
    """The controller with TALOS's settings accepts each plan; the stance is the preset's foot spacing, the
    soles never overlap (feet at least a sole width and 2 cm apart) and no step is longer than 0.25 m."""
    preset = load_preset("talos")
    plan = load_plan(path)
    WalkingController(preset.controller_settings()).check_plan(plan)
    first, second = plan.steps[0].position, plan.steps[1].position
    assert np.linalg.norm(first - second) == pytest.approx(preset.foot_spacing)
    for before, after in zip(plan.steps, plan.steps[1:]):
        c, s = math.cos(before.yaw), math.sin(before.yaw)
        dx, dy = after.position - before.position
        along, across = abs(c * dx + s * dy), abs(-s * dx + c * dy)
        assert across >= preset.sole.width + 0.02, f"{path.name}: t = {after.t}: soles {across:.3f} m apart"
        assert along <= 0.25 + 1e-9, f"{path.name}: t = {after.t}: a step of {along:.3f} m"


@pytest.mark.slow
@pytest.mark.parametrize("path", TALOS_PLANS, ids=lambda p: p.stem)
def test_talos_walks_each_of_its_plans_to_the_end(path):
    pytest.importorskip("mujoco")
    pytest.importorskip("mink")
    from lipm_mpc_ros.body.walk import walk_body

    preset = load_preset("talos")
    plan = load_plan(path)
    walked = walk_body(plan, preset, preset.controller_settings(values={"solver_time_budget": 10.0}))
    assert not walked.fell and walked.completed, f"{path.name}: fell at {walked.fell_at}"
    assert walked.steps_walked == len(plan.steps) - 2
    assert walked.max_landing_error < 0.02
    assert math.degrees(float(walked.stance_tilt.max())) < 2.0
