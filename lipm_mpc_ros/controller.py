"""The walking controller as the nodes and the simulator use it.

:class:`WalkingController` holds the settings, the current timeline (a plan,
or standing still) and the chosen method, estimates the CoM acceleration
and returns one :class:`~lipm_mpc_ros.solution.Solution` per control tick
from the full CoM state ``[c, c', c'']`` (:meth:`WalkingController.solve`).
It does not estimate that state: :class:`~lipm_mpc_ros.state_estimation.CoMEstimator`
does. :meth:`WalkingController.step` is the loop of the offline simulator and
the benchmarks, measurements in and a solution out, through an estimator of
its own (the mpc node keeps its estimator and calls :meth:`solve`).

With ``reference_blend`` on, the state the MPC plans from is not the
estimate itself but the controller's own *reference* pendulum (the state it
planned from at the previous tick, advanced by the jerk it answered,
:meth:`WalkingController.reference_at`) pulled towards the estimate by
``1 - exp(-reference_blend dt)`` (:func:`pull_towards`), as
lipm_walking_controller's pattern generator does (Caron et al.): a humanoid
body's stabilizer closes the fast loop on the measured DCM around that
reference (:mod:`lipm_mpc_ros.body.stabilizer`), while the measurement still
reaches the MPC (a push, and reactive stepping with it) at the blend's rate.
Closing the MPC directly on a body's measured state falls (issue 21: the
servos' lag closes through it).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .exceptions import SettingsError
from .footstep_reach import check_reach
from .footsteps import FootstepPlan
from .model import LipmModel, integrate
from .mpc import WalkingMpc
from .plan_checks import Admission, admit_plan
from .preview import PreviewController
from .riccati import RiccatiMpc
from .settings import ControllerSettings, validate
from .solution import Solution
from .measurement_latency import LatencyEstimator, latency_settings
from .state_estimation import CoMEstimator
from .state_prediction import finite_pair
from .support_polygon import SupportPolygon
from .timeline import FootGeometry, Timeline, phase_polygon

#: Settings that do not change the solver (no rebuild when only they change).
_NON_STRUCTURAL = {"state_timeout", "zmp_timeout", "max_plan_steps", "max_step_length", "zmp_pairing_tolerance",
                   "acceleration_time_constant", "max_stance_offset", "late_plan", "min_lift_off_lead",
                   "swing_height", "swing_max_speed", "measurement_delay", "estimate_measurement_delay",
                   "max_measurement_delay", "cmd_vel_max_forward", "cmd_vel_max_backward", "cmd_vel_max_lateral",
                   "cmd_vel_max_yaw_rate", "cmd_vel_acceleration_x", "cmd_vel_acceleration_y", "cmd_vel_acceleration_yaw",
                   "cmd_vel_timeout", "cmd_vel_step_duration", "cmd_vel_step_width", "cmd_vel_max_step_length",
                   "cmd_vel_max_step_yaw", "cmd_vel_stamped", "reference_blend", "dcm_handover",
                   "dcm_handover_lateral"}
#: Settings that cannot change while a plan is walked, and why.
_FIXED_WHILE_WALKING = {
    "double_support_duration": "it would move the lift-off or the touchdown phase in progress",
    "method": "the controller taking over would start from a state it did not plan (riccati and preview do not"
              " look at the soles; a preview controller switched on mid-walk put the ZMP 59 mm outside the sole)",
}
#: Settings of the reach of an adjusted footstep (checked against the plan walked when they change).
_REACH = {"step_adjustment", "step_reach_length", "min_step_width", "max_step_width", "step_adjustment_range"}


def pull_towards(reference: np.ndarray, measured: np.ndarray, pull: float) -> np.ndarray:
    """``reference`` (3, 2: position m, velocity m/s, acceleration m/s² × x, y) with its position and velocity
    moved the share ``pull`` (in [0, 1]) of the way to ``measured``'s (3, 2, or 2, 2); the acceleration stays the
    reference's. A new array."""
    state = np.array(reference, dtype=float)
    state[:2] += pull * (np.asarray(measured, dtype=float)[:2] - state[:2])
    return state


