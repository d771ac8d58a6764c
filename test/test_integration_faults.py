"""Faults at topic level: the nodes as processes, the world misbehaving around them.

Each test walks a plan with the fake robot and the mpc node (separate
processes, private ROS domain) and breaks something mid-walk. The robot runs
in lockstep: it owns simulated time (``/clock``), which advances one control
period once the mpc node has answered its state, so that each fault happens
at a chosen simulated instant and what follows does not depend on the
machine's load. Where something must be done at one instant, the test pauses
the simulation there (``lockstep_pause_at``), does it, and lets it run on:

* the state stream stops for 0.5 s of simulated time and resumes (the robot's
  ``com_state`` and ``zmp_measured`` reach the mpc node through a relay in the
  test, which holds them back): the robot, without the answer to its state,
  steps on after ``lockstep_timeout``, then on the mpc node's watchdog ticks;
  the node goes on open loop on its own prediction and says so;
* the fake robot is restarted (SIGTERM, a new process that takes the clock and
  the CoM up where the old one left them, as a simulator restarted from its
  last state) while the robot stands in the plan's initial stance;
* the mpc node is killed (SIGKILL) mid-step and started again while the
  simulation is paused (a new Python process needs seconds before it
  commands anything): the plan is latched (transient local) so the new node
  gets it without a republish and resumes from the measured state;
* the plan is replaced mid-step by one that turns;
* the solver is starved (``solver_max_iterations`` = 1 through the
  parameter service) for 4 s of the straight walk, during which the robot is
  pushed sideways at mid single support (stamped: the robot applies it at
  that simulated instant), then given its budget back; the ticks that need
  the QP are found by the same walk and push run offline (the core's
  controller on an exact LIPM, as the fake robot is), and the simulation is
  paused on them to read what the node reports.

For each: no node exits, every ``jerk_command`` is finite, the diagnostics
say what happened, and the walk completes (CoM within 2 cm of the final
stance, true ZMP never more than 1 mm outside the true support polygon)
where it can. The figures are printed (``pytest -s``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from ros_harness import (
    ERROR,
    MPC_NAME,
    MPC_STATUS,
    RECORD_QOS,
    ROBOT_STATUS,
    WARN,
    DomainLease,
    NodeProcess,
    RosSession,
    WalkSetup,
    check_jerks_finite,
    confirm_plan_link,
    format_figures,
    pause_at,
    plan_message,
    position_xy,
    publish_walk,
    resume,
    robot_client,
    start_walk_nodes,
    wait_plan_status,
    wait_until_ros_time,
    walk_figures,
)

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, walking_plan
from lipm_mpc_ros.model import LipmModel, integrate
from lipm_mpc_ros.ros.fake_robot_node import FakeRobotSettings
from lipm_mpc_ros.settings import ControllerSettings

pytestmark = pytest.mark.ros

DEFAULTS = ControllerSettings()
PERIOD = DEFAULTS.control_period
#: ROS domains of these tests: 170-199, apart from the other integration tests' allocations.
DOMAIN_LOW, DOMAIN_COUNT = 170, 30
#: Mid single support of step 5 of the straight walk (as in ``bench push``), s from the plan's start.
MID_STEP_5 = 5.45
#: Largest distance of the true ZMP outside the true support polygon in a walk that survived, in m.
VIOLATION_TOLERANCE = 1e-3
#: True-ZMP tolerance (m) of the walk with a starved solver (see the test).
STARVED_ZMP_TOLERANCE = 0.01
#: Plan times (s) between which the solver is starved in the straight walk.
STARVED = (3.0, 7.0)
#: The starved solver: one iteration per solve (its warm active-set steps solve many pushed ticks exactly in
#: one step; the others fall back).
STARVED_SOLVER = {"solver_max_iterations": 1}
#: The solver's time budget of the nodes in lockstep (ros_harness.lockstep_params), the offline walk's too: a
#: wall-clock budget would make the offline answer depend on the load.
LOCKSTEP_BUDGET = 1.0
#: The push of the starved walk: CoM velocity change (m/s) at MID_STEP_5, sideways (as in ``bench push``).
PUSH = (0.0, -0.12)
#: Heading change per footstep of the plan that replaces the straight one mid-step, in rad.
TURN = 0.15
#: Starved ticks that need the QP on which the simulation is paused to read the node's report.
READS = 4
#: Simulated time without state (s), and when the test reads the node's report in it (s after its start).
GAP, GAP_READ = 0.5, 0.4


@pytest.fixture
def ros(request, tmp_path) -> Iterator[RosSession]:
    """The conftest fixture's session, on a domain in 170-199."""
    lease = DomainLease(request.node.nodeid, DOMAIN_LOW, DOMAIN_COUNT)
    session = None
    try:
        session = RosSession(lease.domain_id, tmp_path / "logs")
        yield session
    finally:
        if session is not None:
            report = getattr(request.node, "rep_call", None)
            session.close()
            if report is None or report.failed:
                print(f"\nROS_DOMAIN_ID={lease.domain_id}, logs in {tmp_path / 'logs'}")
                print(session.tails())
        lease.release()


