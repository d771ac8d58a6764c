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

    def controller_settings(self, base: ControllerSettings | None = None,
                            values: Mapping[str, Any] | None = None) -> ControllerSettings:
        """The controller settings of this robot: ``base`` with the preset's sole, CoM height and
        ``controller`` section, then ``values`` (e.g. ``--set``) over them.

        Raises:
            SettingsError: on an unknown or rejected value.
        """
        preset = {"foot_length": self.sole.length, "foot_width": self.sole.width, "com_height": self.com_height}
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
