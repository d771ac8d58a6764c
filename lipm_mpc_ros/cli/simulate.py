"""Offline closed-loop simulation of a footstep plan, without ROS.

Usage::

    simulate --plan PLAN.yaml [--push T:VX:VY ...] [--com-height-true H]
             [--params PARAMS.yaml] [--method proxqp|riccati|preview]
             [--duration S] [--json] [--trajectory OUT.csv] [--plot OUT.png]
             [--bag OUT.mcap] [--seed N] [--set NAME=VALUE ...] [--steps-taken OUT.yaml]
             [--replan T:PLAN.yaml ...] [--set-at T:NAME=VALUE ...] [--delay S [--stamped]] [--no-zmp]

(or ``python -m lipm_mpc_ros.cli.simulate ...``). The simulated robot starts
at rest with its CoM above the middle of the initial stance and is driven by
:class:`~lipm_mpc_ros.controller.WalkingController` for one solve per control
tick (:func:`~lipm_mpc_ros.simulation.simulate_walk`).

Settings start from the package's ``config/lipm_mpc.yaml`` (its values are the
:class:`~lipm_mpc_ros.settings.ControllerSettings` defaults), then ``--params``
(a ROS 2 parameter file, section ``lipm_mpc``), then ``--method``, then each
``--set NAME=VALUE`` (VALUE read as a YAML scalar: ``true``, ``0.2``, ``proxqp``).

Operations during the walk, each at plan time ``T`` (s, the clock of ``--plan``'s touchdown times), through
the same core calls as the mpc node (between the ticks around ``T``, effective from the next one):

* ``--replan T:PLAN.yaml``: a new plan arrives (plan-file format, touchdown times on the same clock as
  ``--plan``'s; its first entries as a mid-walk plan on the ``footstep_plan`` topic has them: the current
  stance, see :mod:`~lipm_mpc_ros.plan_checks`). It is admitted and spliced onto the walk, or rejected with
  the reason (:meth:`~lipm_mpc_ros.controller.WalkingController.admit`).
* ``--set-at T:NAME=VALUE``: a parameter change (VALUE as for ``--set``), applied without forgetting the walk
  or rejected with the reason (:meth:`~lipm_mpc_ros.controller.WalkingController.update_settings`;
  ``control_period`` cannot change here: the simulator's ticks are fixed).

Both are repeatable; ``--json`` lists each with ``accepted`` and, if rejected, ``reason``, and counts the
``rejections``.

``--delay S`` makes the robot's measurements (CoM state, ZMP) arrive ``S`` s late, stamped at their arrival as a
robot without measurement stamps does (the node's zero stamp): the controller takes them as
``measurement_delay`` old and identifies the latency online (``estimate_measurement_delay``,
:mod:`~lipm_mpc_ros.measurement_latency`); ``--json`` reports ``delay_s`` and the latency identified at the end,
``measurement_delay_identified_s``. With ``--stamped`` they carry the time they were taken instead (then the
prediction through the commanded jerks is exact).

A robot whose true ZMP leaves the soles by more than 1 mm has fallen (``fell``, at ``fell_at`` s, the tick the
first such instant lies in); once it is down (more than 5 cm outside, or no sole on the ground: ``down_at``)
the simulation stops integrating there and the figures are those of the walk up to it.

Exit status: 0 when the simulation ran (whether or not the walk completed:
see ``completed``, which means walked to the end without falling, and
``fell``, the true ZMP more than 1 mm outside the true support polygon at
some instant), 2 on bad input (plan, parameters, options; one line
``simulate: error: ...`` on stderr), 1 when an output file cannot be written.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..controller import WalkingController
from ..exceptions import LipmMpcError, PlanError, SettingsError
from ..footsteps import FootstepPlan, load_plan, plan_to_dict
from ..settings import METHODS, ControllerSettings, describe, load_settings, parameters_from_file, with_values
from ..simulation import (
    FIXED_OFFLINE,
    TRAJECTORY_HEADER,
    Replan,
    RobotOptions,
    SettingChange,
    WalkResult,
    parse_push,
    simulate_walk,
)
from ..stepping_mpc import ADJUSTED_DISTANCE, adjustments
from .arguments import non_negative_float, positive_float

PROG = "simulate"
NODE_NAME = "lipm_mpc"
PARAMS_FILE_NAME = "lipm_mpc.yaml"


#: Parameters of the lipm_mpc node that are not controller settings (not used offline).
NODE_PARAMETERS = frozenset({"world_frame", "left_foot_id", "right_foot_id", "use_sim_time", "max_open_loop",
                             "max_prediction_error", "max_tick_gap", "release_after", "realtime_priority"})


class InputError(Exception):
    """Bad input: reported as one ``simulate: error:`` line, exit status 2."""


def default_params_file() -> Path | None:
    """The package's ``config/lipm_mpc.yaml``: next to this code (source tree), else the installed share."""
    candidate = Path(__file__).resolve().parents[2] / "config" / PARAMS_FILE_NAME
    if candidate.is_file():
        return candidate
    try:
        from ament_index_python.packages import get_package_share_directory

        candidate = Path(get_package_share_directory("lipm_mpc_ros")) / "config" / PARAMS_FILE_NAME
    except Exception:  # ament_index_python missing or the package not in the ament index
        return None
    return candidate if candidate.is_file() else None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Simulate a footstep plan in closed loop (LIPM robot + walking MPC), without ROS.",
        epilog="Exit status: 0 simulation ran (see 'completed'), 2 bad input, 1 output not written.",
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--plan", metavar="PLAN.yaml",
                        help="footstep plan: steps: [{foot, x, y, yaw, t}, ...], t in s from the plan's start")
    source.add_argument("--cmd-vel", metavar="PROFILE.csv", dest="cmd_vel",
                        help="walk on a velocity command instead: CSV rows t, vx, vy, wz (s, m/s, m/s, rad/s in the"
                             " heading frame), each held from t on; footsteps placed online from standing at the"
                             " origin (lipm_mpc_ros.velocity_command); default duration: 4 s after the last row")
    parser.add_argument("--robot", default="lipm", metavar="ROBOT",
                        help="lipm (the LIPM robot, default), or a humanoid body in MuJoCo: g1, talos (config/robots/)"
                             " or a preset YAML (needs the humanoid extra: mujoco, mink, daqp, example-robot-data)")
    parser.add_argument("--video", metavar="OUT.mp4", help="with --robot g1|talos: write the walk's video (MP4)")
    parser.add_argument("--push", action="append", default=[], metavar="T:VX:VY",
                        help="add VX, VY m/s to the CoM velocity at plan time T s (repeatable)")
    parser.add_argument("--com-height-true", type=positive_float, default=None, metavar="H",
                        help="true CoM height of the simulated robot in m (default: the controller's com_height)")
    parser.add_argument("--params", metavar="PARAMS.yaml",
                        help=f"ROS 2 parameter file (section {NODE_NAME}) applied over the defaults")
    parser.add_argument("--method", choices=METHODS, help="controller method (overrides the parameter files)")
    parser.add_argument("--duration", type=positive_float, default=None, metavar="S",
                        help="simulated time in s from the first footstep (default: until 3 s after the last touchdown)")
    parser.add_argument("--json", action="store_true", help="print one JSON object with the figures of the walk")
    parser.add_argument("--trajectory", metavar="OUT.csv",
                        help=f"write the true robot state per control tick as CSV ({TRAJECTORY_HEADER})")
    parser.add_argument("--plot", metavar="OUT.png", help="write a PNG figure of the walk")
    parser.add_argument("--bag", metavar="OUT.mcap",
                        help="write the walk as a ROS 2 bag (MCAP) with the nodes' topics, in simulated time"
                             " (needs rclpy, the ROS message packages and mcap)")
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the simulated robot's noise generator")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="set_values",
                        help="set one controller setting (e.g. step_adjustment=true), after --params and --method"
                             " (repeatable)")
    parser.add_argument("--steps-taken", metavar="OUT.yaml",
                        help="write the footsteps where the feet touched down, in the plan file format")
    parser.add_argument("--replan", action="append", default=[], metavar="T:PLAN.yaml",
                        help="a new plan arriving at plan time T s, touchdown times on --plan's clock, starting"
                             " from the current stance as a mid-walk plan on footstep_plan does (repeatable)")
    parser.add_argument("--set-at", action="append", default=[], metavar="T:NAME=VALUE", dest="set_at",
                        help="change one controller setting at plan time T s, as a parameter change on the node"
                             " (repeatable)")
    parser.add_argument("--delay", type=non_negative_float, default=0.0, metavar="S",
                        help="measurements arrive S s late, stamped at their arrival (a robot without measurement"
                             " stamps; the controller identifies the latency, see estimate_measurement_delay)")
    parser.add_argument("--stamped", action="store_true",
                        help="measurements carry the time they were taken (with --delay: the latency is known)")
    parser.add_argument("--no-zmp", action="store_true",
                        help="the robot measures no ZMP (no force sensors): the acceleration comes from the"
                             " estimator's observer")
    return parser


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _located(path, error: Exception) -> str:
    """``path: error``, without repeating a path the message already names."""
    return str(error) if str(path) in str(error) else f"{path}: {error}"


