"""Where a footstep may go when it is adjusted: linear reach constraints.

Reactive stepping moves the (x, y) positions of footsteps that have not
touched down yet; yaws and touchdown times stay as planned, so every limit on
a position is linear in the positions. For footstep ``j`` with the planned yaw
``ψ_{j-1}`` of the footstep before it and ``R(ψ)`` the rotation by ``ψ``::

    (dx, dy) = R(ψ_{j-1})ᵀ (p_j - p_{j-1})           (j in the frame of j-1)
    |dx| <= reach_length                             (forward/backward)
    min_width <= side_j · dy <= max_width            (side = +1 left, -1 right: no crossing)
    |R(ψ_j)ᵀ (p_j - p̄_j)|_∞ <= adjustment_range      (a box around its planned position p̄_j)

Both :mod:`capturability` (the limit of stepping) and the MPC use these rows,
so the limit and the controller reason about the same feet.

A leg also reaches only so far from the body it carries: with ``ĉ_j`` the CoM
at footstep ``j``'s touchdown (as the MPC last planned it: a known point, so the
rows stay linear in the positions), :func:`com_reach_rows` keeps::

    (ex, ey) = R(ψ_j)ᵀ (p_j - ĉ_j)                   (j from the CoM, in j's own yaw frame)
    |ex| <= com_reach_length,  side_j · ey <= com_reach_width

(the MPC applies them with ``com_reach_length`` / ``com_reach_width`` > 0; a
robot preset derives them from its legs, :mod:`lipm_mpc_ros.body.reach`; the
limit of :mod:`capturability` does not use them).

Units: m; frames: the world frame, except where a yaw frame is named.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .exceptions import PlanError
from .footsteps import FootstepPlan


@dataclass(frozen=True)
class StepReach:
    """Reach of an adjusted footstep (see the module doc), in m.

    Attributes:
        reach_length: Largest forward/backward distance from the previous footstep, in its yaw frame.
        min_width: Smallest sideways distance to the previous footstep, towards the foot's own side.
        max_width: Largest sideways distance to the previous footstep.
        adjustment_range: Half-side of the box around the planned position, in the footstep's yaw frame.
    """

    reach_length: float = 0.4
    min_width: float = 0.12
    max_width: float = 0.45
    adjustment_range: float = 0.3

    def __post_init__(self) -> None:
        for name in ("reach_length", "min_width", "max_width", "adjustment_range"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"StepReach.{name} must be a finite number >= 0, got {value}")
        if self.min_width > self.max_width:
            raise ValueError(f"StepReach.min_width ({self.min_width}) exceeds max_width ({self.max_width})")


def side(foot: str) -> float:
    """+1 for a left foot, -1 for a right foot."""
    return 1.0 if foot == "left" else -1.0


def _rotation(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def reach_rows(plan: FootstepPlan, adjustable: Sequence[int], reach: StepReach) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``A p <= b`` of the reach constraints on the adjustable footsteps' positions.

    Args:
        plan: The planned footsteps (positions ``p̄``, yaws, feet).
        adjustable: Increasing indices (all >= 2) of the footsteps whose
            positions are variables; the others are fixed at their plan.
        reach: The reach limits.

    Returns:
        ``(A, b)`` with ``A`` of shape (8 per adjustable footstep, 2 × len(adjustable)):
        the variables are the stacked positions ``[x_j, y_j]`` in the order of ``adjustable``.
    """
    adjustable = list(adjustable)
    column = {j: 2 * k for k, j in enumerate(adjustable)}
    n = 2 * len(adjustable)
    rows, bounds = [], []
    steps = plan.steps
    for j in adjustable:
        if j < 2:
            raise ValueError(f"footstep {j} is part of the initial stance and never moves")
        previous = steps[j - 1]
        rotation = _rotation(previous.yaw).T          # world -> frame of j-1
        s = side(steps[j].foot)
        # [dx, dy] = rotation (p_j - p_{j-1}); rows on p_j (and on p_{j-1} if it is a variable too).
        limits = [(rotation[0], reach.reach_length), (-rotation[0], reach.reach_length),
                  (-s * rotation[1], -reach.min_width), (s * rotation[1], reach.max_width)]
        for normal, bound in limits:
            row = np.zeros(n)
            row[column[j]:column[j] + 2] = normal
            if j - 1 in column:
                row[column[j - 1]:column[j - 1] + 2] -= normal
                rows.append(row)
                bounds.append(bound)
            else:
                rows.append(row)
                bounds.append(bound + normal @ previous.position)
        own = _rotation(steps[j].yaw).T
        planned = steps[j].position
        for normal in (own[0], -own[0], own[1], -own[1]):
            row = np.zeros(n)
            row[column[j]:column[j] + 2] = normal
            rows.append(row)
            bounds.append(reach.adjustment_range + normal @ planned)
    return np.array(rows).reshape(-1, n), np.array(bounds, dtype=float)


