"""``bench long_plan``: does a long plan or a markers subscriber delay the control ticks? (issue 19, item 5). ROS.

Two walks on the wall clock, each with its own fake robot and mpc node
(processes, their defaults but ``max_plan_steps``), the same circle walk
(:func:`.soak.circle_segment`) published when both nodes are up:

* ``short``: mid-walk, the rest of a short walk (:data:`SHORT_STEPS` footsteps in all)
  is sent as a new plan; nobody subscribes to ``footstep_markers``;
* ``long``: at the same moment of the same walk, the rest of a long walk
  (``plan_steps`` = 1000 poses, the default ``max_plan_steps``) is sent, and a
  subscriber to ``footstep_markers`` (raw, in this process) listens from the
  start.

The mid-walk plan is in the form the plan check takes during a swing
(``[stance foot, swing foot's landing, ...]`` with the walk's touchdown
times, as the node walks it: shifted like its ``adapted_footstep_plan`` when
the first plan came late): it is sent :data:`BEFORE_TOUCHDOWN` s before
footstep :data:`REPLAN_STEP` touches down, its first lift-off 0.7 s ahead.

Figures, per walk, over :data:`WINDOW` s from the mid-walk plan's
publication (``after``) and from the walk's first lift-off to that
publication (``before``: walking, the first plan's admission left out): the
gaps between consecutive ``jerk_command`` arrivals here (raw subscription,
monotonic clock; the window's ends count as arrivals, so a node silent to
the end has that gap) as ``median_ms``, ``p99_ms``, ``max_ms``, where the
largest begins (``max_at_s``, s after the publication), ``missed`` (control periods
without a command: a gap ``g`` misses ``floor(g / P - 0.5)``, as ``bench
realtime`` counts) and ``commands``; what the node made of the plan
(``plan_status``, ``plan_steps`` after it), the ``footstep_markers`` messages
and bytes received, and the robot's verdict (``max_zmp_violation_m``,
``foot_jumps``). ``ratios`` (long / short) of the after-window's p99 and max
gap and of the misses: figures of one run on one machine load, to compare
(nothing asserts on them). A loaded machine inflates both walks alike; the
1-minute load average is given before and after.

Usage: ``bench [--json] [--quick] long_plan [--steps N] [--window S] [--domain-id ID]``, or
``python -m lipm_mpc_ros.benchmarks.long_plan [--steps N] [--window S] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..footsteps import FootstepPlan
from ..ros.processes import check_alive, child_env, default_domain, start_node, stop
from ..ros.processes import spin_until as processes_spin_until
from .realtime import cdr_stamp_ns, deadline_misses
from .soak import circle_segment

PROG = "bench long_plan"
#: Poses of the long mid-walk plan (the default max_plan_steps), and footsteps of the short walk in all.
PLAN_STEPS: int = 1000
SHORT_STEPS: int = 14
#: The mid-walk plan goes out this long before footstep REPLAN_STEP touches down (its swing in progress), in s.
REPLAN_STEP: int = 4
BEFORE_TOUCHDOWN: float = 0.6
#: Seconds of jerk_command gaps measured after the mid-walk plan (and as long before it); quick runs.
WINDOW: float = 4.0
QUICK_WINDOW: float = 2.0
#: The walk starts this long after both nodes are up, in s.
LEAD: float = 1.0
#: How long to wait for the nodes to start and match, in s.
STARTUP_TIMEOUT: float = 120.0
KINDS: tuple[str, ...] = ("short", "long")


def mid_walk_plan(walk: FootstepPlan, step: int = REPLAN_STEP) -> FootstepPlan:
    """The rest of ``walk`` from the swing to footstep ``step``: ``[step - 1 (on the ground), step, ...]``."""
    return FootstepPlan(walk.steps[step - 1:])


def walks(plan_steps: int, t0: float, step: int = REPLAN_STEP) -> dict[str, tuple[FootstepPlan, FootstepPlan]]:
    """Per kind, the walk published at the start (absolute times from ``t0``) and the mid-walk plan sent later.

    Both walks are the same circle walk (the long one goes on further); the
    long mid-walk plan has ``plan_steps`` poses.
    """
    out = {}
    for kind, total in (("short", SHORT_STEPS), ("long", plan_steps + step - 1)):
        walk = circle_segment((0.0, 0.0, 0.0), total - 2).shifted(t0)
        out[kind] = (FootstepPlan(walk.steps[:SHORT_STEPS]), mid_walk_plan(walk, step))
    return out


def gap_figures(arrivals: np.ndarray, start: float, end: float, period: float) -> dict:
    """Gaps between consecutive command arrivals (s, monotonic) in ``[start, end]``, the window's ends counted as
    arrivals (a node silent to the end has that gap); ``max_at_s``: where the largest gap begins, from ``start``."""
    inside = arrivals[(arrivals > start) & (arrivals < end)]
    times = np.concatenate([[start], inside, [end]])
    gaps = np.diff(times)
    worst = int(np.argmax(gaps))
    return {"commands": int(len(inside)), "median_ms": round(float(np.median(gaps)) * 1e3, 2),
            "p99_ms": round(float(np.percentile(gaps, 99)) * 1e3, 2), "max_ms": round(float(gaps[worst]) * 1e3, 2),
            "max_at_s": round(float(times[worst] - start), 3), "missed": deadline_misses(times, period)}


def _is_status(name: str, node: str, what: str) -> bool:
    """A status of ``node`` about ``what`` (``lipm_mpc: controller``, with or without the namespace's slash)."""
    return name.lstrip("/").endswith(f"{node}: {what}")


def walk_once(kind: str, plan_steps: int, window: float, domain: int, progress: Callable[[str], None]) -> dict:
    """One walk of ``kind`` (``short`` or ``long``); its figures (module docstring)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Path as PathMsg
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray

    from ..ros.messages import PLAN_QOS, RELIABLE_QOS, plan_to_path
    from ..settings import ControllerSettings

    period = ControllerSettings().control_period
    log_dir = tempfile.mkdtemp(prefix=f"lipm_long_plan_{kind}_")
    env = child_env(domain, log_dir)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("long_plan_bench", context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    clock = time.monotonic
    jerks: list[float] = []
    markers: list[tuple[float, int]] = []
    adapted: list[FootstepPlan] = []
    latest: dict[str, dict[str, str]] = {}
    mpc_statuses: list[tuple[float, dict[str, str]]] = []

    def on_jerk(data: bytes) -> None:
        jerks.append(clock())

    def on_markers(data: bytes) -> None:
        markers.append((clock(), len(data)))

    def on_adapted(msg: PathMsg) -> None:
        if len(msg.poses) >= 2:
            adapted.append(path_steps(msg))

    def on_diagnostics(msg: DiagnosticArray) -> None:
        t = clock()
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if _is_status(status.name, "lipm_mpc", "controller"):
                latest["mpc"] = values
                mpc_statuses.append((t, values))
            elif _is_status(status.name, "fake_robot", "balance"):
                latest["robot"] = values

    node.create_subscription(Vector3Stamped, "jerk_command", on_jerk,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE), raw=True)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, RELIABLE_QOS)
    node.create_subscription(PathMsg, "adapted_footstep_plan", on_adapted, PLAN_QOS)
    if kind == "long":
        node.create_subscription(MarkerArray, "footstep_markers", on_markers, PLAN_QOS, raw=True)
    plan_publisher = node.create_publisher(PathMsg, "footstep_plan", PLAN_QOS)
    processes: dict = {}

    def spin_until(predicate: Callable[[], bool], timeout: float, what: str) -> None:
        processes_spin_until(executor, predicate, timeout, what, processes, log_dir)

    def now() -> float:
        return node.get_clock().now().nanoseconds * 1e-9

    def publish(plan: FootstepPlan) -> None:
        plan_publisher.publish(plan_to_path(plan, "odom", ("left", "right"), 0.0))

    load_before = os.getloadavg()[0]
    try:
        params = {"max_plan_steps": plan_steps} if plan_steps > PLAN_STEPS else None  # else the default, 1000
        processes["fake_robot"] = start_node("lipm_mpc_ros.ros.fake_robot_node", env, Path(log_dir) / "fake_robot.log",
                                             params)
        processes["mpc_node"] = start_node("lipm_mpc_ros.ros.mpc_node", env, Path(log_dir) / "mpc_node.log", params)
        spin_until(lambda: "mpc" in latest and "robot" in latest and len(jerks) > 0, STARTUP_TIMEOUT,
                   "both nodes' diagnostics and commands")
        spin_until(lambda: plan_publisher.get_subscription_count() >= 1, STARTUP_TIMEOUT, "the plan subscription")
        first, replan = walks(plan_steps, now() + LEAD)[kind]
        publish(first)
        progress(f"{kind}: walking on ROS domain {domain} (logs in {log_dir})")
        ds = ControllerSettings().double_support_duration
        # Once the first lift-off is due (a late plan is shifted at the latest then), the walk as the node walks it.
        spin_until(lambda: now() >= first.steps[1].t + ds and any(len(a) > REPLAN_STEP for a in adapted),
                   STARTUP_TIMEOUT, "the walk taken")
        shift = [a for a in adapted if len(a) > REPLAN_STEP][-1].steps[0].t - first.steps[0].t
        replan = replan.shifted(shift)
        send_at = first.steps[REPLAN_STEP].t + shift - BEFORE_TOUCHDOWN
        spin_until(lambda: now() >= send_at, STARTUP_TIMEOUT, "the moment of the mid-walk plan")
        published = clock()
        walking_since = published - (now() - (first.steps[1].t + shift + ds))
        publish(replan)
        progress(f"{kind}: mid-walk plan of {len(replan)} poses sent")
        while clock() - published < window:
            executor.spin_once(timeout_sec=0.02)
        check_alive(processes, log_dir)
        after = [values for t, values in mpc_statuses if t >= published]
    finally:
        codes = {name: stop(process) for name, process in processes.items()}
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    arrivals = np.array(jerks)
    robot = latest.get("robot", {})
    result = {
        "before": gap_figures(arrivals, walking_since, published, period),
        "after": gap_figures(arrivals, published, published + window, period),
        "mid_walk_plan_poses": len(replan),
        "first_plan_shift_s": round(shift, 3),
        "plan_status": after[-1].get("plan_status") if after else None,
        "plan_statuses": sorted({values.get("plan_status", "") for values in after}),
        "plan_steps": int(after[-1].get("plan_steps", 0)) if after else None,
        "markers_messages": len(markers),
        "markers_kbytes": round(sum(size for _, size in markers) / 1e3, 1),
        "markers_largest_kbytes": round(max((size for _, size in markers), default=0) / 1e3, 1),
        "max_zmp_violation_m": _number(robot.get("max_zmp_violation_m")),
        "foot_jumps": _number(robot.get("foot_jumps")),
        "load_before": round(load_before, 2),
        "load_after": round(os.getloadavg()[0], 2),
        "exit_codes": codes,
        "logs": log_dir,
    }
    progress(f"{kind}: after the plan p99 gap {result['after']['p99_ms']} ms, max {result['after']['max_ms']} ms, "
             f"{result['after']['missed']} periods missed; plan status {result['plan_status']!r}")
    return result


def path_steps(msg) -> FootstepPlan:
    """A footstep ``nav_msgs/Path`` (foot id in each pose's frame_id, touchdown in its stamp) as a plan."""
    from ..footsteps import Footstep

    steps = []
    for pose in msg.poses:
        q = pose.pose.orientation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        t = pose.header.stamp.sec + pose.header.stamp.nanosec * 1e-9
        steps.append(Footstep(pose.header.frame_id, pose.pose.position.x, pose.pose.position.y, yaw, t))
    return FootstepPlan(tuple(steps))


def _number(text: str | None) -> float:
    try:
        return float(text) if text is not None else math.nan
    except ValueError:
        return math.nan


def _ratio(a: float, b: float) -> float:
    if not (math.isfinite(a) and math.isfinite(b)) or b <= 0.0:
        return math.nan
    return round(a / b, 2)


def measure(domain: int, plan_steps: int = PLAN_STEPS, window: float = WINDOW,
            progress: Callable[[str], None] | None = None) -> dict:
    """Both walks (``short`` then ``long``) on ROS domain ``domain``; their figures and the ratios long / short.

    Raises:
        ValueError: for fewer than 2 poses or a window that is not positive.
        RuntimeError: if a node exits or the nodes do not start and match.
    """
    if plan_steps < 2:
        raise ValueError(f"plan_steps must be at least 2, got {plan_steps}")
    if not (math.isfinite(window) and window > 0.0):
        raise ValueError(f"window must be a positive number of seconds, got {window!r}")
    say = progress or (lambda _: None)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    result: dict = {"plan_steps": plan_steps, "window_s": window, "domain_id": domain}
    for kind in KINDS:
        result[kind] = walk_once(kind, plan_steps, window, domain, say)
    short, long = result["short"]["after"], result["long"]["after"]
    result["ratios"] = {"p99_gap": _ratio(long["p99_ms"], short["p99_ms"]),
                        "max_gap": _ratio(long["max_ms"], short["max_ms"]),
                        "missed": _ratio(long["missed"] + 1, short["missed"] + 1)}  # +1: defined without misses
    return result


def table(result: dict) -> str:
    lines = [f"long_plan: jerk_command gaps over {result['window_s']:g} s after a mid-walk plan "
             f"(and before it, from the first lift-off)",
             f"  {'':<14}{'median ms':>10}{'p99 ms':>9}{'max ms':>9}{'at s':>7}{'missed':>8}{'commands':>9}"]
    for kind in KINDS:
        entry = result[kind]
        for window in ("before", "after"):
            g = entry[window]
            lines.append(f"  {kind + ' ' + window:<14}{g['median_ms']:>10}{g['p99_ms']:>9}{g['max_ms']:>9}"
                         f"{g['max_at_s']:>7}{g['missed']:>8}{g['commands']:>9}")
        lines.append(f"    plan of {entry['mid_walk_plan_poses']} poses: {entry['plan_status']!r} "
                     f"({entry['plan_steps']} steps walked); markers {entry['markers_messages']} messages, "
                     f"{entry['markers_kbytes']} kB; robot: max ZMP violation {entry['max_zmp_violation_m']} m, "
                     f"foot jumps {entry['foot_jumps']}; load {entry['load_before']} -> {entry['load_after']}")
    r = result["ratios"]
    lines.append(f"  long / short after the plan: p99 gap x{r['p99_gap']}, max gap x{r['max_gap']}, "
                 f"(missed + 1) x{r['missed']}")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description="jerk_command gaps with a long mid-walk plan and a "
                                     "footstep_markers subscriber, beside a short plan and no subscriber.")
    parser.add_argument("--steps", type=int, default=PLAN_STEPS, metavar="N",
                        help=f"poses of the long mid-walk plan (default {PLAN_STEPS})")
    parser.add_argument("--window", type=float, default=WINDOW, metavar="S",
                        help=f"seconds measured after the plan (default {WINDOW:g})")
    parser.add_argument("--domain-id", type=int, default=None, metavar="ID",
                        help="ROS domain (default $ROS_DOMAIN_ID, else 150 + pid mod 50)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def main(args: Sequence[str] | None = None) -> int:
    """Entry point; 0 when it ran, 1 if a node died or did not start, 2 on bad arguments."""
    options = build_parser().parse_args(args)
    domain = options.domain_id if options.domain_id is not None else default_domain()
    try:
        result = measure(domain, options.steps, options.window,
                         progress=lambda line: print(f"{PROG}: {line}", file=sys.stderr, flush=True))
    except ValueError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    except RuntimeError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    print(json.dumps(result, default=str) if options.json else table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
