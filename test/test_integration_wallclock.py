"""The plain walk through the nodes on the wall clock, as an integrator scripts it on day one (issue 19).

No lockstep, no ``use_sim_time``: the fake robot and the mpc node start as
processes with their defaults (so ``realtime_priority`` 50: SCHED_FIFO on the wall clock, as a robot's control
computer runs its loops), and at once (no waiting for them) a 13-footstep
turning plan is published on ``footstep_plan`` (latched) whose first touchdown
is 1 s ahead; the test only listens. These are the real-time tests: they
assert what the package controls on a clock it does not own, whatever the
machine's load makes of the nodes' start and timing:

* the plan was walked (``plan_status`` ``finished``, the CoM over the last
  stance) or refused with a reason (``rejected: <why>``, the robot standing
  where it started); never a divergence (the CoM stays near the plan's
  footsteps, every command finite); the robot ends at rest on both feet, no
  foot jumped (``foot_jumps``, judged by the fake robot from its physical feet);
* the robot stays up (the true ZMP at most 1 mm outside the soles on the
  ground, ``max_zmp_violation_m``) unless the loop was held up just before:
  a fall on a clock the package does not own must follow a hold-up the nodes
  reported (the robot without commands, balancing on its own; a command late
  or stale; the mpc node's stall or stale state) within :data:`HOLD_UP_WINDOW`.
  A machine that holds both processes for 0.3 s (seen in a fresh-clone run
  with a core kept busy) can tip the robot; a fall on a loop that ran is the
  controller's, and fails the test.

A stall of the mpc node's process (SIGSTOP for 1.5 s while a foot is in the
air, then SIGCONT: a robot's computer stalls too) is seen and said by the mpc
node (``tick_stalls``, a WARN or ERROR status after it), the robot balances
on its own meanwhile, and the walk ends with the robot standing, judged as
above. Whether the robot stays up after a stall at a given instant of a swing
is a question of control, not of timing: ``test_integration_faults`` asks it
in lockstep (``test_mpc_node_stalled_mid_swing_ends_standing``), where the
answer does not depend on the load.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import pytest

from lipm_mpc_ros.footsteps import FootstepPlan, walking_plan
from ros_harness import (
    ERROR,
    MPC_STATUS,
    ROBOT_STATUS,
    RosSession,
    Status,
    check_jerks_finite,
    plan_message,
)

# The nodes run as a robot's control computer runs its loops: under SCHED_FIFO (``realtime_priority``'s default
# on the wall clock), ahead of the machine's other load (under the normal scheduler at load 5-14 every walk and
# stall fell, the mpc node starved for up to 1.6 s). Where the machine refuses that policy the test is skipped.
# Its one fall in session 7's fresh-clone runs was the fake robot's own process held up 0.3 s, simulated as a
# robot without commands: fixed in the fake robot (the manual's "On the wall clock").


def _realtime_allowed() -> bool:
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


pytestmark = [
    pytest.mark.ros,
    pytest.mark.skipif(not _realtime_allowed(), reason="wall-clock walk: needs SCHED_FIFO (root, CAP_SYS_NICE or an"
                                                      " rtprio limit)"),
]

#: The plan: 2 footsteps of initial stance, then 11 steps turning 0.15 rad each (13 footsteps).
PLAN: FootstepPlan = walking_plan(steps=11, turn_per_step=0.15)
#: The plan's first touchdown is this far ahead of its publication, in s.
LEAD: float = 1.0
#: How long the mpc node's process is stopped, in s.
STALL: float = 1.5
#: The robot is up: its true ZMP at most this far outside the soles on the ground, in m.
ZMP_TOLERANCE: float = 1e-3
#: A fall is the machine's doing only if the nodes reported a hold-up of the loop within this long before it, in s.
HOLD_UP_WINDOW: float = 1.0
#: At rest: CoM speed below this, in m/s; over the last stance: CoM within this of its centre, in m.
REST_SPEED: float = 0.02
STANCE_DISTANCE: float = 0.05
#: Not diverged: every CoM sample within this of a footstep of the plan, in m.
NEAR_FOOTSTEPS: float = 0.5
#: Wall-clock safety nets (not figures): the nodes' start, the walk's end after its plan ends.
START_TIMEOUT: float = 60.0
END_TIMEOUT: float = 60.0


@dataclass
class WallClockWalk:
    """What the test saw of one walk."""

    plan: FootstepPlan  # as published (absolute times)
    recorders: tuple  # com_state, /diagnostics, jerk_command
    com: list = field(default_factory=list)
    mpc: list[Status] = field(default_factory=list)
    robot: list[Status] = field(default_factory=list)
    jerks: int = 0
    stalled_at: float | None = None  # ROS time of the SIGSTOP

    def plan_statuses(self) -> list[str]:
        """The mpc node's ``plan_status`` values in the order they came, repeats dropped."""
        seen: list[str] = []
        for status in self.mpc:
            value = status.value("plan_status", "")
            if not seen or seen[-1] != value:
                seen.append(value)
        return seen

    def timeline(self, limit: int = 18) -> list[str]:
        """The statuses' changes (level, message without its figures, the mpc node's plan status and control, the
        robot's feet), at their ROS times from the plan's first touchdown; around the first ERROR if there is one."""
        t0, events, last, first_error = self.plan.steps[0].t, [], {}, None
        for status in sorted(self.mpc + self.robot, key=lambda s: s.stamp):
            who = "mpc" if status.name == MPC_STATUS else "robot"
            key = (status.level, re.sub(r"[-+\d.e]+", "#", status.message), status.value("plan_status"),
                   status.value("control"), status.value("feet_in_contact"))
            if last.get(who) != key:
                last[who] = key
                extra = (f" [{status.value('plan_status')}, {status.value('control')}]" if who == "mpc" else
                         f" [{status.value('feet_in_contact')}, jumps {status.value('foot_jumps')}]")
                if first_error is None and status.level == ERROR and who == "robot":
                    first_error = len(events)
                events.append(f"{status.stamp - t0:+.2f} s {who} L{status.level} {status.message[:90]}{extra}")
        start = 0 if first_error is None else max(0, first_error - limit // 3)
        shown = events[start:start + limit]
        return ([f"({start} earlier)"] if start else []) + shown + (
            [f"({len(events) - start - len(shown)} later)"] if len(events) > start + len(shown) else [])

    def describe(self) -> str:
        last = self.robot[-1].values if self.robot else {}
        return (f"plan statuses {self.plan_statuses()}; robot's last values {last}; timeline from the first "
                f"touchdown: " + "; ".join(self.timeline()))


def start_and_publish(ros: RosSession) -> tuple[WallClockWalk, object, object]:
    """Start both nodes with their defaults and publish the plan at once; the record and the processes."""
    node = ros.node
    com, diagnostics, jerk = node.record_com_state(), node.record_diagnostics(), node.record_jerk()
    robot = ros.start_fake_robot()
    mpc = ros.start_mpc()
    plan = PLAN.shifted(node.now() + LEAD - PLAN.steps[0].t)
    node.publish_plan(plan_message(PLAN.shifted(-PLAN.steps[0].t), plan.steps[0].t))
    return WallClockWalk(plan, (com, diagnostics, jerk)), mpc, robot


def collect(walk: WallClockWalk) -> WallClockWalk:
    """What the recorders have now."""
    com, diagnostics, jerk = walk.recorders
    walk.com = com.snapshot()[0]
    walk.mpc, walk.robot = diagnostics.of(MPC_STATUS), diagnostics.of(ROBOT_STATUS)
    walk.jerks = check_jerks_finite(jerk)
    return walk


def robot_at_rest(walk: WallClockWalk) -> bool:
    last = walk.com[-1] if walk.com else None
    return last is not None and math.hypot(last.vx, last.vy) < REST_SPEED


def walk_over(ros: RosSession, walk: WallClockWalk) -> bool:
    """The walk is over: the mpc node is done with the plan (finished, rejected, stopped, cancelled, or ended:
    ``none`` after it had one) and the robot at rest on both feet."""
    collect(walk)
    if not walk.mpc or not walk.robot or not robot_at_rest(walk):
        return False
    statuses = walk.plan_statuses()
    status = statuses[-1]
    done = status != "walking" and not status.startswith("pending") and (status != "none" or len(statuses) > 1)
    return done and walk.robot[-1].value("feet_in_contact") == "left,right" \
        and ros.node.now() > walk.plan.steps[1].t


def wait_walk_over(ros: RosSession, walk: WallClockWalk) -> WallClockWalk:
    ros.wait_for(lambda: collect(walk).mpc, START_TIMEOUT, "the mpc node's first status")
    deadline = walk.plan.last_touchdown - ros.node.now() + END_TIMEOUT
    try:
        ros.wait_for(lambda: walk_over(ros, walk), max(deadline, END_TIMEOUT),
                     "the walk over: plan finished or refused, the robot at rest on both feet")
    except AssertionError as error:
        raise AssertionError(f"{error}: {collect(walk).describe()}") from None
    return collect(walk)


def check_stood_up(walk: WallClockWalk) -> None:
    """The robot up and at rest on both feet, never far from the plan's footsteps, as the fake robot judged it."""
    assert walk.robot, "no status from the fake robot"
    last = walk.robot[-1]
    falls = fall_times(walk)
    unexplained = [t for t in falls if not any(t - HOLD_UP_WINDOW <= h <= t for h in hold_ups(walk))]
    if falls and not unexplained:
        print(f"\n[wall-clock] fell at {[round(t - walk.plan.steps[0].t, 2) for t in falls]} s of the plan, each"
              f" within {HOLD_UP_WINDOW} s of a hold-up of the loop the nodes reported (the machine's doing)")
    assert not unexplained, (f"the robot fell at {[round(t - walk.plan.steps[0].t, 2) for t in unexplained]} s of"
                             f" the plan without a hold-up of the loop reported before: {walk.describe()}")
    assert int(last.number("foot_jumps")) == 0, f"a foot jumped: {walk.describe()}"
    assert last.value("feet_in_contact") == "left,right", walk.describe()
    positions = np.array([(c.x, c.y) for c in walk.com])
    assert np.all(np.isfinite(positions)), "non-finite CoM state"
    footsteps = np.array([s.position for s in walk.plan.steps])
    nearest = np.min(np.linalg.norm(positions[:, None, :] - footsteps[None], axis=2), axis=1)
    assert nearest.max() <= NEAR_FOOTSTEPS, f"the CoM went {nearest.max():.3f} m from the footsteps: {walk.describe()}"
    assert walk.jerks > 0, "no jerk_command"


def fall_times(walk: WallClockWalk) -> list[float]:
    """ROS times of the fake robot's statuses at which its ``max_zmp_violation_m`` rose past
    :data:`ZMP_TOLERANCE` (a fall between the one before and this one)."""
    times, worst = [], ZMP_TOLERANCE
    for status in walk.robot:
        violation = float(status.value("max_zmp_violation_m", "nan"))
        if violation > worst:
            times.append(status.stamp)
            worst = violation
    return times


def _rose(statuses: list[Status], key: str) -> list[float]:
    """Stamps of the statuses at which the count ``key`` went up."""
    times, count = [], None
    for status in statuses:
        value = status.value(key)
        if value is None:
            continue
        if count is not None and int(value) > count:
            times.append(status.stamp)
        count = int(value)
    return times


def hold_ups(walk: WallClockWalk) -> list[float]:
    """ROS times at which the nodes reported the loop held up: the robot balancing on its own (no command for
    ``command_timeout``), a command that came late or stale; the mpc node's stall (``tick_stalls``) or a state
    that went stale (not the "stale state" of a node that has had none yet: a slow start is no hold-up)."""
    robot = [s.stamp for s in walk.robot if s.value("command") == "own balance"]
    robot += _rose(walk.robot, "late_commands") + _rose(walk.robot, "stale_commands")
    mpc = [s.stamp for s in walk.mpc  # a state that went stale ("stale state" alone: none yet, no hold-up)
           if re.match(r"stale state: [\d.]+ s old", s.message) or "since the node's stall" in s.message]
    return sorted(robot + mpc + _rose(walk.mpc, "tick_stalls"))


def final_com(walk: WallClockWalk) -> np.ndarray:
    return np.array([walk.com[-1].x, walk.com[-1].y])


def test_plan_published_at_start_is_walked_or_refused(ros):
    walk, _, _ = start_and_publish(ros)
    wait_walk_over(ros, walk)
    check_stood_up(walk)
    statuses = walk.plan_statuses()
    refused = [s for s in statuses if s.startswith("rejected")]
    if "finished" in statuses:
        distance = float(np.linalg.norm(final_com(walk) - walk.plan.final_stance_center))
        assert distance <= STANCE_DISTANCE, f"finished {distance:.3f} m from the last stance: {walk.describe()}"
    else:
        assert refused and all(len(s) > len("rejected: ") for s in refused), \
            f"neither walked nor refused with a reason: {walk.describe()}"
        start = (walk.plan.steps[0].position + walk.plan.steps[1].position) / 2.0
        assert np.linalg.norm(final_com(walk) - start) <= STANCE_DISTANCE, walk.describe()
    assert not any(s.startswith(("stopped", "cancelled")) for s in statuses), walk.describe()
    print(f"\n[wall-clock walk] {walk.describe()}")


def foot_in_the_air(walk: WallClockWalk) -> bool:
    collect(walk)
    return bool(walk.robot) and walk.robot[-1].value("feet_in_contact") in ("left", "right") \
        and walk.mpc[-1].value("plan_status") == "walking"


def test_stall_of_the_mpc_node_ends_standing(ros):
    walk, mpc, _ = start_and_publish(ros)
    ros.wait_for(lambda: foot_in_the_air(walk), START_TIMEOUT + walk.plan.last_touchdown - ros.node.now(),
                 "a foot in the air while the plan is walked")
    walk.stalled_at = ros.node.now()
    os.kill(mpc.pid, signal.SIGSTOP)
    try:
        time.sleep(STALL)
    finally:
        os.kill(mpc.pid, signal.SIGCONT)
    wait_walk_over(ros, walk)
    check_stood_up(walk)
    stalls = [t for t in _rose(walk.mpc, "tick_stalls") if t >= walk.stalled_at]
    assert stalls, f"a stall of {STALL} s and the mpc node's tick_stalls did not count it: {walk.describe()}"
    balanced = [s.stamp for s in walk.robot if s.value("command") == "own balance" and s.stamp >= walk.stalled_at]
    assert balanced, f"no command for {STALL} s and the robot never balanced on its own: {walk.describe()}"
    if "finished" not in walk.plan_statuses():
        reasons = {s.message for s in walk.mpc if s.stamp >= walk.stalled_at and s.level}
        assert reasons, f"the walk did not finish and the mpc node says nothing: {walk.describe()}"
    print(f"\n[wall-clock stall at {walk.stalled_at - walk.plan.steps[0].t:.2f} s of the plan] {walk.describe()}")

