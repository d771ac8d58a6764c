"""``bench push``: the largest push each controller survives, against the capturability limit.

Scenario (issues 4 and 13): the straight 10-step example plan (``config/plans/straight.yaml``
== :func:`~lipm_mpc_ros.footsteps.walking_plan`), a CoM velocity change applied
at mid single support of step 5 (t = 5.45 s: the right foot touched down at
5.0 s, double support until 5.1 s, the left foot lands at 5.8 s). Two
directions:

* ``lateral``: -y, outwards (away from the swing foot and from every later
  footstep). The LP says it is the harder of the two lateral signs (0.206 vs
  0.209 m/s) with the footsteps fixed; ``--both-signs`` (or the full run's
  ``lateral_inward`` block) measures +y too, where stepping gains most;
* ``forward``: +x, along the walk.

For each direction:

* ``limit_mps``: the theoretical limit (:mod:`lipm_mpc_ros.capturability`):
  the largest push from which some ZMP path inside the true support polygons
  keeps the pendulum bounded, with these footsteps and this timing;
* ``proxqp``, ``riccati``, ``preview``: the largest push the closed loop
  (:func:`~lipm_mpc_ros.simulation.simulate_walk`) survives, found by
  bisection. Survived = the walk completes (CoM within 2 cm of the final
  stance centre and slower than 1 cm/s, 3 s after the last touchdown) and the
  true ZMP never leaves the true support polygons by more than 1 mm (those of
  the steps taken: with the footsteps fixed, the plan's);
* ``ratios``: each of those over ``limit_mps``;
* ``limit_with_margin_mps``: the same LP on the polygons shrunk by the
  controller's ``zmp_margin`` (what the MPC is asked to use; the 1 cm default
  leaves 83 % of the lateral limit);
* ``failed_mps``: the smallest push run that was not survived;
* reactive stepping (issues 13 and 20): ``limit_steps_mps``, the exact N-step
  limit (:func:`~lipm_mpc_ros.capturability.n_step_push_limit`: the largest
  push from which some ZMP path inside the true support polygons, the hull of
  both soles in double support, *and some placement of the footsteps*
  touching down later than ``step_adjustment_lock`` from the push, inside the
  reach of the settings' ``step_*`` values, keep the pendulum bounded;
  branch and bound on the double supports' weight splits with LP
  relaxations, HiGHS; attained by a placement) and ``limit_steps_upper_mps``
  (the bound of the branch and bound: nothing catches more; within
  :data:`~lipm_mpc_ros.capturability.EXACT_GAP` of it);
  ``limit_steps_pair_mps`` and ``limit_steps_ramp_mps``: the older lower
  bounds (:func:`~lipm_mpc_ros.capturability.stepping_push_limit`, double
  support as a weighted pair of points: the larger of its two schedules, and
  the MPC's ``ramp`` schedule); ``proxqp_stepping``, the MPC with
  ``step_adjustment`` on, bisected the same way (between 0 and 1.25 ×
  ``limit_steps_mps``) and judged against the polygons of the **steps
  taken** (where the feet touched down) and their final stance;
  ``stepping_ratios``: it over ``limit_steps_mps`` (``to_limit_steps``), over
  the weighted-pair bound (``to_limit_steps_pair``) and over the fixed MPC's
  ``proxqp`` (``to_fixed_proxqp``), and ``limit_steps_mps / limit_mps``;
  ``max_step_adjustment_m``: how far a footstep taken was from the plan in
  the run of ``proxqp_stepping``.

``stepping_directions`` (the full run, or ``--directions K``): the MPC with
stepping, and without (``proxqp``, against the fixed-footstep limit), in K directions (default 8: every 45°, measured from the heading of
the stance foot at the push, so 270° is outwards on both plans) on the
straight plan and on the turning one (``config/plans/turning.yaml`` ==
``walking_plan(steps=8, turn_per_step=0.15)``), pushed at the same instant
(mid single support of step 5, 5.45 s): per direction the fixed-footstep
limit and the fixed MPC's survived push (``proxqp``, ``proxqp_ratio``), the
exact N-step limit (with its upper end), the stepping MPC's survived push,
its ``ratio`` to the exact limit and the smallest push it lost;
``below_target`` (``proxqp_below_target``) lists the directions under
:data:`TARGET_RATIO`.

``horizons`` repeats the MPC (``proxqp``) with N = 16 and N = 32 samples of
T = 0.1 s (N = 16 is the default: the same runs as ``push``).

Settings are the defaults (``ControllerSettings()``, i.e. config/lipm_mpc.yaml)
except ``solver_time_budget``, lifted to 1 s so that the figures do not depend
on the machine's load; the full run re-checks the MPC's survivable pushes with
the default 5 ms budget (``default_budget_survives``,
``stepping_default_budget_survives``).

A run that has left the polygon by more than 1 mm is stopped there (it has
failed already): the controller is handed the true ZMP (no noise, no delay), so
it is checked at every tick. Bisection assumes survival is monotonic in the
push magnitude; its bracket ends at 1.25 × the limit, and it stops when the
bracket is narrower than 2 mm/s (``--quick``: 10 mm/s). The reported value is
the largest push that was run and survived (a lower bound, within the
tolerance).

Replay any figure with ``simulate --plan config/plans/straight.yaml --push
5.45:0:-V`` (lateral), ``--push 5.45:0:V`` (inwards) or ``--push 5.45:V:0``
(forward), ``--params`` for another horizon and ``--set
step_adjustment=true --steps-taken FILE`` for stepping.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..capturability import n_step_push_limit, push_limit, stepping_push_limit
from ..cli.arguments import non_negative_int
from ..controller import WalkingController
from ..footsteps import FootstepPlan, walking_plan
from ..settings import METHODS, ControllerSettings
from ..simulation import Push, RobotOptions, WalkResult, simulate_walk
from ..solution import Solution
from ..stepping_mpc import adjustments, step_reach
from ..steps_taken import StepsTaken
from ..timeline import FootGeometry, Timeline

PROG = "bench push"
#: Footstep (after the initial stance) in whose single support the push is applied.
PUSH_STEP: int = 5
#: Directions of the push (unit vectors, world frame).
DIRECTIONS: dict[str, tuple[float, float]] = {"lateral": (0.0, -1.0), "forward": (1.0, 0.0)}
#: The other lateral sign (measured by the full run).
LATERAL_INWARD: tuple[float, float] = (0.0, 1.0)
#: Largest distance the true ZMP may be outside the true support polygon in a survived walk, in m.
VIOLATION_TOLERANCE: float = 1e-3
#: Bisection stops when the bracket is narrower than this, in m/s (full, quick).
TOLERANCE: float = 0.002
QUICK_TOLERANCE: float = 0.01
#: The bracket's upper end, as a multiple of the theoretical limit.
UPPER_FACTOR: float = 1.25
#: Wall-time budget of a QP solve in these runs, in s (default 5 ms: see the module doc).
TIME_BUDGET: float = 1.0
#: Horizons compared for the MPC (samples of the default T = 0.1 s).
HORIZONS: tuple[int, ...] = (16, 32)
#: Name of the MPC with reactive stepping (``method = proxqp``, ``step_adjustment = true``) in the blocks.
STEPPING: str = "proxqp_stepping"
#: Directions of ``stepping_directions`` in the full run (every 360°/K from the stance foot's heading).
SWEEP_DIRECTIONS: int = 8
#: Plans of ``stepping_directions``: the straight and the turning example plans (``config/plans``).
SWEEP_PLANS: dict[str, dict] = {"straight": {}, "turning": {"steps": 8, "turn_per_step": 0.15}}
#: Survived push over the exact N-step limit that issue 20 asks of the MPC with stepping, in every direction.
TARGET_RATIO: float = 0.9


class _Fell(Exception):
    """Raised inside a run once the true ZMP has left the polygon by more than the tolerance."""


class _WatchedController(WalkingController):
    """A controller that stops the run when the ZMP it is handed leaves the true polygon.

    In these runs the robot passes its true ZMP (no noise, no delay), the
    same point :func:`simulate_walk` checks against the same polygons: those
    of the steps taken (:class:`~lipm_mpc_ros.steps_taken.StepsTaken`, fed
    with the adapted plan as the simulated robot feeds its own; with
    ``step_adjustment`` off, the plan's).
    """

    def __init__(self, settings: ControllerSettings, plan: FootstepPlan) -> None:
        super().__init__(settings)
        geometry = FootGeometry(settings.foot_length, settings.foot_width, settings.double_support_duration)
        self._taken = StepsTaken(plan, geometry, self.model.omega)
        self.worst = 0.0

    def step(self, t: float, com: np.ndarray, velocity: np.ndarray, zmp: np.ndarray | None = None,
             **stamps) -> Solution:
        if zmp is not None:
            # The robot put its feet down, up to now, where the plan adapted by the previous tick said.
            true_timeline = self._taken.touch_down(t + 1e-9, self.adapted_plan)
            self.worst = max(self.worst, true_timeline.support_polygon(t).signed_distance(zmp))
            if self.worst > VIOLATION_TOLERANCE:
                raise _Fell
        return super().step(t, com, velocity, zmp, **stamps)  # (the measurements' stamp, as simulate_walk gives it)


@dataclass(frozen=True)
class Scenario:
    """The walk, the push instant and the settings of one bisection."""

    plan: FootstepPlan
    t_push: float
    settings: ControllerSettings

    @property
    def timeline(self) -> Timeline:
        controller = WalkingController(self.settings)
        return controller.check_plan(self.plan)


def push_time(plan: FootstepPlan, double_support: float, step: int = PUSH_STEP) -> float:
    """Middle of the single support that follows the touchdown of footstep ``step`` (1-based after the stance), in s."""
    landed, next_touchdown = plan.steps[step + 1].t, plan.steps[step + 2].t
    return 0.5 * (landed + double_support + next_touchdown)


def default_scenario(settings: ControllerSettings | None = None) -> Scenario:
    """The issue's scenario: straight 10-step walk, mid single support of step 5, default settings."""
    settings = settings or dataclasses.replace(ControllerSettings(), solver_time_budget=TIME_BUDGET)
    plan = walking_plan()
    return Scenario(plan, push_time(plan, settings.double_support_duration), settings)


def run(scenario: Scenario, settings: ControllerSettings, velocity: np.ndarray) -> WalkResult | None:
    """The closed loop with ``settings`` pushed by ``velocity`` (2,) m/s at ``scenario.t_push``; None once fallen."""
    push = Push(scenario.t_push, float(velocity[0]), float(velocity[1]))
    controller = _WatchedController(settings, scenario.plan)
    try:
        return simulate_walk(scenario.plan, settings, RobotOptions(pushes=(push,)), controller=controller)
    except _Fell:
        return None


def survived(result: WalkResult | None) -> bool:
    """The walk completed (CoM at rest over the final stance taken) with the true ZMP within 1 mm of the polygons
    of the steps taken."""
    return result is not None and result.completed and result.max_zmp_violation <= VIOLATION_TOLERANCE


def survives(scenario: Scenario, settings: ControllerSettings, velocity: np.ndarray) -> bool:
    """Whether the closed loop with ``settings`` survives a push of ``velocity`` (2,) m/s at ``scenario.t_push``."""
    return survived(run(scenario, settings, velocity))


def stepping_settings(settings: ControllerSettings) -> ControllerSettings:
    """``settings`` for :data:`STEPPING`: the MPC (``proxqp``) with ``step_adjustment`` on."""
    return dataclasses.replace(settings, method="proxqp", step_adjustment=True)


@dataclass(frozen=True)
class Bisection:
    """Outcome of one bisection, in m/s.

    Attributes:
        survived: Largest push run that was survived (0 if only the nominal walk).
        failed: Smallest push run that was not survived (None if none failed).
        runs: Closed-loop runs spent.
        max_step_adjustment: Largest distance (m) of a step taken from its planned position in the run of
            ``survived`` (0 without ``step_adjustment``).
    """

    survived: float
    failed: float | None
    runs: int
    max_step_adjustment: float = 0.0


def bisect(scenario: Scenario, settings: ControllerSettings, direction: np.ndarray, upper: float,
           tolerance: float) -> Bisection:
    """Largest survivable push along ``direction`` in ``[0, upper]`` m/s, to ``tolerance`` m/s."""
    direction = np.asarray(direction, dtype=float)

    def attempt(speed: float) -> float | None:
        """Run a push of ``speed``: the largest step adjustment (m) if survived, else None."""
        result = run(scenario, settings, speed * direction)
        if not survived(result):
            return None
        return float(adjustments(result.steps_taken, scenario.plan).max(initial=0.0))

    runs = 1
    nominal = attempt(0.0)
    if nominal is None:
        return Bisection(0.0, 0.0, runs)
    runs += 1
    top = attempt(upper)
    if top is not None:
        return Bisection(upper, None, runs, top)
    low, high, moved = 0.0, upper, nominal
    while high - low > tolerance:
        middle = 0.5 * (low + high)
        runs += 1
        found = attempt(middle)
        if found is not None:
            low, moved = middle, found
        else:
            high = middle
    return Bisection(low, high, runs, moved)


def _rounded(value: float | None, digits: int = 4) -> float | None:
    return None if value is None else round(float(value), digits)


def _feet(scenario: Scenario) -> tuple[FootGeometry, float]:
    settings = scenario.settings
    geometry = FootGeometry(settings.foot_length, settings.foot_width, settings.double_support_duration)
    return geometry, float(np.sqrt(settings.gravity / settings.com_height))


def stepping_limit(scenario: Scenario, direction: np.ndarray, schedule: str = "best") -> float:
    """The weighted-pair lower bound of stepping (:func:`~lipm_mpc_ros.capturability.stepping_push_limit`) along
    ``direction``, m/s.

    The reach (:class:`~lipm_mpc_ros.footstep_reach.StepReach`) is the settings' ``step_*`` values, the lock
    ``step_adjustment_lock``; ``schedule`` is the double-support weight schedule (``best``: the larger of both;
    ``ramp``: the MPC's).
    """
    geometry, omega = _feet(scenario)
    settings = scenario.settings
    return stepping_push_limit(scenario.plan, geometry, omega, scenario.t_push, direction, step_reach(settings),
                               lock=settings.step_adjustment_lock, schedule=schedule).limit


def exact_stepping_limit(scenario: Scenario, direction: np.ndarray):
    """The exact N-step limit (:func:`~lipm_mpc_ros.capturability.n_step_push_limit`) along ``direction``, with the
    settings' reach and lock: a :class:`~lipm_mpc_ros.capturability.NStepPushLimit`."""
    geometry, omega = _feet(scenario)
    settings = scenario.settings
    return n_step_push_limit(scenario.plan, geometry, omega, scenario.t_push, direction, step_reach(settings),
                             lock=settings.step_adjustment_lock)


def direction_block(scenario: Scenario, direction: Sequence[float], tolerance: float,
                    methods: Sequence[str] = METHODS, stepping: bool = True) -> tuple[dict, dict[str, Bisection]]:
    """The JSON block of one direction (limits, survivable push per method, ratios) and the bisections.

    With ``stepping``, also the limit of stepping and the MPC with ``step_adjustment`` on (:data:`STEPPING`),
    bisected the same way between 0 and :data:`UPPER_FACTOR` × that limit.
    """
    direction = np.asarray(direction, dtype=float)
    limit = push_limit(scenario.timeline, scenario.t_push, direction).limit
    shrunk = push_limit(scenario.timeline, scenario.t_push, direction, tolerance=-scenario.settings.zmp_margin).limit
    results = {}
    for method in methods:
        settings = dataclasses.replace(scenario.settings, method=method)
        results[method] = bisect(scenario, settings, direction, UPPER_FACTOR * limit, tolerance)
    block: dict = {"limit_mps": _rounded(limit)}
    block.update({m: _rounded(b.survived) for m, b in results.items()})
    block["ratios"] = {m: _rounded(b.survived / limit, 3) for m, b in results.items()}
    block["failed_mps"] = {m: _rounded(b.failed) for m, b in results.items()}
    block["limit_with_margin_mps"] = _rounded(shrunk)
    if stepping:
        exact = exact_stepping_limit(scenario, direction)
        limit_steps, pair = exact.limit, stepping_limit(scenario, direction)
        found = bisect(scenario, stepping_settings(scenario.settings), direction, UPPER_FACTOR * limit_steps,
                       tolerance)
        results[STEPPING] = found
        block["limit_steps_mps"] = _rounded(limit_steps)
        block["limit_steps_upper_mps"] = _rounded(exact.upper)
        block["limit_steps_pair_mps"] = _rounded(pair)
        block["limit_steps_ramp_mps"] = _rounded(stepping_limit(scenario, direction, schedule="ramp"))
        block[STEPPING] = _rounded(found.survived)
        block["failed_mps"][STEPPING] = _rounded(found.failed)
        fixed = results["proxqp"].survived if "proxqp" in results else None
        block["stepping_ratios"] = {
            "to_limit_steps": _rounded(found.survived / limit_steps, 3),
            "to_limit_steps_pair": _rounded(found.survived / pair, 3),
            "to_fixed_proxqp": _rounded(found.survived / fixed, 3) if fixed else None,
            "limit_steps_to_limit": _rounded(limit_steps / limit, 3),
        }
        block["max_step_adjustment_m"] = _rounded(found.max_step_adjustment)
    block["direction"] = direction.tolist()
    block["t_push_s"] = round(scenario.t_push, 6)
    block["tolerance_mps"] = tolerance
    return block, results


def heading_direction(plan: FootstepPlan, t: float, angle: float) -> np.ndarray:
    """Unit (2,) world direction ``angle`` degrees counter-clockwise from the yaw of the footstep last landed at
    ``t`` (the stance foot in single support): 0 forward, 90 left, 270 right."""
    landed = [s for s in plan.steps if s.t <= t]
    heading = landed[-1].yaw if landed else plan.steps[0].yaw
    theta = heading + np.radians(angle)
    return np.array([np.cos(theta), np.sin(theta)])


def sweep(settings: ControllerSettings, directions: int = SWEEP_DIRECTIONS, tolerance: float = TOLERANCE,
          plans: dict[str, dict] | None = None, progress=None) -> dict:
    """``stepping_directions`` (see the module doc): the MPC with stepping against the exact N-step limit, and the
    fixed-footstep MPC against the fixed-footstep limit, in ``directions`` directions on each plan of ``plans``
    (:func:`~lipm_mpc_ros.footsteps.walking_plan` keywords, default :data:`SWEEP_PLANS`)."""
    say = progress or (lambda _: None)
    result: dict = {"target_ratio": TARGET_RATIO, "tolerance_mps": tolerance, "plans": {}}
    for name, keywords in (SWEEP_PLANS if plans is None else plans).items():
        plan = walking_plan(**keywords)
        scenario = Scenario(plan, push_time(plan, settings.double_support_duration), settings)
        timeline = scenario.timeline
        rows: dict = {}
        for k in range(directions):
            start = time.perf_counter()
            angle = 360.0 * k / directions
            direction = heading_direction(plan, scenario.t_push, angle)
            exact = exact_stepping_limit(scenario, direction)
            limit = push_limit(timeline, scenario.t_push, direction).limit
            fixed = bisect(scenario, dataclasses.replace(settings, method="proxqp"), direction, UPPER_FACTOR * limit,
                           tolerance)
            found = bisect(scenario, stepping_settings(settings), direction, UPPER_FACTOR * exact.limit, tolerance)
            rows[f"{angle:g}"] = {
                "direction": [round(float(v), 6) for v in direction],
                "limit_mps": _rounded(limit),
                "proxqp": _rounded(fixed.survived),
                "proxqp_ratio": _rounded(fixed.survived / limit, 3),
                "limit_steps_mps": _rounded(exact.limit),
                "limit_steps_upper_mps": _rounded(exact.upper),
                STEPPING: _rounded(found.survived),
                "ratio": _rounded(found.survived / exact.limit, 3),
                "failed_mps": _rounded(found.failed),
                "max_step_adjustment_m": _rounded(found.max_step_adjustment),
            }
            say(f"{name} {angle:g} deg: {rows[f'{angle:g}']} ({time.perf_counter() - start:.0f} s)")
        entry: dict = {"t_push_s": round(scenario.t_push, 6), "directions": rows}
        for key, prefix in (("ratio", ""), ("proxqp_ratio", "proxqp_")):
            ratios = {angle: row[key] for angle, row in rows.items()}
            entry[f"min_{prefix}ratio"] = min(ratios.values()) if ratios else None
            entry[f"{prefix}below_target"] = [angle for angle, ratio in ratios.items() if ratio < TARGET_RATIO]
        result["plans"][name] = entry
    return result


def measure(quick: bool = False, both_signs: bool | None = None, scenario: Scenario | None = None,
            progress=None, directions: int | None = None) -> dict:
    """The whole ``bench push`` result as a JSON-ready mapping (see the module doc).

    Args:
        quick: Coarser bisection (10 mm/s) and no extra checks.
        both_signs: Also measure the inward lateral push (default: not ``quick``).
        scenario: Another plan, push instant or settings (default :func:`default_scenario`).
        progress: Called with a line of text after each block (e.g. ``print`` to stderr).
        directions: Directions of ``stepping_directions`` (default :data:`SWEEP_DIRECTIONS`, ``quick``: 0, none).
    """
    scenario = scenario or default_scenario()
    tolerance = QUICK_TOLERANCE if quick else TOLERANCE
    both_signs = (not quick) if both_signs is None else both_signs
    directions = (0 if quick else SWEEP_DIRECTIONS) if directions is None else directions
    say = progress or (lambda _: None)
    push: dict = {}
    bisections: dict[str, dict[str, Bisection]] = {}
    for name, direction in DIRECTIONS.items():
        start = time.perf_counter()
        push[name], bisections[name] = direction_block(scenario, direction, tolerance)
        say(f"{name}: {push[name]} ({time.perf_counter() - start:.0f} s)")
    if both_signs:
        start = time.perf_counter()
        push["lateral_inward"], _ = direction_block(scenario, LATERAL_INWARD, tolerance)
        say(f"lateral_inward: {push['lateral_inward']} ({time.perf_counter() - start:.0f} s)")
    horizons: dict = {}
    for n in HORIZONS:
        start = time.perf_counter()
        settings = dataclasses.replace(scenario.settings, method="proxqp", horizon_steps=n)
        entry: dict = {}
        for name, direction in DIRECTIONS.items():
            limit = push[name]["limit_mps"]
            if settings == dataclasses.replace(scenario.settings, method="proxqp"):
                found = bisections[name]["proxqp"]
            else:
                found = bisect(scenario, settings, np.asarray(direction), UPPER_FACTOR * limit, tolerance)
            entry[f"{name}_ratio"] = _rounded(found.survived / limit, 3)
            entry[f"{name}_mps"] = _rounded(found.survived)
        entry["horizon_s"] = round(n * settings.sampling_period, 6)
        horizons[str(n)] = entry
        say(f"N = {n}: {entry} ({time.perf_counter() - start:.0f} s)")
    if not quick:
        budget = dataclasses.replace(scenario.settings, method="proxqp",
                                     solver_time_budget=ControllerSettings().solver_time_budget)
        stepping = stepping_settings(budget)
        for block in push.values():
            direction = np.asarray(block["direction"])
            block["default_budget_survives"] = survives(scenario, budget, block["proxqp"] * direction)
            block["stepping_default_budget_survives"] = survives(scenario, stepping, block[STEPPING] * direction)
    result = {"push": push, "horizons": horizons}
    if directions > 0:
        result["stepping_directions"] = sweep(scenario.settings, directions, tolerance, progress=say)
    return result


def table(result: dict) -> str:
    """The result as a text table (m/s; ratio to the limit of its kind in parentheses, stepping / fixed MPC last)."""
    lines = [" " * 17 + "footsteps fixed" + " " * 43 + "with reactive stepping (exact N-step limit)",
             "direction        limit   proxqp          riccati         preview         limit   proxqp_stepping  x proxqp"]
    for name, block in result["push"].items():
        cells = [f"{block[m]:.3f} ({block['ratios'][m]:.2f})" for m in METHODS]
        line = f"{name:<15} {block['limit_mps']:.3f}   " + "   ".join(f"{c:<13}" for c in cells)
        if STEPPING in block:
            ratios = block["stepping_ratios"]
            gain = ratios["to_fixed_proxqp"]
            line += (f"   {block['limit_steps_mps']:.3f}   {block[STEPPING]:.3f} ({ratios['to_limit_steps']:.2f})"
                     f"     {'-' if gain is None else f'{gain:.2f}'}")
        lines.append(line)
    lines.append("")
    lines.append("proxqp horizon   lateral          forward")
    for n, entry in result["horizons"].items():
        lines.append(f"N = {n:<3} ({entry['horizon_s']:.1f} s)  {entry['lateral_mps']:.3f} ({entry['lateral_ratio']:.2f})"
                     f"    {entry['forward_mps']:.3f} ({entry['forward_ratio']:.2f})")
    sweep_result = result.get("stepping_directions")
    if sweep_result:
        plans = sweep_result["plans"]
        lines += ["", f"proxqp_stepping by direction (deg from the stance heading): survived / exact N-step limit"
                      f" (ratio; target {sweep_result['target_ratio']:.2f}) [proxqp / fixed-footstep limit]",
                  "angle  " + "".join(f"{name:<35}" for name in plans)]
        angles = next(iter(plans.values()))["directions"] if plans else {}
        for angle in angles:
            cells = []
            for entry in plans.values():
                row = entry["directions"][angle]
                cells.append(f"{row[STEPPING]:.3f} / {row['limit_steps_mps']:.3f} ({row['ratio']:.2f})"
                             f" [{row['proxqp_ratio']:.2f}]")
            lines.append(f"{angle:>5}  " + "".join(f"{c:<35}" for c in cells))
        lines.append("min    " + "".join(f"{entry['min_ratio']:.2f} [{entry['min_proxqp_ratio']:.2f}]".ljust(35)
                                         for entry in plans.values()))
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Largest survivable push per controller vs the capturability limit "
        "(straight 10-step walk, push at mid single support of step 5).")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true",
                        help=f"bisect to {QUICK_TOLERANCE} m/s instead of {TOLERANCE} m/s, skip the extra checks")
    parser.add_argument("--both-signs", action="store_true", default=None,
                        help="also measure the inward (+y) lateral push (default in the full run)")
    parser.add_argument("--directions", type=non_negative_int, default=None, metavar="K",
                        help=f"stepping_directions: K directions on the straight and turning plans (default "
                        f"{SWEEP_DIRECTIONS}, --quick 0)")
    return parser


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``bench push [--json] [--quick] [--both-signs]``; returns the exit status."""
    options = build_parser().parse_args(args)
    start = time.perf_counter()
    result = measure(quick=options.quick, both_signs=options.both_signs, directions=options.directions,
                     progress=lambda line: print(f"{PROG}: {line}", file=sys.stderr))
    if options.json:
        print(json.dumps(result))
    else:
        print(table(result))
        print(f"({time.perf_counter() - start:.0f} s; ratios to the theoretical limit in parentheses)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
