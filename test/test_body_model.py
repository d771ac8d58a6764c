"""A robot preset's body in MuJoCo (lipm_mpc_ros.body.preset, .model, .whole_body): G1 loads with a floating
base, servos within the URDF's effort limits and box soles of its foot's size, stands still for 5 s, measures
its CoM and CoP; a preset that is unknown or does not match its model is a one-line PresetError."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("mink")

from lipm_mpc_ros.body.model import Body, actuated_cop_region  # noqa: E402
from lipm_mpc_ros.body.preset import PresetError, available, load_preset  # noqa: E402
from lipm_mpc_ros.body.whole_body import stance_targets, standing_configuration, whole_body_settings  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
G1 = REPO / "config" / "robots" / "g1.yaml"


@pytest.fixture(scope="module")
def g1():
    preset = load_preset("g1")
    return preset, Body(preset)


def standing(preset, body):
    q = standing_configuration(body, whole_body_settings(preset), stance_targets(preset))
    mujoco.mj_resetData(body.model, body.data)
    body.data.qpos[:] = q
    mujoco.mj_forward(body.model, body.data)
    body.command(q[body.qpos_index], np.zeros(body.model.nu))
    return q


def test_g1_loads_with_a_floating_base_servos_and_soles(g1):
    preset, body = g1
    m = body.model
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and m.body(m.jnt_bodyid[0]).name == "pelvis"
    assert m.nu == 29 and body.mass == pytest.approx(33.34, abs=0.01)
    effort = dict(zip(body.joints, body.effort))
    assert effort["left_knee_joint"] == 139.0 and effort["right_ankle_pitch_joint"] == 35.0
    assert effort["left_wrist_yaw_joint"] == 5.0
    assert dict(zip(body.joints, body.kp))["left_knee_joint"] == preset.servo("left_knee_joint").kp
    for side in ("left", "right"):
        geom = m.geom(f"{side}_sole")
        assert geom.size[:2] == pytest.approx([preset.sole.length / 2, preset.sole.width / 2])
    colliding = {m.geom(g).name for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]}
    assert colliding == {"left_sole", "right_sole", "floor"}


def test_g1_stands_still_for_5_s_under_position_control(g1):
    preset, body = g1
    standing(preset, body)
    m, d = body.model, body.data
    coms, tilts = [], []
    for _ in range(int(round(5.0 / m.opt.timestep))):
        mujoco.mj_step(m, d)
        coms.append(body.com())
        tilts.append(max(body.sole_tilt(0), body.sole_tilt(1)))
    coms = np.array(coms)
    assert np.ptp(coms[len(coms) // 5:, :2], axis=0).max() < 0.002  # steady after the contacts settle
    assert np.linalg.norm(coms[-1, :2]) < 0.005 and coms[-1, 2] == pytest.approx(preset.com_height, abs=0.01)
    assert np.linalg.norm(body.com_velocity()) < 1e-3
    assert np.degrees(max(tilts)) < 0.5
    left, right = body.contacts()
    assert left.force + right.force == pytest.approx(body.mass * 9.81, rel=0.01)
    assert left.force == pytest.approx(right.force, rel=0.1)
    assert body.cop() == pytest.approx(coms[-1, :2], abs=0.005)  # standing still: the CoP under the CoM
    assert left.cop[1] == pytest.approx(preset.foot_spacing / 2, abs=0.01)


def test_unknown_robot_is_one_line_naming_the_known_ones():
    with pytest.raises(PresetError) as error:
        load_preset("no_such_robot")
    assert "no_such_robot" in str(error.value) and "g1" in str(error.value) and "\n" not in str(error.value)
    assert "g1" in available()


def modified_preset(tmp_path, change) -> Path:
    data = yaml.safe_load(G1.read_text())
    change(data)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("change, message", [
    (lambda d: d["stance"].update(com_height=0.9), "legs cannot put the CoM 0.9 m above the floor"),
    (lambda d: d["stance"].update(foot_spacing=0.8), "soles do not reach the floor"),
])
def test_a_preset_that_does_not_match_its_model_is_rejected(tmp_path, change, message):
    preset = load_preset(str(modified_preset(tmp_path, change)))
    with pytest.raises(PresetError, match=message) as error:
        standing_configuration(Body(preset), whole_body_settings(preset), stance_targets(preset))
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("change, message", [
    (lambda d: d["model"]["feet"].update(left="left_foot_link"), "link 'left_foot_link' is not in"),
    (lambda d: d["sole"].update(width=-0.1), "sole.width: must be > 0"),
    (lambda d: d["servos"].pop(), "no pattern matches joint 'left_wrist"),
    (lambda d: d["controller"].update(zmp_margin=0.05), "zmp_margin"),
    (lambda d: d["cop_region"].update(x=[-0.066, 0.15]), r"cop_region: .* is not on the sole"),
    (lambda d: d["cop_region"].update(x=[-0.066, 0.142]), "is not what the model's ankle effort limits give"),
    (lambda d: d["cop_region"].update(roll_joint="left_toe_joint"), "'left_toe_joint' is not an actuated joint"),
])
def test_a_malformed_preset_is_one_line_naming_the_field(tmp_path, change, message):
    with pytest.raises(PresetError, match=message) as error:
        Body(load_preset(str(modified_preset(tmp_path, change))))
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("name", available())
def test_every_shipped_preset_stands_on_its_soles(name):
    preset = load_preset(name)
    body = Body(preset)
    standing(preset, body)
    for _ in range(int(round(2.0 / body.model.opt.timestep))):
        mujoco.mj_step(body.model, body.data)
    left, right = body.contacts()
    assert left.force + right.force == pytest.approx(body.mass * 9.81, rel=0.01)
    assert np.linalg.norm(body.com()[:2]) < 0.005 and body.com()[2] == pytest.approx(preset.com_height, abs=0.01)
    assert np.degrees(max(body.sole_tilt(0), body.sole_tilt(1))) < 0.5


def test_the_controller_plans_on_the_part_of_g1s_sole_its_ankles_can_hold(g1):
    """35 N·m of ankle pitch hold the CoP at most 35 / (m g) ahead of the ankle under the body's weight, short of
    the toe: the controller's sole is that box (the footstep at its centre), MuJoCo's contact box the whole sole."""
    preset, body = g1
    m = body.model
    above = body.mass - float(m.body_subtreemass[m.body("left_ankle_pitch_link").id])
    front = 35.0 / (above * 9.81)
    back, ahead, right, left = actuated_cop_region(m, preset)
    assert ahead == pytest.approx(front) and ahead < preset.sole.center[0] + preset.sole.length / 2 - 0.03
    assert back == pytest.approx(preset.sole.center[0] - preset.sole.length / 2)  # the heel comes first
    assert (right, left) == pytest.approx((-preset.sole.width / 2, preset.sole.width / 2))  # roll: the sole's edges
    assert (*preset.cop_region.x, *preset.cop_region.y) == pytest.approx((back, ahead, right, left), abs=0.001)
    settings = preset.controller_settings()
    assert settings.foot_length == pytest.approx(ahead - back, abs=0.001) and settings.foot_width == preset.sole.width
    assert m.geom("left_sole").size[0] == pytest.approx(preset.sole.length / 2)  # the real sole touches
    assert m.site("left_sole").pos[:2] == pytest.approx([(back + ahead) / 2, 0.0], abs=0.001)  # the footstep's point
    assert body.sole_offset == pytest.approx([preset.sole.center[0] - (back + ahead) / 2, 0.0], abs=0.001)


def test_talos_ankles_hold_the_cop_anywhere_on_its_sole():
    preset = load_preset("talos")
    body = Body(preset)
    sole = preset.sole
    assert actuated_cop_region(body.model, preset) == pytest.approx(
        (sole.center[0] - sole.length / 2, sole.center[0] + sole.length / 2, -sole.width / 2, sole.width / 2))
    settings = preset.controller_settings()
    assert (settings.foot_length, settings.foot_width) == (sole.length, sole.width)
