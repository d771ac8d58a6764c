"""Swing-foot trajectories (lipm_mpc_ros.swing_foot): timing, C2 across ticks, apex, touchdown, retargets.

The expectations are computed here from the plan and the timing model of
lipm_mpc_ros.timeline (lift-off of footstep i at t_{i-1} + ds, touchdown at
t_i), not from the module: which footstep a foot stands on, when it swings,
the jerk bound of a minimum-jerk swing (60 Δ / D³ horizontally, 384 H / D³
for the height 64 H s³ (1 - s)³).

The closed loop (issue 14's core matrix): on every example plan, unpushed
and pushed (0.2 m/s sideways in the single support of footstep 4, which makes
reactive stepping move footsteps by 3-5 cm), with ``step_adjustment`` off and
on, the feet as :func:`~lipm_mpc_ros.simulation.simulate_walk` drives them
(the plan actually walked at each tick) are C2 across ticks, peak at
``swing_height``, touch down at rest on the footsteps taken and stand still.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.exceptions import SettingsError
from lipm_mpc_ros.footsteps import FEET, Footstep, FootstepPlan, load_plan
from lipm_mpc_ros.settings import ControllerSettings, with_values
from lipm_mpc_ros.simulation import TRAJECTORY_HEADER, Push, RobotOptions, simulate_walk
from lipm_mpc_ros.state_prediction import stopping_plan
from lipm_mpc_ros.swing_foot import FeetTrajectory
from lipm_mpc_ros.timeline import FootGeometry

PLANS = sorted((Path(__file__).resolve().parents[1] / "config" / "plans").glob("*.yaml"))
DEFAULTS = ControllerSettings(solver_time_budget=1.0)  # a wall-clock budget would make the walks depend on the load
DT = DEFAULTS.control_period
DS = DEFAULTS.double_support_duration
H = DEFAULTS.swing_height


def ticks(plan: FootstepPlan, after: float = 0.5) -> np.ndarray:
    t0 = plan.steps[0].t
    return t0 + DT * np.arange(round((plan.last_touchdown + after - t0) / DT) + 1)


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def foot_steps(plan: FootstepPlan, foot: str) -> list[int]:
    return [i for i, s in enumerate(plan.steps) if s.foot == foot]


def stance_step(plan: FootstepPlan, foot: str, t: float) -> int | None:
    """The footstep ``foot`` stands on at ``t``, or None while it swings (timing model)."""
    mine = foot_steps(plan, foot)
    current = mine[0]
    for i in mine[1:]:
        lift = plan.steps[i - 1].t + DS
        if t >= plan.steps[i].t:
            current = i
        elif t > lift:
            return None
    return current


def walk(tracker: FeetTrajectory, times: np.ndarray, plan_at) -> tuple[np.ndarray, np.ndarray, list]:
    """Tick the tracker: per tick update(t, plan_at(t)) then sample(t).

    Returns the samples (ticks, 2 feet, 3 derivatives, 4 channels), the largest
    change of a tick's own sample across its update (the C2 gap at a switch),
    and the retargets.
    """
    values = np.empty((len(times), 2, 3, 4))
    gaps = np.zeros(len(times))
    events = []
    for k, t in enumerate(times):
        before = tracker.sample([t]).values[:, 0] if tracker.has_feet else None
        events += tracker.update(t, plan_at(t))
        values[k] = tracker.sample([t]).values[:, 0]
        if before is not None:
            gaps[k] = np.max(np.abs(values[k] - before))
    return values, gaps, events


def jerk_bound(plan: FootstepPlan, height: float) -> float:
    """Largest jerk of any channel of the nominal swings (at lift-off and touchdown)."""
    bound = 0.0
    for foot in FEET:
        mine = foot_steps(plan, foot)
        for a, b in itertools.pairwise(mine):
            duration = plan.steps[b].t - plan.steps[b - 1].t - DS
            if duration <= 0:
                continue
            step = plan.steps[b]
            delta = max(abs(step.x - plan.steps[a].x), abs(step.y - plan.steps[a].y),
                        abs(float(wrap(step.yaw - plan.steps[a].yaw))))
            bound = max(bound, 60.0 * delta / duration**3, 384.0 * height / duration**3)
    return bound


def assert_c2_across_ticks(values: np.ndarray, jerk: float) -> None:
    """Taylor bounds between consecutive ticks for a C2 trajectory whose jerk is at most ``jerk``."""
    p, v, a = values[:, :, 0], values[:, :, 1], values[:, :, 2]
    slack = 1e-9
    assert np.all(np.abs(np.diff(a, axis=0)) <= jerk * DT + slack), "acceleration jumps"
    assert np.all(np.abs(np.diff(v, axis=0) - a[:-1] * DT) <= jerk * DT**2 / 2 + slack), "velocity jumps"
    assert np.all(np.abs(np.diff(p, axis=0) - v[:-1] * DT - a[:-1] * DT**2 / 2) <= jerk * DT**3 / 6 + slack), \
        "position jumps"


def assert_derivatives_consistent(tracker: FeetTrajectory, t: float, eps: float = 1e-6) -> None:
    """Velocity and acceleration are the derivatives of the position (central differences at ``t``)."""
    mid, up, down = (tracker.sample([t + d]).values[:, 0] for d in (0.0, eps, -eps))
    np.testing.assert_allclose((up[:, 0] - down[:, 0]) / (2 * eps), mid[:, 1], atol=1e-4)
    np.testing.assert_allclose((up[:, 1] - down[:, 1]) / (2 * eps), mid[:, 2], atol=2e-2)


def assert_touchdowns(tracker: FeetTrajectory, plan: FootstepPlan) -> None:
    """Every footstep i >= 2 is reached at t_i within 1 mm, at rest (< 1 mm/s)."""
    for i, step in enumerate(plan.steps[2:], start=2):
        foot = tracker.sample([step.t])[step.foot]
        assert np.hypot(foot.position[0, 0] - step.x, foot.position[0, 1] - step.y) < 1e-3, i
        assert abs(foot.position[0, 2]) < 1e-3, i
        assert np.linalg.norm(foot.velocity[0]) < 1e-3, i
        assert abs(float(wrap(foot.yaw[0] - step.yaw))) < 1e-6, i


@pytest.mark.parametrize("path", PLANS, ids=[p.stem for p in PLANS])
def test_nominal_walk_on_every_example_plan(path):
    plan = load_plan(path)
    tracker = FeetTrajectory.from_settings(DEFAULTS)
    times = ticks(plan)
    values, gaps, events = walk(tracker, times, lambda t: plan)
    assert events == [] and tracker.jumps == 0
    assert gaps.max() == 0.0  # the same plan every tick: nothing changes at an update
    assert_c2_across_ticks(values, jerk_bound(plan, H) * 1.001)
    assert_touchdowns(tracker, plan)
    for side, foot in enumerate(FEET):
        mine = foot_steps(plan, foot)
        # A stance foot stands exactly on its footstep, at height 0, at rest.
        for k, t in enumerate(times):
            j = stance_step(plan, foot, t)
            if j is not None:
                s = plan.steps[j]
                assert values[k, side, 0, :3].tolist() == [s.x, s.y, 0.0], (foot, t)
                assert abs(float(wrap(values[k, side, 0, 3] - s.yaw))) < 1e-12
                assert np.all(values[k, side, 1:] == 0.0), (foot, t)
        # Each swing rises to swing_height (within 1 mm at the ticks; exactly at mid-swing) and no higher.
        for i in mine[1:]:
            lift, touchdown = plan.steps[i - 1].t + DS, plan.steps[i].t
            inside = (times > lift) & (times < touchdown)
            assert H - 1e-3 <= values[inside, side, 0, 2].max() <= H + 1e-12, (foot, i)
            apex = tracker.sample([(lift + touchdown) / 2])[foot]
            assert apex.position[0, 2] == pytest.approx(H, abs=1e-12)
            assert apex.velocity[0, 2] == pytest.approx(0.0, abs=1e-12)
        assert values[:, side, 0, 2].min() >= -1e-12
    for t in times[::7]:
        assert_derivatives_consistent(tracker, t)


@pytest.mark.parametrize("path", PLANS, ids=[p.stem for p in PLANS])
def test_horizon_samples_match_the_tick_samples(path):
    """Sampled ahead at the horizon's times, the reference is what those ticks will sample (fixed plan)."""
    plan = load_plan(path)
    tracker = FeetTrajectory.from_settings(DEFAULTS)
    tracker.update(plan.steps[0].t, plan)
    ahead = plan.steps[1].t + 0.05 + DEFAULTS.sampling_period * np.arange(1, DEFAULTS.horizon_steps + 1)
    horizon = tracker.sample(ahead).values
    for k, t in enumerate(ahead):
        np.testing.assert_array_equal(tracker.sample([t]).values[:, 0], horizon[:, k])


