"""Footstep plans: where and when each foot touches down.

A plan is an ordered list of footsteps in touchdown order. The first two are
the initial stance; every later step alternates feet. Positions are sole
centres in the world frame (m), ``yaw`` in rad, ``t`` the touchdown time in s
(relative to the plan's start in files, in the caller's clock in memory).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from .exceptions import PlanError

Foot = Literal["left", "right"]
FEET: tuple[Foot, Foot] = ("left", "right")
#: Largest footstep coordinate accepted, in m (past it geometry loses precision).
MAX_COORDINATE: float = 1e6


@dataclass(frozen=True)
class Footstep:
    """One footstep: sole centre ``(x, y)`` in m, ``yaw`` in rad, touchdown ``t`` in s."""

    foot: Foot
    x: float
    y: float
    yaw: float
    t: float

    @property
    def position(self) -> np.ndarray:
        """Sole centre (x, y), in m."""
        return np.array([self.x, self.y])


@dataclass(frozen=True)
class FootstepPlan:
    """A validated sequence of footsteps (see :func:`check_plan`)."""

    steps: tuple[Footstep, ...]

    def __post_init__(self) -> None:
        values = check_plan(self.steps)
        values.flags.writeable = False
        self.__dict__["values"] = values  # the cached property, computed by the check

    def __len__(self) -> int:
        return len(self.steps)

    @cached_property
    def values(self) -> np.ndarray:
        """(M, 4) read-only array of the footsteps' ``x``, ``y`` (m), ``yaw`` (rad) and ``t`` (s), in order."""
        values = np.array([(s.x, s.y, s.yaw, s.t) for s in self.steps], dtype=float).reshape(-1, 4)
        values.flags.writeable = False
        return values

    @property
    def last_touchdown(self) -> float:
        """Touchdown time of the last step, in s."""
        return self.steps[-1].t

    @property
    def final_stance_center(self) -> np.ndarray:
        """Midpoint of the last two sole centres, where the robot ends standing (m)."""
        return (self.steps[-1].position + self.steps[-2].position) / 2.0

    def shifted(self, dt: float) -> FootstepPlan:
        """The same plan with every touchdown time moved by ``dt`` seconds."""
        return FootstepPlan(tuple(Footstep(s.foot, s.x, s.y, s.yaw, s.t + dt) for s in self.steps))

    def with_positions(self, positions: np.ndarray) -> FootstepPlan:
        """The plan with the sole centres ``positions`` (M, 2), in m (yaws and times kept; the footsteps that
        do not move are this plan's own).

        Only positions change, so of :func:`check_plan` only its checks of the
        positions (finite, within :data:`MAX_COORDINATE`) can fail: where they
        hold the plan is built without the whole check (60-120 µs on 12
        footsteps: its object-array tests; a stepping tick does this), else
        checked whole, which says what is wrong.
        """
        positions = np.asarray(positions, dtype=float)
        steps = list(self.steps)
        changed = np.flatnonzero((positions != self.values[:, :2]).any(axis=1))
        for i in changed.tolist():
            s = steps[i]
            steps[i] = Footstep(s.foot, float(positions[i, 0]), float(positions[i, 1]), s.yaw, s.t)
        if not (np.abs(positions) <= MAX_COORDINATE).all():  # (False for a NaN or an infinity too)
            return FootstepPlan(tuple(steps))
        values = self.values.copy()
        values[changed, :2] = positions[changed]  # the footsteps' own (x, y): the others' are this plan's
        values.flags.writeable = False
        moved = object.__new__(FootstepPlan)
        object.__setattr__(moved, "steps", tuple(steps))
        moved.__dict__["values"] = values  # as __post_init__ leaves it
        return moved

    def check_limits(self, max_steps: int, max_step_length: float) -> None:
        """Reject a plan longer than ``max_steps`` or with a step over ``max_step_length`` m.

        The step length is the distance between consecutive sole centres.

        Raises:
            PlanError: naming the step at fault.
        """
        if len(self.steps) > max_steps:
            raise PlanError("steps", f"{len(self.steps)} steps exceed max_plan_steps = {max_steps}")
        lengths = np.hypot(*np.diff(self.values[:, :2], axis=0).T)
        over = np.flatnonzero(lengths > max_step_length)
        if len(over):
            i = int(over[0]) + 1
            raise PlanError(
                f"steps[{i}]",
                f"{lengths[i - 1]:.3f} m from the previous footstep exceeds max_step_length = {max_step_length} m",
            )


