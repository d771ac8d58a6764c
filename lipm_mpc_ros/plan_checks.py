"""A new footstep plan checked against where the robot is and when it is now.

A plan is only as good as its first two footsteps (the initial stance: where
it assumes the feet are) and its first lift-off (when it assumes the weight
shift starts). :func:`admit_plan` compares them with the robot:

* **Where.** The robot's stance is that of the plan being walked, cut after
  the footstep in progress (:func:`current_stance`: the feet it stands on,
  or will stand on once the swing foot in the air has landed). Each foot of
  the new plan's initial stance must lie within ``max_stance_offset`` of the
  same foot there. Without a plan walked (standing where the CoM is), the
  initial stance's midpoint must lie within ``max_stance_offset`` of the
  CoM — unless the robot is walking that very plan already (a restarted
  node given the latched plan again): its DCM ``ξ = c + c'/ω`` then lies
  within ``max_stance_offset`` of the plan's DCM reference now, nearer than
  to the initial stance's midpoint, and the plan is taken as it is. A plan
  that fails is rejected: the MPC would put the ZMP where no foot is (a plan
  from x = 0 after a walk that ended at x = 1 m sent the CoM to x = 466 m).
* **When.** The first lift-off ``t_1 + ds`` (a plan of more than its
  initial stance) must lie at least
  ``min_lift_off_lead`` ahead: the weight has to move onto the stance foot
  before the other one lifts off. Measured with a standing exact LIPM robot:
  a plan that lifts off 0.1 s (one sampling period) after it arrives is
  walked, but the MPC gives its 10 mm ZMP margin up to 2 mm; 0.2 s keeps
  10 mm, 0.4-0.5 s keep 19 mm: the default lead is 0.5 s.
  A plan that comes later — latched delivery took up to 2.1 s in the
  project's measurements — is, with ``late_plan`` = ``shift``, moved in time
  as a whole so that its first lift-off is exactly ``min_lift_off_lead``
  ahead: safe while the robot stands in its initial stance, which the first
  check makes sure of, as long as no foot is in the air. With a foot in the
  air (single support of the plan walked) the new plan's first touchdown
  must not come before that foot lands (it is never shifted), and with
  ``late_plan`` = ``reject`` a late plan is rejected.

Units: s (the caller's clock), m, world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .exceptions import PlanError
from .footsteps import Footstep, FootstepPlan
from .model import LipmModel
from .settings import ControllerSettings
from .state_prediction import stopping_plan
from .timeline import FootGeometry, Timeline

#: Times this close (s) count as equal (rounding of stamps).
TIME_TOLERANCE: float = 1e-6


@dataclass(frozen=True)
class Admission:
    """A plan accepted to be walked.

    Attributes:
        plan: The plan to walk (shifted in time if it came late).
        shift: How far it was shifted, in s (0: as sent).
    """

    plan: FootstepPlan
    shift: float = 0.0


def current_stance(plan: FootstepPlan, t: float, double_support_duration: float) -> tuple[Footstep, Footstep]:
    """The two footsteps the robot walking ``plan`` stands on at ``t``, or will once the foot in the air lands."""
    cut = stopping_plan(plan, t, double_support_duration)
    steps = (plan if cut is None else cut[0]).steps
    return steps[-2], steps[-1]


def swing_touchdown(plan: FootstepPlan, t: float, double_support_duration: float) -> float | None:
    """Touchdown time of the foot in the air at ``t`` (single support of ``plan``), None with both feet down."""
    steps, ds = plan.steps, double_support_duration
    for i in range(1, len(steps) - 1):
        if steps[i].t + ds <= t < steps[i + 1].t:
            return steps[i + 1].t
    return None


def admit_plan(plan: FootstepPlan, t: float, settings: ControllerSettings, walked: FootstepPlan | None,
               com: np.ndarray | None) -> Admission:
    """``plan`` checked (and, late, shifted) against the robot at ``t`` (see the module docstring).

    Args:
        plan: The new plan.
        t: Now, in s.
        settings: Read for ``double_support_duration``, ``max_stance_offset``,
            ``late_plan``, ``min_lift_off_lead``.
        walked: The plan being walked (finished or not), None when standing without one.
        com: The CoM state (3, 2) or (2, 2) — position m, velocity m/s × (x, y) — if known; used without
            ``walked``.

    Raises:
        PlanError: with the reason, if the plan is rejected.
    """
    ds, limit = settings.double_support_duration, settings.max_stance_offset
    initial = plan.steps[:2]
    if walked is not None:
        stance = {step.foot: step for step in current_stance(walked, t, ds)}
        for step in initial:
            current = stance.get(step.foot)
            if current is None:
                continue
            offset = float(np.linalg.norm(step.position - current.position))
            if offset > limit:
                raise PlanError("initial stance", f"the {step.foot} foot is {offset:.3f} m from where the robot's is "
                                f"(({current.x:.3f}, {current.y:.3f}) m), more than max_stance_offset = {limit} m")
    elif com is not None:
        com = np.asarray(com, dtype=float)
        model = LipmModel(settings.com_height, settings.gravity)
        middle = (initial[0].position + initial[1].position) / 2.0
        dcm = com[0] + com[1] / model.omega
        geometry = FootGeometry(settings.foot_length, settings.foot_width, ds)
        reference = Timeline.from_plan(plan, geometry, model.omega).dcm_reference(np.array([t]))[0]
        walking = float(np.linalg.norm(dcm - reference))
        if walking <= limit and walking < float(np.linalg.norm(dcm - middle)):
            return Admission(plan)  # the robot walks this plan already
        offset = float(np.linalg.norm(middle - com[0]))
        if offset > limit:
            raise PlanError("initial stance", f"its midpoint is {offset:.3f} m from the CoM "
                            f"(({com[0, 0]:.3f}, {com[0, 1]:.3f}) m), more than max_stance_offset = {limit} m")
    lift_off = plan.steps[1].t + ds
    lead = lift_off - t
    landing = None if walked is None else swing_touchdown(walked, t, ds)
    if landing is not None:
        if plan.steps[1].t < landing - TIME_TOLERANCE:
            raise PlanError("t", f"its first touchdown ({plan.steps[1].t:.3f} s) comes before the foot in the air "
                            f"lands ({landing:.3f} s)")
        return Admission(plan)
    if len(plan) <= 2 or lead >= settings.min_lift_off_lead - TIME_TOLERANCE:
        return Admission(plan)  # nothing lifts off (a stance alone), or in time
    when = f"{-lead:.3f} s past" if lead < 0 else f"only {lead:.3f} s ahead"
    if settings.late_plan == "reject":
        raise PlanError("t", f"its first lift-off is {when}, less than min_lift_off_lead = "
                        f"{settings.min_lift_off_lead} s ahead")
    shift = settings.min_lift_off_lead - lead
    return Admission(plan.shifted(shift), shift)
