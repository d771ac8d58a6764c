"""A robot preset's URDF in MuJoCo: a floating humanoid with servos, box soles and a floor.

:func:`build_spec` reads the preset's URDF from ``example-robot-data`` (its
STL meshes are on disk: no network), compiles it through ``mujoco.MjSpec``
and adds what a walking body needs:

* a free joint on the base link (the URDF's base is fixed as loaded);
* one position servo per revolute joint, ``kp (q_ref - q) + kd (q̇_ref - q̇)``
  clipped to the joint's URDF effort limit, with the preset's gains and
  armature (the reflected rotor inertia, which also keeps the light links'
  servo modes slow enough for the time step);
* one box per foot of the preset's sole size, the only geometry that touches
  anything: the URDF's own collision shapes are kept for the picture only;
* a sole site per foot on the sole's bottom face, at the centre of the box the
  controller plans the ZMP in (:attr:`RobotPreset.support`: the preset's
  ``cop_region``, where the ankles can hold the CoP, or the whole sole): the
  point a footstep of the plan places; a floor plane at z = 0, a light and a sky.

Geom groups (what a picture shows, :mod:`.video`): 0 the floor, 1 the URDF's
shapes (the robot), 2 the contact soles. The URDF's shapes touch nothing and
have no mass of their own (the URDF's inertials are explicit), so MuJoCo drops
them at compile time unless ``visual`` is asked for: the physics is the same
either way, only the load time differs (G1: 1 s with its 24 meshes, against
0.01 s).

:class:`Body` wraps the compiled model and its data with what the walk
measures: the whole-body CoM and its velocity (MuJoCo's subtree CoM of the
base), the CoP of the contact forces (on the floor, z = 0: the vertical forces'
centre), the soles' poses and their tilt.
"""

from __future__ import annotations

import importlib.metadata
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .preset import COP_REGION_TOLERANCE, PresetError, RobotPreset

#: Sides in the order of :attr:`RobotPreset.feet`.
SIDES: tuple[str, str] = ("left", "right")
#: Collision bits: soles collide with the floor only (not with each other).
SOLE_CONTYPE, FLOOR_CONTYPE = 2, 1
#: Geom groups: the floor, the URDF's shapes (the robot as drawn), the contact soles.
FLOOR_GROUP, ROBOT_GROUP, SOLE_GROUP = 0, 1, 2
#: Vertical force below which a sole does not count as loaded (N).
CONTACT_FORCE_THRESHOLD: float = 1.0