def keep_landed(plan: FootstepPlan, walked: FootstepPlan, t: float) -> FootstepPlan:
    """``plan`` with its footsteps that had landed by ``t`` on ``walked`` put back where they landed.

    A footstep of ``plan`` counts as the same as one of ``walked`` when it has the same index, foot and
    touchdown time (to 1 µs); a footstep on the ground does not move when a later plan says otherwise.
    """
    steps = list(plan.steps)
    changed = False
    for i, (new, old) in enumerate(zip(plan.steps, walked.steps)):
        if old.t > t:
            break
        if new.foot == old.foot and abs(new.t - old.t) <= 1e-6 and (new.x, new.y, new.yaw) != (old.x, old.y, old.yaw):
            steps[i] = Footstep(new.foot, old.x, old.y, old.yaw, new.t)
            changed = True
    return FootstepPlan(tuple(steps)) if changed else plan


#: A footstep moved (m) or turned (rad) by more than this is walked elsewhere than planned.
ADAPTED_TOLERANCE: float = 1e-3


def adapted_differs(planned: Footstep, adapted: Footstep, tolerance: float = ADAPTED_TOLERANCE) -> bool:
    """Whether an adapted footstep is moved (position, m) or turned (yaw, rad) by more than ``tolerance``."""
    turn = abs(math.remainder(adapted.yaw - planned.yaw, math.tau))
    return bool(math.hypot(adapted.x - planned.x, adapted.y - planned.y) > tolerance or turn > tolerance)


def same_walk(a: FootstepPlan | None, b: FootstepPlan | None, tolerance: float = ADAPTED_TOLERANCE) -> bool:
    """Whether two plans walk the same: same feet and touchdowns, no footstep moved or turned by more than
    ``tolerance`` (m, rad). Vectorized (a resent 1000-footstep plan: well under 1 ms)."""
    if a is None or b is None:
        return a is b
    if a is b:
        return True
    if len(a) != len(b) or any(p.foot != q.foot for p, q in zip(a.steps, b.steps)):
        return False
    u, v = a.values, b.values
    turn = np.abs(np.remainder(v[:, 2] - u[:, 2] + math.pi, math.tau) - math.pi)
    return bool((np.abs(u[:, 3] - v[:, 3]) <= 1e-9).all() and (np.hypot(*(v[:, :2] - u[:, :2]).T) <= tolerance).all()
                and (turn <= tolerance).all())


def max_step_adjustment(planned: FootstepPlan | None, adapted: FootstepPlan | None) -> float:
    """Largest distance (m) between a footstep of ``adapted`` and the same footstep of ``planned`` (0 if either is
    None or they are not the same footsteps: a plan shifted or cut is another plan, not an adjustment)."""
    if planned is None or adapted is None or len(planned) != len(adapted):
        return 0.0
    return max((math.hypot(a.x - p.x, a.y - p.y) for p, a in zip(planned.steps, adapted.steps)), default=0.0)


def check_plan(steps: Sequence[Footstep]) -> np.ndarray:
    """Check the plan's structure: ≥ 2 steps, finite values, alternating feet, times.

    Times: ``t_0 <= t_1`` and strictly increasing from there on. Linear in the plan, vectorized (a plan of
    1000 footsteps: about 1 ms).

    Returns:
        The (M, 4) array of the footsteps' ``x``, ``y``, ``yaw``, ``t``.

    Raises:
        PlanError: naming the field at fault.
    """
    if len(steps) < 2:
        raise PlanError("steps", f"a plan needs at least the two steps of the initial stance, got {len(steps)}")
    try:
        values = np.array([(s.x, s.y, s.yaw, s.t) for s in steps], dtype=float)
        feet = np.array([s.foot for s in steps], dtype=object)
    except (TypeError, ValueError, AttributeError):
        values = feet = None
    if values is not None:
        times = values[:, 3]
        valid = (bool(np.isin(feet, FEET).all()) and bool(np.isfinite(values).all())
                 and bool((np.abs(values[:, :2]) <= MAX_COORDINATE).all()) and bool((feet[1:] != feet[:-1]).all())
                 and times[1] >= times[0] and bool((times[2:] > times[1:-1]).all()))
        if valid:
            return values
    _check_steps(steps)  # names the first field at fault
    raise PlanError("steps", "malformed footsteps")  # pragma: no cover (the check above raised)


def _check_steps(steps: Sequence[Footstep]) -> None:
    """:func:`check_plan` footstep by footstep, for its message: raises naming the first field at fault."""
    for i, step in enumerate(steps):
        if step.foot not in FEET:
            raise PlanError(f"steps[{i}].foot", f"unknown foot {step.foot!r} (expected left or right)")
        for name in ("x", "y", "yaw", "t"):
            if not math.isfinite(getattr(step, name)):
                raise PlanError(f"steps[{i}].{name}", "must be a finite number")
        for name in ("x", "y"):
            if abs(getattr(step, name)) > MAX_COORDINATE:
                raise PlanError(f"steps[{i}].{name}", f"{getattr(step, name):g} m is farther than {MAX_COORDINATE:g} m")
        if i >= 1 and step.foot == steps[i - 1].foot:
            raise PlanError(f"steps[{i}].foot", f"feet must alternate, {step.foot} follows {step.foot}")
    if steps[1].t < steps[0].t:
        raise PlanError("steps[1].t", "the initial stance needs t_0 <= t_1")
    for i in range(2, len(steps)):
        if not steps[i].t > steps[i - 1].t:
            raise PlanError(f"steps[{i}].t", f"touchdown times must increase ({steps[i].t} after {steps[i - 1].t})")