def load_configuration(args: argparse.Namespace) -> tuple[ControllerSettings, list[str]]:
    """Settings from the default file, ``--params`` and ``--method``; also the files read."""
    settings = ControllerSettings()
    default = default_params_file()
    files: list[str] = []
    for path in ([default] if default is not None else []) + ([args.params] if args.params is not None else []):
        try:
            values = parameters_from_file(path, NODE_NAME)
            settings = load_settings(path, NODE_NAME, base=settings)
        except SettingsError as error:
            raise InputError(_located(path, error)) from None
        files.append(str(path))
        if not values:
            _warn(f"{path}: no parameters for node {NODE_NAME}: defaults used")
        for name in sorted(set(values) - {f.name for f in describe()} - NODE_PARAMETERS):
            _warn(f"{path}: ignoring {name!r}: not a parameter of {NODE_NAME}")
    if args.method is not None:
        try:
            settings = with_values(settings, {"method": args.method})
        except SettingsError as error:
            raise InputError(f"--method {args.method}: {error}") from None
    settings = apply_set_values(settings, args.set_values)
    return settings, files


def _name_value(text: str, option: str) -> tuple[str, Any]:
    """``NAME=VALUE`` → (name, VALUE read as a YAML scalar)."""
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise InputError(f"{option} {text!r}: must be NAME=VALUE")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        value = raw
    return name, value


