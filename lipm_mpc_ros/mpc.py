"""ZMP-constrained walking MPC: condensed QP, ProxQP on working sets, checked, with fallbacks.

Decision variables per tick: the x and y jerks of the intervals (each control
period of the first sample, then the samples) and one slack per interval end.
The ZMP constraint points are the interval ends and the phase changes that
fall inside the first sample's intervals (off the tick grid; they share their
interval's slack), see :meth:`WalkingMpc.constraint_points`. The cost, in
the half form ``½ Uᵀ H U + gᵀ U`` per axis, is::

    Σ_k  Q_z (z_k - z*_k)² + Q_v (c'_k - c'*_k)² + Q_c (c_k - c*_k)² + R u_k²
         + P_ξ (ξ_N - ξ*_N)²                     (terminal DCM: stability)
         + W_s Σ_p s_p²                          (soft ZMP constraints)

under ``n · z_p <= b - margin + s_p`` for every edge of the support polygon at
each constraint point ``p``, ``s >= 0``, and the optional jerk/velocity/
acceleration bounds, hard and checked where their extremes are (so they hold
at every instant: :meth:`WalkingMpc.bound_excess`). The jerks are whitened (``U = L⁻ᵀ w`` with ``H = L Lᵀ``)
so that the QP's Hessian is the identity. H, the whitening and the maps below
depend only on the settings; per tick only vectors change.

Each tick:

1. the unconstrained optimum, the ZMP it gives at every constraint point and
   the states it predicts, as one precomputed matrix times the stacked state
   and references (:meth:`WalkingMpc.condensed_law`'s product; the references
   in one call, :meth:`~lipm_mpc_ros.timeline.Timeline.reference_values`); if
   it meets every constraint it is the QP's optimum too (the slack cost is
   separable and minimal at zero) and is applied — most ticks of a nominal walk;
2. otherwise the QP is solved (:class:`~lipm_mpc_ros.qp_solvers.WorkingSetProxQp`:
   active sets from the warm start, ProxQP where they do not settle) under an
   iteration budget and ``solver_time_budget`` as a deadline. If a solve that
   converged still needs the ZMP slacks (more than :data:`RELIEF_THRESHOLD`,
   in m), keeping ``zmp_margin`` is infeasible (e.g. after a push): it is
   solved again, with a full budget of its own, with the margin relieved to
   ``zmp_margin_min`` (and the next ticks of that sampling period start
   there): the margin is a reserve for model errors, spent only when the
   alternative is to plan outside it. The full margin is first *probed* (active
   sets only, a bounded effort); a probe that does not settle is solved with
   every means, unless its best plan needs more slack than the relief (then
   the margin is relieved). A solve the budget cut short whose best plan needs
   the slacks relieves the margin from the next tick on (not in this one: its
   budget is spent), so that a starved solver (a loaded machine) works on the
   feasible problem rather than timing out on the full margin tick after tick;
3. the solver's answer is not trusted: its true cost (recomputed, violation
   included) is compared with the shifted previous plan and the unconstrained
   optimum, and the best that meets the bounds is applied; anything but the
   solver's answer is reported as a fallback, and a tick where no candidate
   meets the bounds as "bounds infeasible from this state".
"""

from __future__ import annotations

import bisect
import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import compiled, nominal_kernel
from .horizon import Horizon, References, sample_references, walking_horizon
from .model import LipmModel, transition
from .qp_solvers import (HOT_SOLVED, INFINITY, DaqpSolver, HotDaqp, JerkBox, SoftRows, WorkingSetProxQp,
                         daqp_available, single_threaded_linear_algebra)
from .settings import ControllerSettings
from .solution import Solution
from .support_polygon import MAX_EDGES
from .timeline import PHASE_TOLERANCE, Timeline

def _perf_counter() -> float:
    """:func:`time.perf_counter`, looked up at each call."""
    return time.perf_counter()


#: Constraint tolerance under which the unconstrained optimum is accepted, in m.
FEASIBILITY_TOLERANCE: float = 1e-9
#: Planned violation of ``zmp_margin`` by the ZMP rows (m) of a converged solve past which the margin
#: is relieved to ``zmp_margin_min``.
RELIEF_THRESHOLD: float = 1e-4
#: Excess of a hard bound (its own unit, relative to the bound) past which a plan does not meet it.
BOUND_TOLERANCE: float = 1e-6
#: Relative difference of true costs below which a candidate is no better than the solver's answer
#: (the solver's is applied: the accuracy asked of it, the same objective as an exact QP within 1e-6).
SAME_COST: float = 1e-6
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
    max_violation: float   # m: the ZMP slack the plan needs (the margin's violation)
    converged: bool        # the solver's answer is the QP's optimum and was applied
    status: str            # the solver's status
    solved: bool           # the solver claims its answer optimal