def _number(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PlanError(field, f"must be a number, got {type(value).__name__} {value!r}")
    return float(value)


def plan_from_dict(data: Any) -> FootstepPlan:
    """Build a plan from the mapping of a plan file: ``{steps: [{foot, x, y, yaw, t}, ...]}``.

    ``yaw`` may be left out (0). Raises :class:`PlanError` naming the field.
    """
    if not isinstance(data, Mapping):
        raise PlanError("plan", "must be a mapping with a 'steps' list")
    if "steps" not in data:
        raise PlanError("steps", "missing field")
    raw_steps = data["steps"]
    if not isinstance(raw_steps, list):
        raise PlanError("steps", f"must be a list, got {type(raw_steps).__name__}")
    steps = []
    for i, raw in enumerate(raw_steps):
        if not isinstance(raw, Mapping):
            raise PlanError(f"steps[{i}]", "must be a mapping with foot, x, y, yaw, t")
        for name in ("foot", "x", "y", "t"):
            if name not in raw:
                raise PlanError(f"steps[{i}].{name}", "missing field")
        unknown = set(raw) - {"foot", "x", "y", "yaw", "t"}
        if unknown:
            raise PlanError(f"steps[{i}].{sorted(unknown)[0]}", "unknown field")
        foot = raw["foot"]
        if foot not in FEET:
            raise PlanError(f"steps[{i}].foot", f"unknown foot {foot!r} (expected left or right)")
        steps.append(
            Footstep(
                foot=foot,
                x=_number(raw["x"], f"steps[{i}].x"),
                y=_number(raw["y"], f"steps[{i}].y"),
                yaw=_number(raw.get("yaw", 0.0), f"steps[{i}].yaw"),
                t=_number(raw["t"], f"steps[{i}].t"),
            )
        )
    return FootstepPlan(tuple(steps))


def plan_to_dict(plan: FootstepPlan) -> dict:
    """The plan as the mapping of a plan file (inverse of :func:`plan_from_dict`)."""
    return {
        "steps": [
            {"foot": s.foot, "x": round(s.x, 6), "y": round(s.y, 6), "yaw": round(s.yaw, 6), "t": round(s.t, 6)}
            for s in plan.steps
        ]
    }


def load_plan(path: str | Path) -> FootstepPlan:
    """Read a plan YAML file. Raises :class:`PlanError` on bad YAML or content."""
    try:
        text = Path(path).read_text()
    except OSError as error:
        raise PlanError("plan", f"cannot read {path}: {error.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise PlanError("plan", f"invalid YAML{where}: {getattr(error, 'problem', error)}") from None
    return plan_from_dict(data)


def walking_plan(
    steps: int = 10,
    step_length: float = 0.2,
    step_width: float = 0.2,
    turn_per_step: float = 0.0,
    lateral_step: float = 0.0,
    single_support_duration: float = 0.7,
    double_support_duration: float = 0.1,
    initial_stance_duration: float = 1.0,
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    close_feet: bool = True,
) -> FootstepPlan:
    """A regular walk from rest: ``steps`` footsteps after the initial stance.

    Each footstep lands ``step_length`` m ahead of and ``lateral_step`` m beside
    the previous one along the walking direction, which turns by
    ``turn_per_step`` rad each step; feet are ``step_width`` m apart. With
    ``close_feet`` the last footstep lands beside the previous one (the robot
    stops with its feet side by side). The right foot swings first.

    Args:
        start: Pose (x m, y m, yaw rad) of the midpoint of the initial stance.
        initial_stance_duration: ``t_1``, time to shift the weight before the first step.
    """
    x, y, heading = start
    half = step_width / 2.0

    def footstep(foot: Foot, mx: float, my: float, yaw: float, t: float) -> Footstep:
        side = half if foot == "left" else -half
        return Footstep(foot, mx - side * math.sin(yaw), my + side * math.cos(yaw), yaw, t)

    plan = [footstep("right", x, y, heading, 0.0), footstep("left", x, y, heading, initial_stance_duration)]
    t = initial_stance_duration
    for k in range(1, steps + 1):
        foot: Foot = "right" if k % 2 == 1 else "left"
        t += double_support_duration + single_support_duration
        if not (close_feet and k == steps):
            heading += turn_per_step
            x += step_length * math.cos(heading) - lateral_step * math.sin(heading)
            y += step_length * math.sin(heading) + lateral_step * math.cos(heading)
        plan.append(footstep(foot, x, y, heading, t))
    return FootstepPlan(tuple(plan))
