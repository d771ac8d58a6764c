"""The theoretical push limit of a fixed footstep plan: a linear program on the DCM.

With the footsteps and their timing fixed, the only thing a controller of the
linear inverted pendulum can choose is the ZMP trajectory ``z(t)``, inside the
support polygon ``P(t)`` of each instant. The CoM splits into the convergent
component (stable whatever the ZMP does) and the divergent component of motion
(DCM, capture point) ``ξ = c + c'/ω``, which obeys::

    ξ'(t) = ω (ξ(t) - z(t))

and stays bounded if and only if it equals the discounted future of the ZMP::

    ξ(t₀) = ∫_{t₀}^{∞} ω e^{-ω (s - t₀)} z(s) ds.

After the last phase starts (the last touchdown) the polygon is the final
stance for good, and that tail of the integral is ``e^{-ω (t_f - t₀)} ξ(t_f)``
with ``ξ(t_f)`` any point of the final polygon. On a grid ``t₀ < t₁ < … < t_K
= t_f`` with the ZMP constant on each interval, the condition is linear::

    ξ(t₀) = Σ_k w_k z_k + w_f ξ_f,   w_k = e^{-ω(t_k - t₀)} - e^{-ω(t_{k+1} - t₀)},   w_f = e^{-ω(t_f - t₀)},
    N_k z_k <= b_k  (the polygon of interval k),   N_f ξ_f <= b_f  (the final polygon).

The weights are positive and sum to 1, so the problem is well scaled however
long the horizon. A push ``Δv`` (m/s) along a unit direction ``d`` moves the
DCM by ``Δv d / ω`` (the CoM position and acceleration do not jump); the
largest capturable push is the LP ``max Δv`` subject to the above with
``ξ(t₀) = ξ_nominal + Δv d / ω``, solved with HiGHS (scipy.optimize.linprog).

Exactness: when the grid contains every phase change (it does: the phase
starts are added to the regular grid), the answer does not depend on the grid
step. On one phase the polygon is fixed and convex, and the discounted mean of
any ZMP path inside it is a point inside it, so one ZMP per phase already
reaches everything any ZMP trajectory (piecewise linear, jerk-driven, ...)
could. The fine grid (5 ms by default) gives a ZMP trajectory to look at and
room for per-instant constraints. Since the model's jerk is unbounded, the
ZMP's continuity at the push instant does not restrict anything either: the
limit is an upper bound for every controller of this model, feet and timing.

With footsteps that may move (reactive stepping), :func:`stepping_push_limit`
keeps double support as a weighted pair of points (a lower bound, the MPC's
own model) and :func:`n_step_push_limit` is the exact N-step limit: the hull
of both soles, footsteps anywhere within reach, by branch and bound on the
double supports' weight splits with LP relaxations (HiGHS); see the comments
above each.

Units: times in s, positions in m, velocities in m/s, ``ω`` in 1/s.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.optimize import Bounds, LinearConstraint, linprog, milp

from .footstep_reach import reach_rows
from .support_polygon import SupportPolygon, double_support, sole
from .timeline import Timeline

#: Default grid step of the ZMP trajectory, in s.
GRID_STEP: float = 0.005
#: Default time the LP keeps the ZMP after the last phase starts (redundant: see the module doc), in s.
SETTLE_TIME: float = 1.0
#: Intervals shorter than this (phase starts closer to a grid point) are merged, in s.
MIN_INTERVAL: float = 1e-9


class CapturabilityError(RuntimeError):
    """The LP failed, or the nominal state itself is not capturable."""


@dataclass(frozen=True)
class ZmpGrid:
    """The piecewise-constant ZMP grid of one LP.

    Attributes:
        start: ``t₀``, the instant of the push, in s.
        times: (K + 1,) interval bounds ``t₀ … t_f``, in s.
        polygons: (K,) support polygon of each interval.
        final_polygon: Support polygon from ``t_f`` on.
        weights: (K,) ``w_k``, the share of each interval in ``ξ(t₀)``.
        final_weight: ``w_f``, the share of ``ξ(t_f)`` (the weights sum to 1).
    """

    start: float
    times: np.ndarray
    polygons: tuple[SupportPolygon, ...]
    final_polygon: SupportPolygon
    weights: np.ndarray
    final_weight: float


@dataclass(frozen=True)
class PushLimit:
    """The largest capturable push along one direction, and a ZMP path that catches it.

    Attributes:
        limit: Largest velocity change along ``direction`` that some ZMP path
            inside the support polygons catches, in m/s (0 if none but zero).
        direction: Unit (2,) direction of the push in the world frame.
        time: Instant of the push, in s.
        nominal_dcm: (2,) DCM just before the push, in m.
        omega: ``ω`` of the pendulum, in 1/s.
        grid: The ZMP grid of the LP.
        zmp: (K, 2) a ZMP path that catches the push at the limit, in m.
        dcm: (K + 1, 2) the DCM along that path at ``grid.times``, in m.
    """

    limit: float
    direction: np.ndarray
    time: float
    nominal_dcm: np.ndarray
    omega: float
    grid: ZmpGrid
    zmp: np.ndarray
    dcm: np.ndarray

    @property
    def pushed_dcm(self) -> np.ndarray:
        """DCM right after the push at the limit, in m."""
        return self.nominal_dcm + self.limit * self.direction / self.omega


def unit_direction(direction: np.ndarray) -> np.ndarray:
    """``direction`` (2,) normalized (ValueError if it is zero or not finite)."""
    direction = np.asarray(direction, dtype=float)
    norm = float(np.linalg.norm(direction))
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError(f"push direction must be a non-zero finite vector, got {direction.tolist()}")
    return direction / norm


def phase_starts(timeline: Timeline, start: float, end: float, step: float = 1e-3) -> list[float]:
    """Times in ``(start, end]`` where the support polygon of ``timeline`` changes, in s.

    Found on a grid of ``step`` s and refined by bisection to 1e-12 s, so only
    the public interface of :class:`Timeline` is used.
    """
    grid = np.append(np.arange(start, end, step), end)
    index = timeline.phase_index(grid)
    changes = []
    for k in np.flatnonzero(np.diff(index)):
        low, high = grid[k], grid[k + 1]
        target = index[k + 1]
        while high - low > 1e-12:
            mid = 0.5 * (low + high)
            if timeline.phase_index(np.array([mid]))[0] == target:
                high = mid
            else:
                low = mid
        changes.append(float(high))
    return changes


def zmp_grid(timeline: Timeline, start: float, grid_step: float = GRID_STEP,
             settle_time: float = SETTLE_TIME) -> ZmpGrid:
    """The LP's grid from ``start`` to ``settle_time`` s after the last phase starts.

    Raises:
        CapturabilityError: if the timeline has no support polygon (standing without feet).
    """
    if timeline.plan is None:
        raise CapturabilityError("the timeline has no footstep plan (no support polygon)")
    last_touchdown = max(timeline.plan.last_touchdown, timeline.end_time)
    end = max(start, last_touchdown) + settle_time
    changes = phase_starts(timeline, start, end)
    regular = start + grid_step * np.arange(1, int(np.floor((end - start) / grid_step + 1e-9)) + 1)
    times = np.unique(np.concatenate([[start], regular, changes, [end]]))
    keep = np.concatenate([[True], np.diff(times) > MIN_INTERVAL])
    times = times[keep]
    middles = 0.5 * (times[:-1] + times[1:])
    polygons = tuple(timeline.support_polygon(float(t)) for t in middles)
    final_polygon = timeline.support_polygon(float(end) + 1.0)
    if any(p is None for p in polygons) or final_polygon is None:
        raise CapturabilityError("no support polygon on part of the horizon")
    decay = np.exp(-timeline.omega * (times - start))
    return ZmpGrid(start=float(start), times=times, polygons=polygons, final_polygon=final_polygon,
                   weights=decay[:-1] - decay[1:], final_weight=float(decay[-1]))


def _constraints(grid: ZmpGrid, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``A z <= b`` over the variables ``[z_0, …, z_{K-1}, ξ_f]`` (x, y each)."""
    polygons = grid.polygons + (grid.final_polygon,)
    n_variables = 2 * len(polygons)
    rows, bounds = [], []
    for k, polygon in enumerate(polygons):
        normals, offsets = polygon.normals, polygon.offsets + tolerance
        block = np.zeros((len(normals), n_variables))
        block[:, 2 * k:2 * k + 2] = normals
        rows.append(block)
        bounds.append(offsets)
    return np.vstack(rows), np.concatenate(bounds)


