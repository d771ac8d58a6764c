"""QP solvers behind the walking MPC: ProxQP on working sets (default) and daqp (optional).

Both solve the MPC's whitened, soft-constrained QP ``min ½‖w‖² + gᵀw + ½ W ‖s‖²``
s.t. ``C w - s <= b``, ``s >= 0``: :class:`WorkingSetProxQp` by constraint
generation with ProxQP on the small dual of each working set, warm-started
from the previous tick's active rows and multipliers; :class:`DaqpSolver` on
the whole primal QP. Neither is trusted: the MPC checks what they return.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import proxsuite
from threadpoolctl import threadpool_limits

#: What the solvers take as an infinite bound.
INFINITY: float = 1e20
#: Outer (proximal) and inner (Newton) ProxQP iterations per call: the budgets
#: are checked between calls, so one call is the granularity of the time bound.
OUTER_CHUNK: int = 5
INNER_CHUNK: int = 10
#: The same for the very first (cold) call.
COLD_OUTER: int = 10
COLD_INNER: int = 20
#: Relative duality-gap tolerance and proximal parameter of the dual solves.
DUALITY_GAP_REL: float = 1e-10
PROXIMAL_RHO: float = 1e-10


def single_threaded_linear_algebra() -> None:
    """Run BLAS and OpenMP (numpy's and proxsuite's) on one thread in this process.

    The MPC's products and QPs are a few hundred rows at most: with two
    threads on this 2-core machine, shared with the nodes and other jobs,
    OpenBLAS and proxsuite's OpenMP threads spun against each other (a
    70-row dual solve 7-11 ms with two threads, 0.3-0.5 ms with one; ProxQP
    iterations 4× slower). This is a process-wide setting, applied when an
    MPC is built.
    """
    threadpool_limits(limits=1)


@dataclass(frozen=True)
class QpResult:
    """What a solver returned: its point, whether it claims optimality, and the effort."""

    x: np.ndarray
    solved: bool
    status: str
    iterations: int


class SoftRows:
    """The constraints of the whitened MPC QP, one-sided: ``C w - s[slack] <= b``.

    The problem is ``min ½‖w‖² + gᵀw + ½ Σ W_p s_p²`` over ``w = [w_x, w_y]``
    (2n,) and ``s >= 0``: the Hessian of ``w`` is the identity (the MPC whitens
    its jerks), and row ``r`` is softened by the slack ``s[slack[r]]``
    (``slack[r] < 0``: a hard row, such as a jerk bound).

    The first rows are the support-polygon edges, ``E`` per constraint point
    ``p`` (row ``p E + j``, slack ``p``): ``normals[p, j] · (Φ_p w_x, Φ_p w_y)``
    with ``Φ`` (P, n) the ZMP at the points per whitened jerk. They are never
    formed as a matrix: :meth:`product` evaluates all of them in O(P n) and
    :meth:`take` forms only the rows asked for. Then come the ``extra`` rows
    (velocity/acceleration/jerk bounds), dense.

    Args:
        normals: (P, E, 2) edge normals per point (padding rows have zero normals).
        point_basis: (P, n) ``Φ``.
        extra: (m_e, 2n) the other rows, or None.
        extra_slack: (m_e,) their slack indices (-1: hard).
        slack_weight: ``W``, one per slack (P,), or one for all.
    """

    def __init__(self, normals: np.ndarray, point_basis: np.ndarray, extra: np.ndarray | None,
                 extra_slack: np.ndarray | None, slack_weight: np.ndarray | float) -> None:
        self.normals, self.point_basis, self.extra = normals, point_basis, extra
        P, E, _ = normals.shape
        self.n_polygon_rows, self.edges = P * E, E
        self.n_slacks = P
        self.slack_weight = np.broadcast_to(np.asarray(slack_weight, dtype=float), (P,))
        polygon_slack = np.repeat(np.arange(P), E)
        self.slack = polygon_slack if extra is None else np.concatenate([polygon_slack, extra_slack])

    @property
    def n_rows(self) -> int:
        return len(self.slack)

    def product(self, w: np.ndarray) -> np.ndarray:
        """``C w`` for every row, (m,)."""
        n = self.point_basis.shape[1]
        zmp = self.point_basis @ w.reshape(2, n).T  # (P, 2)
        polygon = np.matmul(self.normals, zmp[:, :, None]).reshape(-1)
        return polygon if self.extra is None else np.concatenate([polygon, self.extra @ w])

    def take(self, index: np.ndarray) -> np.ndarray:
        """Rows ``C[index]`` (k, 2n); ``index`` sorted ascending."""
        n = self.point_basis.shape[1]
        polygon = index[index < self.n_polygon_rows]
        point, edge = np.divmod(polygon, self.edges)
        rows = np.empty((len(index), 2 * n))
        basis = self.point_basis[point]
        rows[:len(polygon), :n] = self.normals[point, edge, 0, None] * basis
        rows[:len(polygon), n:] = self.normals[point, edge, 1, None] * basis
        if len(polygon) < len(index):
            rows[len(polygon):] = self.extra[index[len(polygon):] - self.n_polygon_rows]
        return rows

    def dense(self) -> np.ndarray:
        """Every row as a matrix (m, 2n) (reference solvers, daqp)."""
        return self.take(np.arange(self.n_rows))


class WorkingSetProxQp:
    """Exact solution of the soft-constrained whitened QP by constraint generation.

    Only the rows that are violated or were active are put in a reduced
    problem; its dual, a small bound-constrained QP in the multipliers
    ``λ >= 0`` of those rows,

        min ½ λᵀ (C_R C_Rᵀ + E_R W⁻¹ E_Rᵀ) λ + λᵀ (C_R g + b_R),

    goes to dense ProxQP (with ``w = -(g + C_Rᵀ λ)``, ``s = W⁻¹ E_Rᵀ λ``). Every
    row is then checked at the primal point; violated rows join the reduced
    set and it is solved again, until none is violated (then the point is the
    optimum of the whole problem: KKT holds with zero multipliers elsewhere)
    or a budget runs out. The reduced problems are a few tens of rows where
    the whole one has hundreds, which is what makes ProxQP fast here (its
    dense KKT factorization grows with all rows). The multipliers and the
    rows of the previous call seed the next one.

    Args:
        eps_abs: ProxQP's absolute accuracy (residuals and duality gap).
        max_iterations: ProxQP iterations per call, over all rounds.
        time_budget: Wall time per call, in s, checked between rounds.
        feasibility_tolerance: Row violation accepted at the end, in the rows' units.
        max_rounds: Rounds of adding rows per call.
    """

    name = "proxqp"

    def __init__(self, eps_abs: float, max_iterations: int, time_budget: float,
                 feasibility_tolerance: float = 1e-8, max_rounds: int = 12) -> None:
        single_threaded_linear_algebra()
        self.eps_abs, self.max_iterations, self.time_budget = eps_abs, max_iterations, time_budget
        self.tolerance, self.max_rounds = feasibility_tolerance, max_rounds
        #: Rows with a positive multiplier at the last call (solved or not), and those multipliers.
        self.active: tuple[np.ndarray, np.ndarray] = (np.zeros(0, dtype=int), np.zeros(0))

    def solve(self, rows: SoftRows, gradient: np.ndarray, bound: np.ndarray, initial_rows: np.ndarray,
              spent: tuple[int, float] = (0, 0.0),
              warm_start: tuple[np.ndarray, np.ndarray] | None = None) -> QpResult:
        """Minimize with linear term ``gradient`` (n,) under ``C w - s <= bound`` (m,).

        Args:
            initial_rows: Rows to start the reduced set with (e.g. those the
                unconstrained optimum violates).
            spent: Iterations and seconds of the tick's budgets already used.
            warm_start: Rows and their multipliers to start from (e.g. the
                previous tick's :attr:`active`, mapped onto this tick's rows).

        Returns ``x = [w, s]``.
        """
        start = time.perf_counter() - spent[1]
        W = rows.slack_weight
        finite = bound < INFINITY / 2
        active = np.zeros(len(bound), dtype=bool)
        active[initial_rows] = True
        multipliers = np.zeros(len(bound))
        if warm_start is not None and len(warm_start[0]):
            active[warm_start[0]] = True
            multipliers[warm_start[0]] = warm_start[1]
        active &= finite
        iterations, status, solved = spent[0], "NO_ROUND", False
        w = -gradient
        slacks = np.zeros(rows.n_slacks)
        for _ in range(self.max_rounds):
            index = np.flatnonzero(active)
            budget = self.max_iterations - iterations
            if budget <= 0 or len(index) == 0:
                break
            reduced = rows.take(index)
            lam, rounds_iterations, status, solved = self._dual(
                reduced, rows.slack[index], W, gradient, bound[index], multipliers[index], budget,
                start + self.time_budget)
            iterations += rounds_iterations
            if not np.all(np.isfinite(lam)):
                solved = False
                break
            lam = np.maximum(lam, 0.0)
            multipliers[:] = 0.0
            multipliers[index] = lam
            w = -(gradient + reduced.T @ lam)
            slacks = np.zeros(rows.n_slacks)
            soft = rows.slack[index] >= 0
            np.add.at(slacks, rows.slack[index][soft], lam[soft] / W[rows.slack[index][soft]])
            excess = rows.product(w) - bound
            has_slack = rows.slack >= 0
            excess[has_slack] -= slacks[rows.slack[has_slack]]
            violated = (excess > self.tolerance) & finite & ~active
            if not solved:
                break
            if not violated.any():
                break
            solved = False
            active |= violated
            status = "ROWS_ADDED"
            if time.perf_counter() - start > self.time_budget:
                status = "TIME_BUDGET"
                break
        if np.all(np.isfinite(multipliers)):
            # Also after a budget ran out: the next tick resumes from this iterate
            # (a starved solver keeps converging across ticks).
            keep = multipliers > 0
            self.active = (np.flatnonzero(keep), multipliers[keep])
        return QpResult(np.concatenate([w, slacks]), solved, f"PROXQP_{status}" if not status.startswith("PROXQP")
                        else status, iterations - spent[0])

    def _dual(self, C: np.ndarray, slack: np.ndarray, W: np.ndarray, gradient: np.ndarray, bound: np.ndarray,
              guess: np.ndarray, budget: int, deadline: float) -> tuple[np.ndarray, int, str, bool]:
        """Solve the reduced dual with ProxQP from ``guess``; returns (λ, iterations, status, solved).

        ProxQP has no time limit and its ``max_iter`` bounds outer iterations
        only, so it runs in chunks of a few iterations, each resuming from the
        previous result, until it converges, ``budget`` iterations are spent or
        ``deadline`` (perf_counter time) passes.
        """
        m = len(bound)
        inverse_weight = np.where(slack >= 0, 1.0 / W[np.maximum(slack, 0)], 0.0)
        same = slack[:, None] == slack[None, :]
        hessian = C @ C.T + same * inverse_weight[:, None]
        linear = C @ gradient + bound
        qp = proxsuite.proxqp.dense.QP(m, 0, 0, True)
        settings = qp.settings
        settings.eps_abs, settings.eps_rel = self.eps_abs, 0.0
        settings.check_duality_gap = True
        # The multipliers of softened rows reach W × slack (1e4 and more): an
        # absolute duality gap of eps_abs alone is out of reach there (ProxQP
        # ran out of iterations 1e-11 away from the optimum), so the gap is
        # also accepted relative to the objective's terms.
        settings.eps_duality_gap_abs, settings.eps_duality_gap_rel = self.eps_abs, DUALITY_GAP_REL
        settings.verbose = False
        # A small proximal step (rho) suits these dense, ill-conditioned duals
        # (eigenvalues 1e-6 to 20): 7 iterations instead of 150 on a measured one.
        qp.init(hessian, linear, None, None, None, None, None, np.zeros(m), np.full(m, INFINITY),
                compute_preconditioner=False, rho=PROXIMAL_RHO)
        done = proxsuite.proxqp.QPSolverOutput
        iterations, first = 0, True
        warm = bool(np.any(guess > 0.0))
        if warm:
            settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
        while True:
            inner = max(1, min(budget - iterations, COLD_INNER if first else INNER_CHUNK))
            settings.max_iter_in = inner
            settings.max_iter = max(1, min(COLD_OUTER if first else OUTER_CHUNK, (budget - iterations) // inner))
            if first and warm:
                qp.solve(guess, None, None)
            else:
                qp.solve()
            info = qp.results.info
            iterations += int(info.iter)
            finite = bool(np.all(np.isfinite(qp.results.x)))
            if info.status == done.PROXQP_SOLVED or not finite or info.status != done.PROXQP_MAX_ITER_REACHED:
                break
            if iterations >= budget or time.perf_counter() > deadline:
                break
            if first:
                # proxsuite 0.8.0 crashed when this was set before a first solve.
                settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
                first = False
        solved = info.status == done.PROXQP_SOLVED and finite
        return qp.results.x.copy(), iterations, info.status.name, solved


class DaqpSolver:
    """daqp's exact dual active-set method (optional dependency ``daqp``) on the whole primal QP, cold each tick.

    Rows with infinite bounds (polygon padding) are dropped before the call.

    Args:
        hessian: (n, n) constant Hessian of ``x = [w, s]``.
        box: ``(lb, ub)`` constant bounds on x.
        eps_abs: Primal feasibility tolerance.
        max_iterations: Iteration budget of one solve.
        time_budget: Wall-time budget of one solve, in s.
    """

    name = "daqp"

    def __init__(self, hessian: np.ndarray, box: tuple[np.ndarray, np.ndarray], eps_abs: float,
                 max_iterations: int, time_budget: float) -> None:
        import daqp  # noqa: F401  (checked here so a missing install fails at configuration)

        self.hessian, self.max_iterations, self.time_budget = hessian, max_iterations, time_budget
        self.eps_abs = eps_abs
        n = len(hessian)
        self._box_upper = np.where(box[1] < INFINITY / 2, box[1], 1e30)
        self._box_lower = np.where(box[0] > -INFINITY / 2, box[0], -1e30)
        self._constraints: np.ndarray | None = None
        self._n = n

    def solve(self, gradient: np.ndarray, constraints: np.ndarray | None, lower: np.ndarray,
              upper: np.ndarray) -> QpResult:
        import daqp
        from ctypes import c_int

        if constraints is not None:
            self._constraints = constraints
        rows = (upper < INFINITY / 2) | (lower > -INFINITY / 2)
        C = np.ascontiguousarray(self._constraints[rows])
        bu = np.concatenate([self._box_upper, np.where(upper[rows] < INFINITY / 2, upper[rows], 1e30)])
        bl = np.concatenate([self._box_lower, np.where(lower[rows] > -INFINITY / 2, lower[rows], -1e30)])
        sense = np.zeros(len(bu), dtype=c_int)
        x, _, flag, info = daqp.solve(self.hessian, gradient, C, bu, bl, sense, iter_limit=self.max_iterations,
                                      time_limit=self.time_budget, primal_tol=max(self.eps_abs, 1e-12))
        x = np.asarray(x, dtype=float)
        iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        return QpResult(x, flag == 1 and bool(np.all(np.isfinite(x))), f"DAQP_EXITFLAG_{flag}", iterations)


def daqp_available() -> bool:
    """Whether the optional daqp solver can be used."""
    try:
        import daqp  # noqa: F401
    except ImportError:
        return False
    return True

