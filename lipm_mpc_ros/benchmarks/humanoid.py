"""``bench humanoid`` (issue 21): a real body walking closed loop in MuJoCo, per robot and example plan.

For each robot preset and each of its example plans (``config/plans/<robot>/``, or the package's plans for a
robot that has none): whether it fell, the footsteps walked, the largest landing error, the CoM's tracking RMS
against the MPC's plan, the CoP's distance to the edge of the loaded soles (min, median), the stance soles'
largest tilt and the real-time factor of the loop (MPC + stabilizer + IK + MuJoCo, on this machine, as a
ratio of one run: the machine's load moves it), on the wall clock and on the process's CPU time (what the loop
costs, whatever else runs). Then, on each robot's stop-and-go plan (``--pushed-plan``: another of its example
plans) pushed at mid single support (:func:`lipm_mpc_ros.benchmarks.push.push_time`), the largest lateral
(towards the swing side) and forward push the body survives (bisection), with and without ``step_adjustment``,
beside the LIPM robot's limit on the same plan and preset (:func:`lipm_survives`: its footsteps within its legs' reach, as the body's must
be). Each limit is bracketed by doubling from a first push until one fails (:func:`bracketed_limit`: no fixed upper
end biases a ratio), then bisected to ``--tolerance``; the body's bracket starts at the LIPM robot's limit.
``max_rss_mib``: the process's peak memory.

Run: ``bench humanoid [--quick] [--robot g1] [--plan STEM] [--pushed-plan STEM] [--tolerance MPS] [--no-pushes]
[--stabilizer N=V] [--set N=V] [--direction lateral|forward] [--footsteps fixed|stepping] [--json]`` (or
``python -m lipm_mpc_ros.benchmarks.humanoid`` with the same options; ``--quick``: G1 only, its straight plan,
no pushes). Nothing here asserts; the figures go in the README.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..body.preset import PLANS_DIR, RobotPreset, available, load_preset
from ..exceptions import LipmMpcError
from ..footstep_reach import violations
from ..footsteps import FootstepPlan, load_plan
from ..settings import ControllerSettings
from ..simulation import Push
from ..stepping_mpc import step_reach
from .push import Scenario, push_time, stepping_settings, survived
from .push import run as run_lipm

#: Large: the verdicts do not depend on the machine's load (the MPC never runs out of time).
TIME_BUDGET: float = 10.0
#: Bisection: the first push tried (m/s; the body's bracket starts at the LIPM robot's limit instead), the
#: resolution (m/s) and the largest push tried (m/s: a limit found there is reported as "at least" it).
START, TOLERANCE, CEILING = 0.2, 0.02, 3.0
#: The plan pushed by default, per robot folder (the stop-and-go walk; ``--pushed-plan`` names another).
PUSHED_PLAN: str = "walk_and_stop.yaml"
#: A walk whose footsteps break the reach rows (``step_reach_length``, ``min_step_width``, ``max_step_width``,
#: ``step_adjustment_range``: what the legs reach) by more than this (m) is not survived: the stepping MPC's
#: fallback (``*_reach_projected``) can leave a footstep out of reach when the push leaves no reachable one.
REACH_TOLERANCE: float = 0.001


def plans_of(preset: RobotPreset) -> list[Path]:
    """The example plans of ``preset``: ``config/plans/<name>/*.yaml``, else the package's ``config/plans/*.yaml``."""
    own = sorted((PLANS_DIR / preset.name).glob("*.yaml"))
    return own or sorted(PLANS_DIR.glob("*.yaml"))


def settings_of(preset: RobotPreset, step_adjustment: bool = False,
                values: Mapping[str, Any] | None = None) -> ControllerSettings:
    """The controller settings of ``preset`` (``values`` over them, e.g. ``--set``), the time budget large."""
    settings = preset.controller_settings(values={**(values or {}), "solver_time_budget": TIME_BUDGET})
    return stepping_settings(settings) if step_adjustment else settings


def stabilizer_of(preset: RobotPreset, values: Mapping[str, Any] | None = None):
    """The stabilizer gains of ``preset`` (its ``stabilizer`` section) with ``values`` over them."""
    from ..body.stabilizer import stabilizer_settings

    return stabilizer_settings({**preset.stabilizer, **(values or {})})


def nominal(preset: RobotPreset, plan: FootstepPlan, stabilizer: Mapping[str, Any] | None = None,
            values: Mapping[str, Any] | None = None) -> dict:
    """One walk's figures (:meth:`~lipm_mpc_ros.body.walk.BodyWalk.summary`)."""
    from ..body.walk import walk_body

    summary = walk_body(plan, preset, settings_of(preset, values=values), stabilizer_of(preset, stabilizer)).summary()
    return {k: summary[k] for k in ("fell", "steps_walked", "steps_planned", "max_landing_error_m",
                                    "com_tracking_rms_m", "cop_margin_min_m", "cop_margin_median_m",
                                    "max_stance_tilt_deg", "real_time_factor", "real_time_factor_cpu")}


def within_reach(walked: FootstepPlan, plan: FootstepPlan, settings: ControllerSettings) -> bool:
    """Every footstep of ``walked`` (taken or adapted) after the initial stance within the reach rows of
    ``settings`` around ``plan`` (:func:`~lipm_mpc_ros.footstep_reach.violations`), to :data:`REACH_TOLERANCE`."""
    return float(violations(walked, plan, step_reach(settings)).max(initial=-np.inf)) <= REACH_TOLERANCE


def lipm_survives(scenario: Scenario, settings: ControllerSettings, velocity: np.ndarray) -> bool:
    """The LIPM robot survives ``velocity`` (2,) m/s at ``scenario.t_push``
    (:func:`lipm_mpc_ros.benchmarks.push.survived`) with every footstep it took within its legs' reach
    (:func:`within_reach`: a robot with these legs cannot put a foot farther)."""
    result = run_lipm(scenario, settings, velocity)
    return survived(result) and within_reach(result.steps_taken, scenario.plan, settings)


def body_survives(preset: RobotPreset, plan: FootstepPlan, settings: ControllerSettings, push: Push,
                  stabilizer: Mapping[str, Any] | None = None) -> bool:
    """The body walks ``plan`` to its end pushed by ``push``: no fall, every footstep landed within 2 cm of the plan
    as adapted."""
    from ..body.walk import walk_body

    result = walk_body(plan, preset, settings, stabilizer_of(preset, stabilizer), pushes=[push])
    return (result.completed and result.max_landing_error <= 0.02
            and within_reach(result.adapted_plan, plan, settings))


def bracketed_limit(survived: Callable[[float], bool], start: float, tolerance: float = TOLERANCE,
                    ceiling: float = CEILING) -> float:
    """Largest push (m/s) ``survived`` accepts, to ``tolerance``: the bracket doubles from ``start`` until a push
    fails (so no upper end caps the limit; at most ``ceiling``), then bisects (0 when every push fails)."""
    low, high, speed = 0.0, None, max(start, tolerance)
    while high is None:
        if survived(speed):
            low = speed
            if speed >= ceiling:
                return low
            speed = min(2.0 * speed, ceiling)
        else:
            high = speed
    while high - low > tolerance:
        middle = 0.5 * (low + high)
        if survived(middle):
            low = middle
        else:
            high = middle
    return low


def lipm_robot_settings(settings: ControllerSettings) -> ControllerSettings:
    """A body's controller settings as the LIPM robot runs them: its controller closed on its exact state, as the
    fake robot's is (``reference_blend``, the body's, off)."""
    return replace(settings, reference_blend=0.0)


def lipm_limit(plan: FootstepPlan, settings: ControllerSettings, t_push: float, direction: np.ndarray,
               tolerance: float = TOLERANCE) -> float:
    """Largest push (m/s) along ``direction`` the LIPM robot survives (:func:`lipm_survives`) with ``settings`` as
    it runs them (:func:`lipm_robot_settings`)."""
    settings = lipm_robot_settings(settings)
    scenario = Scenario(plan, t_push, settings)
    return bracketed_limit(lambda speed: lipm_survives(scenario, settings, speed * direction), START, tolerance)


def body_limit(preset: RobotPreset, plan: FootstepPlan, settings: ControllerSettings, t_push: float,
               direction: np.ndarray, start: float = START, tolerance: float = TOLERANCE,
               stabilizer: Mapping[str, Any] | None = None) -> float:
    """Largest push (m/s) along ``direction`` the body survives, to ``tolerance`` (0 if the walk fails)."""
    return bracketed_limit(
        lambda speed: body_survives(preset, plan, settings, Push(t_push, *(speed * direction)), stabilizer),
        start, tolerance)


#: The push directions (``--direction``) and footstep modes (``--footsteps``) of :func:`pushes`.
DIRECTIONS, FOOTSTEPS = ("lateral", "forward"), ("fixed", "stepping")


def pushes(preset: RobotPreset, plan: FootstepPlan, tolerance: float = TOLERANCE,
           stabilizer: Mapping[str, Any] | None = None, directions: Sequence[str] = DIRECTIONS,
           footsteps: Sequence[str] = FOOTSTEPS, values: Mapping[str, Any] | None = None) -> dict:
    """Body and LIPM limits on ``plan``, lateral (towards the swing foot's side) and forward, with and without
    stepping (only ``directions`` and ``footsteps``), with the controller settings ``values`` over the preset's."""
    settings = settings_of(preset, values=values)
    t_push = push_time(plan, settings.double_support_duration, step=1)
    swing = plan.steps[3]  # the foot in the air at t_push
    lateral = np.array([0.0, 1.0 if swing.foot == "left" else -1.0])
    out: dict = {"t_push_s": t_push}
    for name, direction in (("lateral", lateral), ("forward", np.array([1.0, 0.0]))):
        if name not in directions:
            continue
        for stepping in (False, True):
            if FOOTSTEPS[stepping] not in footsteps:
                continue
            s = settings_of(preset, stepping, values)
            key = f"{name}_{'stepping' if stepping else 'fixed'}"
            lipm = lipm_limit(plan, s, t_push, direction, tolerance)
            body = body_limit(preset, plan, s, t_push, direction, start=lipm or START, tolerance=tolerance,
                              stabilizer=stabilizer)
            out[key] = {"body_mps": round(body, 3), "lipm_mps": round(lipm, 3),
                        "ratio": round(body / lipm, 3) if lipm > 0 else None}
    return out


def measure(quick: bool = False, robots: Sequence[str] | None = None, tolerance: float = TOLERANCE,
            plans: Sequence[str] | None = None, with_pushes: bool = True,
            stabilizer: Mapping[str, Any] | None = None, directions: Sequence[str] = DIRECTIONS,
            footsteps: Sequence[str] = FOOTSTEPS, values: Mapping[str, Any] | None = None,
            pushed_plan: str = PUSHED_PLAN) -> dict:
    """The figures of ``robots`` (default: every preset; ``quick``: G1's straight plan, no pushes) on their example
    plans (``plans``: only those stems), then the pushes on each robot's ``pushed_plan`` (a file name of its example
    plans; its stem is the pushes' ``plan``; none for a robot without it) unless ``with_pushes`` is off, bisected
    to ``tolerance`` m/s (only ``directions`` and ``footsteps``), with ``stabilizer`` gains and controller settings ``values``
    over each preset's; ``max_rss_mib``: the process's peak memory so far."""
    result: dict = {}
    for name in robots or (["g1"] if quick else available()):
        preset = load_preset(name)
        paths = plans_of(preset)
        if quick:
            paths = [p for p in paths if p.stem == "straight"] or paths[:1]
        entry: dict = {"plans": {}}
        for path in paths:
            if plans and path.stem not in plans:
                continue
            clock = time.perf_counter()
            entry["plans"][path.stem] = nominal(preset, load_plan(path), stabilizer, values)
            print(f"humanoid: {name} {path.stem} in {time.perf_counter() - clock:.1f} s", file=sys.stderr)
        pushed = next((p for p in paths if p.name == pushed_plan), None)
        if with_pushes and not quick and pushed is not None:
            clock = time.perf_counter()
            entry["pushes"] = {"plan": pushed.stem, **pushes(preset, load_plan(pushed), tolerance, stabilizer,
                                                             directions, footsteps, values)}
            print(f"humanoid: {name} pushes in {time.perf_counter() - clock:.1f} s", file=sys.stderr)
        result[name] = entry
    result["max_rss_mib"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)
    return result


def table(result: dict) -> str:
    lines = [f"{'robot':6} {'plan':14} {'fell':5} {'steps':6} {'land mm':>8} {'CoM rms mm':>10} "
             f"{'CoP margin min/med mm':>22} {'tilt deg':>8} {'RTF':>5} {'RTF cpu':>7}"]
    for robot, entry in result.items():
        if not isinstance(entry, dict) or "plans" not in entry:
            continue  # max_rss_mib, machine
        for plan, s in entry["plans"].items():
            lines.append(f"{robot:6} {plan:14} {str(s['fell']):5} {s['steps_walked']:>2}/{s['steps_planned']:<3} "
                         f"{s['max_landing_error_m'] * 1e3:8.1f} {s['com_tracking_rms_m'] * 1e3:10.1f} "
                         f"{s['cop_margin_min_m'] * 1e3:10.1f} / {s['cop_margin_median_m'] * 1e3:<9.1f} "
                         f"{s['max_stance_tilt_deg']:8.2f} {s['real_time_factor']:5.2f}"
                         f" {s['real_time_factor_cpu']:7.2f}")
        for key, value in entry.get("pushes", {}).items():
            if isinstance(value, dict):
                lines.append(f"{robot:6} push {key:18} body {value['body_mps']:.3f} m/s, LIPM {value['lipm_mps']:.3f}"
                             f" m/s, ratio {value['ratio']}")
    lines.append(f"peak memory {result.get('max_rss_mib')} MiB")
    return "\n".join(lines)


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0.0:  # also NaN
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _gain(text: str) -> tuple[str, Any]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name, yaml.safe_load(value)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The options of ``bench humanoid`` (on ``parser``, e.g. ``bench``'s subparser, or a new one)."""
    parser = parser or argparse.ArgumentParser(prog="bench humanoid", description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", action="append", default=None, help="a robot preset (repeatable; default all)")
    parser.add_argument("--plan", action="append", default=None, metavar="STEM",
                        help="only this example plan of each robot (repeatable; e.g. straight)")
    parser.add_argument("--pushed-plan", default=PUSHED_PLAN[:-len(".yaml")], metavar="STEM",
                        help="the example plan pushed (default %(default)s; e.g. turning)")
    parser.add_argument("--tolerance", type=_positive, default=TOLERANCE, metavar="MPS",
                        help=f"resolution of the push bisections, m/s (default {TOLERANCE})")
    parser.add_argument("--no-pushes", dest="pushes", action="store_false", help="skip the push bisections")
    parser.add_argument("--stabilizer", action="append", default=[], type=_gain, metavar="NAME=VALUE",
                        help="a stabilizer gain over the presets' (repeatable; e.g. landing_clearance=0.5)")
    parser.add_argument("--set", dest="values", action="append", default=[], type=_gain, metavar="NAME=VALUE",
                        help="a controller setting over the presets', body and LIPM robot alike (repeatable;"
                             " e.g. com_reach_width=0)")
    parser.add_argument("--direction", action="append", choices=DIRECTIONS, default=None,
                        help="only pushes in this direction (repeatable; default both)")
    parser.add_argument("--footsteps", action="append", choices=FOOTSTEPS, default=None,
                        help="only pushes with fixed footsteps or with stepping (repeatable; default both)")
    return parser


def run(options: argparse.Namespace, quick: bool = False) -> dict:
    """:func:`measure` with the options of :func:`build_parser`."""
    preset = load_preset(options.robot[0] if options.robot else "g1")
    for option, check in (("--stabilizer", lambda: stabilizer_of(preset, dict(options.stabilizer))),
                          ("--set", lambda: settings_of(preset, values=dict(options.values)))):
        try:
            check()
        except LipmMpcError as error:
            print(f"bench humanoid: error: {option}: {error}", file=sys.stderr)
            raise SystemExit(2) from None
    return measure(quick, options.robot, options.tolerance, options.plan, options.pushes, dict(options.stabilizer),
                   options.direction or DIRECTIONS, options.footsteps or FOOTSTEPS, dict(options.values),
                   f"{options.pushed_plan}.yaml")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    parser.add_argument("--quick", action="store_true", help="G1, its straight plan, no pushes")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = run(args, args.quick)
    print(json.dumps(result, indent=2) if args.json else table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