def _mean_rows(grid: ZmpGrid) -> np.ndarray:
    """(2, 2K + 2) rows of ``Σ_k w_k z_k + w_f ξ_f`` per axis."""
    weights = np.append(grid.weights, grid.final_weight)
    rows = np.zeros((2, 2 * len(weights)))
    rows[0, 0::2] = weights
    rows[1, 1::2] = weights
    return rows


def _dcm_path(grid: ZmpGrid, zmp: np.ndarray, final: np.ndarray, omega: float) -> np.ndarray:
    """DCM at ``grid.times`` for the ZMP path ``zmp`` (K, 2) and ``ξ(t_f) = final``, backwards (stable)."""
    dcm = np.empty((len(grid.times), 2))
    dcm[-1] = final
    decay = np.exp(-omega * np.diff(grid.times))
    for k in range(len(zmp) - 1, -1, -1):
        dcm[k] = decay[k] * dcm[k + 1] + (1.0 - decay[k]) * zmp[k]
    return dcm


def push_limit(timeline: Timeline, time: float, direction: np.ndarray, nominal_dcm: np.ndarray | None = None,
               grid_step: float = GRID_STEP, settle_time: float = SETTLE_TIME,
               tolerance: float = 0.0, grid: ZmpGrid | None = None) -> PushLimit:
    """Largest CoM velocity change along ``direction`` at ``time`` that the feet of ``timeline`` can catch.

    Args:
        timeline: Footsteps, timing and sole geometry (the true feet).
        time: Instant of the push, in s.
        direction: (2,) push direction in the world frame (normalized here).
        nominal_dcm: (2,) DCM just before the push, in m; default the
            timeline's DCM reference at ``time`` (the walk as planned).
        grid_step: ZMP grid step, in s (the answer does not depend on it).
        settle_time: How long the grid runs past the last phase start, in s.
        tolerance: Allowed ZMP distance outside every edge, in m (e.g. 0.001
            for the 1 mm survival rule; negative: a safety margin).
        grid: A grid from :func:`zmp_grid` to reuse (then ``grid_step`` and
            ``settle_time`` are ignored).

    Returns:
        The limit in m/s, with a ZMP path that catches it.

    Raises:
        CapturabilityError: if the nominal DCM is not capturable itself or the LP fails.
    """
    direction = unit_direction(direction)
    omega = timeline.omega
    if nominal_dcm is None:
        nominal_dcm = timeline.dcm_reference(np.array([time]))[0]
    nominal_dcm = np.asarray(nominal_dcm, dtype=float)
    grid = grid or zmp_grid(timeline, time, grid_step, settle_time)
    A_ub, b_ub = _constraints(grid, tolerance)
    n = A_ub.shape[1]
    # Variables [z..., ξ_f, Δv]; maximize Δv subject to mean(z) - Δv d/ω = ξ_nominal.
    A_eq = np.hstack([_mean_rows(grid), -direction[:, None] / omega])
    A_ub = np.hstack([A_ub, np.zeros((len(A_ub), 1))])
    cost = np.zeros(n + 1)
    cost[-1] = -1.0
    bounds = [(None, None)] * n + [(0.0, None)]
    result = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=nominal_dcm, bounds=bounds, method="highs")
    if result.status == 2:
        raise CapturabilityError(f"the DCM {nominal_dcm.round(4).tolist()} m at t = {time:.3f} s is not capturable"
                                 " even without a push")
    if not result.success:
        raise CapturabilityError(f"LP failed at t = {time:.3f} s: {result.message}")
    x = result.x
    zmp = x[:n - 2].reshape(-1, 2)
    dcm = _dcm_path(grid, zmp, x[n - 2:n], omega)
    return PushLimit(limit=float(x[-1]), direction=direction, time=float(time), nominal_dcm=nominal_dcm,
                     omega=omega, grid=grid, zmp=zmp, dcm=dcm)


