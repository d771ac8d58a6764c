"""Robot presets: which body walks, and everything about it that is not code.

A preset is a YAML file (``config/robots/<name>.yaml``) naming a URDF of
``example-robot-data``, its base, torso and foot links, the box sole of the
real foot, the stance the robot walks in (CoM height above the ground, foot
spacing, a posture), the position servos' gains, the physics time step, and
the settings of the controller, the whole-body IK and the stabilizer for a
robot of that size. Nothing robot-specific lives in code: a second robot is a
second preset. Reading one needs no MuJoCo; :mod:`.model` checks it against
its model (feet that touch the floor, a CoM height the legs reach).

Frames: the sole centre is given in the foot link's frame (x forward along the
sole, z up), at the sole's bottom face; lengths in m, angles in rad, gains in
N·m/rad and N·m·s/rad, armature (reflected rotor inertia) in kg·m².
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ..exceptions import LipmMpcError
from ..settings import ControllerSettings, with_values


def _config_dir() -> Path:
    """The package's ``config/``: next to this code (source tree), else the installed share."""
    candidate = Path(__file__).resolve().parents[2] / "config"
    if (candidate / "robots").is_dir():
        return candidate
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("lipm_mpc_ros")) / "config"
    except Exception:  # ament_index_python missing (or refused) or the package not in the ament index
        return candidate


#: Folder of the presets shipped with the package.
ROBOTS_DIR: Path = _config_dir() / "robots"
#: Folder of the per-robot example plans (``config/plans/<robot>/``).
PLANS_DIR: Path = _config_dir() / "plans"


class PresetError(LipmMpcError):
    """A robot preset is unknown, malformed, or does not match its model (one line, naming it)."""


@dataclass(frozen=True)
class Sole:
    """The box sole of one foot (both feet alike, mirrored in y by their own frames).

    Attributes:
        length: Along the foot's x, in m.
        width: Along the foot's y, in m.
        thickness: Of the contact box, in m (its bottom face is the sole).
        center: (3,) centre of the sole's bottom face in the foot link's frame, in m.
        friction: Sliding friction coefficient against the floor.
    """

    length: float
    width: float
    thickness: float
    center: tuple[float, float, float]
    friction: float


@dataclass(frozen=True)
class CopRegion:
    """Where the foot's actuators can hold the CoP under the body's weight: a box in the foot link's frame.

    A CoP a distance d from an ankle axis needs a torque ``F d`` about it (F the vertical force; the
    horizontal forces' moment at the axis's height above the floor is left out), so with the joint's effort
    limit τ and F = m g in single support (m: the mass above that joint) the CoP stays within ``τ / (m g)``
    of the axis, and within the sole. The preset states the box; :func:`.model.actuated_cop_region` computes
    it from the model, and :class:`.model.Body` refuses a preset whose box differs from it by more than
    :data:`COP_REGION_TOLERANCE`. The controller plans its ZMP in this box (its ``foot_length`` and
    ``foot_width``, centred on the footstep); MuJoCo keeps the whole sole.

    Attributes:
        pitch_joint, roll_joint: The left foot's ankle joints (the right foot mirrors them).
        x: (back, front) edges along the foot's x, m. y: (right, left) edges along the foot's y, m.
    """

    pitch_joint: str
    roll_joint: str
    x: tuple[float, float]
    y: tuple[float, float]

    # Rounded to 1 nm: a box stated with the sole's edges gives the sole's size exactly, not 0.21000000000000002.
    @property
    def length(self) -> float:
        return round(self.x[1] - self.x[0], 9)

    @property
    def width(self) -> float:
        return round(self.y[1] - self.y[0], 9)

    @property
    def center(self) -> tuple[float, float]:
        """The box's centre (x, y) in the foot link's frame, m: the point a footstep's position names."""
        return (round((self.x[0] + self.x[1]) / 2.0, 9), round((self.y[0] + self.y[1]) / 2.0, 9))


#: How far (m) a preset's stated ``cop_region`` may be from the one its model gives.
COP_REGION_TOLERANCE: float = 0.001


