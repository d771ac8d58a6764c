"""A new footstep plan checked against where the robot is and when it is now, and spliced onto the walk.

:func:`admit_plan` takes a plan as it arrives (a plan file, the ``footstep_plan`` topic) and returns the plan
to walk from now (:class:`Admission`), or rejects it with the reason (:class:`~lipm_mpc_ros.exceptions.PlanError`).
It runs once per plan, in time linear in the plan (about 5 ms for 1000 footsteps): its
:attr:`Admission.timeline` is what :meth:`~lipm_mpc_ros.controller.WalkingController.set_plan` needs, so the
plan is not checked twice.

Timing model (:mod:`~lipm_mpc_ros.timeline`; ``ds`` = ``double_support_duration``): footstep ``i`` touches
down at ``t_i``; after a touchdown both feet are down for ``ds``, then the other foot swings (lifts off at
``t_i + ds``) until it touches down at ``t_{i+1}``; the first two footsteps are the initial stance (both feet
down until ``t_1 + ds``).

Standing without a plan
-----------------------
(No plan walked yet.) The plan's initial stance (``steps[0]``, ``steps[1]``) is where it assumes the feet
are: its midpoint must lie within ``max_stance_offset`` of the CoM — unless the robot is walking that very
plan already (a restarted node given the latched plan again): its DCM ``ξ = c + c'/ω`` then lies within
``max_stance_offset`` of the plan's DCM reference now, nearer than to the initial stance's midpoint, and the
plan is taken as it is. A plan that fails is rejected: the MPC would put the ZMP where no foot is (a plan
from x = 0 after a walk that ended at x = 1 m sent the CoM to x = 466 m). Its first lift-off
``t_1 + ds`` must lie at least ``min_lift_off_lead`` ahead (see *When a lead is needed*).

A plan arriving while a plan is walked (the mid-walk format)
------------------------------------------------------------
Its touchdown times are on the same clock as the plan walked (the node's clock; in ``simulate``, the plan
files' clock). Its first two entries are the robot's current stance as the plan walked has it at the
arrival time ``t`` (:func:`current_stance`, :func:`walk_phase`): ``steps[0]`` the footstep **before the
last** one that landed or is landing, ``steps[1]`` **the last** one, in that order (so ``steps[0]``'s foot is
the one that swings next); then the rest of the walk, feet alternating. With ``i`` the last footstep of the
plan walked that touched down by ``t`` (``t_i <= t``):

* **A foot in the air** (``t_i + ds <= t < t_{i+1}``: single support on footstep ``i``, the other foot
  swinging to footstep ``i+1``): ``steps[0]`` = the stance foot's footstep (its pose within
  ``max_stance_offset`` of where that foot stands; its stamp is not used), ``steps[1]`` = **the swing foot's
  landing**: where (x, y, yaw) and when (``t``) that foot is to touch down — both used: the landing may move,
  turn, come earlier or later. The swing in progress is kept and retargeted C2 from the foot's state at the
  arrival to that landing (as reactive stepping does, :meth:`~lipm_mpc_ros.swing_foot.FeetTrajectory.update`);
  the ZMP stays on the stance sole until then. Rejected: a landing not after now; a retargeted swing faster
  than ``swing_max_speed`` (x, y and z together: a plan arriving 1 ms before a touchdown that moves the
  landing), or that would slide its sole on the ground (a foot about to land sent elsewhere); a landing
  moved or delayed so late that the robot cannot follow (its DCM, see below).
* **Both feet down** (``t_i <= t < t_i + ds``: the double support after touchdown ``i``; or the initial stance
  before its lift-off ``t_1 + ds``; or the final stance, or standing after the walk ended): ``steps[0]``,
  ``steps[1]`` = the two footsteps the feet stand on, ``steps[1]`` the one that landed last (footstep ``i``);
  poses within ``max_stance_offset`` of where the feet are. ``steps[1].t`` is that footstep's touchdown time
  as the plan walked has it (``t_i``): the next lift-off is at ``steps[1].t + ds``. With the walk going on
  (the plan walked has a footstep after this stance) and ``steps[1].t`` equal to the walked ``t_i`` (to
  1 µs), the walk **continues** with the walked timing, whatever the lead: no shift (a plan arriving 1 ms
  before a lift-off lifts off then). Otherwise (``steps[1].t`` moved: a pause; the final stance; after the
  walk ended; the feet in the other order) it is a **new start** from this stance: the lead rule below.

Example (``config/plans/straight.yaml``, ``ds`` = 0.1 s): at 2.2 s the left foot is in the air (lift-off
1.9 s, landing at (0.4, 0.1) at 2.6 s): send ``[right (0.2, -0.1) (any stamp), left landing (x, y, yaw, t),
right …, left …]``; at 2.65 s both feet are down since 2.6 s: send ``[right (0.2, -0.1), left (0.4, 0.1)
t = 2.6, right …]``, the right foot lifts off at 2.7 s.

The plan walked from then on is the new plan **spliced** onto the walked one (:attr:`Admission.plan`): the
footsteps on the ground keep their poses and stamps from the plan walked as adapted (where the feet really
are; the new plan's copies only have to be near them), with the walked footstep before them kept so that the
timeline and the feet continue the walk exactly: ``[walked i-1, walked i, new landing, new rest…]`` in single
support, ``[walked i-2, walked i-1, walked i, new rest…]`` when a double support continues (``[walked 0,
walked 1, new rest…]`` on the initial stance), ``[walked stance with the new stamps, new rest…]`` for a new
start. A plan of the stance alone stops the walk there (in single support, once the swing foot has landed).

Whatever the phase, with the CoM state known the robot must be able to follow the plan: its DCM
``ξ = c + c'/ω`` must lie where a ZMP inside the soles of the next ``max(1.5 s, N T)`` (shrunk by
``zmp_margin`` + :data:`VIABILITY_ALLOWANCE`) keeps it bounded (:func:`viability_excess`), else the plan is
rejected ("the robot could not follow it").

When a lead is needed
---------------------
A lift-off needs the weight on the other foot first. Walking on, the plan walked already moves it there for
its next lift-off: a continuing plan keeps that timing and needs no lead. From a standstill (the initial
stance of a first plan, the final stance, after the walk ended, or a plan that moves the next lift-off)
the first lift-off ``steps[1].t + ds`` must lie at least ``min_lift_off_lead`` ahead. Measured with a standing
exact LIPM robot: a plan that lifts off 0.1 s (one sampling period) after it arrives is walked, but the MPC
gives its 10 mm ZMP margin up to 2 mm; 0.2 s keeps 10 mm, 0.4-0.5 s keep 19 mm: the default lead is 0.5 s. A
plan that comes later — latched delivery took up to 2.1 s in the project's measurements — is, with
``late_plan`` = ``shift``, moved in time as a whole so that its first lift-off is exactly
``min_lift_off_lead`` ahead (safe: both feet are down on the stance it starts from, which the checks make
sure of); with ``late_plan`` = ``reject`` it is rejected.

Every admitted plan also meets the limits (``max_plan_steps`` as sent, ``max_step_length``), the reach
limits with ``step_adjustment`` (from its first new footstep), the timing model, and its swings
``swing_max_speed`` (a nominal swing of ``d`` m over ``D`` s peaks at ``1.875 d / D``).

Units: s (the caller's clock), m, rad, world frame.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .exceptions import PlanError
from .footstep_reach import check_reach
from .footsteps import Footstep, FootstepPlan
from .model import LipmModel
from .settings import ControllerSettings
from .swing_foot import FeetTrajectory, Retarget
from .timeline import FootGeometry, Timeline

#: Times this close (s) count as equal (rounding of stamps).
TIME_TOLERANCE: float = 1e-6
#: The robot must be able to stop at the first touchdown this far ahead (s) or more (:func:`viability_excess`).
VIABILITY_WINDOW: float = 1.5
#: Room (m) the DCM check keeps inside the soles beyond ``zmp_margin``: the MPC's ZMP is continuous and
#: constrained at its samples only, so it needs more than the LP's ideal ZMP. Measured on straight.yaml with
#: mid-swing replans (landings moved by up to 0.15 m, 0.08 m sideways, 0.2 s earlier or 0.3 s later): the
#: three the MPC lost were viable by 1-3 mm with 10 mm of room and not with 20 mm; all it walked, with 20 mm
#: but one (viable with 10 mm by 3 mm, rejected: the check is on the safe side).
VIABILITY_ALLOWANCE: float = 0.01
#: A retargeted swing may move its sole this far (m) while in contact with the ground (rounding), no more.
SLIDE_TOLERANCE: float = 1e-4
#: Peak speed of a minimum-jerk rest-to-rest move per m/s of mean speed (``max 30 s²(1-s)²``).
NOMINAL_PEAK_FACTOR: float = 1.875

Phase = Literal["initial", "double", "single", "final", "ended"]


@dataclass(frozen=True)
class WalkPhase:
    """Where a robot walking a plan is at ``t`` (the timing model of :mod:`~lipm_mpc_ros.timeline`).

    Attributes:
        kind: ``initial`` (both feet on the initial stance, before its lift-off), ``double`` (double support
            after touchdown ``index``, a footstep follows), ``single`` (on footstep ``index``, the foot of
            ``index + 1`` in the air), ``final`` (double support after the last touchdown), ``ended``
            (standing on the last two footsteps after it).
        index: The last footstep that touched down by ``t`` (at least 1).
    """

    kind: Phase
    index: int

    @property
    def stance(self) -> tuple[int, int]:
        """Indices of the current stance: the feet stood on, or in single support [stance, landing]."""
        return (self.index, self.index + 1) if self.kind == "single" else (self.index - 1, self.index)

    @property
    def walking_on(self) -> bool:
        """Whether a footstep follows the current stance in the plan (the walk goes on)."""
        return self.kind in ("initial", "double", "single")


def walk_phase(plan: FootstepPlan, t: float, double_support_duration: float) -> WalkPhase:
    """The phase of ``plan`` at ``t`` (s) (see :class:`WalkPhase`); O(log n)."""
    times = plan.values[:, 3]
    last = len(times) - 1
    i = max(1, int(np.searchsorted(times, t, "right")) - 1)
    in_double = t < times[i] + double_support_duration
    if i == last:
        return WalkPhase("final" if in_double and last >= 2 else "ended", i)
    if in_double:
        return WalkPhase("initial" if i == 1 else "double", i)
    return WalkPhase("single", i)


def current_stance(plan: FootstepPlan, t: float, double_support_duration: float) -> tuple[Footstep, Footstep]:
    """The two footsteps the robot walking ``plan`` stands on at ``t``, or will once the foot in the air lands."""
    first, second = walk_phase(plan, t, double_support_duration).stance
    return plan.steps[first], plan.steps[second]


def swing_touchdown(plan: FootstepPlan, t: float, double_support_duration: float) -> float | None:
    """Touchdown time of the foot in the air at ``t`` (single support of ``plan``), None with both feet down."""
    phase = walk_phase(plan, t, double_support_duration)
    return plan.steps[phase.index + 1].t if phase.kind == "single" else None


@dataclass(frozen=True)
class Admission:
    """A plan accepted to be walked.

    Attributes:
        plan: The plan to walk from now: as sent (shifted if it came late), or spliced onto the plan walked
            (see the module docstring).
        shift: How far it was shifted, in s (0: as sent).
        timeline: The timeline of ``plan`` under the settings it was admitted with: give it to
            :meth:`~lipm_mpc_ros.controller.WalkingController.set_plan` (no second check).
        kind: ``new`` (no plan walked), ``continued`` (spliced, walked timing kept), ``restarted`` (a new start
            from the current stance).
        retargets: The swings in progress that walking it replans (the foot in the air lands elsewhere or at
            another time).
    """

    plan: FootstepPlan
    shift: float = 0.0
    timeline: Timeline | None = None
    kind: Literal["new", "continued", "restarted"] = "new"
    retargets: tuple[Retarget, ...] = field(default_factory=tuple)


def _offset_check(new: Footstep, current: Footstep, limit: float) -> None:
    offset = float(np.hypot(new.x - current.x, new.y - current.y))
    if offset > limit:
        raise PlanError("initial stance", f"the {new.foot} foot is {offset:.3f} m from where the robot's is "
                        f"(({current.x:.3f}, {current.y:.3f}) m), more than max_stance_offset = {limit} m")


def _moved(step: Footstep, t: float) -> Footstep:
    return Footstep(step.foot, step.x, step.y, step.yaw, t)


def _lead(plan: FootstepPlan, t: float, settings: ControllerSettings) -> float:
    """The shift (s) that gives ``plan``'s first lift-off ``min_lift_off_lead`` from ``t`` (0: in time).

    Raises:
        PlanError: if it is late and ``late_plan`` is ``reject``.
    """
    lead = plan.steps[1].t + settings.double_support_duration - t
    if len(plan) <= 2 or lead >= settings.min_lift_off_lead - TIME_TOLERANCE:
        return 0.0  # nothing lifts off (a stance alone), or in time
    if settings.late_plan == "reject":
        when = f"{-lead:.3f} s past" if lead < 0 else f"only {lead:.3f} s ahead"
        raise PlanError("t", f"its first lift-off is {when}, less than min_lift_off_lead = "
                        f"{settings.min_lift_off_lead} s ahead")
    return settings.min_lift_off_lead - lead


@dataclass(frozen=True)
class _Splice:
    plan: FootstepPlan
    shift: float
    kind: Literal["new", "continued", "restarted"]
    first: int  # index of its first new footstep
    first_swing: int  # index of the first footstep reached by a nominal swing (not the one in progress)
    offset: int = 0  # index in the plan as sent minus index in the spliced plan, of the new footsteps

    def renumbered(self, error: PlanError) -> PlanError:
        """``error`` naming the footstep as the plan was sent (``steps[k]`` of the spliced plan is another)."""
        match = re.fullmatch(r"steps\[(\d+)\](.*)", error.field)
        if match is None or not self.offset:
            return error
        k = max(0, int(match.group(1)) + self.offset)
        return PlanError(f"steps[{k}]{match.group(2)}", error.reason)


def _splice(plan: FootstepPlan, t: float, settings: ControllerSettings, walked: FootstepPlan) -> _Splice:
    """``plan`` spliced onto ``walked`` at ``t`` (see the module docstring)."""
    ds, limit = settings.double_support_duration, settings.max_stance_offset
    phase = walk_phase(walked, t, ds)
    w, p = walked.steps, plan.steps
    first, second = phase.stance
    if phase.kind == "single":
        stance, landing = w[first], w[second]
        if p[0].foot != stance.foot:
            raise PlanError("steps[0].foot", f"the {landing.foot} foot is in the air (landing at {landing.t:.3f} s):"
                            f" a plan then starts with the {stance.foot} foot's footstep (the stance), then the"
                            f" {landing.foot} foot's landing")
        _offset_check(p[0], stance, limit)
        if p[1].t <= t + TIME_TOLERANCE:
            raise PlanError("steps[1].t", f"the {landing.foot} foot in the air would land at {p[1].t:.3f} s,"
                            f" not after now ({t:.3f} s)")
        return _Splice(FootstepPlan((w[first - 1], stance) + p[1:]), 0.0, "continued", 2, 3, -1)
    # Both feet down.
    by_foot = {w[first].foot: w[first], w[second].foot: w[second]}
    for k in (0, 1):
        _offset_check(p[k], by_foot[p[k].foot], limit)
    continuing = (phase.walking_on and p[1].foot == w[second].foot
                  and abs(p[1].t - w[second].t) <= TIME_TOLERANCE)
    if continuing:
        history = w[max(first - 1, 0):second + 1]
        return _Splice(FootstepPlan(history + p[2:]), 0.0, "continued", len(history), len(history), 2 - len(history))
    restarted = FootstepPlan((_moved(by_foot[p[0].foot], p[0].t), _moved(by_foot[p[1].foot], p[1].t)) + p[2:])
    shift = _lead(restarted, t, settings)
    return _Splice(restarted.shifted(shift) if shift else restarted, shift, "restarted", 2, 2)


def check_swings(plan: FootstepPlan, settings: ControllerSettings, first: int = 2) -> None:
    """Reject a plan whose nominal swings to footsteps ``first..`` would be faster than ``swing_max_speed``.

    Raises:
        PlanError: naming the footstep.
    """
    values = plan.values
    first = max(first, 2)
    if first >= len(values):
        return
    distance = np.hypot(*(values[first:, :2] - values[first - 2:-2, :2]).T)
    duration = values[first:, 3] - values[first - 1:-1, 3] - settings.double_support_duration
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(distance > 0.0, NOMINAL_PEAK_FACTOR * distance / np.maximum(duration, 0.0), 0.0)
    over = np.flatnonzero(speed > settings.swing_max_speed)
    if len(over):
        k = int(over[0])
        raise PlanError(f"steps[{first + k}]", f"its swing of {distance[k]:.3f} m in {max(duration[k], 0.0):.3f} s"
                        f" would peak at {speed[k]:.2f} m/s, over swing_max_speed = {settings.swing_max_speed} m/s")


def viability_excess(timeline: Timeline, t: float, dcm: np.ndarray, margin: float, window: float) -> float:
    """How far (m) the DCM ``dcm`` at ``t`` lies outside what a ZMP inside the soles can keep bounded.

    The LIPM's DCM ``ξ`` stays bounded if and only if ``ξ(t) = ∫ ω e^{-ω(s-t)} z(s) ds`` (see
    :mod:`~lipm_mpc_ros.capturability`): with one ZMP per phase (exact: each phase's polygon is convex), the
    DCMs that can be kept are the weighted Minkowski sum ``Σ w_k P_k`` of the phases' support polygons (here
    shrunk by ``margin``), ``w_k = e^{-ω(s_k - t)} - e^{-ω(s_{k+1} - t)}``. Its edge normals are those of the
    polygons, so ``ξ`` is inside when ``n · ξ <= Σ w_k h_k(n)`` for each of them (``h_k``: the support
    function). The plan is cut at its first touchdown ``window`` s or more ahead, whose double support then
    lasts for good (the robot could stop there): a walk that can stop a step or two ahead can go on.

    Returns:
        The excess in m (<= 0: the DCM can be kept).
    """
    starts = timeline.phase_starts
    first = int(np.searchsorted(starts, t, "right")) - 1
    last = len(starts) - 1
    cut = int(np.searchsorted(starts, t + window, "left"))
    while cut <= last and cut % 2 == 1:  # single support: go on to the next touchdown's double support
        cut += 1
    last = min(cut, last)
    polygons = [timeline.polygons[k] for k in range(first, last + 1)]
    if any(p is None for p in polygons):
        return -np.inf  # standing without feet: nothing to check
    bounds = np.concatenate([[t], starts[first + 1:last + 1]])
    decay = np.exp(-timeline.omega * (bounds - t))
    weights = np.append(decay[:-1] - decay[1:], decay[-1])
    normals = np.unique(np.round(np.vstack([p.normals for p in polygons]), 12), axis=0)
    support = np.array([(normals @ p.vertices.T).max(axis=1) for p in polygons])  # (K, E)
    reach = weights @ support - margin
    return float((normals @ np.asarray(dcm, dtype=float) - reach).max())


def _check_feet(t: float, plan: FootstepPlan, settings: ControllerSettings, walked: FootstepPlan,
                feet: FeetTrajectory | None) -> tuple[Retarget, ...]:
    """The swings walking ``plan`` replans; raises if a foot would jump, slide or be too fast.

    The feet take a new plan up at the next tick, at most ``control_period`` after ``t``: checked then (the
    latest, with the least time left)."""
    if feet is None or not feet.has_feet:
        feet = FeetTrajectory.from_settings(settings)
        feet.update(t, walked)
    retargets, jumps = feet.preview(t + settings.control_period, plan)
    if jumps:
        raise PlanError("steps", f"the {jumps[0]} foot would jump: on the ground by the next tick"
                        f" ({t + settings.control_period:.3f} s), where the plan takes effect, elsewhere than the plan"
                        f" puts it (a landing moved as the foot lands?)")
    for event in retargets:
        if event.peak_foot_speed > settings.swing_max_speed:
            raise PlanError(f"steps[{event.step}]", f"the {event.foot} foot in the air cannot reach its landing"
                            f" {event.shift:.3f} m away in {event.remaining:.3f} s: it would move at"
                            f" {event.peak_foot_speed:.2f} m/s, over swing_max_speed = {settings.swing_max_speed} m/s")
        if event.ground_travel > SLIDE_TOLERANCE:
            raise PlanError(f"steps[{event.step}]", f"the {event.foot} foot in the air is about to land: sent"
                            f" {event.shift:.3f} m away with {event.remaining:.3f} s left, it would slide"
                            f" {event.ground_travel * 1e3:.1f} mm on the ground")
    return retargets


def admit_plan(plan: FootstepPlan, t: float, settings: ControllerSettings, walked: FootstepPlan | None,
               com: np.ndarray | None, feet: FeetTrajectory | None = None) -> Admission:
    """``plan`` checked against the robot at ``t`` and made the plan to walk (see the module docstring).

    Args:
        plan: The new plan, as received.
        t: Now, in s.
        settings: The settings it will be walked with.
        walked: The plan being walked as adapted (where the feet really are; finished or not), None when
            standing without one.
        com: The CoM state (3, 2) or (2, 2) — position m, velocity m/s × (x, y) — if known; used without
            ``walked``.
        feet: The feet's trajectories walking ``walked`` (to check that a swing in progress can be retargeted);
            None: the nominal swings of ``walked``.

    Returns:
        The :class:`Admission`: ``set_plan(admission.plan, admission.timeline)`` walks it.

    Raises:
        PlanError: with the reason, if the plan is rejected (nothing changes).
    """
    ds = settings.double_support_duration
    plan.check_limits(settings.max_plan_steps, settings.max_step_length)
    model = LipmModel(settings.com_height, settings.gravity)
    geometry = FootGeometry(settings.foot_length, settings.foot_width, ds)
    timeline = None
    if walked is not None:
        splice = _splice(plan, t, settings, walked)
    else:
        shift = 0.0
        if com is not None:
            com = np.asarray(com, dtype=float)
            initial = plan.steps[:2]
            middle = (initial[0].position + initial[1].position) / 2.0
            dcm = com[0] + com[1] / model.omega
            timeline = Timeline.from_plan(plan, geometry, model.omega)
            walking = float(np.linalg.norm(dcm - timeline.dcm_reference(np.array([t]))[0]))
            if not (walking <= settings.max_stance_offset and walking < float(np.linalg.norm(dcm - middle))):
                offset = float(np.linalg.norm(middle - com[0]))
                if offset > settings.max_stance_offset:
                    raise PlanError("initial stance", f"its midpoint is {offset:.3f} m from the CoM "
                                    f"(({com[0, 0]:.3f}, {com[0, 1]:.3f}) m), more than max_stance_offset = "
                                    f"{settings.max_stance_offset} m")
                shift = _lead(plan, t, settings)  # not walking it already: a start from standing
        else:
            shift = _lead(plan, t, settings)
        splice = _Splice(plan.shifted(shift) if shift else plan, shift, "new", 2, 2)
    admitted = splice.plan
    try:
        if walked is not None:
            admitted.check_limits(len(admitted), settings.max_step_length)  # from the stance to the new steps
        if settings.step_adjustment:
            from .stepping_mpc import step_reach

            check_reach(admitted, step_reach(settings), first=splice.first)
        check_swings(admitted, settings, first=splice.first_swing)
        if timeline is None or admitted is not plan:
            timeline = Timeline.from_plan(admitted, geometry, model.omega)
        retargets = () if walked is None else _check_feet(t, admitted, settings, walked, feet)
    except PlanError as error:
        raise splice.renumbered(error) from None
    if com is not None:
        com = np.asarray(com, dtype=float)
        dcm = com[0] + com[1] / model.omega
        room = min(settings.zmp_margin + VIABILITY_ALLOWANCE, 0.25 * min(settings.foot_length, settings.foot_width))
        excess = viability_excess(timeline, t, dcm, room, max(VIABILITY_WINDOW, settings.horizon_duration))
        if excess > 0.0:
            raise PlanError("steps", f"the robot could not follow it: its DCM ({dcm[0]:.3f}, {dcm[1]:.3f}) m is"
                            f" {excess * 1e3:.1f} mm beyond what a ZMP inside the soles can keep (a landing"
                            f" moved or delayed too late in the step?)")
    return Admission(admitted, splice.shift, timeline, splice.kind, retargets)
