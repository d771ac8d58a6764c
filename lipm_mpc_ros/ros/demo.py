"""Demo: walk a footstep plan over ROS with the fake robot, then summarize and plot it.

``python -m lipm_mpc_ros.ros.demo`` (``make demo``) starts ``fake_robot_node`` and
``mpc_node`` as processes (logs in ``out/``), has ``footstep_plan_publisher``
publish the plan (the default 10 straight steps, or ``--plan FILE``), records
the CoM state, true ZMP, ZMP reference, support polygon, diagnostics and jerk
commands until 3 s after the last touchdown (or ``--duration`` s after the
plan's start), prints a summary, writes ``out/demo_walk.png`` and stops the
nodes (SIGTERM, then SIGKILL). Every topic of the walk is also recorded as a
ROS 2 bag, ``out/demo_walk.mcap`` (:class:`~lipm_mpc_ros.ros.recorder.BagRecorder`).

With ``--robot g1`` (``make demo ROBOT=g1``; or ``talos``) the robot is the humanoid body in MuJoCo,
``humanoid_sim_node``, instead of the fake robot, on its lockstep clock (the nodes and the demo on
``use_sim_time``: a slow machine slows the walk down without changing it); the plan is
``config/plans/<robot>/straight.yaml`` unless ``--plan`` says otherwise, the mpc node gets the robot's
controller settings (:func:`~lipm_mpc_ros.ros.humanoid_sim_node.mpc_parameters`), the bag also has the body's
``joint_states``, ``whole_body_com`` and feet wrenches, the node writes the video ``out/demo_<robot>.mp4``
(``MUJOCO_GL=egl``), and the summary says the footsteps landed and the CoP margin from the body's status.

Exit code 0 when the walk completed (final CoM within 2 cm of the final stance
centre, the fake robot never reported a fall), 1 otherwise, 2 on bad arguments
or nodes that do not come up.

Run it with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a private
``ROS_DOMAIN_ID`` (the Makefile sets both).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..exceptions import LipmMpcError, PlanError
from ..footsteps import FootstepPlan, load_plan, walking_plan
from ..settings import ControllerSettings
from ..timeline import FootGeometry
from .processes import child_env, start_node, stop
from .scheduling import MAX_PRIORITY

#: The nodes' statuses (named by the node's full name: diagnostics.status_name).
MPC_STATUS = "/lipm_mpc: controller"
ROBOT_STATUS = "/fake_robot: balance"
HUMANOID_STATUS = "/humanoid_sim: balance"
#: A walk completed: final CoM at most this far from the final stance centre (m).
FINAL_TOLERANCE = 0.02
#: Recording goes on this long after the last touchdown by default (s).
SETTLE_TIME = 3.0
#: What the summary counts in the mpc node's log: a tick that raised, a state too old to close the loop on.
MPC_LOG_INCIDENTS = ("controller failed", "stale state")


def count_log_lines(path: Path, needles: tuple[str, ...] = MPC_LOG_INCIDENTS) -> dict[str, int]:
    """How many lines of the log file ``path`` contain each of ``needles`` (all 0 for a missing file)."""
    counts = dict.fromkeys(needles, 0)
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return counts
    for line in lines:
        for needle in needles:
            if needle in line:
                counts[needle] += 1
    return counts


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m lipm_mpc_ros.ros.demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--plan", type=Path, help="footstep plan YAML (default: 10 steps straight ahead)")
    parser.add_argument("--robot", help="walk a humanoid body in MuJoCo (humanoid_sim_node: g1, talos) instead of"
                                        " the fake robot, in lockstep")
    parser.add_argument("--duration", type=float,
                        help=f"seconds to record from the plan's start (default: last touchdown + {SETTLE_TIME} s)")
    parser.add_argument("--out", type=Path, default=Path("out"), help="directory of the logs and the plot (out/)")
    parser.add_argument("--start-delay", type=float, default=4.0,
                        help="seconds from the plan's publication to its first step (4.0: the latched plan of"
                             " a new publisher reached the nodes 1.3-2.2 s after its publication here)")
    parser.add_argument("--no-plot", action="store_true", help="do not write out/demo_walk.png")
    parser.add_argument("--realtime-priority", type=int, default=50,
                        help="realtime_priority of the fake robot and the mpc node on the wall clock (SCHED_FIFO, as"
                             " a robot's control computer runs its loops; refused without the right: a warning, the"
                             " normal scheduler); 0: the normal scheduler (default: 50)")
    args = parser.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be positive")
    if not args.start_delay >= 0:
        parser.error("--start-delay must be >= 0")
    if not 0 <= args.realtime_priority <= MAX_PRIORITY:
        parser.error(f"--realtime-priority must be in 0..{MAX_PRIORITY}")
    return args


class NodeProcess:
    """One node as ``python -m module --ros-args ...`` (:func:`.processes.start_node`), stdout+stderr in ``log``."""

    def __init__(self, module: str, params: dict, log: Path, env: dict[str, str]) -> None:
        self.name = module.rsplit(".", 1)[-1]
        self.log = log
        self.process = start_node(module, env, log, params)

    def alive(self) -> bool:
        return self.process.poll() is None

    @property
    def returncode(self) -> int | None:
        return self.process.returncode

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGTERM, then SIGKILL after ``timeout`` s; the exit code (negative: killed by that signal)."""
        return stop(self.process, timeout)

    def tail(self, lines: int = 15) -> str:
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