def robots_folder() -> Path:
    """The ``robots`` folder of the installed ``example-robot-data`` wheel.

    Raises:
        PresetError: if the package is not installed.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise PresetError("example-robot-data is not installed (pip install example-robot-data)") from None
    return Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))


def urdf_text(preset: RobotPreset) -> str:
    """The preset's URDF, its ``package://`` mesh paths made absolute, with MuJoCo's compiler options."""
    root = robots_folder()
    path = root / preset.urdf
    try:
        text = path.read_text()
    except OSError as error:
        raise PresetError(f"{preset.source}: model.urdf: cannot read {path}: {error.strerror}") from None
    text = text.replace("package://example-robot-data/robots/", f"{root}/")
    start = text.find(">", text.find("<robot")) + 1
    if start == 0:
        raise PresetError(f"{preset.source}: model.urdf: {path} has no <robot> element")
    # discardvisual: the collision meshes draw the robot; fusestatic off so that the base stays a body.
    return (text[:start] + '<mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="true"/>'
            '</mujoco>' + text[start:])


def build_spec(preset: RobotPreset, visual: bool = False) -> mujoco.MjSpec:
    """The MjSpec of the preset's robot on a floor (see the module docstring); with ``visual`` the URDF's shapes
    are kept for pictures (geom group 1).

    Raises:
        PresetError: if a link or joint the preset names is not in the model.
    """
    spec = mujoco.MjSpec.from_string(urdf_text(preset))
    spec.modelname = preset.name
    spec.option.timestep = preset.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    for link in (preset.base, preset.torso, *preset.feet):
        if spec.body(link) is None:
            raise PresetError(f"{preset.source}: model: link {link!r} is not in {preset.urdf}")
    joints = {j.name for j in spec.joints}
    for joint in preset.posture:
        if joint not in joints:
            raise PresetError(f"{preset.source}: stance.posture: joint {joint!r} is not in {preset.urdf}")
    for geom in spec.geoms:  # the URDF's shapes: drawn, never touching
        geom.contype, geom.conaffinity, geom.group = 0, 0, ROBOT_GROUP
    base = spec.body(preset.base)
    base.add_freejoint(name="root")
    sole = preset.sole
    for side, link in zip(SIDES, preset.feet):
        foot = spec.body(link)
        center = np.array(sole.center)
        foot.add_geom(name=f"{side}_sole", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[sole.length / 2.0, sole.width / 2.0, sole.thickness / 2.0],
                      pos=center + [0.0, 0.0, sole.thickness / 2.0], contype=SOLE_CONTYPE,
                      conaffinity=FLOOR_CONTYPE, condim=3, friction=[sole.friction, 0.005, 0.0001],
                      solref=[preset.contact_time_constant, 1.0], rgba=[0.85, 0.45, 0.1, 1.0], group=SOLE_GROUP)
        foot.add_site(name=f"{side}_sole", pos=[*preset.support[:2], center[2]], size=[0.01, 0.01, 0.01])
    for joint in spec.joints:
        if joint.type != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        servo = preset.servo(joint.name)
        joint.armature = servo.armature
        effort = float(joint.actfrcrange[1]) if joint.actfrclimited != mujoco.mjtLimited.mjLIMITED_FALSE else 0.0
        if not effort > 0.0:
            raise PresetError(f"{preset.source}: joint {joint.name!r} of {preset.urdf} has no effort limit")
        actuator = spec.add_actuator(name=joint.name, target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_position(kp=servo.kp, kv=servo.kd)
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = [-effort, effort]
    world = spec.worldbody
    texture = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                               builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.32, 0.36, 0.42],
                               rgb2=[0.22, 0.25, 0.3], width=256, height=256)
    spec.add_material(name="grid", textures=["", texture.name], texrepeat=[8, 8], reflectance=0.0)  # no reflection pass: cheaper pictures
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05], material="grid",
                   group=FLOOR_GROUP,
                   contype=FLOOR_CONTYPE, conaffinity=SOLE_CONTYPE, condim=3, friction=[sole.friction, 0.005, 0.0001])
    world.add_light(name="sun", pos=[0.0, -1.0, 4.0], dir=[0.0, 0.3, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                    castshadow=0)
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.55, 0.65, 0.8], rgb2=[0.1, 0.12, 0.16], width=256, height=256)
    spec.compiler.fusestatic = True  # now that the base has its joint: the fixed links merge into their parents
    spec.compiler.discardvisual = not visual  # the URDF's shapes (contype 0): dropped unless a picture needs them
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1280, 720
    return spec


def actuated_cop_region(model: mujoco.MjModel, preset: RobotPreset) -> tuple[float, float, float, float]:
    """Where the left ankle's joints can hold the CoP under the body's weight, on the sole: (back, front, right,
    left) edges in the foot link's frame, m (see :class:`~.preset.CopRegion`).

    At the model's reference configuration (legs straight, foot flat), a CoP at distance d from the
    ``pitch_joint``'s (``roll_joint``'s) axis needs τ = m g d about it, with m the mass above that joint and τ at
    most its actuator's force limit: the edges are the axis ± τ / (m g), clipped to the sole.

    Raises:
        PresetError: if the preset has no ``cop_region`` or names a joint without an actuator.
    """
    region = preset.cop_region
    if region is None:
        raise PresetError(f"{preset.source}: no cop_region")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    foot = model.body(preset.feet[0]).id
    rotation, origin = data.xmat[foot].reshape(3, 3), data.xpos[foot]
    total = float(model.body_subtreemass[0])
    reach = []
    for name in (region.pitch_joint, region.roll_joint):
        try:
            joint, actuator = model.joint(name), model.actuator(name)
        except KeyError:
            raise PresetError(f"{preset.source}: cop_region: {name!r} is not an actuated joint"
                              f" of {preset.urdf}") from None
        anchor = rotation.T @ (data.xanchor[joint.id] - origin)
        above = total - float(model.body_subtreemass[model.jnt_bodyid[joint.id]])
        reach.append((anchor, float(actuator.forcerange[1]) / (above * float(np.linalg.norm(model.opt.gravity)))))
    sole = preset.sole
    (pitch, along), (roll, across) = reach
    return (max(pitch[0] - along, sole.center[0] - sole.length / 2.0),
            min(pitch[0] + along, sole.center[0] + sole.length / 2.0),
            max(roll[1] - across, sole.center[1] - sole.width / 2.0),
            min(roll[1] + across, sole.center[1] + sole.width / 2.0))


@dataclass(frozen=True)
class FootContact:
    """What one sole feels: total vertical force (N) and its centre of pressure on the floor (x, y, m; NaN
    when unloaded)."""

    force: float
    cop: np.ndarray


class Body:
    """The compiled robot, its data, and what the walk measures on it.

    Attributes:
        preset: The preset it was built from.
        model, data: MuJoCo's model and data (``data`` is the physics state).
        joints: Names of the actuated joints, in actuator order.
        qpos_index, dof_index: (n,) their qpos and qvel addresses.
        kp, kd: (n,) servo gains (N·m/rad, N·m·s/rad); effort: (n,) torque limits (N·m).
        mass: Total mass, in kg.
    """

    def __init__(self, preset: RobotPreset, model: mujoco.MjModel | None = None, visual: bool = False) -> None:
        self.preset = preset
        self.model = model if model is not None else build_spec(preset, visual).compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.base = m.body(preset.base).id
        self.torso = m.body(preset.torso).id
        self.feet = tuple(m.body(link).id for link in preset.feet)
        self.sole_geoms = tuple(m.geom(f"{side}_sole").id for side in SIDES)
        self.sole_sites = tuple(m.site(f"{side}_sole").id for side in SIDES)
        self.joints = tuple(m.joint(m.actuator_trnid[a, 0]).name for a in range(m.nu))
        joint_ids = m.actuator_trnid[:, 0]
        self.qpos_index = m.jnt_qposadr[joint_ids].copy()
        self.dof_index = m.jnt_dofadr[joint_ids].copy()
        self.kp = m.actuator_gainprm[:, 0].copy()
        self.kd = -m.actuator_biasprm[:, 2].copy()
        self.effort = m.actuator_forcerange[:, 1].copy()
        self.mass = float(m.body_subtreemass[self.base])
        self._force = np.zeros(6)
        self._sole_of_geom = {g: k for k, g in enumerate(self.sole_geoms)}
        #: The real sole's centre relative to the sole site (the support box's centre), in the foot's frame, m.
        self.sole_offset = np.array(preset.sole.center[:2]) - np.array(preset.support[:2])
        region = preset.cop_region
        if region is not None:
            actual = actuated_cop_region(self.model, preset)
            stated = (*region.x, *region.y)
            if max(abs(a - b) for a, b in zip(actual, stated)) > COP_REGION_TOLERANCE:
                raise PresetError(f"{preset.source}: cop_region: x {list(region.x)}, y {list(region.y)} is not what"
                                  f" the model's ankle effort limits give (x [{actual[0]:.4f}, {actual[1]:.4f}],"
                                  f" y [{actual[2]:.4f}, {actual[3]:.4f}])")
        from .reach import check_step_reach  # (reach imports this module's PresetError through .preset)

        #: The legs' reach (:func:`.reach.leg_reach`), computed when the preset states a ``step_reach``.
        self.leg_reach = check_step_reach(self.model, preset)

    # ------------------------------------------------------------ commands
    def command(self, q_ref: np.ndarray, v_ref: np.ndarray) -> None:
        """Servo references: joint angles (n,) rad and velocities (n,) rad/s, in actuator order.

        A MuJoCo position actuator pulls with ``kp (ctrl - q) - kd q̇``: ``ctrl = q_ref + (kd/kp) q̇_ref`` makes it
        ``kp (q_ref - q) + kd (q̇_ref - q̇)`` exactly.
        """
        self.data.ctrl[:] = q_ref + (self.kd / self.kp) * v_ref

    # ------------------------------------------------------------ measurements
    def com(self) -> np.ndarray:
        """Whole-body CoM (3,), m, world frame (valid after a step or :func:`mujoco.mj_forward`)."""
        return self.data.subtree_com[self.base].copy()

    def com_velocity(self) -> np.ndarray:
        """Whole-body CoM velocity (3,), m/s (MuJoCo's subtree linear velocity of the base)."""
        mujoco.mj_subtreeVel(self.model, self.data)
        return self.data.subtree_linvel[self.base].copy()

    def contacts(self) -> tuple[FootContact, FootContact]:
        """Left and right soles' vertical forces and centres of pressure, from the contact forces."""
        m, d = self.model, self.data
        force = np.zeros(2)
        moment = np.zeros((2, 2))
        for i in range(d.ncon):
            contact = d.contact[i]
            side = self._sole_of_geom.get(contact.geom1, self._sole_of_geom.get(contact.geom2))
            if side is None:
                continue
            mujoco.mj_contactForce(m, d, i, self._force)
            fz = abs(self._force[0] * contact.frame[2])  # the normal force's vertical part (floor: normal = z)
            force[side] += fz
            moment[side] += fz * contact.pos[:2]
        return tuple(FootContact(float(force[k]), moment[k] / force[k] if force[k] > 0.0 else np.full(2, np.nan))
                     for k in range(2))

    def cop(self, contacts: tuple[FootContact, FootContact] | None = None) -> np.ndarray | None:
        """The CoP (2,) of both soles' vertical forces on the floor, m; None in the air."""
        contacts = contacts or self.contacts()
        total = contacts[0].force + contacts[1].force
        if total < CONTACT_FORCE_THRESHOLD:
            return None
        return sum(c.force * c.cop for c in contacts if c.force > 0.0) / total

    def sole_pose(self, side: int) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) m and rotation matrix (3, 3) of sole ``side`` (0 left, 1 right) in the world."""
        site = self.sole_sites[side]
        return self.data.site_xpos[site].copy(), self.data.site_xmat[site].reshape(3, 3).copy()

    def sole_tilt(self, side: int) -> float:
        """Angle between sole ``side``'s normal and the vertical, in rad."""
        return float(math.acos(min(1.0, max(-1.0, self.data.site_xmat[self.sole_sites[side]][8]))))

    def base_height(self) -> float:
        """Height of the base link's origin above the floor, m."""
        return float(self.data.xpos[self.base][2])

    def base_tilt(self) -> float:
        """Angle between the base link's z axis and the vertical, in rad."""
        return float(math.acos(min(1.0, max(-1.0, self.data.xmat[self.base][8]))))

