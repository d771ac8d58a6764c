"""Settings of the walking controller: every tunable, declared once.

Each field of :class:`ControllerSettings` carries its unit, range and
description in its metadata; the ROS node declares its parameters from them
(:mod:`ros.parameters`), the CLI reads the same names from a parameter file,
and :func:`validate` checks the cross-field rules with a reason.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .exceptions import SettingsError

METHODS: tuple[str, ...] = ("proxqp", "riccati", "preview")
SOLVERS: tuple[str, ...] = ("proxqp", "daqp")
LATE_PLAN_ACTIONS: tuple[str, ...] = ("shift", "reject")


def setting(default: Any, description: str, unit: str = "", low: float | None = None,
            high: float | None = None, choices: tuple[str, ...] | None = None) -> Any:
    """A dataclass field with the metadata a ROS parameter declaration needs."""
    return field(default=default, metadata={
        "description": description, "unit": unit, "low": low, "high": high, "choices": choices})


@dataclass(frozen=True)
class ControllerSettings:
    """All settings of the walking controller (names are the ROS parameter names)."""

    # Timing and model.
    control_period: float = setting(0.01, "Period of the control loop: one MPC solve and command per tick", "s", 0.0005, 0.1)
    sampling_period: float = setting(0.1, "Sampling period T of the MPC horizon (must be >= control_period)", "s", 0.001, 0.5)
    horizon_steps: int = setting(16, "Number N of MPC samples over the horizon", "", 1, 400)
    com_height: float = setting(0.8, "Height h of the CoM in the controller's LIPM", "m", 0.05, 5.0)
    gravity: float = setting(9.81, "Gravity g", "m/s^2", 0.1, 30.0)
    # Feet and plan.
    foot_length: float = setting(0.2, "Sole length (along the foot's yaw)", "m", 0.01, 1.0)
    foot_width: float = setting(0.1, "Sole width", "m", 0.01, 1.0)
    zmp_margin: float = setting(0.01, "Safety margin kept between the planned ZMP and the edges of the support polygon whenever it can be kept", "m", 0.0, 0.2)
    zmp_margin_min: float = setting(0.002, "Margin the MPC gives zmp_margin up to when keeping it is infeasible (a push); min(zmp_margin_min, zmp_margin) is used", "m", 0.0, 0.2)
    double_support_duration: float = setting(0.1, "Duration of each double support after a touchdown", "s", 0.0, 5.0)
    max_plan_steps: int = setting(1000, "Longest footstep plan accepted", "", 2, 100000)
    max_step_length: float = setting(0.6, "Largest distance accepted between consecutive footsteps", "m", 0.01, 10.0)
    # Cost.
    weight_zmp: float = setting(1.0, "Weight Q of the ZMP tracking error (per sample)", "1/m^2", 0.0, 1e9)
    weight_com_velocity: float = setting(1e-3, "Weight of the CoM velocity tracking error (per sample)", "s^2/m^2", 0.0, 1e9)
    weight_com_position: float = setting(0.0, "Weight of the CoM position tracking error (per sample)", "1/m^2", 0.0, 1e9)
    weight_jerk: float = setting(1e-6, "Weight R of the CoM jerk (per sample)", "s^6/m^2", 1e-12, 1e9)
    weight_terminal_dcm: float = setting(100.0, "Weight P of the final DCM error to its reference (stability)", "1/m^2", 0.0, 1e12)
    weight_zmp_slack: float = setting(1e6, "Weight of the ZMP constraint violation (soft constraints keep the QP feasible)", "1/m^2", 1.0, 1e12)
    # Bounds (0 disables).
    jerk_limit: float = setting(0.0, "Bound on |jerk| per axis; 0 disables", "m/s^3", 0.0, 1e6)
    com_velocity_limit: float = setting(0.0, "Bound on |CoM velocity| per axis over the horizon; 0 disables", "m/s", 0.0, 100.0)
    com_acceleration_limit: float = setting(0.0, "Bound on |CoM acceleration| per axis over the horizon; 0 disables", "m/s^2", 0.0, 1000.0)
    # Method and solver.
    method: str = setting("proxqp", "Controller: proxqp (constrained MPC), riccati (unconstrained DP), preview (Kajita 2003)", choices=METHODS)
    solver: str = setting("proxqp", "QP solver of the proxqp method: proxqp (ProxQP, warm-started) or daqp (exact active set, optional package)", choices=SOLVERS)
    solver_max_iterations: int = setting(200, "Iteration budget of one QP solve", "", 1, 100000)
    solver_eps_abs: float = setting(1e-9, "Absolute accuracy of the QP solver (scaled problem)", "", 1e-13, 1e-2)
    solver_time_budget: float = setting(0.005, "Wall-time budget of one QP solve; past it the solve stops and a fallback is used", "s", 1e-5, 60.0)
    preview_weight_error: float = setting(1.0, "Preview control: weight Q_e of the integrated ZMP error", "", 1e-12, 1e12)
    preview_weight_input: float = setting(1e-6, "Preview control: weight R of the jerk increment", "", 1e-15, 1e12)
    # Inputs.
    state_timeout: float = setting(0.1, "Age past which the CoM state is stale: the node goes on open loop on its own prediction", "s", 0.001, 10.0)
    zmp_timeout: float = setting(0.05, "Age past which a measured ZMP is no longer used to estimate the CoM acceleration", "s", 0.0, 10.0)
    zmp_pairing_tolerance: float = setting(0.006, "Largest stamp difference at which a measured ZMP counts as measured with a CoM state (the same instant); farther apart it is brought to the state's time through the commanded jerks. Keep it below the state period: a ZMP one period from the state is the next sample's (whose state may be lost)", "s", 0.0, 1.0)
    acceleration_time_constant: float = setting(0.05, "Time constant of the CoM acceleration observer used without a measured ZMP: an acceleration error decays as exp(-t / acceleration_time_constant)", "s", 0.001, 10.0)
    measurement_delay: float = setting(0.0, "Latency assumed at the start of a measurement stamped at its arrival (a zero stamp on com_state or zmp_measured; every measurement of simulate's robot): it is taken as measured this long before it arrived and predicted to the tick through the jerks commanded since. Below state_timeout", "s", 0.0, 0.5)
    estimate_measurement_delay: bool = setting(True, "Identify the latency of measurements stamped at their arrival online, from measurement_delay on, within [0, max_measurement_delay]: the latency at which the measured CoM velocities follow the commanded jerks (lipm_mpc_ros.measurement_latency)")
    max_measurement_delay: float = setting(0.08, "Largest latency estimate_measurement_delay identifies; from measurement_delay to below state_timeout", "s", 0.0, 0.5)
    reference_blend: float = setting(0.0, "The MPC plans from its own reference pendulum (the state it planned from at the previous tick, advanced by its jerk), pulled towards the estimated CoM position and velocity by 1 - exp(-reference_blend dt) each tick, the acceleration staying the reference's (lipm_walking_controller's pattern generator; a body's stabilizer closes the fast loop on the measured DCM). 0: off, the MPC plans from the estimated state itself (the LIPM robot). A humanoid body: 5 (G1 walks from about 0, the MPC open loop on its reference, to 20, and falls from 50 on: the servos' lag closes through the MPC)", "1/s", 0.0, 1000.0)
    dcm_handover: float = setting(0.0, "With reference_blend and step_adjustment on: share of the DCM error the support polygon cannot hold (the estimated DCM minus the reference's, its component along the stance soles' heading beyond the room from the reference's ZMP to the polygon plus dcm_handover_deadband: the part that grows whatever the ZMP does) moved into the reference at once instead of through reference_blend: the reference's velocity moves by omega x it, so the stepping MPC sees a push in the tick it comes (G1's forward limit with stepping 0.458 -> 0.518 m/s). 0: off", "", 0.0, 1.0)
    dcm_handover_lateral: float = setting(0.0, "The same as dcm_handover, across the stance soles' heading (0: off; G1 keeps it off: its early sideways catch step then left the stance leg beyond its reach)", "", 0.0, 1.0)
    dcm_handover_deadband: float = setting(0.02, "DCM error left to the body's stabilizer beyond the support polygon's room (the polygon the MPC plans in, zmp_margin not taken off) before dcm_handover hands the rest over. A measured figure, not a geometric one: the stabilizer's desired ZMP stays inside that polygon too, and the real sole reaches past it (G1's toe is 33 mm past its cop_region). G1's forward limit with stepping (weight_footstep 20): 0 -> 0.418, 0.02 -> 0.518, 0.035 -> 0.458 m/s (0: the footsteps ran away on every mm of error once the reference's ZMP sat on the polygon's edge)", "m", 0.0, 0.5)
    # Plan checks.
    max_stance_offset: float = setting(0.05, "Largest distance accepted between a new plan's initial stance and the feet the robot stands on (standing without a plan: between the stance's midpoint and the CoM)", "m", 0.0, 100.0)
    late_plan: str = setting("shift", "What to do with a plan whose first lift-off is less than min_lift_off_lead ahead: shift it in time (only while the robot stands in its initial stance) or reject it", choices=LATE_PLAN_ACTIONS)
    min_lift_off_lead: float = setting(0.5, "Least time from a plan's arrival to its first lift-off (the weight shift needs it)", "s", 0.0, 10.0)
    # Swing feet.
    swing_height: float = setting(0.05, "Apex height of the swing-foot trajectories above the ground (0: the feet shuffle)", "m", 0.0, 0.5)
    swing_max_speed: float = setting(2.0, "Horizontal speed above which a swing replanned for a moved footstep is reported (it is applied anyway)", "m/s", 0.01, 100.0)
    # Reactive stepping (lipm_mpc_ros.stepping_mpc).
    step_adjustment: bool = setting(False, "Let the MPC move the (x, y) positions of the next footsteps to catch a push (method proxqp)")
    step_adjustment_lock: float = setting(0.1, "A footstep touching down sooner than this from now no longer moves", "s", 0.0, 10.0)
    step_reach_length: float = setting(0.4, "Largest forward/backward distance of an adjusted footstep from the previous one, in the previous one's yaw frame", "m", 0.0, 5.0)
    min_step_width: float = setting(0.12, "Smallest sideways distance of an adjusted footstep from the previous one, towards its own side (no crossing)", "m", 0.0, 5.0)
    max_step_width: float = setting(0.45, "Largest sideways distance of an adjusted footstep from the previous one", "m", 0.0, 5.0)
    step_adjustment_range: float = setting(0.3, "Half-side of the box around its planned position (in its yaw frame) an adjusted footstep stays in", "m", 0.0, 5.0)
    com_reach_length: float = setting(0.0, "Largest forward/backward distance of an adjusted footstep from the CoM at its touchdown (as the last tick planned it), in the footstep's yaw frame: the leg's reach (0: no limit)", "m", 0.0, 5.0)
    com_reach_width: float = setting(0.0, "Largest sideways distance of an adjusted footstep from the CoM at its touchdown (as the last tick planned it), towards its own side: the leg's reach (0: no limit)", "m", 0.0, 5.0)
    weight_footstep: float = setting(20.0, "Weight of an adjusted footstep's squared distance to its planned position", "1/m^2", 1e-6, 1e12)
    # Walking on a velocity command (lipm_mpc_ros.velocity_command).
    cmd_vel_max_forward: float = setting(0.35, "Largest forward velocity command (linear x > 0, heading frame); beyond: clamped and counted", "m/s", 0.0, 2.0)
    cmd_vel_max_backward: float = setting(0.15, "Largest backward velocity command (linear x < 0, heading frame); beyond: clamped and counted", "m/s", 0.0, 2.0)
    cmd_vel_max_lateral: float = setting(0.12, "Largest sideways velocity command (|linear y|, heading frame); beyond: clamped and counted", "m/s", 0.0, 2.0)
    cmd_vel_max_yaw_rate: float = setting(0.5, "Largest turning command (|angular z|); beyond: clamped and counted", "rad/s", 0.0, 5.0)
    cmd_vel_acceleration_x: float = setting(0.5, "Rate limit of the forward command walked", "m/s^2", 0.01, 100.0)
    cmd_vel_acceleration_y: float = setting(0.5, "Rate limit of the sideways command walked", "m/s^2", 0.01, 100.0)
    cmd_vel_acceleration_yaw: float = setting(1.0, "Rate limit of the turning command walked", "rad/s^2", 0.01, 100.0)
    cmd_vel_timeout: float = setting(0.5, "Age past which the latest velocity command counts as zero (the robot stops on two feet)", "s", 0.01, 100.0)
    cmd_vel_step_duration: float = setting(0.8, "Nominal step duration of a velocity walk: touchdown to touchdown (single support + double_support_duration; at least double_support_duration + 0.1 s is used)", "s", 0.2, 5.0)
    cmd_vel_step_width: float = setting(0.2, "Nominal sideways distance between the soles' centres of a velocity walk (within [min_step_width, max_step_width] is used)", "m", 0.05, 2.0)
    cmd_vel_max_step_length: float = setting(0.35, "Largest forward/backward distance of a generated footstep from the previous one, in its yaw frame (and at most step_reach_length with step_adjustment)", "m", 0.01, 2.0)
    cmd_vel_max_step_yaw: float = setting(0.4, "Largest turn of a generated footstep from the previous one", "rad", 0.0, 1.5)
    cmd_vel_stamped: bool = setting(False, "The mpc node's cmd_vel carries geometry_msgs/TwistStamped instead of geometry_msgs/Twist (as Nav2's enable_stamped_cmd_vel); read when the node is configured")

    @property
    def horizon_duration(self) -> float:
        """Length of the horizon ``N T``, in s."""
        return self.horizon_steps * self.sampling_period


def describe(settings_type: type = ControllerSettings) -> list[dataclasses.Field]:
    """The fields of a settings dataclass, in declaration order."""
    return list(dataclasses.fields(settings_type))


def _check_value(f: dataclasses.Field, value: Any) -> Any:
    """Type and range check of one setting; returns the value with its type."""
    meta, kind = f.metadata, type(f.default)
    if kind is bool:
        if not isinstance(value, bool):
            raise SettingsError(f.name, f"must be true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise SettingsError(f.name, f"must be a string, got {value!r}")
        if meta.get("choices") and value not in meta["choices"]:
            raise SettingsError(f.name, f"unknown value {value!r} (expected one of {', '.join(meta['choices'])})")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SettingsError(f.name, f"must be a number, got {value!r}")
    if kind is int:
        if isinstance(value, float) and not value.is_integer():
            raise SettingsError(f.name, f"must be an integer, got {value!r}")
        value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value):
            raise SettingsError(f.name, f"must be finite, got {value!r}")
    low, high = meta.get("low"), meta.get("high")
    if (low is not None and value < low) or (high is not None and value > high):
        raise SettingsError(f.name, f"{value!r} is outside [{low}, {high}] {meta.get('unit', '')}".rstrip())
    return value


def validate(settings: ControllerSettings) -> None:
    """Check every setting and the rules between them.

    Raises:
        SettingsError: naming the setting and why it is rejected.
    """
    for f in describe(type(settings)):
        _check_value(f, getattr(settings, f.name))
    s = settings
    if s.method != "preview" and s.control_period > s.sampling_period + 1e-12:
        raise SettingsError("control_period", f"{s.control_period} s exceeds sampling_period = {s.sampling_period} s")
    if s.zmp_margin >= min(s.foot_length, s.foot_width) / 2.0:
        raise SettingsError("zmp_margin", f"{s.zmp_margin} m leaves no room in a {s.foot_length} × {s.foot_width} m sole")
    if s.solver == "daqp":
        from .qp_solvers import daqp_available

        if not daqp_available():
            raise SettingsError("solver", "daqp is not installed (pip install daqp)")
    if s.min_step_width > s.max_step_width:
        raise SettingsError("min_step_width", f"{s.min_step_width} m exceeds max_step_width = {s.max_step_width} m")
    if s.step_adjustment and s.method != "proxqp":
        raise SettingsError("step_adjustment", f"needs method proxqp (got {s.method})")
    if s.measurement_delay >= s.state_timeout:
        raise SettingsError("measurement_delay", f"{s.measurement_delay} s is not below state_timeout ="
                            f" {s.state_timeout} s: every state stamped at its arrival would be stale")
    if s.estimate_measurement_delay and not s.measurement_delay <= s.max_measurement_delay < s.state_timeout:
        raise SettingsError("max_measurement_delay", f"{s.max_measurement_delay} s must lie in [measurement_delay"
                            f" = {s.measurement_delay} s, state_timeout = {s.state_timeout} s)")
    if s.horizon_duration > 20.0:
        raise SettingsError("horizon_steps", f"horizon of {s.horizon_duration:.1f} s exceeds 20 s")


def checked_replace(settings, values: Mapping[str, Any]):
    """A copy of a settings dataclass (fields declared with :func:`setting`) with ``values``, each checked for
    its type and range (the whole, not: :func:`with_values` validates controller settings).

    Raises:
        SettingsError: on an unknown name or a rejected value.
    """
    fields = {f.name: f for f in describe(type(settings))}
    changes = {}
    for name, value in values.items():
        if name not in fields:
            raise SettingsError(name, "unknown parameter")
        changes[name] = _check_value(fields[name], value)
    return dataclasses.replace(settings, **changes)


def with_values(settings: ControllerSettings, values: Mapping[str, Any]) -> ControllerSettings:
    """A copy of ``settings`` with ``values`` applied, validated.

    Raises:
        SettingsError: on an unknown name, a wrong type or a rejected value.
    """
    new = checked_replace(settings, values)
    validate(new)
    return new


def applies_to(key: str, node: str) -> bool:
    """Whether the node key ``key`` of a ROS parameter file applies to the node of full name ``node``.

    As rcl matches them (measured with rclpy): a key without a leading slash
    is absolute (``lipm_mpc`` is ``/lipm_mpc`` only, not ``/r1/lipm_mpc``);
    the token ``**`` stands for any number of tokens (none included:
    ``/**/lipm_mpc`` applies to ``/lipm_mpc`` and ``/r1/lipm_mpc``; ``/**`` to
    every node), ``*`` for one (``/*/lipm_mpc`` applies to ``/r1/lipm_mpc``).
    """
    tokens = key.strip("/").split("/")
    pattern = "".join("(?:/[^/]+)*" if token == "**" else "/" + re.escape(token).replace(r"\*", "[^/]+")
                      for token in tokens)
    return re.fullmatch(pattern, node if node.startswith("/") else "/" + node) is not None


def parameters_from_file(path: str | Path, node_name: str) -> dict[str, Any]:
    """The ``ros__parameters`` that apply to node ``node_name`` (at the root: ``/lipm_mpc``, or a full name) in a
    ROS parameter file: of every key that :func:`applies_to` it (``/**``, ``/**/lipm_mpc``, ``lipm_mpc``, ...),
    later keys over earlier ones, as rclpy applies one file.

    A plain mapping of names to values is accepted too.

    Raises:
        SettingsError: on unreadable YAML or a malformed file.
    """
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as error:
        raise SettingsError("params", f"cannot read {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise SettingsError("params", f"invalid YAML{where}: {getattr(error, 'problem', error)}") from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise SettingsError("params", "a parameter file must be a mapping")
    values: dict[str, Any] = {}
    sections = [key for key in data if isinstance(key, str) and applies_to(key, node_name)]
    if not sections and any(isinstance(v, Mapping) and "ros__parameters" in v for v in data.values()):
        return {}
    if not sections:
        return dict(data)
    for key in sections:
        section = data[key]
        if not isinstance(section, Mapping) or not isinstance(section.get("ros__parameters", {}), Mapping):
            raise SettingsError(f"{key}.ros__parameters", "must be a mapping")
        values.update(section.get("ros__parameters") or {})
    return values


def load_settings(path: str | Path | None = None, node_name: str = "lipm_mpc",
                  base: ControllerSettings | None = None) -> ControllerSettings:
    """Settings from a ROS parameter file (defaults where it says nothing).

    Only the names of :class:`ControllerSettings` are read; other parameters
    of the node (frames, foot ids) are ignored here.
    """
    base = base or ControllerSettings()
    if path is None:
        validate(base)
        return base
    names = {f.name for f in describe(type(base))}
    values = {k: v for k, v in parameters_from_file(path, node_name).items() if k in names}
    return with_values(base, values)