class Recorder:
    """The demo's own node: subscriptions that keep what the walk summary and plot need."""

    def __init__(self, node, robot_status: str = ROBOT_STATUS) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped, PolygonStamped, Vector3Stamped
        from nav_msgs.msg import Odometry
        from nav_msgs.msg import Path as PathMsg
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        self.node = node
        self.robot_status = robot_status
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.com: list[tuple[float, float, float]] = []  # (stamp, x, y)
        self.zmp: list[tuple[float, float, float]] = []
        self.zmp_reference: list[tuple[float, float, float]] = []
        self.jerk_receipt: list[float] = []  # monotonic s
        self.polygons = 0
        self.mpc: list[dict] = []  # values of the mpc status, with level/message
        self.robot: list[dict] = []
        self.plan_messages: list = []
        node.create_subscription(Odometry, "com_state", self._com, qos)
        node.create_subscription(PointStamped, "true_zmp", lambda m: self.zmp.append(_point(m)), qos)
        node.create_subscription(PointStamped, "zmp_reference", lambda m: self.zmp_reference.append(_point(m)), qos)
        node.create_subscription(PolygonStamped, "support_polygon", self._polygon, qos)
        node.create_subscription(Vector3Stamped, "jerk_command", lambda m: self.jerk_receipt.append(time.monotonic()), qos)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._diagnostics, qos)
        node.create_subscription(PathMsg, "footstep_plan", self.plan_messages.append, latched)

    def _com(self, msg) -> None:
        p = msg.pose.pose.position
        self.com.append((_seconds(msg.header.stamp), p.x, p.y))

    def _polygon(self, msg) -> None:
        self.polygons += 1

    def _diagnostics(self, msg) -> None:
        for status in msg.status:
            level = status.level[0] if isinstance(status.level, (bytes, bytearray)) else int(status.level)
            entry = {kv.key: kv.value for kv in status.values}
            entry.update({"_level": level, "_message": status.message, "_receipt": time.monotonic()})
            if status.name == MPC_STATUS:
                self.mpc.append(entry)
            elif status.name == self.robot_status:
                self.robot.append(entry)


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _point(msg) -> tuple[float, float, float]:
    return _seconds(msg.header.stamp), msg.point.x, msg.point.y


def _floats(entries: list[dict], key: str) -> np.ndarray:
    out = []
    for entry in entries:
        try:
            out.append(float(entry[key]))
        except (KeyError, ValueError):
            pass
    return np.array(out)