def capturable(timeline: Timeline, time: float, dcm: np.ndarray, grid_step: float = GRID_STEP,
               settle_time: float = SETTLE_TIME, tolerance: float = 0.0, grid: ZmpGrid | None = None) -> bool:
    """Whether some ZMP path inside the support polygons keeps the DCM ``dcm`` (m) at ``time`` bounded.

    The feasibility version of :func:`push_limit` (same arguments).
    """
    grid = grid or zmp_grid(timeline, time, grid_step, settle_time)
    A_ub, b_ub = _constraints(grid, tolerance)
    result = linprog(np.zeros(A_ub.shape[1]), A_ub=A_ub, b_ub=b_ub, A_eq=_mean_rows(grid),
                     b_eq=np.asarray(dcm, dtype=float), bounds=[(None, None)] * A_ub.shape[1], method="highs")
    if result.status not in (0, 2):
        raise CapturabilityError(f"LP failed at t = {time:.3f} s: {result.message}")
    return result.status == 0


def push_limits(timeline: Timeline, time: float, directions: dict[str, np.ndarray],
                **kwargs) -> dict[str, PushLimit]:
    """:func:`push_limit` for several named directions, sharing one grid."""
    grid = kwargs.pop("grid", None) or zmp_grid(timeline, time, kwargs.pop("grid_step", GRID_STEP),
                                                kwargs.pop("settle_time", SETTLE_TIME))
    return {name: push_limit(timeline, time, d, grid=grid, **kwargs) for name, d in directions.items()}


# --------------------------------------------------------------------------------------------------
# The limit of stepping: footstep positions as LP variables too.
#
# With the touchdown times and yaws fixed and the (x, y) positions of the footsteps that touch down
# after ``time + lock`` free inside the reach limits of :mod:`footstep_reach`, the single-support
# constraint of sole j is linear in (z, p_j): ``N_j (z - p_j) <= b_j`` with ``N_j, b_j`` the half-planes
# of the sole at the origin with its planned yaw. Double support is the hull of two soles, which is not
# linear in their positions; here the ZMP of a double support with a moving sole is a *weighted pair of
# points*, one in each sole, ``z = (1 - s) u + s v``, ``u`` in the sole left, ``v`` in the sole landed,
# with the weight ``s`` fixed in time by a schedule: ``ramp`` (the ZMP reference's: 0 → 1 across the
# double support) or ``immediate`` (1 from the touchdown on: the weight is on the landed sole at once);
# into the final stance the weight goes to 1/2, and the DCM ends at ``(u + v)/2``. Every such ZMP is
# inside the hull, so every path the LP finds is one a robot can follow: each schedule's figure, and
# so their maximum (``schedule="best"``), is a LOWER bound of the N-step limit of this model, reach and
# timing (the hull allows more: any weight at any instant; :func:`n_step_push_limit` is the exact limit),
# and the exact limit of a controller that treats double support with that schedule. Double supports
# whose two soles are already down keep the exact hull, so with every footstep fixed the LP is the
# exact fixed-footstep limit.

#: Weight schedules of a double support with a moving sole: the ZMP reference's ramp, or all on the sole landed.
SCHEDULES: tuple[str, ...] = ("ramp", "immediate")
#: Grid step of the stepping LP's ZMP path, in s.
STEPPING_GRID_STEP: float = 0.01


@dataclass(frozen=True)
class SteppingPushLimit:
    """The largest push caught with footsteps that may move, and where they go.

    Attributes:
        limit: Largest velocity change along ``direction``, in m/s.
        direction: Unit (2,) push direction, world frame.
        time: Instant of the push, in s.
        adjusted: Indices of the footsteps that were free to move.
        positions: (len(adjusted), 2) where they go at the limit, in m.
        planned: (len(adjusted), 2) their planned positions, in m.
        fixed_limit: The same LP with every footstep fixed (the fixed-footstep
            limit: with every sole fixed, double supports are exact hulls), in m/s.
        schedule: The double-support weight schedule of the figure (one of :data:`SCHEDULES`).
    """

    limit: float
    direction: np.ndarray
    time: float
    adjusted: tuple[int, ...]
    positions: np.ndarray
    planned: np.ndarray
    fixed_limit: float
    schedule: str


def _stepping_phases(plan, ds: float) -> list[tuple[float, float, str, tuple[int, ...]]]:
    """Phases ``(start, end, kind, feet)`` of the timing model (see :mod:`timeline`)."""
    steps = plan.steps
    t = [s.t for s in steps]
    phases = [(-np.inf, t[1] + ds, "initial", (0, 1))]
    for i in range(2, len(steps)):
        phases.append((t[i - 1] + ds, t[i], "single", (i - 1,)))
        final = i == len(steps) - 1
        phases.append((t[i], np.inf if final else t[i] + ds, "final" if final else "double", (i - 1, i)))
    return [p for p in phases if p[1] > p[0]]


