"""``simulate --robot g1|talos``: the offline simulator's options on a humanoid body in MuJoCo.

:func:`run_body` takes the arguments ``simulate`` parsed
(:func:`lipm_mpc_ros.cli.simulate.build_parser`, plus ``--robot`` and
``--video``) and walks the plan with the robot preset's body, closed loop
(:mod:`.walk`), instead of the LIPM robot. The options mean what they mean for
the LIPM robot, on the body:

* ``--plan`` as written (positions in m; the initial stance is where the body
  stands), ``--duration``;
* ``--push T:VX:VY``: VX, VY m/s added to the velocity of the whole body (its
  free joint: every link alike) at plan time T;
* ``--params``, ``--method``, ``--set NAME=VALUE``: controller settings over
  the defaults, in that order, with the preset's sole, CoM height and
  ``controller`` section between ``--params`` and ``--method`` (the preset is
  the robot: a parameter file of the LIPM robot does not resize its feet;
  ``--set`` still overrides anything);
* ``--replan T:PLAN.yaml``: admitted and spliced at T as by the mpc node;
* ``--trajectory OUT.csv``: the body's true state per control tick
  (:data:`TRAJECTORY_HEADER`: whole-body CoM and its velocity, the CoP of the
  contact forces, each sole's pose and vertical force);
* ``--steps-taken OUT.yaml``: where the soles really landed (measured), in the
  plan file format (footsteps not landed: as the plan walked has them);
* ``--json``: one object (:func:`report`): ``fell``, ``steps_walked``,
  ``cop_margin_min_m`` (the CoP's smallest distance inside the loaded soles,
  negative outside), ``max_foot_tilt_deg`` (the largest tilt of a standing
  sole), the landings' errors, the CoM's tracking of the MPC's plan, the
  real-time factor, and ``simulate``'s own names where they apply;
* ``--video OUT.mp4``: the walk's picture (:mod:`.video`).

Options of the LIPM robot's simulation that a body has no use for
(``--com-height-true``: the body's height is the preset's; ``--delay``,
``--stamped``, ``--no-zmp``, ``--set-at``, ``--plot``, ``--bag``) are refused
(exit 2) rather than ignored. Exit status as ``simulate``'s: 0 when the walk
ran (see ``completed``, ``fell``), 2 on bad input with one line
``simulate: error: ...`` (an unknown robot; a preset that does not match its
model: soles that do not reach the floor, a CoM height the legs cannot reach;
a plan the controller rejects), 1 when an output file cannot be written.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import yaml

from ..cli import simulate as lipm_simulate
from ..cli.simulate import InputError, _finite_or_none, _one_line, apply_set_values, check_output_path, load_pushes
from ..exceptions import LipmMpcError
from ..footsteps import Footstep, FootstepPlan, load_plan, plan_to_dict
from ..settings import ControllerSettings, load_settings, with_values

#: The ``--robot`` name of the LIPM robot (``simulate``'s own simulation).
LIPM_ROBOT: str = "lipm"
#: CSV columns of ``--trajectory`` for a body: the true whole-body CoM and its velocity, the CoP of the contact
#: forces (NaN in the air), then each sole's centre, yaw and vertical force (N), as measured.
TRAJECTORY_HEADER: str = ("t,com_x,com_y,com_z,com_vx,com_vy,com_vz,cop_x,cop_y,left_x,left_y,left_z,left_yaw,"
                          "right_x,right_y,right_z,right_yaw,left_force,right_force")
#: Options of ``simulate`` a body refuses, with the reason (option, attribute, value when unused).
UNSUPPORTED: tuple[tuple[str, str, object, str], ...] = (
    ("--com-height-true", "com_height_true", None, "the body's CoM height is its preset's (stance.com_height)"),
    ("--delay", "delay", 0.0, "the body's measurements are not delayed"),
    ("--stamped", "stamped", False, "the body's measurements are not delayed"),
    ("--no-zmp", "no_zmp", False, "the body measures its CoP from the contact forces"),
    ("--set-at", "set_at", [], "not available on a body (the stabilizer is built for the starting settings)"),
    ("--plot", "plot", None, "not available on a body (use --trajectory or --video)"),
    ("--bag", "bag", None, "not available on a body"),
)


def robot_name(args: argparse.Namespace) -> str:
    """``--robot``, or the LIPM robot when ``simulate`` has no such option."""
    return getattr(args, "robot", None) or LIPM_ROBOT


def _option(args: argparse.Namespace, name: str, default=None):
    return getattr(args, name, default)


def check_options(args: argparse.Namespace) -> None:
    """Refuse the options a body has no use for (:data:`UNSUPPORTED`) and output paths that cannot be written."""
    for option, name, unused, reason in UNSUPPORTED:
        value = _option(args, name, unused)
        if value is not None and value != unused:
            raise InputError(f"{option} with --robot {robot_name(args)}: {reason}")
    for option, name in (("--trajectory", "trajectory"), ("--steps-taken", "steps_taken"), ("--video", "video")):
        check_output_path(option, _option(args, name))


def body_settings(args: argparse.Namespace, preset) -> ControllerSettings:
    """The controller settings: defaults, ``--params``, the preset, ``--method``, each ``--set``.

    Raises:
        InputError: on a file or value the settings reject.
    """
    base = ControllerSettings()
    params = _option(args, "params")
    if params is not None:
        try:
            base = load_settings(params, "lipm_mpc", base=base)
        except LipmMpcError as error:
            raise InputError(str(error) if str(params) in str(error) else f"{params}: {error}") from None
    try:
        settings = preset.controller_settings(base)
    except LipmMpcError as error:
        raise InputError(f"{preset.source}: controller: {error}") from None
    method = _option(args, "method")
    if method is not None:
        try:
            settings = with_values(settings, {"method": method})
        except LipmMpcError as error:
            raise InputError(f"--method {method}: {error}") from None
    return apply_set_values(settings, _option(args, "set_values", []) or [])


def load_inputs(args: argparse.Namespace):
    """The preset, the plan, the settings, the pushes and the replans of the run.

    Raises:
        InputError: on any bad input (one line naming it).
    """
    from ..simulation import Replan
    from .preset import load_preset

    check_options(args)
    try:
        preset = load_preset(robot_name(args))
    except LipmMpcError as error:
        raise InputError(f"--robot: {error}") from None
    settings = body_settings(args, preset)
    pushes = load_pushes(_option(args, "push", []) or [])
    try:
        plan = load_plan(args.plan)
    except LipmMpcError as error:
        raise InputError(str(error) if str(args.plan) in str(error) else f"{args.plan}: {error}") from None
    except OverflowError as error:
        raise InputError(f"{args.plan}: number too large ({error})") from None
    replans = []
    for text in _option(args, "replan", []) or []:
        head, sep, path = text.partition(":")
        try:
            t = float(head)
        except ValueError:
            t = math.nan
        if not sep or not path or not math.isfinite(t):
            raise InputError(f"--replan {text!r}: must be T:PLAN.yaml with T a time in s")
        try:
            replans.append(Replan(t, load_plan(path)))
        except LipmMpcError as error:
            raise InputError(f"--replan {text}: {error}") from None
    return preset, plan, settings, pushes, tuple(replans)


def walk(args: argparse.Namespace):
    """Walk the run's plan with its body (and record its video); the walk and the video's recorder (or None).

    Raises:
        InputError: on bad input, a preset that does not match its model, a plan the controller rejects, a video
            that cannot be rendered.
    """
    preset, plan, settings, pushes, replans = load_inputs(args)
    try:
        from .walk import walk_body
    except ImportError as error:  # the body's optional dependencies
        raise InputError(f"--robot {preset.name} needs mujoco, mink, daqp and example-robot-data (pip install"
                         f" mujoco mink daqp example-robot-data): {error}") from None
    options = {"pushes": pushes, "replans": replans, "duration": _option(args, "duration")}
    try:
        if _option(args, "video") is not None:
            from .video import walk_with_video

            result, recorder = walk_with_video(args.video, plan, preset, settings, **options)
            return result, recorder
        return walk_body(plan, preset, settings, **options), None
    except LipmMpcError as error:
        raise InputError(f"--robot {preset.name}: {error}" if preset.name not in str(error) else str(error)) from None


def report(result, args: argparse.Namespace, recorder=None) -> dict:
    """The ``--json`` object of a body's walk (``simulate``'s names where they apply; lengths in m)."""
    summary = result.summary()
    settings = result.settings
    data = {
        "robot": result.preset,
        "plan": str(args.plan),
        "completed": summary["completed"],
        "fell": summary["fell"],
        "fell_at": summary["fell_at"],
        "steps_walked": summary["steps_walked"],
        "steps_planned": summary["steps_planned"],
        "cop_margin_min_m": summary["cop_margin_min_m"],
        "cop_margin_median_m": summary["cop_margin_median_m"],
        "max_foot_tilt_deg": summary["max_stance_tilt_deg"],
        "max_landing_error_m": summary["max_landing_error_m"],
        "landings": [{"step": x.step, "foot": x.foot, "planned": x.planned.tolist(), "landed": x.landed.tolist(),
                      "error_m": x.error} for x in result.landings],
        "com_tracking_rms_m": summary["com_tracking_rms_m"],
        "cop_minus_zmp_reference_rms_m": summary["cop_minus_zmp_reference_rms_m"],
        "final_com_error_m": summary["final_com_error_m"],
        "final_speed_mps": float(np.linalg.norm(result.com_velocity[-1, :2])) if len(result.time) else None,
        "duration_s": float(result.time[-1] - result.time[0]) if len(result.time) else 0.0,
        "control_period_s": settings.control_period,
        "ticks": summary["ticks"],
        "method": settings.method,
        "step_adjustment": settings.step_adjustment,
        "pushes": [{"t": p.t, "vx": p.vx, "vy": p.vy} for p in load_pushes(_option(args, "push", []) or [])],
        "real_time_factor": summary["real_time_factor"],
        "real_time_factor_cpu": summary["real_time_factor_cpu"],
        "wall_time_s": summary["wall_time_s"],
    }
    from ..stepping_mpc import ADJUSTED_DISTANCE, adjustments

    taken, planned = result.adapted_plan, result.plan
    moved = adjustments(taken, planned) if len(taken) == len(planned) else np.zeros(0)
    data["steps_adjusted"] = int(np.sum(moved > ADJUSTED_DISTANCE))
    data["max_step_adjustment_m"] = float(moved.max(initial=0.0))
    if _option(args, "replan"):
        paths = [text.partition(":")[2] for text in sorted(args.replan, key=lambda x: float(x.partition(":")[0]))]
        data["replans"] = [{**{k: v for k, v in e.items() if k != "shift"}, "plan": path,
                            **({"shift_s": e["shift"]} if "shift" in e else {})}
                           for e, path in zip(result.events, paths)]
        data["rejections"] = sum(1 for e in result.events if not e["accepted"])
    if recorder is not None:
        data["video"] = {"path": str(args.video), "frames": recorder.frames, "fps": recorder.fps}
    return _finite_or_none(data)


def trajectory_rows(result) -> np.ndarray:
    """The columns of :data:`TRAJECTORY_HEADER`, one row per tick."""
    n = len(result.time)
    soles = result.soles.reshape(n, 8)
    return np.column_stack([result.time, result.com, result.com_velocity, result.cop, soles, result.forces])


def steps_taken(result) -> FootstepPlan:
    """The footsteps where the soles landed (measured x, y; yaws and times as walked), the initial stance as it
    stood, the footsteps not landed as the plan walked has them."""
    plan = result.adapted_plan
    steps = list(plan.steps)
    for landing in result.landings:
        if landing.step < len(steps):
            s = steps[landing.step]
            steps[landing.step] = Footstep(s.foot, float(landing.landed[0]), float(landing.landed[1]), s.yaw, s.t)
    return FootstepPlan(tuple(steps))


def human_summary(data: dict) -> str:
    mm = lambda v: "n/a" if v is None else f"{v * 1e3:.1f} mm"  # noqa: E731
    lines = [
        f"robot {data['robot']}, plan {data['plan']}: {data['duration_s']:.2f} s simulated ({data['ticks']} ticks of"
        f" {data['control_period_s'] * 1e3:g} ms), method {data['method']}",
        f"completed: {'yes' if data['completed'] else 'NO'}; steps walked {data['steps_walked']}/"
        f"{data['steps_planned']}" + (f"; FELL at {data['fell_at']:g} s" if data["fell"] else "; did not fall"),
        f"landings within {mm(data['max_landing_error_m'])} of the plan; CoP at least {mm(data['cop_margin_min_m'])}"
        f" inside the soles (median {mm(data['cop_margin_median_m'])}); feet tilted at most"
        f" {data['max_foot_tilt_deg']:.2f} deg; CoM tracking RMS {mm(data['com_tracking_rms_m'])}",
        "real-time factor " + ("n/a" if data["real_time_factor"] is None else f"{data['real_time_factor']:.2f}")
        + ("" if data.get("real_time_factor_cpu") is None else f" (on CPU time {data['real_time_factor_cpu']:.2f})"),
    ]
    if data["pushes"]:
        lines.append("pushes: " + ", ".join(f"{p['vx']:+g},{p['vy']:+g} m/s at {p['t']:g} s" for p in data["pushes"]))
    for entry in data.get("replans", []):
        verdict = "accepted" if entry["accepted"] else f"REJECTED: {entry['reason']}"
        lines.append(f"at {entry['t']:g} s: replan {entry['plan']}: {verdict}")
    if "video" in data:
        lines.append(f"video: {data['video']['frames']} frames at {data['video']['fps']:.1f} fps")
    return "\n".join(lines)


def write_outputs(result, args: argparse.Namespace) -> tuple[int, list[str]]:
    """``--trajectory`` and ``--steps-taken``; the exit status (1 if one cannot be written) and the files written."""
    outputs = (("--trajectory", _option(args, "trajectory"), lambda p: np.savetxt(
                   p, trajectory_rows(result), delimiter=",", header=TRAJECTORY_HEADER, comments="", fmt="%.10g")),
               ("--steps-taken", _option(args, "steps_taken"), lambda p: Path(p).write_text(
                   f"# Footsteps where the soles of {result.preset} landed (simulate --robot {result.preset}"
                   " --steps-taken); same format as a plan file.\n"
                   + yaml.safe_dump(plan_to_dict(steps_taken(result)), sort_keys=False))))
    return lipm_simulate.write_outputs(outputs)


def run_body(args: argparse.Namespace) -> int:
    """``simulate`` on the body of ``args.robot`` (see the module docstring); the exit status.

    Prints the summary (or ``--json``'s object) on stdout, errors as one ``simulate: error:`` line on stderr.
    """
    try:
        result, recorder = walk(args)
    except InputError as error:
        print(f"simulate: error: {_one_line(error)}", file=sys.stderr)
        return 2
    status, written = write_outputs(result, args)
    if recorder is not None:
        written.append(str(args.video))
    data = report(result, args, recorder)
    if _option(args, "json", False):
        print(json.dumps(data, allow_nan=False))
    else:
        print(human_summary(data))
        for path in written:
            print(f"wrote {path}")
    return status
