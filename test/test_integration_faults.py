"""Faults at topic level: the nodes as processes, the world misbehaving around them.

Each test walks a plan with the fake robot and the mpc node (separate
processes, private ROS domain) and breaks something mid-walk:

* the state stream stops for 0.5 s and resumes (the robot's ``com_state`` and
  ``zmp_measured`` reach the mpc node through a relay in the test, which holds
  them back): the node goes on open loop on its own prediction and says so;
* the fake robot is restarted (SIGTERM, a new process) while the robot stands
  in the plan's initial stance, before it walks;
* the mpc node is killed (SIGKILL) mid-step and started again: the plan is
  latched (transient local) so the new node gets it without a republish and
  resumes from the measured state. A new Python process needs 1-3 s before
  it commands anything, and the fake robot holds the last jerk meanwhile
  (any LIPM falls in a fraction of that), so this test runs on a simulated
  clock (``use_sim_time``, ``/clock`` from the test) that is held while the
  node restarts, as a paused simulator would be;
* the plan is replaced mid-step by one that turns;
* the solver is starved (``solver_max_iterations`` = 1 through the
  parameter service) for 4 s of a sideways walk, whose outward steps need
  the QP, then given its budget back.

For each: no node exits, every ``jerk_command`` is finite, the diagnostics
say what happened, and the walk completes (CoM within 2 cm of the final
stance, true ZMP never more than 1 mm outside the true support polygon)
where it can. The figures are printed (``pytest -s``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from ros_harness import (
    ERROR,
    MPC_MODULE,
    MPC_NAME,
    MPC_STATUS,
    OK,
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
    plan_message,
    publish_walk,
    set_stamp,
    wait_nodes_ready,
    wait_plan_status,
    wait_until_ros_time,
    walk_figures,
)

from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, walking_plan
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
#: Plan times (s) between which the solver is starved in the lateral walk.
STARVED = (3.0, 7.0)
#: Heading change per footstep of the plan that replaces the straight one mid-step, in rad.
TURN = 0.15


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


class SimClock:
    """``/clock`` from the test: simulated time that follows the wall clock in ``step`` s, or is held.

    While held it keeps publishing the same time, so a node started meanwhile
    has a clock (its time does not move, so its timers do not fire). Sim time
    never runs ahead of the wall clock: after a stall of the publishing
    thread it resumes without a burst.
    """

    def __init__(self, ros: RosSession, start: float = 100.0, step: float = 0.002) -> None:
        self._publisher = ros.node.node.create_publisher(Clock, "/clock", 10)
        self._step = step
        self._time = start
        self._held = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="sim-clock", daemon=True)
        self._thread.start()

    @property
    def time(self) -> float:
        with self._lock:
            return self._time

    def _run(self) -> None:
        msg = Clock()
        deadline = time.monotonic()
        while not self._stop.is_set():
            deadline += self._step
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -10 * self._step:
                deadline = time.monotonic()  # stalled: no catching up
            with self._lock:
                if not self._held.is_set():
                    self._time += self._step
                now = self._time
            set_stamp(msg.clock, now)
            self._publisher.publish(msg)

    def hold(self) -> None:
        self._held.set()

    def step(self, dt: float) -> float:
        """While held: move the time by ``dt`` s at once (the nodes' timers due in it fire); the new time."""
        with self._lock:
            self._time += dt
            return self._time

    def release(self) -> None:
        self._held.clear()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def start_nodes(ros: RosSession, mpc_params=None, robot_params=None, robot_args=(), relay: bool = False,
                timeout: float = 20.0) -> WalkSetup:
    """Recorders, then the fake robot and the mpc node; returns once both publish and see the plan topic."""
    node = ros.node
    setup = WalkSetup(mpc=None, robot=None, jerk=node.record_jerk(), com=node.record_com_state(),  # type: ignore
                      true_zmp=node.record_true_zmp(), diagnostics=node.record_diagnostics())
    setup.robot = ros.start_fake_robot(robot_params, list(robot_args) + (RELAYED if relay else []))
    setup.mpc = ros.start_mpc(mpc_params)
    wait_nodes_ready(ros, setup, timeout)
    return setup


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


def statuses_between(setup: WalkSetup, name: str, t_from: float, t_to: float) -> list:
    return [s for s in setup.diagnostics.of(name, t_from) if s.receipt <= t_to]


def turning_continuation(plan: FootstepPlan, stance: int, turn: float, steps: int) -> FootstepPlan:
    """``plan`` up to footstep ``stance`` (the support foot now), then ``steps`` footsteps turning ``turn`` rad each.

    Same timing (0.8 s a step), step length 0.2 m and width 0.2 m as
    :func:`walking_plan`; the last footstep closes the feet.
    """
    kept = list(plan.steps[:stance + 1])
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


def finish(ros: RosSession, setup: WalkSetup, absolute: FootstepPlan, t_start: float, title: str,
           wait=None) -> dict:
    """Wait until 3 s after the last touchdown; the walk's figures (printed)."""
    (wait or (lambda t: wait_until_ros_time(ros, t)))(absolute.last_touchdown + 3.0)
    figures = walk_figures(setup, absolute, t_start, time.monotonic(), PERIOD)
    figures["plan_status_end"] = setup.diagnostics.latest(MPC_STATUS).value("plan_status")
    print(format_figures(title, figures))
    return figures


# --------------------------------------------------------------------- tests
def test_state_stream_stops_for_half_a_second_mid_walk(ros):
    """Open loop on the node's own prediction through the gap: the walk goes on as if nothing happened."""
    relay = StateRelay(ros)
    setup = start_nodes(ros, relay=True)
    absolute = publish_walk(ros, walking_plan(), delay=0.5, diagnostics=setup.diagnostics)
    t_start = time.monotonic()
    wait_until_ros_time(ros, absolute.steps[0].t + MID_STEP_5)
    t_gap, ros_gap = time.monotonic(), ros.node.now()
    relay.pause()
    ros.wait_for(lambda: time.monotonic() >= t_gap + 0.5, 2.0, "0.5 s without state")
    relay.resume()
    t_back = time.monotonic()
    print(f"state held back for {t_back - t_gap:.3f} s ({relay.held} messages) from plan time "
          f"{ros_gap - absolute.steps[0].t:.3f} s")
    during = statuses_between(setup, MPC_STATUS, t_gap + DEFAULTS.state_timeout + 0.15, t_back)
    stale = [s for s in during if s.level == ERROR and "stale" in s.message.lower()]
    resumed = wait_plan_status(ros, setup.diagnostics, lambda s: "stale" not in s.message.lower(), t_back + 0.05,
                               timeout=2.0, message="the stale state report cleared")
    print(f"during the gap: {sorted({(s.level, s.message.split(':')[0], s.value('control')) for s in during})},"
          f" e.g. {stale[-1].message if stale else None!r}; after: {resumed.level} {resumed.message!r}"
          f" control={resumed.value('control')} state_age_s={resumed.value('state_age_s')}")
    # Open loop, not zero jerk: the commands received while the state was stale go on shaping the walk.
    jerks_stale = setup.jerk.since(t_gap + DEFAULTS.state_timeout + 0.05)[:int(0.3 / PERIOD)]
    figures = finish(ros, setup, absolute, t_start, "state stream stopped for 0.5 s")
    figures["violation_after_gap_m"] = true_violation(setup, ros_gap)

    assert stale, "no ERROR 'stale state' while the state was held back"
    assert all("open loop" in s.message and s.value("control") == "open loop" for s in stale), \
        sorted({s.message for s in stale})
    assert max(s.number("open_loop_s") for s in stale) > 0.2
    assert resumed.level != ERROR and resumed.value("control") == "closed loop"
    assert len(jerks_stale) > 10 and any(abs(m.x) + abs(m.y) > 1e-3 for m in jerks_stale), \
        "no non-zero command while the state was stale"
    assert not any("stopped" in s.message for s in setup.diagnostics.of(MPC_STATUS, t_start)), \
        "a 0.5 s gap is within max_open_loop: the walk must not stop"
    check_walk(setup, figures, [setup.mpc, setup.robot])
    assert figures["robot_errors"] == 0, figures["robot_error_messages"]
    assert figures["plan_status_end"] == "finished"


def test_fake_robot_restarted_while_standing_then_walks(ros):
    setup = start_nodes(ros)
    plan = walking_plan(steps=4)
    confirm_plan_link(ros, setup.diagnostics, plan)
    # The walk starts 12 s from now: the robot restarts in its initial stance (a restart took 2.8-5.4 s here).
    t0 = ros.node.now() + 12.0
    ros.node.publish_plan(plan_message(plan, t0))
    absolute = plan.shifted(t0)
    t_start = time.monotonic()
    wait_plan_status(ros, setup.diagnostics, lambda s: s.value("plan_steps") == str(len(plan)), t_start)
    old_robot = setup.robot
    t_restart = time.monotonic()
    setup.robot = restart_process(ros, old_robot)
    assert old_robot.returncode == 0, old_robot.tail()
    stale = wait_plan_status(ros, setup.diagnostics, lambda s: s.level == ERROR and "stale" in s.message.lower(),
                             t_restart, timeout=5.0, message="ERROR stale state while the robot is down")
    back = wait_plan_status(ros, setup.diagnostics, lambda s: s.level != ERROR, stale.receipt, timeout=20.0,
                            message="the mpc node tracking again")
    ros.wait_for(lambda: any(s.message != "no plan" for s in setup.diagnostics.of(ROBOT_STATUS, t_restart)), 10.0,
                 "the new fake robot got the latched plan")
    print(f"robot down {back.receipt - t_restart:.2f} s: mpc said {stale.message!r}, then {back.level} "
          f"{back.message!r}; plan time at recovery {ros.node.now() - t0:+.2f} s")
    assert ros.node.now() < t0, "the restart took longer than the initial stance: test timing broken"
    figures = finish(ros, setup, absolute, t_start, "fake robot restarted before the walk")
    check_walk(setup, figures, [setup.mpc, setup.robot])
    assert figures["plan_status_end"] == "finished"


def test_mpc_killed_and_restarted_mid_walk_resumes_on_the_latched_plan(ros):
    clock = SimClock(ros)
    sim = {"use_sim_time": True}
    try:
        setup = start_nodes(ros, mpc_params=sim, robot_params=sim)
        plan = walking_plan()
        confirm_plan_link(ros, setup.diagnostics, plan)
        t0 = clock.time + 0.5
        ros.node.publish_plan(plan_message(plan, t0))  # latched by the test's publisher
        absolute = plan.shifted(t0)
        t_start = time.monotonic()

        def wait_sim(t: float) -> None:
            ros.wait_for(lambda: clock.time >= t, max(t - clock.time, 0.0) * 3 + 30.0, f"sim time {t:.2f}")

        wait_sim(t0 + MID_STEP_5)
        clock.hold()
        t_kill, sim_kill = time.monotonic(), clock.time
        old_endpoints = endpoints(ros)
        setup.mpc = restart_process(ros, setup.mpc, sim, kill=True)
        # The new node: latched plan, then its first (stale: the clock is held) status.
        status = wait_plan_status(ros, setup.diagnostics,
                                  lambda s: s.hardware_id == MPC_NAME and s.value("plan_steps") == str(len(plan)),
                                  t_kill, timeout=20.0, message="the new mpc node reports the latched plan")
        # The killed node's endpoints linger in the graph (its lease has not expired): wait for the new ones.
        ros.wait_for(lambda: all(endpoints(ros)[k] - old_endpoints[k] for k in old_endpoints), 15.0,
                     "the new node's jerk_command publisher and com_state subscription")
        # Then step the held clock one control period at a time until the new node reports a fresh state
        # (the robot publishes one per step; a step costs the robot 10 ms on the dead node's last jerk).
        steps = 0
        while True:
            t_step = time.monotonic()
            clock.step(PERIOD)
            steps += 1
            try:
                wait_plan_status(ros, setup.diagnostics, lambda s: s.hardware_id == MPC_NAME and s.level != ERROR,
                                 t_step, timeout=0.5)
                break
            except AssertionError:
                assert steps < 20, "the new mpc node never got the robot's state"
        restart_s = time.monotonic() - t_kill
        print(f"mpc node restarted in {restart_s:.2f} s (clock held at plan time {sim_kill - t0:.3f} s, then"
              f" {steps} step(s) of {PERIOD} s): {status.level} {status.message!r}"
              f" plan_status={status.value('plan_status')}")
        jerks_before = len(setup.jerk)
        clock.release()
        t_release = time.monotonic()
        ros.wait_for(lambda: len(setup.jerk) > jerks_before + 10, 10.0, "jerk_command from the new node")
        resumed = wait_plan_status(ros, setup.diagnostics, lambda s: s.level != ERROR, t_release, timeout=5.0,
                                   message="the new node tracking")
        print(f"after the release: {resumed.level} {resumed.message!r} source={resumed.value('source')}")
        figures = finish(ros, setup, absolute, t_start, "mpc node killed and restarted mid-step", wait=wait_sim)
        assert status.value("plan_status") == "walking"
        assert figures["robot_errors"] == 0, figures["robot_error_messages"]
        check_walk(setup, figures, [setup.mpc, setup.robot])
        assert figures["plan_status_end"] == "finished"
    finally:
        clock.close()


def test_plan_replaced_mid_step_by_a_turning_one(ros):
    setup = start_nodes(ros)
    plan = walking_plan()
    absolute = publish_walk(ros, plan, delay=0.5, diagnostics=setup.diagnostics)
    t_start = time.monotonic()
    # Mid single support on footstep 5 (index 6): keep the plan up to it, then turn TURN rad a step.
    turning = turning_continuation(absolute, stance=6, turn=TURN, steps=6)
    wait_until_ros_time(ros, absolute.steps[0].t + MID_STEP_5)
    t_replace = time.monotonic()
    ros.node.publish_plan(plan_message(turning, 0.0))
    status = wait_plan_status(ros, setup.diagnostics, lambda s: s.value("plan_steps") == str(len(turning)), t_replace,
                              timeout=2.0, message="the turning plan taken")
    print(f"plan replaced at plan time {ros.node.now() - absolute.steps[0].t:.3f} s; taken after "
          f"{status.receipt - t_replace:.3f} s: {status.level} {status.message!r}")
    figures = finish(ros, setup, turning, t_start, "plan replaced mid-step by a turning one")
    assert figures["robot_errors"] == 0, figures["robot_error_messages"]
    check_walk(setup, figures, [setup.mpc, setup.robot])
    assert figures["plan_status_end"] == "finished"
    assert turning.steps[-1].yaw == pytest.approx(5 * TURN), "the plan turned"


def test_starved_solver_falls_back_and_recovers(ros):
    """The lateral walk needs the QP for about 170 ms at each outward step: 3 of them fall in the starved window."""
    setup = start_nodes(ros)
    client = ros.node.parameter_client()
    absolute = publish_walk(ros, walking_plan(step_length=0.0, lateral_step=-0.1), delay=0.5,
                            diagnostics=setup.diagnostics)
    t_start, plan_t0 = time.monotonic(), absolute.steps[0].t
    wait_until_ros_time(ros, plan_t0 + STARVED[0])
    t_starve = time.monotonic()
    result = client.set("solver_max_iterations", 1)
    assert result.successful, result.reason
    wait_until_ros_time(ros, plan_t0 + STARVED[1])
    result = client.set("solver_max_iterations", DEFAULTS.solver_max_iterations)
    assert result.successful, result.reason
    t_fed = time.monotonic()
    assert client.get(["solver_max_iterations"]) == {"solver_max_iterations": DEFAULTS.solver_max_iterations}
    figures = finish(ros, setup, absolute, t_start, f"solver starved (1 iteration) for {t_fed - t_starve:.1f} s")
    starved = statuses_between(setup, MPC_STATUS, t_starve + 0.1, t_fed)
    fallbacks = [s for s in starved if s.value("fallback") == "true"]
    after = setup.diagnostics.of(MPC_STATUS, t_fed + 0.1)
    print(f"starved: {len(fallbacks)} of {len(starved)} statuses report a fallback, iterations "
          f"{sorted({s.value('iterations') for s in starved})}, e.g. {fallbacks[0].message if fallbacks else None!r};"
          f" after: sources {sorted({s.value('source') for s in after})}")
    assert fallbacks, "no fallback reported while starved"
    assert all(s.level == WARN and "fallback" in s.message.lower() for s in fallbacks)
    assert {s.value("iterations") for s in starved} <= {"0", "1", "2"}  # ProxQP may overrun its cap by one
    assert not [s for s in after if s.value("fallback") == "true"], "fallbacks after the budget came back"
    assert not [s for s in setup.diagnostics.of(MPC_STATUS, t_start) if s.level == ERROR]
    # One QP iteration per tick cannot solve the pushed-out ticks: the fallbacks
    # (the iterate, the shifted plan) keep the robot up but not always within
    # 1 mm (1.6-3.9 mm measured at topic level, 8.6 mm offline with a two-tick
    # measurement delay): bounded, not exact.
    check_walk(setup, figures, [setup.mpc, setup.robot], zmp_tolerance=STARVED_ZMP_TOLERANCE)
    assert figures["plan_status_end"] == "finished"