@dataclass(frozen=True)
class StepReachLimits:
    """Where an adjusted footstep may go relative to the previous one and to the CoM, as the legs allow: the
    stepping MPC's ``step_reach_length``, ``max_step_width`` (:class:`~lipm_mpc_ros.footstep_reach.StepReach`),
    ``com_reach_length`` and ``com_reach_width`` (:func:`~lipm_mpc_ros.footstep_reach.com_reach_rows`), m; the
    last two are optional (0: no limit).

    The preset states them (``step_reach:``); :func:`.reach.leg_reach` computes what the legs reach from the
    model (the leg joints' limits less the stabilizer's ``max_foot_tilt``, at the walk's CoM height) and
    :class:`.model.Body` refuses a preset that states more
    than :data:`.reach.STEP_REACH_TOLERANCE` beyond it. :meth:`RobotPreset.controller_settings` sets them.
    """

    step_reach_length: float
    max_step_width: float
    com_reach_length: float = 0.0
    com_reach_width: float = 0.0

    def settings(self) -> dict[str, float]:
        """The controller settings these set."""
        return {name: getattr(self, name) for name in REACH_SETTINGS}


#: The controller settings a preset's ``step_reach`` section sets.
REACH_SETTINGS: tuple[str, ...] = ("step_reach_length", "max_step_width", "com_reach_length", "com_reach_width")


@dataclass(frozen=True)
class ServoGroup:
    """Position servo gains of the joints whose name matches ``pattern`` (a regular expression, searched).

    The torque is ``kp (q_ref - q) + kd (q̇_ref - q̇)``, clipped to the URDF's effort limit of the joint.
    """

    pattern: str
    kp: float
    kd: float
    armature: float


@dataclass(frozen=True)
class RobotPreset:
    """One robot preset (see the module docstring); ``source`` is the file it came from."""

    name: str
    urdf: str
    base: str
    torso: str
    feet: tuple[str, str]            # link of the left foot, of the right foot
    sole: Sole
    com_height: float
    foot_spacing: float
    posture: Mapping[str, float]
    servos: tuple[ServoGroup, ...]
    timestep: float
    contact_time_constant: float
    controller: Mapping[str, Any]
    whole_body: Mapping[str, Any]
    stabilizer: Mapping[str, Any]
    source: Path
    cop_region: CopRegion | None = None   # None: the whole sole
    step_reach: StepReachLimits | None = None   # None: the controller section's (or the defaults')

    @property
    def support(self) -> tuple[float, float, float, float]:
        """The box the controller plans the ZMP in, in the foot link's frame: (centre x, centre y, length,
        width), m (the ``cop_region``, or the whole sole without one)."""
        if self.cop_region is None:
            return (self.sole.center[0], self.sole.center[1], self.sole.length, self.sole.width)
        return (*self.cop_region.center, self.cop_region.length, self.cop_region.width)

    def controller_settings(self, base: ControllerSettings | None = None,
                            values: Mapping[str, Any] | None = None) -> ControllerSettings:
        """The controller settings of this robot: ``base`` with the preset's sole, CoM height and
        ``controller`` section, then ``values`` (e.g. ``--set``) over them. The controller's sole is the
        :attr:`support` box (the ``cop_region``: where the ankles can hold the CoP).

        Raises:
            SettingsError: on an unknown or rejected value.
        """
        _, _, length, width = self.support
        preset = {"foot_length": length, "foot_width": width, "com_height": self.com_height}
        if self.step_reach is not None:
            preset.update(self.step_reach.settings())
        return with_values(base or ControllerSettings(), {**preset, **self.controller, **(values or {})})

    def servo(self, joint: str) -> ServoGroup:
        """The servo group of ``joint`` (the first whose pattern matches).

        Raises:
            PresetError: if none does.
        """
        for group in self.servos:
            if re.search(group.pattern, joint):
                return group
        raise PresetError(f"{self.source}: servos: no pattern matches joint {joint!r}")


def available() -> list[str]:
    """Names of the presets shipped with the package."""
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.yaml"))


