"""A new plan against where the robot is and when it is now (ROS-free): plan_checks.admit_plan."""

from __future__ import annotations

import numpy as np
import pytest

from lipm_mpc_ros.exceptions import PlanError
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, walking_plan
from lipm_mpc_ros.model import LipmModel
from lipm_mpc_ros.plan_checks import admit_plan, current_stance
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


def test_mid_step_a_plan_must_not_touch_down_before_the_swing_foot_lands() -> None:
    walked = walking_plan()
    t = walked.steps[3].t + 0.4  # single support on step 3, step 4 swinging
    assert current_stance(walked, t, S.double_support_duration) == (walked.steps[3], walked.steps[4])
    follow = FootstepPlan((walked.steps[3], walked.steps[4],
                           Footstep("left", 1.0, 0.1, 0.0, walked.steps[4].t + 0.8)))
    assert admit_plan(follow, t, S, walked, None).plan is follow
    early = follow.shifted(-0.2)
    with pytest.raises(PlanError, match="before the foot in the air lands"):
        admit_plan(early, t, S, walked, None)
