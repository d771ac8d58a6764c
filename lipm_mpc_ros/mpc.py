"""ZMP-constrained walking MPC: condensed QP, ProxQP on working sets, checked, with fallbacks.

Decision variables per tick: the x and y jerks of the N samples and one slack
per constraint point (the next control tick and the N samples). The cost, in
the half form ``½ Uᵀ H U + gᵀ U`` per axis, is::

    Σ_k  Q_z (z_k - z*_k)² + Q_v (c'_k - c'*_k)² + Q_c (c_k - c*_k)² + R u_k²
         + P_ξ (ξ_N - ξ*_N)²                     (terminal DCM: stability)
         + W_s Σ_p s_p²                          (soft ZMP constraints)

under ``n · z_p <= b - margin + s_p`` for every edge of the support polygon at
each constraint point ``p``, ``s >= 0``, and the optional jerk/velocity/
acceleration bounds. The jerks are whitened (``U = L⁻ᵀ w`` with ``H = L Lᵀ``)
so that the QP's Hessian is the identity. H, the whitening and the maps below
depend only on the settings; per tick only vectors change.

Each tick:

1. the unconstrained optimum and the ZMP it gives at every constraint point,
   as one precomputed matrix times the stacked state and references; if it
   meets every constraint it is the QP's optimum too (the slack cost is
   separable and minimal at zero) and is applied — most ticks of a nominal walk;
2. otherwise the QP is solved (:class:`~lipm_mpc_ros.qp_solvers.WorkingSetProxQp`)
   under an iteration and a wall-time budget. If keeping ``zmp_margin`` is
   infeasible (the slacks are needed, e.g. after a push), it is solved again
   with the margin relieved to ``zmp_margin_min`` (and the next ticks of
   that sampling period start there): the margin is a reserve for model
   errors, spent only when the alternative is to plan outside it;
3. the solver's answer is not trusted: its true cost (recomputed, violation
   included) is compared with the shifted previous plan and the unconstrained
   optimum, and the best is applied; anything but the solver's answer is
   reported as a fallback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .horizon import Horizon, References, sample_references, walking_horizon
from .model import LipmModel
from .qp_solvers import INFINITY, DaqpSolver, SoftRows, WorkingSetProxQp, single_threaded_linear_algebra
from .settings import ControllerSettings
from .solution import Solution
from .support_polygon import MAX_EDGES
from .timeline import Timeline

#: Constraint tolerance under which the unconstrained optimum is accepted, in m.
FEASIBILITY_TOLERANCE: float = 1e-9
#: Planned violation of ``zmp_margin`` (m) past which the margin is relieved to ``zmp_margin_min``.
RELIEF_THRESHOLD: float = 1e-4
#: How much more the ZMP slacks of the first sample's points weigh than the later ones'.
NEAR_SLACK_FACTOR: float = 100.0
#: Slack unit in the QP, in m: small enough to keep the QP well scaled, large enough
#: that ProxQP's infeasibility test does not misfire on the always-feasible problem.
SLACK_SCALE: float = 1.0


@dataclass(frozen=True)
class CondensedCost:
    """The cost of one axis as functions of the jerks ``U`` (N,), unscaled.

    ``g = state_gradient @ X0 - zmp_gradient @ z* - velocity_gradient @ c'*
    - position_gradient @ c* - dcm_gradient * ξ*_N``.
    """

    hessian: np.ndarray
    state_gradient: np.ndarray
    zmp_gradient: np.ndarray
    velocity_gradient: np.ndarray
    position_gradient: np.ndarray
    dcm_gradient: np.ndarray

    def gradient(self, initial: np.ndarray, refs: References) -> np.ndarray:
        """Linear term g (N, axes) for ``initial`` states (3, axes)."""
        return (
            self.state_gradient @ initial
            - self.zmp_gradient @ refs.zmp
            - self.velocity_gradient @ refs.com_velocity
            - self.position_gradient @ refs.com
            - np.outer(self.dcm_gradient, refs.dcm_final)
        )


def condensed_cost(horizon: Horizon, model: LipmModel, s: ControllerSettings) -> CondensedCost:
    """Hessian and gradient maps of the tracking cost over ``horizon``.

    Tracking terms count at the N samples; the jerk term weighs each interval
    by its share of ``T``, so that splitting an interval does not change it.
    """
    k = horizon.samples
    zx, zu = (m[k] for m in horizon.output(model.zmp_row))
    vx, vu = (m[k] for m in horizon.output(np.array([0.0, 1.0, 0.0])))
    cx, cu = (m[k] for m in horizon.output(np.array([1.0, 0.0, 0.0])))
    dx, du = horizon.output(model.dcm_row)
    dx, du = dx[-1], du[-1]
    jerk_weights = s.weight_jerk * horizon.durations / s.sampling_period
    hessian = (
        s.weight_zmp * zu.T @ zu
        + s.weight_com_velocity * vu.T @ vu
        + s.weight_com_position * cu.T @ cu
        + s.weight_terminal_dcm * np.outer(du, du)
        + np.diag(jerk_weights)
    )
    return CondensedCost(
        hessian=hessian,
        state_gradient=(
            s.weight_zmp * zu.T @ zx
            + s.weight_com_velocity * vu.T @ vx
            + s.weight_com_position * cu.T @ cx
            + s.weight_terminal_dcm * np.outer(du, dx)
        ),
        zmp_gradient=s.weight_zmp * zu.T,
        velocity_gradient=s.weight_com_velocity * vu.T,
        position_gradient=s.weight_com_position * cu.T,
        dcm_gradient=s.weight_terminal_dcm * du,
    )


@dataclass(frozen=True)
class CondensedQp:
    """One tick's QP: minimize ``½ xᵀ H x + gᵀ x`` s.t. ``l <= C x <= u``, ``lb <= x <= ub``.

    ``x = [w_x, w_y, s]``: whitened jerks per axis (jerks ``U = basis @ w``) and
    the slacks, in m. Infinite bounds are ±:data:`INFINITY`.
    """

    hessian: np.ndarray
    gradient: np.ndarray
    constraints: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    box_lower: np.ndarray
    box_upper: np.ndarray
    basis: np.ndarray

    def jerks(self, x: np.ndarray) -> np.ndarray:
        """Jerks (N, 2) of a solution ``x``."""
        n = self.basis.shape[0]
        return np.column_stack([self.basis @ x[:n], self.basis @ x[n:2 * n]])

    def objective(self, x: np.ndarray) -> float:
        return float(0.5 * x @ self.hessian @ x + self.gradient @ x)


class _Plan(NamedTuple):
    """What one constrained solve applies, and how it got there."""

    jerks: np.ndarray      # (n, 2)
    source: str
    fallback: bool
    iterations: int
    qp_time: float         # s
    message: str
    objective: float
    max_violation: float   # m


class WalkingMpc:
    """The constrained walking MPC for fixed settings (rebuild it when they change).

    Args:
        settings: Controller settings; the MPC uses the timing, model, cost,
            bounds and solver fields.
    """

    def __init__(self, settings: ControllerSettings) -> None:
        s = self.settings = settings
        single_threaded_linear_algebra()
        self.model = LipmModel(s.com_height, s.gravity)
        self.horizon = walking_horizon(s.sampling_period, s.horizon_steps, s.control_period)
        self.cost = condensed_cost(self.horizon, self.model, s)
        N = self.n_samples = self.horizon.steps  # jerks per axis
        # Whitening: U = basis @ w with H = L Lᵀ, basis = L⁻ᵀ, so the QP sees an
        # identity Hessian on w (the jerks' own Hessian is badly conditioned).
        cholesky = np.linalg.cholesky(self.cost.hessian)
        self.basis = np.linalg.solve(cholesky, np.eye(N)).T
        self._unwhiten = cholesky.T  # w = Lᵀ U
        self.hessian_inverse = self.basis @ self.basis.T
        self.slack_scale = SLACK_SCALE
        # Constraint points: the end of every interval (each control tick of the
        # first sample, then the samples).
        self.point_offsets = self.horizon.offsets
        self._sample_offsets = self.horizon.offsets[self.horizon.samples]
        self.point_state, self.point_input = self.horizon.output(self.model.zmp_row)  # (P, 3), (P, N)
        self.n_points = N
        k = self.horizon.samples
        self.velocity_map = tuple(m[k] for m in self.horizon.output(np.array([0.0, 1.0, 0.0])))
        self.acceleration_map = tuple(m[k] for m in self.horizon.output(np.array([0.0, 0.0, 1.0])))
        self.n_variables = 2 * N + self.n_points
        self._state_limits = [(m, lim) for m, lim in (
            (self.velocity_map, s.com_velocity_limit), (self.acceleration_map, s.com_acceleration_limit)) if lim > 0]
        self._point_basis = self.point_input @ self.basis  # (P, N): ZMP at the points per w
        # The predicted states at the samples, as two 2D maps: (3N, 3) from X0, (3N, n) from U.
        self._sample_state = self.horizon.state_matrix[k].reshape(3 * len(k), 3)
        self._sample_input = self.horizon.input_matrix[k].reshape(3 * len(k), N)
        self._build_unconstrained_map()
        self._qp_hessian = np.zeros((self.n_variables, self.n_variables))
        self._qp_hessian[:2 * N, :2 * N] = np.eye(2 * N)
        # Slack weights: the points of the first sample (what is applied before
        # the next solves) weigh NEAR_SLACK_FACTOR times more than the forecast.
        self.slack_weights = s.weight_zmp_slack * np.where(self.point_offsets <= s.sampling_period + 1e-9,
                                                           NEAR_SLACK_FACTOR, 1.0)
        self._qp_hessian[2 * N:, 2 * N:] = np.diag(self.slack_weights * SLACK_SCALE**2)
        lower = np.full(self.n_variables, -INFINITY)
        upper = np.full(self.n_variables, INFINITY)
        lower[2 * N:] = 0.0
        self._box = (lower, upper)
        self._build_limit_rows()
        if s.solver == "daqp":
            self._solver = DaqpSolver(self._qp_hessian, self._box, s.solver_eps_abs, s.solver_max_iterations,
                                      s.solver_time_budget)
        else:
            self._solver = WorkingSetProxQp(s.solver_eps_abs, s.solver_max_iterations, s.solver_time_budget)
        self._previous: tuple[float, np.ndarray] | None = None
        self._relieved_until = -np.inf  # time until which the margin stays relieved, s
        self._active_time: float | None = None  # tick of the solver's last active set, s

    def _build_unconstrained_map(self) -> None:
        """One matrix from the tick's inputs to the unconstrained optimum and its ZMP.

        Per axis the inputs are ``v = [X0 (3), z* (N), c'* (N), c* (N, only if
        weighted), ξ*_N (1)]``; ``[w*; z_points] = map @ v`` gives the whitened
        unconstrained optimum ``w* = -basisᵀ g`` and the ZMP it yields at every
        constraint point, in one product per tick.
        """
        c, s = self.cost, self.settings
        blocks = [c.state_gradient, -c.zmp_gradient, -c.velocity_gradient]
        self._use_position = s.weight_com_position != 0.0
        if self._use_position:
            blocks.append(-c.position_gradient)
        blocks.append(-c.dcm_gradient[:, None])
        gradient_map = np.hstack(blocks)              # g = gradient_map @ v
        whitened = -self.basis.T @ gradient_map       # w* = whitened @ v
        zmp = self._point_basis @ whitened
        zmp[:, :3] += self.point_state
        self._unconstrained_map = np.vstack([whitened, zmp])
        self._n_inputs = gradient_map.shape[1]

    # ----------------------------------------------------------- public API
    def solve(self, t: float, state: np.ndarray, timeline: Timeline) -> Solution:
        """Plan from ``state`` (3, 2) = [c, c', c''] × (x, y) at time ``t`` (s)."""
        start = time.perf_counter()
        s, N = self.settings, self.n_samples
        times = t + self._sample_offsets
        whitened, zmp_points = self._unconstrained(times, state, timeline)
        normals, offsets = timeline.halfplanes(t + self.point_offsets)
        margin = s.zmp_margin
        excess = np.matmul(normals, zmp_points[:, :, None])[:, :, 0] - (offsets - margin)  # (P, MAX_EDGES)
        unconstrained = self.basis @ whitened
        worst = max(float(excess.max()), 0.0)
        if self._state_limits or s.jerk_limit > 0:
            worst = max(worst, self._limit_violation(unconstrained, state))
        if worst <= FEASIBILITY_TOLERANCE:
            jerks, source, fallback, iterations, qp_time, message = unconstrained, "unconstrained", False, 0, 0.0, ""
            objective = -0.5 * float(np.vdot(whitened, whitened))
            max_violation = worst
        else:
            bounds = self._polygon_bounds(normals, offsets, state, margin)
            relief = s.zmp_margin - min(s.zmp_margin_min, s.zmp_margin)
            relieved = relief > 0 and t < self._relieved_until
            if relieved:
                margin -= relief
                plan = self._solve_constrained(t, state, -whitened, normals, bounds + relief, unconstrained,
                                               excess - relief)
            else:
                plan = self._solve_constrained(t, state, -whitened, normals, bounds, unconstrained, excess)
                if relief > 0 and plan.max_violation > RELIEF_THRESHOLD:
                    # Keeping the full margin is infeasible (the slacks are in use):
                    # give it up to zmp_margin_min rather than plan outside it, for
                    # one sampling period before trying the full margin again.
                    relieved, margin, first = True, margin - relief, plan
                    self._relieved_until = t + s.sampling_period - 1e-9
                    plan = self._solve_constrained(t, state, -whitened, normals, bounds + relief, unconstrained,
                                                   excess - relief, spent=(first.iterations, first.qp_time),
                                                   others=[("fallback:full_margin", first.jerks)])
                    plan = plan._replace(iterations=plan.iterations + first.iterations,
                                         qp_time=plan.qp_time + first.qp_time)
            if relieved:
                plan = plan._replace(message=f"margin relieved to {margin * 1e3:.1f} mm; {plan.message}")
            jerks, source, fallback, iterations, qp_time, message, objective, max_violation = plan
        self._previous = (t, jerks)
        states = (self._sample_state @ state + self._sample_input @ jerks).reshape(-1, 3, 2)
        if source == "unconstrained":
            zmp = zmp_points[self.horizon.samples]  # already computed, the same plan
        else:
            zmp = states[:, 0] + self.model.zmp_row[2] * states[:, 2]
        return Solution(
            jerk=jerks[0].copy(), times=times, states=states, zmp=zmp, source=source, fallback=fallback,
            iterations=iterations, solve_time=time.perf_counter() - start, qp_time=qp_time,
            max_violation=max_violation, objective=objective, message=message, jerks=jerks, margin=margin,
        )

    def reset(self) -> None:
        """Forget the previous plan (a new robot state or plan discontinuity)."""
        self._previous = None
        self._relieved_until = -np.inf
        self._active_time = None

    def condensed_qp(self, t: float, state: np.ndarray, timeline: Timeline, margin: float | None = None) -> CondensedQp:
        """The QP this MPC solves at ``t`` from ``state``, as dense matrices (``margin``: default ``zmp_margin``).

        For reference solvers and benchmarks; :meth:`solve` does not build it.
        """
        normals, bounds, gradient = self._tick_data(t, state, timeline, margin)
        rows = self._soft_rows(normals)
        return CondensedQp(
            hessian=self._qp_hessian.copy(), gradient=self._qp_gradient(gradient),
            constraints=self._primal_matrix(rows), lower=np.full(len(rows.slack), -INFINITY),
            upper=np.minimum(self._row_bounds(state, bounds), INFINITY), box_lower=self._box[0].copy(),
            box_upper=self._box[1].copy(), basis=self.basis,
        )

    def _tick_data(self, t: float, state: np.ndarray, timeline: Timeline, margin: float | None = None):
        """Polygon normals, right-hand sides and cost gradient of one tick (the QP's data, unwhitened)."""
        margin = self.settings.zmp_margin if margin is None else margin
        refs = sample_references(timeline, self.horizon.sample_times(t))
        normals, offsets = timeline.halfplanes(t + self.point_offsets)
        return normals, self._polygon_bounds(normals, offsets, state, margin), self.cost.gradient(state, refs)

    def _polygon_bounds(self, normals: np.ndarray, offsets: np.ndarray, state: np.ndarray,
                        margin: float) -> np.ndarray:
        """Right-hand sides (P, MAX_EDGES) of the polygon rows: the edge offsets less ``margin`` and the free response."""
        return offsets - margin - np.einsum("pjd,pd->pj", normals, self.point_state @ state)

    # ------------------------------------------------------------- internals
    def _inputs(self, times: np.ndarray, state: np.ndarray, timeline: Timeline) -> np.ndarray:
        """The stacked inputs ``v`` (see :meth:`_build_unconstrained_map`)."""
        N = len(times)
        zmp, com, velocity = timeline.references(times)
        v = np.empty((self._n_inputs, 2))
        v[:3] = state
        v[3:3 + N] = zmp
        v[3 + N:3 + 2 * N] = velocity
        if self._use_position:
            v[3 + 2 * N:3 + 3 * N] = com
        v[-1] = com[-1] + velocity[-1] / timeline.omega  # final DCM reference
        return v

    def _unconstrained(self, times, state, timeline):
        """Whitened unconstrained optimum (N, 2) and its ZMP at the points (P, 2)."""
        out = self._unconstrained_map @ self._inputs(times, state, timeline)
        return out[:self.n_samples], out[self.n_samples:]

    def _qp_gradient(self, gradient: np.ndarray) -> np.ndarray:
        return np.concatenate([self.basis.T @ gradient[:, 0], self.basis.T @ gradient[:, 1],
                               np.zeros(self.n_points)])

    def _limit_violation(self, jerks: np.ndarray, state: np.ndarray) -> float:
        """Worst violation of the optional velocity/acceleration/jerk bounds by ``jerks``."""
        worst = 0.0
        for (mx, mu), limit in self._state_limits:
            worst = max(worst, float((np.abs(mx @ state + mu @ jerks) - limit).max()))
        if self.settings.jerk_limit > 0:
            worst = max(worst, float(np.abs(jerks).max()) - self.settings.jerk_limit)
        return worst

    def _violation_per_point(self, jerks: np.ndarray, state: np.ndarray, normals: np.ndarray,
                             bounds: np.ndarray) -> np.ndarray:
        """Smallest slack each constraint point needs for ``jerks`` (N, 2), in m (or m/s, m/s²)."""
        zmp = self.point_input @ jerks  # (P, 2), the part that depends on the jerks
        excess = np.einsum("pjd,pd->pj", normals, zmp) - bounds
        need = np.maximum(excess.max(axis=1), 0.0)
        for (mx, mu), limit in self._state_limits:
            value = mx @ state + mu @ jerks
            samples = self.horizon.samples
            need[samples] = np.maximum(need[samples], (np.abs(value) - limit).max(axis=1))
        return need

    def _objective(self, jerks: np.ndarray, gradient: np.ndarray, slack: np.ndarray | float) -> float:
        """Half-form cost of ``jerks`` with the given slacks (constant terms left out)."""
        quadratic = 0.5 * np.einsum("ka,kl,la->", jerks, self.cost.hessian, jerks)
        return float(quadratic + np.sum(gradient * jerks)
                     + 0.5 * np.sum(self.slack_weights * np.square(slack)))

    def _merit(self, jerks, state, gradient, normals, bounds) -> float:
        """True cost of a candidate plan: jerks clipped to their bound, least slack."""
        if self.settings.jerk_limit > 0:
            jerks = np.clip(jerks, -self.settings.jerk_limit, self.settings.jerk_limit)
        return self._objective(jerks, gradient, self._violation_per_point(jerks, state, normals, bounds))

    def _shifted_previous(self, t: float) -> np.ndarray | None:
        """The previous plan's jerks resampled on the current horizon (last one held)."""
        if self._previous is None:
            return None
        t_prev, jerks = self._previous
        if t < t_prev:
            return None
        old_starts = t_prev + self.horizon.starts
        index = np.searchsorted(old_starts, t + self.horizon.starts + 1e-9, side="right") - 1
        return jerks[np.clip(index, 0, len(jerks) - 1)]

    def _build_limit_rows(self) -> None:
        """The optional bound rows in the whitened variables (they do not depend on the polygons).

        Order (after the polygon rows): per velocity/acceleration bound, axis
        and sign one row per sample (softened by that sample's slack), then the
        jerk bounds (+ then - per axis, hard).
        """
        N = self.n_samples
        samples = self.horizon.samples
        blocks, slack = [], []
        for (_, mu), _ in self._state_limits:
            for axis in range(2):
                for sign in (1.0, -1.0):
                    block = np.zeros((len(samples), 2 * N))
                    block[:, axis * N:(axis + 1) * N] = sign * mu @ self.basis
                    blocks.append(block)
                    slack.append(samples)
        if self.settings.jerk_limit > 0:
            for axis in range(2):
                for sign in (1.0, -1.0):
                    block = np.zeros((N, 2 * N))
                    block[:, axis * N:(axis + 1) * N] = sign * self.basis
                    blocks.append(block)
                    slack.append(np.full(N, -1))
        self._limit_rows = (np.vstack(blocks), np.concatenate(slack)) if blocks else (None, None)

    def _soft_rows(self, normals: np.ndarray) -> SoftRows:
        """The constraint rows of this tick in the whitened variables (polygon rows first)."""
        return SoftRows(normals, self._point_basis, *self._limit_rows,
                        self.slack_weights * SLACK_SCALE**2)

    def _row_bounds(self, state: np.ndarray, bounds: np.ndarray) -> np.ndarray:
        """Right-hand sides ``b`` of the rows of :meth:`_soft_rows` (``bounds``: the polygon's, (P, MAX_EDGES))."""
        parts = [bounds.reshape(-1)]
        for (mx, _), limit in self._state_limits:
            for axis in range(2):
                free = mx @ state[:, axis]
                parts += [limit - free, limit + free]
        if self.settings.jerk_limit > 0:
            parts.append(np.full(4 * self.n_samples, self.settings.jerk_limit))
        return np.concatenate(parts)

    def _primal_matrix(self, rows: SoftRows) -> np.ndarray:
        """The rows with their slack columns: the primal QP's constraint matrix over ``[w, s]``."""
        matrix = np.zeros((len(rows.slack), self.n_variables))
        matrix[:, :2 * self.n_samples] = rows.dense()
        soft = np.flatnonzero(rows.slack >= 0)
        matrix[soft, 2 * self.n_samples + rows.slack[soft]] = -self.slack_scale
        return matrix

    def _warm_start(self, t: float, n_rows: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The last QP tick's active rows and multipliers, moved onto this tick's constraint points.

        A polygon row (point ``p``, edge ``j``) of the tick at ``t'`` constrains
        the instant ``t' + offset_p``; here it becomes the row of the first
        point at or after that instant, same edge (points already past are
        dropped). The bound rows keep their index.
        """
        rows, multipliers = self._solver.active
        if self._active_time is None or not len(rows) or t < self._active_time:
            return None
        P = self.n_points
        polygon = rows < P * MAX_EDGES
        point, edge = np.divmod(rows[polygon], MAX_EDGES)
        instants = self._active_time + self.point_offsets[point]
        new_point = np.searchsorted(t + self.point_offsets, instants - 1e-9)
        keep = new_point < P
        mapped = np.zeros(n_rows)
        np.maximum.at(mapped, new_point[keep] * MAX_EDGES + edge[keep], multipliers[polygon][keep])
        extra = rows[~polygon]
        extra_keep = extra < n_rows
        mapped[extra[extra_keep]] = multipliers[~polygon][extra_keep]
        index = np.flatnonzero(mapped)
        return index, mapped[index]

    def _whitened_merit(self, jerks: np.ndarray, whitened_gradient: np.ndarray, need: np.ndarray) -> float:
        """:meth:`_objective` computed in the whitened variables (``w = Lᵀ U``): the same value, cheaper."""
        w = self._unwhiten @ jerks
        return float(0.5 * np.sum(w * w) + np.sum(whitened_gradient * w)
                     + 0.5 * np.sum(self.slack_weights * need * need))

    def _solve_constrained(self, t, state, whitened_gradient, normals, bounds, unconstrained, excess,
                           spent=(0, 0.0), others=()) -> _Plan:
        """QP, then the best of {solver, shifted previous, unconstrained} by true cost.

        ``bounds``: the polygon rows' right-hand sides (:meth:`_polygon_bounds`);
        ``excess``: the unconstrained optimum's violation of them, per row;
        ``spent``: iterations and seconds of the tick's QP budgets already used;
        ``others``: more (name, jerks) candidates.
        """
        s, N = self.settings, self.n_samples
        rows = self._soft_rows(normals)
        b = self._row_bounds(state, bounds)
        qp_start = time.perf_counter()
        g_w = whitened_gradient.T.reshape(-1)  # [g_x; g_y] in the whitened variables
        if isinstance(self._solver, WorkingSetProxQp):
            start_rows = np.flatnonzero(excess.reshape(-1) > 0.0)
            result = self._solver.solve(rows, g_w, b, start_rows, spent, self._warm_start(t, len(b)))
            self._active_time = t
        else:
            qp_gradient = np.concatenate([g_w, np.zeros(self.n_points)])
            result = self._solver.solve(qp_gradient, self._primal_matrix(rows), np.full(len(b), -INFINITY),
                                        np.minimum(b, INFINITY))
        qp_time = time.perf_counter() - qp_start
        name, x = s.solver, result.x
        candidates: list[tuple[str, np.ndarray]] = []
        if np.all(np.isfinite(x)):
            qp_jerks = np.column_stack([self.basis @ x[:N], self.basis @ x[N:2 * N]])
            candidates.append((name if result.solved else f"fallback:{name}_iterate", qp_jerks))
        shifted = self._shifted_previous(t)
        if shifted is not None:
            candidates.append(("fallback:shifted", shifted))
        candidates.append(("fallback:unconstrained", unconstrained))
        candidates += list(others)
        if s.jerk_limit > 0:
            candidates = [(n, np.clip(j, -s.jerk_limit, s.jerk_limit)) for n, j in candidates]
        needs = [self._violation_per_point(j, state, normals, bounds) for _, j in candidates]
        merits = [self._whitened_merit(j, whitened_gradient, need) for (_, j), need in zip(candidates, needs)]
        best = int(np.argmin(merits))
        if result.solved and merits[0] <= merits[best] + 1e-9 * abs(merits[best]):
            best = 0
        source, jerks = candidates[best]
        message = f"{result.status}, {result.iterations} iterations, {qp_time * 1e3:.2f} ms"
        if source != name:
            message += f"; applied {source.split(':', 1)[1]} (cost {merits[best]:.6g} vs solver {merits[0]:.6g})"
        return _Plan(jerks, source, source != name, result.iterations, qp_time, message, merits[best],
                     float(needs[best].max(initial=0.0)))