# ------------------------------------------------------------------- helpers
class StateRelay:
    """Forwards ``robot/com_state`` and ``robot/zmp_measured`` to the mpc node's topics, unless paused."""

    def __init__(self, ros: RosSession) -> None:
        node = ros.node.node
        self._paused = threading.Event()
        self.held = 0
        self._out = {
            Odometry: node.create_publisher(Odometry, "com_state", RECORD_QOS),
            PointStamped: node.create_publisher(PointStamped, "zmp_measured", RECORD_QOS),
        }
        node.create_subscription(Odometry, "robot/com_state", self._forward, RECORD_QOS)
        node.create_subscription(PointStamped, "robot/zmp_measured", self._forward, RECORD_QOS)

    def _forward(self, msg) -> None:
        if self._paused.is_set():
            self.held += 1
        else:
            self._out[type(msg)].publish(msg)

    def pause(self) -> None:
        self._paused.set()

    def resume(self) -> None:
        self._paused.clear()


#: Remaps that route the fake robot's measurements through the relay.
RELAYED = ["-r", "com_state:=robot/com_state", "-r", "zmp_measured:=robot/zmp_measured"]


def start_nodes(ros: RosSession, mpc_params=None, robot_params=None, relay: bool = False) -> WalkSetup:
    """Recorders, then the fake robot (lockstep) and the mpc node (sim time); once both publish and see the plan."""
    return start_walk_nodes(ros, mpc_params, robot_params, record_true_zmp=True,
                            robot_args=RELAYED if relay else ())


def restart_process(ros: RosSession, old: NodeProcess, params=None, kill: bool = False) -> NodeProcess:
    """Stop ``old`` (SIGKILL with ``kill``, else SIGTERM) and start the same node again; the new process."""
    if kill:
        old.process.kill()
        old.process.wait(timeout=5.0)
    code = old.stop()
    new = NodeProcess(old.module, old.name, params, [], ros.domain_id, ros.log_dir / f"restart-{len(ros.processes)}")
    ros.processes.append(new)
    print(f"{old.name}: stopped with exit code {code}, restarted as pid {new.pid}")
    return new


def endpoints(ros: RosSession) -> dict[str, set[bytes]]:
    """GIDs of the mpc node's endpoints in the graph: jerk_command publishers, com_state subscriptions."""
    graph = ros.node.node
    return {
        "jerk_command": {bytes(e.endpoint_gid) for e in graph.get_publishers_info_by_topic("/jerk_command")
                         if e.node_name == MPC_NAME},
        "com_state": {bytes(e.endpoint_gid) for e in graph.get_subscriptions_info_by_topic("/com_state")
                      if e.node_name == MPC_NAME},
    }