def stepping_push_limit(plan, geometry, omega: float, time: float, direction: np.ndarray, reach,
                        nominal_dcm: np.ndarray | None = None, lock: float = 0.0,
                        grid_step: float = STEPPING_GRID_STEP, settle_time: float = SETTLE_TIME,
                        tolerance: float = 0.0, adjust: bool = True,
                        schedule: str = "best") -> SteppingPushLimit:
    """Largest CoM velocity change along ``direction`` at ``time`` caught by a ZMP path and a footstep placement.

    Args:
        plan: The planned footsteps (:class:`~lipm_mpc_ros.footsteps.FootstepPlan`).
        geometry: Soles and double-support duration (:class:`~lipm_mpc_ros.timeline.FootGeometry`).
        omega: ``√(g/h)`` of the pendulum, in 1/s.
        time: Instant of the push, in s.
        direction: (2,) push direction, world frame.
        reach: :class:`~lipm_mpc_ros.footstep_reach.StepReach` of every moved footstep.
        nominal_dcm: DCM just before the push, in m (default: the plan's DCM reference).
        lock: Footsteps touching down before ``time + lock`` stay where planned, in s.
        grid_step: ZMP grid step, in s.
        settle_time: How long the grid runs past the last touchdown, in s.
        tolerance: Allowed ZMP distance outside every edge, in m.
        adjust: False fixes every footstep (then ``limit == fixed_limit``).

    Returns:
        The limit (a lower bound of the N-step limit: see the comment above), the placement that reaches it,
        and the fixed-footstep limit of the same LP.

    Raises:
        CapturabilityError: if the nominal DCM is not capturable or the LP fails.
    """
    direction = unit_direction(direction)
    steps = plan.steps
    ds = geometry.double_support_duration
    if nominal_dcm is None:
        nominal_dcm = Timeline.from_plan(plan, geometry, omega).dcm_reference(np.array([time]))[0]
    nominal_dcm = np.asarray(nominal_dcm, dtype=float)

    if schedule == "best":
        candidates = [stepping_push_limit(plan, geometry, omega, time, direction, reach, nominal_dcm, lock, grid_step,
                                          settle_time, tolerance, adjust, schedule=name) for name in SCHEDULES]
        return max(candidates, key=lambda r: r.limit)
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {SCHEDULES + ('best',)}, got {schedule!r}")

    def solve(adjustable: list[int]) -> tuple[float, np.ndarray]:
        column = {j: 2 * k for k, j in enumerate(adjustable)}
        local = {j: sole(0.0, 0.0, steps[j].yaw, geometry.foot_length, geometry.foot_width) for j in range(len(steps))}
        phases = _stepping_phases(plan, ds)
        end = max(time, plan.last_touchdown) + settle_time
        boundaries = [p[0] for p in phases if time < p[0] < end] + [p[1] for p in phases if time < p[1] < end]
        regular = time + grid_step * np.arange(1, int(np.floor((end - time) / grid_step + 1e-9)) + 1)
        times = np.unique(np.concatenate([[time], regular, boundaries, [end]]))
        times = times[np.concatenate([[True], np.diff(times) > MIN_INTERVAL])]
        decay = np.exp(-omega * (times - time))
        weights = list(decay[:-1] - decay[1:])
        middles = list(0.5 * (times[:-1] + times[1:]))
        weights.append(float(decay[-1]))            # ξ_f: the final stance, from `end` on
        middles.append(np.inf)
        n_p = 2 * len(adjustable)
        # Variable layout: [p (n_p) | per interval: 2 or 4 | Δv].
        rows, cols, vals, bounds = [], [], [], []
        eq_entries: list[tuple[int, int, float]] = []   # (axis, column, coefficient)
        n = n_p
        n_row = 0

        def add_polygon_rows(var: int, foot: int, normals_world: np.ndarray, offsets: np.ndarray) -> None:
            nonlocal n_row
            for normal, offset in zip(normals_world, offsets):
                rows.extend([n_row, n_row]); cols.extend([var, var + 1]); vals.extend(normal)
                bound = offset + tolerance
                if foot in column:
                    rows.extend([n_row, n_row]); cols.extend([column[foot], column[foot] + 1]); vals.extend(-normal)
                elif foot >= 0:
                    bound += normal @ steps[foot].position
                bounds.append(bound)
                n_row += 1

        phase_starts = np.array([p[0] for p in phases])
        for w, m in zip(weights, middles):
            k = int(np.searchsorted(phase_starts, m, side="right") - 1)
            start, stop, kind, feet = phases[k]
            moving = [f for f in feet if f in column]
            if kind == "single" or not moving:
                if kind == "single":
                    polygon = local[feet[0]]
                    add_polygon_rows(n, feet[0], polygon.normals, polygon.offsets)
                else:
                    hull = double_support(*(sole(steps[f].x, steps[f].y, steps[f].yaw, geometry.foot_length,
                                                 geometry.foot_width) for f in feet))
                    add_polygon_rows(n, -1, hull.normals, hull.offsets)
                eq_entries += [(0, n, w), (1, n + 1, w)]
                n += 2
                continue
            ramp = min(1.0, max(0.0, (m - start) / ds)) if ds > 0 and np.isfinite(m) else 1.0
            if schedule == "immediate":
                ramp = 1.0
            s = 0.5 * ramp if kind == "final" else ramp
            for f, share, var in ((feet[0], 1.0 - s, n), (feet[1], s, n + 2)):
                polygon = local[f]
                add_polygon_rows(var, f, polygon.normals, polygon.offsets)
                eq_entries += [(0, var, w * share), (1, var + 1, w * share)]
            n += 4
        if adjustable:
            A_reach, b_reach = reach_rows(plan, adjustable, reach)
            for r in range(len(A_reach)):
                nz = np.flatnonzero(A_reach[r])
                rows.extend([n_row] * len(nz)); cols.extend(nz.tolist()); vals.extend(A_reach[r, nz].tolist())
                bounds.append(b_reach[r])
                n_row += 1
        n_var = n + 1
        A_ub = sparse.csr_matrix((vals, (rows, cols)), shape=(n_row, n_var))
        er = [e[0] for e in eq_entries] + [0, 1]
        ec = [e[1] for e in eq_entries] + [n, n]
        ev = [e[2] for e in eq_entries] + [-direction[0] / omega, -direction[1] / omega]
        A_eq = sparse.csr_matrix((ev, (er, ec)), shape=(2, n_var))
        cost = np.zeros(n_var)
        cost[-1] = -1.0
        result = linprog(cost, A_ub=A_ub, b_ub=np.array(bounds), A_eq=A_eq, b_eq=nominal_dcm,
                         bounds=[(None, None)] * n + [(0.0, None)], method="highs")
        if result.status == 2:
            raise CapturabilityError(f"the DCM {nominal_dcm.round(4).tolist()} m at t = {time:.3f} s is not"
                                     " capturable even without a push")
        if not result.success:
            raise CapturabilityError(f"stepping LP failed at t = {time:.3f} s: {result.message}")
        return float(result.x[-1]), result.x[:n_p].reshape(-1, 2)

    adjustable = [j for j in range(2, len(steps)) if steps[j].t > time + lock] if adjust else []
    fixed_limit, _ = solve([])
    limit, positions = solve(adjustable) if adjustable else (fixed_limit, np.zeros((0, 2)))
    planned = np.array([steps[j].position for j in adjustable]).reshape(-1, 2)
    return SteppingPushLimit(limit=limit, direction=direction, time=float(time), adjusted=tuple(adjustable),
                             positions=positions, planned=planned, fixed_limit=fixed_limit,
                             schedule=schedule)


