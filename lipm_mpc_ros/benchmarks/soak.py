"""``bench soak``: the nodes in closed loop for a long time; memory growth and solve-time drift.

What runs (topic level, the deployment's own code paths): the fake robot and
the mpc node as separate processes (``python -m lipm_mpc_ros.ros.fake_robot_node``
/ ``mpc_node``, default parameters: 100 Hz control, 1 kHz robot integration),
and a small rclpy node in this process that publishes the footstep plans and
records ``/diagnostics`` and ``jerk_command``. The robot walks in circles
(0.2 m steps turning 2π/40 rad each, 0.8 s a step) in segments of
:data:`SEGMENT_STEPS` footsteps; after each it stands for about 1.5 s and the
next segment starts from where it stands (a new plan: the plan handling is
soaked too).

Reported, for a window of one minute (or a third of a shorter run) at the
start and at the end:

* RSS of each node process (``/proc/<pid>/status`` VmRSS, sampled every
  second): median per window, growth last - first, and a least-squares slope
  over the whole run (MB/h);
* the mpc node's solve time (its diagnostics' ``solve_time_us``, 10 samples a
  second): median and p99 per window;
* the ``jerk_command`` rate and its largest gap per window;
* the worst true ZMP violation the fake robot reported, and the ERROR counts.

ROS: the nodes and this process use ``ROS_DOMAIN_ID`` from the environment
(``--domain-id`` overrides it; without either a domain in 150-199 is picked
from the process id) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the
environment says otherwise.

Usage: ``bench soak [--duration S] [--json]`` (default 600 s; not run in CI).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..footsteps import FootstepPlan, walking_plan
from ..ros.processes import child_env, default_domain, start_node, stop
from ..ros.processes import spin_until as processes_spin_until

PROG = "bench soak"
#: Default duration of a soak, in s.
DURATION: float = 600.0
#: Footsteps per plan segment.
SEGMENT_STEPS: int = 100
#: Heading change per footstep (a circle every 40 steps), in rad.
TURN_PER_STEP: float = 2.0 * math.pi / 40.0
#: Longest window compared at the start and the end, in s.
WINDOW: float = 60.0
#: Period of the RSS samples, in s.
RSS_PERIOD: float = 1.0
#: The nodes' statuses (named by the node's full name: lipm_mpc_ros.ros.diagnostics.status_name).
MPC_STATUS = "/lipm_mpc: controller"
ROBOT_STATUS = "/fake_robot: balance"


def rss_megabytes(pid: int) -> float:
    """Resident set size of process ``pid`` in MB (NaN if it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


@dataclass
class Record:
    """What the soak saw, with monotonic times (s since the walk started)."""

    rss: dict[str, list[tuple[float, float]]] = field(default_factory=lambda: {"mpc_node": [], "fake_robot": []})
    solve_us: list[tuple[float, float]] = field(default_factory=list)
    jerk_times: list[float] = field(default_factory=list)
    robot_errors: int = 0
    mpc_errors: int = 0
    mpc_warnings: int = 0
    max_violation: float = 0.0
    plans: int = 0


def _window_stats(pairs: Sequence[tuple[float, float]], start: float, end: float) -> np.ndarray:
    return np.array([v for t, v in pairs if start <= t < end and math.isfinite(v)])


def summarize(record: Record, duration: float) -> dict:
    """The soak's figures (see the module doc) from what was recorded."""
    window = min(WINDOW, duration / 3.0)
    first, last = (0.0, window), (duration - window, duration)
    result: dict = {"duration_s": round(duration, 1), "window_s": round(window, 1), "plans": record.plans}
    memory = {}
    for name, samples in record.rss.items():
        a, b = _window_stats(samples, *first), _window_stats(samples, *last)
        t = np.array([s[0] for s in samples if math.isfinite(s[1])])
        v = np.array([s[1] for s in samples if math.isfinite(s[1])])
        slope = float(np.polyfit(t, v, 1)[0] * 3600.0) if len(t) > 2 else math.nan
        memory[name] = {
            "first_mb": round(float(np.median(a)), 2) if len(a) else None,
            "last_mb": round(float(np.median(b)), 2) if len(b) else None,
            "growth_mb": round(float(np.median(b) - np.median(a)), 2) if len(a) and len(b) else None,
            "slope_mb_per_h": round(slope, 2) if math.isfinite(slope) else None,
        }
    result["rss"] = memory
    solve = {}
    for label, (start, end) in (("first", first), ("last", last)):
        values = _window_stats(record.solve_us, start, end)
        solve[label] = {"median_us": round(float(np.median(values)), 1) if len(values) else None,
                        "p99_us": round(float(np.percentile(values, 99)), 1) if len(values) else None,
                        "samples": int(len(values))}
    if solve["first"]["median_us"] and solve["last"]["median_us"]:
        solve["median_drift"] = round(solve["last"]["median_us"] / solve["first"]["median_us"] - 1.0, 3)
    result["solve_time"] = solve
    jerks = np.array(record.jerk_times)
    rate = {}
    for label, (start, end) in (("first", first), ("last", last)):
        inside = jerks[(jerks >= start) & (jerks < end)]
        rate[label] = {"rate_hz": round(len(inside) / (end - start), 2),
                       "max_gap_ms": round(float(np.diff(inside).max() * 1e3), 1) if len(inside) > 1 else None}
    result["jerk_command"] = rate
    result["balance"] = {"max_zmp_violation_m": record.max_violation, "robot_error_statuses": record.robot_errors,
                         "mpc_error_statuses": record.mpc_errors, "mpc_warn_statuses": record.mpc_warnings}
    return result


def circle_segment(start: tuple[float, float, float], steps: int = SEGMENT_STEPS) -> FootstepPlan:
    """A walk of ``steps`` footsteps turning :data:`TURN_PER_STEP`, from the stance at ``start`` (x, y, yaw)."""
    return walking_plan(steps=steps, turn_per_step=TURN_PER_STEP, start=start)


def soak(duration: float, domain: int, progress=None) -> dict:
    """Run the nodes for ``duration`` s of walking on ``domain``; the figures (see :func:`summarize`)."""
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Path as PathMsg
    from rclpy.executors import SingleThreadedExecutor

    from ..ros.messages import PLAN_QOS, RELIABLE_QOS, plan_to_path

    say = progress or (lambda _: None)
    log_dir = tempfile.mkdtemp(prefix="lipm_soak_")
    env = child_env(domain, log_dir)
    processes: dict[str, subprocess.Popen] = {}
    record = Record()
    rclpy.init()
    node = rclpy.create_node("soak_bench")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    started = {"walk": math.inf}
    plan_steps_seen: dict[str, str] = {}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        t = time.monotonic() - started["walk"]
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            level = status.level[0] if isinstance(status.level, (bytes, bytearray)) else int(status.level)
            if status.name == MPC_STATUS:
                plan_steps_seen["mpc"] = values.get("plan_steps", "")
                if t >= 0.0:
                    record.solve_us.append((t, float(values.get("solve_time_us", "nan"))))
                    record.mpc_errors += level == 2
                    record.mpc_warnings += level == 1
            elif status.name == ROBOT_STATUS:
                plan_steps_seen["robot"] = status.message
                if t >= 0.0:
                    record.robot_errors += level == 2
                    violation = float(values.get("max_zmp_violation_m", "nan"))
                    if math.isfinite(violation):
                        record.max_violation = max(record.max_violation, violation)

    def on_jerk(_: Vector3Stamped) -> None:
        t = time.monotonic() - started["walk"]
        if t >= 0.0:
            record.jerk_times.append(t)

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, RELIABLE_QOS)
    node.create_subscription(Vector3Stamped, "jerk_command", on_jerk, 10)
    plan_publisher = node.create_publisher(PathMsg, "footstep_plan", PLAN_QOS)

    def spin_until(predicate, timeout: float, what: str) -> None:
        processes_spin_until(executor, predicate, timeout, what, processes, log_dir)

    def now() -> float:
        return node.get_clock().now().nanoseconds * 1e-9

    def publish(plan: FootstepPlan, t0: float) -> None:
        plan_publisher.publish(plan_to_path(plan, "odom", ("left", "right"), t0))

    try:
        for name, module in (("fake_robot", "lipm_mpc_ros.ros.fake_robot_node"), ("mpc_node", "lipm_mpc_ros.ros.mpc_node")):
            processes[name] = start_node(module, env, Path(log_dir) / f"{name}.log")
        spin_until(lambda: "mpc" in plan_steps_seen and "robot" in plan_steps_seen, 30.0, "both nodes' diagnostics")
        spin_until(lambda: plan_publisher.get_subscription_count() >= 1, 30.0, "the plan subscriptions")
        # A first plan that is the initial stance alone: once the mpc node has it (the only plan subscriber), the link
        # is up.
        stance = circle_segment((0.0, 0.0, 0.0), 0)
        publish(FootstepPlan(stance.steps[:2]), now() - 1.0)
        spin_until(lambda: plan_steps_seen.get("mpc") == "2", 30.0,
                   "the plan link")
        plan, t0 = circle_segment((0.0, 0.0, 0.0)), now() + 0.5
        publish(plan, t0)
        record.plans = 1
        absolute = plan.shifted(t0)
        started["walk"] = time.monotonic()
        say(f"walking for {duration:.0f} s on ROS domain {domain} (logs in {log_dir})")
        next_rss, next_report = 0.0, 60.0
        while (elapsed := time.monotonic() - started["walk"]) < duration:
            executor.spin_once(timeout_sec=0.02)
            if elapsed >= next_rss:
                for name, process in processes.items():
                    if process.poll() is not None:
                        raise RuntimeError(f"{name} exited with {process.returncode} (logs in {log_dir})")
                    record.rss[name].append((elapsed, rss_megabytes(process.pid)))
                next_rss += RSS_PERIOD
            if now() > absolute.last_touchdown + 1.5:  # standing: next segment from here
                last = absolute.steps[-1]
                centre = absolute.final_stance_center
                plan, t0 = circle_segment((float(centre[0]), float(centre[1]), last.yaw)), now() + 0.5
                publish(plan, t0)
                absolute = plan.shifted(t0)
                record.plans += 1
            if elapsed >= next_report:
                rss = {k: round(v[-1][1], 1) for k, v in record.rss.items() if v}
                say(f"{elapsed:.0f} s: RSS {rss} MB, {len(record.jerk_times)} jerk commands, "
                    f"max ZMP violation {record.max_violation * 1e3:.2f} mm")
                next_report += 60.0
        result = summarize(record, duration)
        result["domain_id"] = domain
        result["logs"] = log_dir
        return result
    finally:
        codes = {name: stop(process) for name, process in processes.items()}
        say(f"nodes stopped: exit codes {codes}")
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description="Soak the nodes in closed loop; RSS growth and "
                                     "solve-time drift, first vs last minute.")
    parser.add_argument("--duration", type=float, default=DURATION, metavar="S",
                        help=f"walking time in s (default {DURATION:.0f})")
    parser.add_argument("--domain-id", type=int, default=None, metavar="ID",
                        help="ROS domain of the nodes (default: $ROS_DOMAIN_ID, else 150 + pid mod 50)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def _text(result: dict) -> str:
    lines = [f"soak of {result['duration_s']} s ({result['plans']} plans), windows of {result['window_s']} s"]
    for name, m in result["rss"].items():
        lines.append(f"  RSS {name}: {m['first_mb']} -> {m['last_mb']} MB (growth {m['growth_mb']} MB, "
                     f"slope {m['slope_mb_per_h']} MB/h)")
    s = result["solve_time"]
    lines.append(f"  solve time: median {s['first']['median_us']} -> {s['last']['median_us']} us, "
                 f"p99 {s['first']['p99_us']} -> {s['last']['p99_us']} us")
    j = result["jerk_command"]
    lines.append(f"  jerk_command: {j['first']['rate_hz']} -> {j['last']['rate_hz']} Hz, "
                 f"max gap {j['first']['max_gap_ms']} -> {j['last']['max_gap_ms']} ms")
    b = result["balance"]
    lines.append(f"  balance: max ZMP violation {b['max_zmp_violation_m'] * 1e3:.2f} mm, robot ERROR statuses "
                 f"{b['robot_error_statuses']}, mpc ERROR/WARN statuses {b['mpc_error_statuses']}/{b['mpc_warn_statuses']}")
    return "\n".join(lines)


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``bench soak [--duration S] [--json]``; returns the exit status (1 if a node died)."""
    options = build_parser().parse_args(args)
    if not math.isfinite(options.duration) or options.duration <= 0:
        print(f"{PROG}: error: --duration must be a positive number of seconds", file=sys.stderr)
        return 2
    domain = options.domain_id if options.domain_id is not None else default_domain()
    try:
        result = soak(options.duration, domain, progress=lambda line: print(f"{PROG}: {line}", file=sys.stderr))
    except RuntimeError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    print(json.dumps(result) if options.json else _text(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
