"""The DCM stabilizer between the MPC and the whole-body IK (lipm_mpc_ros.body.stabilizer), MuJoCo-free.

What it does with the LIPM robot (a body whose ZMP is the desired one at once): the DCM error decays at
omega (k_p - 1). The rest: the desired ZMP stays in the soles, Kajita's distributor, the signs of the ankle
torque and foot force difference controls, the swing-foot tracking, the MPC's state pulled towards the
measured body, and the module (with the presets') loading without MuJoCo.
"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lipm_mpc_ros.body.stabilizer import DcmStabilizer, Measurement, StabilizerSettings, stabilizer_settings
from lipm_mpc_ros.exceptions import SettingsError
from lipm_mpc_ros.support_polygon import double_support, sole

REPO = Path(__file__).resolve().parents[1]
OMEGA, DT = math.sqrt(9.81 / 0.66), 0.01
SOLE = (0.2, 0.08)
SOLES = np.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]])  # left, right: x, y, yaw


def stabilizer(**values) -> DcmStabilizer:
    return DcmStabilizer(stabilizer_settings(values), OMEGA, DT, SOLE)


def measurement(com=(0.0, 0.0), velocity=(0.0, 0.0), forces=(160.0, 160.0), cops=None, support="both"):
    cops = np.array(cops if cops is not None else [[0.0, 0.1], [0.0, -0.1]], dtype=float)
    polygons = {"both": double_support(sole(0.0, 0.1, 0.0, *SOLE), sole(0.0, -0.1, 0.0, *SOLE)),
                "left": sole(0.0, 0.1, 0.0, *SOLE), None: None}
    return Measurement(com=np.array(com, dtype=float), velocity=np.array(velocity, dtype=float),
                       forces=np.array(forces, dtype=float), cops=cops, soles=SOLES.copy(),
                       support=polygons[support])


def lipm_body_dcm_errors(gain: float, seconds: float = 0.4) -> np.ndarray:
    """A LIPM body that realizes the desired ZMP exactly, the reference at rest at the origin; the DCM errors."""
    stab = stabilizer(dcm_gain=gain, dcm_filter=0.0)
    state = np.array([[0.0, 0.0], [0.02, 0.01]])  # c, ċ of the body: a DCM error of ċ/omega
    reference = np.zeros((3, 2))
    errors = []
    for _ in range(int(round(seconds / DT))):
        command = stab.update(reference, measurement(state[0], state[1], support=None), double_support=True)
        errors.append(command.dcm_error)
        c, v, z = state[0], state[1], command.zmp  # exact pendulum over the tick with z held
        ch, sh = math.cosh(OMEGA * DT), math.sinh(OMEGA * DT)
        state = np.array([z + (c - z) * ch + v * sh / OMEGA, (c - z) * OMEGA * sh + v * ch])
    return np.array(errors)


def test_with_the_lipm_robot_the_dcm_error_decays_at_omega_times_gain_minus_one():
    gain = 2.0
    errors = lipm_body_dcm_errors(gain)
    # The ZMP is held over each tick: xi(k+1) = (k_p + (1 - k_p) e^(omega dt)) xi(k), which is
    # e^(-omega (k_p - 1) dt) to first order in dt.
    factor = gain + (1.0 - gain) * math.exp(OMEGA * DT)
    assert factor == pytest.approx(math.exp(-OMEGA * (gain - 1.0) * DT), abs=2e-3)
    expected = errors[0] * (factor ** np.arange(len(errors)))[:, None]
    assert np.allclose(errors, expected, rtol=1e-9, atol=1e-12)
    assert np.linalg.norm(errors[-1]) < 0.25 * np.linalg.norm(errors[0])


def test_below_unit_gain_the_dcm_error_grows():
    errors = lipm_body_dcm_errors(0.5)
    assert np.linalg.norm(errors[-1]) > 2.0 * np.linalg.norm(errors[0])


def test_the_desired_zmp_stays_inside_the_soles_along_its_step():
    stab = stabilizer(dcm_gain=3.0, zmp_margin=0.01)
    support = sole(0.0, 0.1, 0.0, *SOLE)
    zmp = stab.desired_zmp(np.array([0.0, 0.1]), np.array([0.2, 0.1]), support)
    assert support.signed_distance(zmp) == pytest.approx(-0.01, abs=1e-12)  # on the edge shrunk by the margin
    direction = (zmp - [0.0, 0.1]) / np.linalg.norm(zmp - [0.0, 0.1])
    assert direction == pytest.approx(np.array([2.0, 1.0]) / math.sqrt(5.0))
    inside = stab.desired_zmp(np.array([0.0, 0.1]), np.array([0.001, 0.0]), support)
    assert inside == pytest.approx([0.003, 0.1])


def test_the_distributor_puts_each_cop_nearest_the_desired_zmp_and_splits_the_weight():
    stab = stabilizer(zmp_margin=0.01)
    cops, share = stab.distribute(np.array([0.02, 0.11]), SOLES)
    assert cops[0] == pytest.approx([0.02, 0.11]) and share == pytest.approx(1.0)
    cops, share = stab.distribute(np.array([0.0, 0.0]), SOLES)
    assert cops[0] == pytest.approx([0.0, 0.1 - 0.03]) and cops[1] == pytest.approx([0.0, -0.1 + 0.03])
    assert share == pytest.approx(0.5)


def test_ankle_torque_control_lifts_the_side_the_cop_is_too_far_towards():
    stab = stabilizer(dcm_gain=0.0, ankle_admittance=0.002)
    # Left sole: CoP 3 cm outwards (+y) of the desired; right sole: CoP 4 cm towards the toe.
    cops = [[0.0, 0.1 + 0.03], [0.04, -0.1]]
    command = stab.update(np.zeros((3, 2)), measurement(cops=cops), double_support=True)
    (roll_left, pitch_left), (roll_right, pitch_right) = command.foot_tilts
    assert roll_left > 0.0 and pitch_left == pytest.approx(0.0, abs=1e-12)  # the outer (+y) side up
    assert pitch_right < 0.0  # the toe up (a positive pitch turns the toe down)
    off = stabilizer(ankle_admittance=0.0).update(np.zeros((3, 2)), measurement(cops=cops), double_support=True)
    assert np.all(off.foot_tilts == 0.0)


def test_force_difference_control_raises_the_foot_that_should_carry_less():
    stab = stabilizer(dcm_gain=0.0, force_difference_gain=1e-4)
    reference = np.zeros((3, 2))
    reference[0] = [0.0, 0.1]  # the reference ZMP on the left sole: the right one should be unloaded
    for _ in range(10):
        command = stab.update(reference, measurement(forces=(160.0, 160.0)), double_support=True)
    assert command.foot_offsets[1, 2] > 0.0 > command.foot_offsets[0, 2]
    single = stabilizer(dcm_gain=0.0).update(reference, measurement(forces=(160.0, 160.0)), double_support=False)
    assert np.all(single.foot_offsets == 0.0)


def test_swing_tracking_follows_the_swinging_foot_and_releases_it_once_landed():
    stab = stabilizer(swing_tracking=0.03, swing_release=0.2)
    errors = np.array([[0.0, 0.0, 0.0], [0.001, 0.0, 0.004]])  # the right foot swings 4 mm lower than the IK's
    for _ in range(30):
        command = stab.update(np.zeros((3, 2)), measurement(forces=(320.0, 0.0)), double_support=False,
                              swinging=np.array([False, True]), swing_errors=errors)
    assert command.foot_offsets[1] == pytest.approx(errors[1], rel=1e-3)
    landed = stab.update(np.zeros((3, 2)), measurement(forces=(160.0, 160.0)), double_support=True,
                         swinging=np.array([False, False]), swing_errors=errors)
    assert 0.0 < landed.foot_offsets[1, 0] < command.foot_offsets[1, 0]


def test_a_landed_foots_height_offset_goes_at_its_own_release():
    """``swing_release_height``: a landed foot's offset goes in height at its own time constant (the floor sets the
    sole's height), horizontally at ``swing_release``; 0 (the default): both at ``swing_release``."""
    errors = np.array([[0.0, 0.0, 0.0], [0.004, 0.0, 0.004]])
    dt = 0.01

    def landed(**values):
        stab = stabilizer(swing_tracking=0.03, swing_release=0.2, **values)
        for _ in range(30):
            swung = stab.update(np.zeros((3, 2)), measurement(forces=(320.0, 0.0)), double_support=False,
                                swinging=np.array([False, True]), swing_errors=errors)
        after = stab.update(np.zeros((3, 2)), measurement(forces=(160.0, 160.0)), double_support=True,
                            swinging=np.array([False, False]), swing_errors=errors)
        return swung.foot_offsets[1], after.foot_offsets[1]

    swung, after = landed(swing_release_height=0.05)
    assert after[0] == pytest.approx(swung[0] * math.exp(-dt / 0.2), rel=1e-12)
    assert after[2] == pytest.approx(swung[2] * math.exp(-dt / 0.05), rel=1e-12)
    swung, after = landed()
    np.testing.assert_allclose(after, swung * math.exp(-dt / 0.2), rtol=1e-12)