def test_swing_height_zero_shuffles():
    for path in PLANS:
        plan = load_plan(path)
        tracker = FeetTrajectory(DS, swing_height=0.0)
        values, _, _ = walk(tracker, ticks(plan), lambda t, plan=plan: plan)
        assert np.all(values[:, :, :, 2] == 0.0), path.stem  # z, its velocity and acceleration
        assert_touchdowns(tracker, plan)
        assert np.abs(values[:, :, 1, :2]).max() > 0.1  # the feet still travel


def moved(plan: FootstepPlan, i: int, dx: float, dy: float, dyaw: float = 0.0) -> FootstepPlan:
    steps = list(plan.steps)
    s = steps[i]
    steps[i] = Footstep(s.foot, s.x + dx, s.y + dy, s.yaw + dyaw, s.t)
    return FootstepPlan(tuple(steps))


def swing_window(plan: FootstepPlan, i: int) -> tuple[float, float]:
    return plan.steps[i - 1].t + DS, plan.steps[i].t


@settings(max_examples=60, deadline=None)
@given(
    plan_index=st.integers(0, len(PLANS) - 1),
    step_choice=st.floats(0.0, 1.0, exclude_max=True),
    fractions=st.lists(st.floats(0.05, 0.9), min_size=1, max_size=3),
    distances=st.lists(st.floats(0.1, 0.3), min_size=3, max_size=3),
    angles=st.lists(st.floats(-math.pi, math.pi), min_size=3, max_size=3),
    dyaws=st.lists(st.floats(-0.4, 0.4), min_size=3, max_size=3),
)
def test_retarget_mid_swing_stays_c2_and_lands_at_rest(plan_index, step_choice, fractions, distances, angles, dyaws):
    """The footstep of the foot in the air moves (once or several times) at random instants of its swing."""
    plan = load_plan(PLANS[plan_index])
    i = 2 + int(step_choice * (len(plan) - 2))
    lift, touchdown = swing_window(plan, i)
    foot = plan.steps[i].foot
    other = "right" if foot == "left" else "left"
    switches, current = [], plan
    for fraction, distance, angle, dyaw in zip(sorted(fractions), distances, angles, dyaws):
        current = moved(current, i, distance * math.cos(angle), distance * math.sin(angle), dyaw)
        switches.append((lift + fraction * (touchdown - lift), current))
    final = current

    def plan_at(t):
        walked = plan
        for start, p in switches:
            if t >= start:
                walked = p
        return walked

    times = ticks(plan)
    tracker = FeetTrajectory.from_settings(DEFAULTS)
    values, gaps, events = walk(tracker, times, plan_at)
    # Expected retargets: the ticks at which footstep i in effect moved (moves at one tick add up).
    targets = [np.array([plan_at(t).steps[i].x, plan_at(t).steps[i].y, plan_at(t).steps[i].yaw]) for t in times]
    moves = [(t, float(np.linalg.norm(targets[k][:2] - targets[k - 1][:2])))
             for k, t in enumerate(times) if k and np.any(targets[k] != targets[k - 1])]
    assert [(e.t, e.foot, e.step) for e in events] == [(t, foot, i) for t, _ in moves] and tracker.jumps == 0
    assert [e.shift for e in events] == pytest.approx([shift for _, shift in moves], abs=1e-9)
    assert gaps.max() < 1e-9, "the reference changed at a retarget tick: not C2"
    # Between retargets the trajectory is a fixed piecewise polynomial: derivatives consistent.
    for t in times[(times > lift) & (times < touchdown)][::8]:
        assert_derivatives_consistent(replayed(times, plan_at, t), t)
    # Lands on the footstep actually walked (the last move), at rest, at t_i; then stands there.
    assert_touchdowns(tracker, final)
    side, s = FEET.index(foot), final.steps[i]
    after = (times >= touchdown) & np.array([stance_step(final, foot, t) == i for t in times])
    assert np.all(values[after, side, 0, :3] == [s.x, s.y, 0.0])
    # The timing did not change: the height keeps its profile (apex swing_height), never below ground.
    inside = (times > lift) & (times < touchdown)
    assert values[inside, side, 0, 2].max() == pytest.approx(H, abs=1e-3)
    assert values[:, side, 0, 2].min() >= -1e-12
    # The other foot stands still (exactly) while this one swings.
    stance = plan.steps[stance_step(plan, other, (lift + touchdown) / 2)]
    assert np.all(values[inside, 1 - side, 0, :3] == [stance.x, stance.y, 0.0])
    assert np.all(values[inside, 1 - side, 1:] == 0.0)
    # Over-speed is what the replanned swing needs, measured here on a fine grid.
    for event in events:
        fine = np.linspace(event.t, touchdown, 400)
        speed = np.hypot(*replayed(times, plan_at, event.t).sample(fine)[foot].velocity[:, :2].T)
        assert event.peak_speed == pytest.approx(speed.max(), rel=0.02)
        assert event.over_speed == (event.peak_speed > DEFAULTS.swing_max_speed)


