"""The legs' reach, from the model: where a swing sole can land relative to the stance sole.

With the pelvis upright at the walk's height (the CoM at the preset's ``com_height`` in its stance posture) and
both soles flat on the floor, a leg puts its sole only where its joints, within the URDF's limits, reach; each joint
keeps a margin of its range for the stabilizer, which tilts the soles by up to its ``max_foot_tilt`` (0.1 rad). For
the left leg, :func:`leg_reach` finds, by least squares on MuJoCo's kinematics (the leg's hinge joints from the
base to the foot link, bounded by their ranges), how far its sole goes from where it stands in the stance
posture (``nominal``, from the whole-body CoM, in the pelvis's frame) forward, backward, outward and inward.
The right leg mirrors it.

Relative to the stance sole, with the pelvis between the two (double support at touchdown), a swing sole
reaches:

* ``step_length = forward + backward`` ahead of or behind it (the swing foot forward, the stance foot back);
* ``step_width = 2 (nominal_y + outward)`` sideways (both legs spread).

Relative to the CoM (the pelvis over it, as the IK holds it), one sole reaches:

* ``com_length = min(nominal_x + forward, backward - nominal_x)`` ahead of or behind it;
* ``com_width = nominal_y + outward`` towards its own side.

These are the stepping MPC's ``step_reach_length``, ``max_step_width``
(:class:`~lipm_mpc_ros.footstep_reach.StepReach`), ``com_reach_length`` and ``com_reach_width``
(:func:`~lipm_mpc_ros.footstep_reach.com_reach_rows`): a preset's ``step_reach`` section states them and
:class:`~.model.Body` refuses a preset that states more than its model reaches (:func:`check_step_reach`).
What limits G1 sideways is its ankle roll range (±0.262 rad, 0.162 with the margin): a flat sole under a leg
tilted sideways needs the ankle to roll back by the leg's tilt.

Units: m; frames: the pelvis's (x forward, y left), on the floor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import least_squares

from .preset import PresetError, RobotPreset

if TYPE_CHECKING:  # MuJoCo is imported where the kinematics run: the reach's figures import without it
    import mujoco

#: A sole target counts as reached when the leg puts the sole within this distance of it (m), flat and unturned
#: within this angle (rad).
REACH_TOLERANCE, FLAT_TOLERANCE = 1e-3, 5e-3
#: Resolution of each direction's reach (bisection), m.
REACH_RESOLUTION: float = 5e-4
#: How far (m) a preset's stated ``step_reach`` may exceed what its model reaches.
STEP_REACH_TOLERANCE: float = 0.001
#: Weight (m/rad) of the sole's tilt and yaw against its position in the least squares.
_ORIENTATION_WEIGHT: float = 0.2


@dataclass(frozen=True)
class LegReach:
    """How far the left sole goes from its stance position, flat on the floor, the pelvis upright at the walk's
    height (m; the right leg mirrors it).

    Attributes:
        forward, backward, outward, inward: Largest offsets from ``nominal`` in each direction, m.
        nominal: (x, y) of the sole from the whole-body CoM in the stance posture, in the pelvis's frame, m.
        pelvis_height: Height of the pelvis above the floor at which it was measured, m.
    """

    forward: float
    backward: float
    outward: float
    inward: float
    nominal: tuple[float, float]
    pelvis_height: float

    @property
    def step_length(self) -> float:
        """Largest forward (or backward) distance from the stance sole a swing sole lands at, m."""
        return self.forward + self.backward

    @property
    def step_width(self) -> float:
        """Largest sideways distance between the soles, m."""
        return 2.0 * (self.nominal[1] + self.outward)

    @property
    def com_length(self) -> float:
        """Largest forward (and backward) distance of the sole from the CoM, m."""
        return min(self.nominal[0] + self.forward, self.backward - self.nominal[0])

    @property
    def com_width(self) -> float:
        """Largest sideways distance of the sole from the CoM, towards its own side, m."""
        return self.nominal[1] + self.outward


def leg_chain(model: mujoco.MjModel, link: str) -> list[int]:
    """The hinge joints from the base down to ``link``'s body, in order (their ids)."""
    import mujoco

    body, joints = model.body(link).id, []
    while body != 0:
        start = model.body_jntadr[body]
        joints += [j for j in range(start, start + model.body_jntnum[body])
                   if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        body = model.body_parentid[body]
    return joints[::-1]


def leg_reach(model: mujoco.MjModel, preset: RobotPreset, joint_margin: float = 0.0) -> LegReach:
    """The left leg's reach at the walk's CoM height (see the module docstring), each joint ``joint_margin`` rad
    inside its range.

    The pelvis's height is the preset's ``com_height`` less the CoM's height above the pelvis in the stance
    posture. Each direction's reach is bisected to :data:`REACH_RESOLUTION`: a sole target counts as reached
    when the least-squares sole (its tilt and yaw weighted :data:`_ORIENTATION_WEIGHT`) is within
    :data:`REACH_TOLERANCE` of it and flat and unturned within :data:`FLAT_TOLERANCE`, warm-started from the last
    reached one.
    """
    import mujoco

    data = mujoco.MjData(model)
    q = model.qpos0.copy()
    for joint, angle in preset.posture.items():
        q[model.jnt_qposadr[model.joint(joint).id]] = angle
    q[:7] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    base = model.body(preset.base).id
    site = model.site("left_sole").id
    height = preset.com_height - float(data.subtree_com[base][2] - data.xpos[base][2])
    com = data.subtree_com[base][:2].copy()  # the pelvis at the origin
    joints = leg_chain(model, preset.feet[0])
    address = model.jnt_qposadr[joints]
    low, high = model.jnt_range[joints, 0] + joint_margin, model.jnt_range[joints, 1] - joint_margin
    if (low > high).any():
        raise PresetError(f"{preset.source}: joint {model.joint(joints[int(np.argmax(low > high))]).name!r} has less"
                          f" than twice the {joint_margin} rad margin of its range")
    q[2] = height

    def sole_error(leg: np.ndarray, target: np.ndarray) -> np.ndarray:
        q[address] = leg
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        rotation = data.site_xmat[site].reshape(3, 3)
        tilt_and_yaw = _ORIENTATION_WEIGHT * np.array([rotation[2, 0], rotation[2, 1], rotation[1, 0]])
        return np.concatenate([data.site_xpos[site] - target, tilt_and_yaw])

    def reach(target: np.ndarray, guess: np.ndarray) -> tuple[bool, np.ndarray]:
        fit = least_squares(sole_error, np.clip(guess, low, high), bounds=(low, high), args=(target,),
                            xtol=1e-10, ftol=1e-10)
        flat = np.abs(fit.fun[3:]).max() <= _ORIENTATION_WEIGHT * FLAT_TOLERANCE
        return bool(np.linalg.norm(fit.fun[:3]) <= REACH_TOLERANCE and flat), fit.x

    stance = q[address].copy()
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    nominal = np.array([data.site_xpos[site][0], data.site_xpos[site][1], 0.0])
    reached, stance = reach(nominal, stance)
    if not reached:
        raise PresetError(f"{preset.source}: stance.com_height: the legs cannot put the CoM {preset.com_height} m"
                          f" above the floor with the soles on it (the pelvis {height:.3f} m up, upright)")
    offsets = []
    for direction in ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)):
        unit = np.array([*direction, 0.0])
        inside, outside, guess = 0.0, 1.0, stance
        while outside - inside > REACH_RESOLUTION:
            middle = 0.5 * (inside + outside)
            reached, leg = reach(nominal + middle * unit, guess)
            if reached:
                inside, guess = middle, leg
            else:
                outside = middle
        offsets.append(inside)
    return LegReach(forward=offsets[0], backward=offsets[1], outward=offsets[2], inward=offsets[3],
                    nominal=(float(nominal[0] - com[0]), float(nominal[1] - com[1])), pelvis_height=height)


