"""Where the feet actually touched down: the plan of the steps taken, built touchdown by touchdown.

With reactive stepping the plan walked changes while the robot walks
(:mod:`~lipm_mpc_ros.stepping_mpc`). A foot touches down at its planned time
where the plan as adapted *then* says; after that it stays there. The steps
taken are the planned footsteps with those positions (yaws and times as
planned), and the true support polygons are theirs.

Units: m, s; world frame.
"""

from __future__ import annotations

import numpy as np

from .footsteps import Footstep, FootstepPlan
from .timeline import FootGeometry, Timeline


class StepsTaken:
    """The footsteps of ``plan`` as they touch down, and the timeline of their true support polygons.

    Args:
        plan: The plan as first given (the initial stance never moves).
        geometry: Soles and double support.
        omega: ``√(g/h)``, in 1/s.
    """

    def __init__(self, plan: FootstepPlan, geometry: FootGeometry, omega: float) -> None:
        self.planned = plan
        self.geometry, self.omega = geometry, omega
        self._positions = np.array([s.position for s in plan.steps])
        self._landed = 2  # footsteps 0..landed-1 have touched down (the initial stance from the start)
        self._touchdowns = np.array([s.t for s in plan.steps])
        self.plan = plan
        self.timeline = Timeline.from_plan(plan, geometry, omega)

    def touch_down(self, until: float, adapted: FootstepPlan | None) -> Timeline:
        """Put down every footstep touching down by ``until`` (s) where ``adapted`` says; the true timeline.

        The timeline is rebuilt only when a footstep lands away from where the
        current one has it (footsteps not down yet change no polygon before their touchdown).
        """
        landing = int(np.searchsorted(self._touchdowns, until, side="right"))
        if landing <= self._landed:
            return self.timeline
        new = slice(self._landed, landing)
        if adapted is not None and adapted is not self.planned:
            self._positions[new] = [s.position for s in adapted.steps[new]]
        self._landed = landing
        current = np.array([s.position for s in self.plan.steps])
        if not np.array_equal(self._positions[new], current[new]):
            positions = current.copy()
            positions[:landing] = self._positions[:landing]
            if adapted is not None and landing < len(positions):
                positions[landing:] = [s.position for s in adapted.steps[landing:]]
            self.plan = _with_positions(self.planned, positions)
            self.timeline = Timeline.from_plan(self.plan, self.geometry, self.omega)
        return self.timeline

    def steps_taken(self, adapted: FootstepPlan | None) -> FootstepPlan:
        """The footsteps landed where they landed; those not down yet where ``adapted`` has them."""
        positions = np.array([s.position for s in (adapted or self.planned).steps])
        positions[:self._landed] = self._positions[:self._landed]
        if np.array_equal(positions, np.array([s.position for s in self.plan.steps])):
            return self.plan
        return _with_positions(self.planned, positions)


def _with_positions(plan: FootstepPlan, positions: np.ndarray) -> FootstepPlan:
    return FootstepPlan(tuple(Footstep(s.foot, float(x), float(y), s.yaw, s.t)
                              for s, (x, y) in zip(plan.steps, positions)))