def true_violation(setup: WalkSetup, since_ros: float) -> float:
    """Worst ``max_zmp_violation_m`` the fake robot(s) reported for ROS times >= ``since_ros``, in m."""
    robot = [s for s in setup.diagnostics.of(ROBOT_STATUS) if s.stamp >= since_ros and "max_zmp_violation_m" in s.values]
    return max((s.number("max_zmp_violation_m") for s in robot), default=math.nan)


def check_walk(setup: WalkSetup, figures: dict, processes: list[NodeProcess],
               zmp_tolerance: float = VIOLATION_TOLERANCE) -> None:
    """The properties every fault must keep: nodes alive, finite jerks, the walk completed inside the polygon."""
    for proc in processes:
        assert proc.alive(), f"{proc.name} exited with {proc.returncode}\n{proc.tail()}"
    check_jerks_finite(setup.jerk)
    assert figures["max_zmp_violation_m"] <= zmp_tolerance, figures
    assert figures["final_com_error_m"] < 0.02, figures["final_com"]
    assert figures["final_speed_mps"] < 0.01, figures


def statuses_stamped(setup: WalkSetup, name: str, t_from: float, t_to: float) -> list:
    """Statuses of ``name`` stamped (ROS time of the node) in [t_from, t_to]."""
    return [s for s in setup.diagnostics.of(name) if t_from <= s.stamp <= t_to]


def hold_states_back(ros: RosSession, setup: WalkSetup, relay: StateRelay,
                     t_gap: float) -> tuple[float, list, float, float]:
    """Lockstep, the simulation held at ``t_gap``: the relay holds the robot's states back for :data:`GAP` s of
    simulated time, the mpc node's statuses read (:func:`paused_statuses`) at ``t_gap + GAP_READ``; then the
    states flow again and the simulation runs on. Returns (the time read, the statuses then, the time the states
    came back, its monotonic time)."""
    relay.pause()
    t_read = pause_at(ros, setup.diagnostics, t_gap + GAP_READ, exact=True)  # (the pause moves on: the walk to it)
    during = paused_statuses(ros, setup, MPC_STATUS)
    t_back = pause_at(ros, setup.diagnostics, t_gap + GAP, exact=True)
    relay.resume()
    wall_back = time.monotonic()
    resume(ros)
    return t_read, during, t_back, wall_back


def paused_statuses(ros: RosSession, setup: WalkSetup, name: str, count: int = 3) -> list:
    """``count`` statuses of ``name`` received while the simulation is paused (what the node says at that instant)."""
    since = time.monotonic()
    return ros.wait_for(lambda: (found := setup.diagnostics.of(name, since))[count - 1:] and found, 10.0,
                        f"{count} statuses of {name} while paused")


def turning_continuation(plan: FootstepPlan, stance: int, turn: float, steps: int) -> FootstepPlan:
    """From the stance of ``plan`` footsteps ``stance - 1`` and ``stance`` (the support foot now and the swing
    foot's landing: the robot's stance, which a new plan must start from), ``steps`` footsteps turning ``turn``
    rad each.

    Same timing (0.8 s a step), step length 0.2 m and width 0.2 m as
    :func:`walking_plan`; the last footstep closes the feet.
    """
    kept = list(plan.steps[stance - 1:stance + 1])
    support = kept[-1]
    side = 0.1 if support.foot == "left" else -0.1
    mx, my = support.x + side * math.sin(support.yaw), support.y - side * math.cos(support.yaw)  # walking line
    heading, t, foot = support.yaw, support.t, support.foot
    for k in range(1, steps + 1):
        foot = "right" if foot == "left" else "left"
        t += 0.8
        if k < steps:
            heading += turn
            mx, my = mx + 0.2 * math.cos(heading), my + 0.2 * math.sin(heading)
        s = 0.1 if foot == "left" else -0.1
        kept.append(Footstep(foot, mx - s * math.sin(heading), my + s * math.cos(heading), heading, t))
    return FootstepPlan(tuple(kept))