def test_a_descending_swing_foot_keeps_its_landing_clearance():
    stab = stabilizer(landing_clearance=0.5, max_landing_clearance=0.03)
    assert stab.landing_lift(0.005, -0.1, 0.04) == pytest.approx(0.5 * 0.04 - 0.005)  # 4 cm to go: 2 cm up
    assert stab.landing_lift(0.001, -0.1, 0.5) == pytest.approx(0.03 - 0.001)  # far: at most 3 cm above the floor
    assert stab.landing_lift(0.005, -0.1, 0.002) == 0.0  # as planned: the reference is higher already
    assert stab.landing_lift(0.005, +0.1, 0.2) == 0.0  # rising (after lift-off): nothing
    assert stabilizer(landing_clearance=0.0).landing_lift(0.0, -0.1, 0.2) == 0.0


@pytest.mark.parametrize("values, name", [({"dcm_gain": -1.0}, "dcm_gain"), ({"dcm_filter": "fast"},
                                          "dcm_filter"), ({"no_such_gain": 1.0}, "no_such_gain")])
def test_settings_are_checked(values, name):
    with pytest.raises(SettingsError, match=name):
        stabilizer_settings(values)
    assert stabilizer_settings({}) == StabilizerSettings()


def test_stabilizer_and_presets_load_without_mujoco():
    hook = ("import sys\n"
            "class Refuse:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] in ('mujoco', 'mink'):\n"
            "            raise ImportError('MuJoCo imported by ' + name)\n"
            "sys.meta_path.insert(0, Refuse())\n"
            "import lipm_mpc_ros.body.stabilizer, lipm_mpc_ros.body.preset, lipm_mpc_ros.controller\n"
            "print(lipm_mpc_ros.body.preset.load_preset('g1').name)\n")
    result = subprocess.run([sys.executable, "-c", hook], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == "g1"
