"""A second robot of another size walks with only its own preset (issue 21): the PAL TALOS (90 kg, CoM at
0.85 m, soles 0.21 x 0.124 m) walks a few steps closed loop in MuJoCo, every footstep landed within 2 cm, feet
flat, the CoP inside the soles, deterministically; and the body's code names nothing of G1 (its links, joints,
model file or name come from config/robots/g1.yaml only)."""
from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("mujoco")
pytest.importorskip("mink")

from lipm_mpc_ros.body.preset import PLANS_DIR, load_preset  # noqa: E402
from lipm_mpc_ros.body.stabilizer import stabilizer_settings  # noqa: E402
from lipm_mpc_ros.body.walk import walk_body  # noqa: E402
from lipm_mpc_ros.footsteps import load_plan, walking_plan  # noqa: E402
from lipm_mpc_ros.simulation import Push  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PLAN = walking_plan(steps=3, step_length=0.15, step_width=0.2)


@pytest.fixture(scope="module")
def talos():
    return load_preset("talos")


def walk(preset, duration=None):
    settings = preset.controller_settings(values={"solver_time_budget": 10.0})
    return walk_body(PLAN, preset, settings, duration=duration)


@pytest.fixture(scope="module")
def walked(talos):
    return walk(talos, duration=PLAN.last_touchdown - PLAN.steps[0].t + 0.6)


def test_talos_walks_a_few_steps_with_its_own_preset(talos, walked):
    assert walked.settings.com_height == 0.85 and walked.settings.foot_length == 0.21  # the preset's, not G1's
    assert walked.settings.foot_width == 0.124
    assert not walked.fell and walked.completed and walked.steps_walked == 3
    assert walked.max_landing_error < 0.02
    assert np.degrees(walked.stance_tilt.max()) < 2.0
    assert np.nanmin(walked.cop_margin) > 0.0
    assert np.median(walked.forces.sum(axis=1)) == pytest.approx(90.27 * 9.81, rel=0.05)  # a 90 kg body
    assert np.allclose(walked.com[:, 2], 0.85, atol=0.03)
    assert np.linalg.norm(walked.com[-1, :2] - PLAN.final_stance_center) < 0.03


def test_the_talos_walk_is_deterministic(talos, walked):
    again = walk(talos, duration=1.3)
    n = len(again.time)
    assert np.array_equal(again.com, walked.com[:n]) and np.array_equal(again.forces, walked.forces[:n])


def test_walking_backward_a_push_against_the_walk_is_caught_in_the_air(talos):
    """Walking backward, pushed 0.5 m/s along +x (against the walk) at mid single support, the MPC moves the
    swinging footstep forward while the foot swings back: with the preset's landing clearance the sole stays in the
    air until it is over the moved footstep and lands on it; without it the sole strikes the floor short of it, the
    MPC plans on a sole that is not there, and the body falls. (Session 11 showed this at 0.43 m/s; since session 12
    a handover runs the stepping QP at once, the catch step moves from the push on and 0.43 walks either way.)"""
    plan = load_plan(PLANS_DIR / "talos" / "backward.yaml")
    settings = talos.controller_settings(values={"solver_time_budget": 10.0, "step_adjustment": True})
    push = [Push(2.25, 0.5, 0.0)]  # the left foot swings from 1.9 s to 2.6 s, from x = 0 to -0.24 m

    def pushed(**stabilizer):
        return walk_body(plan, talos, settings, stabilizer_settings({**talos.stabilizer, **stabilizer}),
                         pushes=push)

    assert talos.stabilizer["landing_clearance"] > 0.0
    cleared = pushed()
    assert cleared.completed and cleared.max_landing_error < 0.02
    assert cleared.adapted_plan.steps[3].position[0] > -0.14  # the catch step moved forward by 10 cm or more
    dragged = pushed(landing_clearance=0.0)
    assert dragged.fell or dragged.max_landing_error > 0.02


def g1_names() -> set[str]:
    """What only G1's preset knows: its name, model file, links and joints."""
    data = yaml.safe_load((REPO / "config" / "robots" / "g1.yaml").read_text())
    model = data["model"]
    names = {data["name"], model["urdf"], model["base"], model["torso"], *model["feet"].values(),
             *data["stance"]["posture"]}
    return {name.lower() for name in names}


def test_the_body_code_names_nothing_of_g1():
    forbidden = g1_names()
    for path in sorted((REPO / "lipm_mpc_ros" / "body").glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                assert node.value.strip().lower() not in forbidden, f"{path.name}: {node.value!r}"
            if isinstance(node, ast.Name):
                assert node.id.lower() not in forbidden, f"{path.name}: {node.id}"