def apply_set_values(settings: ControllerSettings, texts: Sequence[str]) -> ControllerSettings:
    """``settings`` with each ``NAME=VALUE`` of ``--set`` applied (VALUE a YAML scalar), validated."""
    for text in texts:
        name, value = _name_value(text, "--set")
        try:
            settings = with_values(settings, {name: value})
        except SettingsError as error:
            raise InputError(f"--set {text}: {error}") from None
    return settings


def _timed(text: str, option: str, what: str) -> tuple[float, str]:
    """``T:REST`` → (T, REST), T a finite number of s."""
    head, sep, rest = text.partition(":")
    try:
        t = float(head)
    except ValueError:
        t = math.nan
    if not sep or not rest or not math.isfinite(t):
        raise InputError(f"{option} {text!r}: must be T:{what} with T a time in s")
    return t, rest


def load_events(args: argparse.Namespace, settings: ControllerSettings) -> list[Replan | SettingChange]:
    """The ``--replan`` plans (read, structure checked) and ``--set-at`` changes (each value checked against
    the starting settings), in the order given."""
    events: list[Replan | SettingChange] = []
    for text in args.replan:
        t, path = _timed(text, "--replan", "PLAN.yaml")
        try:
            events.append(Replan(t, load_plan(path)))
        except PlanError as error:
            raise InputError(f"--replan {text}: {error.reason if error.field == 'plan' else error}") from None
        except OverflowError as error:
            raise InputError(f"--replan {text}: number too large ({error})") from None
    for text in args.set_at:
        t, change = _timed(text, "--set-at", "NAME=VALUE")
        name, value = _name_value(change, "--set-at")
        if name in FIXED_OFFLINE:
            raise InputError(f"--set-at {text}: {name} cannot change in simulate (its ticks are fixed); the mpc"
                             f" node takes it")
        try:
            with_values(settings, {name: value})
        except SettingsError as error:
            raise InputError(f"--set-at {text}: {error}") from None
        events.append(SettingChange(t, {name: value}))
    return events