def replayed(times: np.ndarray, plan_at, t: float) -> FeetTrajectory:
    """A tracker ticked like the walk up to and including the tick ``t``: the reference as planned then."""
    tracker = FeetTrajectory.from_settings(DEFAULTS)
    for tick in times[times <= t]:
        tracker.update(tick, plan_at(tick))
    return tracker


def test_over_speed_flag_trips_only_when_the_retarget_needs_it():
    plan = load_plan(PLANS[[p.stem for p in PLANS].index("straight")])
    i = 3
    lift, touchdown = swing_window(plan, i)  # 1.9 s .. 2.6 s
    slow = FeetTrajectory.from_settings(DEFAULTS)
    slow.update(0.0, plan)
    (event,) = slow.update(lift + 0.1, moved(plan, i, 0.1, 0.0))
    assert not event.over_speed and slow.over_speed == 0 and 1.0 < event.peak_speed < DEFAULTS.swing_max_speed
    fast = FeetTrajectory.from_settings(DEFAULTS)
    fast.update(0.0, plan)
    (event,) = fast.update(touchdown - 0.15, moved(plan, i, 0.3, 0.0))
    # A rest-to-rest 0.3 m in 0.15 s peaks at 1.875 × 2 m/s; from the foot's forward speed it needs more.
    assert event.over_speed and fast.over_speed == 1 and event.peak_speed > 3.75
    assert fast.last_retarget == event and fast.max_retarget_speed == event.peak_speed
    assert_touchdowns(fast, moved(plan, i, 0.3, 0.0))  # applied anyway
    strict = FeetTrajectory(DS, H, swing_max_speed=0.05)
    strict.update(0.0, plan)
    (event,) = strict.update(lift + 0.1, moved(plan, i, 0.1, 0.0))
    assert event.over_speed


