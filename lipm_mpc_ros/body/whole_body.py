"""The whole-body layer: differential inverse kinematics each control tick (``mink``).

Each tick, :meth:`WholeBodyIk.solve` moves the IK's own configuration (a
kinematic robot with a floating base, never reset to the measured body: the
servos track it, so its stiffness is theirs) towards the tick's targets, as
``walking_trajectory`` carries them:

* the CoM (x, y from the stabilizer's command, z at the preset's CoM height);
* both soles (position and yaw of the feet's references, flat on the floor, or
  tilted by the stabilizer's ankle admittance);
* the pelvis and the torso upright, turned to the feet's mean yaw;
* a posture (the preset's), and the joint limits as constraints.

One QP per iteration (``mink.solve_ik``, daqp backend), ``iterations`` per
tick at the control period; the joint references are the configuration's
joints, their velocities its change over the tick.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mink
import numpy as np

from ..settings import checked_replace, setting
from .model import SIDES, Body
from .preset import PresetError, RobotPreset


@dataclass(frozen=True)
class WholeBodySettings:
    """Weights and iterations of the whole-body IK (the preset's ``whole_body`` section overrides them)."""

    com_cost: float = setting(100.0, "Weight of the CoM task in x and y (the stabilizer's command)", "1/m", 0.0, 1e6)
    com_height_cost: float = setting(20.0, "Weight of the CoM task in z (the preset's CoM height)", "1/m", 0.0, 1e6)
    foot_position_cost: float = setting(200.0, "Weight of each sole's position task", "1/m", 0.0, 1e6)
    foot_orientation_cost: float = setting(50.0, "Weight of each sole's orientation task", "1/rad", 0.0, 1e6)
    pelvis_cost: float = setting(5.0, "Weight of the pelvis orientation task (upright, the feet's mean yaw)", "1/rad", 0.0, 1e6)
    torso_cost: float = setting(5.0, "Weight of the torso orientation task (upright, the feet's mean yaw)", "1/rad", 0.0, 1e6)
    posture_cost: float = setting(0.3, "Weight of the posture task (the preset's posture)", "1/rad", 0.0, 1e6)
    damping: float = setting(1e-3, "Levenberg-Marquardt damping of the IK's QP", "", 0.0, 10.0)
    iterations: int = setting(1, "IK iterations per control tick (one QP each)", "", 1, 20)
    solver: str = setting("daqp", "QP backend of mink (through qpsolvers)", choices=("daqp", "proxqp", "quadprog"))


@dataclass(frozen=True)
class SoleTarget:
    """Where a sole should be: centre of its bottom face (3,) m, yaw (rad), and a tilt (roll, pitch, rad) about
    its own axes (0, 0: flat on the floor)."""

    position: np.ndarray
    yaw: float
    roll: float = 0.0
    pitch: float = 0.0

    def transform(self) -> mink.SE3:
        rotation = mink.SO3.from_rpy_radians(self.roll, self.pitch, self.yaw)
        return mink.SE3.from_rotation_and_translation(rotation, np.asarray(self.position, dtype=float))


def whole_body_settings(preset: RobotPreset) -> WholeBodySettings:
    """The IK settings of ``preset`` (its ``whole_body`` section over the defaults).

    Raises:
        PresetError: on an unknown name or a rejected value.
    """
    try:
        return checked_replace(WholeBodySettings(), preset.whole_body)
    except ValueError as error:
        raise PresetError(f"{preset.source}: whole_body: {error}") from None


class WholeBodyIk:
    """Differential IK of ``body``'s model from configuration ``q`` (nq,).

    Attributes:
        configuration: mink's configuration (its own MjData): the kinematic robot the servos track.
    """

    def __init__(self, body: Body, settings: WholeBodySettings, q: np.ndarray) -> None:
        self.body = body
        self.settings = s = settings
        model = body.model
        self.configuration = mink.Configuration(model, q.copy())
        self.com_task = mink.ComTask(cost=[s.com_cost, s.com_cost, s.com_height_cost])
        self.sole_tasks = tuple(mink.FrameTask(f"{side}_sole", "site", position_cost=s.foot_position_cost,
                                               orientation_cost=s.foot_orientation_cost) for side in SIDES)
        self.pelvis_task = mink.FrameTask(model.body(body.base).name, "body", position_cost=0.0,
                                          orientation_cost=s.pelvis_cost)
        self.torso_task = mink.FrameTask(model.body(body.torso).name, "body", position_cost=0.0,
                                         orientation_cost=s.torso_cost)
        self.posture_task = mink.PostureTask(model, cost=s.posture_cost)
        self.posture_task.set_target(posture_configuration(body))
        self.tasks = [self.com_task, *self.sole_tasks, self.pelvis_task, self.torso_task, self.posture_task]
        self.limits = [mink.ConfigurationLimit(model)]

    @property
    def q(self) -> np.ndarray:
        """The IK's configuration (nq,)."""
        return self.configuration.q

    def joint_positions(self) -> np.ndarray:
        """The actuated joints' angles (n,) of the IK's configuration, in actuator order (rad)."""
        return self.configuration.q[self.body.qpos_index]

    def com(self) -> np.ndarray:
        """The IK configuration's CoM (3,), m."""
        return self.configuration.data.subtree_com[self.body.base].copy()

    def sole_position(self, side: int) -> np.ndarray:
        return self.configuration.data.site_xpos[self.body.sole_sites[side]].copy()

    def solve(self, com: np.ndarray, soles: tuple[SoleTarget, SoleTarget], dt: float,
              iterations: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Move the configuration towards the targets over ``dt`` s; joint references (n,) rad and (n,) rad/s.

        Args:
            com: CoM target (3,), m, world frame.
            soles: Left and right sole targets.
            dt: The tick, in s (the targets are those of its end).
            iterations: QPs this tick (default: the settings').
        """
        self.com_task.set_target(com)
        for task, sole in zip(self.sole_tasks, soles):
            task.set_target(sole.transform())
        heading = _mean_angle(soles[0].yaw, soles[1].yaw)
        upright = mink.SE3.from_rotation_and_translation(mink.SO3.from_z_radians(heading), np.zeros(3))
        self.pelvis_task.set_target(upright)
        self.torso_task.set_target(upright)
        before = self.joint_positions()
        for _ in range(iterations or self.settings.iterations):
            velocity = mink.solve_ik(self.configuration, self.tasks, dt, self.settings.solver,
                                     damping=self.settings.damping, limits=self.limits)
            self.configuration.integrate_inplace(velocity, dt)
        after = self.joint_positions()
        return after, (after - before) / dt


def posture_configuration(body: Body) -> np.ndarray:
    """The preset's posture as a configuration (nq,): base at the origin, upright; unnamed joints at 0."""
    model = body.model
    q = model.qpos0.copy()
    for joint, angle in body.preset.posture.items():
        q[model.jnt_qposadr[model.joint(joint).id]] = angle
    return q


def stance_targets(preset: RobotPreset, center: np.ndarray | None = None, yaw: float = 0.0
                   ) -> tuple[SoleTarget, SoleTarget]:
    """The soles of the preset's stance: ``foot_spacing`` apart about ``center`` (2,), flat, turned to ``yaw``."""
    center = np.zeros(2) if center is None else np.asarray(center, dtype=float)
    side = np.array([-np.sin(yaw), np.cos(yaw)]) * preset.foot_spacing / 2.0
    return (SoleTarget(np.array([*(center + side), 0.0]), yaw), SoleTarget(np.array([*(center - side), 0.0]), yaw))


def standing_configuration(body: Body, settings: WholeBodySettings, soles: tuple[SoleTarget, SoleTarget],
                           com_xy: np.ndarray | None = None, tolerance: float = 5e-3) -> np.ndarray:
    """The configuration (nq,) standing on ``soles`` with the CoM at the preset's height above ``com_xy``
    (default: the soles' midpoint), converged by IK from the preset's posture.

    Raises:
        PresetError: if the legs cannot put the soles there (a foot that does not touch the floor) or the CoM
            at that height, within ``tolerance`` m.
    """
    preset = body.preset
    mid = (soles[0].position[:2] + soles[1].position[:2]) / 2.0
    target = np.array([*(mid if com_xy is None else com_xy), preset.com_height])

    def converge(s: WholeBodySettings) -> tuple[WholeBodyIk, float, float]:
        q = posture_configuration(body)
        q[:2] = mid
        ik = WholeBodyIk(body, dataclasses.replace(s, iterations=1), q)
        for _ in range(300):
            ik.solve(target, soles, 0.05)
        sole_error = max(float(np.linalg.norm(ik.sole_position(k) - soles[k].position)) for k in range(2))
        return ik, sole_error, float(np.linalg.norm(ik.com() - target))

    ik, sole_error, com_error = converge(settings)
    if sole_error <= tolerance and com_error <= tolerance:
        return ik.q.copy()
    free, free_sole_error, _ = converge(dataclasses.replace(settings, com_height_cost=0.0))
    if free_sole_error <= tolerance:  # the soles reach the floor at another height: the height is wrong
        raise PresetError(f"{preset.source}: stance.com_height: the legs cannot put the CoM {preset.com_height} m"
                          f" above the floor with the soles on it (they stand it at {free.com()[2]:.3f} m)")
    raise PresetError(f"{preset.source}: the soles do not reach the floor in the stance (off by"
                      f" {sole_error * 1000:.0f} mm): check sole.center, stance.foot_spacing and stance.posture")


def _mean_angle(a: float, b: float) -> float:
    """The angle halfway between ``a`` and ``b`` (rad), the short way."""
    return float(a + 0.5 * np.angle(np.exp(1j * (b - a))))
