"""The G1 body at topic level (issue 23): ``humanoid_sim_node`` and the mpc node as processes, in lockstep.

The humanoid node owns ``/clock`` as the fake robot does (a step once the mpc node answered its state), so
what happens does not depend on the machine's load. Judged from the body's truth: its ``true_feet`` (the real
soles in MuJoCo) against the ``adapted_footstep_plan`` the mpc node walks, its status (``fell``), its
``whole_body_com``.

* A G1 walk of three steps (the start of ``config/plans/g1/straight.yaml``, closed beside): 0 falls, every
  footstep landed within 2 cm, the CoM at rest over the final stance.
* A push at mid single support with ``step_adjustment`` on: a footstep moves, the body does not fall.
* The mpc node stopped mid-walk and started again: the body balances on its own meanwhile (holds its posture),
  never falls, and stands at the end.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray, Vector3Stamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from ros_harness import (
    ERROR,
    MPC_STATUS,
    SIM_TIMEOUT_FACTOR,
    SIM_TIMEOUT_MARGIN,
    PLAN_QOS,
    RECORD_QOS,
    WORLD,
    RosSession,
    publish_walk,
    stamp_seconds,
    wait_for_sim_clock,
    wait_until_ros_time,
)

from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, load_plan
from lipm_mpc_ros.ros.messages import path_to_plan

pytestmark = pytest.mark.ros

MODULE = "lipm_mpc_ros.ros.humanoid_sim_node"
NAME = "humanoid_sim"
STATUS = "/humanoid_sim: balance"
STRAIGHT = Path(__file__).resolve().parents[1] / "config" / "plans" / "g1" / "straight.yaml"
#: Double support after each touchdown (s): a footstep's landing is judged at its end, as offline.
DOUBLE_SUPPORT = 0.1


def g1_parameters() -> dict:
    from lipm_mpc_ros.ros.humanoid_sim_node import mpc_parameters

    return mpc_parameters("g1")


def short_plan() -> FootstepPlan:
    """Three steps of 0.15 m (G1's straight plan) and the last one closing beside: 0.8 s per step."""
    steps = load_plan(STRAIGHT).steps
    return FootstepPlan((*steps[:4], Footstep("right", 0.3, -0.1, 0.0, steps[3].t + 0.8)))


class HumanoidWalk:
    """The nodes of one walk and what the test records."""

    def __init__(self, ros: RosSession, mpc_params: dict | None = None, robot_params: dict | None = None) -> None:
        node = ros.node
        self.ros = ros
        self.diagnostics = node.record_diagnostics()
        self.feet = FeetRecorder(ros)
        self.com = node.record("whole_body_com", Odometry)
        self.jerk = node.record_jerk()
        self.adapted = node.record("adapted_footstep_plan", PathMsg, PLAN_QOS)
        self._client = None
        node.use_sim_time()
        self.mpc_params = {**g1_parameters(), "use_sim_time": True, "solver_time_budget": 1.0, **(mpc_params or {})}
        self.robot = ros.start_node(MODULE, NAME, {"use_sim_time": True, **(robot_params or {})})
        self.mpc = ros.start_mpc(self.mpc_params)
        self.wait_ready()

    def wait_ready(self, timeout: float = 60.0) -> None:
        ros, since = self.ros, time.monotonic()
        ros.wait_for(lambda: self.diagnostics.of(STATUS) and self.diagnostics.of(MPC_STATUS, since), timeout,
                     "diagnostics of both nodes")
        ros.wait_for(lambda: len(self.jerk) > 0, timeout, "a jerk_command")
        wait_for_sim_clock(ros, timeout)
        ros.node.wait_for_subscribers(ros.node.plan_publisher, 1, timeout, processes=ros.processes)

    def walk(self, plan: FootstepPlan, delay: float = 1.0) -> FootstepPlan:
        return publish_walk(self.ros, plan, delay, diagnostics=self.diagnostics, robot=False)

    def walk_pushed(self, plan: FootstepPlan, push: tuple[float, float], at: float) -> FootstepPlan:
        """Walk ``plan`` (times relative) pushed by ``push`` (whole-body velocity change, m/s) ``at`` s after its
        start, until 1.5 s after its last touchdown; the absolute plan."""
        ros = self.ros
        push_publisher = ros.node.publisher("push", Vector3Stamped)
        ros.node.wait_for_subscribers(push_publisher, 1, 30.0, processes=ros.processes)
        absolute = self.walk(plan)
        t0 = absolute.steps[0].t
        self.pause_at(t0 + at - 0.3)
        ros.node.publish_push(*push, at=t0 + at)
        ros.wait_for(lambda: "pushed" in self.robot.output(), 30.0, "the body got the push")
        self.resume()
        wait_until_ros_time(ros, absolute.last_touchdown + 1.5)
        return absolute

    def pause_at(self, t: float) -> float:
        """Hold the simulation once its time reaches ``t`` (s); the time it holds at."""
        self._set("lockstep_pause_at", float(t))
        since = time.monotonic()
        status = self.ros.wait_for(
            lambda: next((s for s in self.diagnostics.of(STATUS, since) if s.value("clock") == "lockstep paused"
                          and float(s.value("sim_time_s")) >= t - 1e-6), None),
            max(t - self.ros.node.now(), 0.0) * SIM_TIMEOUT_FACTOR + SIM_TIMEOUT_MARGIN, f"paused at {t:.2f} s")
        return float(status.value("sim_time_s"))

    def resume(self) -> None:
        self._set("lockstep_pause_at", 0.0)

    def _set(self, name: str, value) -> None:
        if self._client is None:
            self._client = self.ros.node.parameter_client(NAME, timeout=30.0)
        result = self._client.set(name, value)
        assert result.successful, result.reason

    def statuses(self):
        return self.diagnostics.of(STATUS)

    def errors(self) -> list[str]:
        return [s.message for s in self.statuses() if s.level == ERROR]

    def walked_plan(self, steps: int) -> FootstepPlan:
        plans = [path_to_plan(m, WORLD, "left", "right", 1000) for m in self.adapted.snapshot()[0]]
        plans = [p for p in plans if p is not None and len(p) == steps]
        assert plans, "no adapted_footstep_plan of the walk"
        return plans[-1]

    def landing_errors(self, plan: FootstepPlan) -> list[float]:
        """Each footstep after the initial stance: distance (m) of the real sole, at the end of its double support,
        from the footstep (adapted plan), from the ``true_feet`` stream."""
        rows = self.feet.array()
        assert len(rows), "no true_feet received"
        errors = []
        for step in plan.steps[2:]:
            k = int(np.argmin(np.abs(rows[:, 0] - (step.t + DOUBLE_SUPPORT))))
            assert abs(rows[k, 0] - (step.t + DOUBLE_SUPPORT)) < 0.011, "no true_feet sample at the landing"
            column = 1 if step.foot == "left" else 3
            errors.append(float(np.hypot(rows[k, column] - step.x, rows[k, column + 1] - step.y)))
        return errors


class FeetRecorder:
    """``true_feet`` as rows (stamp, left x, left y, right x, right y), kept compact."""

    def __init__(self, ros: RosSession) -> None:
        self.rows: list[tuple[float, float, float, float, float]] = []
        self._lock = threading.Lock()
        ros.node.node.create_subscription(PoseArray, "true_feet", self.callback, RECORD_QOS)

    def callback(self, msg: PoseArray) -> None:
        left, right = (p.position for p in msg.poses)
        with self._lock:
            self.rows.append((stamp_seconds(msg.header.stamp), left.x, left.y, right.x, right.y))

    def array(self) -> np.ndarray:
        with self._lock:
            return np.array(self.rows).reshape(-1, 5)


def test_g1_walks_three_steps_through_the_nodes(ros):
    walk = HumanoidWalk(ros)
    absolute = walk.walk(short_plan())
    wait_until_ros_time(ros, absolute.last_touchdown + 1.5)
    status = walk.statuses()[-1]
    walked = walk.walked_plan(len(absolute))
    errors = walk.landing_errors(walked)
    com = walk.com.last()
    final = np.array([com.x, com.y])
    print(f"[G1 through the nodes] landings {np.round(errors, 4).tolist()} m, status {status.message!r},"
          f" steps_landed {status.value('steps_landed')}, max_landing_error_m {status.value('max_landing_error_m')},"
          f" min_cop_margin_m {status.value('min_cop_margin_m')}, final CoM {final.round(4).tolist()}")
    assert walk.robot.alive() and walk.mpc.alive()
    assert not walk.errors(), walk.errors()[:3]
    assert status.value("fell") == "false"
    assert len(errors) == 3 and max(errors) < 0.02, errors
    assert int(status.value("steps_landed")) == 3 and float(status.value("max_landing_error_m")) < 0.02
    assert np.linalg.norm(final - walked.final_stance_center) < 0.02, final
    assert abs(com.z - 0.66) < 0.05  # standing at its CoM height
    # The figures of the same plan walked offline, within 10 %.
    offline = offline_walk(short_plan())
    margin, offline_margin = float(status.value("min_cop_margin_m")), float(np.nanmin(offline.cop_margin))
    print(f"[G1 offline] landings {[round(x.error, 4) for x in offline.landings]} m, min CoP margin"
          f" {offline_margin:.5f} m (through the nodes {margin:.5f} m)")
    assert offline.steps_walked == 3 and not offline.fell
    assert abs(margin - offline_margin) <= 0.1 * offline_margin


def offline_walk(plan: FootstepPlan, pushes=(), **values):
    """The same plan walked offline (:func:`~lipm_mpc_ros.body.walk.walk_body`), plan times relative."""
    from lipm_mpc_ros.body.preset import load_preset
    from lipm_mpc_ros.body.walk import walk_body

    preset = load_preset("g1")
    settings = preset.controller_settings(values={"solver_time_budget": 1.0, **values})
    return walk_body(plan, preset, settings, pushes=pushes, duration=plan.last_touchdown - plan.steps[0].t + 1.5)


#: The push: whole-body velocity change (m/s) towards the swinging left foot, early in its single support (s
#: after the plan's start): offline, the fixed footsteps fall and stepping catches it (checked in the test).
#: With the G1 planned on the CoP region its ankles can hold (config/robots/g1.yaml), stepping catches lateral
#: pushes only a little beyond the fixed footsteps' limit: at 2.25 s, 0.19 m/s fell through the nodes.
PUSH, PUSH_TIME = (0.0, 0.2), 2.1


def test_g1_pushed_at_mid_single_support_is_caught_by_stepping(ros):
    from lipm_mpc_ros.simulation import Push

    relative = short_plan()
    fixed = offline_walk(relative, [Push(PUSH_TIME, *PUSH)])
    assert fixed.fell, "the push must be beyond the fixed footsteps (offline)"
    assert not offline_walk(relative, [Push(PUSH_TIME, *PUSH)], step_adjustment=True).fell, "offline, stepping"
    walk = HumanoidWalk(ros, {"step_adjustment": True})
    absolute = walk.walk_pushed(relative, PUSH, PUSH_TIME)
    status = walk.statuses()[-1]
    walked = walk.walked_plan(len(absolute))
    moved = max(float(np.linalg.norm(a.position - p.position)) for a, p in zip(walked.steps, absolute.steps))
    errors = walk.landing_errors(walked)
    print(f"[G1 pushed {PUSH} m/s at {PUSH_TIME} s, stepping] footstep moved {moved:.4f} m, landings"
          f" {np.round(errors, 4).tolist()} m, status {status.message!r}; offline fixed footsteps fell at"
          f" {fixed.fell_at:.2f} s")
    assert walk.robot.alive() and walk.mpc.alive()
    assert not walk.errors(), walk.errors()[:3]
    assert moved > 0.01, moved
    assert max(errors) < 0.02, errors


#: A forward push at mid single support (whole-body velocity change, m/s; s after the plan's start) that the
#: MPC's stepping catches only with the DCM handover (offline: with it the swinging footstep goes from 0.30 to
#: 0.45 m and the body walks on; without, it moves 15 mm and the body falls).
FORWARD_PUSH, FORWARD_PUSH_TIME = (0.5, 0.0), 2.25


def test_g1_pushed_forward_the_mpc_node_hands_the_dcm_error_over_and_steps(ros):
    from lipm_mpc_ros.simulation import Push

    relative = short_plan()
    assert offline_walk(relative, [Push(FORWARD_PUSH_TIME, *FORWARD_PUSH)], step_adjustment=True,
                        dcm_handover=0.0, weight_footstep=20.0).fell, "offline, without the handover (and with" \
        " session 10's weight_footstep: at the preset's 0.1 the stepping QP catches this push without it)"
    walk = HumanoidWalk(ros, {"step_adjustment": True})
    assert walk.mpc_params["dcm_handover"] == 1.0  # G1's preset
    absolute = walk.walk_pushed(relative, FORWARD_PUSH, FORWARD_PUSH_TIME)
    status = walk.statuses()[-1]
    mpc_status = walk.diagnostics.latest(MPC_STATUS)
    walked = walk.walked_plan(len(absolute))
    errors = walk.landing_errors(walked)
    moved = walked.steps[3].x - absolute.steps[3].x
    print(f"[G1 pushed {FORWARD_PUSH} m/s at {FORWARD_PUSH_TIME} s through the nodes] dcm_handovers"
          f" {mpc_status.value('dcm_handovers')}, swinging footstep moved {moved:.4f} m, landings"
          f" {np.round(errors, 4).tolist()} m, status {status.message!r}")
    assert walk.robot.alive() and walk.mpc.alive()
    assert not walk.errors(), walk.errors()[:3]
    assert int(mpc_status.value("dcm_handovers")) > 0
    assert moved > 0.1, moved
    assert status.value("fell") == "false" and max(errors) < 0.02, errors


def test_the_body_holds_its_posture_while_the_mpc_node_restarts_mid_walk(ros):
    """The mpc node stopped at mid single support: the body steps on its lockstep timeouts, balancing on its own
    (the foot in the air lands, both stay down); a new mpc node then commands it again; it never falls."""
    walk = HumanoidWalk(ros, robot_params={"lockstep_timeout": 0.05})
    absolute = walk.walk(short_plan())
    t0 = absolute.steps[0].t
    t_stop = walk.pause_at(t0 + 2.25)
    assert walk.mpc.stop() == 0
    walk.resume()
    since = time.monotonic()
    wait_until_ros_time(ros, t_stop + 1.0)  # 100 steps on the lockstep timeout (0.05 s of wall time each)
    alone = [s for s in walk.diagnostics.of(STATUS, since) if s.value("command") == "own balance"]
    walk.mpc = ros.start_mpc(walk.mpc_params)
    walk.wait_ready()
    t_back = ros.node.now()
    wait_until_ros_time(ros, t_back + 2.0)
    com = walk.com.last()
    feet = walk.feet.array()[-1]
    centre = np.array([(feet[1] + feet[3]) / 2.0, (feet[2] + feet[4]) / 2.0])
    status = walk.statuses()[-1]
    print(f"[mpc node restarted at {t_stop - t0:.2f} s] {len(alone)} statuses balancing on its own, back at"
          f" {t_back - t0:.2f} s; CoM {com.x:.3f}, {com.y:.3f} at {np.hypot(com.vx, com.vy):.4f} m/s, feet"
          f" {feet[1:].round(3).tolist()}, status {status.message!r}")
    assert walk.robot.alive() and walk.mpc.alive()
    assert alone and all("balancing on its own" in s.message for s in alone), "no own balance while alone"
    assert not walk.errors(), walk.errors()[:3]
    assert status.value("fell") == "false" and status.value("feet_in_contact") == "left,right"
    # The footstep landed before the stop counts; the swing the body finished on its own is not the plan's.
    assert status.value("steps_landed") == "1" and float(status.value("max_landing_error_m")) < 0.02
    assert np.hypot(com.vx, com.vy) < 0.02  # at rest
    assert np.linalg.norm(np.array([com.x, com.y]) - centre) < 0.05  # over its feet
