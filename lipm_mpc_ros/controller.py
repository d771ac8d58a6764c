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
from .timeline import FootGeometry, Timeline

#: Settings that do not change the solver (no rebuild when only they change).
_NON_STRUCTURAL = {"state_timeout", "zmp_timeout", "max_plan_steps", "max_step_length", "zmp_pairing_tolerance",
                   "acceleration_time_constant", "max_stance_offset", "late_plan", "min_lift_off_lead",
                   "swing_height", "swing_max_speed", "measurement_delay", "estimate_measurement_delay",
                   "max_measurement_delay", "cmd_vel_max_forward", "cmd_vel_max_backward", "cmd_vel_max_lateral",
                   "cmd_vel_max_yaw_rate", "cmd_vel_acceleration_x", "cmd_vel_acceleration_y", "cmd_vel_acceleration_yaw",
                   "cmd_vel_timeout", "cmd_vel_step_duration", "cmd_vel_step_width", "cmd_vel_max_step_length",
                   "cmd_vel_max_step_yaw", "cmd_vel_stamped", "reference_blend"}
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
        state = self.planning_state(t, state)
        self.time = t
        if self.timeline is None:
            self.timeline = Timeline.standing(state[0].copy(), self.model.omega)
        solution = self.solver.solve(t, state, self.timeline)
        self.planned, self.planned_jerk = state.copy(), np.array(solution.jerk, dtype=float)
        return solution

    def planning_state(self, t: float, state: np.ndarray) -> np.ndarray:
        """The state (3, 2) the MPC plans from at ``t`` (s) given the estimated ``state`` (3, 2).

        ``reference_blend`` off: ``state``. On: the reference at ``t`` (:meth:`reference_at`) pulled towards
        ``state`` by ``1 - exp(-reference_blend (t - time))`` in position and velocity, with the reference's
        acceleration (:func:`pull_towards`). Without a reference (the first tick, after :meth:`forget_state`, a
        gap beyond ``state_timeout`` or a clock gone back) the reference starts at the estimated position and
        velocity with its ZMP under its CoM (zero acceleration): the estimate's acceleration never enters (a
        body's, from the CoP of its contact forces, is no pendulum's: taken at the start it kicked G1's CoP to
        its toe).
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
        return pull_towards(reference, state, reference_pull(rate, float(t) - self.time))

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
        at = self.latency.observe(t, velocity) if measured_at is None else min(float(measured_at), t)
        estimator.measure(at, com, velocity, zmp)  # measure_state, then measure_zmp (one pass)
        solution = self.solve(t, estimator.predict(t))
        estimator.command(t, solution.jerk)
        self.latency.command(t, solution.jerk)
        return solution

    def forget_state(self) -> None:
        """Forget the state estimate of :meth:`step`, the reference and the solver's warm start (after a gap or a
        failure)."""
        self.planned = None
        self.estimator.reset()
        self.latency.reset()
        self.solver.reset()
