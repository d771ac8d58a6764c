"""A new plan against where the robot is and when it is now (ROS-free): plan_checks.admit_plan."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.exceptions import PlanError
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, same_walk, walking_plan
from lipm_mpc_ros.model import LipmModel
from lipm_mpc_ros.plan_checks import WalkPhase, admit_plan, check_swings, current_stance, viability_excess, walk_phase
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.timeline import FootGeometry, Timeline

S = ControllerSettings()
REST = np.zeros((2, 2))  # CoM at the origin, at rest


def test_a_plan_in_time_from_where_the_robot_stands_is_taken_as_it_is() -> None:
    plan = walking_plan().shifted(10.0)
    admission = admit_plan(plan, 10.0 + 1.1 - S.min_lift_off_lead, S, None, REST)
    assert admission.plan is plan and admission.shift == 0.0


def test_a_late_plan_is_shifted_to_lift_off_min_lift_off_lead_ahead() -> None:
    plan = walking_plan().shifted(10.0)
    admission = admit_plan(plan, 12.0, S, None, REST)  # lift-off was at 11.1
    assert admission.shift == pytest.approx(0.9 + S.min_lift_off_lead)
    assert admission.plan.steps[1].t + S.double_support_duration == pytest.approx(12.0 + S.min_lift_off_lead)


def test_a_stance_alone_is_never_late() -> None:
    stance = FootstepPlan(walking_plan().steps[:2]).shifted(-50.0)
    assert admit_plan(stance, 0.0, S, None, REST).shift == 0.0


def test_a_plan_far_from_the_com_or_the_feet_is_rejected() -> None:
    plan = walking_plan().shifted(10.0)
    with pytest.raises(PlanError, match="midpoint is 0.300 m from the CoM"):
        admit_plan(plan, 9.0, S, None, np.array([[0.3, 0.0], [0.0, 0.0]]))
    finished = walking_plan(start=(1.0, 0.0, 0.0))  # ended at x = 2.8 m
    with pytest.raises(PlanError, match="right foot is 2.800 m from where the robot's is"):
        admit_plan(plan, 20.0, S, finished, None)


def test_the_robot_walking_the_plan_already_takes_it_unshifted() -> None:
    """A restarted node given the latched plan again mid-walk: the robot's DCM is on the plan's reference."""
    plan = walking_plan()
    model = LipmModel()
    timeline = Timeline.from_plan(plan, FootGeometry(), model.omega)
    t = 2.4
    position, velocity = (v[0] for v in timeline.com_reference(np.array([t])))
    admission = admit_plan(plan, t, S, None, np.vstack([position, velocity]))
    assert admission.plan is plan


def test_mid_step_a_plan_is_spliced_onto_the_walk_and_must_land_after_now() -> None:
    walked = walking_plan()
    t = walked.steps[3].t + 0.4  # single support on step 3, step 4 swinging
    assert current_stance(walked, t, S.double_support_duration) == (walked.steps[3], walked.steps[4])
    follow = FootstepPlan((walked.steps[3], walked.steps[4],
                           Footstep("left", 1.0, 0.1, 0.0, walked.steps[4].t + 0.8)))
    admission = admit_plan(follow, t, S, walked, None)
    assert admission.kind == "continued" and admission.shift == 0.0
    assert admission.plan.steps == walked.steps[2:4] + follow.steps[1:]  # [walked 2, stance 3, landing, rest]
    assert admission.timeline.plan is admission.plan
    earlier = FootstepPlan((walked.steps[3], moved(walked.steps[4], t=-0.1)) + follow.steps[2:])
    assert admit_plan(earlier, t, S, walked, None).plan.steps[2].t == pytest.approx(walked.steps[4].t - 0.1)
    with pytest.raises(PlanError, match="not after now"):
        admit_plan(follow.shifted(-0.5), t, S, walked, None)


def moved(step: Footstep, x: float = 0.0, y: float = 0.0, yaw: float = 0.0, t: float = 0.0) -> Footstep:
    return Footstep(step.foot, step.x + x, step.y + y, step.yaw + yaw, step.t + t)


DS = S.double_support_duration
WALK = walking_plan()  # 0 R, 1 L t=1.0, 2 R t=1.8, 3 L 2.6, ..., 11 L 9.0 (close)


@pytest.mark.parametrize("t, kind, index", [
    (-1.0, "initial", 1), (1.05, "initial", 1), (1.1, "single", 1), (1.8, "double", 2), (1.899, "double", 2),
    (1.9, "single", 2), (2.599, "single", 2), (8.95, "single", 10), (9.0, "final", 11), (9.099, "final", 11),
    (9.1, "ended", 11), (50.0, "ended", 11)])
def test_walk_phase_follows_the_timing_model(t, kind, index) -> None:
    assert walk_phase(WALK, t, DS) == WalkPhase(kind, index)


@pytest.mark.parametrize("t", [1.8 + 1e-6, 1.85, 1.9 - 1e-3])
def test_in_a_double_support_a_continuing_plan_keeps_the_walked_timing_without_a_lead(t) -> None:
    """Both feet down after the touchdown of 1.8 s, lift-off at 1.9 s: a plan from [1, 2] stamped as walked
    continues the walk, even 1 ms before the lift-off (no min_lift_off_lead), with late_plan = reject too."""
    plan = FootstepPlan(WALK.steps[1:3] + (moved(WALK.steps[3], x=0.05), moved(WALK.steps[4], x=0.05)))
    for settings in (S, dataclasses.replace(S, late_plan="reject")):
        admission = admit_plan(plan, t, settings, WALK, None)
        assert admission.kind == "continued" and admission.shift == 0.0
        assert admission.plan.steps == WALK.steps[0:3] + plan.steps[2:]  # [walked 0, 1, 2, new…]


def test_in_a_double_support_a_plan_with_moved_stamps_is_a_new_start_with_the_lead() -> None:
    t = 1.85
    pause = FootstepPlan((WALK.steps[1], moved(WALK.steps[2], t=0.05)) + WALK.steps[3:])  # lift-off at 1.95 s
    admission = admit_plan(pause, t, S, WALK, None)
    assert admission.kind == "restarted"
    assert admission.plan.steps[1].t + DS == pytest.approx(t + S.min_lift_off_lead)
    with pytest.raises(PlanError, match="first lift-off is only 0.100 s ahead"):
        admit_plan(pause, t, dataclasses.replace(S, late_plan="reject"), WALK, None)


@pytest.mark.parametrize("t", [9.05, 9.1, 30.0])
def test_from_the_final_stance_or_after_the_walk_a_plan_is_a_new_start(t) -> None:
    final = FootstepPlan((WALK.steps[10], WALK.steps[11], Footstep("right", 2.0, -0.1, 0.0, 9.8),
                          Footstep("left", 2.0, 0.1, 0.0, 10.6)))
    admission = admit_plan(final, t, S, WALK, None)
    assert admission.kind == "restarted"
    assert admission.plan.steps[1].t + DS == pytest.approx(max(t + S.min_lift_off_lead, 9.0 + DS))
    assert admission.plan.steps[:2] == tuple(moved(s, t=admission.shift) for s in final.steps[:2])


def test_footsteps_on_the_ground_keep_their_walked_poses() -> None:
    """The plan walked as adapted has footstep 2 moved (reactive stepping); the new plan's copy is where it
    was planned (4 cm off, within max_stance_offset): the splice keeps the adapted pose and yaw."""
    adapted = FootstepPlan(WALK.steps[:2] + (moved(WALK.steps[2], y=-0.04, yaw=0.05),) + WALK.steps[3:])
    plan = FootstepPlan(WALK.steps[1:3] + WALK.steps[3:6])
    admission = admit_plan(plan, 1.85, S, adapted, None)
    assert admission.plan.steps[2] == adapted.steps[2]


def test_in_single_support_the_plan_starts_with_the_stance_foot() -> None:
    t = 2.2  # left foot in the air
    swapped = FootstepPlan((WALK.steps[3], moved(WALK.steps[2], t=1.2), moved(WALK.steps[3], t=1.6)))
    with pytest.raises(PlanError, match="starts with the right foot's footstep"):
        admit_plan(swapped, t, S, WALK, None)
    far = FootstepPlan((moved(WALK.steps[2], x=0.1),) + WALK.steps[3:])
    with pytest.raises(PlanError, match="initial stance: the right foot is 0.100 m from where the robot's is"):
        admit_plan(far, t, S, WALK, None)


def test_a_swing_too_fast_for_swing_max_speed_is_rejected() -> None:
    fast = walking_plan(step_length=0.4, single_support_duration=0.3)  # swings of 0.4 m, then 0.8 m, in 0.3 s
    with pytest.raises(PlanError, match="steps\\[2\\]: its swing of 0.400 m in 0.300 s would peak at 2.50 m/s"):
        admit_plan(fast.shifted(10.0), 9.0, S, None, REST)
    check_swings(fast, dataclasses.replace(S, swing_max_speed=5.1))  # allowed


def test_the_admission_timeline_is_used_once() -> None:
    """set_plan(admission.plan, admission.timeline) takes the timeline as it is (no second check); a timeline
    of other settings is rebuilt."""
    controller = WalkingController(S)
    admission = admit_plan(walking_plan(), -1.0, S, None, REST)
    controller.set_plan(admission.plan, admission.timeline)
    assert controller.timeline is admission.timeline
    other = admit_plan(walking_plan(), -1.0, dataclasses.replace(S, foot_width=0.12), None, REST)
    controller.set_plan(other.plan, other.timeline)
    assert controller.timeline is not other.timeline and controller.timeline.geometry == controller.geometry()


def test_a_long_plan_builds_its_support_polygons_only_when_used() -> None:
    plan = walking_plan(steps=997)
    timeline = Timeline.from_plan(plan, FootGeometry(), LipmModel().omega)
    built = lambda: sum(item is not False for item in timeline.polygons._items)  # noqa: E731
    assert len(timeline.polygons) == 2 * len(plan) - 3 and built() == 0
    timeline.halfplanes(np.linspace(5.0, 6.6, 17))  # a horizon's samples
    assert 0 < built() <= 6  # the 5 phases of the horizon, and the one before its first instant (a touchdown)


def test_viability_of_the_dcm() -> None:
    timeline = Timeline.from_plan(WALK, FootGeometry(), LipmModel().omega)
    reference = timeline.dcm_reference(np.array([2.2]))[0]
    assert viability_excess(timeline, 2.2, reference, 0.02, 1.5) < -0.02  # the walk as planned
    assert viability_excess(timeline, 2.2, reference + [0.0, 0.3], 0.0, 1.5) > 0.1  # pushed far sideways


def test_a_mid_walk_plan_the_robot_cannot_follow_is_rejected() -> None:
    """Single support on footstep 2 (the right foot), the CoM moving to the left foot's landing: a plan that
    delays that landing by 0.5 s would have the robot stand on one foot with its DCM outside it."""
    timeline = Timeline.from_plan(WALK, FootGeometry(), LipmModel().omega)
    t = 2.55
    com, velocity = (v[0] for v in timeline.com_reference(np.array([t])))
    late = FootstepPlan((WALK.steps[2], moved(WALK.steps[3], t=0.5)) + tuple(moved(s, t=0.5) for s in WALK.steps[4:]))
    with pytest.raises(PlanError, match="the robot could not follow it"):
        admit_plan(late, t, S, WALK, np.vstack([com, velocity]))
    on_time = FootstepPlan(WALK.steps[2:])
    assert admit_plan(on_time, t, S, WALK, np.vstack([com, velocity])).kind == "continued"


def test_a_resent_plan_is_the_same_walk() -> None:
    """A republisher's copy of the plan (a new object, rounding of the stamps and yaws) is the same walk; a
    footstep moved by 2 mm or a stamp moved is another (footsteps.same_walk, vectorized)."""
    plan = walking_plan(steps=997, turn_per_step=0.01)
    steps = list(plan.steps)
    copy = FootstepPlan(tuple(Footstep(s.foot, s.x + 1e-7, s.y, s.yaw + 2 * np.pi, s.t + 1e-10) for s in steps))
    assert same_walk(plan, copy)
    moved_one = steps.copy()
    moved_one[500] = moved(steps[500], y=0.002)
    assert not same_walk(plan, FootstepPlan(tuple(moved_one)))
    assert not same_walk(plan, plan.shifted(0.01)) and not same_walk(plan, FootstepPlan(plan.steps[:-1]))
