"""The walking controller as the nodes and the simulator use it.

:class:`WalkingController` holds the settings, the current timeline (a plan,
or standing still) and the chosen method, estimates the CoM acceleration
(from a measured ZMP where there is one, otherwise from its own last command)
and returns one :class:`~lipm_mpc_ros.solution.Solution` per control tick.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .footsteps import FootstepPlan
from .model import LipmModel, integrate
from .mpc import WalkingMpc
from .preview import PreviewController
from .riccati import RiccatiMpc
from .settings import ControllerSettings, validate
from .solution import Solution
from .timeline import FootGeometry, Timeline

#: Settings that do not change the solver (no rebuild when only they change).
_NON_STRUCTURAL = {"state_timeout", "zmp_timeout", "max_plan_steps", "max_step_length"}


def make_solver(settings: ControllerSettings):
    """The solver object of ``settings.method``."""
    if settings.method == "riccati":
        return RiccatiMpc(settings)
    if settings.method == "preview":
        return PreviewController(settings)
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
        self._last: tuple[float, np.ndarray, np.ndarray] | None = None  # (t, state, jerk)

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
        return Timeline.from_plan(plan, self.geometry(), self.model.omega)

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

    def predicted_acceleration(self, t: float) -> np.ndarray | None:
        """CoM acceleration (2,) at ``t`` predicted from the last command, if any."""
        if self._last is None:
            return None
        t_last, state, jerk = self._last
        return integrate(state, jerk, max(t - t_last, 0.0))[2]

    def step(self, t: float, com: np.ndarray, velocity: np.ndarray,
             zmp: np.ndarray | None = None) -> Solution:
        """One control tick.

        Args:
            t: Current time, in s.
            com: Measured CoM position (2,), in m, world frame.
            velocity: Measured CoM velocity (2,), in m/s.
            zmp: Measured ZMP (2,) in m if fresh; else the acceleration comes
                from the last command.
        """
        state = np.empty((3, 2))
        state[0], state[1] = com, velocity
        if zmp is not None:
            state[2] = (self.model.gravity / self.model.com_height) * (state[0] - zmp)  # (g/h)(c - z)
        else:
            acceleration = self.predicted_acceleration(t)
            state[2] = 0.0 if acceleration is None else acceleration
        if self.timeline is None:
            self.timeline = Timeline.standing(np.asarray(com, dtype=float), self.model.omega)
        solution = self.solver.solve(t, state, self.timeline)
        self._last = (t, state, solution.jerk)
        return solution

    def forget_state(self) -> None:
        """Drop the acceleration prediction (after a gap in the state stream)."""
        self._last = None
        self.solver.reset()