class ConstraintPoints(NamedTuple):
    """The ZMP constraint points of one tick: every interval end, then every phase change inside an interval.

    Attributes:
        times: (P,) the points' instants, in s.
        normals: (P, E, 2) and offsets: (P, E): the support polygon there
            (:meth:`~lipm_mpc_ros.timeline.Timeline.halfplanes`).
        state: (P, 3) the ZMP's dependence on ``X0`` (per axis).
        input: (P, n) its dependence on the jerks.
        basis: (P, n) its dependence on the whitened jerks (``input @ basis``).
        slack: (P,) each point's slack: an interval end its own, a phase change its interval's.
    """

    times: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    state: np.ndarray
    input: np.ndarray
    basis: np.ndarray
    slack: np.ndarray


class WalkingMpc:
    """The constrained walking MPC for fixed settings (rebuild it when they change).

    Args:
        settings: Controller settings; the MPC uses the timing, model, cost,
            bounds and solver fields.
        clock: The clock ``solver_time_budget`` is measured on, in s (default
            :func:`time.perf_counter`, looked up at each reading; tests inject one).
        hot_daqp: With ``solver: proxqp``, try each QP first with daqp hot-started on the whole QP
            (:class:`~lipm_mpc_ros.qp_solvers.HotDaqp`, certified by its duality gap) where daqp is
            installed; the ProxQP working sets solve what it does not certify (False: those alone).
    """

    def __init__(self, settings: ControllerSettings, clock: Callable[[], float] | None = None,
                 hot_daqp: bool = True) -> None:
        s = self.settings = settings
        self.clock = clock or _perf_counter
        single_threaded_linear_algebra()
        if compiled.wanted():  # (LIPM_MPC_NUMBA=1: the nominal tick's compiled plan, loaded here, before any tick)
            nominal_kernel.enable()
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
        # first sample, then the samples), one slack each; the phase changes
        # inside intervals are added per tick (:meth:`constraint_points`).
        self.point_offsets = self.horizon.offsets
        self._interval_starts = self.horizon.starts
        self._sample_offsets = self.horizon.offsets[self.horizon.samples]
        self.point_state, self.point_input = self.horizon.output(self.model.zmp_row)  # (P, 3), (P, N)
        self.n_points = N
        # The state at the start of each interval, X_{j-1} = start_state[j] @ X0 + start_input[j] @ U.
        self._start_state = np.concatenate([np.eye(3)[None], self.horizon.state_matrix[:-1]])
        self._start_input = np.concatenate([np.zeros((1, 3, N)), self.horizon.input_matrix[:-1]])
        self.n_variables = 2 * N + self.n_points
        self._point_basis = self.point_input @ self.basis  # (P, N): ZMP at the points per w
        self._point_slack = np.arange(N)
        #: Index of the last interval of the first sample (control periods): phase changes inside the
        #: intervals up to it get constraint points of their own.
        self._near_end = int(self.horizon.samples[0])
        self._near_offset = float(self.point_offsets[self._near_end])  # s, from the tick to that interval's end
        #: The last timeline's phase starts and the same as a list (:meth:`constraint_points` bisects the list:
        #: a tenth of a searchsorted's cost); rebuilt when a timeline with other phase starts comes.
        self._listed_starts: tuple[np.ndarray | None, list[float]] = (None, [])
        #: The samples among the points (the last intervals' ends): a slice where they follow each other.
        samples = self.horizon.samples
        contiguous = bool(np.all(np.diff(samples) == 1))
        self._sample_points = slice(int(samples[0]), int(samples[-1]) + 1) if contiguous else samples
        # The predicted states at the samples, as two 2D maps: (3N, 3) from X0, (3N, n) from U.
        k = self.horizon.samples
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
            self._solver = WorkingSetProxQp(s.solver_eps_abs, s.solver_max_iterations, s.solver_time_budget,
                                            clock=self.clock)
        #: daqp hot-started on the whole QP, tried before the working sets (``solver: proxqp`` with daqp
        #: installed; None: the working sets alone). One for both margins: a tick's relieved solve has the
        #: full-margin probe's rows (only their bounds move) and starts from its working set.
        self._hot: HotDaqp | None = None
        if s.solver == "proxqp" and hot_daqp and daqp_available():
            self._hot = HotDaqp()
        #: :meth:`_soft_rows` of a tick without phase changes inside intervals (its normals replaced each tick).
        self._grid_rows = self._rows(np.zeros((self.n_points, MAX_EDGES, 2)), self._point_basis, self._point_slack)
        self._hot_prepared = False  # whether daqp is set up for the grid rows' shape (:meth:`_prepare_hot`)
        self._previous: tuple[float, np.ndarray] | None = None
        self._relieved_until = -np.inf  # time until which the margin stays relieved, s
        #: The tick of the solver's last active set: (t, point times, polygon rows), or None.
        self._active_points: tuple[float, np.ndarray, int] | None = None
        #: Per margin (full: False, relieved: True) the last solve's warm start: (active points, solver state).
        #: The full-margin probe and the relieved solve of a tick start each from their own last one.
        self._warm: dict[bool, tuple] = {}
        #: QP solve phases of the last tick: 0 (unconstrained optimum), 1, or 2 (margin relieved).
        self.qp_phases = 0

    def _build_unconstrained_map(self) -> None:
        """One matrix from the tick's inputs to the unconstrained optimum, its ZMP and its predicted states.

        Per axis the inputs are ``v = [X0 (3), (z*_k, c*_k, c'*_k) per sample k (3N)]``: the state and
        the references as :meth:`~lipm_mpc_ros.timeline.Timeline.reference_values` gives them (the
        final DCM reference ``ξ*_N = c*_N + c'*_N / ω`` is folded in). ``map @ v`` stacks the whitened
        unconstrained optimum ``w* = -basisᵀ g`` (n), its jerks ``U* = basis w*`` (n), the ZMP it yields
        at every interval end (n) and the states it predicts at the samples (3N, (N, 3) row-major):
        the nominal tick's whole plan in one product.
        """
        c, N = self.cost, len(self.horizon.samples)

        def plan(gradient_map: np.ndarray) -> np.ndarray:
            """[w*; U*; ZMP; states] (their parts through the jerks) for ``g = gradient_map @ v``."""
            whitened = -self.basis.T @ gradient_map       # w* = whitened @ v
            jerks = self.basis @ whitened
            return np.vstack([whitened, jerks, self.point_input @ jerks, self._sample_input @ jerks])

        gradient_map = np.zeros((self.n_samples, 3 + 3 * N))  # g = gradient_map @ v
        gradient_map[:, :3] = c.state_gradient
        gradient_map[:, 3::3] = -c.zmp_gradient
        gradient_map[:, 4::3] = -c.position_gradient
        gradient_map[:, 5::3] = -c.velocity_gradient
        gradient_map[:, -2] -= c.dcm_gradient                  # ξ*_N = c*_N + c'*_N / ω
        gradient_map[:, -1] -= c.dcm_gradient / self.model.omega
        self._unconstrained_map = plan(gradient_map)
        n = self.n_samples
        self._unconstrained_map[2 * n:3 * n, :3] += self.point_state   # the ZMP's and states' free response
        self._unconstrained_map[3 * n:, :3] += self._sample_state
        #: The same map's rows per unit of ξ*_N (the correction when a timeline's ω is not the model's).
        self._dcm_map = plan(-c.dcm_gradient[:, None])
        self._n_inputs = 3 + 3 * N
        #: The map's input ``v`` (:meth:`_unconstrained_plan` writes each tick's into it).
        self._plan_inputs = np.empty((self._n_inputs, 2))
        s = self.settings
        self._has_bounds = s.jerk_limit > 0 or s.com_velocity_limit > 0 or s.com_acceleration_limit > 0

    @property
    def condensed_law(self) -> np.ndarray:
        """The unconstrained optimum's jerks as a linear law ``U* = K v``: ``K`` (n, 3 + 3N), per axis, with
        ``v`` the state and references of :meth:`_build_unconstrained_map` (a copy)."""
        n = self.n_samples
        return self._unconstrained_map[n:2 * n].copy()

    # ----------------------------------------------------------- public API
    def solve(self, t: float, state: np.ndarray, timeline: Timeline) -> Solution:
        """Plan from ``state`` (3, 2) = [c, c', c''] × (x, y) at time ``t`` (s)."""
        start = self.clock()
        s, n = self.settings, self.n_samples
        points = self.constraint_points(t, timeline)
        times = points.times[self._sample_points]  # t + self._sample_offsets: the interval ends lead points.times
        kernel = nominal_kernel.compiled()
        if kernel is not None and len(points.times) == self.n_points and timeline.omega == self.model.omega:
            # (LIPM_MPC_NUMBA=1, no phase change inside an interval: the same plan and excess in one call)
            out = np.empty(self._unconstrained_map.shape[:1] + (2,))
            highest = nominal_kernel.plan(kernel, times, state, timeline.reference_tables, self._unconstrained_map,
                                          self._plan_inputs, out, points.normals, points.offsets, 2 * n)
            whitened, unconstrained, zmp_points = out[:n], out[n:2 * n], out[2 * n:3 * n]
        else:
            out = self._unconstrained_plan(times, state, timeline)
            whitened, unconstrained, zmp_points = out[:n], out[n:2 * n], out[2 * n:3 * n]
            if len(points.times) > self.n_points:  # phase changes inside intervals
                extra = slice(self.n_points, None)
                zmp_points = np.vstack([zmp_points, points.state[extra] @ state + points.basis[extra] @ whitened])
            highest = float((np.matmul(points.normals, zmp_points[:, :, None])[:, :, 0] - points.offsets).max())
        margin = s.zmp_margin
        worst = max(highest + margin, 0.0)  # (the polygon rows' worst excess, margin apart)
        bound_excess = self.bound_excess(unconstrained, state) if self._has_bounds else -np.inf
        self.qp_phases = 0
        if worst <= FEASIBILITY_TOLERANCE and bound_excess <= 0.0:
            jerks, source, fallback, iterations, qp_time, message = unconstrained, "unconstrained", False, 0, 0.0, ""
            objective = -0.5 * float(np.vdot(whitened, whitened))
            max_violation = worst
            if not self._hot_prepared:
                self._prepare_hot()
        else:
            bounds = self._polygon_bounds(points, state, margin)
            relief = s.zmp_margin - min(s.zmp_margin_min, s.zmp_margin)
            relieved = relief > 0 and t < self._relieved_until
            if relieved:
                margin -= relief
                plan = self._solve_constrained(t, state, -whitened, points, bounds + relief, unconstrained,
                                               relieved=True)
            else:
                # With a margin to relieve, the full margin is first probed (active sets only, a bounded
                # effort: where keeping it is infeasible the slacks make that QP the hardest of all).
                probe = relief > 0
                plan = self._solve_constrained(t, state, -whitened, points, bounds, unconstrained, probe=probe)
                if probe and not plan.solved and not plan.status.endswith("TIME_BUDGET") \
                        and plan.max_violation <= relief:
                    # Unsettled, and the best plan needs less slack than the relief: whether the margin can be
                    # kept is open, so that QP is solved with every means (its own budget). (A best plan that
                    # needs more: the margin is relieved below, as after a converged solve that needs slack;
                    # in the walks of `bench tick` with `jerk_limit: 10` every such probe was confirmed.)
                    first = plan
                    plan = self._solve_constrained(t, state, -whitened, points, bounds, unconstrained,
                                                   others=[("fallback:probe", first.jerks)])
                    plan = plan._replace(iterations=plan.iterations + first.iterations,
                                         qp_time=plan.qp_time + first.qp_time)
                if relief > 0 and plan.max_violation > RELIEF_THRESHOLD and not plan.status.endswith("TIME_BUDGET"):
                    # Keeping the full margin is infeasible for the ZMP rows (a converged
                    # solve, or the best plan of a probe that did not settle, needs their
                    # slacks): give it up to zmp_margin_min rather than plan outside it, for
                    # one sampling period before trying the full margin again. The relieved
                    # solve has a full budget of its own.
                    relieved, margin, first = True, margin - relief, plan
                    self._relieved_until = t + s.sampling_period - 1e-9
                    plan = self._solve_constrained(t, state, -whitened, points, bounds + relief, unconstrained,
                                                   others=[("fallback:full_margin", first.jerks)], relieved=True)
                    plan = plan._replace(iterations=plan.iterations + first.iterations,
                                         qp_time=plan.qp_time + first.qp_time)
                elif relief > 0 and plan.max_violation > RELIEF_THRESHOLD:
                    # The budget ran out and the best plan needs the slacks: the margin is relieved from the
                    # next tick on (no second solve in this one: its budget is spent), so that a starved
                    # solver works on the feasible, easier problem rather than on this one every tick.
                    self._relieved_until = t + s.sampling_period - 1e-9
            if relieved:
                plan = plan._replace(message=f"margin relieved to {margin * 1e3:.1f} mm; {plan.message}")
            jerks, source, fallback, iterations, qp_time, message, objective, max_violation = plan[:8]
        self._previous = (t, jerks)
        if source == "unconstrained":  # already computed: the same plan
            states = out[3 * n:].reshape(-1, 3, 2)
            zmp = zmp_points[self._sample_points]
        else:
            states = (self._sample_state @ state + self._sample_input @ jerks).reshape(-1, 3, 2)
            zmp = states[:, 0] + self.model.zmp_row[2] * states[:, 2]
        return Solution(
            jerk=jerks[0].copy(), times=times, states=states, zmp=zmp, source=source, fallback=fallback,
            iterations=iterations, solve_time=self.clock() - start, qp_time=qp_time,
            max_violation=max_violation, objective=objective, message=message, jerks=jerks, margin=margin,
        )

    def reset(self) -> None:
        """Forget the previous plan (a new robot state or plan discontinuity)."""
        self._previous = None
        self._relieved_until = -np.inf
        self._active_points = None
        self._warm = {}
        if isinstance(self._solver, WorkingSetProxQp):
            self._solver.restore(None)
        if self._hot is not None:
            self._hot.reset()
        self._hot_prepared = False

    def constraint_points(self, t: float, timeline: Timeline) -> ConstraintPoints:
        """The ZMP constraint points of the tick at ``t``: every interval end, and every phase
        change (lift-off, touchdown) that falls inside an interval rather than on its end.

        An interval end within :data:`~lipm_mpc_ros.timeline.PHASE_TOLERANCE` of a
        phase change is at it, and there (as at a phase change inside an interval)
        the ZMP is constrained to the polygon both phases share (the sole). With
        the ZMP constrained at every phase change, what is applied between two
        points stays in one polygon, whose edges the cubic ZMP can overshoot
        between the points by at most ``max|c''| dt²/8`` (25 µm at 2 m/s² and 10 ms).
        """
        ends = t + self.point_offsets
        starts = timeline.phase_starts  # the phase changes in (t, ends[near_end]), tolerance apart:
        listed = self._listed_starts
        if listed[0] is not starts:
            listed = self._listed_starts = (starts, starts.tolist())
        first = bisect.bisect_right(listed[1], t + PHASE_TOLERANCE)
        near = t + self._near_offset - PHASE_TOLERANCE  # ends[near_end] - PHASE_TOLERANCE, the same float
        changes = ()
        if first < len(listed[1]) and listed[1][first] <= near:  # (the starts ascend)
            changes = starts[first:bisect.bisect_right(listed[1], near, first)]
            interval = ends.searchsorted(changes)  # ends[j-1] < change <= ends[j]
            begin = t + self._interval_starts[interval]
            inside = (ends[interval] - changes > PHASE_TOLERANCE) & (changes - begin > PHASE_TOLERANCE)
            changes, interval, begin = changes[inside], interval[inside], begin[inside]
        if not len(changes):
            normals, offsets = timeline.halfplanes(ends)
            return ConstraintPoints(ends, normals, offsets, self.point_state, self.point_input, self._point_basis,
                                    self._point_slack)
        state_rows = np.empty((len(changes), 3))
        input_rows = np.empty((len(changes), self.n_samples))
        for k, (j, since) in enumerate(zip(interval, changes - begin)):
            A, B = transition(float(since))
            row = self.model.zmp_row @ A
            state_rows[k] = row @ self._start_state[j]
            input_rows[k] = row @ self._start_input[j]
            input_rows[k, j] += self.model.zmp_row @ B
        times = np.concatenate([ends, changes])
        normals, offsets = timeline.halfplanes(times)
        return ConstraintPoints(times, normals, offsets, np.vstack([self.point_state, state_rows]),
                                np.vstack([self.point_input, input_rows]),
                                np.vstack([self._point_basis, input_rows @ self.basis]),
                                np.concatenate([self._point_slack, interval]))

    def condensed_qp(self, t: float, state: np.ndarray, timeline: Timeline, margin: float | None = None) -> CondensedQp:
        """The QP this MPC solves at ``t`` from ``state``, as dense matrices (``margin``: default ``zmp_margin``).

        For reference solvers and benchmarks; :meth:`solve` does not build it.
        """
        points, bounds, gradient = self._tick_data(t, state, timeline, margin)
        rows = self._soft_rows(points)
        return CondensedQp(
            hessian=self._qp_hessian.copy(), gradient=self._qp_gradient(gradient),
            constraints=self._primal_matrix(rows), lower=np.full(rows.n_rows, -INFINITY),
            upper=np.minimum(self._row_bounds(state, bounds), INFINITY), box_lower=self._box[0].copy(),
            box_upper=self._box[1].copy(), basis=self.basis,
        )

    def merit(self, jerks: np.ndarray, t: float, state: np.ndarray, timeline: Timeline,
              margin: float | None = None) -> float:
        """True cost of the plan ``jerks`` (n, 2) at ``t``: jerks clipped to their bound, least ZMP slack.

        The QP's objective where the plan meets the bounds (for checks against reference solvers).
        """
        points, bounds, gradient = self._tick_data(t, state, timeline, margin)
        if self.settings.jerk_limit > 0:
            jerks = np.clip(jerks, -self.settings.jerk_limit, self.settings.jerk_limit)
        return self._objective(jerks, gradient, self._zmp_need(jerks, points, bounds))

    def bound_excess(self, jerks: np.ndarray, state: np.ndarray) -> float:
        """Worst excess of the optional bounds by ``jerks`` from ``state``, relative to each bound (≤ 0: met).

        The velocity bound is checked at every interval end and at the middle
        control point of each interval's quadratic (their hull holds the whole
        curve), the acceleration bound at every interval end (it is linear in
        between), the jerk bound on every jerk: so a plan that meets them meets
        them at every instant.
        """
        return float(self._bound_excesses(np.asarray(jerks)[None], state)[0])

    def _bound_excesses(self, plans: np.ndarray, state: np.ndarray) -> np.ndarray:
        """:meth:`bound_excess` of each of ``plans`` (K, n, 2): (K,)."""
        worst = np.full(len(plans), -np.inf)
        for mx, mu, limit in self._state_limits:
            values = np.abs(mx @ state + mu @ plans).max(axis=(1, 2))
            np.maximum(worst, (values - limit) / limit, out=worst)
        limit = self.settings.jerk_limit
        if limit > 0:
            np.maximum(worst, (np.abs(plans).max(axis=(1, 2)) - limit) / limit, out=worst)
        return worst

    # ------------------------------------------------------------- internals
    def _tick_data(self, t: float, state: np.ndarray, timeline: Timeline, margin: float | None = None):
        """Constraint points, polygon right-hand sides and cost gradient of one tick (the QP's data, unwhitened)."""
        margin = self.settings.zmp_margin if margin is None else margin
        refs = sample_references(timeline, self.horizon.sample_times(t))
        points = self.constraint_points(t, timeline)
        return points, self._polygon_bounds(points, state, margin), self.cost.gradient(state, refs)

    def _polygon_bounds(self, points: ConstraintPoints, state: np.ndarray, margin: float) -> np.ndarray:
        """Right-hand sides (P, E) of the polygon rows: the edge offsets less ``margin`` and the free response."""
        return points.offsets - margin - np.einsum("pjd,pd->pj", points.normals, points.state @ state)

    def _unconstrained_plan(self, times: np.ndarray, state: np.ndarray, timeline: Timeline) -> np.ndarray:
        """:meth:`_build_unconstrained_map`'s product for the samples at ``times``: (3n + 3N, 2), a new array."""
        v = self._plan_inputs  # (written whole here; only the product leaves)
        references = v[3:].reshape(-1, 3, 2)  # the view made here: a copy of the MPC (deepcopy) detaches a kept one
        v[:3] = state
        timeline.reference_values(times, out=references)
        out = self._unconstrained_map @ v
        if timeline.omega != self.model.omega:  # its ξ*_N = c*_N + c'*_N / ω with the timeline's ω
            out += self._dcm_map * (references[-1, 2] * (1.0 / timeline.omega - 1.0 / self.model.omega))
        return out

    def _qp_gradient(self, gradient: np.ndarray) -> np.ndarray:
        return np.concatenate([self.basis.T @ gradient[:, 0], self.basis.T @ gradient[:, 1],
                               np.zeros(self.n_points)])

    def _zmp_need(self, jerks: np.ndarray, points: ConstraintPoints, bounds: np.ndarray) -> np.ndarray:
        """Smallest slack (N,) each slack variable needs for ``jerks`` (n, 2) to meet the polygon rows, in m."""
        return self._zmp_needs(np.asarray(jerks)[None], points, bounds)[0]

    def _zmp_needs(self, plans: np.ndarray, points: ConstraintPoints, bounds: np.ndarray) -> np.ndarray:
        """:meth:`_zmp_need` of each of ``plans`` (K, n, 2): (K, N)."""
        zmp = points.input @ plans  # (K, P, 2), the part that depends on the jerks
        excess = np.maximum((np.matmul(points.normals, zmp[..., None])[..., 0] - bounds).max(axis=2), 0.0)
        if excess.shape[1] == self.n_points:
            return excess
        need = np.zeros((len(plans), self.n_points))
        np.maximum.at(need, (slice(None), points.slack), excess)
        return need

    def _objective(self, jerks: np.ndarray, gradient: np.ndarray, slack: np.ndarray | float) -> float:
        """Half-form cost of ``jerks`` with the given slacks (constant terms left out)."""
        quadratic = 0.5 * np.einsum("ka,kl,la->", jerks, self.cost.hessian, jerks)
        return float(quadratic + np.sum(gradient * jerks)
                     + 0.5 * np.sum(self.slack_weights * np.square(slack)))

    def _shifted_previous(self, t: float) -> np.ndarray | None:
        """The previous plan's jerks resampled on the current horizon (last one held)."""
        if self._previous is None:
            return None
        t_prev, jerks = self._previous
        if t < t_prev:
            return None
        old_starts = t_prev + self._interval_starts
        index = old_starts.searchsorted(t + self._interval_starts + 1e-9, side="right") - 1
        return jerks[np.clip(index, 0, len(jerks) - 1)]

    def _build_limit_rows(self) -> None:
        """The optional bound rows in the whitened variables (they do not depend on the polygons), all hard.

        Velocity: at every interval end and at the middle Bézier control point
        of every interval's quadratic velocity, ``c'_{j-1} + c''_{j-1} d_j / 2``
        (but the first interval's, fixed by the measured state); acceleration:
        at every interval end. Order (after the polygon rows): per bound, axis
        and sign those rows, then the jerk bounds (+ then - per axis).
        """
        s, N = self.settings, self.n_samples
        self._state_limits: list[tuple[np.ndarray, np.ndarray, float]] = []  # (mx (R, 3), mu (R, N), limit)
        if s.com_velocity_limit > 0:
            ends = self.horizon.output(np.array([0.0, 1.0, 0.0]))
            middle_rows = np.column_stack([np.zeros(N), np.ones(N), self.horizon.durations / 2.0])[1:]  # (N-1, 3)
            middle_state = np.einsum("ki,kij->kj", middle_rows, self._start_state[1:])
            middle_input = np.einsum("ki,kij->kj", middle_rows, self._start_input[1:])
            self._state_limits.append((np.vstack([ends[0], middle_state]), np.vstack([ends[1], middle_input]),
                                       s.com_velocity_limit))
        if s.com_acceleration_limit > 0:
            mx, mu = self.horizon.output(np.array([0.0, 0.0, 1.0]))
            self._state_limits.append((mx, mu, s.com_acceleration_limit))
        blocks = []
        for _, mu, _ in self._state_limits:
            for axis in range(2):
                for sign in (1.0, -1.0):
                    block = np.zeros((len(mu), 2 * N))
                    block[:, axis * N:(axis + 1) * N] = sign * mu @ self.basis
                    blocks.append(block)
        if s.jerk_limit > 0:
            for axis in range(2):
                for sign in (1.0, -1.0):
                    block = np.zeros((N, 2 * N))
                    block[:, axis * N:(axis + 1) * N] = sign * self.basis
                    blocks.append(block)
        if blocks:
            extra = np.vstack(blocks)
            self._limit_rows = (extra, np.full(len(extra), -1))
        else:
            self._limit_rows = (None, None)
        self._jerk_box = JerkBox(len(extra) - 4 * N, self._unwhiten, self.basis) if s.jerk_limit > 0 else None

    def _rows(self, normals: np.ndarray, basis: np.ndarray, slack: np.ndarray) -> SoftRows:
        """The soft rows of constraint points with polygon ``normals`` (P, E, 2), ZMP ``basis`` and ``slack``
        layout, with this MPC's bound rows, slack weights and jerk box."""
        return SoftRows(normals, basis, *self._limit_rows, self.slack_weights * SLACK_SCALE**2, slack, self._jerk_box)

    def _prepare_hot(self) -> None:
        """daqp's model of the grid rows' shape (:meth:`HotDaqp.prepare`), set up on the first unconstrained tick
        (after construction or :meth:`reset`: a tick with time to spare) rather than on the first QP tick (about
        200 µs of it: the pushed walk's slowest QP tick)."""
        self._hot_prepared = True
        if self._hot is not None:
            self._hot.prepare(self._grid_rows, 2 * self.n_samples)

    def _soft_rows(self, points: ConstraintPoints) -> SoftRows:
        """The constraint rows of this tick in the whitened variables (polygon rows first).

        Without phase changes inside an interval (most ticks) only the normals change from tick to tick: a
        copy of the rows built once, with this tick's normals."""
        if points.slack is not self._point_slack:
            return self._rows(points.normals, points.basis, points.slack)
        if self._grid_rows.normals.shape != points.normals.shape:
            self._grid_rows = self._rows(points.normals, points.basis, points.slack)
        return self._grid_rows.replaced(normals=points.normals)

    def _row_bounds(self, state: np.ndarray, bounds: np.ndarray) -> np.ndarray:
        """Right-hand sides ``b`` of the rows of :meth:`_soft_rows` (``bounds``: the polygon's, (P, E))."""
        parts = [bounds.reshape(-1)]
        for mx, _, limit in self._state_limits:
            for axis in range(2):
                free = mx @ state[:, axis]
                parts += [limit - free, limit + free]
        if self.settings.jerk_limit > 0:
            parts.append(np.full(4 * self.n_samples, self.settings.jerk_limit))
        return np.concatenate(parts)

    def _primal_matrix(self, rows: SoftRows) -> np.ndarray:
        """The rows with their slack columns: the primal QP's constraint matrix over ``[w, s]``."""
        matrix = np.zeros((rows.n_rows, self.n_variables))
        matrix[:, :2 * self.n_samples] = rows.dense()
        soft = np.flatnonzero(rows.slack >= 0)
        matrix[soft, 2 * self.n_samples + rows.slack[soft]] = -self.slack_scale
        return matrix

    def _warm_start(self, t: float, points: ConstraintPoints, rows: SoftRows) -> tuple[np.ndarray, np.ndarray] | None:
        """The last QP tick's active rows and multipliers, moved onto this tick's constraint points.

        A polygon row (point ``p``, edge ``j``) of the tick at ``t'`` constrains
        the instant of its point; here it becomes the row of the first point at
        or after that instant, same edge (points already past are dropped). The
        bound rows keep their place after the polygon rows.
        """
        active, multipliers = self._solver.active
        if self._active_points is None or not len(active) or t < self._active_points[0]:
            return None
        _, old_times, old_polygon_rows = self._active_points
        polygon = active < old_polygon_rows
        point, edge = np.divmod(active[polygon], MAX_EDGES)
        order = np.argsort(points.times, kind="stable")
        position = np.searchsorted(points.times[order], old_times[point] - PHASE_TOLERANCE)
        keep = position < len(order)
        new_point = order[position[keep]]
        mapped = np.zeros(rows.n_rows)
        np.maximum.at(mapped, new_point * MAX_EDGES + edge[keep], multipliers[polygon][keep])
        extra = active[~polygon] - old_polygon_rows + rows.n_polygon_rows
        extra_keep = extra < rows.n_rows
        mapped[extra[extra_keep]] = multipliers[~polygon][extra_keep]
        index = np.flatnonzero(mapped)
        return index, mapped[index]

    def _whitened_merits(self, plans: np.ndarray, whitened_gradient: np.ndarray, needs: np.ndarray) -> np.ndarray:
        """:meth:`_objective` of each of ``plans`` (K, n, 2) with the slacks ``needs`` (K, N), computed in the
        whitened variables (``w = Lᵀ U``): the same values, cheaper."""
        w = (self._unwhiten @ plans).reshape(len(plans), -1)
        return (0.5 * np.einsum("ki,ki->k", w, w) + w @ whitened_gradient.reshape(-1)
                + 0.5 * (needs * needs) @ self.slack_weights)

    def _solve_constrained(self, t, state, whitened_gradient, points: ConstraintPoints, bounds, unconstrained,
                           others=(), probe: bool = False, relieved: bool = False) -> _Plan:
        """QP, then the best of {solver, shifted previous, unconstrained} by true cost.

        ``bounds``: the polygon rows' right-hand sides (:meth:`_polygon_bounds`);
        ``others``: more (name, jerks) candidates. The QP gets a full
        ``solver_time_budget`` from now, as a deadline; ``probe``: a bounded
        effort (:meth:`~lipm_mpc_ros.qp_solvers.WorkingSetProxQp.solve`'s);
        ``relieved``: the margin is relieved (the warm start is the last relieved solve's).

        A candidate that breaks a hard bound (velocity, acceleration; jerks are
        clipped to theirs) is applied only when none meets them: then the bounds
        are reported infeasible from this state.
        """
        s, N = self.settings, self.n_samples
        self.qp_phases += 1
        rows = self._soft_rows(points)
        b = self._row_bounds(state, bounds)
        qp_start = self.clock()
        g_w = whitened_gradient.T.reshape(-1)  # [g_x; g_y] in the whitened variables
        hot = None  # daqp's hot-started answer, if tried
        if isinstance(self._solver, WorkingSetProxQp):
            if relieved in self._warm:
                self._active_points, warm = self._warm[relieved]
                self._solver.restore(warm)
            deadline = qp_start + s.solver_time_budget
            if self._hot is not None:
                # daqp from its last working set, certified; the working sets where it is not.
                hot, multipliers = self._hot.solve(rows, g_w, b, deadline, self.clock, s.solver_max_iterations)
                if hot.solved:
                    self._solver.adopt(hot.x[:2 * N], multipliers)
            # daqp's steps are active-set steps, as the working sets' own (:meth:`WorkingSetProxQp._active_set`):
            # capped by solver_max_iterations, not counted as (ProxQP) iterations; the message gives them.
            if hot is not None and (hot.solved or hot.status.endswith("TIME_BUDGET")):
                result = dataclasses.replace(hot, iterations=0)
            else:
                # Every row the unconstrained optimum (w = -g, no slack) violates: polygon and bounds.
                start_rows = np.flatnonzero(rows.product(-g_w) - b > 0.0)
                result = self._solver.solve(rows, g_w, b, start_rows, deadline, self._warm_start(t, points, rows),
                                            probe=probe)
            self._active_points = (t, points.times, rows.n_polygon_rows)
            self._warm[relieved] = (self._active_points, self._solver.warm_state)
        else:
            qp_gradient = np.concatenate([g_w, np.zeros(self.n_points)])
            result = self._solver.solve(qp_gradient, self._primal_matrix(rows), np.full(len(b), -INFINITY),
                                        np.minimum(b, INFINITY))
        qp_time = self.clock() - qp_start
        name, x = s.solver, result.x
        candidates: list[tuple[str, np.ndarray]] = []
        if np.all(np.isfinite(x)):
            qp_jerks = np.column_stack([self.basis @ x[:N], self.basis @ x[N:2 * N]])
            candidates.append((name if result.solved else f"fallback:{name}_iterate", qp_jerks))
        # A certified optimum (daqp's, its duality gap checked) is checked alone first: no other plan can cost
        # less; the other candidates only where it breaks a bound after all.
        alone = bool(candidates) and result.solved and result.status == HOT_SOLVED
        for rest in ((False, True) if alone else (True,)):
            if not rest and not self._has_bounds:
                # Nothing to check but the cost: daqp's certified point carries the least slacks its rows need
                # (:meth:`~lipm_mpc_ros.qp_solvers.HotDaqp._certify`), and its cost is the whitened one.
                w, needs = x[:2 * N], x[None, 2 * N:]
                cost = 0.5 * float(w @ w) + float(g_w @ w) + 0.5 * float(needs[0] ** 2 @ self.slack_weights)
                merits = np.array([cost])
                feasible, excess = np.ones(1, dtype=bool), np.full(1, -np.inf)
                break
            if rest:
                shifted = self._shifted_previous(t)
                if shifted is not None:
                    candidates.append(("fallback:shifted", shifted))
                candidates.append(("fallback:unconstrained", unconstrained))
                candidates += list(others)
            plans = np.stack([j for _, j in candidates])  # (K, n, 2), checked together
            if s.jerk_limit > 0:
                np.clip(plans, -s.jerk_limit, s.jerk_limit, out=plans)
            candidates = [(n, plan) for (n, _), plan in zip(candidates, plans)]
            needs = self._zmp_needs(plans, points, bounds)
            merits = self._whitened_merits(plans, whitened_gradient, needs)
            excess = self._bound_excesses(plans, state) if self._has_bounds else np.full(len(plans), -np.inf)
            feasible = excess <= BOUND_TOLERANCE
            if feasible[0]:
                break
        if feasible.any():
            best = int(np.argmin(np.where(feasible, merits, np.inf)))
            if result.solved and feasible[0] and merits[0] <= merits[best] + SAME_COST * abs(merits[best]):
                best = 0
        else:
            best = int(np.argmin(excess))
        source, jerks = candidates[best]
        message = f"{result.status}, {result.iterations} iterations, {qp_time * 1e3:.2f} ms"
        if hot is not None:
            message += f", {hot.iterations} daqp steps"
        if not feasible.any():
            message += f"; bounds infeasible from this state (best plan {excess[best] * 100:.3g} % over)"
        if source != name:
            message += f"; applied {source.split(':', 1)[1]} (cost {merits[best]:.6g} vs solver {merits[0]:.6g})"
        fallback = source != name or not feasible.any()
        return _Plan(jerks, source, fallback, result.iterations, qp_time, message, float(merits[best]),
                     float(needs[best].max(initial=0.0)), source == name and not fallback, result.status,
                     result.solved)