# --------------------------------------------------------------------------------------------------
# The exact N-step limit: the hull of both soles in double support, footsteps free within reach.
#
# The robot's support in double support is the convex hull of both soles (``physical_feet``, the
# true check), so that is what the limit uses, not "the ZMP on either sole". Within one phase of
# the timing model the soles in contact do not change, and the phase enters ``ξ(t₀)`` only through
# the discounted mean of its ZMP, ``W_k z̄_k``, with ``W_k`` the phase's weight
# (``e^{-ω(s_k-t₀)} - e^{-ω(e_k-t₀)}``) and ``z̄_k`` a point of its polygon (convex: a constant ZMP
# at ``z̄_k`` realizes it). So the exact limit needs no time grid: one point per phase, exact at
# every instant, not only at samples. A point of the hull of soles ``S₁ + p₁`` and ``S₂ + p₂``
# (``S`` the sole at the origin with its yaw) is ``(1 - λ) u + λ v`` with ``u ∈ S₁ + p₁``,
# ``v ∈ S₂ + p₂`` and a split ``λ ∈ [0, 1]``; with ``σ = λ W``,
#
#     W z̄ = a + b + W p₁ + q,   q = σ (p₂ - p₁),   a ∈ (W - σ) S₁,   b ∈ σ S₂,
#
# linear in ``(a, b, σ, p)`` but for the product ``q``: the hull with a moving sole is not convex in
# the sole's position (a disjunction: the ZMP is on one side or the other). Fix every split and
# the problem is an LP (the weighted-pair schedules above are such splits, hence lower bounds);
# fix the placement and it is an LP (the exact fixed-footstep hull). The exact limit is the
# maximum over both, found by branch and bound on the splits (every node an LP, HiGHS):
#
# * relaxation of a node, where each split ``λ_k`` lies in ``[l_k, h_k]``: with ``Δ = p₂ - p₁`` in
#   the polytope ``D`` of the pair's reach rows (and the bounds of each axis over all of them),
#   ``Δ = A + B``, ``A ∈ (1 - μ) D``, ``B ∈ μ D``, ``λ = l + (h - l) μ``, ``q = W (l A + h B)``:
#   the convex hull of ``{(λ, Δ, λ W Δ)}`` on the box (exact where ``λ`` is at an end), so its
#   optimum is an UPPER bound of every placement and ZMP path of the node;
# * its splits, then the placement they give, each solved as an LP, are a placement and a ZMP path
#   a robot can follow: a LOWER bound;
# * the node whose upper bound is largest is split at its split of the phase whose ``q`` is
#   farthest from ``σ Δ``, until no open node's upper bound exceeds the best lower bound by ``gap``.
#
# "The ZMP on either sole" at each sample (issue 20's MILP) is a subset of the hull: on a grid it
# reaches the splits that are sums of the samples' weights, a lower bound that tends to the hull's
# figure as the grid is refined (in continuous time, sharing the time between the soles reaches
# every split). With an unbounded jerk the ZMP crosses from one sole to the other inside the hull as
# fast as it likes, so the figure is the supremum over the jerk sequences of this model, reach and
# timing, as the fixed-footstep LP's is.

#: Width of the bracket (upper - lower) at which the exact N-step limit stops branching, in m/s (1/20 of
#: ``bench push``'s bisection step; 112 cases of three plans, five instants, eight directions: 1 to 457 nodes,
#: 9 on average).
EXACT_GAP: float = 1e-4
#: Most LP relaxations (nodes) one exact N-step limit solves (then it reports ``converged = False``).
MAX_NODES: int = 2000
#: A node is split at its split unless that is closer than this share of the box's width to an end (then
#: halfway).
EDGE_SHARE: float = 1e-3