def _resample(samples: list[tuple[float, float, float]], times: np.ndarray) -> np.ndarray | None:
    if len(samples) < 2:
        return None
    data = np.array(sorted(samples))
    return np.column_stack([np.interp(times, data[:, 0], data[:, k]) for k in (1, 2)])


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if "ROS_DOMAIN_ID" not in os.environ:
        print("note: ROS_DOMAIN_ID is not set; using the default domain (make demo sets one)", file=sys.stderr)
    try:
        if args.robot and not args.plan:
            args.plan = Path(__file__).resolve().parents[2] / "config" / "plans" / args.robot / "straight.yaml"
        plan = load_plan(args.plan) if args.plan else walking_plan()
    except PlanError as error:
        print(f"error: bad plan file {args.plan}: {error}", file=sys.stderr)
        return 2
    settings = ControllerSettings()
    if args.robot:
        from ..settings import with_values
        from .humanoid_sim_node import mpc_parameters

        try:
            robot_settings = mpc_parameters(args.robot)
        except LipmMpcError as error:
            print(f"error: --robot {args.robot}: {error}", file=sys.stderr)
            return 2
        settings = with_values(settings, robot_settings)
    start_centre = (plan.steps[0].position + plan.steps[1].position) / 2.0
    args.out.mkdir(parents=True, exist_ok=True)
    env = child_env(None, (args.out / "ros_log").resolve(), unbuffered=True)

    processes: list[NodeProcess] = []

    def start(module: str, params: dict, log: str) -> NodeProcess:
        proc = NodeProcess(module, params, args.out / log, env)
        processes.append(proc)
        return proc

    # Nodes first (subprocess only: never fork after rclpy.init).
    sim_time = {"use_sim_time": True} if args.robot else {}
    start_at = {"initial_com_x": float(start_centre[0]), "initial_com_y": float(start_centre[1])}
    if args.robot:
        env["MUJOCO_GL"] = env.get("MUJOCO_GL") or "egl"
        video = (args.out / f"demo_{args.robot}.mp4").resolve()
        robot = start("lipm_mpc_ros.ros.humanoid_sim_node", {**start_at, **sim_time, "robot": args.robot,
                                                              "video": str(video)}, "humanoid_sim.log")
        # The solver's budget is wall time, which lockstep does not stop: a loaded machine must not change the walk.
        mpc = start("lipm_mpc_ros.ros.mpc_node", {**robot_settings, **sim_time, "solver_time_budget": 1.0},
                    "mpc_node.log")
    else:
        realtime = {"realtime_priority": args.realtime_priority}  # on the wall clock: ahead of the machine's load
        robot = start("lipm_mpc_ros.ros.fake_robot_node", {**start_at, **realtime}, "fake_robot.log")
        mpc = start("lipm_mpc_ros.ros.mpc_node", realtime, "mpc_node.log")

    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter

    rclpy.init()
    node = rclpy.create_node("lipm_mpc_demo", parameter_overrides=[Parameter("use_sim_time", value=True)]
                             if args.robot else [])
    executor = EventsExecutor()
    executor.add_node(node)
    recorder = Recorder(node, HUMANOID_STATUS if args.robot else ROBOT_STATUS)
    from .recorder import BagRecorder

    topics = None
    if args.robot:
        from .humanoid_sim_node import BODY_TOPICS
        from .recorder import WALK_TOPICS

        topics = {**WALK_TOPICS, **BODY_TOPICS}
    bag = BagRecorder(node, args.out / "demo_walk.mcap", topics)
    interrupted = False
    failure = ""

    def spin_until(predicate, timeout: float, what: str) -> bool:
        nonlocal failure
        deadline = time.monotonic() + timeout
        while not predicate():
            for proc in processes:
                if not proc.alive() and proc.name != "footstep_plan_publisher":
                    failure = f"{proc.name} exited with code {proc.returncode} while waiting for {what}"
                    return False
            if time.monotonic() > deadline:
                failure = f"timed out after {timeout:.0f} s waiting for {what}"
                return False
            executor.spin_once(timeout_sec=0.05)
        return True

    def now() -> float:
        return node.get_clock().now().nanoseconds * 1e-9

    walked_plan: FootstepPlan | None = None
    t_first = t_end = None
    try:
        startup = 90.0 if args.robot else 20.0  # a body loads MuJoCo, mink and its meshes: 5-20 s on a busy machine
        ok = (spin_until(lambda: recorder.com and recorder.jerk_receipt and recorder.mpc, startup,
                         "com_state, jerk_command and diagnostics from the nodes"))
        if ok:
            plan_params = {"start_delay": float(args.start_delay), **sim_time}
            if args.plan:
                plan_params["plan_file"] = str(args.plan.resolve())
            start("lipm_mpc_ros.ros.footstep_plan_publisher", plan_params, "footstep_plan_publisher.log")
            ok = spin_until(lambda: recorder.plan_messages, startup, "the footstep plan")
        if ok:
            from .messages import path_to_plan

            walked_plan = path_to_plan(recorder.plan_messages[-1], "odom", "left", "right", settings.max_plan_steps)
            t_first = walked_plan.steps[0].t
            t_end = t_first + args.duration if args.duration else walked_plan.last_touchdown + SETTLE_TIME
            print(f"walking {len(walked_plan) - 2} steps from t = {t_first:.2f} s;"
                  f" recording for {t_end - now():.1f} s", flush=True)
            t_walk_start, t_plan_received = time.monotonic(), now()
            # In lockstep a simulated second takes what the machine needs (G1 with its video: 2-4 s here).
            ok = spin_until(lambda: now() >= t_end, (t_end - now()) * (20.0 if args.robot else 1.0) + 30.0,
                            "the end of the walk")
            t_walk_end = time.monotonic()
    except KeyboardInterrupt:
        interrupted = True
        ok = False
        failure = "interrupted"
    finally:
        codes = {proc.name: proc.stop() for proc in reversed(processes)}
        bag.close()
        try:
            executor.shutdown()
        except Exception:
            pass
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()

    print(f"node exit codes: {codes}; logs in {args.out}/")
    recorded = bag.counts()
    print(f"bag: {bag.path} ({sum(recorded.values())} messages on {len(recorded)} topics)")
    if walked_plan is None or not ok:
        print(f"demo failed: {failure}", file=sys.stderr)
        for proc in processes:
            if proc.returncode not in (0, None):
                print(f"--- {proc.log} ---\n{proc.tail()}", file=sys.stderr)
        return 130 if interrupted else (1 if walked_plan is not None else 2)

    # ----------------------------------------------------------------- summary
    com = np.array(sorted(recorder.com))
    window = com[(com[:, 0] >= t_first - 0.5) & (com[:, 0] <= t_end)] if len(com) else com
    final = com[-1, 1:] if len(com) else np.full(2, np.nan)
    final_error = float(np.linalg.norm(final - walked_plan.final_stance_center))
    touchdowns = sum(1 for s in walked_plan.steps[2:] if s.t <= t_end)
    falls = [e for e in recorder.robot if e["_level"] >= 2 and (not args.robot or e.get("fell") == "true")]
    margins = _floats(recorder.robot, "zmp_margin_m")
    margins = margins[np.isfinite(margins)]  # NaN while the robot knows no support polygon
    violation = _floats(recorder.robot, "max_zmp_violation_m")
    walk_mpc = [e for e in recorder.mpc if e["_receipt"] >= t_walk_start]
    solve = _floats(walk_mpc, "solve_time_us")
    jerks = [t for t in recorder.jerk_receipt if t_walk_start <= t <= t_walk_end]
    rate = len(jerks) / max(t_walk_end - t_walk_start, 1e-9)
    gaps = np.diff(jerks) if len(jerks) > 1 else np.array([np.nan])
    mpc_warnings = sorted({e["_message"] for e in walk_mpc if e["_level"] >= 1})
    completed = bool(np.isfinite(final_error) and final_error <= FINAL_TOLERANCE and not falls)

    walking = [e["_receipt"] for e in recorder.mpc if e.get("plan_status") == "walking"]
    print("walk summary")
    if walking:
        ahead = t_first - (walking[0] - t_walk_start + t_plan_received)
        print(f"  plan accepted by the mpc node {ahead:.2f} s before its first step"
              + ("" if ahead > 0 else " (LATE: raise --start-delay)"))
    print(f"  steps walked (touchdowns passed): {touchdowns} of {len(walked_plan) - 2}")
    if not args.robot:  # the body's CoP margin is in its own line below
        print(f"  worst ZMP margin: {np.max(margins) if len(margins) else float('nan'):+.4f} m"
              f" (signed distance to the true support polygon, < 0 inside);"
              f" max violation {violation[-1] if len(violation) else float('nan'):.4f} m")
    print(f"  falls ({'body' if args.robot else 'fake robot'} ERROR): {len(falls)}"
          + (f" ({falls[0]['_message']})" if falls else ""))
    if args.robot and recorder.robot:
        body = recorder.robot[-1]
        print(f"  {args.robot} in MuJoCo: {body.get('steps_landed')} footstep(s) landed, largest landing error"
              f" {float(body.get('max_landing_error_m', 'nan')) * 1e3:.1f} mm (real soles against the adapted plan),"
              f" CoP at least {float(body.get('min_cop_margin_m', 'nan')) * 1e3:.1f} mm inside the loaded soles,"
              f" stance tilt at most {float(body.get('max_stance_tilt_deg', 'nan')):.2f} deg,"
              f" {body.get('lockstep_timeouts')} lockstep timeout(s); video: {args.out / f'demo_{args.robot}.mp4'}")
    print(f"  final CoM: ({final[0]:.4f}, {final[1]:.4f}) m, error {final_error:.4f} m to the final stance centre")
    if len(solve):
        print(f"  MPC solve time: median {np.median(solve):.0f} us, p99 {np.percentile(solve, 99):.0f} us"
              f" ({len(solve)} ticks)")
    print(f"  jerk_command: {rate:.1f} Hz (control period {settings.control_period * 1e3:.0f} ms,"
          f" expected {1 / settings.control_period:.0f} Hz), max gap {np.nanmax(gaps) * 1e3:.1f} ms"
          + (" of wall time (lockstep: the simulated clock waits for each tick)" if args.robot else ""))
    print(f"  support polygons received: {recorder.polygons}")
    if mpc_warnings:
        print(f"  mpc WARN/ERROR messages: {mpc_warnings[:5]}")
    incidents = count_log_lines(mpc.log)
    stale_statuses = sum(1 for e in walk_mpc if "stale state" in e["_message"])
    print("  mpc node log: " + ", ".join(f"{n} '{needle}' line(s)" for needle, n in incidents.items())
          + f" ({mpc.log}); diagnostics: {stale_statuses} 'stale state' status(es) during the walk")
    print(f"  walk {'completed' if completed else 'NOT completed'}")

    # -------------------------------------------------------------------- plot
    if not args.no_plot:
        try:
            from ..plotting import plot_walk
        except ImportError as error:
            print(f"plot skipped: lipm_mpc_ros.plotting unavailable ({error})")
        else:
            times = window[:, 0] if len(window) else np.zeros(0)
            zmp = _resample(recorder.zmp, times)
            if len(times) < 2 or zmp is None:
                print("plot skipped: not enough samples")
            else:
                reference = _resample(recorder.zmp_reference, times)
                geometry = FootGeometry(settings.foot_length, settings.foot_width, settings.double_support_duration)
                path = args.out / "demo_walk.png"
                if args.robot and recorder.robot:  # the body reports the CoP's margin on its soles, not a ZMP's
                    margin = (f"CoP at least {float(recorder.robot[-1].get('min_cop_margin_m', 'nan')) * 1e3:.1f}"
                              " mm inside the loaded soles")
                else:
                    margin = f"worst ZMP margin {np.max(margins) * 1000 if len(margins) else float('nan'):+.1f} mm"
                title = (f"lipm_mpc_ros demo{f' ({args.robot})' if args.robot else ''}: {touchdowns} steps, final CoM"
                         f" error {final_error * 100:.1f} cm, {margin}")
                plot_walk(path, walked_plan.shifted(-t_first), geometry, times - t_first, window[:, 1:], zmp,
                          title=title, zmp_reference=reference)
                print(f"plot: {path}")
    return 0 if completed else 1


if __name__ == "__main__":
    sys.exit(main())
