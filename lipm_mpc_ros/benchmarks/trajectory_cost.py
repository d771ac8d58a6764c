"""``bench trajectory``: what publishing ``walking_trajectory`` adds to the mpc node's tick (issue 14). ROS.

Each mpc node (:class:`~lipm_mpc_ros.ros.mpc_node.MpcNode`, in this process,
``use_sim_time`` with the clock set by hand, ``solver_time_budget`` 1 s so that
the load never causes a fallback) walks the straight example plan
(:func:`~lipm_mpc_ros.footsteps.walking_plan`) with an :class:`ExactRobot`:
every control period the robot's state and ZMP are handed to the node's
``com_state`` and ``zmp_measured`` callbacks, as the executor would, and the
jerk the node publishes (really published, and taken by the robot) drives it.
The figure is the time of those callbacks (the tick the state triggers,
estimator update included), per period, in µs.

Two nodes walk in lockstep, period by period, each going first every other
period: one whose ``walking_trajectory`` has a subscriber (namespace
:data:`WITH`) and one whose topic has none (:data:`WITHOUT`). They tick the same
states (the walk is deterministic) at the same moments, so the machine's load
drifts alike for both. ``runs`` such walks are made with the subscriber in this
process (``in_process``: a raw subscription, :class:`TrajectoryListener`, on
another node), then as many with it in another process (``other_process``:
``python -m lipm_mpc_ros.benchmarks.trajectory_cost listen``). Each block gives
both medians, ``ratio`` (with / without; issue 14 asks for at most 1.3: nothing
here asserts on it) and the cost of one publish: back to back and paced (one
call every :data:`PACING_GAP` s, which is when a subscriber in another process
has to be woken up), for the whole message and a one-point one; the top-level
``ratio`` is the in-process one. ``parts``
times, at one tick in a swing, what a subscriber makes the node do: sample the
feet (:meth:`~lipm_mpc_ros.swing_foot.FeetTrajectory.sample_values`), encode
the message
(:meth:`~lipm_mpc_ros.ros.trajectory_messages.WalkingTrajectoryEncoder.encode`),
predict the next tick's state, the whole message (the node's
``_walking_trajectory``) and publish it, each in a loop (caches warm: inside a
tick each costs about twice as much).

Run: ``bench [--json] [--quick] trajectory [--runs R] [--ticks K] [--domain-id ID]``.
"""

from __future__ import annotations

import gc
import os
import sys
import tempfile
import time
import timeit
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rclpy
import rclpy.time
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from geometry_msgs.msg import Vector3Stamped
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..footsteps import FootstepPlan, walking_plan
from ..model import ExactRobot, LipmModel
from ..ros.messages import (
    RELIABLE_QOS,
    odometry_msg,
    plan_to_path,
    point_msg,
    seconds_to_stamp,
)
from ..ros.mpc_node import MpcNode
from ..ros.runtime import run
from ..ros.trajectory_messages import WalkingTrajectoryEncoder
from ..ros.processes import child_env, start_node, stop

PROG = "bench trajectory"
#: Namespaces of the node with a subscriber to its ``walking_trajectory`` and of the one without.
WITH, WITHOUT = "/trajectory_cost/with", "/trajectory_cost/without"
TOPIC = f"{WITH}/walking_trajectory"
#: Walks per kind of subscriber (each with two nodes in lockstep); --quick: fewer, shorter walks.
RUNS: int = 3
QUICK_RUNS, QUICK_TICKS = 1, 300
#: The walk starts this long after the node's first tick, in s; periods after the last touchdown.
PLAN_DELAY: float = 0.5
AFTER_WALK: float = 1.0
#: Clock of the walk (ROS time), in s; control period (the node's default), in s.
T0: float = 100.0
PERIOD: float = 0.01
#: Time from a state's measurement to its delivery, in s (the node's clock moves on by that much).
DELIVERY: float = 0.0003
#: When the parts are timed (a right-foot swing of the straight walk), after the plan's start, in s.
PARTS_AT: float = 2.05
#: Calls per part timing.
PART_CALLS: int = 2000
#: Paced publishing: gap between calls (busy), in s, and number of calls.
PACING_GAP: float = 0.001
PACED_CALLS: int = 300
#: How long the subscriber's process may take to be seen, in s.
DISCOVERY_TIMEOUT: float = 30.0