def test_a_new_object_with_the_same_footsteps_is_no_retarget():
    plan = load_plan(PLANS[0])
    tracker = FeetTrajectory.from_settings(DEFAULTS)
    tracker.update(0.0, plan)
    lift, _ = swing_window(plan, 2)
    assert tracker.update(lift + 0.2, FootstepPlan(tuple(plan.steps))) == ()
    assert tracker.retargets == 0 and tracker.jumps == 0


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.8])
def test_stopping_mid_swing_lands_the_foot_where_it_was_going(fraction):
    """The node's stopping_plan cut keeps the swing in progress: no retarget, no jump, lands at rest."""
    plan = load_plan(PLANS[[p.stem for p in PLANS].index("turning")])
    lift, touchdown = swing_window(plan, 4)
    t_stop = lift + fraction * (touchdown - lift)
    cut, _ = stopping_plan(plan, t_stop, DS)
    times = ticks(plan)
    tracker = FeetTrajectory.from_settings(DEFAULTS)
    values, gaps, events = walk(tracker, times, lambda t: plan if t < t_stop else cut)
    assert events == [] and tracker.jumps == 0 and gaps.max() == 0.0
    assert_c2_across_ticks(values, jerk_bound(plan, H) * 1.001)
    assert_touchdowns(tracker, cut)
    last = cut.steps[-1]
    assert tracker.sample([times[-1]])[last.foot].position[0].tolist() == [last.x, last.y, 0.0]