def load_pushes(texts: Sequence[str]):
    pushes = []
    for text in texts:
        try:
            pushes.append(parse_push(text))
        except ValueError as error:
            message = str(error)
            raise InputError(f"--push: {message}" if text in message else f"--push {text!r}: {message}") from None
    return tuple(pushes)


def load_walk(args: argparse.Namespace, settings: ControllerSettings) -> tuple[FootstepPlan, WalkingController]:
    """The plan, checked against the settings (limits, timing model), and its controller."""
    try:
        plan = load_plan(args.plan)
        controller = WalkingController(settings)
        controller.set_plan(plan)
    except PlanError as error:
        raise InputError(_located(args.plan, error)) from None
    except OverflowError as error:  # e.g. a 400-digit integer in the plan
        raise InputError(f"{args.plan}: number too large ({error})") from None
    return plan, controller


def check_output_path(option: str, path: str | None) -> None:
    """InputError unless ``path`` (given with ``option``; None: not asked for) can be written as a file."""
    if path is None:
        return
    parent = Path(path).parent
    if not parent.is_dir():
        raise InputError(f"{option}: directory {str(parent)!r} does not exist")
    if Path(path).is_dir():
        raise InputError(f"{option}: {path!r} is a directory")


def check_outputs(args: argparse.Namespace) -> None:
    for option, path in (("--trajectory", args.trajectory), ("--plot", args.plot), ("--bag", args.bag),
                         ("--steps-taken", args.steps_taken)):
        check_output_path(option, path)


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def report(result: WalkResult, args: argparse.Namespace, files: list[str], robot: RobotOptions,
           latency: float | None = None) -> dict:
    """The JSON object of a run: :meth:`WalkResult.summary` plus what was run (``latency``: the latency the
    controller identified at the end, s)."""
    data = dict(result.summary())
    data.update({
        "plan": str(args.plan),
        "params_files": files,
        "duration_s": float(result.time[-1] - result.time[0]) if len(result.time) else 0.0,
        "control_period_s": result.settings.control_period,
        "com_height_true_m": robot.com_height if robot.com_height is not None else result.settings.com_height,
        "pushes": [{"t": p.t, "vx": p.vx, "vy": p.vy} for p in robot.pushes],
        "seed": robot.seed,
        "delay_s": robot.delay,
        "stamped": robot.stamped,
        "measured_zmp": robot.measure_zmp,
        "measurement_delay_identified_s": latency,
    })
    taken = result.steps_taken if result.steps_taken is not None else result.plan
    planned = result.extra.get("plan_walked", result.plan)
    moved = adjustments(taken, planned) if len(taken) == len(planned) else np.zeros(0)
    data["steps_adjusted"] = int(np.sum(moved > ADJUSTED_DISTANCE))
    data["max_step_adjustment_m"] = float(moved.max(initial=0.0))
    if args.replan or args.set_at:
        log = result.extra.get("events", [])
        data["replans"] = [_event_entry(e, path) for e, path in zip(
            [e for e in log if e["kind"] == "replan"], _replan_paths(args))]
        data["parameter_changes"] = [_event_entry(e) for e in log if e["kind"] == "set"]
        data["rejections"] = sum(1 for e in log if not e["accepted"])
    return _finite_or_none(data)