def joint_margin(preset: RobotPreset) -> float:
    """The margin (rad) each leg joint keeps of its range: the stabilizer's ``max_foot_tilt`` of the preset."""
    from .stabilizer import stabilizer_settings

    return float(stabilizer_settings(preset.stabilizer).max_foot_tilt)


def check_step_reach(model: mujoco.MjModel, preset: RobotPreset) -> LegReach | None:
    """Refuse a preset whose ``step_reach`` goes farther than its legs (:func:`leg_reach` with the
    :func:`joint_margin`), within :data:`STEP_REACH_TOLERANCE`.

    Returns:
        The legs' reach (None when the preset states no ``step_reach``).

    Raises:
        PresetError: one line naming the stated and the model's reach.
    """
    stated = preset.step_reach
    if stated is None:
        return None
    legs = leg_reach(model, preset, joint_margin(preset))
    model_reach = {"step_reach_length": legs.step_length, "max_step_width": legs.step_width,
                   "com_reach_length": legs.com_length, "com_reach_width": legs.com_width}
    for name, most in model_reach.items():
        value = getattr(stated, name)
        if value > most + STEP_REACH_TOLERANCE:
            raise PresetError(f"{preset.source}: step_reach.{name}: {value} m is farther than the legs reach at"
                              f" com_height {preset.com_height} m ({most:.4f} m; the model's reach: "
                              + ", ".join(f"{k} {v:.4f}" for k, v in model_reach.items()) + ")")
    return legs