class TrajectoryListener(Node):
    """A raw subscription to :data:`TOPIC` that counts the messages (the subscriber of the ``with`` runs).

    ``commands``: also subscribe to both nodes' ``jerk_command`` (the robot's part, as in a deployment
    where the robot's process listens to the commands whoever listens to the trajectory).
    """

    NAME = "trajectory_listener"

    def __init__(self, commands: bool = False, **kwargs) -> None:
        super().__init__(self.NAME, **kwargs)
        self.received = 0
        self.create_subscription(MultiDOFJointTrajectory, TOPIC, self._on_message, RELIABLE_QOS, raw=True)
        if commands:
            for namespace in (WITH, WITHOUT):
                self.create_subscription(Vector3Stamped, f"{namespace}/jerk_command", self._on_message, RELIABLE_QOS,
                                         raw=True)

    def _on_message(self, _data: bytes) -> None:
        self.received += 1


def _plan() -> FootstepPlan:
    return walking_plan().shifted(T0 + PLAN_DELAY)


def _callback(node: Node, topic: str) -> Callable:
    for subscription in node.subscriptions:
        if subscription.topic_name.endswith(f"/{topic}"):
            return subscription.callback
    raise KeyError(topic)


class _Walk:
    """An mpc node in ``namespace`` walking :func:`_plan` with an exact robot, period by period."""

    def __init__(self, context: rclpy.Context, namespace: str) -> None:
        self.node = MpcNode(namespace=namespace, context=context, enable_rosout=False, parameter_overrides=[
            Parameter("use_sim_time", value=True), Parameter("solver_time_budget", value=1.0)])
        self.clock = self.node.get_clock()
        self.model = LipmModel()
        self.plan = _plan()
        self.robot = ExactRobot((self.plan.steps[0].position + self.plan.steps[1].position) / 2.0, T0)
        self.k = 0
        self.jerks = 0
        publish = self.node._jerk_pub.publish  # the real publish, and the robot takes the command

        def command(msg) -> None:
            self.robot.command(max(self.robot.t, self._now()), [msg.vector.x, msg.vector.y])
            self.jerks += 1
            publish(msg)

        self.node._jerk_pub.publish = command
        self._state, self._zmp = _callback(self.node, "com_state"), _callback(self.node, "zmp_measured")
        self._set_time(T0)
        _callback(self.node, "footstep_plan")(serialize_message(plan_to_path(self.plan, "odom", ("left", "right"))))

    def _set_time(self, t: float) -> None:
        self.clock.set_ros_time_override(rclpy.time.Time(nanoseconds=round(t * 1e9), clock_type=self.clock.clock_type))

    def _now(self) -> float:
        return self.clock.now().nanoseconds * 1e-9

    @property
    def periods(self) -> int:
        """Control periods of the whole walk."""
        return round((self.plan.last_touchdown + AFTER_WALK - T0) / PERIOD)

    def period(self) -> float:
        """One control period: the state and its ZMP delivered; the time of the callbacks in s."""
        t = T0 + self.k * PERIOD
        self.k += 1
        self.robot.advance(t)
        state = self.robot.state
        stamp = seconds_to_stamp(t)
        odometry = odometry_msg(state[0], state[1], 0.8, "odom", "com", stamp)
        zmp = point_msg(self.model.zmp(state), "odom", stamp)
        self._set_time(t + DELIVERY)
        sent = self.jerks
        start = time.perf_counter_ns()
        self._state(odometry)
        self._zmp(zmp)
        if self.jerks == sent:  # no state-triggered tick: the watchdog's
            self.node.ticks.on_timer()
        elapsed = time.perf_counter_ns() - start
        return elapsed * 1e-9

    def close(self) -> None:
        self.node.destroy_node()


