"""Physical feet (lipm_mpc_ros.physical_feet): feet that move only continuously along what they are commanded.

The commands are the controller's own swing references
(:class:`~lipm_mpc_ros.swing_foot.FeetTrajectory`) sampled as the mpc node's
``walking_trajectory`` samples them (the next tick, then the horizon), or
hand-made samples for the faults. Expectations come from the plan's timing
model (lift-off at ``t_{i-1} + ds``, touchdown at ``t_i``) and from the
sole geometry, not from the module:

* commanded every tick, the feet are the references at every tick, never
  faster than ``swing_max_speed``, without a fault; the support is the soles
  in contact (single support: one sole), split exactly where a height
  crosses the contact height;
* a foot on the ground commanded 0.24 m away in one tick, and a swinging
  foot told to stand 0.25 m ahead (the symptom of issue 19 case 1,
  reproduced with the plan of that case), are jumps: reported with their
  time, foot and size, the foot moving at the speed limit instead (one fault
  however it lands); a slow move of a loaded foot is a slide;
* without fresh commands a foot in the air lands along the last command,
  then both feet stay, though that command lifts a foot again later;
* commands taken a period late (the feet go by the horizon's samples): the
  ground stops a landing foot, which stays down (no rebound off the ground);
* offline, :func:`~lipm_mpc_ros.simulation.simulate_walk` judges the ZMP
  against these feet: no jump and no violation on the example plans, and a
  plan that moves the footstep a foot stands on (issue 19 case 2) is seen
  (a jump; the feet rows show the foot on its way).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import FEET, Footstep, FootstepPlan, load_plan
from lipm_mpc_ros.physical_feet import CONTACT_HEIGHT, MAX_FOOT_SPEED, SLIDE_TOLERANCE, PhysicalFeet
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import simulate_walk
from lipm_mpc_ros.support_polygon import double_support, sole
from lipm_mpc_ros.swing_foot import FeetTrajectory

PLANS = Path(__file__).resolve().parents[1] / "config" / "plans"
S = ControllerSettings()
DT, DS = S.control_period, S.double_support_duration
L, W = S.foot_length, S.foot_width
#: The horizon's sample offsets of the mpc node's walking_trajectory (after the next tick).
HORIZON = S.sampling_period * np.arange(1, S.horizon_steps + 1)


def reference(name: str) -> tuple[FootstepPlan, FeetTrajectory]:
    plan = load_plan(PLANS / f"{name}.yaml")
    feet = FeetTrajectory.from_settings(S)
    feet.update(plan.steps[0].t, plan)
    return plan, feet


def command(feet: PhysicalFeet, t: float, source: FeetTrajectory, horizon: bool = True) -> None:
    """Command ``feet`` at ``t`` with ``source`` sampled as walking_trajectory is (next tick, horizon)."""
    times = np.concatenate([[t + DT], t + HORIZON]) if horizon else np.array([t + DT])
    values = source.sample_values(times)
    feet.command(t, times, values[:, :, 0], values[:, :, 1], values[:, :, 2], issued=t)


def tick(feet: PhysicalFeet, t: float, source: FeetTrajectory) -> float:
    """One control period: command ``feet`` at ``t`` from ``source`` and move them to the next tick (its time)."""
    command(feet, t, source)
    feet.advance(t + DT)
    return round(t + DT, 9)


def still(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    return np.array([x, y, z, yaw])


def hold_command(feet: PhysicalFeet, t: float, left: np.ndarray, right: np.ndarray) -> None:
    """Command both feet to rest at ``left``, ``right`` (x, y, z, yaw) at the next tick."""
    feet.command(t, [t + DT], np.array([[left], [right]]), np.zeros((2, 1, 4)), issued=t)


def test_feet_are_unknown_until_the_first_command_then_put_down_where_it_says() -> None:
    feet = PhysicalFeet(L, W)
    assert not feet.known and feet.support() is None and feet.contact_names == "unknown"
    assert feet.advance(1.0, pieces=True) == []
    hold_command(feet, 1.0, still(0.1, 0.1, yaw=0.2), still(0.1, -0.1))
    assert feet.known and feet.time == 1.0 and feet.contact_names == "left,right"
    np.testing.assert_array_equal(feet.poses, [[0.1, 0.1, 0.0, 0.2], [0.1, -0.1, 0.0, 0.0]])
    expected = double_support(sole(0.1, 0.1, 0.2, L, W), sole(0.1, -0.1, 0.0, L, W))
    np.testing.assert_allclose(feet.support().vertices, expected.vertices)
    feet.advance(2.0)
    assert feet.fault_count == 0 and feet.max_speeds.max() == 0.0


@pytest.mark.parametrize("name", ["straight", "turning"])
def test_commanded_every_tick_the_feet_are_the_references_without_fault(name: str) -> None:
    plan, source = reference(name)
    feet = PhysicalFeet(L, W)
    t, single = plan.steps[0].t, 0
    while t < plan.last_touchdown + 0.5:
        t = tick(feet, t, source)
        np.testing.assert_allclose(feet.poses, source.poses(np.array([t]))[0], rtol=0, atol=1e-12)
        # Mid single support of footstep i (i >= 2): the support is the stance sole alone.
        i = int(np.searchsorted([s.t for s in plan.steps], t)) - 1
        if 2 <= i < len(plan) - 1 and abs(t - (plan.steps[i].t + DS + plan.steps[i + 1].t) / 2) < DT / 2:
            stance = plan.steps[i]
            polygon = feet.support()
            assert feet.contact_names == stance.foot
            np.testing.assert_allclose(polygon.vertices, sole(stance.x, stance.y, stance.yaw, L, W).vertices,
                                       atol=1e-12)
            assert polygon.area == pytest.approx(L * W)
            single += 1
    assert single == len(plan) - 3
    assert feet.fault_count == 0
    assert 0.5 < feet.max_speeds.min() and feet.max_speeds.max() <= S.swing_max_speed


def test_the_support_is_split_exactly_where_a_foot_leaves_the_ground() -> None:
    plan, source = reference("straight")
    lift_off = plan.steps[1].t + DS  # the right foot (footstep 0) lifts for footstep 2
    feet = PhysicalFeet(L, W)
    t = plan.steps[0].t
    pieces = []
    while t < lift_off + 0.05:
        command(feet, t, source)
        pieces += feet.advance(t + DT, pieces=True)
        t = round(t + DT, 9)
    right, left = plan.steps[0], plan.steps[1]
    standing = [p for p in pieces if p.end <= lift_off + 1e-9]
    assert len({id(p.polygon) for p in standing}) == 1  # both soles still until the lift-off
    k = next(k for k, p in enumerate(pieces) if p.polygon.area == pytest.approx(L * W))
    gone, touching = pieces[k], pieces[k - 1]
    # Between the lift-off and the crossing the rising sole has moved by µm: still both soles.
    assert touching.polygon.contains(np.array([right.x, right.y])) and touching.polygon.contains(
        np.array([left.x, left.y]))
    assert touching.end == gone.start
    np.testing.assert_allclose(gone.polygon.vertices, sole(left.x, left.y, left.yaw, L, W).vertices, atol=1e-12)
    # The contact ends where the sole is CONTACT_HEIGHT high: 64 H s³ (1 - s)³ = CONTACT_HEIGHT.
    crossing = gone.start
    assert lift_off < crossing < lift_off + 0.05
    height = source.sample_values(np.array([crossing]))[1, 0, 0, 2]
    assert height == pytest.approx(CONTACT_HEIGHT, abs=1e-7)


def test_a_foot_on_the_ground_moved_in_one_tick_is_a_jump_and_does_not_teleport() -> None:
    feet = PhysicalFeet(L, W)
    left, right = still(0.0, 0.1), still(0.0, -0.1)
    hold_command(feet, 0.0, left, right)
    feet.advance(DT)
    target = still(0.24, 0.1)
    path = []
    t = DT
    for _ in range(12):
        hold_command(feet, t, target, right)
        feet.advance(t + DT)
        t = round(t + DT, 9)
        path.append(feet.poses[0, 0])
    (fault,) = feet.recent_faults
    assert (fault.kind, fault.foot, fault.t) == ("jump", "left", DT)
    assert fault.size == pytest.approx(0.24) and fault.speed > 10 * MAX_FOOT_SPEED
    assert feet.fault_count == 1  # one jump, however long the foot takes to get there
    steps = np.diff(np.concatenate([[0.0], path]))
    assert steps.max() <= MAX_FOOT_SPEED * DT + 1e-12  # never faster than the limit: 8 ticks to get there
    assert path[6] < 0.24 and path[8] == pytest.approx(0.24)
    assert feet.max_speeds[0] == pytest.approx(MAX_FOOT_SPEED) and feet.max_speeds[1] == 0.0
    np.testing.assert_allclose(feet.support().vertices,
                               double_support(sole(0.24, 0.1, 0.0, L, W), sole(0.0, -0.1, 0.0, L, W)).vertices)


def test_a_jump_that_lands_while_it_catches_up_is_one_fault() -> None:
    """A foot just above the ground told to be 0.24 m away on it: it lands in the last millimetres of its chase,
    still moving at the speed limit; that slide is part of the jump, not another fault."""
    feet = PhysicalFeet(L, W)
    right = still(0.0, -0.1)
    hold_command(feet, 0.0, still(0.0, 0.1, 0.0005), right)
    feet.advance(DT)
    t = DT
    for _ in range(12):
        hold_command(feet, t, still(0.24, 0.1), right)
        for k in range(1, 11):  # the fake robot's integration steps
            feet.advance(t + k * DT / 10)
        t = round(t + DT, 9)
    assert [f.kind for f in feet.recent_faults] == ["jump"]
    np.testing.assert_allclose(feet.poses[0], still(0.24, 0.1), atol=1e-12)
    # Then, a real slide is a fault again.
    for k in range(1, 6):
        hold_command(feet, t, still(0.24 + 0.0005 * k, 0.1), right)
        feet.advance(t + DT)
        t = round(t + DT, 9)
    assert [f.kind for f in feet.recent_faults] == ["jump", "slide"]


def test_a_plan_taken_mid_swing_as_a_new_stance_makes_the_swinging_foot_jump() -> None:
    """Issue 19 case 1: at plan time 2.2 on straight.yaml (left foot in the air, landing at 2.6), a plan from
    [stance foot, swing foot's landing] taken as a new double support: the physical left foot is told to be
    on the ground 0.24 m ahead in one tick. It is a jump, and the foot does not teleport."""
    plan, source = reference("straight")
    t_replan = plan.steps[0].t + 2.2
    feet = PhysicalFeet(L, W)
    t = plan.steps[0].t
    while t < t_replan - 1e-9:
        t = tick(feet, t, source)
    before = feet.poses[0].copy()
    assert feet.contact_names == "right" and before[2] > 0.04
    replanned = FootstepPlan(plan.steps[2:])  # [right stance, left landing, the rest]
    source.update(t, replanned)
    assert source.jumps == 1  # the reference itself jumps
    for _ in range(15):
        t = tick(feet, t, source)
    (fault,) = feet.recent_faults
    assert (fault.kind, fault.foot) == ("jump", "left") and fault.t == pytest.approx(t_replan)
    assert fault.size == pytest.approx(math.dist(before[:3], [0.4, 0.1, 0.0]), abs=1e-9) and fault.size > 0.24
    assert feet.max_speeds[0] <= MAX_FOOT_SPEED * (1 + 1e-9)
    np.testing.assert_allclose(feet.poses[0], [0.4, 0.1, 0.0, 0.0], atol=1e-9)  # it got there, late
    assert feet.contact_names == "left,right"


def test_a_loaded_foot_that_slides_is_a_fault_once_per_contact() -> None:
    feet = PhysicalFeet(L, W)
    right = still(0.0, -0.1)
    hold_command(feet, 0.0, still(0.0, 0.1), right)
    t = DT
    for k in range(1, 11):  # 0.5 mm a tick: 5 mm over 0.1 s, far below the speed limit
        hold_command(feet, t, still(0.0005 * k, 0.1), right)
        feet.advance(t + DT)
        t = round(t + DT, 9)
    (fault,) = feet.recent_faults
    assert (fault.kind, fault.foot) == ("slide", "left")
    assert SLIDE_TOLERANCE < fault.size < SLIDE_TOLERANCE + 0.0006
    assert feet.poses[0, 0] == pytest.approx(0.005) and feet.fault_count == 1


def test_without_fresh_commands_a_foot_in_the_air_lands_along_the_last_command_then_both_stay() -> None:
    plan, source = reference("straight")
    swing = 4  # the right foot swings to footstep 4 (touchdown 3.4 s), the left stands on footstep 3
    t_stop = plan.steps[swing].t - 0.3
    feet = PhysicalFeet(L, W)
    t = plan.steps[0].t
    while t < t_stop - 1e-9:
        t = tick(feet, t, source)
    assert feet.contact_names == "left"
    feet.hold()  # the last command's horizon lifts the left foot at 3.5 s and lands it at 4.2 s
    heights = []
    for k in range(1, 301):
        feet.advance(t + k * DT)
        heights.append(feet.poses[1, 2])
    landed, stance = plan.steps[swing], plan.steps[swing - 1]
    np.testing.assert_array_equal(feet.poses[0], [stance.x, stance.y, 0.0, 0.0])  # never lifted again
    # Down where the last command lands it (it stops once it touches: within CONTACT_HEIGHT of the ground).
    np.testing.assert_allclose(feet.poses[1], [landed.x, landed.y, 0.0, 0.0], atol=5 * CONTACT_HEIGHT)
    assert feet.contact_names == "left,right" and feet.fault_count == 0
    heights = np.array(heights)
    k_down = int(np.argmax(heights <= CONTACT_HEIGHT))
    assert abs((t + (k_down + 1) * DT) - landed.t) <= 0.02  # it landed when the last command said
    assert heights[k_down - 20] > 0.02 and np.ptp(heights[k_down:]) == 0.0  # moving until then, still after
    # A command again: the feet move again.
    command(feet, t + 3.0, source)
    assert not feet.holding


def test_a_foot_on_the_ground_when_commands_stop_stays_there() -> None:
    plan, source = reference("straight")
    feet = PhysicalFeet(L, W)
    t = plan.steps[0].t
    while t < plan.steps[1].t + 0.05:  # double support before the first lift-off (1.1 s)
        t = tick(feet, t, source)
    poses = feet.poses.copy()
    feet.hold()
    feet.advance(t + 2.0)
    np.testing.assert_array_equal(feet.poses, poses)
    assert feet.contact_names == "left,right"


def test_the_yaw_turns_the_short_way_across_pi() -> None:
    feet = PhysicalFeet(L, W)
    hold_command(feet, 0.0, still(0.0, 0.1, yaw=3.1), still(0.0, -0.1))
    t = DT
    for k in range(1, 31):  # lifted (no slide) and turned to -3.1 rad (+0.083 rad) over 0.3 s
        yaw = 3.1 + (2 * np.pi - 6.2) * k / 30
        hold_command(feet, t, still(0.0, 0.1, 0.02, math.remainder(yaw, 2 * np.pi)), still(0.0, -0.1))
        feet.advance(t + DT)
        t = round(t + DT, 9)
    assert feet.fault_count == 0
    assert feet.poses[0, 3] == pytest.approx(2 * np.pi - 3.1)  # continuous: not -3.1 after a turn the long way


def test_with_no_foot_on_the_ground_there_is_no_support() -> None:
    feet = PhysicalFeet(L, W)
    hold_command(feet, 0.0, still(0.0, 0.1), still(0.0, -0.1))
    t = DT
    for k in range(1, 21):
        z = 0.001 * k
        hold_command(feet, t, still(0.0, 0.1, z), still(0.0, -0.1, z))
        feet.advance(t + DT)
        t = round(t + DT, 9)
    assert feet.support() is None and feet.contact_names == "none" and feet.in_contact == (False, False)


def test_a_late_command_goes_to_its_next_sample_rather_than_rushing() -> None:
    """A command issued a period ago arrives 0.5 ms before its first sample: the foot aims at the next one
    (rushing to the first would need 30 m/s: a jump)."""
    times = np.array([0.01, 0.11])
    poses = np.array([[still(0.01, 0.1, 0.02), still(0.11, 0.1, 0.02)], [still(0.0, -0.1)] * 2])
    velocities = np.zeros((2, 2, 4))
    velocities[0, :, 0] = 1.0
    for issued, jumps in ((0.0, 0), (None, 1)):
        feet = PhysicalFeet(L, W)
        hold_command(feet, -0.01, still(0.0, 0.1, 0.02), still(0.0, -0.1))
        feet.command(0.0095, times, poses, velocities, issued=issued)
        feet.advance(0.11)
        assert feet.fault_count == jumps
        assert feet.poses[0, 0] == pytest.approx(0.11)
    assert feet.max_speeds[0] == pytest.approx(MAX_FOOT_SPEED)


def test_a_foot_the_ground_stops_stays_on_it_with_commands_a_period_late() -> None:
    """Every command taken one period after it was issued (its first sample, the next tick, is then past): the
    feet go by the horizon's samples 0.1 s apart, whose interpolant dips below the ground at a touchdown. The
    ground stops the sole there (no vertical velocity nor acceleration left), so a landed foot stays down
    until at most one sample interval before its next lift-off (it bounced 49 µm, off the ground, when it kept
    the interpolant's upward acceleration)."""
    plan, source = reference("straight")
    feet = PhysicalFeet(L, W)
    t, issued, rows = plan.steps[0].t, None, []
    while t < plan.last_touchdown + 0.5:
        if issued is not None:
            times = np.concatenate([[issued + DT], issued + HORIZON])
            values = source.sample_values(times)
            feet.command(t, times, values[:, :, 0], values[:, :, 1], values[:, :, 2], issued=issued)
        issued = t
        feet.advance(t + DT)
        t = round(t + DT, 9)
        rows.append((t, feet.in_contact, feet.poses[:, 2].copy()))
    steps = plan.steps
    for i in range(2, len(steps)):  # each swing's touchdown, to that foot's next lift-off (or the end)
        side = FEET.index(steps[i].foot)
        until = steps[i + 1].t + DS - S.sampling_period if i + 1 < len(steps) else math.inf
        stance = [(at, contact[side], z[side]) for at, contact, z in rows if steps[i].t + DT - 1e-9 <= at <= until]
        down = [(round(at - steps[0].t, 3), z) for at, contact, z in stance if not contact]
        assert len(stance) >= 10 and not down, f"footstep {i}: off the ground (plan time s, height m) at {down[:3]}"
    assert feet.fault_count == 0


@pytest.mark.parametrize("times, poses, message", [
    ([0.1, 0.1], np.zeros((2, 2, 4)), "increase"),
    ([0.1], np.full((2, 1, 4), np.nan), "finite"),
    ([0.1], np.zeros((2, 2, 4)), "shape"),
])
def test_malformed_commands_are_refused(times, poses, message) -> None:
    feet = PhysicalFeet(L, W)
    with pytest.raises(ValueError, match=message):
        feet.command(0.0, times, poses, np.zeros_like(poses))
    assert not feet.known


# ------------------------------------------------------------------ offline: simulate_walk's feet
@pytest.mark.parametrize("name", ["straight", "turning"])
def test_simulated_walks_keep_the_zmp_on_the_soles_on_the_ground_with_no_jump(name: str) -> None:
    plan = load_plan(PLANS / f"{name}.yaml")
    result = simulate_walk(plan, S)
    print(f"{name}: max ZMP violation {result.max_zmp_violation * 1e3:.3f} mm, foot jumps {result.foot_jumps},"
          f" max foot speed {result.max_foot_speed:.3f} m/s")
    assert result.completed and result.max_zmp_violation <= 1e-3
    assert result.foot_jumps == 0 and result.max_foot_speed <= S.swing_max_speed
    summary = result.summary()
    assert summary["foot_jumps"] == 0 and summary["max_foot_speed_mps"] == result.max_foot_speed
    # The feet rows are where the feet are: on the footsteps, at rest, at the end.
    last = plan.steps[-2:]
    for step in last:
        side = FEET.index(step.foot)
        np.testing.assert_allclose(result.feet[-1, side], [step.x, step.y, 0.0, step.yaw], atol=1e-9)


def test_a_stance_foot_moved_by_a_new_plan_is_seen_offline() -> None:
    """The simulator's feet are physical too: a plan that moves the footstep a foot stands on by 0.225 m (the
    symptom of issue 19 case 2) makes that foot jump in the reference; the physical foot is counted as a jump
    and moves at the speed limit (the CSV's feet are where it is)."""
    plan = load_plan(PLANS / "straight.yaml")
    controller = WalkingController(S)
    t_move = plan.steps[0].t + 2.2  # the right foot stands on footstep 2, the left swings
    steps = list(plan.steps)
    s = steps[2]
    steps[2] = Footstep(s.foot, s.x + 0.225, s.y, s.yaw, s.t)

    def move(tick) -> None:
        if abs(tick.t - t_move) < DT / 2:
            controller.set_plan(FootstepPlan(tuple(steps)))

    result = simulate_walk(plan, S, controller=controller, on_tick=move, duration=3.0)
    assert result.foot_jumps >= 1 and result.max_foot_speed == pytest.approx(MAX_FOOT_SPEED)
    k = int(np.searchsorted(result.time, t_move + DT + 0.04))
    assert s.x + 0.05 < result.feet[k, 1, 0] < s.x + 0.2  # on its way at 3 m/s, 40 ms after the jump
    print(f"stance foot moved 0.225 m: {result.foot_jumps} jump(s), ZMP {result.max_zmp_violation * 1e3:.1f} mm"
          " outside the soles on the ground")


def test_a_footstep_moved_mid_swing_is_followed_continuously_and_landed_on() -> None:
    """Footstep(s) moved: the feet follow FeetTrajectory's retarget continuously (no fault), and land there."""
    plan, source = reference("straight")
    feet = PhysicalFeet(L, W)
    swing = 5
    t_move = plan.steps[swing].t - 0.3
    t = plan.steps[0].t
    while t < plan.steps[swing].t + 0.2:
        if abs(t - t_move) < DT / 2:
            steps = list(plan.steps)
            s = steps[swing]
            steps[swing] = Footstep(s.foot, s.x + 0.05, s.y + 0.03, s.yaw, s.t)
            source.update(t, FootstepPlan(tuple(steps)))
        t = tick(feet, t, source)
    s = plan.steps[swing]
    side = FEET.index(s.foot)
    np.testing.assert_allclose(feet.poses[side], [s.x + 0.05, s.y + 0.03, 0.0, s.yaw], atol=1e-9)
    assert feet.fault_count == 0
    assert feet.support().contains(np.array([s.x + 0.05, s.y + 0.03]))