def reference_pull(rate: float, elapsed: float) -> float:
    """The share ``1 - exp(-rate elapsed)`` a reference is pulled at ``rate`` (1/s) over ``elapsed`` (s); 1 when
    ``rate`` is 0 (``reference_blend`` off: the measurement itself)."""
    return 1.0 - math.exp(-rate * max(elapsed, 0.0)) if rate > 0.0 else 1.0


def make_solver(settings: ControllerSettings):
    """The solver object of ``settings.method``."""
    if settings.method == "riccati":
        return RiccatiMpc(settings)
    if settings.method == "preview":
        return PreviewController(settings)
    if settings.step_adjustment:
        from .stepping_mpc import SteppingMpc  # reactive stepping (issue 13)

        return SteppingMpc(settings)
    return WalkingMpc(settings)


class WalkingController:
    """Stateful walking controller: plan → timeline → solver, one call per tick."""

    def __init__(self, settings: ControllerSettings | None = None) -> None:
        self._settings = settings or ControllerSettings()
        validate(self._settings)
        self.model = LipmModel(self._settings.com_height, self._settings.gravity)
        self.solver = make_solver(self._settings)
        self.plan: FootstepPlan | None = None
        self.timeline: Timeline | None = None
        self.estimator = CoMEstimator(self._settings)  # the state of step()'s loop
        self.latency = LatencyEstimator(*latency_settings(self._settings))  # of step()'s measurements
        #: Time of the latest tick (:meth:`solve`), in s; None before the first.
        self.time: float | None = None
        #: The state (3, 2) the MPC planned from at :attr:`time` (None: none yet, or forgotten) and its jerk (2,).
        self.planned: np.ndarray | None = None
        self.planned_jerk = np.zeros(2)
        self._estimated: np.ndarray | None = None  # step()'s estimate, handed to solve() (its own: not copied)
        #: Ticks at which a DCM error the support polygon cannot hold was handed to the reference (``dcm_handover``).
        self.handovers = 0
        self._handover_support: tuple[FootstepPlan, int, SupportPolygon | None] | None = None  # the latest built

    @property
    def settings(self) -> ControllerSettings:
        return self._settings

    def geometry(self, settings: ControllerSettings | None = None) -> FootGeometry:
        s = settings or self._settings
        return FootGeometry(s.foot_length, s.foot_width, s.double_support_duration)

    def update_settings(self, settings: ControllerSettings) -> None:
        """Apply new settings without forgetting the walk.

        The solver is rebuilt only when its structure changes; then the plan as adapted (the footsteps the
        stepping MPC moved, :attr:`adapted_plan`) becomes the plan walked, so no footstep moves back to its
        planned spot. The estimator, the plan's timing and the timeline (when its geometry is unchanged) are
        kept. All or nothing: everything is built before anything is replaced.

        Raises:
            SettingsError: if the settings are invalid, or cannot change while the plan is walked
                (:meth:`check_settings`).
            PlanError: if the plan walked does not fit the new limits or reach.
        """
        plan, timeline, rebuild = self._prepare_settings(settings)
        solver = make_solver(settings) if rebuild else self.solver
        self._settings, self.solver = settings, solver
        self.model = LipmModel(settings.com_height, settings.gravity)
        self.plan, self.timeline = plan, timeline
        self.estimator.configure(settings)
        self.latency.configure(*latency_settings(settings))
        if settings.reference_blend <= 0.0:
            self.planned = None  # off: from the next tick the MPC plans from the estimate

    def check_settings(self, settings: ControllerSettings) -> Timeline | None:
        """The timeline the plan walked (or standing point) would have under ``settings``.

        Rules while a plan is walked (from the initial stance's touchdown ``t_1``, when the weight starts to
        shift, to the end of its last double support; :attr:`time` is now): ``double_support_duration``
        cannot change (it would move the lift-off, or the touchdown phase, in progress), nor ``method`` (the
        controller taking over would start from a state it did not plan; riccati and preview do not look at
        the soles); both can while standing, before ``t_1`` or after the walk. Every other setting can: the
        walk goes on with it from the next tick (:meth:`update_settings`).

        Raises:
            SettingsError: if the settings are invalid, or cannot change now (with the reason).
            PlanError: if the plan walked does not fit them (limits, reach, timing).
        """
        return self._prepare_settings(settings)[1]

    def _prepare_settings(self, settings: ControllerSettings) -> tuple[FootstepPlan | None, Timeline | None, bool]:
        """(plan walked, its timeline, whether the solver is rebuilt) under ``settings``; raises as
        :meth:`check_settings`."""
        validate(settings)
        old = self._settings
        changed = {f.name for f in dataclasses.fields(settings) if getattr(old, f.name) != getattr(settings, f.name)}
        rebuild = bool(changed - _NON_STRUCTURAL)
        omega = LipmModel(settings.com_height, settings.gravity).omega
        if self.plan is None:
            timeline = None if self.timeline is None else Timeline.standing(self.timeline.final_zmp, omega)
            return None, timeline, rebuild
        frozen = sorted(changed & _FIXED_WHILE_WALKING.keys())
        if frozen and self.time is not None and len(self.plan) > 2:
            start = self.plan.steps[1].t
            end = self.plan.last_touchdown + max(old.double_support_duration, settings.double_support_duration)
            if start <= self.time < end:
                raise SettingsError(frozen[0], f"cannot change while a plan is walked (from {start:.3f} s to"
                                    f" {end:.3f} s): {_FIXED_WHILE_WALKING[frozen[0]]}; change it standing"
                                    f" (before the plan's first weight shift or after its last double support)")
        plan = self.adapted_plan if rebuild else self.plan
        plan.check_limits(settings.max_plan_steps, settings.max_step_length)
        if settings.step_adjustment and changed & _REACH:
            from .stepping_mpc import step_reach

            first = 2
            if self.time is not None:  # footsteps landed or locked no longer move: their reach is history
                first = int(np.searchsorted(plan.values[:, 3], self.time + settings.step_adjustment_lock, "right"))
            check_reach(plan, step_reach(settings), first=first)
        geometry = self.geometry(settings)
        timeline = self.timeline
        if (timeline is None or timeline.plan is not plan or timeline.geometry != geometry
                or timeline.omega != omega):
            timeline = Timeline.from_plan(plan, geometry, omega)
        return plan, timeline, rebuild

    def check_plan(self, plan: FootstepPlan) -> Timeline:
        """The timeline of ``plan`` under the current settings and limits (no check against the robot: see
        :meth:`admit`).

        Raises:
            PlanError: if the plan breaks a limit or the timing model.
        """
        plan.check_limits(self._settings.max_plan_steps, self._settings.max_step_length)
        if self._settings.step_adjustment:
            from .stepping_mpc import step_reach

            check_reach(plan, step_reach(self._settings))
        return Timeline.from_plan(plan, self.geometry(), self.model.omega)

    def admit(self, plan: FootstepPlan, t: float, com: np.ndarray | None = None, feet=None) -> Admission:
        """:func:`~lipm_mpc_ros.plan_checks.admit_plan` of ``plan`` at ``t`` against the plan walked as adapted,
        under the current settings; walk it with ``set_plan(admission.plan, admission.timeline)``.

        Raises:
            PlanError: if it is rejected (nothing changes).
        """
        return admit_plan(plan, t, self._settings, self.adapted_plan, com, feet)

    @property
    def adapted_plan(self) -> FootstepPlan | None:
        """The plan as it will now be walked: with ``step_adjustment``, the footsteps the MPC moved; else :attr:`plan`.

        Right after :meth:`set_plan`, before the next tick, the new plan itself.
        """
        if self.plan is None:
            return None
        adapted = getattr(self.solver, "adapted_plan", None)
        if adapted is None or getattr(self.solver, "plan", None) is not self.plan:
            return self.plan
        return adapted

    def set_plan(self, plan: FootstepPlan | None, timeline: Timeline | None = None) -> None:
        """Walk ``plan`` from the next tick on (None: stand where the CoM is).

        Args:
            plan: The plan (as admitted: :meth:`admit`).
            timeline: Its timeline, if already built and checked under the current settings
                (:attr:`~lipm_mpc_ros.plan_checks.Admission.timeline`): then the plan is not checked again.

        Raises:
            PlanError: if the plan is rejected; the previous plan stays.
        """
        if plan is None:
            self.plan, self.timeline = None, None
            return
        if (timeline is None or timeline.plan is not plan or timeline.geometry != self.geometry()
                or timeline.omega != self.model.omega):
            timeline = self.check_plan(plan)
        self.plan, self.timeline = plan, timeline

    def solve(self, t: float, state: np.ndarray) -> Solution:
        """One control tick at ``t`` (s) from the CoM state (3, 2): position, velocity, acceleration × (x, y).

        With ``reference_blend`` on, the MPC plans from its own reference at ``t`` pulled towards ``state``
        (:meth:`planning_state`); else from ``state``. Without a plan the target is standing where the CoM is at
        the first call (until a plan comes).
        """
        t = float(t)
        estimated, self._estimated = self._estimated, None
        if self._settings.reference_blend > 0.0:
            state = self.planning_state(t, state)
        elif state is not estimated:  # (reference_blend off: the estimate itself, planning_state's first case)
            state = np.asarray(state, dtype=float)
        self.time = t
        if self.timeline is None:
            self.timeline = Timeline.standing(state[0].copy(), self.model.omega)
        solution = self.solver.solve(t, state, self.timeline)
        # The state planned from is kept: a copy, unless it is step()'s own estimate (an array no caller holds).
        self.planned = state if state is estimated else state.copy()
        self.planned_jerk = solution.jerk.astype(float)  # (a copy)
        return solution

    def planning_state(self, t: float, state: np.ndarray) -> np.ndarray:
        """The state (3, 2) the MPC plans from at ``t`` (s) given the estimated ``state`` (3, 2).

        ``reference_blend`` off: ``state``. On: the reference at ``t`` (:meth:`reference_at`) pulled towards
        ``state`` by ``1 - exp(-reference_blend (t - time))`` in position and velocity, with the reference's
        acceleration (:func:`pull_towards`). Without a reference (the first tick, after :meth:`forget_state`, a
        gap beyond ``state_timeout`` or a clock gone back) the reference starts at the estimated position and
        velocity with its ZMP under its CoM (zero acceleration): the estimate's acceleration never enters (a
        body's, from the CoP of its contact forces, is no pendulum's: taken at the start it kicked G1's CoP to
        its toe). With ``dcm_handover`` on, the DCM error the support polygon cannot hold (:meth:`dcm_excess`)
        first moves into the reference, and along the axes handed over the reference is not pulled that tick
        (counted in :attr:`handovers`); the stepping MPC then runs its stepping QP that tick
        (:meth:`~lipm_mpc_ros.stepping_mpc.SteppingMpc.request_step`), not only once the fixed-footstep plan of the
        reference loses its margin.
        """
        state = np.asarray(state, dtype=float)
        rate = self._settings.reference_blend
        if rate <= 0.0:
            return state
        reference = self.reference_at(t)
        if reference is None:
            start = state.copy()
            start[2] = 0.0
            return start
        pull = reference_pull(rate, float(t) - self.time)
        excess = self.dcm_excess(t, reference, state)
        if not excess.any():
            return pull_towards(reference, state, pull)
        # The handover: the reference's DCM moves by the excess (its velocity by omega × it, its position stays),
        # and along the axes handed over the reference is not pulled this tick (pulled as well, G1 fell from a
        # 0.5 m/s forward push it walks without); across them it is (not pulled, the MPC stopped seeing a
        # lateral push).
        reference = reference.copy()
        reference[1] += self.model.omega * excess
        pulled = pull_towards(reference, state, pull)
        rotation, shares = self._handover_axes(t)
        keep = rotation @ np.diag((shares > 0.0).astype(float)) @ rotation.T  # projects on the handed-over axes
        planned = reference.copy()
        planned[:2] = reference[:2] @ keep.T + pulled[:2] @ (np.eye(2) - keep).T
        self.handovers += 1
        request_step = getattr(self.solver, "request_step", None)  # (the stepping MPC: dcm_excess needs step_adjustment)
        if request_step is not None:
            request_step()
        return planned

    def dcm_excess(self, t: float, reference: np.ndarray, state: np.ndarray) -> np.ndarray:
        """The DCM error (2,) m at ``t`` that the support polygon cannot hold, as handed over to the reference
        (``dcm_handover`` along the stance soles' heading, ``dcm_handover_lateral`` across it; zeros when off).

        The error ``e`` is the estimated ``state``'s DCM (``c + ċ/ω``) minus the ``reference``'s (both (3, 2)). It
        evolves as ``ė = ω (e - δ)`` with the ZMP moved ``δ`` from the reference's ZMP: held (not growing) only
        with ``δ = e``. Along the stance soles' heading and across it, each on its own, the room is how far the
        ZMP can move from the reference's that way within the support polygon at ``t`` (of the plan as adapted, as
        the MPC plans in it) plus ``dcm_handover_deadband`` (what a body's stabilizer still holds past it); the
        part of ``e``'s component beyond it, ``max(|e_a| - room_a, 0)``, grows whatever the ZMP does. (Measured
        along ``e`` itself, the room to a side edge the reference's ZMP is near, as it is at the start of a single
        support, handed a forward error of a few mm over on every unpushed step.) Zero while the reference's ZMP
        is outside that polygon grown by the deadband (a phase change in progress), with fixed footsteps (the MPC can only step: with
        fixed footsteps G1's forward limit fell from 0.46 to 0.39 m/s, session 9) or with ``reference_blend`` off
        (no reference: the MPC plans from the estimate itself).
        """
        s = self._settings
        if (s.dcm_handover <= 0.0 and s.dcm_handover_lateral <= 0.0) or not s.step_adjustment \
                or s.reference_blend <= 0.0:
            return np.zeros(2)
        support = self._adapted_support(t)
        if support is None:
            return np.zeros(2)
        w = self.model.omega
        normals, offsets = support.normals, support.offsets + s.dcm_handover_deadband
        reference_zmp = reference[0] - reference[2] / (w * w)
        room = offsets - normals @ reference_zmp
        if np.any(room < -1e-9):
            return np.zeros(2)
        error = (state[0] + state[1] / w) - (reference[0] + reference[1] / w)
        rotation, shares = self._handover_axes(t)
        along = rotation.T @ error  # the error along and across the soles' heading
        excess = np.zeros(2)
        for axis in range(2):
            if shares[axis] <= 0.0 or abs(along[axis]) <= 1e-12:
                continue
            rate = normals @ (math.copysign(1.0, along[axis]) * rotation[:, axis])
            ahead = rate > 1e-12
            reach = float(np.min(np.maximum(room[ahead], 0.0) / rate[ahead], initial=np.inf))
            excess[axis] = shares[axis] * math.copysign(max(abs(along[axis]) - reach, 0.0), along[axis])
        excess = rotation @ excess
        return excess if float(np.abs(excess).max()) > 1e-12 else np.zeros(2)  # (rounding of the heading's axes)

    def _handover_axes(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The stance soles' heading at ``t`` as a rotation (2, 2; columns along and across it, world frame) and
        the handover's shares along those axes."""
        yaw = (self.timeline.support_yaw(t) if self.timeline is not None else None) or 0.0  # (yaws never move)
        c, s = math.cos(yaw), math.sin(yaw)
        return (np.array([[c, -s], [s, c]]),
                np.array([self._settings.dcm_handover, self._settings.dcm_handover_lateral]))

    def _adapted_support(self, t: float) -> SupportPolygon | None:
        """The support polygon at ``t`` (s) of the plan as adapted (:attr:`adapted_plan`): the MPC's polygon there
        (None without known feet).

        The stepping MPC moves footsteps' positions only, never their times or yaws: the phase (at a phase change
        the smaller polygon, :meth:`Timeline.support_index`) is the walked timeline's, and only that phase's
        polygon is built from the adapted footsteps, once per adapted plan and phase (a whole
        ``Timeline.from_plan`` of the adapted plan on every tick whose footsteps moved cost 1.1 ms)."""
        timeline, plan = self.timeline, self.adapted_plan
        if timeline is None or plan is None or timeline.plan is None:
            return None
        k = int(timeline.support_index(np.array([t]))[0])
        if plan is timeline.plan:
            return timeline.polygons[k]
        cached = self._handover_support
        if cached is None or cached[0] is not plan or cached[1] != k:
            cached = self._handover_support = (plan, k, phase_polygon(plan, self.geometry(), k))
        return cached[2]

    def take_over(self, t: float, reference: np.ndarray) -> None:
        """Start the reference at ``reference`` (3, 2) at ``t`` (s), at rest in jerk: the next tick plans from it
        advanced to its time and pulled towards the estimate (``reference_blend`` on). For a whole-body controller
        whose CoM target is ``reference`` when the MPC takes over: its target then moves to the measurement at the
        blend's rate instead of jumping there (a jump of 1 mm of G1's IK target in one tick kicks its CoP to the
        toe: the legs' deflection under the weight puts the measured CoM about 1 mm from the IK's)."""
        self.planned, self.planned_jerk, self.time = np.array(reference, dtype=float), np.zeros(2), float(t)

    def reference_at(self, t: float) -> np.ndarray | None:
        """The MPC's reference pendulum at ``t`` (s): the state it planned from at its latest tick (:attr:`time`)
        advanced by the jerk it answered, (3, 2); what a whole-body controller tracks (the CoM of
        ``walking_trajectory``). None before a tick, after :meth:`forget_state`, before :attr:`time`, or more than
        ``state_timeout`` after it (no reference is predicted across such a gap)."""
        if self.planned is None or self.time is None:
            return None
        elapsed = float(t) - self.time
        if elapsed < -1e-9 or elapsed > self._settings.state_timeout + 1e-9:
            return None
        return integrate(self.planned, self.planned_jerk, max(elapsed, 0.0))

    def step(self, t: float, com: np.ndarray, velocity: np.ndarray,
             zmp: np.ndarray | None = None, measured_at: float | None = None) -> Solution:
        """One control tick at ``t`` from measurements that have just arrived, through :attr:`estimator`.

        Args:
            t: Current time, in s (a time before the previous call's restarts the estimate).
            com: Measured CoM position (2,), in m, world frame.
            velocity: Measured CoM velocity (2,), in m/s.
            zmp: Measured ZMP (2,) in m, if the robot measures it: the
                acceleration is then ``(g/h)(c - z)``; else the estimator's
                observer gives it (:mod:`~lipm_mpc_ros.state_estimation`).
            measured_at: When they were taken, in s (their stamp), if known; None: stamped at their arrival,
                taken as old as the latency :attr:`latency` identifies (from ``measurement_delay`` on,
                :mod:`~lipm_mpc_ros.measurement_latency`). Either way they are predicted to ``t`` through
                the jerks commanded since.
        """
        t = float(t)  # (a numpy scalar, as the simulator's time grid gives it, made every float after it dearer)
        estimator = self.estimator
        if estimator.latest > t:
            estimator.reset()
            self.latency.reset()
        velocity = finite_pair(velocity, "velocity")  # read once, as floats, for the latency and the estimate
        at = self.latency.observe(t, velocity) if measured_at is None else min(float(measured_at), t)
        # measure_state, then measure_zmp (one pass), then predict: one call
        state = self._estimated = estimator.estimate(at, t, com, velocity, zmp)
        solution = self.solve(t, state)
        jerk = finite_pair(solution.jerk, "jerk")  # (likewise, and handed on as read)
        estimator.predictor.command_pair(t, jerk)  # (estimator.command: its predictor's)
        self.latency.command_pair(t, jerk)
        return solution

    def forget_state(self) -> None:
        """Forget the state estimate of :meth:`step`, the reference and the solver's warm start (after a gap or a
        failure)."""
        self.planned = None
        self.estimator.reset()
        self.latency.reset()
        self.solver.reset()