def preset_path(name: str) -> Path:
    """The file of preset ``name`` (a shipped name such as ``g1``, or a path to a YAML file).

    Raises:
        PresetError: if there is no such preset.
    """
    path = Path(name)
    if path.suffix in (".yaml", ".yml") and path.is_file():
        return path
    shipped = ROBOTS_DIR / f"{name}.yaml"
    if shipped.is_file():
        return shipped
    raise PresetError(f"unknown robot {name!r} (expected one of {', '.join(available())}, or a preset YAML file)")


def _number(data: Mapping, key: str, where: str, low: float | None = None, positive: bool = False) -> float:
    if key not in data:
        raise PresetError(f"{where}.{key}: missing field")
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PresetError(f"{where}.{key}: must be a finite number, got {value!r}")
    if positive and value <= 0.0:
        raise PresetError(f"{where}.{key}: must be > 0, got {value!r}")
    if low is not None and value < low:
        raise PresetError(f"{where}.{key}: must be >= {low}, got {value!r}")
    return float(value)


def _text(data: Mapping, key: str, where: str) -> str:
    value = data.get(key)
    if not isinstance(value, str) or not value:
        raise PresetError(f"{where}.{key}: must be a non-empty string, got {value!r}")
    return value


def _mapping(data: Mapping, key: str, where: str, required: bool = True) -> Mapping:
    if key not in data and not required:
        return {}
    value = data.get(key)
    if not isinstance(value, Mapping):
        raise PresetError(f"{where}.{key}: must be a mapping")
    return value


def _pair(data: Mapping, key: str, where: str) -> tuple[float, float]:
    value = data.get(key)
    if not (isinstance(value, list) and len(value) == 2):
        raise PresetError(f"{where}.{key}: must be a list of 2 numbers (m, in the foot link's frame)")
    low, high = (_number({"v": v}, "v", f"{where}.{key}") for v in value)
    if not low < high:
        raise PresetError(f"{where}.{key}: {value!r}: the first edge must be below the second")
    return low, high


def _cop_region(data: Mapping, w: str) -> CopRegion | None:
    """The optional ``cop_region`` section, checked against the sole (it must lie on it)."""
    if "cop_region" not in data:
        return None
    section = _mapping(data, "cop_region", w)
    where = f"{w}: cop_region"
    region = CopRegion(pitch_joint=_text(section, "pitch_joint", where), roll_joint=_text(section, "roll_joint", where),
                       x=_pair(section, "x", where), y=_pair(section, "y", where))
    sole = _mapping(data, "sole", w)
    cx, cy = sole.get("center", [0.0, 0.0])[:2]
    half_length, half_width = sole.get("length", 0.0) / 2.0, sole.get("width", 0.0) / 2.0
    if (region.x[0] < cx - half_length - 1e-9 or region.x[1] > cx + half_length + 1e-9
            or region.y[0] < cy - half_width - 1e-9 or region.y[1] > cy + half_width + 1e-9):
        raise PresetError(f"{where}: x {list(region.x)}, y {list(region.y)} is not on the sole"
                          f" (x {cx - half_length:.4f}..{cx + half_length:.4f},"
                          f" y {cy - half_width:.4f}..{cy + half_width:.4f})")
    return region


def _step_reach(data: Mapping, w: str) -> StepReachLimits | None:
    """The optional ``step_reach`` section (the controller section must not set the same settings)."""
    if "step_reach" not in data:
        return None
    section = _mapping(data, "step_reach", w)
    where = f"{w}: step_reach"
    unknown = set(section) - set(REACH_SETTINGS)
    if unknown:
        raise PresetError(f"{where}: unknown field {sorted(unknown)[0]!r} (expected {', '.join(REACH_SETTINGS)})")
    twice = set(REACH_SETTINGS) & set(data.get("controller") or {})
    if twice:
        raise PresetError(f"{w}: controller.{sorted(twice)[0]}: set by step_reach (the legs' reach), not here")
    optional = {name: _number(section, name, where, low=0.0) for name in REACH_SETTINGS[2:] if name in section}
    return StepReachLimits(step_reach_length=_number(section, "step_reach_length", where, positive=True),
                           max_step_width=_number(section, "max_step_width", where, positive=True), **optional)


