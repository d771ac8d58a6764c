"""``bench cmd_vel``: walking on a velocity command (issue 22), judged from the simulated robot's true state.

* ``tracking``: steps of the command from standing (0 → 0.3 m/s forward, 0 → 0.1 m/s sideways, 0 → 0.3 rad/s,
  0.3 m/s forward + 0.3 rad/s), each held ``HOLD`` s then zero. Per gait cycle (two steps, touchdown ``k`` to
  ``k + 2`` of the steps taken: the CoM's sway cancels over it) after the first two cycles of the command, the
  mean CoM velocity in the heading frame (at each tick: the footsteps' yaw interpolated in time, half a step
  late: where the CoM is) and the mean yaw rate,
  against the command: ``error`` is the larger of ``|v - v_cmd| / |v_cmd|`` (linear, when commanded) and
  ``|w - w_cmd| / |w_cmd|`` (turning, when commanded); ``max_error`` over the cycles. ``steps_to_start``:
  footsteps landed from the command until the first cycle within 10 %; ``start_delay_s``: command to first
  lift-off; ``steps_to_stop``: footsteps landed after the zero command; ``stop_time_s``: zero command to the CoM
  slower than 1 cm/s.
* ``random``: a random joystick profile (:func:`~lipm_mpc_ros.velocity_command.random_profile`, a new command
  every 0.5-3 s within the limits) of ``DURATION`` s, without and with pushes of half the fixed-footstep lateral
  push limit (:data:`PUSH`, m/s) in a random direction every 5 s; the fixed MPC and the stepping MPC. Falls,
  worst true ZMP outside the soles on the ground, footsteps beyond the reach limits, foot jumps.
* ``tick``: per-tick time (the footstep generator's update plus the controller's solve, wall clock, µs) of the
  forward 0.3 m/s walk against the fixed plan of the same footsteps (``walking_plan``), in the same run,
  interleaved: median, p99 and their ratios; the parts (``cmd_vel_solve_us``, ``cmd_vel_update_us``: the
  update, a few µs between touchdowns, about 1 ms at a touchdown when it places the footsteps ahead).

Offline walks use ``solver_time_budget`` = 1 s (the figures do not depend on the machine's load).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable

import numpy as np

from ..controller import WalkingController
from ..footstep_reach import check_reach
from ..footsteps import walking_plan
from ..settings import ControllerSettings, with_values
from ..simulation import Push, RobotOptions, WalkResult, simulate_walk
from ..stepping_mpc import step_reach
from ..velocity_command import (CommandProfile, VelocityWalk, random_profile, simulate_profile, standing_stance,
                                step_duration, step_width)
from ..exceptions import PlanError

#: Command steps measured: name → (vx m/s, vy m/s, wz rad/s).
STEPS: dict[str, tuple[float, float, float]] = {
    "forward": (0.3, 0.0, 0.0), "sideways": (0.0, 0.1, 0.0), "turn": (0.0, 0.0, 0.3),
    "forward_turn": (0.3, 0.0, 0.3)}
#: How long each command step is held, s (from t = 1 s).
HOLD: float = 9.0
#: Length of the random joystick profile, s.
DURATION: float = 120.0
#: Pushes of the random profile walks: half the fixed-footstep lateral limit (0.206 m/s, README), m/s.
PUSH: float = 0.103
#: Tracking tolerance (relative) of a cycle counted as tracking.
TOLERANCE: float = 0.10


def settings_for(stepping: bool = False, **values) -> ControllerSettings:
    """Default settings with a 1 s QP budget (load-independent), stepping on or off."""
    return with_values(ControllerSettings(), {"solver_time_budget": 1.0, "step_adjustment": stepping, **values})


def step_profile(command, start: float = 1.0, hold: float = HOLD) -> CommandProfile:
    return CommandProfile(np.array([0.0, start, start + hold]), np.array([[0.0, 0.0, 0.0], command, [0.0, 0.0, 0.0]]))


def cycles(result: WalkResult, command, start: float, end: float) -> list[dict]:
    """The gait cycles (two steps) of the steps taken that touch down in ``[start, end]`` (s): per cycle the mean
    CoM velocity in its heading frame (m/s), the yaw rate (rad/s) and the error against ``command`` (see the
    module doc)."""
    values = result.steps_taken.values
    times = values[:, 3]
    index = [k for k in range(2, len(times)) if start <= times[k] <= end]
    out = []
    cmd = np.asarray(command, dtype=float)
    half_step = step_duration(result.settings) / 2.0
    for a, b in zip(index[::2], index[2::2]):
        dt = times[b] - times[a]
        ticks = (result.time >= times[a] - 1e-9) & (result.time < times[b] - 1e-9)
        # The walking frame's yaw where the CoM is: at a touchdown the CoM is between the two last footsteps,
        # half a step behind the one landing (the footsteps' yaws interpolated half a step late).
        heading = np.interp(result.time[ticks] - half_step, times[2:], values[2:, 2])
        c, s = np.cos(heading), np.sin(heading)
        world = result.com_velocity[ticks]
        velocity = np.array([np.mean(c * world[:, 0] + s * world[:, 1]), np.mean(-s * world[:, 0] + c * world[:, 1])])
        yaw_rate = (values[b, 2] - values[a, 2]) / dt
        errors = []
        if np.hypot(*cmd[:2]) > 1e-9:
            errors.append(float(np.hypot(*(velocity - cmd[:2])) / np.hypot(*cmd[:2])))
        if abs(cmd[2]) > 1e-9:
            errors.append(abs(yaw_rate - cmd[2]) / abs(cmd[2]))
        out.append({"t": float(times[a]), "vx": float(velocity[0]), "vy": float(velocity[1]),
                    "wz": float(yaw_rate), "error": max(errors) if errors else 0.0,
                    "linear_error_mps": float(np.hypot(*(velocity - cmd[:2])))})
    return out


def reach_faults(result: WalkResult, settings: ControllerSettings) -> int:
    """Footsteps taken beyond the reach limits (0 or 1: the first fault; :func:`check_reach`)."""
    try:
        check_reach(result.steps_taken, step_reach(settings), tolerance=1e-6)
    except PlanError:
        return 1
    return 0


def command_step(name: str, command, settings: ControllerSettings, hold: float = HOLD) -> dict:
    """One command step from standing, held ``hold`` s, then zero (see the module doc)."""
    start = 1.0
    result, walk = simulate_profile(step_profile(command, start, hold), settings)
    taken = result.steps_taken.values
    stop = start + hold
    all_cycles = cycles(result, command, start, stop)
    measured = all_cycles[2:]
    first_ok = next((c for c in all_cycles if c["error"] <= TOLERANCE), None)
    lift_off = walk.starts[0] if walk.starts else math.nan
    speed = np.hypot(*result.com_velocity.T)
    after = np.flatnonzero((result.time >= stop) & (speed < 0.01))
    rest = next((int(k) for k in after if np.all(speed[k:] < 0.01)), None)
    return {
        "name": name, "command": list(command),
        "cycles_measured": len(measured),
        "mean_error": float(np.mean([c["error"] for c in measured])) if measured else None,
        "max_error": float(max(c["error"] for c in measured)) if measured else None,
        "mean_velocity": {k: float(np.mean([c[k] for c in measured])) for k in ("vx", "vy", "wz")} if measured else None,
        "steps_to_start": int(np.sum((taken[:, 3] > start) & (taken[:, 3] <= first_ok["t"]))) if first_ok else None,
        "start_delay_s": float(lift_off - start),
        "steps_to_stop": int(np.sum(taken[:, 3] > stop)),
        "stop_time_s": float(result.time[rest] - stop) if rest is not None else None,
        "fell": result.fell, "max_zmp_violation_m": result.max_zmp_violation, "completed": result.completed,
        "reach_faults": reach_faults(result, settings), "foot_jumps": result.foot_jumps,
    }


def random_pushes(duration: float, seed: int, magnitude: float = PUSH, every: float = 5.0) -> tuple[Push, ...]:
    rng = np.random.default_rng(seed + 1000)
    angles = rng.uniform(0.0, 2.0 * math.pi, int(duration // every))
    return tuple(Push(float(every * (k + 1)), magnitude * math.cos(a), magnitude * math.sin(a))
                 for k, a in enumerate(angles) if every * (k + 1) < duration - 4.0)


def random_walk(settings: ControllerSettings, seed: int, duration: float = DURATION, pushes: bool = False) -> dict:
    """The random joystick profile walk (see the module doc)."""
    profile = random_profile(duration, settings, seed=seed)
    robot = RobotOptions(pushes=random_pushes(duration, seed) if pushes else ())
    started = time.process_time()
    result, walk = simulate_profile(profile, settings, robot, duration=duration)
    return {"seed": seed, "pushes": len(robot.pushes), "stepping": settings.step_adjustment,
            "fell": result.fell, "fell_at": result.fell_at, "max_zmp_violation_m": result.max_zmp_violation,
            "completed": result.completed, "footsteps": len(result.steps_taken),
            "reach_faults": reach_faults(result, settings), "foot_jumps": result.foot_jumps,
            "commands": len(profile.times), "cpu_s": round(time.process_time() - started, 2),
            **{f"cmd_vel_{k}": v for k, v in result.extra["cmd_vel"].items()}}


def tick_comparison(settings: ControllerSettings, rounds: int = 3, duration: float = 12.0) -> dict:
    """Per-tick time of the forward cmd_vel walk vs the fixed plan of the same footsteps (see the module doc)."""
    fixed_times, velocity_times, solve_times, update_times = [], [], [], []
    period = step_duration(settings)
    step = 0.3 * period
    plan = walking_plan(steps=12, step_length=step, step_width=step_width(settings),
                        single_support_duration=period - settings.double_support_duration,
                        double_support_duration=settings.double_support_duration)
    for _ in range(rounds):
        fixed = simulate_walk(plan, settings, duration=duration)
        fixed_times.append(fixed.solve_time)
        walk = VelocityWalk(settings)
        updates: list[float] = []
        profile = step_profile((0.3, 0.0, 0.0), 0.0, duration)

        def footsteps(t: float, controller: WalkingController) -> bool:
            walk.command(t, *profile.at(t))  # a message's cost, in the node's subscription callback
            begin = time.perf_counter()
            changed = walk.update(t, controller)
            updates.append(time.perf_counter() - begin)
            return changed

        result = simulate_walk(standing_stance(width=step_width(settings)), settings, duration=duration,
                               footsteps=footsteps)
        velocity_times.append(result.solve_time + np.array(updates[:len(result.solve_time)]))
        solve_times.append(result.solve_time)
        update_times.append(np.array(updates))

    def figures(samples) -> dict:
        values = np.concatenate(samples) * 1e6
        return {"median": float(np.median(values)), "p99": float(np.percentile(values, 99))}

    out = {"fixed_plan_us": figures(fixed_times), "cmd_vel_us": figures(velocity_times),
           "cmd_vel_solve_us": figures(solve_times), "cmd_vel_update_us": figures(update_times)}
    out["ratio_median"] = out["cmd_vel_us"]["median"] / out["fixed_plan_us"]["median"]
    out["ratio_p99"] = out["cmd_vel_us"]["p99"] / out["fixed_plan_us"]["p99"]
    return out


def measure(quick: bool = False, progress: Callable[[str], None] = lambda line: None) -> dict:
    result: dict = {"loadavg_start": list(os.getloadavg())}
    hold = 6.0 if quick else HOLD
    for stepping in (False, True):
        key = "stepping" if stepping else "fixed"
        settings = settings_for(stepping)
        result[f"tracking_{key}"] = []
        for name, command in STEPS.items():
            progress(f"tracking {key} {name}")
            result[f"tracking_{key}"].append(command_step(name, command, settings, hold))
    duration = 30.0 if quick else DURATION
    result["random"] = []
    for stepping in (False, True):
        for pushes in (False, True):
            progress(f"random {duration:g} s stepping={stepping} pushes={pushes}")
            result["random"].append(random_walk(settings_for(stepping), seed=1, duration=duration, pushes=pushes))
    progress("tick")
    result["tick"] = tick_comparison(settings_for(False), rounds=1 if quick else 3)
    result["tick_stepping"] = tick_comparison(settings_for(True), rounds=1 if quick else 3)
    result["loadavg_end"] = list(os.getloadavg())
    result["quick"] = bool(quick)
    return result


def table(result: dict) -> str:
    lines = ["cmd_vel tracking (error: mean CoM velocity per gait cycle after the first two vs the command)",
             f"{'MPC':9} {'step':13} {'mean err':>8} {'max err':>8} {'to start':>8} {'delay s':>7} {'to stop':>7}"
             f" {'stop s':>6} {'fell':>5} {'ZMP out mm':>10}"]
    for key in ("fixed", "stepping"):
        for row in result.get(f"tracking_{key}", []):
            fmt = (lambda v, p=3: "n/a" if v is None else f"{v:.{p}f}")
            lines.append(f"{key:9} {row['name']:13} {fmt(row['mean_error']):>8} {fmt(row['max_error']):>8}"
                         f" {str(row['steps_to_start']):>8} {row['start_delay_s']:7.2f} {row['steps_to_stop']:7d}"
                         f" {fmt(row['stop_time_s'], 2):>6} {str(row['fell']):>5} {row['max_zmp_violation_m'] * 1e3:10.3f}")
    lines.append("random joystick profile")
    for row in result.get("random", []):
        lines.append(f"  stepping={row['stepping']!s:5} pushes={row['pushes']:3d}: fell={row['fell']} ZMP out"
                     f" {row['max_zmp_violation_m'] * 1e3:.3f} mm, footsteps {row['footsteps']}, reach faults"
                     f" {row['reach_faults']}, foot jumps {row['foot_jumps']}, completed {row['completed']}")
    for key in ("tick", "tick_stepping"):
        tick = result.get(key)
        if tick:
            lines.append(f"{key}: cmd_vel median {tick['cmd_vel_us']['median']:.0f} us p99 {tick['cmd_vel_us']['p99']:.0f}"
                         f" us; fixed plan median {tick['fixed_plan_us']['median']:.0f} us p99"
                         f" {tick['fixed_plan_us']['p99']:.0f} us; ratios {tick['ratio_median']:.2f},"
                         f" {tick['ratio_p99']:.2f}; update median {tick['cmd_vel_update_us']['median']:.0f} us"
                         f" p99 {tick['cmd_vel_update_us']['p99']:.0f} us")
    return "\n".join(lines)