@dataclass(frozen=True)
class NStepPushLimit:
    """The exact largest push caught with footsteps that may move (the hull of both soles in double support).

    Attributes:
        limit: Largest velocity change along ``direction`` that ``positions`` and a ZMP path inside the
            support polygons catch, in m/s (the bracket's lower end: attained).
        upper: No placement within reach and no ZMP path catches more, in m/s (the largest upper bound of
            the open nodes; equal to ``limit`` when no footstep moves).
        direction: Unit (2,) push direction, world frame.
        time: Instant of the push, in s.
        adjusted: Indices of the footsteps that were free to move.
        positions: (len(adjusted), 2) where they go at ``limit``, in m.
        planned: (len(adjusted), 2) their planned positions, in m.
        fixed_limit: The exact fixed-footstep limit (every footstep where planned), in m/s.
        splits: Per double support with a moving sole, ``(start, λ)``: its start (s) and the share of its
            weight on the later sole at ``limit``.
        nodes: LP relaxations solved.
        converged: Whether ``upper - limit <= gap``.
    """

    limit: float
    upper: float
    direction: np.ndarray
    time: float
    adjusted: tuple[int, ...]
    positions: np.ndarray
    planned: np.ndarray
    fixed_limit: float
    splits: tuple[tuple[float, float], ...]
    nodes: int
    converged: bool


@dataclass(frozen=True)
class _Phase:
    """One phase of the timing model from the push on: its weight in ``ξ(t₀)`` and the feet in contact."""

    start: float
    weight: float
    feet: tuple[int, ...]


@dataclass(frozen=True)
class _Answer:
    """One LP of :class:`_NStepProgram`: the push (m/s), the placement, the splits and, from a relaxation, how
    far each split phase's ``q`` is from ``σ (p₂ - p₁)`` (× ω: m/s)."""

    value: float
    positions: np.ndarray
    shares: dict[int, float]
    errors: dict[int, float] = field(default_factory=dict)


class _Program:
    """A sparse LP under construction: variables with bounds, rows ``lower <= A x <= upper``."""

    def __init__(self) -> None:
        self.lower: list[float] = []
        self.upper: list[float] = []
        self.rows: list[int] = []
        self.cols: list[int] = []
        self.vals: list[float] = []
        self.row_lower: list[float] = []
        self.row_upper: list[float] = []

    def variables(self, count: int, lower: float = -np.inf, upper: float = np.inf) -> list[int]:
        first = len(self.lower)
        self.lower += [lower] * count
        self.upper += [upper] * count
        return list(range(first, first + count))

    def row(self, terms: list[tuple[int, float]], lower: float = -np.inf, upper: float = np.inf) -> None:
        r = len(self.row_lower)
        for column, value in terms:
            self.rows.append(r)
            self.cols.append(column)
            self.vals.append(float(value))
        self.row_lower.append(float(lower))
        self.row_upper.append(float(upper))

    def maximize(self, objective: int):
        """Maximize variable ``objective`` with HiGHS; the :func:`scipy.optimize.milp` result (no integers)."""
        n = len(self.lower)
        cost = np.zeros(n)
        cost[objective] = -1.0
        matrix = sparse.csr_matrix((self.vals, (self.rows, self.cols)), shape=(len(self.row_lower), n))
        return milp(cost, bounds=Bounds(self.lower, self.upper),
                    constraints=LinearConstraint(matrix, self.row_lower, self.row_upper))


def _phases_after(plan, ds: float, omega: float, time: float) -> list[_Phase]:
    """The phases of ``plan``'s timing model from ``time`` on, with their weights (they sum to 1)."""
    phases = []
    for start, end, _, feet in _stepping_phases(plan, ds):
        if end <= time:
            continue
        start = max(start, time)
        weight = np.exp(-omega * (start - time)) - (np.exp(-omega * (end - time)) if np.isfinite(end) else 0.0)
        if weight > 0.0:
            phases.append(_Phase(float(start), float(weight), feet))
    return phases


