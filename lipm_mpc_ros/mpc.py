"""ZMP-constrained walking MPC: condensed QP, ProxQP warm-started, checked, with fallbacks.

Decision variables per tick: the x and y jerks of the N samples and one slack
per constraint point (the next control tick and the N samples). The cost, in
the half form ``½ Uᵀ H U + gᵀ U`` per axis, is::

    Σ_k  Q_z (z_k - z*_k)² + Q_v (c'_k - c'*_k)² + Q_c (c_k - c*_k)² + R u_k²
         + P_ξ (ξ_N - ξ*_N)²                     (terminal DCM: stability)
         + W_s Σ_p s_p²                          (soft ZMP constraints)

under ``n · z_p <= b - margin + s_p`` for every edge of the support polygon at
each constraint point ``p``, ``s >= 0``, and the optional jerk/velocity/
acceleration bounds. H and the scaling depend only on the settings; the
constraint matrix only on the polygons' edge directions over the horizon. Per
tick only vectors change, and ProxQP sees a matrix only when those directions
do.

Each tick:

1. the unconstrained optimum (one matrix-vector product); if it meets every
   constraint it is the QP's optimum too (the slack cost is separable and
   minimal at zero) and is applied;
2. otherwise the QP is solved under an iteration and a wall-time budget;
3. the solver's answer is not trusted: its true cost (recomputed, violation
   included) is compared with the shifted previous plan and the unconstrained
   optimum, and the best is applied; anything but the solver's answer is
   reported as a fallback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .horizon import Horizon, References, sample_references, walking_horizon
from .model import LipmModel
from .qp_solvers import INFINITY, SOLVERS
from .settings import ControllerSettings
from .solution import Solution
from .support_polygon import MAX_EDGES
from .timeline import Timeline

#: Constraint tolerance under which the unconstrained optimum is accepted, in m.
FEASIBILITY_TOLERANCE: float = 1e-9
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


class WalkingMpc:
    """The constrained walking MPC for fixed settings (rebuild it when they change).

    Args:
        settings: Controller settings; the MPC uses the timing, model, cost,
            bounds and solver fields.
    """

    def __init__(self, settings: ControllerSettings) -> None:
        s = self.settings = settings
        self.model = LipmModel(s.com_height, s.gravity)
        self.horizon = walking_horizon(s.sampling_period, s.horizon_steps, s.control_period)
        self.cost = condensed_cost(self.horizon, self.model, s)
        N = self.n_samples = self.horizon.steps  # jerks per axis
        # Whitening: U = basis @ w with H = L Lᵀ, basis = L⁻ᵀ, so the QP sees an
        # identity Hessian on w (the jerks' own Hessian is badly conditioned).
        cholesky = np.linalg.cholesky(self.cost.hessian)
        self.basis = np.linalg.solve(cholesky, np.eye(N)).T
        self.hessian_inverse = self.basis @ self.basis.T
        self.slack_scale = SLACK_SCALE
        # Constraint points: the end of every interval (each control tick of the
        # first sample, then the samples).
        self.point_offsets = self.horizon.offsets
        self.point_state, self.point_input = self.horizon.output(self.model.zmp_row)  # (P, 3), (P, N)
        self.n_points = N
        k = self.horizon.samples
        self.velocity_map = tuple(m[k] for m in self.horizon.output(np.array([0.0, 1.0, 0.0])))
        self.acceleration_map = tuple(m[k] for m in self.horizon.output(np.array([0.0, 0.0, 1.0])))
        self.n_variables = 2 * N + self.n_points
        self._state_limits = [(m, lim) for m, lim in (
            (self.velocity_map, s.com_velocity_limit), (self.acceleration_map, s.com_acceleration_limit)) if lim > 0]
        self.n_constraints = (self.n_points * MAX_EDGES + 4 * len(k) * len(self._state_limits)
                              + (2 * N if s.jerk_limit > 0 else 0))
        self._point_basis = self.point_input @ self.basis  # (P, N): ZMP at the points per w
        self._qp_hessian = np.zeros((self.n_variables, self.n_variables))
        self._qp_hessian[:2 * N, :2 * N] = np.eye(2 * N)
        self._qp_hessian[2 * N:, 2 * N:] = s.weight_zmp_slack * SLACK_SCALE**2 * np.eye(self.n_points)
        lower = np.full(self.n_variables, -INFINITY)
        upper = np.full(self.n_variables, INFINITY)
        lower[2 * N:] = 0.0
        self._box = (lower, upper)
        self._solver = None
        self._solver_normals: np.ndarray | None = None
        self._previous: tuple[float, np.ndarray] | None = None

    # ----------------------------------------------------------- public API
    def solve(self, t: float, state: np.ndarray, timeline: Timeline) -> Solution:
        """Plan from ``state`` (3, 2) = [c, c', c''] × (x, y) at time ``t`` (s)."""
        start = time.perf_counter()
        s, N = self.settings, self.n_samples
        times = self.horizon.sample_times(t)
        normals, bounds, gradient = self._tick_data(t, state, timeline)
        unconstrained = -self.hessian_inverse @ gradient
        violation = self._violation(unconstrained, state, normals, bounds)
        if violation <= FEASIBILITY_TOLERANCE:
            jerks, source, fallback, iterations, qp_time, message = unconstrained, "unconstrained", False, 0, 0.0, ""
            objective = self._objective(jerks, gradient, violation)
        else:
            jerks, source, fallback, iterations, qp_time, message, objective = self._solve_constrained(
                t, state, gradient, normals, bounds, unconstrained)
        self._previous = (t, jerks)
        states = self.horizon.states(state, jerks)[self.horizon.samples]
        zmp = np.einsum("i,kij->kj", self.model.zmp_row, states)
        return Solution(
            jerk=jerks[0].copy(), times=times, states=states, zmp=zmp, source=source, fallback=fallback,
            iterations=iterations, solve_time=time.perf_counter() - start, qp_time=qp_time,
            max_violation=self._violation_per_point(jerks, state, normals, bounds).max(initial=0.0),
            objective=objective, message=message, jerks=jerks,
        )

    def reset(self) -> None:
        """Forget the previous plan (a new robot state or plan discontinuity)."""
        self._previous = None

    def condensed_qp(self, t: float, state: np.ndarray, timeline: Timeline) -> CondensedQp:
        """The QP this MPC solves at ``t`` from ``state``, as dense matrices.

        For reference solvers and benchmarks; :meth:`solve` does not rebuild it.
        """
        normals, bounds, gradient = self._tick_data(t, state, timeline)
        lower, upper = self._constraint_upper(state, bounds)
        return CondensedQp(
            hessian=self._qp_hessian.copy(), gradient=self._qp_gradient(gradient),
            constraints=self._constraint_matrix(normals), lower=np.maximum(lower, -INFINITY),
            upper=np.minimum(upper, INFINITY), box_lower=self._box[0].copy(), box_upper=self._box[1].copy(),
            basis=self.basis,
        )

    def _tick_data(self, t: float, state: np.ndarray, timeline: Timeline):
        """Polygon normals, right-hand sides and cost gradient of one tick."""
        refs = sample_references(timeline, self.horizon.sample_times(t))
        normals, offsets = timeline.halfplanes(t + self.point_offsets)
        bounds = (offsets - self.settings.zmp_margin
                  - np.einsum("pjd,pd->pj", normals, self.point_state @ state))
        return normals, bounds, self.cost.gradient(state, refs)

    def _qp_gradient(self, gradient: np.ndarray) -> np.ndarray:
        return np.concatenate([self.basis.T @ gradient[:, 0], self.basis.T @ gradient[:, 1],
                               np.zeros(self.n_points)])

    # ------------------------------------------------------------- internals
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

    def _violation(self, jerks, state, normals, bounds) -> float:
        worst = float(self._violation_per_point(jerks, state, normals, bounds).max(initial=0.0))
        if self.settings.jerk_limit > 0:
            worst = max(worst, float(np.abs(jerks).max()) - self.settings.jerk_limit)
        return worst

    def _objective(self, jerks: np.ndarray, gradient: np.ndarray, slack: np.ndarray | float) -> float:
        """Half-form cost of ``jerks`` with the given slacks (constant terms left out)."""
        quadratic = 0.5 * np.einsum("ka,kl,la->", jerks, self.cost.hessian, jerks)
        return float(quadratic + np.sum(gradient * jerks)
                     + 0.5 * self.settings.weight_zmp_slack * np.sum(np.square(slack)))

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

    def _constraint_matrix(self, normals: np.ndarray) -> np.ndarray:
        N, P = self.n_samples, self.n_points
        scaled = self._point_basis
        rows = np.zeros((P, MAX_EDGES, self.n_variables))
        rows[:, :, :N] = normals[:, :, 0, None] * scaled[:, None, :]
        rows[:, :, N:2 * N] = normals[:, :, 1, None] * scaled[:, None, :]
        rows[np.arange(P), :, 2 * N + np.arange(P)] = -self.slack_scale
        blocks = [rows.reshape(P * MAX_EDGES, self.n_variables)]
        for (_, mu), _ in self._state_limits:
            for axis in range(2):
                for sign in (1.0, -1.0):
                    samples = self.horizon.samples
                    block = np.zeros((len(samples), self.n_variables))
                    block[:, axis * N:(axis + 1) * N] = sign * mu @ self.basis
                    block[np.arange(len(samples)), 2 * N + samples] = -self.slack_scale
                    blocks.append(block)
        if self.settings.jerk_limit > 0:
            for axis in range(2):
                block = np.zeros((N, self.n_variables))
                block[:, axis * N:(axis + 1) * N] = self.basis
                blocks.append(block)
        return np.vstack(blocks)

    def _constraint_upper(self, state: np.ndarray, bounds: np.ndarray) -> np.ndarray:
        parts = [np.minimum(bounds, INFINITY).reshape(-1)]
        for (mx, _), limit in self._state_limits:
            for axis in range(2):
                free = mx @ state[:, axis]
                parts += [limit - free, limit + free]
        lower = np.full(sum(len(p) for p in parts), -INFINITY)
        if self.settings.jerk_limit > 0:
            parts.append(np.full(2 * self.n_samples, self.settings.jerk_limit))
            lower = np.concatenate([lower, np.full(2 * self.n_samples, -self.settings.jerk_limit)])
        return lower, np.concatenate(parts)

    def _solve_constrained(self, t, state, gradient, normals, bounds, unconstrained):
        s, N = self.settings, self.n_samples
        qp_gradient = self._qp_gradient(gradient)
        lower, upper = self._constraint_upper(state, bounds)
        qp_start = time.perf_counter()
        constraints = None
        if self._solver is None or not np.array_equal(normals, self._solver_normals):
            constraints = self._constraint_matrix(normals)
            self._solver_normals = normals.copy()
        if self._solver is None:
            self._solver = SOLVERS[s.solver](self._qp_hessian, self._box, self.n_constraints, s.solver_eps_abs,
                                             s.solver_max_iterations, s.solver_time_budget)
        result = self._solver.solve(qp_gradient, constraints, np.maximum(lower, -INFINITY),
                                    np.minimum(upper, INFINITY))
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
        merits = [self._merit(j, state, gradient, normals, bounds) for _, j in candidates]
        best = int(np.argmin(merits))
        if result.solved and merits[0] <= merits[best] + 1e-9 * abs(merits[best]):
            best = 0
        source, jerks = candidates[best]
        if s.jerk_limit > 0:
            jerks = np.clip(jerks, -s.jerk_limit, s.jerk_limit)
        message = f"{result.status}, {result.iterations} iterations, {qp_time * 1e3:.2f} ms"
        if source != name:
            message += f"; applied {source.split(':', 1)[1]} (cost {merits[best]:.6g} vs solver {merits[0]:.6g})"
        return jerks, source, source != name, result.iterations, qp_time, message, merits[best]