def _wait_for(predicate: Callable[[], bool], what: str, listener=None) -> None:
    deadline = time.monotonic() + DISCOVERY_TIMEOUT
    while not predicate():
        if listener is not None and listener.poll() is not None:
            raise RuntimeError(f"the subscriber's process exited with {listener.returncode}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _stats(samples_s: list[float]) -> dict:
    us = np.asarray(samples_s) * 1e6
    return {"median_us": round(float(np.median(us)), 1), "p90_us": round(float(np.percentile(us, 90)), 1),
            "ticks": len(us)}


def _per_call(function: Callable[[], object]) -> float:
    """Best of 3 of the mean time of :data:`PART_CALLS` calls, in µs."""
    return round(min(timeit.repeat(function, number=PART_CALLS, repeat=3)) / PART_CALLS * 1e6, 2)


def _parts(walk: _Walk) -> dict:
    """Time, at the walk's current tick, the feet sampling, the encoding, the whole message and its publishing."""
    node = walk.node
    solution, t = node._solution, T0 + (walk.k - 1) * PERIOD
    s = node.controller.settings
    following = node.estimator.predict(t + s.control_period)
    times = np.concatenate([[t + s.control_period], solution.times])
    com = np.concatenate([following[None], solution.states])
    feet = node.feet.sample_values(times)
    encoder = node._trajectory_encoder
    data = node._walking_trajectory(t, following, solution)
    publisher = node._trajectory_pub
    return {"at_s": round(t - walk.plan.steps[0].t, 3), "points": len(times), "bytes": len(data),
            "feet_sampling_us": _per_call(lambda: node.feet.sample_values(times)),
            "encoding_us": _per_call(lambda: encoder.encode(t, times, com, s.com_height, feet)),
            "sampled_into_message_us": _per_call(lambda: encoder.encode(t, times, com, s.com_height, node.feet)),
            "next_state_us": _per_call(lambda: node.estimator.predict(t + s.control_period)),
            "walking_trajectory_us": _per_call(lambda: node._walking_trajectory(t, following, solution)),
            "publish_us": _per_call(lambda: publisher.publish(data)),
            "subscription_count_us": _per_call(publisher.get_subscription_count)}


def _paced(publish: Callable[[], object], gap: float = PACING_GAP, calls: int = PACED_CALLS) -> float:
    """Median time of ``publish()`` called every ``gap`` s (busy between: like ticks), in µs."""
    times = []
    for _ in range(calls):
        start = time.perf_counter_ns()
        publish()
        times.append(time.perf_counter_ns() - start)
        until = time.perf_counter() + gap
        while time.perf_counter() < until:
            pass
    return round(float(np.median(times)) * 1e-3, 2)


def _publish_costs(walk: _Walk) -> dict:
    """Publishing the walk's last message: back to back, and paced (whole, and a one-point message), in µs.

    Paced calls show what waking a subscriber in another process costs,
    whatever the message's size.
    """
    node = walk.node
    t, solution = walk.robot.t, node._solution
    following = node.estimator.predict(t + PERIOD)
    data = node._walking_trajectory(t, following, solution)
    s = node.controller.settings
    single = WalkingTrajectoryEncoder("odom", ("left", "right")).encode(
        t, [t + s.control_period], following[None], s.com_height, node.feet.sample_values([t + s.control_period]))
    publisher = node._trajectory_pub
    return {"back_to_back_us": _per_call(lambda: publisher.publish(data)),
            "paced_us": _paced(lambda: publisher.publish(data)),
            "paced_one_point_us": _paced(lambda: publisher.publish(single)),
            "pacing_gap_s": PACING_GAP}


def _lockstep(context: rclpy.Context, runs: int, ticks: int | None, say: Callable[[str], None], label: str,
              listener=None) -> dict:
    """``runs`` walks of two nodes in lockstep, one with the subscriber and one without; their tick times."""
    samples: dict[str, list[float]] = {"with": [], "without": []}
    medians: dict[str, list[float]] = {"with": [], "without": []}
    publish_us = None
    subscribers: list[int] = []  # of the node with, at the start of each walk
    for index in range(runs):
        walks = {"without": _Walk(context, WITHOUT), "with": _Walk(context, WITH)}
        try:
            publisher = walks["with"].node._trajectory_pub
            _wait_for(lambda publisher=publisher: publisher.get_subscription_count() >= 1,
                      f"the subscriber ({label})", listener)
            if walks["without"].node._trajectory_pub.get_subscription_count():
                raise RuntimeError(f"{WITHOUT}/walking_trajectory has a subscriber")
            subscribers.append(publisher.get_subscription_count())
            periods = walks["with"].periods if ticks is None else min(ticks, walks["with"].periods)
            times: dict[str, list[float]] = {"with": [], "without": []}
            gc.collect()
            for k in range(periods):
                for key in (("with", "without") if k % 2 else ("without", "with")):  # each goes first half the time
                    times[key].append(walks[key].period())
            for key, walk in walks.items():
                if walk.node.incidents.failures:
                    raise RuntimeError(f"the node failed: {walk.node.incidents.last_failure}")
                samples[key] += times[key]
                medians[key].append(round(float(np.median(times[key])) * 1e6, 1))
            say(f"{label} run {index + 1}/{runs}: {periods} ticks, median without {medians['without'][-1]} us, "
                f"with {medians['with'][-1]} us")
            if publish_us is None:
                publish_us = _publish_costs(walks["with"])
        finally:
            for walk in walks.values():
                walk.close()
    with_, without = _stats(samples["with"]), _stats(samples["without"])
    return {"without": {**without, "run_medians_us": medians["without"]},
            "with": {**with_, "run_medians_us": medians["with"]},
            "ratio": round(with_["median_us"] / without["median_us"], 3),
            "extra_us": round(with_["median_us"] - without["median_us"], 1),
            "publish_us": publish_us, "subscribers": subscribers}


def measure(runs: int = RUNS, ticks: int | None = None, domain: int = 0,
            progress: Callable[[str], None] | None = None) -> dict:
    """The tick's median with and without a subscriber to ``walking_trajectory``, and the parts.

    Args:
        runs: Walks per kind of subscriber (each with two nodes in lockstep).
        ticks: Periods timed per walk (the first ones); None: the whole walk (about 1000).
        domain: ROS domain of this process's nodes and of the subscriber's process.
        progress: Called with a line of text per walk.
    """
    say = progress or (lambda line: None)
    started = time.perf_counter()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        listener_node = TrajectoryListener(context=context, enable_rosout=False)
        try:
            in_process = _lockstep(context, runs, ticks, say, "in-process subscriber")
            walk = _Walk(context, WITH)
            try:
                while walk.k * PERIOD < PLAN_DELAY + PARTS_AT:
                    walk.period()
                parts = _parts(walk)
            finally:
                walk.close()
        finally:
            listener_node.destroy_node()
        log_dir = tempfile.mkdtemp(prefix="lipm_trajectory_cost_")
        blocks = {}
        for key, mode, label in (("other_process", "listen", "subscriber in another process"),
                                 ("other_process_with_commands", "listen-with-commands",
                                  "subscriber in another process, jerk_command too")):
            listener = start_node(__name__, child_env(domain, log_dir), Path(log_dir) / f"{mode}.log",
                                  pre_args=[mode])
            try:
                blocks[key] = _lockstep(context, runs, ticks, say, label, listener)
            finally:
                stop(listener)
    finally:
        rclpy.shutdown(context=context)
    return {
        "plan": "straight (walking_plan(), 10 steps)",
        "runs": runs,
        "in_process": in_process,
        **blocks,
        "ratio": in_process["ratio"],
        "parts": parts,
        "loadavg": list(os.getloadavg()),
        "elapsed_s": round(time.perf_counter() - started, 1),
    }


def table(result: dict) -> str:
    """The text rendering of :func:`measure`'s result."""
    lines = [(f"walking_trajectory cost ({result['plan']}, {result['runs']} walks per subscriber, two nodes in "
              "lockstep: with and without a subscriber)"),
             f"  {'tick':<38}{'median us':>11}{'p90 us':>9}{'ticks':>7}  walk medians"]
    for key, label in (("in_process", "in-process subscriber"), ("other_process", "subscriber in another process"),
                       ("other_process_with_commands", "another process, jerk_command too")):
        block = result[key]
        for side in ("without", "with"):
            entry = block[side]
            lines.append(f"  {label + ': ' + side:<38}{entry['median_us']:>11.1f}{entry['p90_us']:>9.1f}"
                         f"{entry['ticks']:>7}  {entry['run_medians_us']}")
        cost = block["publish_us"]
        lines.append(f"  {label}: ratio with / without {block['ratio']:.3f} (+{block['extra_us']:.1f} us); "
                     f"publish us: back to back {cost['back_to_back_us']}, every {cost['pacing_gap_s'] * 1e3:g} ms "
                     f"{cost['paced_us']} (one point: {cost['paced_one_point_us']})")
    p = result["parts"]
    lines.append(f"  parts at {p['at_s']} s into the walk ({p['points']} points, {p['bytes']} bytes), us: "
                 f"feet sampling {p['feet_sampling_us']}, encoding {p['encoding_us']} (both at once, the node's "
                 f"path: {p['sampled_into_message_us']}), next-tick state "
                 f"{p['next_state_us']}, whole message {p['walking_trajectory_us']}, publish {p['publish_us']}, "
                 f"subscription count {p['subscription_count_us']}")
    lines.append(f"  (load average at the end {result['loadavg'][0]:.2f})")
    return "\n".join(lines)


def main(args: list[str] | None = None) -> int:
    """``python -m lipm_mpc_ros.benchmarks.trajectory_cost listen [--ros-args ...]``: the subscriber's process."""
    args = sys.argv[1:] if args is None else args
    if not args or args[0] not in ("listen", "listen-with-commands"):
        print(f"usage: python -m {__name__} listen|listen-with-commands [--ros-args ...] (the benchmark is"
              " `bench trajectory`)", file=sys.stderr)
        return 2
    commands = args[0] == "listen-with-commands"
    return run(lambda **kwargs: TrajectoryListener(commands=commands, **kwargs), TrajectoryListener.NAME,
               [sys.argv[0], *args[1:]])


if __name__ == "__main__":
    sys.exit(main())