def finish(ros: RosSession, setup: WalkSetup, absolute: FootstepPlan, title: str) -> dict:
    """Wait until 3 s (simulated) after the last touchdown; the walk's figures (printed)."""
    t_end = absolute.last_touchdown + 3.0
    wait_until_ros_time(ros, t_end)
    figures = walk_figures(setup, absolute, absolute.steps[0].t, t_end, PERIOD)
    figures["plan_status_end"] = setup.diagnostics.latest(MPC_STATUS).value("plan_status")
    print(format_figures(title, figures))
    return figures


def offline_fallbacks(plan: FootstepPlan, starved: tuple[float, float], push: tuple[float, tuple[float, float]]
                      ) -> dict[float, tuple[str, bool]]:
    """The ticks that need the QP with one solver iteration, for ``plan`` walked offline: tick time (s) →
    (solution source, whether it is a fallback).

    The walk of the topic-level test: the core's controller every control
    period from the exact state of a LIPM robot with the same model, the
    jerk held from the tick's time; :data:`STARVED_SOLVER` from the tick
    after ``starved[0]`` (a parameter applies at the next tick) to
    ``starved[1]``; ``push`` = (time, CoM velocity change) added to the state
    of the tick at that time.
    """
    fed = dataclasses.replace(DEFAULTS, solver_time_budget=LOCKSTEP_BUDGET)  # the node's, in lockstep
    controller = WalkingController(fed)
    controller.set_plan(plan)
    starved_settings = dataclasses.replace(fed, **STARVED_SOLVER)
    model = LipmModel(DEFAULTS.com_height, DEFAULTS.gravity)
    state = np.zeros((3, 2))  # the fake robot's initial CoM: the middle of the initial stance
    found, t, k = {}, plan.steps[0].t - 0.5, 0
    while t < starved[1]:
        if starved[0] < t - 1e-9 and controller.settings != starved_settings:
            controller.update_settings(starved_settings)
        if abs(t - push[0]) < 1e-9:
            state[1] += push[1]
        solution = controller.step(t, state[0].copy(), state[1].copy(), model.zmp(state))
        if solution.source != "unconstrained" and starved[0] + 2 * PERIOD < t < starved[1] - PERIOD:
            found[round(t, 6)] = (solution.source, solution.fallback)
        state = integrate(state, solution.jerk, PERIOD)
        k += 1
        t = plan.steps[0].t - 0.5 + k * PERIOD
    return found


