"""``bench realtime``: the control loop's rate, deadline misses and latency, measured at topic level.

What runs: the fake robot and the mpc node as separate processes
(:mod:`lipm_mpc_ros.ros.processes`), the robot publishing ``com_state`` at the control rate
(``state_period`` = ``control_period`` = 1 / ``rate_hz``), the mpc node with the
scenario's horizon, and a small rclpy node in this process that publishes
the footstep plan (the walk in circles of :func:`.soak.circle_segment`, one
segment after another until ``duration_s`` is over) and records every
``com_state`` and ``jerk_command`` (:class:`Stream`: raw readers, the stamp
read from the CDR bytes) with three times: its ``header.stamp``, when its
publisher **sent** it (the DDS source timestamp) and when this process's
middleware received it (**arrival**). Nothing is measured inside the nodes.

Why the send times. The nodes run under SCHED_FIFO (``realtime_priority``
50) and this process under the normal scheduler: on 2 cores, while both
nodes (or the bare pair below) run, this process waits, and what it stamps
on arrival is when it got a core, not when the message came (one wait of a
few ms puts a state and its command in one batch: a "latency" shorter than
the node's work, and a "missed" period that neither node missed; run it at a
higher priority than the nodes and the misses fall ten-fold, but then it
takes the core from the loop it measures). The send times are taken by the
publishers, in the loop itself: ``miss_pct``, the gaps and ``latency_*``
come from them; the arrival figures are kept beside them (``arrival``).

Scenarios (:data:`SCENARIOS`): ``S1`` = T 0.1 s, N 16; ``S3`` = T 0.01 s,
N 160 (the same 1.6 s horizon, ten times the samples).

Figures, over the ``duration_s`` s that start when the walk starts
(:func:`loop_figures`, on the send times):

* ``ticks``, ``rate_hz``: ``jerk_command`` messages received, and per s (the
  achieved control rate; ``target_hz`` is the one asked for);
* ``miss_pct``: deadline misses per 100 control periods. The deadline of a
  command is half a period after the next one was due: a gap ``g`` between
  two consecutive commands misses ``max(0, floor(g / P - 0.5))`` periods
  (``g`` in [1.5 P, 2.5 P): one, a late command or a period without one;
  [2.5 P, 3.5 P): two, ...). ``max_gap_ms``, ``p99_gap_ms``: the gaps;
* ``latency_median_us``, ``latency_p99_us``: from the sending of a
  ``com_state`` to the sending of the ``jerk_command`` computed from it (the
  state's delivery and the node's work, not the command's delivery). The
  command names its state: its ``header.stamp`` is the stamp of the
  ``com_state`` it was computed from (the mpc node's interface), so the
  first command carrying a state's stamp is the one that state produced
  (``latency_method`` = ``stamp``; ``matched_pct`` of the commands carry a
  new state's stamp). With a node that stamps its commands otherwise (the
  timer-driven node before this interface), no command matches and the
  latency falls back to the first command sent after the state
  (``latency_method`` = ``next_command``, an upper bound of the state's wait
  for a tick, ignoring which state the command used); that figure is
  always given too, as ``next_command_median_us`` / ``_p99_us``;
* whose misses: ``state_miss_pct`` and ``state_max_gap_ms``, the same
  figures for the ``com_state`` stream (the robot's timer and its work);
  ``miss_after_on_time_state_pct``, the command misses where the state the
  node had to answer next was sent on time (less than 1.5 P after the one
  before it: the mpc node's), and ``miss_after_late_state_pct`` the others
  (:func:`split_misses`);
* ``arrival``: ``miss_pct``, ``latency_median_us``, ``latency_p99_us``,
  ``max_gap_ms`` on the arrival times, as this benchmark measured them
  before session 13 (with its process's waits in them);
* ``cpu_us_per_tick``: the CPU time of each node's process (all its
  threads, ``/proc/<pid>/stat``) over the window, per message it sends on
  the loop (``jerk_command`` for the mpc node, ``com_state`` for the robot,
  the echo and the source alike); ``cpu_vs_bare`` the mpc node's over the
  echo's and the robot's over the source's. CPU time is robust to the
  machine's load where the wall clock is not;
* ``solve_time_us_median`` / ``_p99`` (the node's diagnostics, 10 Hz),
  ``max_zmp_violation_m`` (the robot's true ZMP outside its true support
  polygon), ``nonfinite_commands``, and the load average before and after.

A loaded machine (2 shared cores here) inflates every figure: give
``os.getloadavg()`` with them.

The floor. In the same run, at the same rate and on the same machine load,
a bare pair of rclpy processes (:mod:`.echo_pair`: an ``Odometry`` source on
a timer and an echo that answers each with a ``Vector3Stamped`` carrying its
stamp, no computation) is measured the same way: ``bare`` holds its
``rate_hz``, ``miss_pct``, ``latency_median_us``, ``latency_p99_us``,
``max_gap_ms``, ``matched_pct``, ``state_miss_pct`` and ``arrival``, and
``vs_bare`` our distance to it: ``miss_pp`` (our misses minus the bare
pair's, in percentage points) and ``latency_p99_ratio`` (our latency p99
over the bare pair's), on the send times, and ``arrival_miss_pp`` /
``arrival_latency_p99_ratio`` on the arrival times. What the bare pair
misses, the machine misses (targets: within 0.5 pp and 1.5×).

Usage: ``python -m lipm_mpc_ros.benchmarks.realtime [--rate 100] [--scenario S1] [--duration 60] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import struct
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..footsteps import FootstepPlan
from ..ros.processes import check_alive, child_env, default_domain, start_node, stop
from ..ros.processes import spin_until as processes_spin_until
from .soak import MPC_STATUS, ROBOT_STATUS, circle_segment

PROG = "bench realtime"
#: Scenario name → (sampling_period T in s, horizon_steps N).
SCENARIOS: dict[str, tuple[float, int]] = {"S1": (0.1, 16), "S3": (0.01, 160)}
#: Footsteps per plan segment (0.8 s each).
SEGMENT_STEPS: int = 60
#: How long to wait for the nodes to start and match, in s.
STARTUP_TIMEOUT: float = 60.0

_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time at the start of a little-endian CDR header
_VECTOR = struct.Struct("<3d")


def cdr_stamp_ns(data: bytes) -> int:
    """``header.stamp`` (ns) of a serialized stamped message (plain CDR, little endian)."""
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


def cdr_vector(data: bytes) -> tuple[float, float, float]:
    """``vector`` of a serialized ``geometry_msgs/Vector3Stamped`` (plain CDR, little endian)."""
    (length,) = struct.unpack_from("<I", data, 12)
    offset = 16 + length  # after frame_id; doubles align to 8 from the start of the CDR body (byte 4)
    offset += (-(offset - 4)) % 8
    return _VECTOR.unpack_from(data, offset)


def missed_periods(times: np.ndarray, period: float) -> np.ndarray:
    """Periods missed in each gap of a stream (times in s, in order): ``max(0, floor(g / P - 0.5))`` (module
    docstring); :func:`deadline_misses` is their sum."""
    if len(times) < 2:
        return np.zeros(0, dtype=int)
    return np.maximum(0.0, np.floor(np.diff(times) / period - 0.5)).astype(int)


def deadline_misses(arrivals: np.ndarray, period: float) -> int:
    """Control periods missed in a sequence of command arrival times (s): see the module docstring."""
    return int(missed_periods(arrivals, period).sum())


def match_latencies(state_stamps: np.ndarray, state_arrivals: np.ndarray, jerk_stamps: np.ndarray,
                    jerk_arrivals: np.ndarray) -> np.ndarray:
    """Latency (s) of each state to the first command carrying its stamp (states no command names: none).

    Stamps are integer ns; arrivals monotonic s; both sequences in arrival order.
    """
    first_arrival: dict[int, float] = {}
    for stamp, arrival in zip(jerk_stamps.tolist(), jerk_arrivals.tolist()):
        first_arrival.setdefault(stamp, arrival)
    seen: set[int] = set()
    latencies = []
    for stamp, arrival in zip(state_stamps.tolist(), state_arrivals.tolist()):
        command = first_arrival.get(stamp)
        if command is not None and stamp not in seen and command >= arrival:
            latencies.append(command - arrival)
        seen.add(stamp)
    return np.array(latencies)


def next_command_latencies(state_arrivals: np.ndarray, jerk_arrivals: np.ndarray) -> np.ndarray:
    """For each state arrival (s), the time to the next command arrival (states after the last command: none)."""
    index = np.searchsorted(jerk_arrivals, state_arrivals, side="right")
    inside = index < len(jerk_arrivals)
    return jerk_arrivals[index[inside]] - state_arrivals[inside]


def _percentiles_us(values: np.ndarray) -> tuple[float, float]:
    if not len(values):
        return math.nan, math.nan
    return round(float(np.median(values)) * 1e6, 1), round(float(np.percentile(values, 99)) * 1e6, 1)


class Recorded(NamedTuple):
    """What a :class:`Stream` recorded in a window, in arrival order.

    Attributes:
        stamps: ``header.stamp`` of each message, in int ns.
        sent: When its publisher sent it (DDS source timestamp), in s (system clock).
        arrival: When this process's middleware received it, in s (system clock).
        data: The serialized messages (empty unless the stream keeps them).
    """

    stamps: np.ndarray
    sent: np.ndarray
    arrival: np.ndarray
    data: list[bytes]


def loop_figures(period: float, duration_s: float, state_stamps: np.ndarray, state_times: np.ndarray,
                 jerk_stamps: np.ndarray, jerk_times: np.ndarray) -> dict:
    """Misses, gaps and state-to-command latency of a loop from one kind of times (sent, or arrival; in s).

    Returns:
        ``miss_pct``, ``max_gap_ms``, ``p99_gap_ms``, ``latency_median_us``, ``latency_p99_us``,
        ``latency_method``, ``matched_pct``, ``next_command_median_us``, ``next_command_p99_us``.
    """
    gaps = np.diff(jerk_times) if len(jerk_times) > 1 else np.array([duration_s])
    matched = match_latencies(state_stamps, state_times, jerk_stamps, jerk_times)
    following = next_command_latencies(state_times, jerk_times)
    new_stamps = len(set(jerk_stamps.tolist()) & set(state_stamps.tolist()))
    matched_pct = 100.0 * new_stamps / max(len(jerk_times), 1)
    by_stamp = matched_pct >= 50.0
    median, p99 = _percentiles_us(matched if by_stamp else following)
    next_median, next_p99 = _percentiles_us(following)
    return {
        "miss_pct": round(100.0 * deadline_misses(jerk_times, period) / (duration_s / period), 3),
        "max_gap_ms": round(float(gaps.max()) * 1e3, 2),
        "p99_gap_ms": round(float(np.percentile(gaps, 99)) * 1e3, 2),
        "latency_median_us": median,
        "latency_p99_us": p99,
        "latency_method": "stamp" if by_stamp else "next_command",
        "matched_pct": round(matched_pct, 1),
        "next_command_median_us": next_median,
        "next_command_p99_us": next_p99,
    }


def split_misses(period: float, state_stamps: np.ndarray, state_sent: np.ndarray, jerk_stamps: np.ndarray,
                 jerk_sent: np.ndarray) -> tuple[int, int]:
    """The command periods missed (send times, s) split by whose they are: (after an on-time state, after a late one).

    For a command gap that misses, the state the node had to answer next is
    the one after the state the earlier command answered (by stamp); it was
    on time if it was sent less than 1.5 periods after the one before it: the
    miss is then the node's. Otherwise (it came late, or never) the robot's.
    A command whose state is not among the states recorded counts as the node's.
    """
    index = {stamp: i for i, stamp in enumerate(state_stamps.tolist())}
    state_late = np.concatenate([[False], np.diff(state_sent) >= 1.5 * period])
    after_on_time = after_late = 0
    missed = missed_periods(jerk_sent, period)
    for k in np.flatnonzero(missed):
        periods = int(missed[k])
        answered = index.get(int(jerk_stamps[k]))
        due = None if answered is None else answered + 1
        if due is not None and (due >= len(state_late) or state_late[due]):
            after_late += periods
        else:
            after_on_time += periods
    return after_on_time, after_late


def summarize(rate_hz: float, scenario: str, duration_s: float, states: Recorded, jerks: Recorded,
              solve_us: Sequence[float], max_violation: float) -> dict:
    """The figures of the module docstring from what was recorded in the window.

    Args:
        states: The ``com_state`` messages (or the bare pair's source's).
        jerks: The ``jerk_command`` messages (or the echo's), with their data for the jerks' values.
        solve_us: The mpc node's reported solve times, in µs.
        max_violation: Worst true ZMP distance outside the support polygon the robot reported, in m.
    """
    period = 1.0 / rate_hz
    sent = loop_figures(period, duration_s, states.stamps, states.sent, jerks.stamps, jerks.sent)
    arrival = loop_figures(period, duration_s, states.stamps, states.arrival, jerks.stamps, jerks.arrival)
    state_gaps = np.diff(states.sent) if len(states.sent) > 1 else np.array([duration_s])
    on_time, late = split_misses(period, states.stamps, states.sent, jerks.stamps, jerks.sent)
    periods = duration_s / period
    values = np.array([cdr_vector(data) for data in jerks.data]).reshape(-1, 3)
    solve = np.array([v for v in solve_us if math.isfinite(v)])
    return {
        "rate_hz": round(len(jerks.sent) / duration_s, 2),
        "target_hz": rate_hz,
        "scenario": scenario,
        "duration_s": round(duration_s, 3),
        **sent,
        "ticks": int(len(jerks.sent)),
        "states": int(len(states.sent)),
        "state_miss_pct": round(100.0 * deadline_misses(states.sent, period) / periods, 3),
        "state_max_gap_ms": round(float(state_gaps.max()) * 1e3, 2),
        "miss_after_on_time_state_pct": round(100.0 * on_time / periods, 3),
        "miss_after_late_state_pct": round(100.0 * late / periods, 3),
        "arrival": {key: arrival[key] for key in ARRIVAL_KEYS},
        "nonfinite_commands": int(np.sum(~np.all(np.isfinite(values), axis=1))),
        "solve_time_us_median": round(float(np.median(solve)), 1) if len(solve) else math.nan,
        "solve_time_us_p99": round(float(np.percentile(solve, 99)), 1) if len(solve) else math.nan,
        "max_zmp_violation_m": max_violation,
    }


#: Figures kept on the arrival times (``arrival``).
ARRIVAL_KEYS: tuple[str, ...] = ("miss_pct", "latency_median_us", "latency_p99_us", "max_gap_ms")


def node_parameters(rate_hz: float, scenario: str) -> tuple[dict, dict]:
    """ROS parameters of the mpc node and of the fake robot for ``rate_hz`` and ``scenario``.

    Raises:
        ValueError: for an unknown scenario or a rate outside (0, 2000] Hz.
    """
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r} (one of {', '.join(SCENARIOS)})")
    if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 2000.0):
        raise ValueError(f"rate_hz must be in (0, 2000], got {rate_hz!r}")
    period = 1.0 / rate_hz
    sampling_period, horizon_steps = SCENARIOS[scenario]
    mpc = {"control_period": period, "sampling_period": sampling_period, "horizon_steps": horizon_steps}
    # No simulation_delay: the latencies are measured from the states' stamps, which it would age by 40 ms.
    robot = {"state_period": period, "integration_period": min(0.001, period), "simulation_delay": 0.0}
    return mpc, robot


class Stream:
    """The messages of one topic, taken by this process with their times (see :class:`Recorded`).

    A raw reader on a node no executor spins: :meth:`take` takes what
    waits, with the message's info (its source and reception timestamps).
    Its queue holds :data:`RECORD_DEPTH` messages, so that nothing is lost
    while this process waits for a core; each row also keeps when it was
    taken (``time.monotonic``), which only places it in the window.
    """

    def __init__(self, node, msg_type: type, topic: str, keep_data: bool = False) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self._subscription = node.create_subscription(
            msg_type, topic, lambda _: None, QoSProfile(depth=RECORD_DEPTH, reliability=ReliabilityPolicy.RELIABLE),
            raw=True)
        self.rows: list[tuple[int, int, int, float]] = []  # (stamp ns, sent ns, arrival ns, taken monotonic s)
        self._data: list[bytes] | None = [] if keep_data else None

    def take(self) -> None:
        """Take every message waiting in the reader."""
        handle, msg_type, rows, clock = self._subscription.handle, self._subscription.msg_type, self.rows, time.monotonic
        while True:
            with handle:
                taken = handle.take_message(msg_type, True)
            if taken is None:
                return
            data, info = taken
            rows.append((cdr_stamp_ns(data), info["source_timestamp"], info["received_timestamp"], clock()))
            if self._data is not None:
                self._data.append(data)

    def window(self, start: float, end: float) -> Recorded:
        """The messages taken in [start, end] (monotonic s)."""
        inside = [i for i, row in enumerate(self.rows) if start <= row[3] <= end]
        rows = np.array([self.rows[i][:3] for i in inside], dtype=np.int64).reshape(-1, 3)
        data = [] if self._data is None else [self._data[i] for i in inside]
        return Recorded(rows[:, 0], rows[:, 1] * 1e-9, rows[:, 2] * 1e-9, data)


#: Messages a recording reader keeps: 4 s at 500 Hz, for this process's waits behind the nodes.
RECORD_DEPTH: int = 2000


def process_cpu_s(pid: int) -> float:
    """CPU time (user + system, all threads) of process ``pid`` so far, in s (``/proc/<pid>/stat``)."""
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime: fields 14, 15 of proc(5)


def cpu_figures(cpu_s: dict[str, float], sends: dict[str, int]) -> tuple[dict, dict]:
    """``cpu_us_per_tick`` (each process's CPU time over the messages it sent on the loop, µs) and ``cpu_vs_bare``
    (the mpc node's over the echo's, the robot's over the source's)."""
    per_tick = {name: round(1e6 * cpu_s[name] / sends[name], 1) if sends.get(name) else math.nan for name in cpu_s}
    ratio = lambda ours, bare: round(per_tick[ours] / per_tick[bare], 2) if per_tick[bare] > 0 else math.nan  # noqa: E731
    return per_tick, {"mpc_node_vs_echo": ratio("mpc_node", "echo"),
                      "fake_robot_vs_source": ratio("fake_robot", "echo_source")}


def measure(rate_hz: float, scenario: str, duration_s: float, domain_id: int,
            progress: Callable[[str], None] | None = None) -> dict:
    """Run the nodes at ``rate_hz`` on ``scenario`` for ``duration_s`` s of walking; the figures.

    The nodes run on ROS domain ``domain_id`` with discovery on loopback
    (unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` says otherwise); this process's
    rclpy context is private to the call.

    Returns:
        ``{"rate_hz" (achieved), "target_hz", "scenario", "miss_pct", "latency_median_us",
        "latency_p99_us", "ticks", "max_gap_ms", ...}`` (module docstring),
        plus ``load_before``/``load_after`` (1-minute load average) and ``logs``.

    Raises:
        ValueError: for a bad rate, scenario or duration.
        RuntimeError: if a node exits or the nodes do not start and match.
    """
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration_s must be a positive number of seconds, got {duration_s!r}")
    mpc_params, robot_params = node_parameters(rate_hz, scenario)
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor

    from ..ros.messages import PLAN_QOS, RELIABLE_QOS, plan_to_path
    from . import echo_pair

    say = progress or (lambda _: None)
    log_dir = tempfile.mkdtemp(prefix="lipm_realtime_")
    env = child_env(domain_id, log_dir)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("realtime_bench", context=context)
    recorder = rclpy.create_node("realtime_bench_recorder", context=context)  # its readers are taken, not spun
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    processes = {}
    streams = {"states": Stream(recorder, Odometry, "com_state"),
               "jerks": Stream(recorder, Vector3Stamped, "jerk_command", keep_data=True),
               "bare_states": Stream(recorder, Odometry, echo_pair.STATE_TOPIC),
               "bare_jerks": Stream(recorder, Vector3Stamped, echo_pair.COMMAND_TOPIC)}
    seen: dict[str, str] = {}
    solve_us: list[tuple[float, float]] = []
    worst = {"violation": 0.0}
    events: list[tuple[float, str, int, str]] = []  # non-OK statuses: (arrival, node, level, message)
    clock = time.monotonic

    def take_all() -> None:
        for stream in streams.values():
            stream.take()

    def on_diagnostics(msg: DiagnosticArray) -> None:
        t = clock()
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            level = status.level[0] if isinstance(status.level, (bytes, bytearray)) else int(status.level)
            if level:
                events.append((t, status.hardware_id, level, status.message))
            if status.name == MPC_STATUS:
                seen["mpc"] = values.get("plan_steps", "")
                solve_us.append((t, float(values.get("solve_time_us", "nan"))))
            elif status.name == ROBOT_STATUS:
                seen["robot"] = status.message
                violation = float(values.get("max_zmp_violation_m", "nan"))
                if math.isfinite(violation):
                    worst["violation"] = max(worst["violation"], violation)

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, RELIABLE_QOS)
    plan_publisher = node.create_publisher(PathMsg, "footstep_plan", PLAN_QOS)

    def spin_until(predicate: Callable[[], bool], timeout: float, what: str) -> None:
        processes_spin_until(executor, lambda: take_all() or predicate(), timeout, what, processes, log_dir)

    def now() -> float:
        return node.get_clock().now().nanoseconds * 1e-9

    def publish(plan: FootstepPlan, t0: float) -> FootstepPlan:
        plan_publisher.publish(plan_to_path(plan, "odom", ("left", "right"), t0))
        return plan.shifted(t0)

    def cpu() -> dict[str, float]:
        return {name: process_cpu_s(process.pid) for name, process in processes.items()}

    load_before = os.getloadavg()[0]
    try:
        processes["fake_robot"] = start_node("lipm_mpc_ros.ros.fake_robot_node", env,
                                             Path(log_dir) / "fake_robot.log", robot_params)
        processes["mpc_node"] = start_node("lipm_mpc_ros.ros.mpc_node", env, Path(log_dir) / "mpc_node.log",
                                           mpc_params)
        for role, cls in echo_pair.ROLES.items():
            processes[cls.NAME] = start_node(echo_pair.__name__, env, Path(log_dir) / f"{cls.NAME}.log",
                                             {"rate_hz": float(rate_hz)} if role == "source" else None,
                                             pre_args=[role])
        spin_until(lambda: "mpc" in seen and "robot" in seen, STARTUP_TIMEOUT, "both nodes' diagnostics")
        # Every stream recorded before the window opens: a reader matched late on a loaded machine (DDS discovery)
        # left a 3 s run without a single state of the bare pair's source, and every figure of it NaN.
        spin_until(lambda: all(len(streams[name].rows) > 0 for name in ("states", "bare_states", "bare_jerks")),
                   STARTUP_TIMEOUT, "com_state and the bare pair's states and echoes at this process")
        spin_until(lambda: plan_publisher.get_subscription_count() >= 1, STARTUP_TIMEOUT, "the plan subscriptions")
        # The initial stance alone first: once the mpc node reports it (the only plan subscriber: the robot's feet
        # follow walking_trajectory), a plan published next arrives at once.
        stance = circle_segment((0.0, 0.0, 0.0), 0)
        publish(FootstepPlan(stance.steps[:2]), now() - 1.0)
        spin_until(lambda: seen.get("mpc") == "2", STARTUP_TIMEOUT,
                   "the plan link")
        absolute = publish(circle_segment((0.0, 0.0, 0.0), SEGMENT_STEPS), now() + 0.5)
        say(f"{rate_hz:g} Hz, {scenario}: walking for {duration_s:g} s on ROS domain {domain_id} (logs in {log_dir})")
        take_all()
        t_start, cpu_start = clock(), cpu()
        while clock() - t_start < duration_s:
            executor.spin_once(timeout_sec=0.002)
            take_all()
            if now() > absolute.last_touchdown + 1.5:  # standing: the next segment from here
                centre, last = absolute.final_stance_center, absolute.steps[-1]
                absolute = publish(circle_segment((float(centre[0]), float(centre[1]), last.yaw), SEGMENT_STEPS),
                                   now() + 0.5)
        t_end, cpu_end = clock(), cpu()
        check_alive(processes, log_dir)
    finally:
        codes = {name: stop(process) for name, process in processes.items()}
        say(f"nodes stopped: exit codes {codes}")
        executor.shutdown()
        recorder.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=context)

    recorded = {name: stream.window(t_start, t_end) for name, stream in streams.items()}
    duration = t_end - t_start
    result = summarize(rate_hz, scenario, duration, recorded["states"], recorded["jerks"],
                       [v for t, v in solve_us if t_start <= t <= t_end], worst["violation"])
    bare = summarize(rate_hz, scenario, duration, recorded["bare_states"], recorded["bare_jerks"], [], 0.0)
    result["bare"] = {key: bare[key] for key in BARE_KEYS}
    result["vs_bare"] = compare_with_bare(result, result["bare"])
    sends = {"mpc_node": result["ticks"], "fake_robot": result["states"], "echo": bare["ticks"],
             "echo_source": bare["states"]}
    result["cpu_us_per_tick"], result["cpu_vs_bare"] = cpu_figures(
        {name: cpu_end[name] - cpu_start[name] for name in cpu_start}, sends)
    inside = [e for e in events if t_start <= e[0] <= t_end]
    result.update({"load_before": round(load_before, 2), "load_after": round(os.getloadavg()[0], 2),
                   "exit_codes": codes, "logs": log_dir,
                   "warn_statuses": sum(1 for e in inside if e[2] == 1),
                   "error_statuses": sum(1 for e in inside if e[2] >= 2),
                   "first_errors": [f"{e[0] - t_start:.2f} s {e[1]}: {e[3]}" for e in inside if e[2] >= 2][:5],
                   "messages": sorted({f"{e[1]}: {e[3]}" for e in inside})[:10]})
    return result


#: Figures of the bare pair kept in ``bare``.
BARE_KEYS: tuple[str, ...] = ("rate_hz", "miss_pct", "latency_median_us", "latency_p99_us", "max_gap_ms",
                              "matched_pct", "ticks", "states", "state_miss_pct", "arrival")


def compare_with_bare(ours: dict, bare: dict) -> dict:
    """``miss_pp``: our misses minus the bare pair's (percentage points); ``latency_p99_ratio``: ours over its; the
    same on the arrival times (``arrival_miss_pp``, ``arrival_latency_p99_ratio``) when both have them."""
    def distance(a: dict, b: dict) -> tuple[float, float]:
        ratio = a["latency_p99_us"] / b["latency_p99_us"] if b["latency_p99_us"] > 0 else math.nan
        return round(a["miss_pct"] - b["miss_pct"], 3), round(ratio, 2) if math.isfinite(ratio) else math.nan

    miss_pp, ratio = distance(ours, bare)
    result = {"miss_pp": miss_pp, "latency_p99_ratio": ratio}
    if "arrival" in ours and "arrival" in bare:
        result["arrival_miss_pp"], result["arrival_latency_p99_ratio"] = distance(ours["arrival"], bare["arrival"])
    return result


def _text(result: dict) -> str:
    a = result["arrival"]
    return (f"{result['target_hz']:g} Hz {result['scenario']}: {result['ticks']} ticks ({result['rate_hz']} Hz), "
            f"miss {result['miss_pct']} %, max gap {result['max_gap_ms']} ms, latency ({result['latency_method']}) "
            f"median {result['latency_median_us']} us, p99 {result['latency_p99_us']} us; next command median "
            f"{result['next_command_median_us']} us, p99 {result['next_command_p99_us']} us; solve median "
            f"{result['solve_time_us_median']} us, p99 {result['solve_time_us_p99']} us; max ZMP violation "
            f"{result['max_zmp_violation_m'] * 1e3:.2f} mm; load {result['load_before']} -> {result['load_after']}"
            f"\n  com_state: miss {result['state_miss_pct']} %, max gap {result['state_max_gap_ms']} ms; command "
            f"misses after an on-time state {result['miss_after_on_time_state_pct']} %, after a late one "
            f"{result['miss_after_late_state_pct']} %; on arrival: miss {a['miss_pct']} %, latency median "
            f"{a['latency_median_us']} us, p99 {a['latency_p99_us']} us"
            + (f"\n  bare pair: {b['ticks']} echoes ({b['rate_hz']} Hz), miss {b['miss_pct']} %, max gap "
               f"{b['max_gap_ms']} ms, latency median {b['latency_median_us']} us, p99 {b['latency_p99_us']} us;"
               f" ours - bare: {v['miss_pp']} pp of misses, latency p99 x{v['latency_p99_ratio']}"
               if (b := result.get("bare")) and (v := result.get("vs_bare")) else "")
            + (f"\n  CPU per tick: {', '.join(f'{k} {u} us' for k, u in c.items())}; ours / bare: "
               f"{', '.join(f'{k} x{r}' for k, r in result['cpu_vs_bare'].items())}"
               if (c := result.get("cpu_us_per_tick")) else ""))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description="Rate, deadline misses and state-to-command latency "
                                     "of the mpc node, measured at topic level.")
    parser.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="control rate (default 100)")
    parser.add_argument("--scenario", choices=sorted(SCENARIOS), default="S1", help="horizon (default S1)")
    parser.add_argument("--duration", type=float, default=60.0, metavar="S", help="walking time (default 60)")
    parser.add_argument("--domain-id", type=int, default=None, metavar="ID",
                        help="ROS domain (default: $ROS_DOMAIN_ID, else 150 + pid mod 50)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def main(args: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (1 if a node died or did not start, 2 on bad arguments)."""
    options = build_parser().parse_args(args)
    domain = options.domain_id if options.domain_id is not None else default_domain()
    try:
        result = measure(options.rate, options.scenario, options.duration, domain,
                         progress=lambda line: print(f"{PROG}: {line}", file=sys.stderr))
    except ValueError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    except RuntimeError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    print(json.dumps(result) if options.json else _text(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