def load_preset(name: str) -> RobotPreset:
    """Read and check a preset (a shipped name or a YAML path).

    Raises:
        PresetError: naming the file and the field at fault.
    """
    path = preset_path(name)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise PresetError(f"{path}: invalid YAML: {error}".replace("\n", " ")) from None
    if not isinstance(data, Mapping):
        raise PresetError(f"{path}: a preset must be a mapping")
    w = str(path)
    model = _mapping(data, "model", w)
    feet = _mapping(model, "feet", f"{w}: model")
    sole = _mapping(data, "sole", w)
    center = sole.get("center")
    if not (isinstance(center, list) and len(center) == 3):
        raise PresetError(f"{w}: sole.center: must be a list of 3 numbers (m, in the foot link's frame)")
    stance = _mapping(data, "stance", w)
    posture = _mapping(stance, "posture", f"{w}: stance", required=False)
    for joint, angle in posture.items():
        _number(posture, joint, f"{w}: stance.posture")
    servos = data.get("servos")
    if not isinstance(servos, list) or not servos:
        raise PresetError(f"{w}: servos: must be a non-empty list of {{joints, kp, kd, armature}}")
    groups = []
    for i, group in enumerate(servos):
        where = f"{w}: servos[{i}]"
        if not isinstance(group, Mapping):
            raise PresetError(f"{where}: must be a mapping")
        pattern = _text(group, "joints", where)
        try:
            re.compile(pattern)
        except re.error as error:
            raise PresetError(f"{where}.joints: invalid pattern: {error}") from None
        groups.append(ServoGroup(pattern, _number(group, "kp", where, positive=True), _number(group, "kd", where, 0.0),
                                 _number(group, "armature", where, 0.0)))
    simulation = _mapping(data, "simulation", w)
    preset = RobotPreset(
        name=_text(data, "name", w),
        urdf=_text(model, "urdf", f"{w}: model"),
        base=_text(model, "base", f"{w}: model"),
        torso=_text(model, "torso", f"{w}: model"),
        feet=(_text(feet, "left", f"{w}: model.feet"), _text(feet, "right", f"{w}: model.feet")),
        sole=Sole(length=_number(sole, "length", f"{w}: sole", positive=True),
                  width=_number(sole, "width", f"{w}: sole", positive=True),
                  thickness=_number(sole, "thickness", f"{w}: sole", positive=True),
                  center=tuple(_number({"c": c}, "c", f"{w}: sole.center") for c in center),
                  friction=_number(sole, "friction", f"{w}: sole", positive=True)),
        com_height=_number(stance, "com_height", f"{w}: stance", positive=True),
        foot_spacing=_number(stance, "foot_spacing", f"{w}: stance", positive=True),
        posture={str(k): float(v) for k, v in posture.items()},
        servos=tuple(groups),
        timestep=_number(simulation, "timestep", f"{w}: simulation", positive=True),
        contact_time_constant=_number(simulation, "contact_time_constant", f"{w}: simulation", positive=True),
        controller=dict(_mapping(data, "controller", w, required=False)),
        whole_body=dict(_mapping(data, "whole_body", w, required=False)),
        stabilizer=dict(_mapping(data, "stabilizer", w, required=False)),
        source=path,
        cop_region=_cop_region(data, w),
        step_reach=_step_reach(data, w),
    )
    if preset.contact_time_constant < 2.0 * preset.timestep:
        raise PresetError(f"{w}: simulation.contact_time_constant: {preset.contact_time_constant} s is below twice"
                          f" the time step ({preset.timestep} s): MuJoCo's contacts would be unstable")
    if preset.foot_spacing <= preset.sole.width:
        raise PresetError(f"{w}: stance.foot_spacing: {preset.foot_spacing} m leaves the soles"
                          f" ({preset.sole.width} m wide) overlapping")
    try:
        preset.controller_settings()
    except LipmMpcError as error:
        raise PresetError(f"{w}: controller: {error}") from None
    return preset