class _NStepProgram:
    """The LPs of one push (see the comment above): the placement fixed, the splits fixed, or both free with
    the splits in a box (the relaxation).

    Attributes:
        adjustable: Indices of the footsteps that may move.
        phases: The phases from the push on.
        split_phases: Indices (into ``phases``) of the double supports with a moving sole.
    """

    def __init__(self, plan, geometry, omega: float, time: float, direction: np.ndarray, reach,
                 nominal_dcm: np.ndarray, adjustable: list[int], tolerance: float) -> None:
        self.plan, self.geometry, self.omega, self.time = plan, geometry, omega, time
        self.direction, self.reach, self.nominal_dcm, self.tolerance = direction, reach, nominal_dcm, tolerance
        self.adjustable = adjustable
        self.phases = _phases_after(plan, geometry.double_support_duration, omega, time)
        self.local = [sole(0.0, 0.0, s.yaw, geometry.foot_length, geometry.foot_width) for s in plan.steps]
        moving = set(adjustable)
        self.split_phases = [k for k, p in enumerate(self.phases) if len(p.feet) == 2 and moving & set(p.feet)]
        self._polytopes: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def difference_polytope(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``G Δ <= g`` that ``Δ = p₂ - p₁`` of split phase ``k`` keeps: the reach rows of the pair (the
        later footstep in the earlier one's frame) and the bounds of each axis over every reach row (LPs; once)."""
        if k not in self._polytopes:
            first, second = self.phases[k].feet
            steps = self.plan.steps
            pair, pair_bounds = reach_rows(self.plan, [second], self.reach)
            rows = [pair[:4]]
            bounds = [pair_bounds[:4] - pair[:4] @ steps[first].position]
            A, b = reach_rows(self.plan, self.adjustable, self.reach)
            column = {j: 2 * i for i, j in enumerate(self.adjustable)}
            for a in range(2):
                cost, constant = np.zeros(A.shape[1]), 0.0
                for f, sign in ((second, 1.0), (first, -1.0)):
                    if f in column:
                        cost[column[f] + a] += sign
                    else:
                        constant += sign * steps[f].position[a]
                for sense in (-1.0, 1.0):                          # the largest, then the smallest Δ[a]
                    result = linprog(sense * cost, A_ub=A, b_ub=b, bounds=[(None, None)] * A.shape[1],
                                     method="highs")
                    if not result.success:
                        raise CapturabilityError(f"the reach rows have no solution: {result.message}")
                    rows.append(-sense * np.eye(2)[a][None, :])
                    bounds.append(np.array([-sense * (sense * result.fun + constant)]))
            self._polytopes[k] = (np.vstack(rows), np.concatenate(bounds))
        return self._polytopes[k]

    def solve(self, placement: np.ndarray | None = None, shares: dict[int, float] | None = None,
              boxes: dict[int, tuple[float, float]] | None = None, required: bool = True) -> _Answer | None:
        """Largest push with the footsteps at ``placement``, or with the splits at ``shares``, or neither fixed
        and each split in ``boxes[k]`` (the relaxation: an upper bound there); None if not even the nominal state
        is caught that way and not ``required``.

        Raises:
            CapturabilityError: if the nominal DCM is not capturable (and ``required``) or HiGHS fails.
        """
        steps, omega, tolerance = self.plan.steps, self.omega, self.tolerance
        free = [] if placement is not None else self.adjustable
        position = {j: np.asarray(s.position, dtype=float) for j, s in enumerate(steps)}
        if placement is not None:
            position.update({j: np.asarray(p, dtype=float) for j, p in zip(self.adjustable, placement)})
        program = _Program()
        columns = {j: program.variables(2) for j in free}
        push = program.variables(1, lower=0.0)[0]
        equality = [[(push, -self.direction[a] / omega)] for a in range(2)]
        rhs = self.nominal_dcm.astype(float).copy()

        def foot(f: int, a: int, scale: float) -> tuple[list[tuple[int, float]], float]:
            """``scale · p_f[a]``: its terms and its constant."""
            if f in columns:
                return [(columns[f][a], scale)], 0.0
            return [], scale * position[f][a]

        def add(a: int, terms: list[tuple[int, float]], constant: float = 0.0) -> None:
            equality[a].extend(terms)
            rhs[a] -= constant

        def inside(point: list[int], polygon: SupportPolygon, scale: float, share: int | None = None,
                   sign: float = 1.0) -> None:
            """``N point <= (b + tolerance) (scale - sign σ)``: ``point`` in the polygon scaled."""
            for normal, offset in zip(polygon.normals, polygon.offsets + tolerance):
                terms = [(point[0], normal[0]), (point[1], normal[1])]
                if share is not None:
                    terms.append((share, sign * offset))
                program.row(terms, upper=offset * scale)

        shares_columns: dict[int, int] = {}
        products: dict[int, list[list[tuple[int, float]]]] = {}    # the relaxation's q per split phase and axis
        for k, phase in enumerate(self.phases):
            w = phase.weight
            if k not in self.split_phases:
                if len(phase.feet) == 1:
                    polygon = self.local[phase.feet[0]]
                else:
                    polygon = double_support(*(sole(*position[f], steps[f].yaw, self.geometry.foot_length,
                                                    self.geometry.foot_width) for f in phase.feet))
                point = program.variables(2)
                inside(point, polygon, w)
                for a in range(2):
                    add(a, [(point[a], 1.0)])
                    if len(phase.feet) == 1:
                        add(a, *foot(phase.feet[0], a, w))
                continue
            first, second = phase.feet
            share = program.variables(1, 0.0, w)[0]                # σ = λ W
            shares_columns[k] = share
            u, v = program.variables(2), program.variables(2)
            inside(u, self.local[first], w, share, 1.0)             # u ∈ (W - σ) S₁
            inside(v, self.local[second], 0.0, share, -1.0)         # v ∈ σ S₂
            for a in range(2):
                add(a, [(u[a], 1.0), (v[a], 1.0)])
                add(a, *foot(first, a, w))
            if placement is not None:                               # p fixed: q = σ Δ, linear in σ
                difference = position[second] - position[first]
                for a in range(2):
                    add(a, [(share, difference[a])])
            elif shares is not None:                                # σ fixed: q = σ (p₂ - p₁), linear in p
                s = shares[k] * w
                program.lower[share] = program.upper[share] = s
                for a in range(2):
                    add(a, *foot(second, a, s))
                    add(a, *foot(first, a, -s))
            else:                                                   # the relaxation on the box [l, h]
                low, high = boxes[k]
                rows, bounds = self.difference_polytope(k)
                towards = program.variables(1, 0.0, 1.0)[0]         # μ: λ = l + (h - l) μ
                program.row([(share, 1.0), (towards, -w * (high - low))], w * low, w * low)
                start, end = program.variables(2), program.variables(2)
                for normal, bound in zip(rows, bounds):             # A ∈ (1 - μ) D, B ∈ μ D
                    program.row([(start[0], normal[0]), (start[1], normal[1]), (towards, bound)], upper=bound)
                    program.row([(end[0], normal[0]), (end[1], normal[1]), (towards, -bound)], upper=0.0)
                for a in range(2):
                    terms_2, constant_2 = foot(second, a, -1.0)
                    terms_1, constant_1 = foot(first, a, 1.0)
                    link = -(constant_1 + constant_2)
                    program.row([(start[a], 1.0), (end[a], 1.0)] + terms_2 + terms_1, link, link)  # Δ = A + B
                    q = [(start[a], w * low), (end[a], w * high)]
                    add(a, q)                                       # q = W (l A + h B)
                    products.setdefault(k, []).append(q)
        if free:
            A_reach, b_reach = reach_rows(self.plan, free, self.reach)
            order = [columns[j][a] for j in free for a in range(2)]
            for r in range(len(A_reach)):
                program.row([(order[c], A_reach[r, c]) for c in np.flatnonzero(A_reach[r])], upper=b_reach[r])
        for a in range(2):
            program.row(equality[a], rhs[a], rhs[a])
        result = program.maximize(push)
        if result.status == 2 and not required:
            return None
        if result.status == 2:
            raise CapturabilityError(f"the DCM {self.nominal_dcm.round(4).tolist()} m at t = {self.time:.3f} s is"
                                     " not capturable even without a push")
        if result.status != 0 or result.x is None:
            raise CapturabilityError(f"N-step LP failed at t = {self.time:.3f} s: {result.message}")
        x = result.x
        positions = (np.array([x[columns[j]] for j in free]).reshape(-1, 2) if placement is None
                     else np.asarray(placement, dtype=float).reshape(-1, 2))
        found = {k: float(np.clip(x[c] / self.phases[k].weight, 0.0, 1.0)) for k, c in shares_columns.items()}
        errors = {}
        for k, axes in products.items():
            first, second = self.phases[k].feet
            where = {f: x[columns[f]] if f in columns else position[f] for f in (first, second)}
            q = np.array([sum(c * x[i] for i, c in terms) for terms in axes])
            errors[k] = omega * float(np.linalg.norm(q - x[shares_columns[k]] * (where[second] - where[first])))
        return _Answer(float(x[push]), positions, found, errors)


def n_step_push_limit(plan, geometry, omega: float, time: float, direction: np.ndarray, reach,
                      nominal_dcm: np.ndarray | None = None, lock: float = 0.0, tolerance: float = 0.0,
                      adjust: bool = True, gap: float = EXACT_GAP) -> NStepPushLimit:
    """The exact largest CoM velocity change along ``direction`` at ``time`` that some footstep placement within
    ``reach`` and some ZMP path inside the true support polygons (both soles' hull in double support) catch.

    Args:
        plan: The planned footsteps (:class:`~lipm_mpc_ros.footsteps.FootstepPlan`); touchdown times and yaws
            stay as planned.
        geometry: Soles and double-support duration (:class:`~lipm_mpc_ros.timeline.FootGeometry`).
        omega: ``√(g/h)`` of the pendulum, in 1/s.
        time: Instant of the push, in s.
        direction: (2,) push direction, world frame.
        reach: :class:`~lipm_mpc_ros.footstep_reach.StepReach` of every moved footstep (no crossing).
        nominal_dcm: DCM just before the push, in m (default: the plan's DCM reference).
        lock: Footsteps touching down before ``time + lock`` stay where planned, in s.
        tolerance: Allowed ZMP distance outside every edge, in m: of the hull when both soles of a double
            support are fixed, of each sole when one moves (with a negative tolerance, a margin, the hull of
            the shrunk soles is a little smaller than the shrunk hull).
        adjust: False fixes every footstep (then the figure is the exact fixed-footstep limit).
        gap: Width of the bracket ``[limit, upper]`` to reach, in m/s.

    Returns:
        The bracket (see the comment above), the placement that attains its lower end, the fixed-footstep limit.

    Raises:
        CapturabilityError: if the nominal DCM is not capturable or HiGHS fails.
    """
    direction = unit_direction(direction)
    steps = plan.steps
    if nominal_dcm is None:
        nominal_dcm = Timeline.from_plan(plan, geometry, omega).dcm_reference(np.array([time]))[0]
    nominal_dcm = np.asarray(nominal_dcm, dtype=float)
    adjustable = [j for j in range(2, len(steps)) if steps[j].t > time + lock] if adjust else []
    planned = np.array([steps[j].position for j in adjustable], dtype=float).reshape(-1, 2)
    fixed = _NStepProgram(plan, geometry, omega, time, direction, reach, nominal_dcm, [], tolerance).solve()
    program = _NStepProgram(plan, geometry, omega, time, direction, reach, nominal_dcm, adjustable, tolerance)
    if not program.adjustable:
        return NStepPushLimit(fixed.value, fixed.value, direction, float(time), (), planned, planned,
                              fixed.value, (), 0, True)
    best = program.solve(placement=planned)
    root = {k: (0.0, 1.0) for k in program.split_phases}
    relaxed = program.solve(boxes=root)
    nodes, order = 1, 0
    heap = [(-relaxed.value, order, root, relaxed)]           # open nodes, the largest upper bound first
    closed = -np.inf                                          # the largest upper bound of a node closed
    while heap and -heap[0][0] > best.value + gap and nodes < MAX_NODES:
        _, _, box, relaxed = heapq.heappop(heap)
        placed = program.solve(shares=relaxed.shares, required=False)   # its splits, the best placement for them
        if placed is not None:                                           # that placement, the best splits for it
            best = max(best, placed, program.solve(placement=placed.positions), key=lambda answer: answer.value)
        if relaxed.value <= best.value + gap or not relaxed.errors:
            closed = max(closed, relaxed.value)
            continue
        k = max(relaxed.errors, key=relaxed.errors.get)
        low, high = box[k]
        share = relaxed.shares[k]
        cut = share if min(share - low, high - share) > EDGE_SHARE * (high - low) else 0.5 * (low + high)
        for part in ((low, cut), (cut, high)):
            child = {**box, k: part}
            answer = program.solve(boxes=child, required=False)
            nodes += 1
            if answer is None:                                 # no split of this box catches even no push
                continue
            if answer.value > best.value + gap:
                order += 1
                heapq.heappush(heap, (-answer.value, order, child, answer))
            else:
                closed = max(closed, answer.value)
    upper = max([best.value, closed] + [-bound for bound, *_ in heap])
    splits = tuple((program.phases[k].start, best.shares.get(k, 0.0)) for k in program.split_phases)
    return NStepPushLimit(best.value, upper, direction, float(time), tuple(adjustable), best.positions, planned,
                          fixed.value, splits, nodes, upper - best.value <= gap)
