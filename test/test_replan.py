"""Everyday operations never drop the robot (issue 19, cases 1 and 2, ROS-free): a plan replaced mid-walk, a
parameter changed mid-walk.

Each walk is a closed loop of the core as the mpc node runs it (:func:`walk`): an exact LIPM robot, the
:class:`~lipm_mpc_ros.controller.WalkingController` ticked with the true state and ZMP, the node's
:class:`~lipm_mpc_ros.swing_foot.FeetTrajectory` following the plan walked, and the operations applied between
ticks through the node's API: :func:`~lipm_mpc_ros.plan_checks.admit_plan` (with the feet) then
``set_plan(admission.plan, admission.timeline)`` for a plan, ``update_settings`` and ``FeetTrajectory.reconfigure``
for a parameter change.

The walks are judged from physics, not from the plan: the feet are where the feet's reference puts them
(:func:`judge`): a sole is on the ground while its height is at most :data:`CONTACT_HEIGHT`; the true ZMP at
every tick must lie within :data:`FALL` of the hull of the soles on the ground; no foot may move faster than
``swing_max_speed`` (between two ticks: no teleport), and a sole on the ground must not move. Where
:mod:`lipm_mpc_ros.physical_feet` exists, the feet are also driven through it as the fake robot drives them
(commanded like ``walking_trajectory``: the next tick and the horizon's samples) and the true ZMP is checked
against its support at five instants per tick, and its jumps and slides counted.

Most walks here are the same walk until their operation (the straight plan from rest, pushed or not): :func:`walk`
resumes a copy of that walk stored before the operation (:func:`from_rest`) instead of walking it again, to the bit
the walk from rest (:func:`test_a_walk_from_a_snapshot_is_the_walk_from_rest`).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.exceptions import LipmMpcError
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, load_plan
from lipm_mpc_ros.model import integrate
from lipm_mpc_ros.plan_checks import admit_plan
from lipm_mpc_ros.settings import ControllerSettings, with_values
from lipm_mpc_ros.support_polygon import double_support, sole
from lipm_mpc_ros.swing_foot import FeetTrajectory

try:  # helper B's physical feet (issue 19): the fake robot's judge
    from lipm_mpc_ros.physical_feet import PhysicalFeet
except ImportError:  # pragma: no cover
    PhysicalFeet = None

PLANS = Path(__file__).resolve().parents[1] / "config" / "plans"
STRAIGHT = load_plan(PLANS / "straight.yaml")
#: The defaults but for the solver's time budget: wall-clock time, which would make the walks depend on the
#: machine's load (a stepping solve past 5 ms falls back); 1 s never runs out here.
DEFAULTS = ControllerSettings(solver_time_budget=1.0)
STEPPING = dataclasses.replace(DEFAULTS, step_adjustment=True)
#: A sole at most this high is on the ground, in m (as the physical feet have it).
CONTACT_HEIGHT = 1e-5
#: The robot fell: its true ZMP this far outside the soles on the ground, in m.
FALL = 1e-3


@dataclass
class Walk:
    """What happened in one closed-loop walk (arrays per tick)."""

    settings: ControllerSettings
    times: np.ndarray
    zmp: np.ndarray  # (n, 2) true ZMP
    com: np.ndarray  # (n, 2)
    feet: np.ndarray  # (n, 2, 4) the feet's reference at each tick: x, y, z, yaw
    speeds: np.ndarray  # (n, 2) linear speed of each foot's reference at the tick, m/s
    admissions: list = field(default_factory=list)  # (t, Admission)
    rejections: list = field(default_factory=list)  # (t, reason)
    plans: list = field(default_factory=list)  # the plan walked after each tick (adapted)
    physical_violation: float = math.nan  # worst distance of the true ZMP outside the physical feet's support, m
    physical_faults: int = 0
    controller: WalkingController | None = None
    feet_reference: FeetTrajectory | None = None


class ClosedLoop:
    """The closed loop of :func:`walk`, one tick at a time, that can be copied mid-walk (:meth:`fork`).

    The walk is deterministic: the loop copied before a tick goes on exactly as the original would (the
    controller, its solvers, the feet and the robot's state are copied whole, see
    :func:`test_a_walk_from_a_snapshot_is_the_walk_from_rest`).
    """

    def __init__(self, plan: FootstepPlan, settings: ControllerSettings) -> None:
        self.plan = plan
        self.controller = WalkingController(settings)
        self.controller.set_plan(plan)
        self.feet = FeetTrajectory.from_settings(settings)
        self.events: list = []  # (t, 0, plan) or (t, 1, {name: value}), in time order
        self.pushes: list = []  # (t, vx, vy), in time order
        self.state = np.zeros((3, 2))
        self.state[0] = (plan.steps[0].position + plan.steps[1].position) / 2.0
        self.t = plan.steps[0].t
        self.physical = None
        self.worst_physical = -np.inf
        self.record: dict[str, list] = {k: [] for k in ("t", "zmp", "com", "feet", "speeds", "plans")}
        self.result = Walk(settings, *(np.zeros(0) for _ in range(5)))

    def add(self, replans=(), changes=(), pushes=()) -> None:
        """Operations applied at their time (from the tick at or after it), pushes at the first tick at or after."""
        self.events = sorted(self.events + [(t, 0, p) for t, p in replans] + [(t, 1, c) for t, c in changes],
                             key=lambda e: (e[0], e[1]))
        self.pushes = sorted(self.pushes + list(pushes))

    def fork(self) -> ClosedLoop:
        """A copy that goes on on its own; the plan and settings walked from rest are immutable: shared (the
        controller's plan stays the very plan it was given)."""
        shared = (self.plan, self.result.settings)
        return copy.deepcopy(self, memo={id(value): value for value in shared})

    def run(self, until: float) -> None:
        """Every tick up to ``until`` (included)."""
        while self.t <= until + 1e-9:
            self.tick()

    def run_before(self, at: float) -> None:
        """Every tick before the one an operation at ``at`` is applied at."""
        while self.t + 1e-12 < at:
            self.tick()

    def tick(self) -> None:
        controller, feet, state, t, result = self.controller, self.feet, self.state, self.t, self.result
        while self.pushes and self.pushes[0][0] <= t + 1e-12:
            _, vx, vy = self.pushes.pop(0)
            state[1] += (vx, vy)
        while self.events and self.events[0][0] <= t + 1e-12:
            at, kind, value = self.events.pop(0)
            at = max(at, self.plan.steps[0].t)
            try:
                if kind == 0:
                    com = controller.estimator.predict(at)[:2] if controller.estimator.has_state else None
                    admission = admit_plan(value, at, controller.settings, controller.adapted_plan, com, feet)
                    controller.set_plan(admission.plan, getattr(admission, "timeline", None))
                    result.admissions.append((at, admission))
                else:
                    new = with_values(controller.settings, value)
                    controller.update_settings(new)
                    if hasattr(feet, "reconfigure"):
                        feet.reconfigure(at, new)
                    else:  # before issue 19: the node rebuilt them
                        feet = self.feet = FeetTrajectory.from_settings(new)
                    result.admissions.append((at, value))
            except LipmMpcError as error:
                result.rejections.append((at, str(error)))
        s = controller.settings
        dt = s.control_period
        h_over_g = DEFAULTS.com_height / DEFAULTS.gravity  # the true robot's
        zmp = state[0] - h_over_g * state[2]
        solution = controller.step(t, state[0], state[1], zmp)
        feet.update(t, controller.adapted_plan)
        samples = feet.sample_values(np.array([t]))[:, 0]  # (2, 3, 4)
        record = self.record
        record["t"].append(t)
        record["zmp"].append(zmp)
        record["com"].append(state[0].copy())
        record["feet"].append(samples[:, 0].copy())
        record["speeds"].append(np.linalg.norm(samples[:, 1, :3], axis=1))
        record["plans"].append(controller.adapted_plan)
        jerk = np.asarray(solution.jerk, dtype=float)
        if PhysicalFeet is not None:
            if self.physical is None:
                self.physical = PhysicalFeet(s.foot_length, s.foot_width, max_speed=s.swing_max_speed * 1.001)
            times = np.concatenate([[t + dt], solution.times])
            keep = np.concatenate([[True], np.diff(times) > 1e-9])
            times = times[keep]
            values = feet.sample_values(times)
            self.physical.command(t, times, values[:, :, 0], values[:, :, 1])
            for piece in self.physical.advance(t + dt, pieces=True):
                for tau in np.linspace(piece.start, piece.end, 5) - t:
                    point = integrate(state, jerk, tau)
                    z = point[0] - h_over_g * point[2]
                    outside = math.inf if piece.polygon is None else piece.polygon.signed_distance(z)
                    self.worst_physical = max(self.worst_physical, outside)
        self.state = integrate(state, jerk, dt)
        self.t = t + dt

    def finish(self) -> Walk:
        """The walk so far (the loop is not ticked after this)."""
        result, record = self.result, self.record
        result.times = np.array(record["t"])
        result.zmp, result.com = np.array(record["zmp"]), np.array(record["com"])
        result.feet, result.speeds = np.array(record["feet"]), np.array(record["speeds"])
        result.plans = record["plans"]
        result.controller, result.feet_reference = self.controller, self.feet
        if self.physical is not None:
            result.physical_violation, result.physical_faults = self.worst_physical, self.physical.fault_count
        return result


#: Loops walked from rest, stopped before an operation: (plan, settings, pushes) → [(at, loop)], kept for the
#: walks that share them (most walks of this file are the same walk until their operation).
_SNAPSHOTS: dict[tuple, list[tuple[float, ClosedLoop]]] = {}


@pytest.fixture(scope="module", autouse=True)
def _forget_the_snapshots():
    """The snapshots serve this module's walks only (the worker goes on with other files)."""
    yield
    _SNAPSHOTS.clear()


def from_rest(plan: FootstepPlan, settings: ControllerSettings, pushes: tuple, at: float) -> ClosedLoop:
    """A copy of the loop walked from rest with ``pushes``, stopped before the tick an operation at ``at`` is
    applied at: resumed from the latest stored snapshot not past ``at`` (the walk from rest if none)."""
    kept = _SNAPSHOTS.setdefault((plan, settings, pushes), [])
    earlier = [(t, loop) for t, loop in kept if t <= at]
    if earlier:
        stop, loop = max(earlier, key=lambda item: item[0])
        if stop == at:
            return loop.fork()
        loop = loop.fork()
    else:
        loop = ClosedLoop(plan, settings)
        loop.add(pushes=pushes)
    loop.run_before(at)
    kept.append((at, loop))
    return loop.fork()


def walk(plan: FootstepPlan, settings: ControllerSettings = DEFAULTS, replans=(), changes=(), pushes=(),
         until: float | None = None) -> Walk:
    """Walk ``plan`` from rest; ``replans`` (t, plan) and ``changes`` (t, {name: value}) are applied at their
    time (between the ticks around it, as the node takes them: effective from the next tick), ``pushes``
    (t, vx, vy) at the first tick at or after their time.

    The walk until the first operation is the stored one of the same plan, settings and pushes (:func:`from_rest`).
    """
    end = until if until is not None else plan.last_touchdown + 2.0
    first = min([t for t, _ in replans] + [t for t, _ in changes] + [end])
    loop = from_rest(plan, settings, tuple(sorted(pushes)), first)
    loop.add(replans, changes)
    loop.run(end)
    return loop.finish()


@dataclass(frozen=True)
class Judgement:
    """The walk judged from the feet's reference (see the module docstring)."""

    zmp_outside: float  # worst distance of the true ZMP outside the soles on the ground at a tick, m
    worst_tick: float  # when, s
    foot_speed: float  # largest speed of a foot (reference), m/s
    tick_speed: float  # largest displacement of a foot between two ticks / dt, m/s
    ground_slide: float  # largest displacement of a sole on the ground at both ticks, m (a nominal swing: 15 µm)
    lowest: float  # lowest height of a sole, m


def judge(result: Walk) -> Judgement:
    s = result.settings
    outside = np.empty(len(result.times))
    for k, (feet, zmp) in enumerate(zip(result.feet, result.zmp)):
        soles = [sole(f[0], f[1], f[3], s.foot_length, s.foot_width) for f in feet if f[2] <= CONTACT_HEIGHT]
        polygon = None if not soles else soles[0] if len(soles) == 1 else double_support(*soles)
        outside[k] = math.inf if polygon is None else polygon.signed_distance(zmp)
    moves = np.linalg.norm(np.diff(result.feet[:, :, :3], axis=0), axis=2)  # (n-1, 2)
    dt = np.diff(result.times)[:, None]
    grounded = (result.feet[1:, :, 2] <= CONTACT_HEIGHT) & (result.feet[:-1, :, 2] <= CONTACT_HEIGHT)
    k = int(np.argmax(outside))
    return Judgement(float(outside.max()), float(result.times[k]), float(result.speeds.max()),
                     float((moves / dt).max()), float(np.where(grounded, moves, 0.0).max()),
                     float(result.feet[:, :, 2].min()))


def assert_stays_up(result: Walk, settings: ControllerSettings | None = None) -> Judgement:
    """The robot stays up: true ZMP within :data:`FALL` of the soles on the ground, feet within
    ``swing_max_speed`` (reference and between ticks), no sole moving on the ground, none under it."""
    verdict = judge(result)
    limit = (settings or result.settings).swing_max_speed
    assert verdict.zmp_outside <= FALL, verdict
    assert verdict.foot_speed <= limit * 1.001, verdict
    assert verdict.tick_speed <= limit * 1.001, verdict
    assert verdict.ground_slide <= 1e-4, verdict
    assert verdict.lowest >= -1e-9, verdict
    if not math.isnan(result.physical_violation):
        assert result.physical_violation <= FALL and result.physical_faults == 0, (
            result.physical_violation, result.physical_faults)
    return verdict


def rest_of(plan: FootstepPlan, first: int) -> FootstepPlan:
    """The plan from footstep ``first`` on: a mid-walk replan with the rest of the walk, [stance, landing, …]."""
    return FootstepPlan(plan.steps[first:])


def moved(step: Footstep, dx: float = 0.0, dy: float = 0.0, dyaw: float = 0.0, dt: float = 0.0) -> Footstep:
    return Footstep(step.foot, step.x + dx, step.y + dy, step.yaw + dyaw, step.t + dt)


def walk_on(stance: Footstep, landing: Footstep, steps: int = 6, length: float = 0.2, turn: float = 0.0,
            period: float = 0.8, width: float = 0.2) -> FootstepPlan:
    """A mid-walk plan [stance, landing, …]: ``steps`` more footsteps after ``landing``, each ``length`` m
    ahead along a heading that turns by ``turn`` rad per step, feet ``width`` m apart, one per ``period`` s;
    the last one closes beside the previous one."""
    plan = [stance, landing]
    half = width / 2.0
    side = 1.0 if landing.foot == "left" else -1.0
    heading = landing.yaw
    mx, my = landing.x + side * half * math.sin(heading), landing.y - side * half * math.cos(heading)  # midline
    t = landing.t
    for k in range(steps):
        foot = "right" if plan[-1].foot == "left" else "left"
        s = 1.0 if foot == "left" else -1.0
        t += period
        if k < steps - 1:
            heading += turn
            mx, my = mx + length * math.cos(heading), my + length * math.sin(heading)
        plan.append(Footstep(foot, mx - s * half * math.sin(heading), my + s * half * math.cos(heading), heading, t))
    return FootstepPlan(tuple(plan))


S = STRAIGHT.steps  # 0 R, 1 L (1.0 s), 2 R (0.2, -0.1) 1.8 s, 3 L (0.4, 0.1) 2.6 s, 4 R 3.4 s, …, 11 L 9.0 s


def stance_sole(step: Footstep, settings: ControllerSettings = DEFAULTS):
    return sole(step.x, step.y, step.yaw, settings.foot_length, settings.foot_width)


# ------------------------------------------------------------------------------------------------ case 1
def test_case_1_a_replan_mid_swing_keeps_the_swing():
    """Issue 19 case 1: at plan time 2.2 on straight.yaml the left foot is in the air (lift-off 1.9 s, landing
    at (0.4, 0.1) at 2.6 s); a plan with the rest of the walk from [stance, landing] arrives. It used to be
    walked as a new initial double support: the left foot's reference jumped to its landing (26.7 m/s between
    two ticks, then at rest on the ground) and the true ZMP went 70.8 mm outside the stance sole, the only
    one on the ground (68.4 mm through the nodes)."""
    result = walk(STRAIGHT, replans=[(2.2, rest_of(STRAIGHT, 2))])
    assert not result.rejections and result.admissions[0][1].kind == "continued"
    verdict = assert_stays_up(result)
    # The ZMP stays on the stance sole until the left foot lands.
    swing = (result.times >= 2.2) & (result.times < 2.6)
    assert max(stance_sole(S[2]).signed_distance(z) for z in result.zmp[swing]) < 0.0
    # The left foot is still in the air after the plan came, and lands at 2.6 s on (0.4, 0.1).
    after = int(np.searchsorted(result.times, 2.2 + 1e-9))
    assert result.feet[after, 0, 2] > 0.04
    landing = int(np.searchsorted(result.times, 2.6 - 1e-9))
    assert result.feet[landing - 1, 0, 2] > 0.0 and result.feet[landing + 1, 0, 2] == 0.0
    np.testing.assert_allclose(result.feet[landing + 1, 0, :2], [0.4, 0.1], atol=1e-9)
    # The walk goes on as before: the same feet and (to the solver's time budget) ZMP as the walk that was
    # not replanned.
    plain = walk(STRAIGHT)
    assert np.abs(result.feet - plain.feet).max() < 1e-9 and np.abs(result.zmp - plain.zmp).max() < 5e-3
    assert verdict.zmp_outside < -0.01


def test_the_spliced_plan_keeps_the_walked_poses_and_history():
    """Footsteps on the ground stay where the plan walked (as adapted) has them, not where the new plan's
    copies (up to max_stance_offset off) say; the swing foot's landing is the new plan's."""
    shifted_stance = moved(S[2], dx=0.03, dy=-0.02, dt=0.4)  # within max_stance_offset, stamp ignored
    landing = moved(S[3], dx=0.05, dyaw=0.1, dt=0.1)
    plan = walk_on(shifted_stance, landing)
    result = walk(STRAIGHT, replans=[(2.2, plan)], until=2.3)
    admitted = result.admissions[0][1].plan
    assert admitted.steps[:2] == S[1:3]  # the walked footstep before the stance, the stance
    assert admitted.steps[2] == landing and admitted.steps[3:] == plan.steps[2:]


# ------------------------------------------------------------------------------------------------ case 2
PUSH = (5.45, 0.0, 0.35)  # the push of test_integration_stepping: the left footstep of 5.8 s steps out ~0.23 m


@pytest.mark.parametrize("change", [{"zmp_margin": 0.011}, {"step_adjustment": False}])
def test_case_2_a_parameter_change_keeps_the_footsteps_stepping_moved(change):
    """Issue 19 case 2: step_adjustment on, the push moves the left footstep of 5.8 s ~0.23 m out; at 6.1 s a
    parameter changes. The solver rebuild used to drop the adapted plan: the left foot, on the ground, jumped
    back 227 mm to its planned spot in one tick and the robot fell (the ZMP 1.46 m outside with zmp_margin,
    187 mm with step_adjustment → false)."""
    plain = walk(STRAIGHT, STEPPING, pushes=[PUSH], until=8.0)
    landed = int(np.searchsorted(plain.times, 6.05))
    assert plain.feet[landed, 0, 1] > STRAIGHT.steps[7].y + 0.2  # the footstep stepping moved
    result = walk(STRAIGHT, STEPPING, pushes=[PUSH], changes=[(6.1, change)])
    assert not result.rejections and result.controller.settings == with_values(STEPPING, change)
    assert_stays_up(result)
    # The moved footstep stays where it landed, and the walk ends standing on the footsteps walked.
    standing = (result.times >= 6.1) & (result.times < 6.6)  # until its next lift-off (6.7 s)
    np.testing.assert_allclose(result.feet[standing, 0, :2] - plain.feet[landed, 0, :2], 0.0, atol=1e-12)
    walked = result.controller.adapted_plan
    assert walked.steps[7].y > STRAIGHT.steps[7].y + 0.2
    np.testing.assert_allclose(result.com[-1], walked.final_stance_center, atol=0.02)


#: A new value for every setting (the defaults' neighbours), changed mid-walk.
CHANGES = {
    "control_period": 0.005, "sampling_period": 0.08, "horizon_steps": 20, "com_height": 0.82, "gravity": 9.7,
    "foot_length": 0.19, "foot_width": 0.09, "zmp_margin": 0.011, "zmp_margin_min": 0.003,
    "double_support_duration": 0.12, "max_plan_steps": 500, "max_step_length": 0.5, "weight_zmp": 2.0,
    "weight_com_velocity": 2e-3, "weight_com_position": 1e-3, "weight_jerk": 2e-6, "weight_terminal_dcm": 200.0,
    "weight_zmp_slack": 2e6, "jerk_limit": 50.0, "com_velocity_limit": 2.0, "com_acceleration_limit": 20.0,
    "method": "riccati", "solver": "daqp", "solver_max_iterations": 300, "solver_eps_abs": 1e-8,
    "solver_time_budget": 2.0, "preview_weight_error": 2.0, "preview_weight_input": 2e-6, "state_timeout": 0.2,
    "zmp_timeout": 0.1, "zmp_pairing_tolerance": 0.004, "acceleration_time_constant": 0.1,
    "max_stance_offset": 0.08, "late_plan": "reject", "min_lift_off_lead": 0.4, "swing_height": 0.07,
    "swing_max_speed": 1.5, "step_adjustment": None, "step_adjustment_lock": 0.15, "step_reach_length": 0.45,
    "min_step_width": 0.1, "max_step_width": 0.5, "step_adjustment_range": 0.35, "weight_footstep": 30.0,
    "com_reach_length": 1.0, "com_reach_width": 1.0, "reference_blend": 5.0, "dcm_handover": 1.0,
    "dcm_handover_lateral": 1.0, "dcm_handover_deadband": 0.0,
    "measurement_delay": 0.01, "estimate_measurement_delay": False, "max_measurement_delay": 0.09,
    "cmd_vel_max_forward": 0.3, "cmd_vel_max_backward": 0.1, "cmd_vel_max_lateral": 0.1, "cmd_vel_max_yaw_rate": 0.4,
    "cmd_vel_acceleration_x": 0.4, "cmd_vel_acceleration_y": 0.4, "cmd_vel_acceleration_yaw": 0.8,
    "cmd_vel_timeout": 0.4, "cmd_vel_step_duration": 0.7, "cmd_vel_step_width": 0.22, "cmd_vel_max_step_length": 0.3,
    "cmd_vel_max_step_yaw": 0.3, "cmd_vel_stamped": True,
}
#: Settings that cannot change while a plan is walked (rejected with the reason).
FIXED_WHILE_WALKING = {"double_support_duration", "method"}


@functools.cache
def plain_walk(stepping: bool) -> Walk:
    """The walk of :func:`test_every_parameter_changed_mid_walk_keeps_the_robot_up` without the change."""
    return walk(STRAIGHT, STEPPING if stepping else DEFAULTS, pushes=[PUSH] if stepping else [], until=7.5)


def test_a_walk_from_a_snapshot_is_the_walk_from_rest():
    """:func:`walk` resumes a copy of the stored walk of the same plan, settings and pushes, stopped before its
    first operation (:func:`from_rest`): to the bit the walk from rest with the same operations, whether the
    snapshot is resumed up to the operation (from an earlier one) or taken as stored."""
    # A change accepted, a plan rejected (it starts with the foot in the air).
    operations = {"changes": [(6.1, {"zmp_margin": 0.011})], "replans": [(6.5, rest_of(STRAIGHT, 8))]}
    reference = ClosedLoop(STRAIGHT, STEPPING)
    reference.add(pushes=[PUSH], **operations)
    reference.run(7.5)
    expected = reference.finish()
    from_rest(STRAIGHT, STEPPING, (PUSH,), 5.0)  # an earlier snapshot: the first walk resumes it up to 6.1
    for _ in range(2):  # then the one stored at 6.1
        result = walk(STRAIGHT, STEPPING, pushes=[PUSH], until=7.5, **operations)
        for name in ("times", "zmp", "com", "feet", "speeds"):
            assert np.array_equal(getattr(result, name), getattr(expected, name)), name
        assert result.plans == expected.plans and result.rejections == expected.rejections
        assert [t for t, _ in expected.rejections] == [6.5]
        assert [(t, getattr(a, "kind", a)) for t, a in result.admissions] == [
            (t, getattr(a, "kind", a)) for t, a in expected.admissions]
        assert (result.physical_violation, result.physical_faults) == (expected.physical_violation,
                                                                      expected.physical_faults)
        assert result.controller.settings == expected.controller.settings
    assert any(at == 6.1 for at, _ in _SNAPSHOTS[(STRAIGHT, STEPPING, (PUSH,))])


def test_every_setting_has_a_change():
    assert set(CHANGES) == {f.name for f in dataclasses.fields(ControllerSettings)}


@pytest.mark.parametrize("stepping", [False, True], ids=["fixed", "stepping_pushed"])
@pytest.mark.parametrize("name", sorted(CHANGES))
def test_every_parameter_changed_mid_walk_keeps_the_robot_up(name, stepping):
    """Each setting changed at 6.1 s (mid-swing; with stepping, after the push moved the footstep the robot
    stands on): accepted and walked on, the robot up and the feet continuous, or rejected with the reason
    (the settings that cannot change while a plan is walked)."""
    if name == "solver":
        from lipm_mpc_ros.qp_solvers import daqp_available

        if not daqp_available():
            pytest.skip("daqp is not installed")
    base = STEPPING if stepping else DEFAULTS
    value = (not base.step_adjustment) if name == "step_adjustment" else CHANGES[name]
    change = {name: value}
    if name == "method" and stepping:
        change["step_adjustment"] = False  # riccati cannot step
    result = walk(STRAIGHT, base, pushes=[PUSH] if stepping else [], changes=[(6.1, change)], until=7.5)
    if name in FIXED_WHILE_WALKING:
        ((_, reason),) = result.rejections
        assert reason.startswith(f"{name}: cannot change while a plan is walked")
        assert result.controller.settings == base
    else:
        assert not result.rejections
        assert getattr(result.controller.settings, name) == value
    assert_stays_up(result, base)
    # No foot moved differently from the walk without the change until the change (and the one on the ground
    # not at all until its lift-off at 6.7 s).
    plain = plain_walk(stepping)
    k = int(np.searchsorted(plain.times, 6.1 + 1e-9))
    np.testing.assert_allclose(result.feet[:k], plain.feet[:k], atol=1e-6)  # (the stepping QP's rounding)
    stance = (result.times >= 6.1) & (result.times <= 6.69)
    assert np.ptp(result.feet[stance, 0], axis=0).max() < 1e-12


@pytest.mark.parametrize("name", sorted(FIXED_WHILE_WALKING))
@pytest.mark.parametrize("when", [0.5, 10.0], ids=["before_the_weight_shift", "after_the_walk"])
def test_a_setting_fixed_while_walking_changes_standing(name, when):
    """double_support_duration and method change before the plan's first weight shift (t_1 = 1 s) or after
    its last double support; a later plan is walked with them."""
    value = {"double_support_duration": 0.15, "method": "riccati"}[name]
    replans = [(10.5, walk_on(S[10], S[11], steps=4).shifted(2.0))] if when > 9 else []
    result = walk(STRAIGHT, DEFAULTS, changes=[(when, {name: value})], replans=replans, until=18.0)
    assert not result.rejections and getattr(result.controller.settings, name) == value
    assert_stays_up(result)
    walked = result.controller.adapted_plan
    np.testing.assert_allclose(result.com[-1], walked.final_stance_center, atol=0.02)
    if name == "double_support_duration":  # the feet lift off after the new double support
        left = result.feet[:, 0, 2]
        lift = result.times[int(np.flatnonzero((left[1:] > 0.0) & (left[:-1] == 0.0))[-1]) + 1]
        previous = max(s.t for s in walked.steps if s.t < lift)
        assert lift - previous == pytest.approx(value, abs=DEFAULTS.control_period + 1e-9)


# ------------------------------------------------------------------------------------------------ replans


REPLANS = {
    # name: (time, plan): mid-swing of the left foot (1.9 s - 2.6 s) unless said otherwise.
    "turn_mid_swing_left": (2.2, walk_on(S[2], moved(S[3], dyaw=0.3), turn=0.3)),
    "turn_mid_swing_right": (2.2, walk_on(S[2], moved(S[3], dyaw=-0.3), turn=-0.3)),
    "landing_0.1_m_longer": (2.2, walk_on(S[2], moved(S[3], dx=0.1))),
    "landing_0.1_m_shorter": (2.2, walk_on(S[2], moved(S[3], dx=-0.1))),
    "landing_0.08_m_wider": (2.2, walk_on(S[2], moved(S[3], dy=0.08))),
    "landing_0.15_s_earlier": (2.2, walk_on(S[2], moved(S[3], dt=-0.15))),
    "landing_0.3_s_later": (2.2, walk_on(S[2], moved(S[3], dt=0.3))),
    "longer_next_steps": (2.2, walk_on(S[2], S[3], length=0.3)),
    "shorter_next_steps": (2.2, walk_on(S[2], S[3], length=0.1)),
    "slower_next_steps": (2.2, walk_on(S[2], S[3], period=1.1)),
    "1_ms_before_touchdown_same_landing": (2.599, walk_on(S[2], S[3], turn=0.2)),
    "1_ms_after_touchdown": (2.601, walk_on(S[2], S[3], turn=0.2)),
    "1_ms_before_lift_off": (2.699, walk_on(S[2], S[3], turn=0.3)),
    "1_ms_after_lift_off_landing_moved": (2.701, walk_on(S[3], moved(S[4], dx=0.1))),
    "initial_stance_before_the_weight_shift": (0.7, walk_on(S[0], S[1], steps=8, turn=0.1)),
    "initial_stance_in_the_weight_shift": (1.05, walk_on(S[0], S[1], steps=8, turn=0.1)),
    "final_double_support": (9.05, walk_on(S[10], S[11], steps=4)),
    "after_the_walk_ended": (10.5, walk_on(S[10], S[11], steps=4)),
}


@pytest.mark.parametrize("name", sorted(REPLANS))
def test_other_replans_keep_the_robot_up_and_walk_the_new_plan(name):
    at, plan = REPLANS[name]
    result = walk(STRAIGHT, replans=[(at, plan)], until=max(plan.last_touchdown, STRAIGHT.last_touchdown) + 4.0)
    assert not result.rejections
    ((_, admission),) = result.admissions
    assert_stays_up(result)
    # The walk ends standing on the new plan's last footsteps (shifted if it was a new start).
    last = plan.steps[-2:]
    walked = result.controller.adapted_plan
    assert [(s.foot, s.x, s.y) for s in walked.steps[-2:]] == [(s.foot, s.x, s.y) for s in last]
    np.testing.assert_allclose(result.com[-1], walked.final_stance_center, atol=0.02)
    # Mid-walk plans continue the walk with its timing; a plan from the final stance or after the walk is a
    # new start, min_lift_off_lead ahead.
    if name in ("final_double_support", "after_the_walk_ended"):
        assert admission.kind == "restarted"
        assert admission.plan.steps[1].t + DEFAULTS.double_support_duration == pytest.approx(
            at + DEFAULTS.min_lift_off_lead)
    else:
        assert admission.kind == "continued" and admission.shift == 0.0
        assert all(s.t == p.t for s, p in zip(admission.plan.steps[-len(plan) + 1:], plan.steps[1:]))


def test_a_replan_every_swing_keeps_the_robot_up():
    """A replanner sending the rest of the walk, turned a little more, in every single support."""
    replans, current = [], STRAIGHT
    for i in range(2, 9):
        at = current.steps[i].t + 0.3  # mid-swing of footstep i + 1
        plan = walk_on(current.steps[i], moved(current.steps[i + 1], dyaw=0.05), steps=10 - i, turn=0.05)
        replans.append((at, plan))
        current = FootstepPlan(current.steps[:i] + plan.steps)
    result = walk(STRAIGHT, replans=replans, until=current.last_touchdown + 2.0)
    assert not result.rejections and len(result.admissions) == len(replans)
    assert_stays_up(result)
    np.testing.assert_allclose(result.com[-1], result.controller.adapted_plan.final_stance_center, atol=0.02)


def test_a_replan_after_a_push_keeps_the_footstep_stepping_moved():
    """With stepping, after the push moved the left footstep of 5.8 s: a plan from the current stance (as
    adapted: the moved footstep) walks on."""
    plain = walk(STRAIGHT, STEPPING, pushes=[PUSH], until=6.2)
    moved_step = plain.controller.adapted_plan.steps[7]
    plan = walk_on(moved_step, STRAIGHT.steps[8], steps=3)
    result = walk(STRAIGHT, STEPPING, pushes=[PUSH], replans=[(6.2, plan)])
    assert not result.rejections
    np.testing.assert_allclose(result.controller.adapted_plan.steps[1].position, moved_step.position, atol=1e-6)
    assert_stays_up(result)


REJECTED = {
    # name: (time, plan, reason fragment)
    "1_ms_before_touchdown_landing_moved": (2.599, walk_on(S[2], moved(S[3], dx=0.05)), "the left foot would jump"),
    "landing_moved_as_it_lands": (2.57, walk_on(S[2], moved(S[3], dy=0.01)), "it would slide"),
    "landing_moved_too_far_too_late": (2.45, walk_on(S[2], moved(S[3], dx=0.3)), "over swing_max_speed"),
    "landing_delayed_when_the_robot_is_committed": (2.599, walk_on(S[2], moved(S[3], dt=0.2)),
                                                    "the robot could not follow it"),
    "landing_in_the_past": (2.2, walk_on(S[2], moved(S[3], dt=-0.5)), "not after now"),
    "stance_and_landing_swapped": (2.2, FootstepPlan((S[3],) + walk_on(S[2], S[3]).steps[2:]), "starts with"),
    "stance_elsewhere": (2.2, walk_on(moved(S[2], dx=0.2), S[3]), "max_stance_offset"),
    "next_swing_too_fast": (2.2, walk_on(S[2], S[3], length=0.5, period=0.3), "swing_max_speed"),
}


@pytest.mark.parametrize("name", sorted(REJECTED))
def test_a_plan_that_would_drop_the_robot_is_rejected_with_the_reason(name):
    at, plan, reason = REJECTED[name]
    result = walk(STRAIGHT, replans=[(at, plan)])
    ((_, message),) = result.rejections
    assert reason in message
    assert result.controller.plan is STRAIGHT  # the walk goes on as it was
    assert np.abs(result.feet - walk(STRAIGHT).feet).max() == 0.0
    assert_stays_up(result)


def test_a_retargeted_swing_stays_c2_within_swing_max_speed_and_above_the_ground():
    """The feet's reference across a splice: continuous in position, velocity and acceleration at the tick of
    the replan, lands at rest on the new landing at its new time."""
    plan = walk_on(S[2], moved(S[3], dx=0.1, dy=0.05, dyaw=0.2, dt=0.2))
    feet = FeetTrajectory.from_settings(DEFAULTS)
    feet.update(2.19, STRAIGHT)
    admission = admit_plan(plan, 2.2, DEFAULTS, STRAIGHT, None, feet)
    ((event,),) = [admission.retargets]
    assert event.foot == "left" and event.peak_foot_speed <= DEFAULTS.swing_max_speed
    before = feet.sample_values(np.array([2.2]))
    feet.update(2.2, admission.plan)
    after = feet.sample_values(np.array([2.2]))
    np.testing.assert_allclose(after, before, atol=1e-12)  # position, velocity, acceleration
    times = np.linspace(2.2, 2.8, 601)
    values = feet.sample_values(times)[0]  # the left foot
    assert values[:, 0, 2].min() >= 0.0 and values[:-1, 0, 2].min() >= 0.0
    assert np.linalg.norm(values[:, 1, :3], axis=1).max() <= DEFAULTS.swing_max_speed
    landing = feet.sample_values(np.array([2.8 + 1e-9]))[0, 0]
    np.testing.assert_allclose(landing[0], [plan.steps[1].x, plan.steps[1].y, 0.0, plan.steps[1].yaw], atol=1e-12)
    assert np.abs(landing[1:]).max() < 1e-9


# ------------------------------------------------------------------------------------------------ reconfigure
@pytest.mark.parametrize("change", [{"swing_height": 0.08}, {"swing_height": 0.0}, {"swing_max_speed": 1.2},
                                    {"double_support_duration": 0.2}])
def test_reconfigure_keeps_the_swing_in_progress_and_applies_to_later_swings(change):
    settings = with_values(DEFAULTS, change)
    feet = FeetTrajectory.from_settings(DEFAULTS)
    feet.update(0.0, STRAIGHT)
    fresh = FeetTrajectory.from_settings(settings)
    fresh.update(0.0, STRAIGHT)
    t = 2.2  # the left foot in the air until 2.6 s
    swing = np.linspace(t, 2.6, 41)
    before = feet.sample_values(swing)
    feet.reconfigure(t, settings)
    assert feet.swing_max_speed == settings.swing_max_speed and feet.swing_height == settings.swing_height
    np.testing.assert_allclose(feet.sample_values(swing), before, atol=1e-15)  # the swing in progress: unchanged
    later = np.linspace(3.5, 9.5, 601)  # from the next swing on: the new settings' swings
    np.testing.assert_allclose(feet.sample_values(later), fresh.sample_values(later), atol=1e-12)


def test_reconfigure_a_foot_whose_lift_off_moves_before_now_lifts_off_now():
    """A shorter double support makes the right foot's lift-off (after the touchdown of 2.6 s: 2.7 s) 2.65 s;
    reconfigured at 2.68 s it lifts off then, C2, and lands on time."""
    feet = FeetTrajectory.from_settings(DEFAULTS)
    feet.update(0.0, STRAIGHT)
    before = feet.sample_values(np.array([2.68]))
    feet.reconfigure(2.68, with_values(DEFAULTS, {"double_support_duration": 0.05}))
    np.testing.assert_allclose(feet.sample_values(np.array([2.68])), before, atol=1e-12)
    values = feet.sample_values(np.linspace(2.68, 3.4, 73))[1]  # the right foot
    assert values[:, 0, 2].max() == pytest.approx(DEFAULTS.swing_height, rel=1e-3) and values[:, 0, 2].min() >= 0.0
    np.testing.assert_allclose(values[-1, 0, :2], [S[4].x, S[4].y], atol=1e-12)


def test_the_adapted_plan_is_the_new_plan_until_the_solver_takes_it_up():
    """After a push moved footsteps, a new plan set: adapted_plan is the new plan (not the old plan's
    adaptation) until the next tick adapts it — what a second plan in the same period is checked against."""
    result = walk(STRAIGHT, STEPPING, pushes=[PUSH], until=6.2)
    controller = result.controller
    assert controller.adapted_plan is not controller.plan  # the push moved footsteps
    admission = controller.admit(walk_on(controller.adapted_plan.steps[7], STRAIGHT.steps[8], steps=3), 6.21)
    controller.set_plan(admission.plan, admission.timeline)
    assert controller.adapted_plan is admission.plan and controller.timeline is admission.timeline