def _replan_paths(args: argparse.Namespace) -> list[str]:
    """The ``--replan`` plan paths in the order the events are applied (by time, stable)."""
    timed = [_timed(text, "--replan", "PLAN.yaml") for text in args.replan]
    return [path for _, path in sorted(timed, key=lambda item: item[0])]


def _event_entry(entry: dict, path: str | None = None) -> dict:
    """One ``--replan`` / ``--set-at`` event as reported in ``--json``."""
    out: dict = {"t": entry["t"]}
    if path is not None:
        out.update(plan=path)
    else:
        (name, value), = entry["values"].items()
        out.update(name=name, value=value)
    out["accepted"] = entry["accepted"]
    if entry["accepted"] and path is not None:
        out.update(admission=entry["admission"], shift_s=entry["shift"])
    if not entry["accepted"]:
        out["reason"] = _one_line(entry["reason"])
    return out


def _length(value: float | None) -> str:
    """A distance in m, in mm when below 1 m."""
    if value is None:
        return "n/a"
    return f"{value * 1e3:.3f} mm" if abs(value) < 1.0 else f"{value:.4g} m"


def human_summary(data: dict, plan: FootstepPlan) -> str:
    times = data["solve_time_us"]
    mm = _length
    speed = data.get("final_speed_mps")
    lines = [
        f"plan {data['plan']}: {len(plan)} footsteps, {data['duration_s']:.2f} s simulated"
        f" ({data['ticks']} ticks of {data['control_period_s'] * 1e3:g} ms), method {data['method']}",
        f"completed: {'yes' if data['completed'] else 'NO'} (final CoM error {mm(data['final_com_error_m'])},"
        f" speed {'n/a' if speed is None else f'{speed * 1e3:.3f} mm/s'})",
        f"max ZMP violation: {mm(data['max_zmp_violation_m'])} at any instant"
        f" ({'FELL: more than 1 mm outside the sole' if data['fell'] else 'did not fall'})"
        + (f", fell at {data['fell_at']:g} s" if data["fell"] else "")
        + (f", down at {data['down_at']:g} s (simulation stopped)" if data["down_at"] is not None else ""),
        f"solve time: median {times['median']:.0f} us, p99 {times['p99']:.0f} us, max {times['max']:.0f} us;"
        f" QP ticks {data['qp_ticks']}, fallbacks {data['fallbacks']},"
        f" over 1.2 x budget {data['qp_ticks_over_budget']}, margin relieved {data['margin_relieved_ticks']}",
    ]
    if data["delay_s"] or data["stamped"]:
        identified = data["measurement_delay_identified_s"]
        lines.append(f"measurements {data['delay_s'] * 1e3:g} ms late, "
                     + ("stamped with the time they were taken" if data["stamped"] else
                        "stamped at arrival: latency identified "
                        + ("n/a" if identified is None else f"{identified * 1e3:.1f} ms")))
    if data["pushes"]:
        lines.append("pushes: " + ", ".join(f"{p['vx']:+g},{p['vy']:+g} m/s at {p['t']:g} s" for p in data["pushes"]))
    for entry in data.get("replans", []) + data.get("parameter_changes", []):
        what = f"replan {entry['plan']}" if "plan" in entry else f"{entry['name']} = {entry['value']}"
        verdict = "accepted" if entry["accepted"] else f"REJECTED: {entry['reason']}"
        lines.append(f"at {entry['t']:g} s: {what}: {verdict}")
    return "\n".join(lines)


