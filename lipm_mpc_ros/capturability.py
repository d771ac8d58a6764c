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

Units: times in s, positions in m, velocities in m/s, ``ω`` in 1/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from .support_polygon import SupportPolygon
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
    direction = np.asarray(direction, dtype=float)
    norm = float(np.linalg.norm(direction))
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError(f"push direction must be a non-zero finite vector, got {direction.tolist()}")
    direction = direction / norm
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