def com_reach_rows(plan: FootstepPlan, adjustable: Sequence[int], com: np.ndarray, reach_length: float,
                   reach_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``A p <= b`` keeping each adjustable footstep within its leg's reach of the CoM at its touchdown.

    Args:
        plan: The planned footsteps (their yaws and feet name the frames and sides).
        adjustable: Indices of the footsteps whose positions are variables (as :func:`reach_rows`).
        com: (len(adjustable), 2) the CoM (m, world frame) at each one's touchdown.
        reach_length: Largest forward/backward distance from the CoM in the footstep's yaw frame, m (0: no rows).
        reach_width: Largest sideways distance from the CoM towards the footstep's own side, m (0: no rows).

    Returns:
        ``(A, b)`` over the stacked positions ``[x_j, y_j]`` in the order of ``adjustable``: per footstep two rows
        for the length and one for the width, each only with its limit > 0.
    """
    adjustable = list(adjustable)
    n = 2 * len(adjustable)
    rows, bounds = [], []
    for k, j in enumerate(adjustable):
        own = _rotation(plan.steps[j].yaw).T
        limits = []
        if reach_length > 0.0:
            limits += [(own[0], reach_length), (-own[0], reach_length)]
        if reach_width > 0.0:
            limits.append((side(plan.steps[j].foot) * own[1], reach_width))
        for normal, bound in limits:
            row = np.zeros(n)
            row[2 * k:2 * k + 2] = normal
            rows.append(row)
            bounds.append(bound + normal @ com[k])
    return np.array(rows).reshape(-1, n), np.array(bounds, dtype=float)


def check_reach(plan: FootstepPlan, reach: StepReach, first: int = 2, tolerance: float = 1e-9) -> None:
    """Reject a plan whose own footsteps (from ``first`` on) break the reach limits.

    Raises:
        PlanError: naming the first footstep at fault and the limit it breaks.
    """
    values, feet = plan.values, plan.steps
    first = max(first, 2)
    if first >= len(feet):
        return
    previous, current = values[first - 1:-1], values[first:]
    c, s = np.cos(previous[:, 2]), np.sin(previous[:, 2])
    delta = current[:, :2] - previous[:, :2]
    dx = c * delta[:, 0] + s * delta[:, 1]                 # in the previous footstep's yaw frame
    dy = -s * delta[:, 0] + c * delta[:, 1]
    sides = np.array([side(step.foot) for step in feet[first:]])
    lateral = sides * dy
    faults = ((np.abs(dx) > reach.reach_length + tolerance) | (lateral < reach.min_width - tolerance)
              | (lateral > reach.max_width + tolerance))
    if not faults.any():
        return
    k = int(np.flatnonzero(faults)[0])
    j, forward, lateral_j = first + k, abs(float(dx[k])), float(lateral[k])
    if forward > reach.reach_length + tolerance:
        raise PlanError(f"steps[{j}]", f"{forward:.3f} m forward/backward of the previous footstep exceeds"
                                       f" step_reach_length = {reach.reach_length} m")
    if lateral_j < reach.min_width - tolerance:
        raise PlanError(f"steps[{j}]", f"{lateral_j:.3f} m sideways from the previous footstep is less than"
                                       f" min_step_width = {reach.min_width} m (feet would cross or collide)")
    raise PlanError(f"steps[{j}]", f"{lateral_j:.3f} m sideways from the previous footstep exceeds"
                                   f" max_step_width = {reach.max_width} m")


def violations(plan: FootstepPlan, planned: FootstepPlan, reach: StepReach, first: int = 2) -> np.ndarray:
    """Largest excess (m) over each reach row of footsteps ``first..`` of ``plan`` against ``planned``.

    ``plan`` holds the positions walked (adjusted), ``planned`` the original
    plan (its yaws and positions define the frames and the boxes). Returns one
    value per footstep from ``first`` on: ``<= 0`` when every limit holds.
    """
    indices = list(range(max(first, 2), len(plan.steps)))
    if not indices:
        return np.zeros(0)
    A, b = reach_rows(planned, indices, reach)
    p = np.concatenate([plan.steps[j].position for j in indices])
    # The first adjustable footstep's predecessor is fixed in the rows at its *planned* position;
    # measure against the walked one instead.
    previous = indices[0] - 1
    shift = plan.steps[previous].position - planned.steps[previous].position
    excess = A @ p - b
    first_rows = slice(0, 4)
    excess[first_rows] -= A[first_rows, 0:2] @ shift
    return excess.reshape(len(indices), 8).max(axis=1)