def write_steps_taken(path: str, result: WalkResult) -> None:
    """The footsteps where the feet touched down, as a plan file (:func:`~lipm_mpc_ros.footsteps.plan_to_dict`)."""
    taken = result.steps_taken if result.steps_taken is not None else result.plan
    text = "# Footsteps where the feet touched down (simulate --steps-taken); same format as a plan file.\n"
    Path(path).write_text(text + yaml.safe_dump(plan_to_dict(taken), sort_keys=False))


def write_trajectory(path: str, result: WalkResult) -> None:
    np.savetxt(path, result.trajectory_rows(), delimiter=",", header=TRAJECTORY_HEADER, comments="", fmt="%.10g")


def write_plot(path: str, result: WalkResult, controller: WalkingController, data: dict) -> None:
    from ..plotting import plot_walk  # matplotlib only when a plot is asked for

    reference = controller.timeline.zmp_reference(result.time) if controller.timeline is not None else None
    title = (f"{Path(data['plan']).name}: method {data['method']}, "
             f"{'completed' if data['completed'] else 'NOT completed'}{', FELL' if data['fell'] else ''}, "
             f"max ZMP violation {_length(data['max_zmp_violation_m'])}")
    plot_walk(path, result.plan, controller.geometry(), result.time, result.com, result.zmp,
              title=title, zmp_reference=reference, feet=result.feet)


def _warn(message: str) -> None:
    print(f"{PROG}: warning: {_one_line(message)}", file=sys.stderr)


def open_bag(path: str, controller: WalkingController, plan: FootstepPlan, robot: RobotOptions):
    """The ``on_tick`` recorder writing ``--bag`` (ROS imported only here: the rest of simulate runs without it)."""
    try:
        from ..ros.recorder import SimulationRecorder
    except ImportError as error:
        raise InputError(f"--bag needs ROS 2 (rclpy and the message packages) and mcap (pip install mcap):"
                         f" {error}") from None
    try:
        return SimulationRecorder.open(path, controller, plan, com_height=robot.com_height)
    except ValueError as error:
        raise InputError(f"--bag: {error}") from None
    except OSError as error:
        raise InputError(f"--bag: cannot write {path}: {error.strerror or error}") from None


def run_cmd_vel(args: argparse.Namespace) -> int:
    """``--cmd-vel PROFILE.csv``: the walk on a velocity command (:func:`~lipm_mpc_ros.velocity_command.simulate_profile`)."""
    from ..velocity_command import load_profile, simulate_profile, standing_stance, step_width

    for option in ("replan", "set_at"):
        if getattr(args, option):
            raise InputError(f"--{option.replace('_', '-')} needs --plan (a velocity walk places its own footsteps)")
    if args.robot != "lipm" or args.video is not None or args.bag is not None:
        raise InputError("--cmd-vel runs the LIPM robot only, without --video or --bag")
    pushes = load_pushes(args.push)
    settings, files = load_configuration(args)
    try:
        profile = load_profile(args.cmd_vel)
    except PlanError as error:
        raise InputError(_located(args.cmd_vel, error)) from None
    check_outputs(args)
    robot = RobotOptions(com_height=args.com_height_true, pushes=pushes, seed=args.seed, delay=args.delay,
                         stamped=args.stamped, measure_zmp=not args.no_zmp)
    controller = WalkingController(settings)
    stance = standing_stance(width=step_width(settings))
    try:
        result, walk = simulate_profile(profile, settings, robot, duration=args.duration, stance=stance,
                                        controller=controller)
    except LipmMpcError as error:
        raise InputError(_located(args.cmd_vel, error)) from None
    args.plan = args.cmd_vel  # the run's input, as reported
    data = report(result, args, files, robot, controller.latency.delay)
    data["cmd_vel"] = result.extra["cmd_vel"]
    data["steps_taken"] = len(result.steps_taken)
    data["completed"] = bool(result.completed)
    def plot(path: str) -> None:
        from ..plotting import plot_walk  # matplotlib only when a plot is asked for

        title = (f"{Path(args.cmd_vel).name}: {'FELL' if data['fell'] else 'did not fall'}, max ZMP violation"
                 f" {_length(data['max_zmp_violation_m'])}, {data['steps_taken']} footsteps")
        plot_walk(path, result.steps_taken, controller.geometry(), result.time, result.com, result.zmp, title=title,
                  feet=result.feet)

    status, written = write_outputs((("--trajectory", args.trajectory, lambda p: write_trajectory(p, result)),
                                     ("--plot", args.plot, plot),
                                     ("--steps-taken", args.steps_taken, lambda p: write_steps_taken(p, result))))
    if args.json:
        print(json.dumps(_finite_or_none(data), allow_nan=False))
    else:
        print(human_summary(data, result.steps_taken))
        counts = data["cmd_vel"]
        print(f"cmd_vel: {counts['received']} commands, {counts['clamped']} clamped, {counts['ignored']} ignored"
              f" (non-finite); {counts['plans']} plans placed, {data['steps_taken']} footsteps taken")
        for path in written:
            print(f"wrote {path}")
    return status