def middles_of_runs(times: list[float], shortest: int = 5) -> list[float]:
    """The middle time of each run of at least ``shortest`` consecutive ticks in ``times`` (s)."""
    runs, current = [], []
    for t in times:
        if current and t - current[-1] > 1.5 * PERIOD:
            runs.append(current)
            current = []
        current.append(t)
    if current:
        runs.append(current)
    return [run[len(run) // 2] for run in runs if len(run) >= shortest]


# --------------------------------------------------------------------- tests
def test_state_stream_stops_for_half_a_second_mid_walk(ros):
    """Open loop on the node's own prediction through the gap: the walk goes on as if nothing happened."""
    relay = StateRelay(ros)
    setup = start_nodes(ros, relay=True)
    absolute = publish_walk(ros, walking_plan(), delay=0.5, diagnostics=setup.diagnostics)
    plan_t0 = absolute.steps[0].t
    t_gap = pause_at(ros, setup.diagnostics, plan_t0 + MID_STEP_5, exact=True)
    t_read, during, t_back, wall_back = hold_states_back(ros, setup, relay, t_gap)
    print(f"state held back from plan time {t_gap - plan_t0:.3f} s to {t_back - plan_t0:.3f} s"
          f" ({relay.held} messages), node read at {t_read - plan_t0:.3f} s")
    stale = [s for s in during if s.level == ERROR and "stale" in s.message.lower()]
    resumed = wait_plan_status(ros, setup.diagnostics, lambda s: "stale" not in s.message.lower(), wall_back,
                               timeout=30.0, message="the stale state report cleared")
    print(f"during the gap: {sorted({(s.level, s.message.split(':')[0], s.value('control')) for s in during})},"
          f" e.g. {stale[-1].message if stale else None!r}; after: {resumed.level} {resumed.message!r}"
          f" control={resumed.value('control')} state_age_s={resumed.value('state_age_s')}")
    # Open loop, not zero jerk: the commands of the gap (stamped with the last state's stamp) shape the walk.
    jerks_stale = [m for m in setup.jerk.snapshot()[0] if abs(m.stamp - t_gap) < 1e-6][1:]
    figures = finish(ros, setup, absolute, "state stream stopped for 0.5 s")
    figures["violation_after_gap_m"] = true_violation(setup, t_gap)

    assert len(stale) == len(during), sorted({s.message for s in during})
    assert all("open loop" in s.message and s.value("control") == "open loop" for s in stale), \
        sorted({s.message for s in stale})
    assert min(s.number("open_loop_s") for s in stale) == pytest.approx(GAP_READ - DEFAULTS.state_timeout, abs=0.02)
    assert resumed.level != ERROR and resumed.value("control") == "closed loop"
    assert len(jerks_stale) > 0.8 * GAP / PERIOD and any(abs(m.x) + abs(m.y) > 1e-3 for m in jerks_stale), \
        f"{len(jerks_stale)} commands while the state was held back, or all zero"
    assert not any("stopped" in s.message for s in setup.diagnostics.of(MPC_STATUS)), \
        "a 0.5 s gap is within max_open_loop: the walk must not stop"
    check_walk(setup, figures, [setup.mpc, setup.robot])
    assert figures["robot_errors"] == 0, figures["robot_error_messages"]
    assert figures["plan_status_end"] == "finished"


def test_fake_robot_restarted_while_standing_then_walks(ros):
    """The simulation stops with the robot's process and goes on with the new one: the walk is not disturbed."""
    setup = start_nodes(ros)
    plan = walking_plan(steps=4)
    confirm_plan_link(ros, setup.diagnostics, plan)
    stopped = pause_at(ros, setup.diagnostics, ros.node.now())  # standing in the initial stance
    t0 = stopped + 1.0
    wall = time.monotonic()
    ros.node.publish_plan(plan_message(plan, t0))
    absolute = plan.shifted(t0)
    wait_plan_status(ros, setup.diagnostics, lambda s: s.value("plan_steps") == str(len(plan)), wall, timeout=30.0)
    com = position_xy(setup.com.last())
    old_robot = setup.robot
    t_restart = time.monotonic()
    setup.robot = restart_process(ros, old_robot, {
        "lockstep": True, "use_sim_time": True, "lockstep_period": PERIOD, "lockstep_start": stopped + PERIOD,
        "initial_com_x": float(com[0]), "initial_com_y": float(com[1])})
    assert old_robot.returncode == 0, old_robot.tail()
    ros.wait_for(lambda: any(s.hardware_id == "/fake_robot" and s.value("feet_in_contact") == "left,right"
                             for s in setup.diagnostics.of(ROBOT_STATUS, t_restart)), 30.0,
                 "the new fake robot's feet put down by the mpc node's walking_trajectory")
    resume(ros)
    ros.wait_for(lambda: ros.node.now() > stopped + 0.5, 60.0, "the new robot's simulation running")
    back = [s for s in setup.diagnostics.of(MPC_STATUS, t_restart) if s.stamp > stopped + 0.2]
    print(f"robot restarted at plan time {stopped - t0:+.2f} s in {time.monotonic() - t_restart:.2f} s (wall);"
          f" mpc after it: {sorted({(s.level, s.message) for s in back})}")
    figures = finish(ros, setup, absolute, "fake robot restarted before the walk")
    mpc_errors = [s for s in setup.diagnostics.of(MPC_STATUS) if s.level == ERROR and s.stamp > absolute.steps[0].t - 1]
    assert not mpc_errors, sorted({s.message for s in mpc_errors})  # simulated time stood still meanwhile
    check_walk(setup, figures, [setup.mpc, setup.robot])
    assert figures["robot_errors"] == 0, figures["robot_error_messages"]
    assert figures["plan_status_end"] == "finished"


def test_mpc_killed_and_restarted_mid_walk_resumes_on_the_latched_plan(ros):
    setup = start_nodes(ros)
    plan = walking_plan()
    confirm_plan_link(ros, setup.diagnostics, plan)
    t0 = ros.node.now() + 0.5
    ros.node.publish_plan(plan_message(plan, t0))  # latched by the test's publisher
    absolute = plan.shifted(t0)
    sim_kill = pause_at(ros, setup.diagnostics, t0 + MID_STEP_5)
    t_kill = time.monotonic()
    old_endpoints = endpoints(ros)
    setup.mpc = restart_process(ros, setup.mpc, {"use_sim_time": True}, kill=True)
    # The new node: the latched plan, held until its first state (none while the simulation is paused: the
    # robot's state of this instant was answered by the killed node), and the robot's clock (sent again).
    status = wait_plan_status(ros, setup.diagnostics,
                              lambda s: s.hardware_id == f"/{MPC_NAME}"
                              and s.value("plan_status") == f"pending: {len(plan)} footsteps, admitted at the first state",
                              t_kill, timeout=30.0, message="the new mpc node holds the latched plan")
    # The killed node's endpoints linger in the graph (its lease has not expired): wait for the new ones.
    ros.wait_for(lambda: all(endpoints(ros)[k] - old_endpoints[k] for k in old_endpoints), 30.0,
                 "the new node's jerk_command publisher and com_state subscription")
    print(f"mpc node restarted in {time.monotonic() - t_kill:.2f} s with the simulation paused at plan time"
          f" {sim_kill - t0:.3f} s: {status.level} {status.message!r} plan_status={status.value('plan_status')}")
    jerks_before = len(setup.jerk)
    wall_resume = time.monotonic()
    resume(ros)
    ros.wait_for(lambda: len(setup.jerk) > jerks_before + 10, 30.0, "jerk_command from the new node")
    resumed = wait_plan_status(ros, setup.diagnostics, lambda s: s.hardware_id == f"/{MPC_NAME}" and s.level != ERROR,
                               wall_resume, timeout=30.0, message="the new node tracking")
    # At its first state the held plan is checked against the robot, which walks it already: taken as it is.
    walking = wait_plan_status(ros, setup.diagnostics, lambda s: s.hardware_id == f"/{MPC_NAME}"
                               and s.value("plan_status") == "walking", wall_resume, timeout=30.0,
                               message="the new node walks the latched plan")
    assert walking.value("plan_steps") == str(len(plan)), walking.values
    print(f"after the resume: {resumed.level} {resumed.message!r} source={resumed.value('source')}")
    figures = finish(ros, setup, absolute, "mpc node killed and restarted mid-step")
    assert figures["robot_errors"] == 0, figures["robot_error_messages"]
    check_walk(setup, figures, [setup.mpc, setup.robot])
    assert figures["plan_status_end"] == "finished"


def test_plan_replaced_mid_step_by_a_turning_one(ros):
    setup = start_nodes(ros)
    plan = walking_plan()
    absolute = publish_walk(ros, plan, delay=0.5, diagnostics=setup.diagnostics)
    # Mid single support on footstep 5 (index 6), footstep index 7 swinging: from that stance, turn TURN rad a step.
    turning = turning_continuation(absolute, stance=7, turn=TURN, steps=6)
    t_replace = pause_at(ros, setup.diagnostics, absolute.steps[0].t + MID_STEP_5)
    wall = time.monotonic()
    ros.node.publish_plan(plan_message(turning, 0.0))
    # Spliced onto the walk (plan_checks): the walked footstep before the stance is kept, then the turning plan.
    status = wait_plan_status(ros, setup.diagnostics, lambda s: s.value("plan_steps") == str(len(turning) + 1),
                              wall, timeout=30.0, message="the turning plan taken by the mpc node")
    resume(ros)
    print(f"plan replaced at plan time {t_replace - absolute.steps[0].t:.3f} s (simulation paused):"
          f" {status.level} {status.message!r}")
    figures = finish(ros, setup, turning, "plan replaced mid-step by a turning one")
    assert figures["robot_errors"] == 0, figures["robot_error_messages"]
    check_walk(setup, figures, [setup.mpc, setup.robot])
    assert figures["plan_status_end"] == "finished"
    assert turning.steps[-1].yaw == pytest.approx(5 * TURN), "the plan turned"


def test_starved_solver_falls_back_and_recovers(ros):
    """Pushed sideways, the walk needs the QP for a while: on the ticks that do, the starved solver solves or
    falls back exactly as the same walk offline does, and says which."""
    plan = walking_plan()
    t0 = plan.steps[0].t
    relative_starved = (t0 + STARVED[0], t0 + STARVED[1])
    offline = offline_fallbacks(plan, relative_starved, (t0 + MID_STEP_5, PUSH))
    assert any(fallback for _, fallback in offline.values()), "one iteration never falls back: not starved"
    needed = middles_of_runs(sorted(t for t, (_, fallback) in offline.items() if fallback), shortest=1)
    needed = [needed[round(k * (len(needed) - 1) / (READS - 1))] for k in range(READS)] if len(needed) > READS else needed
    setup = start_nodes(ros)
    client = ros.node.parameter_client()
    absolute = publish_walk(ros, plan, delay=0.5, diagnostics=setup.diagnostics)
    shift = absolute.steps[0].t - plan.steps[0].t
    t_starve = pause_at(ros, setup.diagnostics, absolute.steps[0].t + STARVED[0])
    for name, value in STARVED_SOLVER.items():
        result = client.set(name, value)
        assert result.successful, result.reason
    ros.node.publish_push(*PUSH, at=absolute.steps[0].t + MID_STEP_5)
    ros.wait_for(lambda: "pushed" in setup.robot.output(), 30.0, "the robot got the push (for its stamp)")
    read = []
    for t in needed:  # the simulation paused on each tick that needs the QP: what the node says there
        at = pause_at(ros, setup.diagnostics, t + shift, exact=True)
        read.append((round(at - absolute.steps[0].t, 3), paused_statuses(ros, setup, MPC_STATUS)[-1], t))
    pause_at(ros, setup.diagnostics, absolute.steps[0].t + STARVED[1])
    fed = {"solver_max_iterations": DEFAULTS.solver_max_iterations}
    for name, value in fed.items():
        result = client.set(name, value)
        assert result.successful, result.reason
    assert client.get(list(fed)) == fed
    t_fed = ros.node.now()
    resume(ros)
    figures = finish(ros, setup, absolute, f"solver starved (1 iteration) from {t_starve - absolute.steps[0].t:.2f}"
                                           f" s to {t_fed - absolute.steps[0].t:.2f} s, pushed by {PUSH} m/s at"
                                           f" {MID_STEP_5} s")
    starved = statuses_stamped(setup, MPC_STATUS, t_starve + 2 * PERIOD, t_fed - PERIOD)
    after = statuses_stamped(setup, MPC_STATUS, t_fed + 2 * PERIOD, math.inf)
    print(f"paused on {[(t, s.value('fallback'), s.value('source'), s.value('iterations')) for t, s, _ in read]};"
          f" starved: iterations {sorted({s.value('iterations') for s in starved})};"
          f" after: sources {sorted({s.value('source') for s in after})}")
    for at, status, t in read:  # the node falls back where the offline walk does (which fallback wins is a
        _, fallback = offline[round(t, 6)]  # near tie of costs that rounding may flip)
        assert status.value("fallback") == ("true" if fallback else "false"), at
        assert status.value("source").startswith("fallback:"), (at, status.value("source"))
        assert status.level == WARN and "fallback" in status.message.lower(), (at, status.message)
    assert {s.value("iterations") for s in starved} <= {"0", "1", "2"}  # ProxQP may overrun its cap by one
    assert not [s for s in after if s.value("fallback") == "true"], "fallbacks after the budget came back"
    assert not [s for s in setup.diagnostics.of(MPC_STATUS) if s.level == ERROR and s.stamp >= absolute.steps[0].t]
    # One QP iteration per tick cannot solve the pushed-out ticks: the fallbacks
    # (the iterate, the shifted plan) keep the robot up but not always within
    # 1 mm: bounded, not exact.
    check_walk(setup, figures, [setup.mpc, setup.robot], zmp_tolerance=STARVED_ZMP_TOLERANCE)
    assert figures["plan_status_end"] == "finished"


#: The plan of the mpc node's stall: the wall-clock walk's, 11 steps turning 0.15 rad each (13 footsteps).
STALL_PLAN = walking_plan(steps=11, turn_per_step=0.15)
#: How long the mpc node's process is stopped, in s of simulated time; the footstep whose swing it stops in.
STALL, STALL_FOOTSTEP = 1.5, 2
#: The robot's lockstep_timeout while the mpc node is stopped (wall-clock s): it steps on at once, every poll.
FREE_RUN = 0.001


@pytest.mark.parametrize("phase", [0.1, 0.5, 0.9])
def test_mpc_node_stalled_mid_swing_ends_standing(ros, phase):
    """The mpc node's process stopped (SIGSTOP) for 1.5 s of simulated time at ``phase`` of a swing, the robot
    going on meanwhile without commands (its own balance), then continued (SIGCONT): the node sees the stall,
    cuts the walk and takes the rest up; the robot never falls, the walk ends on the plan's last stance."""
    setup = start_nodes(ros)
    absolute = publish_walk(ros, STALL_PLAN, delay=0.5, diagnostics=setup.diagnostics)
    lift_off = absolute.steps[STALL_FOOTSTEP - 1].t + DEFAULTS.double_support_duration
    touchdown = absolute.steps[STALL_FOOTSTEP].t
    t_stall = pause_at(ros, setup.diagnostics, lift_off + phase * (touchdown - lift_off), exact=True)
    # The node has answered the state of this instant (its command is the last the robot gets) before it stops.
    ros.wait_for(lambda: any(abs(m.stamp - t_stall) < 1e-6 for m in setup.jerk.snapshot()[0]), 30.0,
                 "the command answering the state of the stall's instant")
    robot, patience = robot_client(ros), FakeRobotSettings().lockstep_timeout
    os.kill(setup.mpc.pid, signal.SIGSTOP)
    try:
        assert robot.set("lockstep_timeout", FREE_RUN).successful
        t_back = pause_at(ros, setup.diagnostics, t_stall + STALL, exact=True)
        assert robot.set("lockstep_timeout", patience).successful
    finally:
        os.kill(setup.mpc.pid, signal.SIGCONT)
    wall_back = time.monotonic()
    # The continued node commands nothing on the state the simulation holds at (measured at the stall's end, in
    # the backlog it takes first; "no state measured since the node's stall"): the robot takes that one step
    # without its command (after lockstep_timeout), and the node commands from the next state on.
    resume(ros)
    stall = wait_plan_status(ros, setup.diagnostics, lambda s: s.stamp >= t_back and s.level != 0 and
                             int(s.value("tick_stalls", "0")) > 0, wall_back, timeout=30.0,
                             message="the mpc node reports its stall")
    print(f"stalled at plan time {t_stall - absolute.steps[0].t:.3f} s ({phase} of footstep {STALL_FOOTSTEP}'s"
          f" swing) to {t_back - absolute.steps[0].t:.3f} s: {stall.level} {stall.message!r}")
    rest = absolute.shifted(STALL + 1.0)  # the cut walk's rest is taken up shifted (by about the stall)
    figures = finish(ros, setup, rest, f"mpc node stalled {STALL} s at {phase} of a swing")
    figures["violation_after_stall_m"] = true_violation(setup, t_stall)
    check_walk(setup, figures, [setup.mpc, setup.robot])
    assert figures["plan_status_end"] == "finished", figures["plan_status_end"]