def test_yaw_turns_the_short_way_across_pi():
    steps = (Footstep("right", 0.0, -0.1, 3.0, 0.0), Footstep("left", 0.0, 0.1, 3.0, 1.0),
             Footstep("right", -0.2, -0.1, -3.0, 1.8), Footstep("left", -0.2, 0.1, -3.0, 2.6))
    plan = FootstepPlan(steps)
    tracker = FeetTrajectory.from_settings(DEFAULTS)
    values, _, _ = walk(tracker, ticks(plan), lambda t: plan)
    turn = 2 * math.pi - 6.0  # from 3.0 to -3.0 the short way: +0.283 rad
    for side in range(2):
        yaw = values[:, side, 0, 3]
        assert np.all(np.diff(yaw) >= -1e-12) and yaw[-1] - yaw[0] == pytest.approx(turn, abs=1e-9)
    assert_touchdowns(tracker, plan)


def test_settings_swing_fields():
    assert (DEFAULTS.swing_height, DEFAULTS.swing_max_speed) == (0.05, 2.0)
    assert with_values(DEFAULTS, {"swing_height": 0.0}).swing_height == 0.0
    for name, value in (("swing_height", -0.01), ("swing_max_speed", 0.0), ("swing_height", 2.0)):
        with pytest.raises(SettingsError, match=name):
            with_values(DEFAULTS, {name: value})
    tracker = FeetTrajectory.from_settings(dataclasses.replace(DEFAULTS, swing_height=0.08, swing_max_speed=1.5))
    assert (tracker.swing_height, tracker.swing_max_speed) == (0.08, 1.5)


def test_no_feet_before_a_plan_and_none_keeps_them():
    tracker = FeetTrajectory.from_settings(DEFAULTS)
    with pytest.raises(RuntimeError):
        tracker.sample([0.0])
    plan = load_plan(PLANS[0])
    tracker.update(0.0, plan)
    lift, touchdown = swing_window(plan, 2)
    before = tracker.sample([lift + 0.3, touchdown]).values
    assert tracker.update(lift + 0.3, None) == ()
    np.testing.assert_array_equal(tracker.sample([lift + 0.3, touchdown]).values, before)


@pytest.mark.parametrize("push", [None, Push(2.2, 0.1, -0.1)], ids=["unpushed", "pushed"])
def test_simulated_walk_records_the_feet(push):
    """simulate_walk's feet rows are the swing references at each tick; the CSV rows carry them."""
    plan = load_plan(PLANS[[p.stem for p in PLANS].index("turning")])
    robot = RobotOptions(pushes=(push,) if push else ())
    result = simulate_walk(plan, DEFAULTS, robot, duration=plan.last_touchdown + 0.2)
    assert result.feet.shape == (len(result.time), 2, 4)
    reference = FeetTrajectory.from_settings(DEFAULTS)
    reference.update(result.time[0], plan)
    np.testing.assert_allclose(result.feet, reference.poses(result.time), atol=1e-12)
    rows = result.trajectory_rows()
    header = TRAJECTORY_HEADER.split(",")
    assert rows.shape == (len(result.time), len(header))
    np.testing.assert_array_equal(rows[:, header.index("com_ax"):header.index("com_ay") + 1], result.com_acceleration)
    np.testing.assert_array_equal(rows[:, header.index("right_z")], result.feet[:, 1, 2])
    for i, step in enumerate(plan.steps[2:], start=2):
        k = int(np.argmin(np.abs(result.time - step.t)))
        side = FEET.index(step.foot)
        assert np.hypot(*(result.feet[k, side, :2] - step.position)) < 1e-3, i