def run(args: argparse.Namespace) -> int:
    if args.cmd_vel is not None:
        return run_cmd_vel(args)
    if args.robot != "lipm":
        from ..body.cli import run_body  # MuJoCo, imported only for a body

        return run_body(args)
    if args.video is not None:
        raise InputError("--video needs --robot g1|talos (a body to draw)")
    pushes = load_pushes(args.push)
    settings, files = load_configuration(args)
    plan, controller = load_walk(args, settings)
    check_outputs(args)
    events = load_events(args, settings)
    robot = RobotOptions(com_height=args.com_height_true, pushes=pushes, seed=args.seed, delay=args.delay,
                         stamped=args.stamped, measure_zmp=not args.no_zmp)
    t0 = plan.steps[0].t
    end = t0 + (args.duration if args.duration is not None else plan.last_touchdown - t0 + 3.0)
    for what, at in [("push", p.t) for p in pushes] + [("--replan" if isinstance(e, Replan) else "--set-at", e.t)
                                                       for e in events]:
        if at > end + 1e-12:
            _warn(f"{what} at t = {at:g} s is after the end of the run ({end:g} s): not applied")
        elif at < t0 - 1e-12:
            _warn(f"{what} at t = {at:g} s is before the plan starts ({t0:g} s): applied at the first tick")
    bag = open_bag(args.bag, controller, plan, robot) if args.bag is not None else None
    try:
        result = simulate_walk(plan, settings, robot, duration=args.duration, controller=controller, on_tick=bag,
                               events=events)
    except LipmMpcError as error:
        raise InputError(_located(args.plan, error)) from None
    finally:
        if bag is not None:
            bag.close()
    data = report(result, args, files, robot, controller.latency.delay)
    outputs = (("--trajectory", args.trajectory, lambda p: write_trajectory(p, result)),
               ("--plot", args.plot, lambda p: write_plot(p, result, controller, data)),
               ("--steps-taken", args.steps_taken, lambda p: write_steps_taken(p, result)))
    status, written = write_outputs(outputs)
    written = ([] if bag is None else [args.bag]) + written
    if args.json:
        print(json.dumps(data, allow_nan=False))
    else:
        print(human_summary(data, plan))
        for path in written:
            print(f"wrote {path}")
    return status


def write_outputs(outputs) -> tuple[int, list[str]]:
    """Write each of ``outputs`` — (option, path or None, write(path)) — whose path is given; (exit status: 1 if
    one could not be written, said on stderr with its option; the paths written)."""
    status, written = 0, []
    for option, path, write in outputs:
        if path is None:
            continue
        try:
            write(path)
            written.append(path)
        except OSError as error:
            print(f"{PROG}: error: {option}: cannot write {path}: {_one_line(error.strerror or error)}",
                  file=sys.stderr)
            status = 1
    return status, written


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``simulate`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except InputError as error:
        print(f"{PROG}: error: {_one_line(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
