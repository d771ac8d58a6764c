"""``bench humanoid`` (issue 21): a real body walking closed loop in MuJoCo, per robot and example plan.

For each robot preset and each of its example plans (``config/plans/<robot>/``, or the package's plans for a
robot that has none): whether it fell, the footsteps walked, the largest landing error, the CoM's tracking RMS
against the MPC's plan, the CoP's distance to the edge of the loaded soles (min, median), the stance soles'
largest tilt and the real-time factor of the loop (MPC + stabilizer + IK + MuJoCo, on this machine, as a
ratio of one run: the machine's load moves it). Then, on each robot's stop-and-go plan pushed at mid single
support (:func:`lipm_mpc_ros.benchmarks.push.push_time`), the largest lateral (towards the swing side) and
forward push the body survives (bisection), with and without ``step_adjustment``, beside the LIPM robot's
limit on the same plan and preset (:func:`lipm_mpc_ros.benchmarks.push.bisect`).

Run: ``python -m lipm_mpc_ros.benchmarks.humanoid [--quick] [--robot g1] [--json]`` (``--quick``: G1 only,
its straight plan, no pushes). Nothing here asserts; the figures go in the README.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..body.preset import PLANS_DIR, RobotPreset, available, load_preset
from ..footsteps import FootstepPlan, load_plan
from ..settings import ControllerSettings
from ..simulation import Push
from .push import Scenario, bisect, push_time, stepping_settings

#: Large: the verdicts do not depend on the machine's load (the MPC never runs out of time).
TIME_BUDGET: float = 10.0
#: Bisection: pushes up to this (m/s), to this resolution (m/s).
UPPER, TOLERANCE = 0.6, 0.02
#: The plan pushed, per robot folder (the stop-and-go walk).
PUSHED_PLAN: str = "walk_and_stop.yaml"


def plans_of(preset: RobotPreset) -> list[Path]:
    """The example plans of ``preset``: ``config/plans/<name>/*.yaml``, else the package's ``config/plans/*.yaml``."""
    own = sorted((PLANS_DIR / preset.name).glob("*.yaml"))
    return own or sorted(PLANS_DIR.glob("*.yaml"))


def settings_of(preset: RobotPreset, step_adjustment: bool = False) -> ControllerSettings:
    settings = preset.controller_settings(values={"solver_time_budget": TIME_BUDGET})
    return stepping_settings(settings) if step_adjustment else settings


def nominal(preset: RobotPreset, plan: FootstepPlan) -> dict:
    """One walk's figures (:meth:`~lipm_mpc_ros.body.walk.BodyWalk.summary`)."""
    from ..body.walk import walk_body

    summary = walk_body(plan, preset, settings_of(preset)).summary()
    return {k: summary[k] for k in ("fell", "steps_walked", "steps_planned", "max_landing_error_m",
                                    "com_tracking_rms_m", "cop_margin_min_m", "cop_margin_median_m",
                                    "max_stance_tilt_deg", "real_time_factor")}


def body_survives(preset: RobotPreset, plan: FootstepPlan, settings: ControllerSettings, push: Push) -> bool:
    """The body walks ``plan`` to its end pushed by ``push``: no fall, every footstep landed within 2 cm of the plan
    as adapted."""
    from ..body.walk import walk_body

    result = walk_body(plan, preset, settings, pushes=[push])
    return result.completed and result.max_landing_error <= 0.02


def body_limit(preset: RobotPreset, plan: FootstepPlan, settings: ControllerSettings, t_push: float,
               direction: np.ndarray) -> float:
    """Largest push (m/s) along ``direction`` the body survives, to :data:`TOLERANCE` (0 if the walk fails)."""
    low, high = 0.0, UPPER
    if body_survives(preset, plan, settings, Push(t_push, *(UPPER * direction))):
        return UPPER
    while high - low > TOLERANCE:
        middle = 0.5 * (low + high)
        if body_survives(preset, plan, settings, Push(t_push, *(middle * direction))):
            low = middle
        else:
            high = middle
    return low


def pushes(preset: RobotPreset, plan: FootstepPlan) -> dict:
    """Body and LIPM limits on ``plan``, lateral (towards the swing foot's side) and forward, with and without
    stepping."""
    settings = settings_of(preset)
    t_push = push_time(plan, settings.double_support_duration, step=1)
    swing = plan.steps[3]  # the foot in the air at t_push
    lateral = np.array([0.0, 1.0 if swing.foot == "left" else -1.0])
    out: dict = {"t_push_s": t_push}
    for name, direction in (("lateral", lateral), ("forward", np.array([1.0, 0.0]))):
        for stepping in (False, True):
            s = settings_of(preset, stepping)
            key = f"{name}_{'stepping' if stepping else 'fixed'}"
            lipm = bisect(Scenario(plan, t_push, s), s, direction, UPPER, TOLERANCE).survived
            body = body_limit(preset, plan, s, t_push, direction)
            out[key] = {"body_mps": round(body, 3), "lipm_mps": round(lipm, 3),
                        "ratio": round(body / lipm, 3) if lipm > 0 else None}
    return out


def measure(quick: bool = False, robots: Sequence[str] | None = None) -> dict:
    result: dict = {}
    for name in robots or (["g1"] if quick else available()):
        preset = load_preset(name)
        paths = plans_of(preset)
        if quick:
            paths = [p for p in paths if p.stem == "straight"] or paths[:1]
        entry: dict = {"plans": {}}
        for path in paths:
            clock = time.perf_counter()
            entry["plans"][path.stem] = nominal(preset, load_plan(path))
            print(f"humanoid: {name} {path.stem} in {time.perf_counter() - clock:.1f} s", file=sys.stderr)
        pushed = next((p for p in paths if p.name == PUSHED_PLAN), None)
        if not quick and pushed is not None:
            entry["pushes"] = pushes(preset, load_plan(pushed))
        result[name] = entry
    return result


def table(result: dict) -> str:
    lines = [f"{'robot':6} {'plan':14} {'fell':5} {'steps':6} {'land mm':>8} {'CoM rms mm':>10} "
             f"{'CoP margin min/med mm':>22} {'tilt deg':>8} {'RTF':>5}"]
    for robot, entry in result.items():
        for plan, s in entry["plans"].items():
            lines.append(f"{robot:6} {plan:14} {str(s['fell']):5} {s['steps_walked']:>2}/{s['steps_planned']:<3} "
                         f"{s['max_landing_error_m'] * 1e3:8.1f} {s['com_tracking_rms_m'] * 1e3:10.1f} "
                         f"{s['cop_margin_min_m'] * 1e3:10.1f} / {s['cop_margin_median_m'] * 1e3:<9.1f} "
                         f"{s['max_stance_tilt_deg']:8.2f} {s['real_time_factor']:5.2f}")
        for key, value in entry.get("pushes", {}).items():
            if isinstance(value, dict):
                lines.append(f"{robot:6} push {key:18} body {value['body_mps']:.3f} m/s, LIPM {value['lipm_mps']:.3f}"
                             f" m/s, ratio {value['ratio']}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench humanoid", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="G1, its straight plan, no pushes")
    parser.add_argument("--robot", action="append", default=None, help="a robot preset (repeatable; default all)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = measure(args.quick, args.robot)
    print(json.dumps(result, indent=2) if args.json else table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