def test_plot_draws_the_feet(tmp_path):
    """plot_walk with the feet rows: a third panel (their height) and their paths; a wrong shape is refused."""
    from lipm_mpc_ros.plotting import plot_walk

    plan = load_plan(PLANS[[p.stem for p in PLANS].index("turning")])
    result = simulate_walk(plan, DEFAULTS, duration=3.0)
    geometry = FootGeometry()
    with_feet, without = tmp_path / "feet.png", tmp_path / "plain.png"
    plot_walk(with_feet, plan, geometry, result.time, result.com, result.zmp, feet=result.feet)
    plot_walk(without, plan, geometry, result.time, result.com, result.zmp)
    assert with_feet.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert with_feet.stat().st_size > without.stat().st_size  # more drawn: the feet paths and height panel
    with pytest.raises(ValueError, match="feet"):
        plot_walk(tmp_path / "bad.png", plan, geometry, result.time, result.com, result.zmp, feet=result.feet[:, 0])


# ------------------------------------------- the closed loop: pushes and reactive stepping (issue 14, core)
#: A lateral push (m/s) at mid single support of footstep 4 (t = 3.05 s on every example plan): large
#: enough that reactive stepping moves footsteps (by 3-5 cm) on each of them.
PUSH = Push(3.05, 0.0, -0.2)
#: With fixed footsteps the same push, smaller: the fixed MPC loses 0.2 m/s on the straight plan (it fell there
#: before too, unseen: the simulation ran on; it now stops once the robot is down) and keeps 0.15.
FIXED_PUSH = Push(3.05, 0.0, -0.15)
#: The lateral plan closes its feet to 0.10 m: stepping's no-crossing width must allow its own footsteps.
STEPPING_OVERRIDES = {"step_adjustment": True, "min_step_width": 0.08}


def retarget_jerk_bound(state: np.ndarray, target: np.ndarray, remaining: float) -> float:
    """Largest jerk of a quintic from ``state`` (3, c) to rest at ``target`` (c,) after ``remaining`` s.

    The quintic's jerk 6 c3 + 24 c4 τ + 60 c5 τ² is bounded on [0, D] by
    (780 |h| + 408 |v0| D + 75 |a0| D²) / D³ (h = target - p0: its coefficients'
    magnitudes summed).
    """
    p0, v0, a0 = state
    d = remaining
    return float(np.max((780 * np.abs(target - p0) + 408 * np.abs(v0) * d + 75 * np.abs(a0) * d**2) / d**3))


def closed_loop_feet(plan: FootstepPlan, settings: ControllerSettings, push: Push | None):
    """simulate_walk with the feet followed at each tick as it follows them (the plan actually walked).

    Returns the result, the samples per tick (ticks, 2, 3, 4), the largest change of a tick's sample
    across its update, the jerk the C2 check allows between ticks k and k + 1 per foot (ticks - 1, 2, 1):
    the nominal swings' bound, or from a retarget to its touchdown the replanned quintic's, the
    retargets and the tracker.
    """
    controller = WalkingController(settings)
    tracker = FeetTrajectory.from_settings(settings)
    values, gaps, events, retargets, seen = [], [], [], [], {}
    t0 = plan.steps[0].t

    def on_tick(tick) -> None:
        walked = controller.adapted_plan
        before = tracker.sample_values([tick.t])[:, 0] if tracker.has_feet else None
        new = tracker.update(tick.t, walked)
        now = tracker.sample_values([tick.t])[:, 0]
        gaps.append(0.0 if before is None else float(np.max(np.abs(now - before))))
        values.append(now)
        if walked is not None and walked.steps not in seen:
            seen[walked.steps] = jerk_bound(walked, settings.swing_height)
        for event in new:
            step, side = walked.steps[event.step], FEET.index(event.foot)
            target = np.array([step.x, step.y, 0.0, now[side, 0, 3] + float(wrap(step.yaw - now[side, 0, 3]))])
            retargets.append((len(values) - 1, round((step.t - t0) / DT), side,
                              retarget_jerk_bound(now[side], target, event.remaining)))
        events.extend(new)

    result = simulate_walk(plan, settings, RobotOptions(pushes=(push,) if push else ()),
                           duration=plan.last_touchdown - t0 + 0.5, controller=controller, on_tick=on_tick)
    nominal = max(seen.values()) * 1.001
    jerk = np.full((len(values) - 1, 2, 1), nominal)
    for start, end, side, bound in retargets:  # in time order: from a retarget on, its quintic is followed
        jerk[start:end, side] = max(nominal, bound * 1.001)
    return result, np.array(values), np.array(gaps), jerk, events, tracker


