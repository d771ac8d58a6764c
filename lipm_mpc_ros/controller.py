"""The walking controller as the nodes and the simulator use it.

:class:`WalkingController` holds the settings, the current timeline (a plan,
or standing still) and the chosen method, estimates the CoM acceleration
and returns one :class:`~lipm_mpc_ros.solution.Solution` per control tick
from the full CoM state ``[c, c', c'']`` (:meth:`WalkingController.solve`).
It does not estimate that state: :class:`~lipm_mpc_ros.state_estimation.CoMEstimator`
does. :meth:`WalkingController.step` is the loop of the offline simulator and
the benchmarks, measurements in and a solution out, through an estimator of
its own (the mpc node keeps its estimator and calls :meth:`solve`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .footstep_reach import check_reach
from .footsteps import FootstepPlan
from .model import LipmModel
from .mpc import WalkingMpc
from .preview import PreviewController
from .riccati import RiccatiMpc
from .settings import ControllerSettings, validate
from .solution import Solution
from .state_estimation import CoMEstimator
from .timeline import FootGeometry, Timeline

#: Settings that do not change the solver (no rebuild when only they change).
_NON_STRUCTURAL = {"state_timeout", "zmp_timeout", "max_plan_steps", "max_step_length", "zmp_pairing_tolerance",
                   "acceleration_time_constant", "max_stance_offset", "late_plan", "min_lift_off_lead",
                   "swing_height", "swing_max_speed"}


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

    @property
    def settings(self) -> ControllerSettings:
        return self._settings

    def geometry(self) -> FootGeometry:
        s = self._settings
        return FootGeometry(s.foot_length, s.foot_width, s.double_support_duration)

    def update_settings(self, settings: ControllerSettings) -> None:
        """Apply new settings; the solver is rebuilt only when its structure changes.

        All or nothing: everything is built before anything is replaced.

        Raises:
            SettingsError: if the settings are invalid.
            PlanError: if the current plan does not fit the new timing or foot size.
        """
        timeline = self.check_settings(settings)
        changed = {f.name for f in dataclasses.fields(settings)
                   if getattr(self._settings, f.name) != getattr(settings, f.name)}
        solver = make_solver(settings) if changed - _NON_STRUCTURAL else self.solver
        self._settings, self.solver = settings, solver
        self.model, self.timeline = LipmModel(settings.com_height, settings.gravity), timeline
        self.estimator.configure(settings)

    def check_settings(self, settings: ControllerSettings) -> Timeline | None:
        """The timeline the current plan (or standing point) would have under ``settings``.

        Raises:
            SettingsError: if the settings are invalid.
            PlanError: if the current plan does not fit them (limits, timing).
        """
        validate(settings)
        omega = LipmModel(settings.com_height, settings.gravity).omega
        if self.plan is not None:
            self.plan.check_limits(settings.max_plan_steps, settings.max_step_length)
            if settings.step_adjustment:
                from .stepping_mpc import step_reach

                check_reach(self.plan, step_reach(settings))
            geometry = FootGeometry(settings.foot_length, settings.foot_width, settings.double_support_duration)
            return Timeline.from_plan(self.plan, geometry, omega)
        if self.timeline is not None:
            return Timeline.standing(self.timeline.final_zmp, omega)
        return None

    def check_plan(self, plan: FootstepPlan) -> Timeline:
        """The timeline of ``plan`` under the current settings and limits.

        Raises:
            PlanError: if the plan breaks a limit or the timing model.
        """
        plan.check_limits(self._settings.max_plan_steps, self._settings.max_step_length)
        if self._settings.step_adjustment:
            from .stepping_mpc import step_reach

            check_reach(plan, step_reach(self._settings))
        return Timeline.from_plan(plan, self.geometry(), self.model.omega)

    @property
    def adapted_plan(self) -> FootstepPlan | None:
        """The plan as it will now be walked: with ``step_adjustment``, the footsteps the MPC moved; else :attr:`plan`."""
        adapted = getattr(self.solver, "adapted_plan", None)
        return adapted if adapted is not None and self.plan is not None else self.plan

    def set_plan(self, plan: FootstepPlan | None) -> None:
        """Walk ``plan`` from the next tick on (None: stand where the CoM is).

        Raises:
            PlanError: if the plan is rejected; the previous plan stays.
        """
        if plan is None:
            self.plan, self.timeline = None, None
            return
        timeline = self.check_plan(plan)
        self.plan, self.timeline = plan, timeline

    def solve(self, t: float, state: np.ndarray) -> Solution:
        """One control tick at ``t`` (s) from the CoM state (3, 2): position, velocity, acceleration × (x, y).

        Without a plan the target is standing where the CoM is at the first
        call (until a plan comes).
        """
        state = np.asarray(state, dtype=float)
        if self.timeline is None:
            self.timeline = Timeline.standing(state[0].copy(), self.model.omega)
        return self.solver.solve(t, state, self.timeline)

    def step(self, t: float, com: np.ndarray, velocity: np.ndarray,
             zmp: np.ndarray | None = None) -> Solution:
        """One control tick from measurements taken at ``t``, through :attr:`estimator`.

        Args:
            t: Current time, in s (a time before the previous call's restarts the estimate).
            com: Measured CoM position (2,), in m, world frame.
            velocity: Measured CoM velocity (2,), in m/s.
            zmp: Measured ZMP (2,) in m, if the robot measures it: the
                acceleration is then ``(g/h)(c - z)``; else the estimator's
                observer gives it (:mod:`~lipm_mpc_ros.state_estimation`).
        """
        estimator = self.estimator
        if estimator.latest > t:
            estimator.reset()
        estimator.measure_state(t, com, velocity)
        if zmp is not None:
            estimator.measure_zmp(t, zmp)
        solution = self.solve(t, estimator.predict(t))
        estimator.command(t, solution.jerk)
        return solution

    def forget_state(self) -> None:
        """Forget the state estimate of :meth:`step` and the solver's warm start (after a gap or a failure)."""
        self.estimator.reset()
        self.solver.reset()
