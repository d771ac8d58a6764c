"""The legs' reach, from the model (lipm_mpc_ros.body.reach), as the stepping MPC's reach (issue 21).

What the bisection on the leg's kinematics says a sole reaches, the whole-body IK reaches too (and not much
more); a preset that states a reach its legs cannot do is refused in one line, when the body is built; the preset's
reach is what the controller steps with.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("mujoco")
pytest.importorskip("mink")

from lipm_mpc_ros.body.model import Body  # noqa: E402
from lipm_mpc_ros.body.preset import PresetError, StepReachLimits, load_preset  # noqa: E402
from lipm_mpc_ros.body.reach import STEP_REACH_TOLERANCE, joint_margin, leg_reach  # noqa: E402
from lipm_mpc_ros.body.whole_body import SoleTarget, standing_configuration, whole_body_settings  # noqa: E402

G1 = Path(__file__).resolve().parents[1] / "config" / "robots" / "g1.yaml"


@pytest.fixture(scope="module")
def g1():
    preset = load_preset("g1")
    body = Body(preset)
    return preset, body, leg_reach(body.model, preset)


def stands(preset, body, left: np.ndarray, right: np.ndarray) -> bool:
    """Whether the whole-body IK stands the body on flat soles at ``left`` and ``right`` (x, y), the CoM at the
    preset's height above their midpoint."""
    soles = (SoleTarget(np.array([*left, 0.0]), 0.0), SoleTarget(np.array([*right, 0.0]), 0.0))
    try:
        standing_configuration(body, whole_body_settings(preset), soles)
    except PresetError:
        return False
    return True


def test_the_whole_body_ik_reaches_as_far_as_the_legs_reach_and_no_farther(g1):
    """G1's soles go 0.562 m apart sideways (its ankle roll's ±0.262 rad limit) and 0.455 m apart lengthways at its
    walk's CoM height (0.66 m): the IK stands it 3 % inside either, and not 3 % beyond sideways; lengthways 5 % beyond
    (its pelvis and torso lean, which the reach keeps upright) but not 10 %."""
    preset, body, reach = g1
    assert reach.step_width == pytest.approx(0.562, abs=0.003) and reach.step_length == pytest.approx(0.455, abs=0.003)
    assert reach.com_width == pytest.approx(reach.nominal[1] + reach.outward)
    y = reach.nominal[1]
    for scale, expected in ((0.97, True), (1.03, False)):
        half = scale * reach.step_width / 2.0
        assert stands(preset, body, np.array([0.0, half]), np.array([0.0, -half])) is expected, ("width", scale)
    for scale, expected in ((0.97, True), (1.1, False)):
        half = scale * reach.step_length / 2.0
        assert stands(preset, body, np.array([half, y]), np.array([-half, -y])) is expected, ("length", scale)


@pytest.mark.parametrize("name, farther", [("max_step_width", 0.5), ("step_reach_length", 0.5),
                                           ("com_reach_width", 0.25), ("com_reach_length", 0.25)])
def test_a_preset_whose_step_reach_the_legs_cannot_do_is_refused(g1, name, farther):
    """The check leaves each leg joint the stabilizer's max_foot_tilt (0.1 rad) of its range: G1's ankle roll then
    holds a sole flat at most 0.219 m out from the CoM, 0.438 m from the other sole."""
    preset, body, _ = g1
    reach = leg_reach(body.model, preset, joint_margin(preset))
    assert joint_margin(preset) == 0.1 and reach.com_width == pytest.approx(0.219, abs=0.002)
    stated = dataclasses.replace(preset.step_reach, **{name: farther})
    with pytest.raises(PresetError, match=f"step_reach.{name}: {farther} m is farther than the legs reach") as error:
        Body(dataclasses.replace(preset, step_reach=stated), model=body.model)
    assert "\n" not in str(error.value)
    most = {"max_step_width": reach.step_width, "step_reach_length": reach.step_length,
            "com_reach_width": reach.com_width, "com_reach_length": reach.com_length}[name]
    at_the_limit = dataclasses.replace(preset.step_reach, **{name: round(most + 0.5 * STEP_REACH_TOLERANCE, 4)})
    Body(dataclasses.replace(preset, step_reach=at_the_limit), model=body.model)  # accepted


def test_the_preset_reach_is_the_controllers_and_is_set_in_one_place(g1, tmp_path):
    preset, body, _ = g1
    reach = leg_reach(body.model, preset, joint_margin(preset))
    settings = preset.controller_settings()
    stated = preset.step_reach
    assert isinstance(stated, StepReachLimits)
    assert (settings.step_reach_length, settings.max_step_width, settings.com_reach_length,
            settings.com_reach_width) == (stated.step_reach_length, stated.max_step_width, stated.com_reach_length,
                                          stated.com_reach_width)
    assert 0.0 < stated.com_reach_width <= reach.com_width and 0.0 < stated.com_reach_length <= reach.com_length
    data = yaml.safe_load(G1.read_text())
    data["controller"]["max_step_width"] = 0.3
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(PresetError, match="controller.max_step_width: set by step_reach"):
        load_preset(str(path))


def test_a_closing_step_the_old_reach_left_beyond_the_leg_now_lands(g1):
    """Pushed away from its swing foot (0.15 m/s at mid single support of a 4-step walk, stepping, the landing
    clearance on), G1's catch step goes out to y = -0.243 and the CoM with it. With the step reach alone the closing
    step stays at y = 0.1, 0.32 m from the CoM: the IK stretches the leg towards it, lifts the body off the floor
    and it falls. With the preset's reach from the CoM the MPC brings that footstep in, and the body's true soles
    land within 2 cm of every (adapted) footstep, within the leg's reach of the body's true CoM. (At the package's
    ``weight_footstep`` of 20 /m², as in session 8: with the preset's 0.1 the catch step differs.)"""
    from lipm_mpc_ros.body.stabilizer import stabilizer_settings
    from lipm_mpc_ros.body.walk import walk_body
    from lipm_mpc_ros.footsteps import walking_plan
    from lipm_mpc_ros.simulation import Push

    preset = g1[0]
    plan = walking_plan(steps=4, step_length=0.15, step_width=0.2)
    stabilizer = stabilizer_settings({"landing_clearance": 0.5})

    def pushed(values):
        settings = preset.controller_settings(values={"solver_time_budget": 10.0, "step_adjustment": True,
                                                      "weight_footstep": 20.0, **values})
        return walk_body(plan, preset, settings, stabilizer, pushes=[Push(2.25, 0.0, -0.15)],
                         duration=plan.last_touchdown - plan.steps[0].t + 0.6)

    old = pushed({"com_reach_length": 0.0, "com_reach_width": 0.0})
    assert old.fell
    assert old.adapted_plan.steps[-1].position[1] - old.adapted_plan.steps[-2].position[1] > 0.3
    caught = pushed({})
    assert caught.completed and caught.max_landing_error < 0.02
    width = preset.step_reach.com_reach_width
    for landing in caught.landings[2:]:  # the catch step and the closing step
        k = int(np.searchsorted(caught.time, caught.adapted_plan.steps[landing.step].t))
        side = 1.0 if landing.foot == "left" else -1.0
        assert side * (landing.landed[1] - caught.com[k, 1]) <= width + 0.02