@pytest.mark.parametrize("stepping", [False, True], ids=["fixed", "stepping"])
@pytest.mark.parametrize("push", [None, PUSH], ids=["unpushed", "pushed"])
@pytest.mark.parametrize("path", PLANS, ids=[p.stem for p in PLANS])
def test_closed_loop_feet_on_every_example_plan(path, push, stepping):
    """The feet as simulate_walk drives them (the plan walked at each tick): C2 across ticks, apex at
    swing_height, every touchdown on the footstep actually taken at rest, stance feet still."""
    plan = load_plan(path)
    settings = with_values(DEFAULTS, STEPPING_OVERRIDES) if stepping else DEFAULTS
    if push is not None and not stepping:
        push = FIXED_PUSH
    result, values, gaps, jerk, events, tracker = closed_loop_feet(plan, settings, push)
    assert not result.fell, "the walk fell: the feet of a fallen walk say nothing"
    times, taken = result.time, result.steps_taken
    # The simulation's feet (its CSV / plot rows) are where its physical feet are: on these references at every
    # tick (to rounding where a retarget replans a swing from the foot's state at that tick).
    np.testing.assert_allclose(result.feet, values[:, :, 0].reshape(len(times), 2, 4), rtol=0, atol=1e-12)
    assert result.foot_jumps == 0
    moves = [float(np.hypot(a.x - b.x, a.y - b.y)) for a, b in zip(taken.steps, plan.steps, strict=True)]
    if stepping and push is not None:
        assert max(moves) > 0.01, "the push did not make reactive stepping move a footstep"
    else:
        assert max(moves) == 0.0 and events == []
    assert [(s.foot, s.t) for s in taken.steps] == [(s.foot, s.t) for s in plan.steps]  # positions move, not times
    # C2: no change at an update (a retarget starts from the foot's state), bounded differences across ticks.
    assert tracker.jumps == 0
    assert gaps.max() < 1e-9, "the reference changed at an update: not C2"
    assert_c2_across_ticks(values, jerk)
    for side, foot in enumerate(FEET):
        mine = foot_steps(taken, foot)
        for k, t in enumerate(times):  # a stance foot stands exactly on the footstep taken, at rest
            j = stance_step(taken, foot, t)
            if j is not None:
                s = taken.steps[j]
                assert values[k, side, 0, :3].tolist() == [s.x, s.y, 0.0], (foot, t)
                assert abs(float(wrap(values[k, side, 0, 3] - s.yaw))) < 1e-12, (foot, t)
                assert np.all(values[k, side, 1:] == 0.0), (foot, t)
        for i in mine[1:]:
            lift, touchdown = taken.steps[i - 1].t + DS, taken.steps[i].t
            inside = (times > lift) & (times < touchdown)
            assert abs(values[inside, side, 0, 2].max() - H) <= 1e-3, (foot, i)  # the apex, at the ticks
            (k,) = np.flatnonzero(np.abs(times - touchdown) < 1e-9)  # touchdown: on the footstep taken, at rest
            s = taken.steps[i]
            assert np.hypot(values[k, side, 0, 0] - s.x, values[k, side, 0, 1] - s.y) < 1e-3, (foot, i)
            assert abs(values[k, side, 0, 2]) < 1e-3 and np.linalg.norm(values[k, side, 1, :3]) < 1e-3, (foot, i)
        assert values[:, side, 0, 2].min() >= -1e-12
